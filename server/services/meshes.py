"""Reference meshes: ingestion through the pipeline's readers, the metadata API.md reports, exports."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import trimesh

from db.arrays import from_npy, to_npy
from db.models import RefObject
from server.errors import ApiError, from_pipeline


def parse_up(text: str) -> np.ndarray:
    """``"0,0,1"`` -> unit (3,) vector; 422 unless three finite numbers, not all zero."""
    from pipeline.cloud import unit_vector

    try:
        up = np.array([float(v) for v in text.replace(" ", "").split(",")], float)
    except ValueError:
        up = np.zeros(0)
    if up.shape != (3,) or not np.isfinite(up).all() or np.abs(up).max() < 1e-9:
        raise ApiError(422, "invalid_up", "up must be three numbers such as '0,0,1' (the object's up axis)",
                       {"up": text[:100]})
    return unit_vector(up)


def default_up(data: bytes, filename: str | None) -> np.ndarray:
    """The up axis (3,) of an upload that names none: +Y for a glTF (Y-up by its specification), else +Z."""
    from pipeline.shapes import default_up

    return default_up(data, filename)


def ingest(data: bytes, filename: str | None, units: str) -> tuple[np.ndarray, np.ndarray, str]:
    """An uploaded mesh or full cloud as (vertices (V, 3) float64 m, faces (F, 3) int64, "mesh" | "cloud")."""
    from pipeline.cloud import CloudError
    from pipeline.shapes import MeshError, load_object

    if not data:
        raise ApiError(422, "empty_file", "the uploaded file is empty")
    try:
        vertices, faces, source = load_object(data, filename=filename, units=units)
    except (MeshError, CloudError) as exc:
        raise from_pipeline(exc) from exc
    vertices = np.ascontiguousarray(vertices, np.float64)
    faces = np.ascontiguousarray(faces, np.int64)
    if len(faces) == 0 or not np.isfinite(vertices).all():
        raise ApiError(422, "invalid_mesh", "the object has no faces or non-finite vertices")
    return vertices, faces, source


def mesh_hash(vertices: np.ndarray, faces: np.ndarray, up: np.ndarray) -> str:
    """Identity of a reference for the precomputation cache: the mesh and its up axis."""
    digest = hashlib.sha256()
    for array in (np.asarray(vertices, "<f8"), np.asarray(faces, "<i8"), np.asarray(up, "<f8")):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def new_object(name: str, category: str, vertices: np.ndarray, faces: np.ndarray, up: np.ndarray,
               source: str, filename: str) -> RefObject:
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return RefObject(
        name=name, category=category, source=source, filename=filename.replace("\x00", "")[:300],
        up=up.tolist(),
        vertices=to_npy(vertices), faces=to_npy(faces), mesh_hash=mesh_hash(vertices, faces, up),
        n_vertices=len(vertices), n_faces=len(faces), bbox_min=vertices.min(axis=0).tolist(),
        bbox_max=vertices.max(axis=0).tolist(), area=float(mesh.area), watertight=bool(mesh.is_watertight),
    )


def mesh_arrays(obj: RefObject) -> tuple[np.ndarray, np.ndarray]:
    """The stored mesh: vertices (V, 3) float64 metres, faces (F, 3) int64."""
    return from_npy(obj.vertices, "f", (None, 3)), from_npy(obj.faces, "i", (None, 3))


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,) area attributed to each vertex: a third of each adjacent triangle's area (m^2)."""
    from pipeline.meshmap import face_areas

    area = face_areas(vertices, faces)
    out = np.zeros(len(vertices))
    np.add.at(out, faces.ravel(), np.repeat(area / 3.0, 3))
    return out


def export(vertices: np.ndarray, faces: np.ndarray, fmt: str) -> tuple[bytes, str]:
    """The mesh as (bytes, media type) in ``ply`` (binary), ``obj`` or ``json``; vertex order is kept."""
    if fmt == "json":
        body = {"vertices": vertices.tolist(), "faces": faces.tolist()}
        return json.dumps(body, separators=(",", ":")).encode(), "application/json"
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if fmt == "ply":
        return mesh.export(file_type="ply", encoding="binary"), "application/octet-stream"
    text = mesh.export(file_type="obj", include_normals=False, include_texture=False)
    return text.encode(), "text/plain"
