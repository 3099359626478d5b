"""Point clouds cleaned for the reconstruction: the table and flying pixels dropped, outliers removed, thinned
on a grid in the scene's frame, normals estimated or oriented (validation and the scene checks are in
``pipeline.cloud``).

All arrays are float64 metres unless stated.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from pipeline.baselines import Frame
from pipeline.cloud import MIN_POINTS, Cloud, check_scene, unit_plane, validate_cloud
from pipeline.voxels import voxel_downsample, voxel_for_count


def isolated_points(points: np.ndarray, radius_spacings: float = 4.0, min_neighbours: int = 3,
                    max_sample: int = 20000) -> np.ndarray:
    """(N,) bool, True where a point of the raw cloud (N, 3) has fewer than ``min_neighbours`` others within
    ``radius_spacings`` times the cloud's median point spacing: a depth sensor's flying pixels (a wrong depth
    at a pixel, or one mixing the object's depth edge with what lies behind it) land off the surface, alone.
    Judged before any thinning, which would keep them: a voxel grid keeps one point per occupied cell, so a
    few per cent of spikes scattered through the object's inside become a large share of a thinned cloud.
    The spacing is read at an evenly strided sample of at most ``max_sample`` points."""
    tree = cKDTree(points)
    sample = points[:: max(1, len(points) // max_sample)]
    radius = radius_spacings * float(np.median(tree.query(sample, k=2)[0][:, 1]))
    distance, _ = tree.query(points, k=min_neighbours + 1, distance_upper_bound=radius)
    return ~np.isfinite(distance[:, -1])


def remove_outliers(points: np.ndarray, k: int = 16, std_ratio: float = 2.5) -> np.ndarray:
    """Statistical outlier mask. points: (N, 3). Returns (N,) bool, True = keep.

    A point is an outlier when its mean distance to its k nearest neighbours exceeds the cloud's mean of that
    quantity by ``std_ratio`` standard deviations.
    """
    k = min(k, len(points) - 1)
    distances, _ = cKDTree(points).query(points, k=k + 1)
    mean_d = distances[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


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


def thin_in_scene(points: np.ndarray, target: int, plane: np.ndarray | None,
                  viewpoint: np.ndarray | None) -> np.ndarray:
    """Indices of about ``target`` of the points (N, 3), one per voxel of a grid laid out in the scene's
    frame (so the choice does not depend on the robot's frame)."""
    frame = scene_frame(points, plane, None if viewpoint is None else np.asarray(viewpoint, float))
    grid_points = points if frame is None else frame.to_canonical(points)
    return voxel_downsample(grid_points, voxel_for_count(grid_points, target))


def _take(points: np.ndarray, normals: np.ndarray | None,
          index: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    return points[index], None if normals is None else normals[index]


def scene_frame(points: np.ndarray, plane: np.ndarray | None, viewpoint: np.ndarray | None) -> Frame | None:
    """The frame the pipeline lays its grids out in, fixed by the scene and not by the robot's choice of
    frame: z along the table's unit normal, the table at z = 0, x the camera's horizontal viewing direction
    (the points' main horizontal axis without a camera, or with one overhead), the origin under the points'
    centroid. points (N, 3), plane (4,) with a unit normal, viewpoint (3,) or None, in the cloud's frame.
    The voxel grids, the GP's box and symmetry search and the planner's candidate grid follow its axes, so
    they turn with the scene. None without a table (up is unknown): the cloud's own frame is used."""
    if plane is None:
        return None
    up = plane[:3]
    centroid = points.mean(axis=0)
    flat = points - centroid
    flat -= np.outer(flat @ up, up)
    heading = np.zeros(3)
    if viewpoint is not None:
        heading = centroid - viewpoint
        heading -= (heading @ up) * up
    if np.linalg.norm(heading) < 1e-3:  # no camera, or one straight overhead
        heading = np.linalg.eigh(flat.T @ flat)[1][:, -1]
        heading *= 1.0 if ((flat @ heading) ** 3).sum() >= 0 else -1.0  # the longer tail decides the sign
    x = heading / np.linalg.norm(heading)
    R = np.stack([x, np.cross(up, x), up])
    origin = centroid - (centroid @ up + plane[3]) * up
    return Frame(R, -R @ origin)


def clean_cloud(cloud: Cloud, target_points: int = 600, viewpoint: np.ndarray | None = None,
                support_plane: np.ndarray | None = None, drop_flying_pixels: bool = False) -> Cloud:
    """Validated, outlier-free, downsampled cloud with outward normals.

    target_points: working size after voxel downsampling (the GPIS cost grows with it).
    support_plane: (4,) [nx, ny, nz, d], n pointing up; points on or below the table (within 3 mm, or its
    noise's band where the cloud shows the table: table_band) are dropped, since they belong to the table, not
    the object. drop_flying_pixels: the raw cloud's lone points (isolated_points) go first, for sensors that
    give spikes or mixed edge pixels; off by default, since a clean view loses 0.1-0.7 % of its points to it
    too.
    """
    points, normals = clean_points(cloud, target_points, viewpoint, support_plane, drop_flying_pixels)
    if normals is None:
        return Cloud(points, estimate_normals(points, viewpoint=viewpoint))
    length = np.linalg.norm(normals, axis=1)
    normals = normals / np.maximum(length, 1e-12)[:, None]
    if (length < 1e-9).any():  # zero normals in the input: estimate those
        normals[length < 1e-9] = estimate_normals(points, viewpoint=viewpoint)[length < 1e-9]
    # Given normals are trusted as outward unless a camera position says otherwise.
    return Cloud(points, normals if viewpoint is None else orient_normals(points, normals, viewpoint))


def clean_points(cloud: Cloud, target_points: int = 600, viewpoint: np.ndarray | None = None,
                 support_plane: np.ndarray | None = None,
                 drop_flying_pixels: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """clean_cloud's points (n, 3) and the given normals of those points (n, 3), or None when the cloud came
    without: what is left of the cloud before any normal is estimated or oriented."""
    points = validate_cloud(cloud).points
    normals = cloud.normals
    plane = unit_plane(support_plane)
    above = check_scene(points, plane)
    if above is not None:
        points = points[above]
        normals = None if normals is None else normals[above]
    if drop_flying_pixels:
        alone = isolated_points(points)
        if len(points) - alone.sum() >= MIN_POINTS:  # a cloud that sparse is left to the statistical test
            points, normals = _take(points, normals, np.flatnonzero(~alone))
    # Outliers are judged on a cloud thinned to a few times the working size: the same statistic, far less
    # neighbour search on dense sensor clouds.
    if len(points) > 4 * target_points:
        points, normals = _take(points, normals, thin_in_scene(points, 4 * target_points, plane, viewpoint))
    points, normals = _take(points, normals, np.flatnonzero(remove_outliers(points)))
    if len(points) > target_points:
        points, normals = _take(points, normals, thin_in_scene(points, target_points, plane, viewpoint))
    return points, normals
