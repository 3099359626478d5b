"""The geometry of LoCoMo's contact pairs (pipeline.locomo): zero-moment shift and contact likelihood,
candidate thinning, antipodal pairs within the stroke, approach rotations about a closing axis, and the cells
and near-duplicate test the planner ranks and suppresses with. Poses use the API.md grasp frame (x approach,
y closing, z = x × y). Metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# ----------------------------------------------------------------------------------------------------------
# contact quality
# ----------------------------------------------------------------------------------------------------------

def zero_moment_shift(surface: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """z_i = mean of the surface points within ``radius`` of centre i, minus centre i. (K, 3).

    surface: (M, 3) points sampling the object's surface; centres: (K, 3). A flat patch gives z = 0; curvature
    shifts the mean along the normal, an edge or a thin part shifts it sideways.
    """
    neighbours = cKDTree(surface).query_ball_point(centres, radius)
    counts = np.fromiter((len(n) for n in neighbours), np.int64, len(centres))
    flat = np.fromiter((i for n in neighbours for i in n), np.int64, int(counts.sum()))
    owner = np.repeat(np.arange(len(centres)), counts)
    sums = np.stack([np.bincount(owner, surface[flat, a], len(centres)) for a in range(3)], axis=1)
    means = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], centres)
    return means - centres


def contact_likelihood(shift: np.ndarray, sigma: float) -> np.ndarray:
    """l_i = exp(-|z_i|^2 / 2 sigma^2), (K,) in (0, 1], for zero-moment shifts (K, 3)."""
    return np.exp(-np.einsum("ki,ki->k", shift, shift) / (2.0 * sigma**2))


# ----------------------------------------------------------------------------------------------------------
# candidates
# ----------------------------------------------------------------------------------------------------------

def thin_candidates(points: np.ndarray, spacing: float, max_count: int) -> np.ndarray:
    """Indices (sorted) of points (N, 3) thinned to one per voxel of ``spacing`` metres; the voxel grows until
    at most ``max_count`` remain. The point kept in a voxel is its first; deterministic."""
    if len(points) <= 1:
        return np.arange(len(points))
    voxel = spacing
    while True:
        keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
        dims = keys.max(axis=0) + 1
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        _, first = np.unique(flat, return_index=True)
        if len(first) <= max_count:
            return np.sort(first)
        voxel *= 1.05 * np.sqrt(len(first) / max_count)  # a surface's count falls as the voxel's area


def antipodal_pairs(points: np.ndarray, normals: np.ndarray, min_width: float, max_width: float,
                    friction_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (P, 2) and widths (P,) of antipodal contacts within [min_width, max_width] metres.

    points, normals: (K, 3), outward unit normals. With axis a = (p_j - p_i) / |p_j - p_i|, the pair is kept
    when n_i . a <= -cos(friction_angle) and n_j . a >= cos(friction_angle): both normals within the friction
    cone about the line of closing. Each unordered pair appears once (i < j).
    """
    if len(points) < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    pairs = cKDTree(points).query_pairs(max_width, output_type="ndarray").astype(np.int64)
    if len(pairs) == 0:
        return pairs.reshape(0, 2), np.zeros(0)
    d = points[pairs[:, 1]] - points[pairs[:, 0]]
    width = np.linalg.norm(d, axis=1)
    axis = d / np.maximum(width, 1e-12)[:, None]
    cos = np.cos(np.radians(friction_angle))
    keep = ((width >= min_width)
            & (np.einsum("pi,pi->p", normals[pairs[:, 0]], axis) <= -cos)
            & (np.einsum("pi,pi->p", normals[pairs[:, 1]], axis) >= cos))
    return pairs[keep], width[keep]


def grasp_rotations(closing: np.ndarray, n_angles: int) -> np.ndarray:
    """Rotations (P, A, 3, 3) with columns [approach x, closing y, z = x × y], approaches sampled every
    360 / A degrees about each unit closing axis (P, 3). Proper rotations (det = +1)."""
    y = closing / np.linalg.norm(closing, axis=1, keepdims=True)
    helper = np.where((np.abs(y[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    b1 = np.cross(y, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(y, b1)
    theta = 2.0 * np.pi * np.arange(n_angles) / n_angles
    x = np.cos(theta)[None, :, None] * b1[:, None] + np.sin(theta)[None, :, None] * b2[:, None]
    yy = np.broadcast_to(y[:, None], x.shape)
    return np.stack([x, yy, np.cross(x, yy)], axis=-1)


# ----------------------------------------------------------------------------------------------------------
# ranking and suppression
# ----------------------------------------------------------------------------------------------------------

def distinct_pairs(centres: np.ndarray, axes: np.ndarray, score: np.ndarray, cell: float,
                   per_cell: int = 1) -> np.ndarray:
    """Indices of contact pairs, keeping the ``per_cell`` best pairs per cell of ``cell`` metres of the grasp
    centre (P, 3) and per direction bin (about 20 degrees) of the unit axis (P, 3) up to sign: neighbouring
    candidates give near-identical grasps, with much the same collisions. Each cell's best come first, in
    score order, then each cell's second best, and so on: a budget of collision checks reaches every cell
    before it spends anything on a cell's alternatives."""
    order = np.argsort(-score, kind="stable")
    sign = np.sign(axes[np.arange(len(axes)), np.argmax(np.abs(axes), axis=1)])
    keys = np.concatenate([np.floor((centres - centres.min(axis=0)) / cell),
                           np.round(3.0 * sign[:, None] * axes) + 3], axis=1).astype(np.int64)
    dims = keys.max(axis=0) + 1
    flat = np.ravel_multi_index(keys.T, dims)[order]
    grouped = np.argsort(flat, kind="stable")  # each cell's pairs together, best first
    starts = np.flatnonzero(np.r_[True, flat[grouped][1:] != flat[grouped][:-1]])
    rank = np.empty(len(flat), np.int64)
    rank[grouped] = np.arange(len(flat)) - np.repeat(starts, np.diff(np.r_[starts, len(flat)]))
    kept = np.flatnonzero(rank < per_cell)  # positions in score order
    return order[kept[np.argsort(rank[kept], kind="stable")]]


def duplicates(positions: np.ndarray, rotations: np.ndarray, kept_positions: np.ndarray,
               kept_rotations: np.ndarray, distance: float, angle: float) -> np.ndarray:
    """(G,) True where a grasp (G, 3), (G, 3, 3) repeats a kept one (K, 3), (K, 3, 3): centre within
    ``distance``, approach within ``angle`` degrees and closing axis within ``angle`` up to sign (a parallel
    jaw is symmetric, so the same pair seen from its other end is the same grasp)."""
    if len(kept_positions) == 0:
        return np.zeros(len(positions), bool)
    cos = np.cos(np.radians(angle))
    near = np.linalg.norm(positions[:, None] - kept_positions[None], axis=2) < distance
    same_approach = rotations[:, :, 0] @ kept_rotations[:, :, 0].T > cos
    same_closing = np.abs(rotations[:, :, 1] @ kept_rotations[:, :, 1].T) > cos
    return (near & same_approach & same_closing).any(axis=1)
