"""Whether a plan with grasps rests on a pose the view leaves open, and where to look from to settle it.

A view that hides a mug's or a pitcher's handle explains the turns of the posed reference about its body's
axis over an arc about as well (pipeline.transfer.centred_yaw), and the transfer takes the arc's middle. A
task whose part turns with the handle (the body opposite it) then has grasps that are in the part for some
turns of that arc and not for others: the plan is a guess, and another view would settle it. Checked here:
for the top grasp, the share of the arc's turns that keep both contacts nearest to the reference's part,
and, when it is low, a camera position facing where the reference's distinctive surface (what a turn moves
off the body, a handle) may be.

Arrays: posed (S, 3) the reference's stored vertices where the transfer put them, values (S,) the task on
them, contacts (2, 3), observed (N, 3); metres, the cloud's frame; up (3,) gravity's up in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.nextview import ARC_STEP, suggest_viewpoint, turned
from pipeline.nograsp import SEEN_RADIUS, task_part, vertical_axis_point

MIN_SPREAD = 30.0  # degrees: a narrower arc is the alignment's noise, not an open pose
# the top grasp counts as settled when it stays on the part for this share of the arc's turns
MIN_SUPPORT = 0.8
# what a turn of DISTINCT_TURN degrees moves further than DISTINCT_DISTANCE (metres) off the posed surface
# is the reference's distinctive surface; a body of revolution moves along itself
DISTINCT_TURN = 30.0
DISTINCT_DISTANCE = 0.005


@dataclass
class PoseDoubt:
    """spread_deg: the arc's half-width (degrees); support: the share of its turns that keep the top grasp on
    the part (None when the arc is too narrow to ask); ambiguous: support below MIN_SUPPORT;
    suggested_viewpoint: [x, y, z] facing the distinctive surface, or None."""

    spread_deg: float
    support: float | None = None
    ambiguous: bool = False
    suggested_viewpoint: list[float] | None = None


def pose_doubt(contacts: np.ndarray | None, posed: np.ndarray | None, values: np.ndarray, spread_deg: float,
               observed: np.ndarray, camera: np.ndarray | None, up: np.ndarray) -> PoseDoubt:
    """How far the top grasp's contacts (2, 3) depend on the turn the view left open (spread_deg, the
    transfer's yaw_spread_deg). No grasp, no pose (the functional map) or an arc under MIN_SPREAD: nothing to
    doubt."""
    if contacts is None or posed is None or spread_deg < MIN_SPREAD:
        return PoseDoubt(float(spread_deg))
    up = np.asarray(up, float) / np.linalg.norm(up)
    centre = vertical_axis_point(posed, up)
    part = task_part(values)
    if not part.any():
        return PoseDoubt(float(spread_deg))
    support = turn_support(contacts, posed, part, centre, up, spread_deg)
    if support >= MIN_SUPPORT:
        return PoseDoubt(float(spread_deg), support)
    view = None
    if camera is not None:
        seen = cKDTree(observed).query(posed, distance_upper_bound=SEEN_RADIUS)[0] <= SEEN_RADIUS
        weight = distinctiveness(posed, centre, up)
        found = suggest_viewpoint(posed, weight, weight > DISTINCT_DISTANCE, seen, camera, up)
        view = None if found is None else found.tolist()
    return PoseDoubt(float(spread_deg), support, True, view)


def turn_support(contacts: np.ndarray, posed: np.ndarray, part: np.ndarray, centre: np.ndarray,
                 up: np.ndarray, spread_deg: float) -> float:
    """The share of the turns of the posed reference (S, 3) about the vertical line through centre (3,), from
    -spread_deg to +spread_deg in steps of ARC_STEP, that keep both contacts (2, 3) nearest to vertices of
    its part (S,) bool: the transfer reads a value at the nearest posed surface too, so a contact a little off
    a turn-symmetric part (a rim) stays on it at every turn. The contacts are turned the other way instead:
    one tree serves every turn."""
    tree = cKDTree(posed)
    steps = np.arange(-spread_deg, spread_deg + 1e-9, ARC_STEP)
    on_part = [part[tree.query(centre + turned(contacts - centre, up, -step))[1]].all() for step in steps]
    return float(np.mean(on_part))


def distinctiveness(posed: np.ndarray, centre: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(S,) metres: how far a turn by DISTINCT_TURN degrees, either way, about the vertical line through
    centre (3,) moves each vertex off the posed surface: about 0 on a body of revolution, the handle's
    thickness on a handle."""
    tree = cKDTree(posed)
    moved = [tree.query(centre + turned(posed - centre, up, sign * DISTINCT_TURN))[0] for sign in (1, -1)]
    return np.minimum(*moved)
