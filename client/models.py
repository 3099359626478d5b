"""Typed views of the API's JSON objects (API.md). Arrays come back as numpy; units are metres."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

TERMINAL = ("succeeded", "failed", "cancelled")
# The files of a succeeded job (GET /v1/jobs/{id}/artifacts/{name}); the arrays follow reconstruction.ply's
# vertex order, but observed.npy, the cleaned input cloud (N, 3).
ARTIFACTS = ("reconstruction.ply", "task_values.npy", "variance.npy", "utility.npy", "region.npy",
             "observed.npy")


class ApiError(Exception):
    """A non-2xx answer: ``status`` (HTTP), ``code`` (snake_case, stable), ``message``, ``details``."""

    def __init__(self, status: int, code: str, message: str, details: dict | None = None) -> None:
        super().__init__(f"{status} {code}: {message}")
        self.status = status
        self.code = code
        self.message = message
        self.details = details or {}


class JobError(Exception):
    """A job that ended without grasps to use (failed or cancelled); ``job`` holds its final state."""

    def __init__(self, job: Job) -> None:
        reason = job.error.get("message") if job.error else job.status
        super().__init__(f"job {job.id} {job.status}: {reason}")
        self.job = job


@dataclass(frozen=True)
class Health:
    status: str
    version: str
    database: str
    queue: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Health:
        return cls(d["status"], d["version"], d["database"], d["queue"])


@dataclass(frozen=True)
class Key:
    """An API key. ``key`` (the secret) is only set on the answer to its creation: store it then."""

    id: int
    name: str
    role: str
    created_at: str
    key: str | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Key:
        return cls(d["id"], d["name"], d["role"], d["created_at"], d.get("key"))


@dataclass(frozen=True)
class Identity:
    """The calling key (``GET /v1/me``): its id, name and role."""

    id: int
    name: str
    role: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Identity:
        return cls(d["id"], d["name"], d["role"])


@dataclass(frozen=True)
class ObjectInfo:
    """A reference object. bbox_min/bbox_max: (3,) metres, object frame; area: m^2."""

    id: int
    name: str
    category: str
    n_vertices: int
    n_faces: int
    bbox_min: np.ndarray
    bbox_max: np.ndarray
    area: float
    watertight: bool
    source: str
    tasks: list[str]
    created_at: str
    up: np.ndarray | None = None  # (3,) unit; None from a server that does not say

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObjectInfo:
        return cls(d["id"], d["name"], d["category"], d["n_vertices"], d["n_faces"],
                   np.asarray(d["bbox_min"], float), np.asarray(d["bbox_max"], float), float(d["area"]),
                   bool(d["watertight"]), d["source"], list(d["tasks"]), d["created_at"],
                   None if d.get("up") is None else np.asarray(d["up"], float))


@dataclass(frozen=True)
class Task:
    """A task function definition. points: (P, 3) metres, object frame; values: (P,) in [0, 1]."""

    object_id: int
    task: str
    version: int
    points: np.ndarray
    values: np.ndarray
    lengthscale: float
    description: str
    graspable_fraction: float
    updated_at: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Task:
        return cls(d["object_id"], d["task"], d["version"], np.asarray(d["points"], float).reshape(-1, 3),
                   np.asarray(d["values"], float), float(d["lengthscale"]), d.get("description") or "",
                   float(d["graspable_fraction"]), d["updated_at"])


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp in the request cloud's frame: x = approach, y = closing, origin = grasp centre."""

    rank: int
    score: float
    position: np.ndarray       # (3,) metres
    orientation: np.ndarray    # (4,) quaternion x, y, z, w
    rotation: np.ndarray       # (3, 3), columns = approach, closing, approach x closing
    width: float               # metres between the contacts
    approach: np.ndarray       # (3,)
    closing: np.ndarray        # (3,)
    contacts: np.ndarray       # (2, 3) metres
    task_value: float
    uncertainty: float
    opening: float | None = None  # metres the fingers open to before closing; None from a server without it

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Grasp:
        return cls(d["rank"], float(d["score"]), np.asarray(d["position"], float),
                   np.asarray(d["orientation"], float), np.asarray(d["rotation"], float), float(d["width"]),
                   np.asarray(d["approach"], float), np.asarray(d["closing"], float),
                   np.asarray(d["contacts"], float).reshape(-1, 3), float(d["task_value"]),
                   float(d["uncertainty"]), None if d.get("opening") is None else float(d["opening"]))

    def pose(self) -> np.ndarray:
        """The grasp frame as a (4, 4) homogeneous transform (cloud frame <- grasp frame)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T


@dataclass(frozen=True)
class Result:
    """A job's answer. gripper: name, max_width, convention and the hand's dimensions in metres
    (finger_length, finger_width, finger_thickness, pad_length, palm_depth, palm_width, palm_height);
    params: the effective request parameters (k_u, epsilon, region, ...; empty for results stored before the
    service reported them)."""

    reference_object_id: int
    task: str
    frame_id: str
    gripper: dict[str, Any]
    grasps: list[Grasp]
    stats: dict[str, Any]
    params: dict[str, Any]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Result:
        return cls(d["reference_object_id"], d["task"], d.get("frame_id", ""), d.get("gripper", {}),
                   [Grasp.from_dict(g) for g in d.get("grasps", [])], d.get("stats", {}),
                   dict(d.get("params") or {}), d)


@dataclass(frozen=True)
class Job:
    id: int
    status: str
    stage: str | None
    progress: float
    created_at: str
    started_at: str | None
    finished_at: str | None
    timings: dict[str, float]
    error: dict[str, Any] | None
    result: Result | None

    @property
    def done(self) -> bool:
        return self.status in TERMINAL

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Job:
        result = d.get("result")
        return cls(d["id"], d["status"], d.get("stage"), float(d.get("progress") or 0.0), d["created_at"],
                   d.get("started_at"), d.get("finished_at"), dict(d.get("timings") or {}), d.get("error"),
                   None if result is None else Result.from_dict(result))


@dataclass(frozen=True)
class Review:
    id: int
    job_id: int
    rank: int
    verdict: str
    comment: str
    reviewer: str
    created_at: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Review:
        return cls(d["id"], d["job_id"], d["rank"], d["verdict"], d.get("comment") or "", d["reviewer"],
                   d["created_at"])


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event of a job: ``event`` is ``stage`` or ``done``; ``data`` the decoded JSON; ``id``
    the stream's last event id so far (``ATTEMPT.INDEX`` of the stage log), to resume from."""

    event: str
    data: dict[str, Any]
    id: str | None = None
