"""Several depth views of one object in one request (the paper's dual views): the robot looked again, from
where an answer suggested, and sends what both views saw.

The request's cloud is the views' points one after the other; ``views`` says where each was seen from and how
many points it has. Each view is cleaned on its own (its table points, outliers and normal directions are
judged from its own camera), the space each camera saw empty is kept per view (a ray from one camera to a
point only the other one saw would cross the object), and the cleaned views are merged into one working
cloud. Arrays: points (N, 3) metres in the cloud's frame; viewpoints (3,) camera positions in that frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.cloud import Cloud, CloudError, check_view, unit_plane
from pipeline.cloud_clean import clean_cloud, thin_in_scene
from pipeline.errors import PipelineError
from pipeline.freespace import FreeSpace, SeenSpace

MAX_VIEWS = 10


class ViewsError(PipelineError):
    """A ``views`` parameter that does not describe the cloud; the message says what to fix."""

    default_code = "invalid_views"


@dataclass(frozen=True)
class CameraView:
    """One camera's share of the cloud: its position (x, y, z) and how many consecutive points it gave."""

    viewpoint: tuple[float, float, float]
    n_points: int

    def to_dict(self) -> dict:
        return {"viewpoint": list(self.viewpoint), "n_points": self.n_points}


def parse_views(value: object) -> tuple[CameraView, ...]:
    """The ``views`` request parameter: a list of 1 to MAX_VIEWS objects {"viewpoint": [x, y, z],
    "n_points": K} (or CameraView), in the order of the cloud's points. Raises ViewsError naming what to
    fix."""
    if not isinstance(value, list | tuple) or not 1 <= len(value) <= MAX_VIEWS:
        raise ViewsError(f"views must be a list of 1 to {MAX_VIEWS} objects {{\"viewpoint\": [x, y, z], "
                         f"\"n_points\": K}}, got {value!r}")
    views = []
    for k, item in enumerate(value):
        if isinstance(item, CameraView):
            item = item.to_dict()
        if not isinstance(item, dict) or set(item) != {"viewpoint", "n_points"}:
            raise ViewsError(f"views[{k}] must have exactly the keys viewpoint and n_points, got {item!r}",
                             details={"view": k})
        try:
            viewpoint = tuple(float(v) for v in item["viewpoint"])
        except (TypeError, ValueError):
            viewpoint = ()
        if len(viewpoint) != 3 or not all(math.isfinite(v) for v in viewpoint):
            raise ViewsError(f"views[{k}].viewpoint must be 3 finite numbers, the camera position in the "
                             f"cloud's frame, got {item['viewpoint']!r}", details={"view": k})
        n = item["n_points"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ViewsError(f"views[{k}].n_points must be a positive integer, got {n!r}",
                             details={"view": k})
        views.append(CameraView(viewpoint, n))
    return tuple(views)


def split(points: np.ndarray, views: tuple[CameraView, ...]) -> list[np.ndarray]:
    """Index arrays into points (N, 3), one per view, in order; ViewsError when the counts do not add up."""
    total = sum(v.n_points for v in views)
    if total != len(points):
        raise ViewsError(f"the views' n_points add up to {total}, but the cloud has {len(points)} points: "
                         "give each view's count, its points one view after the other",
                         details={"n_points": len(points), "views_total": total})
    ends = np.cumsum([v.n_points for v in views])
    return [np.arange(end - v.n_points, end) for v, end in zip(views, ends, strict=True)]


def stack_views(seen: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, tuple[CameraView, ...]]:
    """One request's cloud and ``views`` from the views taken so far, each (points (N_k, 3), camera
    position (3,)) in one frame: their points one view after the other, and each view's camera and count."""
    views = tuple(CameraView(tuple(float(c) for c in camera), len(points)) for points, camera in seen)
    return np.vstack([points for points, _ in seen]), views


def _per_view(k: int, exc: CloudError) -> CloudError:
    return CloudError(f"view {k}: {exc}", exc.code, {**exc.details, "view": k})


def check_views(points: np.ndarray, support_plane: np.ndarray | None, views: tuple[CameraView, ...]) -> None:
    """cloud.check_view for each view's points and camera; the error names the view."""
    for k, (index, view) in enumerate(zip(split(points, views), views, strict=True)):
        try:
            check_view(points[index], support_plane, np.asarray(view.viewpoint))
        except CloudError as exc:
            raise _per_view(k, exc) from exc


def observe_views(cloud: Cloud, views: tuple[CameraView, ...], support_plane: np.ndarray | None,
                  target_points: int = 600, drop_flying_pixels: bool = False) -> tuple[Cloud, SeenSpace]:
    """The merged working cloud (about ``target_points``, normals facing the camera that saw each point) and
    what the views saw empty, from a cloud of several views (each cleaned by clean_cloud, drop_flying_pixels
    as there)."""
    parts = []
    for k, (index, view) in enumerate(zip(split(cloud.points, views), views, strict=True)):
        normals = None if cloud.normals is None else cloud.normals[index]
        try:
            parts.append(clean_cloud(Cloud(cloud.points[index], normals), target_points,
                                     np.asarray(view.viewpoint), support_plane, drop_flying_pixels))
        except CloudError as exc:
            raise _per_view(k, exc) from exc
    seen = SeenSpace(tuple(FreeSpace.from_view(part.points, np.asarray(view.viewpoint))
                           for part, view in zip(parts, views, strict=True)))
    points = np.vstack([part.points for part in parts])
    normals = np.vstack([part.normals for part in parts])
    if len(points) > target_points:  # where the views overlap, one point per voxel
        camera = np.asarray(views[-1].viewpoint)
        keep = thin_in_scene(points, target_points, unit_plane(support_plane), camera)
        points, normals = points[keep], normals[keep]
    return Cloud(points, normals), seen
