"""Pydantic schemas of the API (apart from the ORM models); field names and shapes as in API.md."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, Strict

Role = Literal["admin", "annotator", "reviewer", "robot"]
JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
TASK_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"


def _not_bool_or_text(value: Any) -> Any:
    """Numbers must be sent as numbers: pydantic's lax mode would read true as 1 and "5" as 5."""
    if isinstance(value, bool | str):
        raise ValueError(f"expected a number, got {'a boolean' if isinstance(value, bool) else 'a string'}")
    return value


# An integer: a JSON number with no fraction (5 or 5.0), not a boolean or a string.
Integer = Annotated[int, BeforeValidator(_not_bool_or_text)]
DbId = Annotated[Integer, Field(ge=1, le=2_147_483_647)]
Flag = Annotated[bool, Strict()]  # true or false, not 1 or "yes"


def _printable(text: str) -> str:
    if "\x00" in text:
        raise ValueError("text must not contain NUL characters")
    return text


def text_field(max_length: int, min_length: int = 0, **kwargs: Any) -> Any:
    return Annotated[str, Field(min_length=min_length, max_length=max_length, **kwargs),
                     AfterValidator(_printable)]


Name = text_field(200, 1)
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]  # an int or a float, not a boolean or text
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


def iso(t: datetime | None) -> str | None:
    """UTC ISO 8601 (SQLite hands back naive datetimes: they are UTC)."""
    if t is None:
        return None
    return (t if t.tzinfo else t.replace(tzinfo=UTC)).isoformat()


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ---------------------------------------------------------------------------------------------------------
# health and keys
# ---------------------------------------------------------------------------------------------------------

class Health(BaseModel):
    status: Literal["ok"]
    version: str
    database: Literal["sqlite", "postgresql"]
    queue: Literal["local", "celery"]


class KeyIn(Strict):
    name: Name  # type: ignore[valid-type]
    role: Role


class KeyOut(BaseModel):
    id: int
    name: str
    role: Role
    created_at: str


class KeyCreated(KeyOut):
    key: str = Field(description="the secret: shown this once, stored only as a hash")


class Me(BaseModel):
    """The calling key: what a client shows as the logged-in identity and uses to pick its role's views."""

    id: int = Field(description="the key's id (as in GET /v1/keys)")
    name: str
    role: Role


# ---------------------------------------------------------------------------------------------------------
# objects and tasks
# ---------------------------------------------------------------------------------------------------------

class ObjectOut(BaseModel):
    id: int
    name: str
    category: str
    n_vertices: int
    n_faces: int
    bbox_min: list[float]
    bbox_max: list[float]
    area: float = Field(description="surface area, m^2")
    watertight: bool
    source: Literal["mesh", "cloud"]
    tasks: list[str]
    created_at: str
    up: list[float] = Field(description="the object's up axis in its frame (unit), as sent or by default")


class MeshJson(BaseModel):
    vertices: list[list[float]]
    faces: list[list[int]]


class TaskIn(Strict):
    points: Annotated[list[Vec3], Field(min_length=1, max_length=100,
                                        description="annotated points, object frame, metres")]
    values: Annotated[list[Annotated[Finite, Field(ge=0.0, le=1.0)]], Field(min_length=1, max_length=100)]
    # the range depends on the mesh: pipeline.taskfn.check_lengthscale says it (422 invalid_lengthscale)
    lengthscale: Finite | None = Field(
        None, description="metres: at least the mesh's vertex spacing, at most 100 times its bounding-box "
        "diagonal (default: 8 % of the diagonal within 5 mm to 5 cm, at least the vertex spacing)")
    description: text_field(2000) = ""  # type: ignore[valid-type]


class TaskOut(BaseModel):
    object_id: int
    task: str
    version: int
    points: list[list[float]]
    values: list[float]
    lengthscale: float
    description: str
    graspable_fraction: float = Field(description="share of the surface area with value > 0.5")
    updated_at: str


class TaskValues(BaseModel):
    values: list[float]


# ---------------------------------------------------------------------------------------------------------
# grasp requests and jobs
# ---------------------------------------------------------------------------------------------------------

class CloudIn(Strict):
    points: list[list[Annotated[float, Strict()]]] = Field(description="N x 3, metres, 50 <= N <= 200,000")
    normals: list[list[Annotated[float, Strict()]]] | None = None


class ViewIn(Strict):
    viewpoint: Vec3 = Field(description="this view's camera position [x, y, z] in the cloud's frame")
    n_points: Annotated[Integer, Field(ge=1, le=200_000)] = Field(
        description="how many of the cloud's points, following the previous view's, this camera gave")


class PlanParamsIn(BaseModel):
    """The documented parameters; any other field is passed on to PlanParams.from_dict, which refuses it
    (422 unknown_param: the schema says no other field is taken)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"additionalProperties": False})

    # The ranges are checked by PlanParams, whose codes (invalid_k_u, ...) the schema's bounds describe.
    k_u: Finite | None = Field(None, json_schema_extra={"minimum": 0, "maximum": 1})
    epsilon: Finite | None = Field(None, json_schema_extra={"minimum": 0, "exclusiveMaximum": 1})
    region: Literal["uncertainty", "observed", "reconstruction"] | None = None
    max_grasps: Integer | None = Field(None, description="the most grasps to return, 1 to 100 (default 20)",
                                       json_schema_extra={"minimum": 1, "maximum": 100})
    gripper: str | None = Field(None, max_length=64)
    transfer: str | None = Field(None, max_length=64, description="the transfer method: default (the "
                                 "pipeline's), or the paper's Table I methods fm, icp, cpd")
    support_plane: Annotated[list[Finite], Field(min_length=4, max_length=4)] | None = Field(
        None, description="[nx, ny, nz, d], n.x + d = 0, n up")
    viewpoint: Vec3 | None = Field(None, description="camera position [x, y, z]")
    views: Annotated[list[ViewIn], Field(min_length=1, max_length=10)] | None = Field(
        None, description="instead of viewpoint, for a cloud of several views (the robot looked again): each "
        "view's camera and point count, in the order of the cloud's points")
    drop_flying_pixels: Flag | None = Field(
        None, description="remove the cloud's lone points first (a depth sensor's spikes, mixed edge pixels)")
    table_margin: Finite | None = Field(
        None, description="metres the hand stays above the support plane (0 to 0.05; default 0.002)",
        json_schema_extra={"minimum": 0, "maximum": 0.05})
    estimate_viewpoint: Flag | None = Field(
        None, description="without viewpoint or views, on a support plane: estimate the camera position from "
        "the cloud (default true; stats.estimated_viewpoint)")
    estimate_support_plane: Flag | None = Field(
        None, description="without support_plane: find the table the object stands on among the cloud's "
        "points and plan on it (default true; stats.estimated_support_plane, null when none was found)")
    imply_support_plane: Flag | None = Field(
        None, description="without a support plane, sent or found: keep the hand above the cloud's lowest "
        "point, where the object rests (default true; stats.implied_support_plane); false for an object that "
        "rests on nothing")


class GraspRequestFields(Strict):
    """The request without the cloud (the ``request`` part of a multipart upload)."""

    object_id: DbId | None = None
    category: text_field(100, 1) | None = None  # type: ignore[valid-type]
    task: Annotated[str, Field(pattern=TASK_NAME)]
    frame_id: text_field(200) = ""  # type: ignore[valid-type]
    params: PlanParamsIn = Field(default_factory=PlanParamsIn)


class GraspRequestIn(GraspRequestFields):
    cloud: CloudIn


class JobLinks(BaseModel):
    self: str
    events: str


class JobAccepted(BaseModel):
    job_id: int
    status: JobStatus
    links: JobLinks


class JobErrorOut(BaseModel):
    code: str
    message: str


class JobOut(BaseModel):
    id: int
    status: JobStatus
    stage: str | None
    progress: float
    created_at: str
    started_at: str | None
    finished_at: str | None
    timings: dict[str, float]
    error: JobErrorOut | None
    result: dict[str, Any] | None


# ---------------------------------------------------------------------------------------------------------
# reviews
# ---------------------------------------------------------------------------------------------------------

class ReviewIn(Strict):
    rank: Annotated[Integer, Field(ge=0, le=10_000)]
    verdict: Literal["approved", "rejected"]
    comment: text_field(2000) = ""  # type: ignore[valid-type]


class ReviewOut(BaseModel):
    id: int
    job_id: int
    rank: int
    verdict: Literal["approved", "rejected"]
    comment: str
    reviewer: str
    created_at: str
