"""Point clouds in: read any common format (sniffed by content), validate, clean.

All arrays are float64 metres unless stated. A cloud is ``points`` (N, 3), optionally with ``normals`` (N, 3).
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from pipeline.errors import PipelineError

MIN_POINTS = 50
MAX_POINTS = 200_000


class CloudError(PipelineError):
    """A cloud that cannot be used; the message says what to fix. ``code`` is a stable snake_case name."""

    default_code = "invalid_cloud"


@dataclass(frozen=True)
class Cloud:
    """points: (N, 3) float64 metres; normals: (N, 3) unit vectors or None."""

    points: np.ndarray
    normals: np.ndarray | None = None


# ----------------------------------------------------------------------------------------------------------
# readers
# ----------------------------------------------------------------------------------------------------------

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
    if not np.issubdtype(array.dtype, np.number):
        raise CloudError(f"the cloud must hold numbers, got dtype {array.dtype}", "invalid_cloud_dtype")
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
    rows = [line.replace(",", " ").split() for line in text.splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("#")]
    try:
        array = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise CloudError(
            "unrecognised cloud format: expected .npy, .npz, .ply, .pcd, .xyz text or JSON",
            "unsupported_format",
        ) from exc
    if array.ndim != 2 or array.shape[1] < 3:
        raise CloudError("an .xyz cloud needs at least 3 numbers per line, the same count on each line",
                         "invalid_cloud_shape")
    return _from_array(array[:, :6] if array.shape[1] >= 6 else array[:, :3])


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(data: bytes) -> Cloud:
    """Vertices (and normals if present) of a PLY file; faces, if any, are ignored here."""
    end = data.find(b"end_header")
    if end < 0:
        raise CloudError("PLY without 'end_header'", "unreadable_cloud")
    body_start = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = next((h.split()[1] for h in header if h.startswith("format")), None)
    elements: list[tuple[str, int, list[tuple[str, str, str | None]]]] = []
    for line in header:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property" and elements:
            if parts[1] == "list":
                elements[-1][2].append((parts[4], parts[3], parts[2]))
            else:
                elements[-1][2].append((parts[2], parts[1], None))
    if not elements or elements[0][0] != "vertex":
        raise CloudError("PLY must start with a 'vertex' element", "unreadable_cloud")
    _, count, props = elements[0]
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise CloudError(f"PLY vertices need x, y, z properties (has {names})", "invalid_cloud_shape")
    if any(p[2] is not None for p in props):
        raise CloudError("PLY vertex element with list properties is not supported", "unsupported_format")
    try:
        if fmt == "ascii":
            lines = data[body_start:].decode("ascii").split("\n")[:count]
            table = np.array([[float(v) for v in ln.split()[: len(props)]] for ln in lines], dtype=np.float64)
            column = {n: table[:, i] for i, n in enumerate(names)}
        elif fmt in ("binary_little_endian", "binary_big_endian"):
            order = "<" if fmt == "binary_little_endian" else ">"
            dtype = np.dtype([(n, order + _PLY_TYPES[t]) for n, t, _ in props])
            table = np.frombuffer(data, dtype=dtype, count=count, offset=body_start)
            column = {n: table[n].astype(np.float64) for n in names}
        else:
            raise CloudError(f"unknown PLY format {fmt!r}", "unreadable_cloud")
    except (ValueError, KeyError, IndexError) as exc:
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
    kinds = {"F": "f", "I": "i", "U": "u"}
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
            payload = _lzf_decompress(data[offset + 8: offset + 8 + int(compressed)], int(raw))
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
    """LZF, as PCL's binary_compressed uses it (no external dependency)."""
    out = bytearray()
    i = 0
    while i < len(src):
        ctrl = src[i]
        i += 1
        if ctrl < 32:
            out += src[i: i + ctrl + 1]
            i += ctrl + 1
        else:
            length = ctrl >> 5
            if length == 7:
                length += src[i]
                i += 1
            ref = len(out) - ((ctrl & 0x1F) << 8) - src[i] - 1
            i += 1
            if ref < 0:
                raise CloudError("corrupt LZF data in a binary_compressed PCD", "unreadable_cloud")
            for _ in range(length + 2):
                out.append(out[ref])
                ref += 1
    if len(out) != size:
        raise CloudError("corrupt LZF data in a binary_compressed PCD", "unreadable_cloud")
    return bytes(out)


# ----------------------------------------------------------------------------------------------------------
# validation and cleaning
# ----------------------------------------------------------------------------------------------------------

def validate_cloud(cloud: Cloud) -> Cloud:
    """Check that a cloud can be reconstructed: finite, 50 to 200,000 points, spread in at least 2-D.

    Raises CloudError with ``code`` in {too_few_points, too_many_points, non_finite_points, degenerate_cloud,
    invalid_cloud_shape}.
    """
    points = cloud.points
    if points.ndim != 2 or points.shape[1] != 3:
        raise CloudError(f"points must be N x 3, got {points.shape}", "invalid_cloud_shape")
    n = len(points)
    if n < MIN_POINTS:
        raise CloudError(f"the cloud has {n} points; send at least {MIN_POINTS}", "too_few_points",
                         {"n_points": n, "min": MIN_POINTS})
    if n > MAX_POINTS:
        raise CloudError(f"the cloud has {n} points; send at most {MAX_POINTS} (downsample it first)",
                         "too_many_points", {"n_points": n, "max": MAX_POINTS})
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CloudError(f"{int(bad.sum())} points are NaN or infinite (first at index {first}); drop them",
                         "non_finite_points", {"index": first, "count": int(bad.sum())})
    if cloud.normals is not None:
        if cloud.normals.shape != points.shape:
            raise CloudError(f"normals must be N x 3 like points, got {cloud.normals.shape}",
                             "invalid_cloud_shape")
        if not np.isfinite(cloud.normals).all():
            raise CloudError("normals contain NaN or infinite values", "non_finite_points")
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if spread[0] < 1e-6 or spread[1] < 1e-3 * spread[0]:
        raise CloudError("all points lie on a line (or one spot): the cloud does not show a surface",
                         "degenerate_cloud")
    return cloud


def remove_outliers(points: np.ndarray, k: int = 16, std_ratio: float = 2.5) -> np.ndarray:
    """Statistical outlier mask. points: (N, 3). Returns (N,) bool, True = keep.

    A point is an outlier when its mean distance to its k nearest neighbours exceeds the cloud's mean of that
    quantity by ``std_ratio`` standard deviations.
    """
    k = min(k, len(points) - 1)
    distances, _ = cKDTree(points).query(points, k=k + 1)
    mean_d = distances[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices (M,) of one representative point per voxel (the point nearest the voxel's centroid).

    points: (N, 3) metres; voxel: edge length in metres. Deterministic for a given input.
    """
    origin = points.min(axis=0)
    keys = _voxel_keys(points, voxel, origin, points.max(axis=0) - origin)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    centroids = np.zeros((len(counts), 3))
    np.add.at(centroids, inverse, points)
    centroids /= counts[:, None]
    d = np.linalg.norm(points - centroids[inverse], axis=1)
    order = np.lexsort((d, inverse))
    first = np.ones(len(order), bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return np.sort(order[first])


def _voxel_keys(points: np.ndarray, voxel: float, origin: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """One int64 per point (N,) naming its voxel: a flat index, so np.unique sorts scalars, not rows.
    origin, extent: (3,) the cloud's minimum corner and size, computed once by the caller."""
    dims = np.floor(extent / voxel).astype(np.int64) + 1
    cells = ((points - origin) * (1.0 / voxel)).astype(np.int64)
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def voxel_for_count(points: np.ndarray, target: int) -> float:
    """The voxel size (metres) that leaves about ``target`` points of a surface cloud (N, 3)."""
    origin = points.min(axis=0)
    extent = points.max(axis=0) - origin
    lo, hi = 1e-4, float(extent.max()) or 1.0
    for _ in range(18):  # bisection on a log scale; the count falls monotonically with the voxel size
        mid = np.sqrt(lo * hi)
        count = len(np.unique(_voxel_keys(points, mid, origin, extent)))
        lo, hi = (mid, hi) if count > target else (lo, mid)
    return float(hi)


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (N, 3) by local PCA, oriented towards ``viewpoint`` (3,) if given, else away from the
    centroid.

    points: (N, 3) metres.
    """
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    neighbours = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", neighbours, neighbours)
    _, vecs = np.linalg.eigh(cov)
    return orient_normals(points, vecs[:, :, 0], viewpoint)


def orient_normals(points: np.ndarray, normals: np.ndarray,
                   viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Normals (N, 3) flipped to face ``viewpoint`` (3,) if given (every surface a camera sees faces it),
    else away from the centroid of points (N, 3)."""
    if viewpoint is not None:
        flip = np.einsum("ni,ni->n", normals, np.asarray(viewpoint, float) - points) < 0
    else:
        flip = np.einsum("ni,ni->n", normals, points - points.mean(axis=0)) < 0
    normals = normals.copy()
    normals[flip] *= -1
    return normals


def _take(points: np.ndarray, normals: np.ndarray | None,
          index: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    return points[index], None if normals is None else normals[index]


def clean_cloud(cloud: Cloud, target_points: int = 600, viewpoint: np.ndarray | None = None,
                support_plane: np.ndarray | None = None) -> Cloud:
    """Validated, outlier-free, downsampled cloud with outward normals.

    target_points: working size after voxel downsampling (the GPIS cost grows with it).
    support_plane: (4,) [nx, ny, nz, d], n pointing up; points on or below the table (within 3 mm) are
    dropped, since they belong to the table, not the object.
    """
    points = validate_cloud(cloud).points
    normals = cloud.normals
    if support_plane is not None:
        plane = np.asarray(support_plane, float)
        plane = plane / np.linalg.norm(plane[:3])
        above = points @ plane[:3] + plane[3] > 3e-3
        points = points[above]
        normals = None if normals is None else normals[above]
        if len(points) < MIN_POINTS:
            raise CloudError(
                f"only {len(points)} points lie above the support plane; "
                "check support_plane's sign and offset",
                "too_few_points", {"n_points": int(len(points))},
            )
    # Outliers are judged on a cloud thinned to a few times the working size: the same statistic, far less
    # neighbour search on dense sensor clouds.
    if len(points) > 4 * target_points:
        thin = voxel_downsample(points, voxel_for_count(points, 4 * target_points))
        points, normals = _take(points, normals, thin)
    points, normals = _take(points, normals, np.flatnonzero(remove_outliers(points)))
    if len(points) > target_points:
        chosen = voxel_downsample(points, voxel_for_count(points, target_points))
        points, normals = _take(points, normals, chosen)
    if normals is None:
        return Cloud(points, estimate_normals(points, viewpoint=viewpoint))
    length = np.linalg.norm(normals, axis=1)
    normals = normals / np.maximum(length, 1e-12)[:, None]
    if (length < 1e-9).any():  # zero normals in the input: estimate those
        normals[length < 1e-9] = estimate_normals(points, viewpoint=viewpoint)[length < 1e-9]
    # Given normals are trusted as outward unless a camera position says otherwise.
    return Cloud(points, normals if viewpoint is None else orient_normals(points, normals, viewpoint))
