"""Shared route dependencies and look-ups."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request
from sqlalchemy.orm import Session

from db.models import Job, RefObject
from db.session import Database
from server.auth import Caller
from server.errors import ApiError

ObjectId = Annotated[int, Path(ge=1, le=2_147_483_647, description="object id")]
JobId = Annotated[int, Path(ge=1, le=2_147_483_647, description="job id")]
TaskName = Annotated[str, Path(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$", description="task name")]


def get_db(request: Request) -> Database:
    return request.app.state.db


DB = Annotated[Database, Depends(get_db)]


def object_or_404(session: Session, object_id: int) -> RefObject:
    obj = session.get(RefObject, object_id)
    if obj is None:
        raise ApiError(404, "object_not_found", f"no reference object with id {object_id}",
                       {"object_id": object_id})
    return obj


def job_or_404(session: Session, job_id: int, caller: Caller) -> Job:
    """The job, if the caller may see it (a robot sees only its own jobs: others are 404 to it)."""
    job = session.get(Job, job_id)
    if job is None or (caller.role == "robot" and job.owner_key_id != caller.key_id):
        raise ApiError(404, "job_not_found", f"no job with id {job_id}", {"job_id": job_id})
    return job
