"""``/v1/objects/{id}/tasks``: versioned task functions (write: annotator; read: every role)."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends, Query, Response
from sqlalchemy import update

from db.models import TaskVersion, utcnow
from server.auth import Caller, require
from server.deps import DB, ObjectId, TaskName, object_or_404
from server.errors import ApiError
from server.schemas import TaskIn, TaskOut, TaskValues, iso
from server.services import meshes, tasks

router = APIRouter(prefix="/v1/objects/{object_id}/tasks", tags=["tasks"])
Reader = Annotated[Caller, Depends(require("annotator", "reviewer", "robot"))]
Writer = Annotated[Caller, Depends(require("annotator"))]


def task_out(row: TaskVersion) -> TaskOut:
    return TaskOut(object_id=row.object_id, task=row.task, version=row.version, points=row.points,
                   values=row.values, lengthscale=row.lengthscale, description=row.description,
                   graspable_fraction=row.graspable_fraction, updated_at=iso(row.created_at))


@router.put("/{task}", response_model=TaskOut, responses={201: {"model": TaskOut,
                                                                "description": "first version"}})
def put_task(object_id: ObjectId, task: TaskName, body: TaskIn, db: DB, _: Writer,
             response: Response) -> TaskOut:
    """Each PUT stores a new version; earlier versions stay readable with ``?version=``."""
    with db.session() as s:
        vertices, faces = meshes.mesh_arrays(object_or_404(s, object_id))
    points = np.asarray(body.points, float).reshape(-1, 3)
    values = np.asarray(body.values, float)
    g, ell, fraction = tasks.compute(vertices, faces, points, values, body.lengthscale)
    with db.write() as s:
        object_or_404(s, object_id)
        first = not tasks.active_versions(s, object_id, task)
        row = TaskVersion(object_id=object_id, task=task, version=tasks.next_version(s, object_id, task),
                          points=points.tolist(), values=[float(v) for v in body.values], lengthscale=ell,
                          description=body.description, vertex_values=tasks.encode_values(g),
                          graspable_fraction=fraction)
        s.add(row)
    response.status_code = 201 if first else 200
    return task_out(row)


@router.get("", response_model=list[TaskOut])
def list_tasks(object_id: ObjectId, db: DB, _: Reader) -> list[TaskOut]:
    with db.session() as s:
        object_or_404(s, object_id)
        return [task_out(r) for r in tasks.active_versions(s, object_id)]


@router.get("/{task}", response_model=TaskOut)
def get_task(object_id: ObjectId, task: TaskName, db: DB, _: Reader,
             version: Annotated[int | None, Query(ge=1, le=2_147_483_647)] = None) -> TaskOut:
    with db.session() as s:
        object_or_404(s, object_id)
        return task_out(tasks.get_version(s, object_id, task, version))


@router.get("/{task}/values", response_model=TaskValues)
def get_task_values(object_id: ObjectId, task: TaskName, db: DB, _: Reader,
                    version: Annotated[int | None, Query(ge=1, le=2_147_483_647)] = None) -> TaskValues:
    """One value in [0, 1] per stored vertex of the object (vertex order of its mesh)."""
    with db.session() as s:
        obj = object_or_404(s, object_id)
        row = tasks.get_version(s, object_id, task, version)
        return TaskValues(values=tasks.vertex_values(row, obj.n_vertices).tolist())


@router.delete("/{task}", status_code=204, response_class=Response)
def delete_task(object_id: ObjectId, task: TaskName, db: DB, _: Writer) -> Response:
    with db.write() as s:
        object_or_404(s, object_id)
        gone = s.execute(update(TaskVersion).where(
            TaskVersion.object_id == object_id, TaskVersion.task == task, TaskVersion.deleted_at.is_(None),
        ).values(deleted_at=utcnow()))
        if gone.rowcount == 0:
            raise ApiError(404, "task_not_found", f"object {object_id} has no task {task!r}",
                           {"object_id": object_id, "task": task})
    return Response(status_code=204)
