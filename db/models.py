"""The schema: API keys, reference objects (+ cached precomputation), versioned task functions, jobs,
artifacts, reviews. Arrays are ``.npy`` bytes (see ``db.arrays``); times are UTC."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

ROLES = ("admin", "annotator", "reviewer", "robot")
JOB_STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL_STATUSES = ("succeeded", "failed", "cancelled")
# SQLite reuses the highest deleted rowid unless the key is AUTOINCREMENT: a queued job, a result or a review
# naming a deleted object (or key, job...) would then name its successor. PostgreSQL sequences never reuse.
NO_REUSED_IDS = {"sqlite_autoincrement": True}


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: DateTime(timezone=True), dict: JSON, list: JSON, bytes: LargeBinary}


class ApiKey(Base):
    """A key, stored only as the SHA-256 of its secret; ``source``: ``api`` or ``env`` (TIGRASP_ADMIN_KEY)."""

    __tablename__ = "api_keys"
    __table_args__ = NO_REUSED_IDS

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(20))
    key_hash: Mapped[str] = mapped_column(String(64), unique=True)
    source: Mapped[str] = mapped_column(String(10), default="api")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)


class RefObject(Base):
    """A reference object: its mesh (object frame, metres) and the metadata the API reports."""

    __tablename__ = "objects"
    __table_args__ = NO_REUSED_IDS

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    category: Mapped[str] = mapped_column(String(100), index=True)
    source: Mapped[str] = mapped_column(String(10))  # "mesh" | "cloud"
    filename: Mapped[str] = mapped_column(String(300), default="")
    up: Mapped[list] = mapped_column(JSON)
    vertices: Mapped[bytes] = mapped_column(LargeBinary)  # (V, 3) float64
    faces: Mapped[bytes] = mapped_column(LargeBinary)  # (F, 3) int64
    mesh_hash: Mapped[str] = mapped_column(String(64), index=True)  # sha256 of vertices, faces and up
    n_vertices: Mapped[int] = mapped_column(Integer)
    n_faces: Mapped[int] = mapped_column(Integer)
    bbox_min: Mapped[list] = mapped_column(JSON)
    bbox_max: Mapped[list] = mapped_column(JSON)
    area: Mapped[float] = mapped_column(Float)
    watertight: Mapped[bool] = mapped_column(Boolean)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    tasks: Mapped[list[TaskVersion]] = relationship(back_populates="object", cascade="all, delete-orphan",
                                                    passive_deletes=True)


class ReferenceCache(Base):
    """``ReferenceModel.to_bytes()`` of a reference (spectral basis, descriptors), keyed by the mesh hash."""

    __tablename__ = "reference_cache"

    mesh_hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    seconds: Mapped[float] = mapped_column(Float, default=0.0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TaskVersion(Base):
    """One version of a task function: the annotation and the values it yields on every stored vertex."""

    __tablename__ = "task_versions"
    __table_args__ = (UniqueConstraint("object_id", "task", "version"), NO_REUSED_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("objects.id", ondelete="CASCADE"))
    task: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    points: Mapped[list] = mapped_column(JSON)  # (P, 3) metres, object frame
    values: Mapped[list] = mapped_column(JSON)  # (P,) in [0, 1]
    lengthscale: Mapped[float] = mapped_column(Float)
    description: Mapped[str] = mapped_column(Text, default="")
    vertex_values: Mapped[bytes] = mapped_column(LargeBinary)  # (V,) float64 in [0, 1]
    graspable_fraction: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    deleted_at: Mapped[datetime | None] = mapped_column(default=None)

    object: Mapped[RefObject] = relationship(back_populates="tasks")


class Job(Base):
    """A grasp request and its life: queued -> running -> succeeded | failed | cancelled.

    ``attempts`` counts claims by workers; ``worker`` ("host:pid") and ``heartbeat_at`` let a watchdog find a
    job whose worker died. Writes of a worker are conditioned on (status == running, attempts == its claim).
    """

    __tablename__ = "jobs"
    __table_args__ = (UniqueConstraint("owner_key_id", "idempotency_key"), Index("ix_jobs_status", "status"),
                      NO_REUSED_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    owner_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    idempotency_key: Mapped[str | None] = mapped_column(String(200))
    request_hash: Mapped[str] = mapped_column(String(64))
    object_id: Mapped[int | None] = mapped_column(Integer)  # requested (None when by category)
    category: Mapped[str | None] = mapped_column(String(100))
    task: Mapped[str] = mapped_column(String(64))
    task_version: Mapped[int | None] = mapped_column(Integer)
    reference_object_id: Mapped[int | None] = mapped_column(Integer)  # the reference actually used
    frame_id: Mapped[str] = mapped_column(String(200), default="")
    params: Mapped[dict] = mapped_column(JSON)
    cloud: Mapped[bytes] = mapped_column(LargeBinary)  # (N, 3) or (N, 6) float64
    status: Mapped[str] = mapped_column(String(12), default="queued")
    stage: Mapped[str | None] = mapped_column(String(64), default=None)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stages: Mapped[list] = mapped_column(JSON, default=list)  # [[stage, progress], ...] of this attempt
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=2)
    worker: Mapped[str | None] = mapped_column(String(200), default=None)
    heartbeat_at: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(default=None)
    finished_at: Mapped[datetime | None] = mapped_column(default=None)
    timings: Mapped[dict] = mapped_column(JSON, default=dict)
    error_code: Mapped[str | None] = mapped_column(String(64), default=None)
    error_message: Mapped[str | None] = mapped_column(Text, default=None)
    result: Mapped[dict | None] = mapped_column(JSON, default=None)


class Artifact(Base):
    __tablename__ = "artifacts"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class Review(Base):
    __tablename__ = "reviews"
    __table_args__ = NO_REUSED_IDS

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    rank: Mapped[int] = mapped_column(Integer)
    verdict: Mapped[str] = mapped_column(String(10))
    comment: Mapped[str] = mapped_column(Text, default="")
    reviewer: Mapped[str] = mapped_column(String(200))
    reviewer_key_id: Mapped[int | None] = mapped_column(ForeignKey("api_keys.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
