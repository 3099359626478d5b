"""The answer when no grasp is found: why, whether the task's part was out of sight, and where to look from.

Two views of the part: the reconstruction's vertices where the task's weight is highest (or the region), and,
when the transfer has a pose, the reference's own part where the alignment put it. The second sees a hidden
handle that the reconstruction has no surface for (it then lies mostly far from every observed point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.baselines import Frame, body_axis
from pipeline.freespace import FreeSpace, SeenSpace
from pipeline.locomo import GraspSet
from pipeline.nextview import arc_middle_turn, suggest_viewpoint, turned
from pipeline.params import PlanParams

# below this share of observed region vertices (or of the vertices where the task's weight is highest, when
# the region is empty), a failed plan says the part may be out of sight
UNSEEN_REGION = 0.2
# the posed reference's part is out of sight when more than this share of its task mass lies further than
# SEEN_RADIUS (metres) from every observed point. A part on the far side (a handle behind the body) is all
# unseen; one that goes round the object (a bottle's body) is about half unseen from any side, and another
# view would show just another half of it
HIDDEN_SHARE = 0.7
SEEN_RADIUS = 0.01
FREE_MARGIN = 0.004  # metres in front of the observed surface that count as seen empty
HIDDEN_HINT = ("so the task's part may be hidden from the camera: observe it from another side "
               "(stats.suggested_viewpoint, when the request gave its viewpoint)")
# with the camera known and no viewpoint to suggest (nextview.suggest_viewpoint: the best view of the part is
# about the present one, or the part sits at the object's middle), pointing at stats.suggested_viewpoint
# would send a robot looking for a null
UNREACHABLE_HINT = ("so the task's part may be hidden from the camera, and no other viewpoint would show "
                    "more of it (stats.suggested_viewpoint is null): it may face the support plane or lie "
                    "inside the object")


@dataclass
class Surface:
    """A surface of the object in the cloud's frame: vertices (K, 3), the task's values (K,) and seen (K,)
    bool, whether observed points back each vertex."""

    vertices: np.ndarray
    values: np.ndarray
    seen: np.ndarray


@dataclass
class NoGrasp:
    """reason: the sentence; part_hidden; suggested_viewpoint: [x, y, z] or None; part_unseen_fraction: the
    share of the posed reference's part (by task value) that no observed point backs, None without a pose."""

    reason: str
    part_hidden: bool
    suggested_viewpoint: list[float] | None
    part_unseen_fraction: float | None = None


def posed_part(posed: np.ndarray | None, values: np.ndarray, observed: np.ndarray,
               camera: np.ndarray | None = None, up: np.ndarray | None = None,
               free: SeenSpace | None = None) -> Surface | None:
    """The reference's stored vertices as the transfer posed them (posed (S, 3) cloud frame), with their task
    values (S,) and which lie within SEEN_RADIUS of the observed points (N, 3); None without a pose.

    With the camera (3,) and up (3,): a part that is out of sight (more than HIDDEN_SHARE of it neither near
    an observed point nor in space the camera saw empty) is turned about the object's vertical axis to the
    middle of the arc of places that keep it so (nextview.arc_middle_turn); the view does not say where on
    that arc it is. The turn is about the body's axis (vertical_axis_point), so a turned handle stays at the
    body's side. free: what several views saw empty (the camera is then the latest), instead of the
    camera's view of the observed points."""
    if posed is None:
        return None
    tree = cKDTree(observed)

    def seen_at(vertices: np.ndarray) -> np.ndarray:
        return tree.query(vertices, distance_upper_bound=SEEN_RADIUS)[0] <= SEEN_RADIUS

    part = task_part(values)
    if camera is not None and up is not None and part.any():
        free = FreeSpace.from_view(observed, np.asarray(camera, float)) if free is None else free
        up = np.asarray(up, float) / np.linalg.norm(up)

        def out_of_sight(points: np.ndarray) -> bool:
            shown = seen_at(points) | (free.clearance(points) > FREE_MARGIN)
            return float(shown.mean()) < 1.0 - HIDDEN_SHARE

        centre = vertical_axis_point(posed, up)
        turn = arc_middle_turn(posed[part], centre, up, out_of_sight)
        posed = centre + turned(posed - centre, up, turn)
    return Surface(posed, values, seen_at(posed))


def vertical_axis_point(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """A point (3,) on the vertical axis (along unit ``up``) of the upright body that the surface points
    (K, 3) outline: baselines.body_axis in their upright frame. A handle or spout does not pull it off the
    body, as it pulls the bounding box's middle."""
    frame = Frame.upright(points, up)
    return frame.from_canonical(np.r_[body_axis(frame.to_canonical(points)), 0.0][None])[0]


def task_part(values: np.ndarray) -> np.ndarray:
    """(S,) bool: the reference's part for the task, where its value (S,) is at least half its highest."""
    return values >= 0.5 * values.max() if values.max() > 0 else np.zeros(len(values), bool)


def explain(grasps: GraspSet, params: PlanParams, recon: Surface, u: np.ndarray, region: np.ndarray,
            reference: Surface | None) -> NoGrasp:
    """The answer for an empty GraspSet. recon: the reconstruction with the transferred g; u (M,) its utility;
    region (M,) bool; reference: posed_part's surface, or None."""
    part, where = _reconstruction_part(grasps, params, recon, u, region), recon
    unseen = None
    if reference is not None:
        posed = task_part(reference.values)
        weight = np.where(posed, reference.values, 0.0)
        unseen = float(weight[~reference.seen].sum() / weight.sum()) if weight.sum() > 0 else None
        if part is not None or (unseen is not None and unseen > HIDDEN_SHARE):
            part, where = posed, reference  # the part as the class has it: the reconstruction may lack it
    view = None
    if part is not None and params.camera is not None:
        view = suggest_viewpoint(where.vertices, where.values, part, where.seen, params.camera, params.up)
    hint = None if part is None else UNREACHABLE_HINT if params.camera is not None and view is None \
        else HIDDEN_HINT
    return NoGrasp(_reason(grasps, params, recon, u, hint), part is not None,
                   None if view is None else view.tolist(), unseen)


def _weight(params: PlanParams, recon: Surface, u: np.ndarray) -> tuple[np.ndarray, str]:
    """The values (M,) the region is cut from, by the region mode, and their name."""
    if params.region == "observed":
        return np.where(recon.seen, recon.values, 0.0), "g"
    return (u, "u") if params.region == "uncertainty" else (recon.values, "g")


def _reconstruction_part(grasps: GraspSet, params: PlanParams, recon: Surface, u: np.ndarray,
                         region: np.ndarray) -> np.ndarray | None:
    """The task's part on the reconstruction (M,) bool when it is mostly out of sight, else None: the region,
    or where the task's weight is highest when the region is empty."""
    if grasps.reason_code == "empty_region":
        weight, _ = _weight(params, recon, u)
        best = weight >= 0.8 * weight.max()
        unseen = params.region != "observed" and weight.max() > 0 and recon.seen[best].mean() < UNSEEN_REGION
        return best if unseen else None
    return region if region.any() and recon.seen[region].mean() < UNSEEN_REGION else None


def _reason(grasps: GraspSet, params: PlanParams, recon: Surface, u: np.ndarray, hidden: str | None) -> str:
    """The planner's reason, and what to try; hidden: None, or what to say of a part out of sight."""
    if grasps.reason_code == "empty_region":
        weight, name = _weight(params, recon, u)
        where = " on the observed points" if params.region == "observed" else ""
        text = (f"the graspable region is empty: the largest {name}{where} is {float(weight.max()):.2f}, not "
                f"above epsilon = {params.epsilon}")
        if hidden:
            return f"{text}; the highest values lie on surface the camera did not see, {hidden}"
        return f"{text}; lower epsilon (or k_u), or observe the task's part of the object"
    if hidden:  # the reconstruction there is a smooth guess, not the part
        return f"{grasps.reason}; the task's part lies mostly where the camera did not see, {hidden}"
    return grasps.reason
