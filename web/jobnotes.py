"""What a job's Result says to its reviewer, beyond the grasps: the rule of its region (and what to grey
out), its cameras and its table to draw, and the sentences on its pose, its table and its reference.
Functions of the Result's params and stats (API.md), so they can be read and tested without a viewer.
"""

from __future__ import annotations

import numpy as np

DEFAULT_EPSILON = 0.5  # API.md's default, for results stored before they carried their params
JOB_REGION, WHAT_IF, NO_REGION = "outside the job's region", "u <= what-if epsilon", "nothing"  # grey-outs


def timings_markdown(timings: dict[str, float]) -> str:
    """Stage timings as a Markdown table (seconds, in the order the pipeline ran them)."""
    if not timings:
        return ""
    rows = "\n".join(f"| {stage} | {seconds:.3f} |" for stage, seconds in timings.items())
    return f"| stage | s |\n|---|---:|\n{rows}\n| **total** | **{sum(timings.values()):.3f}** |"


def region_rule(params: dict) -> str:
    """The rule that made a job's graspable region, from its Result's params (API.md's region modes)."""
    eps, mode = float(params.get("epsilon", DEFAULT_EPSILON)), params.get("region", "uncertainty")
    if mode == "uncertainty":
        return f"u > {eps:.2f}, k_u = {float(params.get('k_u', 0.8)):.2f}"
    return f"g > {eps:.2f}" + (" on observed points" if mode == "observed" else "")


def shown_region(
    fields: dict[str, np.ndarray], params: dict, choice: str, what_if: float
) -> tuple[np.ndarray | None, str]:
    """(vertices drawn in colour, (M,) bool, or None to grey nothing; a caption) for a grey-out choice.

    fields: the job's per-vertex artifacts by name (``region.npy`` bool, absent for a job that predates it:
    u > the job's epsilon stands in, which is its region whenever region = uncertainty); params: the Result's
    effective parameters; what_if: the epsilon for the WHAT_IF choice.
    """
    if choice == NO_REGION:
        return None, ""
    if choice == WHAT_IF:
        return fields["utility.npy"] > what_if, f"What-if region u > {what_if:.2f}"
    if "region.npy" in fields:
        return fields["region.npy"], f"The job's region ({region_rule(params)})"
    eps = float(params.get("epsilon", DEFAULT_EPSILON))
    return fields["utility.npy"] > eps, f"u > {eps:.2f} (the job predates region.npy)"


def job_cameras(params: dict, stats: dict) -> list[tuple[str, list[float], str, tuple[int, int, int]]]:
    """(scene name, position, label, colour) of each camera to draw for a job: the request's camera, or each
    view's for a cloud of several views, the camera the service estimated for a view sent without it, and
    where the answer suggests to look from: the part was hidden, or the grasps rest on a pose the view left
    open. params, stats: the Result's."""
    grey, green = (120, 120, 120), (20, 160, 60)
    cameras = [("viewpoint", params.get("viewpoint"), "camera", grey),
               ("estimated_viewpoint", stats.get("estimated_viewpoint"), "camera (estimated: none was sent)",
                grey)]
    cameras += [(f"views/{k}", view["viewpoint"], f"camera of view {k}", grey)
                for k, view in enumerate(params.get("views") or [])]
    why = "the pose is a guess" if stats.get("pose_ambiguous") else "the part was hidden"
    cameras.append(("suggested_viewpoint", stats.get("suggested_viewpoint"), f"look from here: {why}", green))
    return [camera for camera in cameras if camera[1]]


def job_support_plane(params: dict, stats: dict) -> list[float] | None:
    """The plane the job kept the hand above ([nx, ny, nz, d] in the cloud's frame): the one the request
    sent, else the table found in the cloud, else the plane through the cloud's lowest point (table_note
    says which); None when the hand had none (imply_support_plane false). params, stats: the Result's."""
    planes = (params.get("support_plane"), stats.get("estimated_support_plane"),
              stats.get("implied_support_plane"))
    return next((plane for plane in planes if plane), None)


def pose_warning(stats: dict) -> str:
    """A sentence for a reviewer when the grasps rest on a pose the view left open (stats.pose_ambiguous),
    else empty."""
    if not stats.get("pose_ambiguous"):
        return ""
    return (f". **The pose is a guess:** the view leaves the object's turn open by "
            f"±{stats['pose_spread_deg']:.0f}°, and the best grasp stays on the task's part for "
            f"{100 * stats['pose_support']:.0f} % of those turns")


def table_note(stats: dict) -> str:
    """A sentence for a reviewer when no support plane was sent: the job found its table among the cloud's
    points (stats.estimated_support_plane) or kept the hand above the cloud's lowest point
    (stats.implied_support_plane); else empty."""
    found, implied = stats.get("estimated_support_plane"), stats.get("implied_support_plane")
    if found:
        return f"; no support plane was sent: the table was found in the cloud at {_plane(found)}"
    if implied:
        return ("; no support plane was sent or found: the hand was kept above the cloud's lowest point, "
                f"{_plane(implied)}")
    return ""


def _plane(plane: list[float]) -> str:
    return f"[{', '.join(f'{v:.3f}' for v in plane)}]"


def reference_note(result: dict) -> str:
    """Which reference a job was planned with (a Result as JSON): its id, and for a category request its name,
    the category and how near its shape distribution was (mm) against the other candidates'."""
    chosen = result.get("reference_object_id")
    selection = result.get("selection")
    if not selection:
        return f"reference #{chosen}"
    candidates = selection.get("candidates") or []
    best = next((c for c in candidates if c.get("object_id") == chosen), {"name": f"#{chosen}"})
    note = f"reference *{best.get('name')}*, chosen from category *{selection.get('category')}*"
    others = [c for c in candidates if c is not best]
    if others:
        note += (f" (shape distance {_mm(best.get('distance'))}; "
                 + ", ".join(f"{c.get('name')} {_mm(c.get('distance'))}" for c in others) + ")")
    return note


def _mm(metres: float | None) -> str:
    return "?" if metres is None else f"{1000 * metres:.1f} mm"
