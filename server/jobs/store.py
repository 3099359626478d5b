"""Job state transitions in the database, shared by every runner and worker.

A worker *claims* a queued job (one atomic UPDATE, so two workers never run the same job) and gets the attempt
number; every later write of that worker is conditioned on (status == running, attempts == its attempt), so a
worker that was given up for lost, or whose job was cancelled, cannot overwrite the job's newer state.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Collection
from datetime import datetime, timedelta
from typing import Any

import psutil
from sqlalchemy import delete, func, select, update

from db.models import Artifact, Job, utcnow
from db.session import Database

log = logging.getLogger("tigrasp.jobs")


def worker_id(pid: int | None = None) -> str:
    """``host:pid`` of this process (or of a process ``pid`` on this host): lets the watchdog tell a dead
    local worker at once."""
    return f"{socket.gethostname()}:{os.getpid() if pid is None else pid}"


def claim(db: Database, job_id: int, worker: str) -> int | None:
    """queued -> running for this worker; the attempt number, or None if the job is not queued any more."""
    now = utcnow()
    with db.write() as s:
        done = s.execute(update(Job).where(Job.id == job_id, Job.status == "queued").values(
            status="running", attempts=Job.attempts + 1, worker=worker, heartbeat_at=now,
            started_at=func.coalesce(Job.started_at, now), stage="starting", progress=0.0, stages=[]))
        if done.rowcount != 1:
            return None
        return int(s.scalar(select(Job.attempts).where(Job.id == job_id)))


def _mine(job_id: int, attempt: int) -> Any:
    return (Job.id == job_id) & (Job.status == "running") & (Job.attempts == attempt)


def touch(db: Database, job_id: int, attempt: int, stage: str | None = None, progress: float | None = None,
          stages: list | None = None) -> bool:
    """Heartbeat (and progress, and the stage log); False when the job is no longer this worker's
    (cancelled or taken over)."""
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if stages is not None:
        values["stages"] = stages
    if stage is not None:
        values["stage"] = stage[:64]
    if progress is not None:
        values["progress"] = float(min(max(progress, 0.0), 1.0))
    with db.write() as s:
        return s.execute(update(Job).where(_mine(job_id, attempt)).values(**values)).rowcount == 1


def finish(db: Database, job_id: int, attempt: int, result: dict, timings: dict[str, float],
           artifacts: dict[str, bytes], reference_object_id: int, task_version: int, stages: list) -> bool:
    """running -> succeeded with its result, artifacts and final stage log; False when the job is no longer
    this worker's."""
    with db.write() as s:
        done = s.execute(update(Job).where(_mine(job_id, attempt)).values(
            status="succeeded", stage="done", progress=1.0, finished_at=utcnow(), result=result,
            timings=timings, reference_object_id=reference_object_id, task_version=task_version,
            stages=stages))
        if done.rowcount != 1:
            return False
        s.execute(delete(Artifact).where(Artifact.job_id == job_id))
        s.add_all([Artifact(job_id=job_id, name=name, data=data) for name, data in artifacts.items()])
        return True


def fail(db: Database, job_id: int, attempt: int, code: str, message: str, timings: dict[str, float]) -> bool:
    with db.write() as s:
        return s.execute(update(Job).where(_mine(job_id, attempt)).values(
            status="failed", finished_at=utcnow(), error_code=code[:64], error_message=message[:4000],
            timings=timings)).rowcount == 1


def _worker_alive(worker: str | None) -> bool | None:
    """True/False for a worker process on this host; None when it runs elsewhere (only heartbeats tell)."""
    if not worker or ":" not in worker:
        return None
    host, pid = worker.rsplit(":", 1)
    if host != socket.gethostname() or not pid.isdigit():
        return None
    try:
        return psutil.Process(int(pid)).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _aware(t: datetime | None) -> datetime | None:
    """A stored time as an aware UTC datetime: SQLite gives naive ones, PostgreSQL (timestamptz) aware."""
    return t if t is None or t.tzinfo else t.replace(tzinfo=utcnow().tzinfo)


def recover(db: Database, stale_after: float, timeout: float, spared: Collection[str] = ()) -> list[int]:
    """Find running jobs whose worker is gone (dead local process, or no heartbeat for ``stale_after`` s, also
    from a process still alive: its job ended without recording it, as when the database was away):
    requeue those with attempts left, fail the others with ``worker_lost``; fail with ``job_timeout`` those
    running for more than ``timeout`` s (a hung worker). A dead worker in ``spared`` was stopped by its runner
    for another worker's death: its job is requeued and that attempt does not count. Returns the requeued
    ids."""
    now = utcnow()
    with db.session() as s:
        running = s.execute(select(Job.id, Job.attempts, Job.max_attempts, Job.worker, Job.heartbeat_at,
                                   Job.started_at).where(Job.status == "running")).all()
    requeued = []
    for job_id, attempts, max_attempts, worker, beat, started in running:
        alive = _worker_alive(worker)
        beat, started = _aware(beat), _aware(started)
        silent = beat is None or now - beat > timedelta(seconds=stale_after)
        lost = alive is False or silent  # a live process whose job stopped beating has dropped it
        overdue = started is not None and now - started > timedelta(seconds=timeout)
        if not (lost or overdue):
            continue
        values: dict[str, Any]
        if overdue:
            values = {"status": "failed", "finished_at": now, "error_code": "job_timeout",
                      "error_message": f"the job ran longer than {timeout:g} s (worker {worker}); send a "
                                       "smaller cloud or raise TIGRASP_JOB_TIMEOUT_SECONDS"}
        elif alive is False and worker in spared:
            values = {"status": "queued", "worker": None, "stage": "requeued", "progress": 0.0,
                      "attempts": attempts - 1}
        elif attempts < max_attempts:
            values = {"status": "queued", "worker": None, "stage": "requeued", "progress": 0.0}
        else:
            values = {"status": "failed", "finished_at": now, "error_code": "worker_lost",
                      "error_message": f"the worker {worker} stopped while running this job (attempt "
                                       f"{attempts} of {max_attempts}); submit the request again"}
        with db.write() as s:
            changed = s.execute(update(Job).where(_mine(job_id, attempts), Job.worker == worker)
                                .values(**values)).rowcount
        if changed:
            why = "overdue" if overdue else "stopped for a sibling" if "attempts" in values else "lost"
            log.warning("job %s: worker %s %s -> %s", job_id, worker, why, values["status"])
            if values["status"] == "queued":
                requeued.append(job_id)
    return requeued


def queued_ids(db: Database) -> list[int]:
    with db.session() as s:
        return list(s.scalars(select(Job.id).where(Job.status == "queued").order_by(Job.id)))


def cancel(db: Database, job_id: int) -> bool:
    """queued|running -> cancelled; False when the job had already ended."""
    with db.write() as s:
        return s.execute(update(Job).where(Job.id == job_id, Job.status.in_(("queued", "running"))).values(
            status="cancelled", finished_at=utcnow(), error_code="cancelled",
            error_message="cancelled by request")).rowcount == 1
