"""Meshes in: load any common format, turn a full cloud into a mesh, clean, and remesh to a working
resolution.

The working mesh is what the spectral step sees: one closed, connected surface of 2-5k vertices. It is built
as the outer sheet of an offset of the stored surface (the iso-surface at distance delta of its unsigned
distance field), so a handle modelled as a separate closed shell is joined to the body, tunnels narrower than
2 delta are closed, and inner walls stay (the cavity of a mug is outside the solid). Sparse barycentric maps
carry values between the stored vertices and the working vertices both ways. Arrays are float64 metres.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.spatial import cKDTree

from pipeline.cloud import Cloud, CloudError, validate_cloud
from pipeline.cloud_formats import read_cloud
from pipeline.errors import PipelineError
from pipeline.meshmap import barycentric_map, face_areas, mesh_area

MESH_FORMATS = ("obj", "ply", "stl", "off", "glb")


class MeshError(PipelineError):
    """A mesh that cannot be used; the message says what to fix. ``code`` is stable snake_case."""

    default_code = "invalid_mesh"


# ----------------------------------------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------------------------------------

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
    if ext in MESH_FORMATS:
        return ext
    raise MeshError("unrecognised mesh format; send .obj, .ply, .stl, .off or .glb",
                    "unsupported_mesh_format")


def _read(source: str | Path | bytes) -> bytes:
    data = Path(source).read_bytes() if isinstance(source, str | Path) else bytes(source)
    if not data:
        raise MeshError("the mesh file is empty (0 bytes)", "empty_mesh")
    return data


def _scale(units: str) -> float:
    if units not in ("m", "mm"):
        raise MeshError(f"units must be 'm' or 'mm', got {units!r}", "invalid_units")
    return 1e-3 if units == "mm" else 1.0


def load_mesh(source: str | Path | bytes, filename: str | None = None,
              units: str = "m") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 metres and faces (m, 3) int64 of a mesh file (path or bytes).

    Formats .obj .ply .stl .off .glb, sniffed by content (``filename`` helps). Raises MeshError with code in
    {empty_mesh, unsupported_mesh_format, unreadable_mesh, no_faces, non_finite_vertices, invalid_units}.
    """
    import trimesh

    scale = _scale(units)
    data = _read(source)
    kind = sniff_mesh_format(data, filename)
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


def mesh_from_cloud(points: np.ndarray, normals: np.ndarray | None = None,
                    depth: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface (open3d) of a full cloud: vertices (n, 3), faces (m, 3), outward-oriented.

    points: (N, 3) metres covering the whole object; normals: (N, 3) outward or None (estimated, then turned
    away from the centroid). Surface the Poisson solve invents far from any point (low density) is cut away.
    Raises MeshError ``incomplete_cloud`` when more than MAX_UNBACKED_AREA of the surface is out of the
    cloud's reach (unbacked_area): a partial view is not a reference.
    """
    import open3d as o3d

    points = np.asarray(points, float)
    tree = cKDTree(points)
    spacing = float(np.median(tree.query(points, k=2)[0][:, 1]))
    failed = MeshError("screened Poisson produced no surface from this cloud: a reference cloud must cover "
                       "the whole object from all sides (this one may be flat or one view)",
                       "reconstruction_failed")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    try:  # open3d's normal orientation raises on a flat cloud (Qhull: cocircular input)
        pcd.normals = o3d.utility.Vector3dVector(cloud_normals(pcd, spacing, normals))
        mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=depth)
    except RuntimeError as exc:
        raise failed from exc
    density = np.asarray(density)
    if len(density):
        mesh.remove_vertices_by_mask(density < np.quantile(density, 0.02))
    vertices, faces = np.asarray(mesh.vertices, float), np.asarray(mesh.triangles, np.int64)
    if len(faces) == 0:
        raise failed
    vertices, faces = clean_mesh(vertices, faces)
    share, reach = unbacked_area(tree, spacing, vertices, faces)
    if share > MAX_UNBACKED_AREA:
        raise MeshError(
            f"{100 * share:.0f} % of the surface made from this cloud lies more than {1000 * reach:.1f} mm "
            f"from every point: the cloud does not cover the object (a reference must be scanned from all "
            f"sides, not one view); if it does, send a denser cloud, its normals (N x 6) or a mesh",
            "incomplete_cloud", {"unbacked_area_fraction": round(share, 3), "reach_m": round(reach, 4)})
    return vertices, faces


def cloud_normals(pcd, spacing: float, normals: np.ndarray | None) -> np.ndarray:
    """Outward normals (N, 3) of a full cloud (pcd: its open3d cloud; spacing: its median nearest-neighbour
    distance, metres): the given normals (N, 3) when none is zero; else unit normals, each the given direction
    where non-zero and an estimate where zero.
    An estimate is turned to agree with the nearest given normal, or, with none given, oriented consistently
    over the cloud and away from its centroid."""
    import open3d as o3d

    points = np.asarray(pcd.points)
    given = np.zeros_like(points) if normals is None else np.asarray(normals, float)
    length = np.linalg.norm(given, axis=1)
    known = length > 1e-9
    if known.all():
        return given
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=6 * spacing, max_nn=30))
    estimated = np.asarray(pcd.normals).copy()
    if known.any():
        unit = given[known] / length[known, None]
        nearest = cKDTree(points[known]).query(points[~known])[1]
        flip = np.einsum("ni,ni->n", estimated[~known], unit[nearest]) < 0
        estimated[np.flatnonzero(~known)[flip]] *= -1
        estimated[known] = unit
        return estimated
    pcd.orient_normals_consistent_tangent_plane(12)
    estimated = np.asarray(pcd.normals).copy()
    if np.einsum("ni,ni->", estimated, points - points.mean(axis=0)) < 0:
        estimated = -estimated
    return estimated


# The share of a mesh made from a cloud that may lie out of the cloud's reach (unbacked_area). Measured on
# the dataset's 18 objects: full clouds of 3,000 or 20,000 points, with or without normals or 0.5 mm noise,
# at most 0.21; one depth view at least 0.10, at median 0.37 (only compact fruit and a block under 0.25,
# whose closed-over guess is near the truth anyway); a flat sponge without its bottom 0.43 (a balloon).
MAX_UNBACKED_AREA = 0.25


def unbacked_area(tree: cKDTree, spacing: float, vertices: np.ndarray,
                  faces: np.ndarray) -> tuple[float, float]:
    """The share of the mesh's area (faces by their centroids) further than ``reach`` from every point of
    the cloud it was made from (tree: its KD-tree; spacing: its median nearest-neighbour distance, metres),
    and reach (metres): three point spacings, at least 3 mm. That surface was invented by the Poisson solve:
    the side a partial scan did not see, or walls too thin for the cloud's spacing to tell apart when it
    came without normals."""
    reach = max(3.0 * spacing, 0.003)
    area = face_areas(vertices, faces)
    far = tree.query(vertices[faces].mean(axis=1), distance_upper_bound=reach)[0] > reach
    return float(area[far].sum() / max(area.sum(), 1e-30)), reach


# The size of an object a robot hand can grasp (bounding-box diagonal, metres): outside it the file's unit is
# almost surely wrong (millimetres read as metres, or the reverse), and the working mesh would be absurd.
MIN_OBJECT_SIZE, MAX_OBJECT_SIZE = 0.01, 3.0


def load_object(source: str | Path | bytes, filename: str | None = None,
                units: str = "m") -> tuple[np.ndarray, np.ndarray, str]:
    """A reference object from a mesh file or a full point cloud file: (vertices, faces, "mesh" | "cloud").

    Raises MeshError ``implausible_size`` when the object is not 1 cm to 3 m across (a unit mix-up).
    """
    data = _read(source)
    try:
        vertices, faces = load_mesh(data, filename, units)
        vertices, faces = clean_mesh(vertices, faces)
        _check_size(vertices, units)
        return vertices, faces, "mesh"
    except MeshError as exc:
        if exc.code not in ("no_faces", "unsupported_mesh_format"):
            raise
    try:
        cloud = read_cloud(data)
    except CloudError as exc:
        raise MeshError(f"neither a mesh nor a point cloud: {exc}", "unsupported_mesh_format") from exc
    try:
        cloud = validate_cloud(cloud)
    except CloudError as exc:  # a cloud, but not one to make a reference of: its own code and message
        raise MeshError(str(exc), exc.code, exc.details) from exc
    scale = _scale(units)
    cloud = Cloud(cloud.points * scale, cloud.normals)
    _check_size(cloud.points, units)
    return (*mesh_from_cloud(cloud.points, cloud.normals), "cloud")


def _check_size(vertices: np.ndarray, units: str) -> None:
    size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if not MIN_OBJECT_SIZE <= size <= MAX_OBJECT_SIZE:
        too_big = size > MAX_OBJECT_SIZE
        hint = "check the file's unit"
        if too_big and units == "m":
            hint = "if the file is in millimetres, give units 'mm' (form field units, or --units mm)"
        elif not too_big and units == "mm":
            hint = "if the file is in metres, give units 'm'"
        raise MeshError(f"the object is {size:.4g} m across (bounding-box diagonal); a reference must be "
                        f"{MIN_OBJECT_SIZE * 1000:g} mm to {MAX_OBJECT_SIZE:g} m: {hint}", "implausible_size",
                        {"size_m": size, "units": units})


# ----------------------------------------------------------------------------------------------------------
# cleaning
# ----------------------------------------------------------------------------------------------------------

MIN_FACES = 4  # a tetrahedron: the fewest faces that close a volume


def clean_mesh(vertices: np.ndarray, faces: np.ndarray,
               min_component_area: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Merge duplicate vertices, drop degenerate and duplicate faces, components with less than
    ``min_component_area`` of the total area (scan debris; a handle shell is far larger), unreferenced
    vertices.
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    mesh.merge_vertices(digits_vertex=9)
    mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
    mesh.update_faces(mesh.unique_faces())
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        total = mesh.area
        keep = [p for p in parts if p.area >= min_component_area * total]
        mesh = trimesh.util.concatenate(keep)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < MIN_FACES:
        raise MeshError(f"the mesh has {len(mesh.faces)} usable (non-degenerate, distinct) faces; a "
                        f"reference needs at least {MIN_FACES}: send the whole object's surface",
                        "degenerate_mesh", {"n_faces": len(mesh.faces), "min": MIN_FACES})
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


# ----------------------------------------------------------------------------------------------------------
# working mesh
# ----------------------------------------------------------------------------------------------------------

@dataclass
class WorkingMesh:
    """One closed, connected surface at working resolution, with maps to and from the stored mesh.

    vertices (W, 3), faces (G, 3); to_working: sparse (W, S) so values_w = to_working @ values_stored;
    to_stored: sparse (S, W) so values_stored = to_stored @ values_w. delta: the offset used (metres).
    """

    vertices: np.ndarray
    faces: np.ndarray
    to_working: sp.csr_matrix
    to_stored: sp.csr_matrix
    delta: float


def offset_surface(vertices: np.ndarray, faces: np.ndarray, spacing: float,
                   delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Outer sheet of {x : dist(x, surface) = delta}, by marching cubes on a grid of ``spacing`` metres.

    The outside is the part of {dist > delta} connected to the grid's border, so voids inside the solid and
    the inner sheet of the offset are not kept; the result is watertight and, for one object, connected.
    """
    from skimage.measure import marching_cubes

    from pipeline.meshmap import closest_points

    lo = vertices.min(axis=0) - 2 * delta - 2 * spacing
    hi = vertices.max(axis=0) + 2 * delta + 2 * spacing
    shape = np.ceil((hi - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # exact distances only near the surface; far grid points only need to know they are far
    tree = cKDTree(vertices)
    coarse, _ = tree.query(grid, distance_upper_bound=delta + 3 * spacing + _max_edge(vertices, faces))
    dist = np.full(len(grid), np.inf)
    near = np.isfinite(coarse)
    dist[near] = closest_points(vertices, faces, grid[near])[2]
    dist = dist.reshape(shape)
    free = dist > delta
    outside = _border_component(free)
    # morphological opening of the outside: passages narrower than ~2 (delta + 2 spacing) through the solid
    # (spurious scan tunnels) are filled, while real holes such as a mug's handle stay open
    ball = ndimage.generate_binary_structure(3, 1)
    eroded = _border_component(ndimage.binary_erosion(outside, ball, iterations=2, border_value=1))
    outside = ndimage.binary_dilation(eroded, ball, iterations=2) & outside
    phi = np.where(outside, np.minimum(dist, delta + 3 * spacing) - delta,
                   -np.abs(np.minimum(dist, delta + 3 * spacing) - delta))
    verts, tris, _, _ = marching_cubes(phi, level=0.0, spacing=(spacing,) * 3)
    return verts + lo, tris.astype(np.int64)  # skimage winds outward (towards rising phi)


def _border_component(mask: np.ndarray) -> np.ndarray:
    """The voxels of a boolean grid connected to its corner voxel (which lies outside the object)."""
    labels, _ = ndimage.label(mask)
    return mask & (labels == labels[0, 0, 0]) if mask[0, 0, 0] else np.zeros_like(mask)


def _max_edge(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max())


def decimate(vertices: np.ndarray, faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation (open3d) to about n_vertices, keeping the largest connected component."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    if len(vertices) > n_vertices:
        mesh = mesh.simplify_quadric_decimation(target_number_of_triangles=2 * n_vertices)
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    mesh.remove_unreferenced_vertices()
    clusters, counts, _ = mesh.cluster_connected_triangles()
    clusters = np.asarray(clusters)
    if len(counts) > 1:
        mesh.remove_triangles_by_mask(clusters != int(np.argmax(counts)))
        mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices, float), np.asarray(mesh.triangles, np.int64)


def working_mesh(vertices: np.ndarray, faces: np.ndarray, n_vertices: int = 3000,
                 delta: float | None = None) -> WorkingMesh:
    """Closed, connected working remesh of a stored mesh (vertices (S, 3), faces) with maps both ways.

    delta: offset in metres (default 2 % of the bounding-box diagonal, at least 2 mm): joins shells closer
    than 2 delta and closes tunnels narrower than that.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    delta = max(0.02 * diagonal, 2e-3) if delta is None else float(delta)
    area = mesh_area(vertices, faces)
    spacing = min(np.sqrt(area / (3.0 * n_vertices)), 0.8 * delta)
    ov, of = offset_surface(vertices, faces, spacing, delta)
    wv, wf = decimate(ov, of, n_vertices)
    return WorkingMesh(wv, wf, barycentric_map(vertices, faces, wv), barycentric_map(wv, wf, vertices), delta)
