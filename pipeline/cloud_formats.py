"""Read a point cloud from any common format, sniffed by content: .npy, .npz (key ``points``, optional
``normals``), JSON, .xyz text, PLY (ascii / binary), PCD (ascii / binary / binary_compressed).

Every reader returns a ``pipeline.cloud.Cloud`` (float64 metres; not yet validated: see ``validate_cloud``) or
raises CloudError saying what to fix.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np

from pipeline.cloud import Cloud, CloudError


def read_cloud(source: str | Path | bytes) -> Cloud:
    """Read a cloud from a path or from bytes; the format is sniffed from the content, never the name.

    Formats: ``.npy`` (N x 3 or N x 6 = xyz + normals), ``.npz`` (key ``points``, optional ``normals``),
    binary and ascii ``.ply``, ``.pcd`` (ascii, binary, binary_compressed), ``.xyz`` text, JSON
    (``[[x, y, z], ...]`` or ``{"points": [...], "normals": [...]}``).
    Raises CloudError for unreadable content. The result is not yet validated: see ``validate_cloud``.
    """
    data = Path(source).read_bytes() if isinstance(source, str | Path) else bytes(source)
    if not data:
        raise CloudError("the cloud is empty (0 bytes)", "empty_cloud")
    try:
        return _sniffed(data)
    except CloudError:
        raise
    except (ValueError, KeyError, IndexError, TypeError, OverflowError, RecursionError, EOFError) as exc:
        # a header that contradicts itself (a count that is not a number, an unknown type, a missing
        # field, ...): the reader's own checks missed it; still the sender's data, never a server error
        raise CloudError(f"could not read the cloud: {type(exc).__name__}: {exc}"[:500],
                         "unreadable_cloud") from exc


def _sniffed(data: bytes) -> Cloud:
    if data[:3] == b"\xef\xbb\xbf":  # a UTF-8 byte order mark before text (.xyz, JSON, ascii PLY/PCD)
        data = data[3:]
    if data[:6] == b"\x93NUMPY":
        return _from_array(_load_npy(data))
    if data[:4] == b"PK\x03\x04":
        return _read_npz(data)
    if data[:3] == b"ply":
        return _read_ply(data)
    head = data[:4096].lstrip()
    if head[:1] in (b"[", b"{"):
        return _read_json(data)
    if re.match(rb"(#[^\n]*\n\s*)*(VERSION|FIELDS)\b", head):
        return _read_pcd(data)
    return _read_xyz(data)


def _load_npy(data: bytes) -> np.ndarray:
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:  # numpy raises several types for corrupt headers
        raise CloudError(f"could not read the .npy data: {exc}", "unreadable_cloud") from exc


def _from_array(array: np.ndarray, normals: np.ndarray | None = None) -> Cloud:
    if array.dtype.names:  # structured array, e.g. from a PCL export
        names = array.dtype.names
        if not {"x", "y", "z"} <= set(names):
            raise CloudError(f"structured array without x, y, z fields (has {names})", "invalid_cloud_shape")
        xyz = np.stack([array[c] for c in "xyz"], axis=-1)
        if {"normal_x", "normal_y", "normal_z"} <= set(names):
            normals = np.stack([array[f"normal_{c}"] for c in "xyz"], axis=-1)
        array = xyz
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise CloudError(f"the cloud must hold real numbers, got dtype {array.dtype}", "invalid_cloud_dtype")
    if array.ndim == 3 and array.shape[2] in (3, 6):  # an organised (H x W x 3) cloud, as depth cameras give
        array = array.reshape(-1, array.shape[2])
    if array.ndim != 2 or array.shape[1] not in (3, 6):
        raise CloudError(
            f"the cloud must be an N x 3 (xyz) or N x 6 (xyz + normals) array, got shape {array.shape}",
            "invalid_cloud_shape",
        )
    array = array.astype(np.float64)
    if array.shape[1] == 6:
        normals = array[:, 3:]
    return Cloud(np.ascontiguousarray(array[:, :3]), None if normals is None else np.asarray(normals, float))


def _read_npz(data: bytes) -> Cloud:
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:
        raise CloudError(f"could not read the .npz archive: {exc}", "unreadable_cloud") from exc
    if "points" not in archive.files:
        raise CloudError(f".npz archive needs a 'points' array; it has {archive.files}",
                         "invalid_cloud_shape")
    normals = archive["normals"] if "normals" in archive.files else None
    return _from_array(archive["points"], normals)


def _read_json(data: bytes) -> Cloud:
    try:
        obj = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CloudError(f"invalid JSON: {exc}", "unreadable_cloud") from exc
    normals = None
    if isinstance(obj, dict):
        if "points" not in obj:
            raise CloudError("a JSON cloud object needs a 'points' key", "invalid_cloud_shape")
        normals = obj.get("normals")
        obj = obj["points"]
    try:
        array = np.asarray(obj, dtype=np.float64)
        normals_array = None if normals is None else np.asarray(normals, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CloudError("JSON points must be a list of [x, y, z] numbers", "invalid_cloud_shape") from exc
    if normals_array is not None and normals_array.shape != array.shape:
        raise CloudError(
            f"normals must have the shape of points: {normals_array.shape} vs {array.shape}",
            "invalid_cloud_shape",
        )
    return _from_array(array, normals_array)


def _read_xyz(data: bytes) -> Cloud:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CloudError(
            "unrecognised cloud format: expected .npy, .npz, .ply, .pcd, .xyz text or JSON",
            "unsupported_format",
        ) from exc
    rows = [line.replace(",", " ").replace(";", " ").split() for line in text.splitlines()]
    rows = [r for r in rows if r and not r[0].startswith(("#", "//"))]
    if len(rows) > 1 and not _numeric(rows[0]) and _numeric(rows[1]):  # a CSV header such as "x,y,z"
        rows = rows[1:]
    try:
        values = [[float(v) for v in r] for r in rows]
    except ValueError as exc:
        raise CloudError(
            "unrecognised cloud format: expected .npy, .npz, .ply, .pcd, .xyz text or JSON",
            "unsupported_format",
        ) from exc
    if len({len(r) for r in values}) > 1:
        line = next(i for i, r in enumerate(values) if len(r) != len(values[0]))
        raise CloudError(f"an .xyz cloud needs the same count of numbers on each line (data row {line} has "
                         f"{len(values[line])}, the first {len(values[0])})", "invalid_cloud_shape")
    array = np.array(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] < 3:
        raise CloudError("an .xyz cloud needs at least 3 numbers per line, the same count on each line",
                         "invalid_cloud_shape")
    return _from_array(array[:, :6] if array.shape[1] >= 6 else array[:, :3])


def _numeric(row: list[str]) -> bool:
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(data: bytes) -> Cloud:
    """Vertices (and normals if present) of a PLY file; faces and other elements are skipped."""
    end = data.find(b"end_header")
    if end < 0:
        raise CloudError("PLY without 'end_header'", "unreadable_cloud")
    newline = data.find(b"\n", end)
    body_start = len(data) if newline < 0 else newline + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = next((h.split()[1] for h in header if h.startswith("format") and len(h.split()) > 1), None)
    elements: list[tuple[str, int, list[tuple[str, str, str | None]]]] = []
    for line in header:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "element":
            if len(parts) < 3 or not parts[2].isdigit():
                raise CloudError(f"PLY header line {line.strip()!r} needs 'element NAME COUNT'",
                                 "unreadable_cloud")
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property" and elements:
            if len(parts) < (5 if parts[1:2] == ["list"] else 3):
                raise CloudError(f"PLY header line {line.strip()!r} is incomplete", "unreadable_cloud")
            if parts[1] == "list":
                elements[-1][2].append((parts[4], parts[3], parts[2]))
            else:
                elements[-1][2].append((parts[2], parts[1], None))
    index = next((i for i, e in enumerate(elements) if e[0] == "vertex"), None)
    if index is None:
        raise CloudError("PLY without a 'vertex' element", "unreadable_cloud")
    before = elements[:index]  # e.g. a 'camera' element some scanners write first
    if any(p[2] is not None for e in before for p in e[2]):
        raise CloudError("PLY elements with list properties before 'vertex' are not supported",
                         "unsupported_format")
    _, count, props = elements[index]
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise CloudError(f"PLY vertices need x, y, z properties (has {names})", "invalid_cloud_shape")
    if any(p[2] is not None for p in props):
        raise CloudError("PLY vertex element with list properties is not supported", "unsupported_format")
    try:
        if fmt == "ascii":
            skip = sum(e[1] for e in before)
            lines = [ln for ln in data[body_start:].decode("ascii").splitlines() if ln.strip()]
            lines = lines[skip: skip + count]
            table = np.array([[float(v) for v in ln.split()[: len(props)]] for ln in lines],
                             dtype=np.float64).reshape(-1, len(props))
            column = {n: table[:, i] for i, n in enumerate(names)}
        elif fmt in ("binary_little_endian", "binary_big_endian"):
            order = "<" if fmt == "binary_little_endian" else ">"
            skip = sum(e[1] * np.dtype([(n, order + _PLY_TYPES[t]) for n, t, _ in e[2]]).itemsize
                       for e in before)
            dtype = np.dtype([(n, order + _PLY_TYPES[t]) for n, t, _ in props])
            table = np.frombuffer(data, dtype=dtype, count=count, offset=body_start + skip)
            column = {n: table[n].astype(np.float64) for n in names}
        else:
            raise CloudError(f"unknown PLY format {fmt!r}", "unreadable_cloud")
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise CloudError(f"PLY body does not match its header: {exc}", "unreadable_cloud") from exc
    if len(column["x"]) != count:
        raise CloudError("PLY body is shorter than its header says", "unreadable_cloud")
    points = np.stack([column[c] for c in "xyz"], axis=-1)
    normals = None
    if {"nx", "ny", "nz"} <= set(names):
        normals = np.stack([column[c] for c in ("nx", "ny", "nz")], axis=-1)
    return Cloud(points, normals)


def _read_pcd(data: bytes) -> Cloud:
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        nl = data.find(b"\n", offset)
        if nl < 0:
            raise CloudError("PCD header without a DATA line", "unreadable_cloud")
        line = data[offset:nl].decode("ascii", errors="replace").strip()
        offset = nl + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = int(header.get("POINTS", [0])[0]) or int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        mode = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as exc:
        raise CloudError(f"incomplete PCD header: {exc}", "unreadable_cloud") from exc
    if not {"x", "y", "z"} <= set(fields):
        raise CloudError(f"PCD needs x, y, z fields (has {fields})", "invalid_cloud_shape")
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise CloudError(f"PCD header: FIELDS, SIZE, TYPE and COUNT must have one entry per field "
                         f"({len(fields)}, {len(sizes)}, {len(types)}, {len(counts)})", "unreadable_cloud")
    kinds = {"F": "f", "I": "i", "U": "u"}
    bad = [f"{t}{s}" for t, s in zip(types, sizes, strict=True)
           if t.upper() not in kinds or s not in ((2, 4, 8) if t.upper() == "F" else (1, 2, 4, 8))]
    if bad or any(c < 1 for c in counts):
        raise CloudError(f"PCD header: unsupported TYPE/SIZE {', '.join(bad) or 'COUNT < 1'} (F 4/8, I or U "
                         "1/2/4/8)", "unreadable_cloud")
    types = [t.upper() for t in types]
    seen: dict[str, int] = {}
    for i, f in enumerate(fields):  # PCL repeats '_' for padding; a structured dtype needs unique names
        seen[f] = seen.get(f, 0) + 1
        if seen[f] > 1:
            fields[i] = f"{f}#{seen[f]}"
    dtype = np.dtype([(f, f"<{kinds[t]}{s}", (c,)) if c > 1 else (f, f"<{kinds[t]}{s}")
                      for f, s, t, c in zip(fields, sizes, types, counts, strict=True)])
    try:
        if mode == "ascii":
            rows = [ln.split() for ln in data[offset:].decode("ascii").splitlines() if ln.strip()][:n]
            table = np.array(rows, dtype=np.float64)
            flat = np.cumsum([0] + counts)
            column = {f: table[:, flat[i]] for i, f in enumerate(fields)}
        elif mode == "binary":
            table = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
            column = {f: table[f] for f in fields}
        elif mode == "binary_compressed":
            compressed, raw = np.frombuffer(data, dtype="<u4", count=2, offset=offset)
            expected = sum(s * c * n for s, c in zip(sizes, counts, strict=True))
            if int(raw) != expected:
                raise CloudError(f"binary_compressed PCD declares {int(raw)} bytes of data, its header's "
                                 f"{n} points need {expected}", "unreadable_cloud")
            payload = _lzf_decompress(data[offset + 8: offset + 8 + int(compressed)], expected)
            column, cursor = {}, 0
            for f, s, t, c in zip(fields, sizes, types, counts, strict=True):  # column-major layout
                width = s * c * n
                col = np.frombuffer(payload[cursor: cursor + width], dtype=f"<{kinds[t]}{s}")
                column[f] = col.reshape(n, c)[:, 0] if c > 1 else col
                cursor += width
        else:
            raise CloudError(f"unknown PCD DATA mode {mode!r}", "unreadable_cloud")
    except (ValueError, IndexError) as exc:
        raise CloudError(f"PCD body does not match its header: {exc}", "unreadable_cloud") from exc
    points = np.stack([np.asarray(column[c], np.float64) for c in "xyz"], axis=-1)
    normals = None
    if {"normal_x", "normal_y", "normal_z"} <= set(fields):
        normals = np.stack([np.asarray(column[f"normal_{c}"], np.float64) for c in "xyz"], axis=-1)
    return Cloud(points, normals)


def _lzf_decompress(src: bytes, size: int) -> bytes:
    """LZF, as PCL's binary_compressed uses it (no external dependency), into exactly ``size`` bytes: data
    that would decompress past them is corrupt (or a decompression bomb) and stops there."""
    corrupt = CloudError("corrupt LZF data in a binary_compressed PCD", "unreadable_cloud")
    out = bytearray()
    i = 0
    while i < len(src):
        ctrl = src[i]
        i += 1
        if ctrl < 32:
            out += src[i: i + ctrl + 1]
            i += ctrl + 1
        else:
            length = (ctrl >> 5) + 2
            if length == 9:
                length += src[i]
                i += 1
            distance = ((ctrl & 0x1F) << 8) + src[i] + 1
            i += 1
            if distance > len(out):
                raise corrupt
            start = len(out) - distance
            if distance < length:  # a reference closer than its length repeats what it has just written
                out += (out[start:] * -(-length // distance))[:length]
            else:
                out += out[start: start + length]
        if len(out) > size:
            raise corrupt
    if len(out) != size:
        raise corrupt
    return bytes(out)


