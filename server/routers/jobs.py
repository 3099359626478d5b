"""``/v1/jobs``: state, long polling (``?wait=S``), cancellation, Server-Sent Events, artifacts.

Reading: admin and reviewer see every job, a robot its own; cancelling: admin or the owning robot.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Path, Query, Response
from fastapi.responses import StreamingResponse
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from db.models import TERMINAL_STATUSES, Artifact, Job
from db.session import Database
from server.auth import Caller, require
from server.deps import DB, JobId, job_or_404
from server.errors import ApiError
from server.jobs import store
from server.schemas import JobErrorOut, JobOut, JobStatus, iso

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
Reader = Annotated[Caller, Depends(require("reviewer", "robot"))]
Canceller = Annotated[Caller, Depends(require("robot"))]
ARTIFACTS = ("reconstruction.ply", "task_values.npy", "variance.npy", "utility.npy", "region.npy",
             "observed.npy")
ArtifactName = Annotated[str, Path(pattern=r"^[A-Za-z0-9_.\-]{1,64}$", description=", ".join(ARTIFACTS))]
Wait = Annotated[float | None, Query(ge=0, le=60, description="hold the answer up to S seconds for the end")]
LastEventId = Annotated[str | None, Header(alias="Last-Event-ID", description="resume an event stream")]
POLL_SECONDS = 0.05


def job_out(job: Job) -> JobOut:
    error = JobErrorOut(code=job.error_code, message=job.error_message or "") if job.error_code else None
    return JobOut(id=job.id, status=job.status, stage=job.stage, progress=job.progress,
                  created_at=iso(job.created_at), started_at=iso(job.started_at),
                  finished_at=iso(job.finished_at), timings=job.timings or {}, error=error, result=job.result)


def read_job(db: Database, job_id: int, caller: Caller) -> JobOut:
    with db.session() as s:
        return job_out(job_or_404(s, job_id, caller))


async def wait_for_job(db: Database, job_id: int, caller: Caller, seconds: float) -> JobOut:
    """The job once it has ended, or its state when ``seconds`` have passed."""
    deadline = time.monotonic() + seconds
    delay = POLL_SECONDS
    while True:
        job = await run_in_threadpool(read_job, db, job_id, caller)
        if job.status in TERMINAL_STATUSES or time.monotonic() >= deadline:
            return job
        await asyncio.sleep(min(delay, max(0.0, deadline - time.monotonic())))
        delay = min(delay * 1.5, 0.1)  # a primary-key read: cheap enough to poll at 10 Hz


@router.get("", response_model=list[JobOut])
def list_jobs(db: DB, caller: Reader, status: JobStatus | None = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              offset: Annotated[int, Query(ge=0, le=2_147_483_647)] = 0) -> list[JobOut]:
    query = select(Job).order_by(Job.id.desc()).limit(limit).offset(offset)
    if caller.role == "robot":
        query = query.where(Job.owner_key_id == caller.key_id)
    if status is not None:
        query = query.where(Job.status == status)
    with db.session() as s:
        return [job_out(j) for j in s.scalars(query)]


@router.get("/{job_id}", response_model=JobOut)
async def get_job(job_id: JobId, db: DB, caller: Reader, wait: Wait = None) -> JobOut:
    if wait:
        return await wait_for_job(db, job_id, caller, wait)
    return await run_in_threadpool(read_job, db, job_id, caller)


@router.delete("/{job_id}", status_code=204, response_class=Response,
               responses={409: {"description": "the job has already ended"}})
def cancel_job(job_id: JobId, db: DB, caller: Canceller) -> Response:
    with db.session() as s:
        job = job_or_404(s, job_id, caller)
        status = job.status
    if status in TERMINAL_STATUSES or not store.cancel(db, job_id):
        raise ApiError(409, "job_finished", f"job {job_id} has already ended; nothing to cancel",
                       {"job_id": job_id})
    return Response(status_code=204)


@router.get("/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "`stage` events {stage, progress}, then `done` {status}; a "
                                            "stage's first event has the id ATTEMPT.INDEX, which "
                                            "Last-Event-ID resumes after"}})
async def job_events(job_id: JobId, db: DB, caller: Reader,
                     last_event_id: LastEventId = None) -> StreamingResponse:
    await run_in_threadpool(_progress, db, job_id, caller)  # 404 before the stream starts
    resume = _resume_point(last_event_id)

    async def stream() -> AsyncIterator[str]:
        streamed_attempt, streamed = -1, 0  # how much of which attempt's stage log the client has
        last: tuple | None = None
        quiet_since = time.monotonic()
        while True:
            status, stage, progress, log, attempt = await run_in_threadpool(_progress, db, job_id, caller)
            if attempt != streamed_attempt:  # the first poll, or a new attempt (requeued) with a log afresh
                streamed_attempt = attempt
                streamed = resume[1] + 1 if resume is not None and resume[0] == attempt else 0
            for index in range(streamed, len(log)):  # every stage, however short
                entry_stage, entry_progress = log[index]
                last, quiet_since = (entry_stage, entry_progress), time.monotonic()
                yield _sse("stage", {"stage": entry_stage, "progress": entry_progress}, f"{attempt}.{index}")
            streamed = max(streamed, len(log))
            if stage is not None and (stage, round(progress, 3)) != last and status == "running":
                last, quiet_since = (stage, round(progress, 3)), time.monotonic()
                yield _sse("stage", {"stage": stage, "progress": progress})  # no id: resumes after its stage
            if status in TERMINAL_STATUSES:
                yield _sse("done", {"status": status})
                return
            if time.monotonic() - quiet_since > 15:  # keep proxies from closing an idle stream
                quiet_since = time.monotonic()
                yield ": keep-alive\n\n"
            await asyncio.sleep(0.2)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


def _resume_point(last_event_id: str | None) -> tuple[int, int] | None:
    """(attempt, index) of the stage-log entry a reconnecting client saw last, from its Last-Event-ID
    "ATTEMPT.INDEX"; None (replay the log) for anything else."""
    attempt, _, index = (last_event_id or "").strip().partition(".")
    if not (attempt.isdigit() and index.isdigit()):
        return None
    return int(attempt), int(index)


def _progress(db: Database, job_id: int, caller: Caller) -> tuple[str, str | None, float, list, int]:
    with db.session() as s:
        job = job_or_404(s, job_id, caller)
        return job.status, job.stage, job.progress, [list(e) for e in job.stages or []], job.attempts


def _sse(event: str, data: dict, event_id: str | None = None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data)}\n\n"


@router.get("/{job_id}/artifacts/{name}", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}}}})
def get_artifact(job_id: JobId, name: ArtifactName, db: DB, caller: Reader) -> Response:
    with db.session() as s:
        job = job_or_404(s, job_id, caller)
        if job.status != "succeeded":
            raise ApiError(409, "job_not_finished", f"job {job_id} is {job.status}: artifacts exist only for "
                           "succeeded jobs", {"job_id": job_id, "status": job.status})
        row = s.get(Artifact, (job_id, name))
        if row is None:
            raise ApiError(404, "artifact_not_found", f"job {job_id} has no artifact {name!r}; one of "
                           f"{', '.join(ARTIFACTS)}", {"name": name})
        data = row.data
    return Response(data, media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="job{job_id}_{name}"'})
