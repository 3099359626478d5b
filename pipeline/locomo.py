"""LoCoMo grasp planning inside the graspable region (paper III-C, ref. [1]; METHOD.md section 5).

Per contact candidate p_i: the zero-moment shift z_i = mean(N(p_i)) - p_i over the surface within the finger
pad's reach, and the contact likelihood l_i = exp(-|z_i|^2 / 2 sigma^2) (a flat pad fits where z_i is small).
Antipodal pairs (i, j) within the stroke, approach angles sampled about each grasp axis, collision of palm and
open fingers against the observed cloud, the reconstruction and the support plane, ranking by score, and
suppression of near duplicates. Poses use the API.md grasp frame (x approach, y closing, z = x × y). Metres.

Beyond the paper: the pair score l_i l_j is weighted by the task utility of both contacts (sqrt(u_i u_j)),
so that of two equally good fits the one deeper inside the task region ranks first, and optionally by how well
the data back each contact (a contact on observed surface beats one on surface the reconstruction invented);
the support plane is a collision body (the public code ignored the table); the fingers' straight approach is
swept for collisions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from pipeline.grippers import Gripper


@dataclass(frozen=True)
class LocomoParams:
    """Planner settings (metres, degrees).

    friction_angle: each contact normal must lie within this angle of the grasp axis (antipodal test).
    candidate_spacing / max_candidates: the region's vertices are thinned to this spacing (or coarser, to keep
    at most max_candidates contacts) before pairing. contact_radius: the zero-moment-shift neighbourhood; None
    = half the smaller pad dimension. sigma: the likelihood's scale; None = contact_radius / 4.
    approach_sweep: the fingers' straight approach checked for collisions. collision_margin: boxes inflated by
    this. table_margin: the lowest box corner must stay this far above the support plane.
    nms_distance / nms_angle: two grasps closer than this in centre and within this angle in both approach and
    closing axis are one grasp. max_poses: the most poses checked for collision (best first).
    obstacle_spacing: the collision points (observed cloud and surface) are thinned to this.
    """

    n_angles: int = 12
    friction_angle: float = 45.0
    min_width: float = 0.002
    candidate_spacing: float = 0.004
    max_candidates: int = 700
    contact_radius: float | None = None
    sigma: float | None = None
    approach_sweep: float = 0.03
    collision_margin: float = 0.002
    table_margin: float = 0.002
    nms_distance: float = 0.01
    nms_angle: float = 45.0
    max_poses: int = 8192
    obstacle_spacing: float = 0.007
    pair_chunk: int = 32


@dataclass
class GraspSet:
    """Ranked grasps, best first. rotations: (G, 3, 3) columns = approach, closing, x × y; positions: (G, 3)
    grasp centres; widths: (G,) contact distances; openings: (G,) pre-grasp finger openings; contacts:
    (G, 2, 3); contact_index: (G, 2) indices into the planner's surface arrays; scores: (G,) in [0, 1].

    reason: None, or why there are no grasps (a sentence); reason_code: stable snake_case for it.
    diagnostics: counts per stage and seconds.
    """

    rotations: np.ndarray
    positions: np.ndarray
    widths: np.ndarray
    openings: np.ndarray
    contacts: np.ndarray
    contact_index: np.ndarray
    scores: np.ndarray
    reason: str | None = None
    reason_code: str | None = None
    diagnostics: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.scores)

    @classmethod
    def empty(cls, reason: str, reason_code: str, diagnostics: dict) -> GraspSet:
        return cls(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)),
                   np.zeros((0, 2), np.int64), np.zeros(0), reason, reason_code, diagnostics)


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
# collision
# ----------------------------------------------------------------------------------------------------------

def below_plane(rotations: np.ndarray, centres: np.ndarray, boxes: np.ndarray, plane: np.ndarray,
                margin: float) -> np.ndarray:
    """(G,) True where a corner of a gripper box lies below ``margin`` above the plane [nx, ny, nz, d] (n up).

    rotations: (G, 3, 3); centres: (G, 3); boxes: (G, B, 2, 3) in the grasp frame. A box's lowest corner
    takes, per axis, whichever of its min or max coordinate lowers the height along m = R^T n.
    """
    norm = np.linalg.norm(plane[:3])
    n, d = plane[:3] / norm, plane[3] / norm
    m = np.einsum("gij,i->gj", rotations, n)[:, None]  # (G, 1, 3)
    lowest = np.minimum(boxes[:, :, 0] * m, boxes[:, :, 1] * m).sum(axis=2)  # (G, B)
    return (centres @ n + d + lowest.min(axis=1)) < margin


def blocked_pairs(centres: np.ndarray, closing: np.ndarray, openings: np.ndarray, gripper: Gripper,
                  obstacles: np.ndarray, margin: float) -> np.ndarray:
    """(P,) True for contact pairs whose fingers hit an obstacle point (K, 3) at every approach angle.

    Whatever the angle about the closing axis (P, 3), each finger box contains the cylinder of radius
    min(tip, finger_width / 2) about that axis through the finger's slab, so one test per pair rules out all
    its angles. centres: (P, 3); openings: (P,).
    """
    if len(obstacles) == 0:
        return np.zeros(len(centres), bool)
    half = 0.5 * openings[:, None]
    rho = min(gripper.tip, 0.5 * gripper.finger_width) + margin
    d = obstacles[None] - centres[:, None]  # (P, K, 3)
    y = np.abs(np.einsum("pki,pi->pk", d, closing))
    radial2 = np.einsum("pki,pki->pk", d, d) - y * y
    slab = (y >= half - margin) & (y <= half + gripper.finger_thickness + margin)
    return (slab & (radial2 <= rho * rho)).any(axis=1)


def table_free(rotations_of, centres: np.ndarray, boxes: np.ndarray, plane: np.ndarray | None,
               margin: float, n_angles: int, chunk: int = 1024) -> np.ndarray:
    """(P, A) True where the pose of pair p at angle a stays above the support plane (all True without one).

    rotations_of(slice) -> (Pc, A, 3, 3) rotations of those pairs; centres: (P, 3); boxes: (P, B, 2, 3).
    """
    free = np.ones((len(centres), n_angles), bool)
    if plane is None:
        return free
    for start in range(0, len(centres), chunk):
        sl = slice(start, start + chunk)
        rot = rotations_of(sl)
        n = len(rot)
        low = below_plane(rot.reshape(-1, 3, 3), np.repeat(centres[sl], n_angles, axis=0),
                          np.repeat(boxes[sl], n_angles, axis=0), plane, margin)
        free[sl] = ~low.reshape(n, n_angles)
    return free


def hits_points(rotations: np.ndarray, centres: np.ndarray, boxes: np.ndarray,
                obstacles: np.ndarray) -> np.ndarray:
    """(G,) True where any obstacle point (K, 3) lies inside a gripper box (G, B, 2, 3) of its pose.

    rotations: (G, 3, 3); centres: (G, 3). The points' grasp-frame coordinates are three (K, 3) x (3, G)
    products (float32: micrometre precision at these sizes, half the memory traffic).
    """
    hit = np.zeros(len(centres), bool)
    if len(obstacles) == 0 or len(centres) == 0:
        return hit
    points = np.asarray(obstacles, np.float32)
    axes = rotations.astype(np.float32)
    offsets = np.einsum("gi,gia->ga", centres, rotations).astype(np.float32)  # centre in the grasp frame
    local = [points @ axes[:, :, a].T - offsets[:, a] for a in range(3)]  # 3 x (K, G)
    lo, hi = boxes[:, :, 0].astype(np.float32), boxes[:, :, 1].astype(np.float32)
    for b in range(boxes.shape[1]):
        inside = (local[1] >= lo[:, b, 1]) & (local[1] <= hi[:, b, 1])
        for a in (0, 2):
            inside &= local[a] >= lo[:, b, a]
            inside &= local[a] <= hi[:, b, a]
        hit |= inside.any(axis=0)
    return hit


# ----------------------------------------------------------------------------------------------------------
# ranking and suppression
# ----------------------------------------------------------------------------------------------------------

def distinct_pairs(centres: np.ndarray, axes: np.ndarray, score: np.ndarray, cell: float) -> np.ndarray:
    """Indices of contact pairs, best score first, keeping the best pair per cell of ``cell`` metres of the
    grasp centre (P, 3) and per direction bin (about 20 degrees) of the unit axis (P, 3) up to sign:
    neighbouring candidates give near-identical grasps, with the same collisions."""
    order = np.argsort(-score, kind="stable")
    sign = np.sign(axes[np.arange(len(axes)), np.argmax(np.abs(axes), axis=1)])
    keys = np.concatenate([np.floor((centres - centres.min(axis=0)) / cell),
                           np.round(3.0 * sign[:, None] * axes) + 3], axis=1).astype(np.int64)
    dims = keys.max(axis=0) + 1
    flat = np.ravel_multi_index(keys.T, dims)
    _, first = np.unique(flat[order], return_index=True)
    return order[np.sort(first)]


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


# ----------------------------------------------------------------------------------------------------------
# the planner
# ----------------------------------------------------------------------------------------------------------

def plan(surface: np.ndarray, normals: np.ndarray, region: np.ndarray, gripper: Gripper, observed: np.ndarray,
         support_plane: np.ndarray | None = None, utility: np.ndarray | None = None,
         support: np.ndarray | None = None, max_grasps: int = 20,
         params: LocomoParams | None = None) -> GraspSet:
    """Ranked collision-free parallel-jaw grasps with both contacts in the region.

    surface, normals: (M, 3) the object's surface samples (the reconstruction's vertices) and outward unit
    normals; region: (M,) bool, where contacts may lie; observed: (N, 3) the observed cloud, which (with the
    surface itself) the palm and open fingers must not touch; support_plane: [nx, ny, nz, d] (n up) or None;
    utility: (M,) in [0, 1] (u of eq. 8): the score is weighted by sqrt(u_i u_j); support: (M,) in (0, 1],
    how much each surface point is backed by observed data: the score is weighted by s_i s_j. None = 1.
    """
    import time

    p = params or LocomoParams()
    t0 = time.perf_counter()
    surface = np.asarray(surface, float)
    normals = np.asarray(normals, float)
    region = np.asarray(region, bool)
    diag: dict = {"n_region_vertices": int(region.sum())}
    if not region.any():
        return GraspSet.empty("the graspable region is empty: no surface point has a high enough task value",
                              "empty_region", diag)

    in_region = np.flatnonzero(region)
    cand = in_region[thin_candidates(surface[in_region], p.candidate_spacing, p.max_candidates)]
    radius = p.contact_radius or 0.5 * min(gripper.finger_width, gripper.pad_length)
    shift = zero_moment_shift(surface, surface[cand], radius)
    likelihood = contact_likelihood(shift, p.sigma or radius / 4.0)
    max_width = gripper.max_width - 2.0 * p.collision_margin - 1e-3
    pairs, widths = antipodal_pairs(surface[cand], normals[cand], p.min_width, max_width, p.friction_angle)
    diag.update(n_candidates=int(len(cand)), n_pairs=int(len(pairs)))
    if len(pairs) == 0:
        return GraspSet.empty(
            f"no antipodal pair of contacts in the region fits the {gripper.name}'s "
            f"{1000 * gripper.max_width:.0f} mm stroke", "no_antipodal_pairs", diag)

    u = np.ones(len(cand)) if utility is None else np.clip(np.asarray(utility, float)[cand], 0.0, 1.0)
    backed = np.ones(len(cand)) if support is None else np.clip(np.asarray(support, float)[cand], 0.0, 1.0)
    i, j = pairs[:, 0], pairs[:, 1]
    a, b = surface[cand[i]], surface[cand[j]]
    axis = (b - a) / widths[:, None]
    # pads flush with the surface: the cosines between each contact normal and the closing line
    flush = -np.einsum("pi,pi->p", normals[cand[i]], axis) * np.einsum("pi,pi->p", normals[cand[j]], axis)
    score = likelihood[i] * likelihood[j] * flush * np.sqrt(u[i] * u[j]) * backed[i] * backed[j]
    best = distinct_pairs(0.5 * (a + b), axis, score, p.nms_distance / 2)
    i, j, a, b, axis, score, widths = (x[best] for x in (i, j, a, b, axis, score, widths))
    centres, openings = 0.5 * (a + b), gripper.opening(widths)
    boxes = gripper.boxes(openings, p.approach_sweep, p.collision_margin)
    plane = None if support_plane is None else np.asarray(support_plane, float)
    above = table_free(lambda sl: grasp_rotations(axis[sl], p.n_angles), centres, boxes, plane,
                       p.table_margin, p.n_angles)
    # spend the collision budget (max_poses) on poses clear of the table, best pairs first
    usable = np.flatnonzero(above.any(axis=1))
    usable = usable[: np.searchsorted(np.cumsum(above[usable].sum(axis=1)), p.max_poses) + 1]
    diag.update(n_distinct_pairs=int(len(best)), n_table_collisions=int((~above).sum()))
    if len(usable) == 0:
        return GraspSet.empty(f"every approach to the {len(best)} antipodal contact pairs goes through the "
                              "support plane", "all_colliding", diag)
    i, j, a, b, axis, score, widths, centres, openings, boxes, above = (
        x[usable] for x in (i, j, a, b, axis, score, widths, centres, openings, boxes, above))
    inward = surface.mean(axis=0) - centres  # a pair's angles are tried from the outside in
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-9)
    # what the palm and fingers must not touch: the observed points and the reconstructed surface, thinned
    # together (they overlap on the seen side) to at most half the thickness of an inflated finger
    obstacles = np.concatenate([np.asarray(observed, float).reshape(-1, 3), surface])
    spacing = min(p.obstacle_spacing, 0.5 * gripper.finger_thickness + p.collision_margin)
    obstacles = obstacles[thin_candidates(obstacles, spacing, len(obstacles))]
    kept_pair: list[int] = []
    kept_rot = np.zeros((0, 3, 3))
    n_cloud = n_checked = n_blocked = 0
    for start in range(0, len(usable), p.pair_chunk):
        sl = slice(start, start + p.pair_chunk)
        blocked = blocked_pairs(centres[sl], axis[sl], openings[sl], gripper, obstacles, p.collision_margin)
        n_blocked += int(blocked.sum())
        rot = grasp_rotations(axis[sl], p.n_angles)  # (Pc, A, 3, 3)
        free = above[sl] & ~blocked[:, None]
        q_free, a_free = np.nonzero(free)
        repeat = duplicates(centres[sl][q_free], rot[q_free, a_free], centres[kept_pair], kept_rot,
                            p.nms_distance, p.nms_angle)
        free[q_free[repeat], a_free[repeat]] = False
        q_free, a_free = np.nonzero(free)
        hit = hits_points(rot[q_free, a_free], centres[sl][q_free], boxes[sl][q_free], obstacles)
        n_cloud += int(hit.sum())
        free[q_free[hit], a_free[hit]] = False
        n_checked += int(above[sl].sum())
        alignment = np.einsum("paj,pj->pa", rot[..., 0], inward[sl])
        for q in np.flatnonzero(free.any(axis=1)):  # best pair first; its angles from the outside in
            for angle in np.argsort(-alignment[q]):
                if not free[q, angle]:
                    continue
                repeat = duplicates(centres[[start + q]], rot[q, angle][None], centres[kept_pair], kept_rot,
                                    p.nms_distance, p.nms_angle)[0]
                if not repeat:
                    kept_pair.append(start + q)
                    kept_rot = np.concatenate([kept_rot, rot[q, angle][None]])
                    if len(kept_pair) == max_grasps:
                        break
            if len(kept_pair) == max_grasps:
                break
        if len(kept_pair) == max_grasps:
            break
    diag.update(n_poses=int(above.sum()), n_checked=n_checked, n_blocked_pairs=n_blocked,
                n_cloud_collisions=n_cloud, seconds=time.perf_counter() - t0)
    if not kept_pair:
        return GraspSet.empty(
            f"every one of the {n_checked} checked grasp poses collides with the observed cloud, the object "
            "or the support plane", "all_colliding", diag)

    pk = np.asarray(kept_pair)
    return GraspSet(rotations=kept_rot, positions=centres[pk], widths=widths[pk],
                    openings=gripper.opening(widths[pk]), contacts=np.stack([a[pk], b[pk]], axis=1),
                    contact_index=np.stack([cand[i[pk]], cand[j[pk]]], axis=1), scores=score[pk],
                    diagnostics=diag)
