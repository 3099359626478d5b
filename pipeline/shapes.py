"""Reference objects: a mesh file (read in ``pipeline.mesh_formats``) or a full cloud (made into a mesh in
``pipeline.shapes_cloud``), cleaned, checked, subdivided to the stored resolution, and remeshed to a working
one.

The working mesh is what the spectral step sees: one closed, connected surface of 2-5k vertices. It is built
as the outer sheet of an offset of the stored surface (the iso-surface at distance delta of its unsigned
distance field), so a handle modelled as a separate closed shell is joined to the body, tunnels narrower than
2 delta are closed, and inner walls stay (the cavity of a mug is outside the solid). Sparse barycentric maps
carry values between the stored vertices and the working vertices both ways. Arrays are float64 metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.spatial import cKDTree

from pipeline.cloud import OBJECT_GAP, Cloud, CloudError, gap_between, separate_objects, validate_cloud
from pipeline.cloud_formats import read_cloud
from pipeline.mesh_formats import (
    UNIT_NAMES,
    UNITS,
    MeshError,
    load_mesh,
    read_source,
    sniff_mesh_format,
    unit_scale,
)
from pipeline.meshmap import barycentric_map, edge_lengths, mesh_area, sample_surface
from pipeline.refine import subdivide_long_edges

# The size of an object a robot hand can grasp (bounding-box diagonal, metres): outside it the file's unit is
# almost surely wrong (millimetres read as metres, or the reverse), and the working mesh would be absurd.
MIN_OBJECT_SIZE, MAX_OBJECT_SIZE = 0.01, 3.0


def load_object(source: str | Path | bytes, filename: str | None = None,
                units: str = "m") -> tuple[np.ndarray, np.ndarray, str]:
    """A reference object from a mesh file or a full point cloud file: (vertices, faces, "mesh" | "cloud").

    Raises MeshError ``implausible_size`` when the object is not 1 cm to 3 m across (a unit mix-up), and
    ``several_objects`` when the file holds more than one (one_object).
    """
    from pipeline.shapes_cloud import mesh_from_cloud

    data = read_source(source)
    try:
        vertices, faces = load_mesh(data, filename, units)
        vertices, faces = clean_mesh(vertices, faces)
        _check_size(vertices, units)
        vertices, faces = one_object(vertices, faces)
        _check_size(vertices, units)  # again: dropped specks may have made its box seem larger
        refined = subdivide_long_edges(vertices, faces, max_edge_length(vertices, faces), MAX_STORED_VERTICES)
        return (*refined, "mesh")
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
    scale = unit_scale(units)
    cloud = Cloud(cloud.points * scale, cloud.normals)
    _check_size(cloud.points, units)
    vertices, faces = one_object(*mesh_from_cloud(cloud.points, cloud.normals))
    return vertices, faces, "cloud"


# A stored mesh's edges are at most MAX_EDGE (the dataset's meshes were subdivided to 4 mm), or this share of
# its bounding-box diagonal for a larger object: task values live on the stored vertices and are read
# linearly between them, and across a 100-face bottle a painted band was off by 0.155 on average. Within
# MAX_STORED_VERTICES (three times the dataset's largest mesh), which a large object's edges are lengthened
# to keep and where the refinement of a mesh of many slivers (a CAD cylinder of hundreds of sections) stops.
MAX_EDGE, MAX_EDGE_DIAGONALS, MAX_STORED_VERTICES = 0.004, 0.02, 100_000


def max_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """The longest edge (metres) a stored mesh (vertices (V, 3), faces (F, 3)) keeps: MAX_EDGE, or
    MAX_EDGE_DIAGONALS of its diagonal when longer, or what keeps about MAX_STORED_VERTICES (a mesh of
    equilateral faces of edge e has about area / (0.866 e^2) vertices)."""
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    budget = np.sqrt(mesh_area(vertices, faces) / (0.866 * MAX_STORED_VERTICES))
    return max(MAX_EDGE, MAX_EDGE_DIAGONALS * diagonal, float(budget))


# glTF is Y-up by its specification (2.0, 3.4 "Coordinate System and Units"); other formats have no rule, and
# most scanners and CAD tools write Z-up
GLTF_UP = (0.0, 1.0, 0.0)
DEFAULT_UP = (0.0, 0.0, 1.0)


def default_up(source: str | Path | bytes, filename: str | None = None) -> np.ndarray:
    """The up axis (3,) of an uploaded object whose client gave none: +Y for a glTF binary (.glb), else +Z."""
    try:
        kind = sniff_mesh_format(read_source(source), filename)
    except MeshError:  # a cloud, or nothing readable: load_object says which
        kind = None
    return np.array(GLTF_UP if kind == "glb" else DEFAULT_UP)


def _check_size(vertices: np.ndarray, units: str) -> None:
    size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if not MIN_OBJECT_SIZE <= size <= MAX_OBJECT_SIZE:
        raise MeshError(f"the object is {size:.4g} m across (bounding-box diagonal); a reference must be "
                        f"{MIN_OBJECT_SIZE * 1000:g} mm to {MAX_OBJECT_SIZE:g} m: {_units_hint(size, units)}",
                        "implausible_size", {"size_m": size, "units": units})


def _units_hint(size: float, units: str) -> str:
    """What to send instead of ``units`` for an object ``size`` metres across read in them: each other unit
    that makes the size plausible, the one nearest a hand-held object's size (20 cm, on a log scale) first."""
    fits = {u: size * UNITS[u] / UNITS[units] for u in UNITS if u != units}
    fits = {u: s for u, s in fits.items() if MIN_OBJECT_SIZE <= s <= MAX_OBJECT_SIZE}
    if not fits:
        return "no unit makes it plausible: check the file's scale"
    order = sorted(fits, key=lambda u: abs(np.log(fits[u] / 0.2)))
    return "; ".join(f"if the file is in {UNIT_NAMES[u]}, give units '{u}' ({fits[u]:.3g} m across then)"
                     for u in order) + " (form field units, or --units)"


# A part of the surface holding at least this share of its area is part of the object: OBJECT_GAP or more
# from the rest it is a second object (one_object), nearer it is kept in the working mesh, bridged to the
# body when the offset leaves it apart (a handle modelled a centimetre or two off it). Smaller parts are
# specks: dropped on upload when OBJECT_GAP or more away (they would stretch the object's bounding box), and
# left out of the working mesh when the offset leaves them apart.
MIN_PART_SHARE = 0.01


def one_object(vertices: np.ndarray, faces: np.ndarray,
               n_samples: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """The surface (vertices (V, 3) metres, faces (F, 3)) without its far specks: the connected components
    with no point within OBJECT_GAP of the largest part. Vertices and faces that stay keep their order.

    Raises MeshError ``several_objects`` when the surface falls into groups at least OBJECT_GAP apart
    (pipeline.cloud.separate_objects on points sampled by area) of which the second holds MIN_PART_SHARE of
    the area: the working mesh keeps one connected surface, so the others would be dropped or bridged to
    the first. A handle modelled as its own shell off the body passes.
    """
    import trimesh

    points, face, _ = sample_surface(vertices, faces, n_samples)
    groups = separate_objects(points, OBJECT_GAP, MIN_PART_SHARE)
    if len(groups) >= 2:
        apart = gap_between(points, groups[0], groups[1])
        shares = [round(len(g) / len(points), 3) for g in groups]
        percent = ", ".join(f"{100 * a:.0f}" for a in shares)
        raise MeshError(f"the file holds {len(shares)} separate objects ({percent} % of the surface; the two "
                        f"largest {100 * apart:.1f} cm apart): send one object per file (delete the others, "
                        "or export one node of a scene that places a mesh more than once)",
                        "several_objects", {"area_fraction_per_object": shares, "gap_m": apart})
    near = cKDTree(points[groups[0]]).query(points)[0] < OBJECT_GAP
    if near.all():  # no far speck: the components need not be labelled
        return vertices, faces
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    component = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(faces))
    sampled = np.zeros(component.max() + 1, bool)
    sampled[component[face]] = True
    kept = np.zeros_like(sampled)
    kept[component[face[near]]] = True
    keep = kept[component] | ~sampled[component]  # a component too small to be sampled is no speck to drop
    if keep.all():
        return vertices, faces
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


# ----------------------------------------------------------------------------------------------------------
# cleaning
# ----------------------------------------------------------------------------------------------------------

MIN_FACES = 4  # a tetrahedron: the fewest faces that close a volume
# metres: distinct vertices closer than this are one (weld), unless that would join two ends of an edge:
# copies an exporter wrote per patch or per triangle, rounded or jittered (1e-8 to 1e-6 m on a mug: the
# copies up to 7e-6 m apart), join, so the pieces count as one component. Real surfaces keep theirs: the
# dataset's closest distinct unjoined vertices are 14 um apart, a lid can rest 20 um above its box, and a
# long cylinder's rim vertices can lie 16 um apart. Absolute, not a share of the size: a large object's
# surfaces are no nearer to touching.
WELD_DISTANCE = 1e-5


def clean_mesh(vertices: np.ndarray, faces: np.ndarray,
               min_component_area: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Weld copies of vertices (exact, or within WELD_DISTANCE), drop degenerate and duplicate faces,
    components with less than ``min_component_area`` of the total area (scan debris; a handle shell is far
    larger), unreferenced vertices. Vertices and faces that stay keep the file's order.
    """
    import trimesh

    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    mesh = trimesh.Trimesh(vertices, weld(vertices, faces, WELD_DISTANCE), process=False)
    mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
    mesh.update_faces(mesh.unique_faces())
    label = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(mesh.faces))
    area = np.bincount(label, mesh.area_faces)
    mesh.update_faces(area[label] >= min_component_area * area.sum())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < MIN_FACES:
        raise MeshError(f"the mesh has {len(mesh.faces)} usable (non-degenerate, distinct) faces; a "
                        f"reference needs at least {MIN_FACES}: send the whole object's surface",
                        "degenerate_mesh", {"n_faces": len(mesh.faces), "min": MIN_FACES})
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def weld(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> np.ndarray:
    """faces (F, 3) re-indexed so that copies of a vertex share one index, the first of them in the file's
    order: exact copies (vertices (V, 3)), and distinct points joined by a chain of pairs closer than
    ``tolerance`` metres, unless that chain holds both ends of an edge (welding would collapse it: such
    points stay apart). Pairs are sought among distinct points only, so a vertex an STL repeats for each of
    its thousands of faces costs one point, not the square of its copies."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    unique, exact = np.unique(vertices, axis=0, return_inverse=True)
    exact = exact.ravel()
    n = len(unique)
    pairs = cKDTree(unique).query_pairs(tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    ends = exact[np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])]
    collapsing = (group[ends[:, 0]] == group[ends[:, 1]]) & (ends[:, 0] != ends[:, 1])
    group = np.where(np.isin(group, group[ends[collapsing, 0]]), n + np.arange(n), group)
    label = group[exact]
    first = np.full(label.max() + 1, len(vertices))
    np.minimum.at(first, label, np.arange(len(vertices)))
    return first[label][faces]


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume (m^3) of a mesh (vertices (V, 3), faces (F, 3)): positive when a closed mesh's faces
    wind outward (counter-clockwise seen from outside)."""
    tri = vertices[faces]
    return float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0)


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
    the inner sheet of the offset are not kept. Parts of the surface the offset leaves apart (more than
    2 delta from the rest, and MIN_PART_SHARE of the area or more) are joined by a strut of radius delta
    between their nearest points, so the result is watertight and, for one object, connected.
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
    reach = delta + 3 * spacing + edge_lengths(vertices, faces).max()
    coarse, _ = tree.query(grid, distance_upper_bound=reach)
    dist = np.full(len(grid), np.inf)
    near = np.isfinite(coarse)
    dist[near] = closest_points(vertices, faces, grid[near])[2]
    outside = _opened_outside(dist.reshape(shape), delta)
    samples = sample_surface(vertices, faces, 20_000)[0]
    cell = tuple(np.clip(np.rint((samples - lo) / spacing).astype(int), 0, shape - 1).T)
    part = ndimage.label(~outside)[0][cell]
    struts = part_bridges(samples[part > 0], part[part > 0])
    if struts:
        for a, b in struts:
            dist = np.minimum(dist, segment_distance(grid, a, b))
        outside = _opened_outside(dist.reshape(shape), delta)
    dist = np.minimum(dist.reshape(shape), delta + 3 * spacing) - delta
    phi = np.where(outside, dist, -np.abs(dist))
    verts, tris, _, _ = marching_cubes(phi, level=0.0, spacing=(spacing,) * 3)
    return verts + lo, tris.astype(np.int64)  # skimage winds outward (towards rising phi)


def _opened_outside(dist: np.ndarray, delta: float) -> np.ndarray:
    """The grid's outside: voxels further than delta from the surface (dist: a 3-D grid, metres) connected to
    its border, after a morphological opening: passages narrower than ~2 (delta + 2 spacing) through the
    solid (spurious scan tunnels) are filled, while real holes such as a mug's handle stay open."""
    outside = _border_component(dist > delta)
    ball = ndimage.generate_binary_structure(3, 1)
    eroded = _border_component(ndimage.binary_erosion(outside, ball, iterations=2, border_value=1))
    return ndimage.binary_dilation(eroded, ball, iterations=2) & outside


def part_bridges(samples: np.ndarray, part: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Segments (a, b), each (3,) metres, that join every part of a surface holding MIN_PART_SHARE of its
    samples (points (N, 3) uniform by area; part (N,): the solid component each lies in) to the largest
    part: each in turn, nearest first, from its point nearest to what is joined already (a minimum
    spanning tree over the parts, in their nearest points)."""
    labels, counts = np.unique(part, return_counts=True)
    kept = labels[counts >= MIN_PART_SHARE * len(part)]
    main = labels[np.argmax(counts)]
    joined = samples[part == main]
    pending = [samples[part == label] for label in kept if label != main]
    struts = []
    while pending:
        tree = cKDTree(joined)
        nearest = [tree.query(points) for points in pending]
        k = int(np.argmin([d.min() for d, _ in nearest]))
        i = int(np.argmin(nearest[k][0]))
        struts.append((pending[k][i], joined[nearest[k][1][i]]))
        joined = np.vstack([joined, pending.pop(k)])
    return struts


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) metres from each point (N, 3) to the segment from a to b (3,)."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-24), 0.0, 1.0)
    return np.linalg.norm(points - a - t[:, None] * ab, axis=1)


def _border_component(mask: np.ndarray) -> np.ndarray:
    """The voxels of a boolean grid connected to its corner voxel (which lies outside the object)."""
    labels, _ = ndimage.label(mask)
    return mask & (labels == labels[0, 0, 0]) if mask[0, 0, 0] else np.zeros_like(mask)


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
