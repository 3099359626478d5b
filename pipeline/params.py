"""A grasp request's parameters (API.md ``params``), checked on construction.

``PlanParams.from_dict(request["params"])`` raises ``PlanError`` with a stable ``code`` and a message that
says what to fix; the properties give what the pipeline derives from them (up, cameras, an implied plane).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from pipeline.cloud import unit_plane
from pipeline.errors import PipelineError
from pipeline.grippers import GRIPPERS
from pipeline.locomo import LocomoParams
from pipeline.region import REGION_MODES
from pipeline.transfer import METHODS
from pipeline.views import CameraView, ViewsError, parse_views

MAX_TABLE_MARGIN = 0.05  # metres; a larger margin is a length in the wrong unit


class PlanError(PipelineError):
    """Bad request parameters or task values; ``code`` is stable snake_case, the message says what to fix."""

    default_code = "invalid_params"


def _vector(value, n: int, name: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise PlanError(f"{name} must be a list of {n} numbers, got {value!r}", f"invalid_{name}") from exc
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise PlanError(f"{name} must be {n} finite numbers, got {value!r}", f"invalid_{name}")
    return out


@dataclass
class PlanParams:
    """Request parameters (API.md). support_plane: [nx, ny, nz, d] with n.x + d = 0 on the table, n up, in the
    cloud's frame; viewpoint: the camera position in that frame. views (beyond API.md): a cloud of several
    views, [{"viewpoint": [x, y, z], "n_points": K}, ...] in the order of its points (pipeline.views), in
    place of viewpoint. transfer: the transfer method (beyond the API's list: the baselines of the paper's
    Table I are selectable). drop_flying_pixels (beyond API.md): remove the raw cloud's lone points first
    (pipeline.cloud_clean.isolated_points), for depth sensors that give spikes or mixed edge pixels.
    table_margin (beyond API.md): metres that every part of the hand stays above the support plane, more where
    the plane is an uncertain estimate. estimate_viewpoint (beyond API.md): without viewpoint or views, on a
    support plane, the camera position is estimated from the cloud (pipeline.viewpoint; resolve_viewpoint).
    estimate_support_plane (beyond API.md): without support_plane, a table left in the cloud is found and
    taken as the support plane (pipeline.table; resolve_support_plane). imply_support_plane (beyond API.md):
    without a support plane, sent or found, the hand stays above the cloud's lowest point along up, where
    the object rests (pipeline.table.resting_plane; collision_plane); false for an object resting on
    nothing (held, hanging)."""

    k_u: float = 0.8
    epsilon: float = 0.5
    region: str = "uncertainty"
    max_grasps: int = 20
    gripper: str = "pg70"
    support_plane: tuple[float, float, float, float] | None = None
    viewpoint: tuple[float, float, float] | None = None
    transfer: str = "default"
    views: tuple[CameraView, ...] | None = None
    drop_flying_pixels: bool = False
    table_margin: float = LocomoParams.table_margin
    estimate_viewpoint: bool = True
    estimate_support_plane: bool = True
    imply_support_plane: bool = True

    def __post_init__(self) -> None:
        self.support_plane = _vector(self.support_plane, 4, "support_plane")
        self.viewpoint = _vector(self.viewpoint, 3, "viewpoint")
        if self.views is not None:
            if self.viewpoint is not None:
                raise PlanError("give viewpoint (one view) or views (several), not both: each view in views "
                                "has its own viewpoint", "invalid_views")
            try:
                self.views = parse_views(self.views)
            except ViewsError as exc:
                raise PlanError(str(exc), exc.code, exc.details) from exc
        if self.support_plane is not None and math.hypot(*self.support_plane[:3]) < 1e-9:
            raise PlanError("support_plane's normal [nx, ny, nz] must not be zero", "invalid_support_plane")
        for name, lo, hi, closed in (("k_u", 0.0, 1.0, True), ("epsilon", 0.0, 1.0, False),
                                     ("table_margin", 0.0, MAX_TABLE_MARGIN, True)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                    or not (lo <= value <= hi if closed else lo <= value < hi):
                bracket = "]" if closed else ")"
                raise PlanError(f"{name} must be a number in [{lo}, {hi}{bracket}, got {value!r}",
                                f"invalid_{name}", {name: value})
        for name in ("drop_flying_pixels", "estimate_viewpoint", "estimate_support_plane",
                     "imply_support_plane"):
            if not isinstance(getattr(self, name), bool):
                raise PlanError(f"{name} must be true or false, got {getattr(self, name)!r}",
                                f"invalid_{name}", {name: getattr(self, name)})
        if self.region not in REGION_MODES:
            raise PlanError(f"region must be one of {', '.join(REGION_MODES)}, got {self.region!r}",
                            "invalid_region", {"region": self.region})
        if isinstance(self.max_grasps, bool) or not isinstance(self.max_grasps, int) \
                or not 1 <= self.max_grasps <= 100:
            raise PlanError(f"max_grasps must be an integer in [1, 100], got {self.max_grasps!r}",
                            "invalid_max_grasps")
        if self.gripper not in GRIPPERS:
            raise PlanError(f"gripper must be one of {', '.join(GRIPPERS)}, got {self.gripper!r}",
                            "unknown_gripper", {"grippers": list(GRIPPERS)})
        if self.transfer not in METHODS:
            raise PlanError(f"transfer must be one of {', '.join(METHODS)}, got {self.transfer!r}",
                            "invalid_transfer")

    @classmethod
    def from_dict(cls, d: dict | None) -> PlanParams:
        """Parameters from a request's ``params`` object; unknown keys and bad values raise PlanError."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise PlanError(f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}",
                            "unknown_param", {"unknown": unknown})
        return cls(**d)

    @property
    def plane(self) -> np.ndarray | None:
        """support_plane as an array (4,) scaled to a unit normal (unit_plane), or None."""
        return unit_plane(self.support_plane)

    @property
    def implies_support(self) -> bool:
        """Whether the hand keeps above the cloud's lowest point: no support plane (sent or, once
        resolve_support_plane has run, found) and imply_support_plane on (implied_support)."""
        return self.support_plane is None and self.imply_support_plane

    @property
    def up(self) -> np.ndarray:
        """Gravity's up (3,), a unit vector: the support plane's normal, else the frame's +z."""
        return np.array([0.0, 0.0, 1.0]) if self.support_plane is None else self.plane[:3]

    @property
    def camera(self) -> np.ndarray | None:
        """The camera position (3,): viewpoint, or the last of the views (where the robot looks from now),
        or None."""
        cameras = self.cameras
        return cameras[-1] if cameras else None

    @property
    def cameras(self) -> list[np.ndarray]:
        """Every camera position (3,) of the cloud: each view's, or the viewpoint; empty when none is
        known."""
        if self.views is not None:
            return [np.asarray(v.viewpoint, float) for v in self.views]
        return [] if self.viewpoint is None else [np.asarray(self.viewpoint, float)]

    def to_dict(self) -> dict:
        out = asdict(self)
        for key in ("support_plane", "viewpoint"):
            out[key] = None if out[key] is None else list(out[key])
        out["views"] = None if self.views is None else [v.to_dict() for v in self.views]
        return out
