"""A full point cloud made into a reference mesh: screened Poisson (open3d) on the cloud without its outliers,
the surface it invents away from the points cut off, turned outward.

Arrays are float64 metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from pipeline.meshmap import face_areas
from pipeline.shapes import MeshError, clean_mesh, signed_volume

# A point is an outlier when the mean distance to its k nearest neighbours is more than OUTLIER_RATIO times
# the median of its neighbours' own: stray points off the surface, while a cloud denser on one side than
# another (a scan that saw the top more) keeps its sparse side, whose neighbours are as sparse.
OUTLIER_NEIGHBOURS = 16
OUTLIER_RATIO = 3.0
# A Poisson component with less than this share of its area within reach of the cloud (unbacked_area) is
# a blob the solve grew around stray points or their random normals, not part of the object.
MIN_BACKED_SHARE = 0.5


def mesh_from_cloud(points: np.ndarray, normals: np.ndarray | None = None,
                    depth: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface (open3d) of a full cloud: vertices (n, 3), faces (m, 3), outward-oriented.

    points: (N, 3) metres covering the whole object; normals: (N, 3) outward or None (estimated, then turned
    away from the centroid). Outliers (outlier_mask) are dropped first; surface the Poisson solve invents
    far from any point (low density, or a component mostly out of the cloud's reach) is cut away; the result
    is turned outward (positive signed volume) whichever way the given normals pointed.
    Raises MeshError ``incomplete_cloud`` when more than MAX_UNBACKED_AREA of the surface is out of the
    cloud's reach (unbacked_area): a partial view is not a reference.
    """
    import open3d as o3d

    points = np.asarray(points, float)
    inlier = outlier_mask(points)
    points = points[inlier]
    normals = None if normals is None else np.asarray(normals, float)[inlier]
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
    if len(density):  # the least supported surface, unless points back it (as on a scan's sparser side)
        low = density < np.quantile(density, 0.02)
        mesh.remove_vertices_by_mask(low & beyond_local_reach(tree, points, np.asarray(mesh.vertices)))
    vertices, faces = np.asarray(mesh.vertices, float), np.asarray(mesh.triangles, np.int64)
    faces = faces[backed_components(tree, spacing, vertices, faces)]
    if len(faces) == 0:
        raise failed
    vertices, faces = clean_mesh(vertices, faces)
    if signed_volume(vertices, faces) < 0.0:  # normals given inward: Poisson's solid is the outside
        faces = faces[:, ::-1].copy()
    share, reach = unbacked_area(tree, spacing, vertices, faces)
    if share > MAX_UNBACKED_AREA:
        raise MeshError(
            f"{100 * share:.0f} % of the surface made from this cloud lies more than {1000 * reach:.1f} mm "
            f"from every point: the cloud does not cover the object (a reference must be scanned from all "
            f"sides, not one view); if it does, send a denser cloud, its normals (N x 6) or a mesh",
            "incomplete_cloud", {"unbacked_area_fraction": round(share, 3), "reach_m": round(reach, 4)})
    return vertices, faces


def outlier_mask(points: np.ndarray, k: int = OUTLIER_NEIGHBOURS, ratio: float = OUTLIER_RATIO) -> np.ndarray:
    """(N,) bool, True = keep: the points (N, 3) whose mean distance to their k nearest neighbours is at most
    ``ratio`` times the median of that distance over those neighbours (a density relative to the cloud
    around the point, not to the whole cloud)."""
    k = min(k, len(points) - 1)
    distance, neighbour = cKDTree(points).query(points, k=k + 1)
    mean = distance[:, 1:].mean(axis=1)
    return mean <= ratio * np.median(mean[neighbour[:, 1:]], axis=1)


def backed_components(tree: cKDTree, spacing: float, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: the faces (F, 3) of the connected components that have at least MIN_BACKED_SHARE of their
    area within reach (far_faces) of the cloud (tree: its KD-tree; spacing: its point spacing, metres)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return np.zeros(0, bool)
    # faces and vertices as one graph (face f is node f, vertex v node F + v): its components are the mesh's
    corner = np.repeat(np.arange(len(faces)), 3)
    n = len(faces) + len(vertices)
    graph = coo_matrix((np.ones(len(corner)), (corner, len(faces) + faces.ravel())), shape=(n, n))
    label = connected_components(graph, directed=False)[1][: len(faces)]
    area = face_areas(vertices, faces)
    near = ~far_faces(tree, spacing, vertices, faces)[0]
    backed = np.bincount(label, area * near) / np.maximum(np.bincount(label, area), 1e-30)
    return backed[label] >= MIN_BACKED_SHARE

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
    """The share of the mesh's area out of the cloud's reach (far_faces) and that reach (metres). That surface
    was invented by the Poisson solve: the side a partial scan did not see, or walls too thin for the cloud's
    spacing to tell apart when it came without normals."""
    far, reach = far_faces(tree, spacing, vertices, faces)
    area = face_areas(vertices, faces)
    return float(area[far].sum() / max(area.sum(), 1e-30)), reach


def far_faces(tree: cKDTree, spacing: float, vertices: np.ndarray,
              faces: np.ndarray) -> tuple[np.ndarray, float]:
    """(F,) bool: the faces (by their centroids) beyond cloud_reach of every point of the cloud they were made
    from (tree: its KD-tree; spacing: its median nearest-neighbour distance, metres), and that reach."""
    reach = float(cloud_reach(spacing))
    return tree.query(vertices[faces].mean(axis=1), distance_upper_bound=reach)[0] > reach, reach


def cloud_reach(spacing: float | np.ndarray) -> float | np.ndarray:
    """How far (metres) surface made from a cloud of ``spacing`` (metres, one or per point) may lie from its
    points and still be backed by them: three spacings, at least 3 mm."""
    return np.maximum(3.0 * np.asarray(spacing, float), 0.003)


def beyond_local_reach(tree: cKDTree, points: np.ndarray, query: np.ndarray) -> np.ndarray:
    """(Q,) bool: the query points (Q, 3) further from their nearest cloud point than cloud_reach of the
    spacing there (the mean nearest-neighbour distance over that point and its 8 nearest neighbours): a scan
    denser on one side (that saw the top more) backs its sparse side as far apart as its points are there.
    points (N, 3) metres; tree: their KD-tree."""
    distance, neighbour = tree.query(points, k=min(9, len(points)))
    local = distance[:, 1][neighbour].mean(axis=1) if len(points) > 1 else np.zeros(len(points))
    gap, nearest = tree.query(query)
    return gap > cloud_reach(local)[nearest]
