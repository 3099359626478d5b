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

import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

from pipeline.baselines import Frame
from pipeline.cloud_clean import scene_frame
from pipeline.collision import blocked_pairs, hits_points, table_free
from pipeline.contacts import (
    antipodal_pairs,
    contact_likelihood,
    distinct_pairs,
    duplicates,
    grasp_rotations,
    thin_candidates,
    zero_moment_shift,
)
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
    pairs_per_cell: how many of the best contact pairs of a cell of nms_distance / 2 (and one axis direction)
    are checked for collisions: where the best collides, a neighbour may not.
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
    pairs_per_cell: int = 3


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

    def from_frame(self, frame: Frame) -> GraspSet:
        """The grasps planned in ``frame`` (x_c = R x + t), in the frame that one was made from."""
        contacts = frame.from_canonical(self.contacts.reshape(-1, 3)).reshape(self.contacts.shape)
        return replace(self, rotations=np.einsum("ji,gjk->gik", frame.R, self.rotations),
                       positions=frame.from_canonical(self.positions), contacts=contacts)

    @classmethod
    def empty(cls, reason: str, reason_code: str, diagnostics: dict) -> GraspSet:
        return cls(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)),
                   np.zeros((0, 2), np.int64), np.zeros(0), reason, reason_code, diagnostics)


# ----------------------------------------------------------------------------------------------------------
# the planner
# ----------------------------------------------------------------------------------------------------------

@dataclass
class Pairs:
    """Scored antipodal contact pairs. first, second: (P,) indices into the surface arrays; a, b: (P, 3)
    contacts; axis: (P, 3) unit closing directions a -> b; width: (P,) metres; score: (P,) in [0, 1]."""

    first: np.ndarray
    second: np.ndarray
    a: np.ndarray
    b: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return len(self.score)

    def take(self, index: np.ndarray) -> Pairs:
        return Pairs(*(getattr(self, f.name)[index] for f in fields(self)))

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.a + self.b)


def scored_pairs(surface: np.ndarray, normals: np.ndarray, candidates: np.ndarray, gripper: Gripper,
                 utility: np.ndarray | None, support: np.ndarray | None, p: LocomoParams) -> Pairs:
    """Antipodal pairs among the candidate surface points (indices (K,)) that fit the stroke, scored
    s_ij = l_i l_j c_i c_j sqrt(u_i u_j) s_i s_j: contact likelihoods, the cosines between each normal and
    the closing axis (a pad flush with the surface), the utilities and the observation supports."""
    radius = p.contact_radius or 0.5 * min(gripper.finger_width, gripper.pad_length)
    shift = zero_moment_shift(surface, surface[candidates], radius)
    likelihood = contact_likelihood(shift, p.sigma or radius / 4.0)
    max_width = gripper.max_width - 2.0 * p.collision_margin - 1e-3
    index, width = antipodal_pairs(surface[candidates], normals[candidates], p.min_width, max_width,
                                   p.friction_angle)
    i, j = index[:, 0], index[:, 1]
    first, second = candidates[i], candidates[j]
    a, b = surface[first], surface[second]
    # the closing axis: two contacts closer than two candidate spacings s lie on either face of a wall the
    # sampling cannot resolve (a cup's side), and the line between them can be far off the wall's normal: such
    # a pinch closes along the bisector of their normals, square to the wall. A wider pair closes along its
    # contacts' line, on which the pads meet them.
    axis = (b - a) / np.maximum(width, 1e-12)[:, None]
    pinch = width < 2.0 * p.candidate_spacing
    bisector = normals[second[pinch]] - normals[first[pinch]]
    axis[pinch] = bisector / np.linalg.norm(bisector, axis=1)[:, None]
    flush = -np.einsum("pi,pi->p", normals[first], axis) * np.einsum("pi,pi->p", normals[second], axis)
    u = np.ones(len(surface)) if utility is None else np.clip(np.asarray(utility, float), 0.0, 1.0)
    backed = np.ones(len(surface)) if support is None else np.clip(np.asarray(support, float), 0.0, 1.0)
    score = likelihood[i] * likelihood[j] * flush * np.sqrt(u[first] * u[second]) * backed[first] \
        * backed[second]
    return Pairs(first, second, a, b, axis, width, score)


def free_grasps(pairs: Pairs, above: np.ndarray, gripper: Gripper, obstacles: np.ndarray, inward: np.ndarray,
                max_grasps: int, p: LocomoParams, diag: dict,
                dense: np.ndarray | None = None) -> tuple[list[int], np.ndarray]:
    """The best collision-free, mutually distinct poses, best score first: (pair index per grasp, rotations
    (G, 3, 3)).

    pairs are in the order to check them (distinct_pairs'); above: (P, A) poses clear of the support plane;
    obstacles: (K, 3) the thinned collision points every pose is screened with, by the inflated boxes;
    dense: (D, 3) all of them (None: obstacles), none of which may lie inside a kept pose's bare boxes;
    inward: (P, 3) unit directions towards the object's middle (a pair's angles are tried from the outside
    in). Counts go into diag.
    """
    centres, openings = pairs.centres, gripper.opening(pairs.width)
    boxes = gripper.boxes(openings, p.approach_sweep, p.collision_margin)
    bare = gripper.boxes(openings, p.approach_sweep)
    kept_pair: list[int] = []
    kept_rot = np.zeros((0, 3, 3))
    n_cloud = n_checked = n_blocked = 0
    for start in range(0, len(pairs), p.pair_chunk):
        sl = slice(start, start + p.pair_chunk)
        blocked = blocked_pairs(centres[sl], pairs.axis[sl], openings[sl], gripper, obstacles,
                                p.collision_margin)
        n_blocked += int(blocked.sum())
        n_checked += int(above[sl].sum())
        rot = grasp_rotations(pairs.axis[sl], p.n_angles)  # (Pc, A, 3, 3)
        free = above[sl] & ~blocked[:, None]
        q, angle = np.nonzero(free)  # poses that repeat a kept grasp need no collision test
        repeat = duplicates(centres[sl][q], rot[q, angle], centres[kept_pair], kept_rot, p.nms_distance,
                            p.nms_angle)
        free[q[repeat], angle[repeat]] = False
        q, angle = np.nonzero(free)
        hit = hits_points(rot[q, angle], centres[sl][q], boxes[sl][q], obstacles)
        n_cloud += int(hit.sum())
        free[q[hit], angle[hit]] = False
        alignment = np.einsum("paj,pj->pa", rot[..., 0], inward[sl])
        for q in np.flatnonzero(free.any(axis=1)):  # best pair first, greedy suppression
            for angle in np.argsort(-alignment[q]):
                if not free[q, angle] or duplicates(centres[[start + q]], rot[q, angle][None],
                                                    centres[kept_pair], kept_rot, p.nms_distance,
                                                    p.nms_angle)[0]:
                    continue
                # the thinned points are a few millimetres apart, so a box can clip the surface between
                # them by more than the margin: a pose is kept only once no point at all lies in the hand
                if dense is not None and hits_points(rot[q, angle][None], centres[[start + q]],
                                                     bare[[start + q]], dense)[0]:
                    n_cloud += 1
                    continue
                kept_pair.append(start + q)
                kept_rot = np.concatenate([kept_rot, rot[q, angle][None]])
                if len(kept_pair) == max_grasps:
                    break
            if len(kept_pair) == max_grasps:
                break
        if len(kept_pair) == max_grasps:
            break
    diag.update(n_checked=n_checked, n_blocked_pairs=n_blocked, n_cloud_collisions=n_cloud)
    by_score = np.argsort(-pairs.score[kept_pair], kind="stable")  # a cell's alternatives were checked last
    return [kept_pair[k] for k in by_score], kept_rot[by_score]


def _stroke_note(widths: np.ndarray, gripper: Gripper) -> str:
    """What to add to 'every pose collides' when most contact pairs (widths (P,) metres) leave the open
    fingers less than the gripper's clearance on each side: the part is about as wide as the stroke."""
    tight = gripper.opening(widths) < widths + 2.0 * gripper.clearance - 1e-9
    if len(widths) == 0 or tight.mean() < 0.5:
        return ""
    return (f"; the part is about as wide as the {gripper.name}'s {1000 * gripper.max_width:.0f} mm stroke "
            f"(contacts {1000 * widths.min():.0f}-{1000 * widths.max():.0f} mm apart), so the open fingers "
            "cannot pass around it: a gripper with a wider stroke may reach it")


def _table_note(pairs: Pairs, plane: np.ndarray | None, gripper: Gripper, p: LocomoParams) -> str:
    """What to add to 'every approach comes near the support plane' [nx, ny, nz, d] when it is plain why no
    pose fits: every pair's centre lies lower than the fingertips reach below a grasp's centre from straight
    above (half the pad, collision_margin, table_margin), a part lying flat or smaller than the pad; or every
    pair closes across the plane (its axis within 45 degrees of the normal), one finger under the object,
    the part being wider than the stroke every other way."""
    if plane is None or len(pairs) == 0:
        return ""
    n = plane[:3] / np.linalg.norm(plane[:3])
    highest = float((pairs.centres @ n).max() + plane[3] / np.linalg.norm(plane[:3]))
    reach = gripper.tip + p.collision_margin + p.table_margin
    if highest < reach:
        return (f"; the contacts lie at most {1000 * highest:.0f} mm above it, and the {gripper.name}'s "
                f"fingertips reach {1000 * reach:.0f} mm below the contacts even from straight above (half "
                f"the {1000 * gripper.pad_length:.0f} mm pad, the collision margin and table_margin): the "
                "part is too low on the support plane, or too small, for the fingers to close on it")
    if (np.abs(pairs.axis @ n) > np.cos(np.radians(45.0))).all():
        return (f"; every pair closes across the support plane, one finger under the object: the part is "
                f"wider than the {gripper.name}'s {1000 * gripper.max_width:.0f} mm stroke in every other "
                "direction, and a gripper with a wider stroke may reach it")
    return ""


def _no_pair_reason(points: np.ndarray, normals: np.ndarray, gripper: Gripper, p: LocomoParams) -> str:
    """Why the region's contact candidates (K, 3), with unit normals (K, 3), hold no pair for the stroke:
    facing pairs that are all too wide (an object wider than the stroke: another gripper may do), too close
    (a sheet thinner than min_width), or none at all (a region on one side of the part: no gripper can)."""
    if len(points) < 2:
        return ("the region holds a single contact candidate (it is smaller than the candidate spacing): a "
                "parallel-jaw grasp needs two facing contacts in it")
    reach = float(np.linalg.norm(np.ptp(points, axis=0))) + 1e-6
    _, width = antipodal_pairs(points, normals, 0.0, reach, p.friction_angle)
    usable = 1000 * (gripper.max_width - 2.0 * p.collision_margin - 1e-3)
    stroke = f"the {gripper.name}'s {1000 * gripper.max_width:.0f} mm stroke"
    if (width >= p.min_width).any():
        return (f"no antipodal pair of contacts in the region fits {stroke}: the nearest facing contacts are "
                f"{1000 * width[width >= p.min_width].min():.0f} mm apart, more than the {usable:.0f} mm it "
                "leaves within the fingers' margins; a gripper with a wider stroke may reach them")
    if len(width):
        return (f"no antipodal pair of contacts in the region fits {stroke}: the facing contacts are under "
                f"{1000 * p.min_width:.0f} mm apart (min_width), too thin a part to grasp")
    return (f"no two contacts in the region face each other (normals within {p.friction_angle:.0f} degrees "
            "of the line between them), whatever the stroke: the region covers one side of the part only, "
            "so no parallel-jaw grasp has both contacts in it")


def plan(surface: np.ndarray, normals: np.ndarray, region: np.ndarray, gripper: Gripper, observed: np.ndarray,
         support_plane: np.ndarray | None = None, utility: np.ndarray | None = None,
         support: np.ndarray | None = None, max_grasps: int = 20,
         params: LocomoParams | None = None, viewpoint: np.ndarray | None = None) -> GraspSet:
    """Ranked collision-free parallel-jaw grasps with both contacts in the region.

    surface, normals: (M, 3) the object's surface samples (the reconstruction's vertices) and outward unit
    normals; region: (M,) bool, where contacts may lie; observed: (N, 3) the observed cloud, which (with the
    surface itself) the palm and open fingers must not touch; support_plane: [nx, ny, nz, d] (n up) or None;
    utility: (M,) in [0, 1] (u of eq. 8): the score is weighted by sqrt(u_i u_j); support: (M,) in (0, 1],
    how much each surface point is backed by observed data: the score is weighted by s_i s_j. None = 1.
    viewpoint (3,): the camera, if known. With a support plane the grasps are planned in the scene's frame
    (``scene_frame``), so the robot's choice of frame does not change them.
    """
    surface, normals = np.asarray(surface, float), np.asarray(normals, float)
    observed = np.asarray(observed, float).reshape(-1, 3)
    if support_plane is None:
        return _plan(surface, normals, region, gripper, observed, None, utility, support, max_grasps, params)
    plane = np.asarray(support_plane, float) / np.linalg.norm(support_plane[:3])
    frame = scene_frame(surface, plane, None if viewpoint is None else np.asarray(viewpoint, float))
    grasps = _plan(frame.to_canonical(surface), normals @ frame.R.T, region, gripper,
                   frame.to_canonical(observed), np.array([0.0, 0.0, 1.0, 0.0]), utility, support, max_grasps,
                   params)
    return grasps.from_frame(frame)


def _plan(surface: np.ndarray, normals: np.ndarray, region: np.ndarray, gripper: Gripper,
          observed: np.ndarray, support_plane: np.ndarray | None, utility: np.ndarray | None,
          support: np.ndarray | None, max_grasps: int, params: LocomoParams | None) -> GraspSet:
    p = params or LocomoParams()
    t0 = time.perf_counter()
    region = np.asarray(region, bool)
    diag: dict = {"n_region_vertices": int(region.sum())}
    if not region.any():
        return GraspSet.empty("the graspable region is empty: no surface point has a high enough task value",
                              "empty_region", diag)
    in_region = np.flatnonzero(region)
    candidates = in_region[thin_candidates(surface[in_region], p.candidate_spacing, p.max_candidates)]
    pairs = scored_pairs(surface, normals, candidates, gripper, utility, support, p)
    diag.update(n_candidates=int(len(candidates)), n_pairs=len(pairs))
    if len(pairs) == 0:
        return GraspSet.empty(_no_pair_reason(surface[candidates], normals[candidates], gripper, p),
                              "no_antipodal_pairs", diag)

    pairs = pairs.take(distinct_pairs(pairs.centres, pairs.axis, pairs.score, p.nms_distance / 2,
                                      p.pairs_per_cell))
    boxes = gripper.boxes(gripper.opening(pairs.width), p.approach_sweep, p.collision_margin)
    plane = None if support_plane is None else np.asarray(support_plane, float)
    above = table_free(lambda sl: grasp_rotations(pairs.axis[sl], p.n_angles), pairs.centres, boxes, plane,
                       p.table_margin, p.n_angles)
    # spend the collision budget (max_poses) on poses clear of the table, best pairs first
    usable = np.flatnonzero(above.any(axis=1))
    usable = usable[: np.searchsorted(np.cumsum(above[usable].sum(axis=1)), p.max_poses) + 1]
    diag.update(n_distinct_pairs=len(pairs), n_table_collisions=int((~above).sum()),
                n_poses=int(above[usable].sum()))
    if len(usable) == 0:
        return GraspSet.empty(f"every approach to the {len(pairs)} antipodal contact pairs comes within "
                              f"{1000 * p.table_margin:.0f} mm of the support plane (table_margin)"
                              + _table_note(pairs, plane, gripper, p), "all_colliding", diag)
    pairs, above = pairs.take(usable), above[usable]
    inward = surface.mean(axis=0) - pairs.centres
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-9)
    # what the palm and fingers must not touch: the observed points and the reconstructed surface, thinned
    # together (they overlap on the seen side) to at most half the thickness of an inflated finger to screen
    # the poses; all of them must lie outside the hand of a pose kept
    dense = np.concatenate([observed, surface])
    spacing = min(p.obstacle_spacing, 0.5 * gripper.finger_thickness + p.collision_margin)
    obstacles = dense[thin_candidates(dense, spacing, len(dense))]
    kept, rotations = free_grasps(pairs, above, gripper, obstacles, inward, max_grasps, p, diag, dense)
    diag["seconds"] = time.perf_counter() - t0
    if not kept:
        reason = (f"every one of the {diag['n_checked']} checked grasp poses collides with the observed "
                  "cloud, the object or the support plane")
        return GraspSet.empty(reason + _stroke_note(pairs.width, gripper), "all_colliding", diag)
    best = pairs.take(np.asarray(kept))
    return GraspSet(rotations=rotations, positions=best.centres, widths=best.width,
                    openings=gripper.opening(best.width), contacts=np.stack([best.a, best.b], axis=1),
                    contact_index=np.stack([best.first, best.second], axis=1), scores=best.score,
                    diagnostics=diag)
