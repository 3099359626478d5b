"""Task functions: an annotation (points, values, length-scale) -> values on every stored vertex."""

from __future__ import annotations

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from db.arrays import from_npy, to_npy
from db.models import TaskVersion
from server.errors import ApiError, from_pipeline
from server.services.meshes import vertex_areas


def compute(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, values: np.ndarray,
            lengthscale: float | None) -> tuple[np.ndarray, float, float]:
    """(per-vertex values (V,) in [0, 1], the length-scale used (m), graspable area fraction).

    Points are checked against the triangles (within 2 cm of the surface, not of a vertex); 422 with the
    pipeline's code for what it refuses, and never a non-finite value to store."""
    from pipeline.taskfn import TaskError, solve_task

    if len(points) != len(values):
        raise ApiError(422, "length_mismatch", f"{len(points)} points but {len(values)} values: give one "
                       "value per point", {"n_points": len(points), "n_values": len(values)})
    try:
        g, ell = solve_task(vertices, points, values, lengthscale, faces)
    except TaskError as exc:
        raise from_pipeline(exc) from exc
    g = np.asarray(g, np.float64)
    area = vertex_areas(vertices, faces)
    fraction = float(area[g > 0.5].sum() / max(area.sum(), 1e-30))
    return g, float(ell), fraction


def active_versions(session: Session, object_id: int, task: str | None = None) -> list[TaskVersion]:
    """The latest live version of each task of an object (or of one task), by task name."""
    latest = (select(TaskVersion.task, func.max(TaskVersion.version).label("v"))
              .where(TaskVersion.object_id == object_id, TaskVersion.deleted_at.is_(None))
              .group_by(TaskVersion.task))
    if task is not None:
        latest = latest.where(TaskVersion.task == task)
    sub = latest.subquery()
    rows = session.scalars(select(TaskVersion).join(sub, (TaskVersion.task == sub.c.task)
                                                    & (TaskVersion.version == sub.c.v))
                           .where(TaskVersion.object_id == object_id).order_by(TaskVersion.task))
    return list(rows)


def get_version(session: Session, object_id: int, task: str, version: int | None = None) -> TaskVersion:
    """One live version (the latest by default); 404 ``task_not_found`` otherwise."""
    if version is None:
        rows = active_versions(session, object_id, task)
        row = rows[0] if rows else None
    else:
        row = session.scalars(select(TaskVersion).where(
            TaskVersion.object_id == object_id, TaskVersion.task == task, TaskVersion.version == version,
            TaskVersion.deleted_at.is_(None))).first()
    if row is None:
        which = f"version {version} of task" if version is not None else "task"
        raise ApiError(404, "task_not_found", f"object {object_id} has no {which} {task!r}",
                       {"object_id": object_id, "task": task})
    return row


def next_version(session: Session, object_id: int, task: str) -> int:
    current = session.scalar(select(func.max(TaskVersion.version))
                             .where(TaskVersion.object_id == object_id, TaskVersion.task == task))
    return int(current or 0) + 1


def vertex_values(row: TaskVersion, n_vertices: int) -> np.ndarray:
    return from_npy(row.vertex_values, "f", (n_vertices,))


def encode_values(g: np.ndarray) -> bytes:
    return to_npy(np.asarray(g, np.float64))
