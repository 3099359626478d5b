"""Voxel grids on point clouds: one representative point per occupied voxel, and the voxel size that leaves
a given number of them. Arrays: points (N, 3) metres; a voxel is an edge length in metres."""

from __future__ import annotations

import numpy as np


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices (M,) of one representative point per voxel (the point nearest the voxel's centroid).

    points: (N, 3) metres; voxel: edge length in metres. Deterministic for a given input.
    """
    inverse, centroids = voxel_centroids(points, voxel)
    # Rounded to a nanometre: a sensor's pixel lattice puts several points at one distance from a voxel's
    # centroid, and those ties go to the earlier point, not to the rounding of the cloud's frame.
    d = np.round(np.linalg.norm(points - centroids[inverse], axis=1), 9)
    order = np.lexsort((d, inverse))
    first = np.ones(len(order), bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return np.sort(order[first])


def voxel_centroids(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """(voxel index of each point (N,), centroid of each occupied voxel (V, 3)) for points (N, 3) metres on a
    grid of ``voxel`` metres from the cloud's minimum corner; voxels in the order of their flat index."""
    origin = points.min(axis=0)
    keys = _voxel_keys(points, voxel, origin, points.max(axis=0) - origin)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    centroids = np.zeros((len(counts), 3))
    np.add.at(centroids, inverse, points)
    return inverse, centroids / counts[:, None]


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
