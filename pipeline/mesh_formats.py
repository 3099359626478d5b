"""Mesh files in: the format told by content before the name (.obj .ply .stl .off .glb), read with trimesh,
scaled from the file's unit to metres. The shapes made of them are in ``pipeline.shapes``."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pipeline.errors import PipelineError

MESH_FORMATS = ("obj", "ply", "stl", "off", "glb")


class MeshError(PipelineError):
    """A mesh that cannot be used; the message says what to fix. ``code`` is stable snake_case."""

    default_code = "invalid_mesh"


def sniff_mesh_format(data: bytes, filename: str | None = None) -> str:
    """The mesh format of some bytes: by content first, the file name's extension breaking ties."""
    head = data[:512].lstrip()
    if data[:4] == b"glTF":
        return "glb"
    if head[:3] == b"ply":
        return "ply"
    if head[:3] in (b"OFF", b"COF", b"NOF"):
        return "off"
    ext = Path(filename).suffix.lower().lstrip(".") if filename else ""
    if len(data) >= 84 and len(data) == 84 + 50 * int.from_bytes(data[80:84], "little"):
        return "stl"  # binary STL: the header's triangle count fixes the size exactly
    if head[:5].lower() == b"solid" and b"facet" in data[:4096]:
        return "stl"
    text = data[:4096].decode("ascii", errors="replace")
    if any(line.startswith(("v ", "f ", "vn ", "o ", "g ")) for line in text.splitlines()):
        return "obj"  # before the extension: an OBJ saved as .stl is still an OBJ
    if _binary_stl_count(data):
        return "stl"  # a binary STL whose header count is wrong (0, stale) or with bytes after its triangles
    if ext in MESH_FORMATS:
        return ext
    raise MeshError("unrecognised mesh format; send .obj, .ply, .stl, .off or .glb",
                    "unsupported_mesh_format")


def _binary_stl_count(data: bytes) -> int:
    """The number of 50-byte triangles a binary STL holds by its size (0 when it is not one): the header's
    count aside, which some writers leave 0 or stale. Told from other binary data by its records: finite
    coordinates and each stored normal of unit length or zero, as writers store them."""
    n = (len(data) - 84) // 50
    if n < 1:
        return 0
    record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", 9), ("attribute", "<u2")])
    records = np.frombuffer(data, record, count=n, offset=84)
    with np.errstate(all="ignore"):
        length = np.linalg.norm(records["normal"].astype(float), axis=1)
    corners = records["corners"]
    unit = (np.abs(length - 1) < 1e-3) | (length == 0)
    ok = np.isfinite(corners).all() and np.ptp(corners) > 0 and unit.all()
    return n if ok else 0


def read_source(source: str | Path | bytes) -> bytes:
    data = Path(source).read_bytes() if isinstance(source, str | Path) else bytes(source)
    if not data:
        raise MeshError("the mesh file is empty (0 bytes)", "empty_mesh")
    return data


# metres per unit of a file's coordinates
UNITS = {"m": 1.0, "cm": 0.01, "mm": 1e-3, "in": 0.0254}
UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches"}


def unit_scale(units: str) -> float:
    if units not in UNITS:
        raise MeshError(f"units must be one of {', '.join(map(repr, UNITS))}, got {units!r}", "invalid_units")
    return UNITS[units]


def load_mesh(source: str | Path | bytes, filename: str | None = None,
              units: str = "m") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 metres and faces (m, 3) int64 of a mesh file (path or bytes).

    Formats .obj .ply .stl .off .glb, sniffed by content (``filename`` helps). Raises MeshError with code in
    {empty_mesh, unsupported_mesh_format, unreadable_mesh, no_faces, non_finite_vertices, invalid_units}.
    """
    import trimesh

    scale = unit_scale(units)
    data = read_source(source)
    kind = sniff_mesh_format(data, filename)
    n = _binary_stl_count(data) if kind == "stl" else 0
    if n and (len(data) != 84 + 50 * n or int.from_bytes(data[80:84], "little") != n):
        data = data[:80] + n.to_bytes(4, "little") + data[84:84 + 50 * n]  # the count the size gives
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=kind, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for broken files
        raise MeshError(f"could not read the {kind} mesh: {exc}", "unreadable_mesh") from exc
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64).reshape(-1, 3)
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), float).reshape(-1, 3) * scale
    if len(faces) == 0:
        raise MeshError(f"the {kind} file has no faces (a point cloud?)", "no_faces",
                        {"n_vertices": len(vertices)})
    if not np.isfinite(vertices).all():
        raise MeshError("the mesh has NaN or infinite vertex coordinates", "non_finite_vertices")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError("faces index vertices that do not exist", "unreadable_mesh")
    return vertices, faces
