"""The job store's state rules, on real SQLite and PostgreSQL databases (PostgreSQL gives aware datetimes,
SQLite naive ones): one claim per job, writes only by the claimant, lost and overdue jobs recovered."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from datetime import timedelta

import numpy as np
import pytest
from tigrasp_live import pg_schema

from db.arrays import to_npy
from db.models import Job, utcnow
from db.session import Database
from server.jobs import store


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request, tmp_path):
    with contextlib.ExitStack() as stack:
        url = f"sqlite:///{tmp_path / 'store.db'}" if request.param == "sqlite" else \
            stack.enter_context(pg_schema())
        database = Database(url)
        database.migrate()
        yield database
        database.dispose()


def new_job(db: Database, **values) -> int:
    with db.write() as s:
        job = Job(request_hash="h", task="pour", params={}, cloud=to_npy(np.zeros((50, 3))), **values)
        s.add(job)
        s.flush()
        return job.id


def status(db: Database, job_id: int) -> Job:
    with db.session() as s:
        return s.get(Job, job_id)


def _dead_worker() -> str:
    """The worker id of a process on this host that has exited."""
    pid = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                         text=True, check=True).stdout.strip()
    return store.worker_id(int(pid))


def test_one_claim_per_job_and_only_the_claimant_writes(db: Database) -> None:
    job_id = new_job(db)
    attempt = store.claim(db, job_id, "a:1")
    assert attempt == 1 and store.claim(db, job_id, "b:2") is None
    assert store.touch(db, job_id, attempt, "reconstruct", 0.3)
    assert not store.touch(db, job_id, attempt + 1)  # a stale claim writes nothing
    assert store.cancel(db, job_id)
    assert not store.finish(db, job_id, attempt, {}, {}, {}, 1, 1, [])  # cancelled: the result is dropped
    assert status(db, job_id).status == "cancelled"


def test_dead_local_workers_are_requeued_then_failed(db: Database) -> None:
    dead = _dead_worker()
    retry = new_job(db, status="running", attempts=1, max_attempts=2, worker=dead, started_at=utcnow())
    spent = new_job(db, status="running", attempts=2, max_attempts=2, worker=dead, started_at=utcnow())
    alive = new_job(db, status="running", attempts=1, worker=store.worker_id(), started_at=utcnow(),
                    heartbeat_at=utcnow())
    assert store.recover(db, stale_after=60, timeout=900) == [retry]
    assert status(db, retry).status == "queued" and status(db, spent).error_code == "worker_lost"
    assert status(db, alive).status == "running"


def test_a_worker_stopped_for_a_siblings_death_costs_its_job_no_attempt(db: Database) -> None:
    stopped = _dead_worker()
    last = new_job(db, status="running", attempts=2, max_attempts=2, worker=stopped, started_at=utcnow())
    alive = new_job(db, status="running", attempts=1, worker=store.worker_id(), started_at=utcnow(),
                    heartbeat_at=utcnow())
    assert store.recover(db, stale_after=60, timeout=900, spared={stopped, store.worker_id()}) == [last]
    assert status(db, last).status == "queued" and status(db, last).attempts == 1
    assert status(db, alive).status == "running"  # spared names it, but it runs


def test_silent_remote_and_overdue_jobs(db: Database) -> None:
    old = utcnow() - timedelta(seconds=120)
    silent = new_job(db, status="running", attempts=1, worker="elsewhere:7", heartbeat_at=old,
                     started_at=old)
    beating = new_job(db, status="running", attempts=1, worker="elsewhere:8", heartbeat_at=utcnow(),
                      started_at=old)
    hung = new_job(db, status="running", attempts=1, worker=f"{store.worker_id()}", heartbeat_at=utcnow(),
                   started_at=utcnow() - timedelta(hours=1))
    here = new_job(db, status="running", attempts=1, worker=store.worker_id(), heartbeat_at=old,
                   started_at=old)  # its process lives on, but the job stopped beating: dropped
    assert sorted(store.recover(db, stale_after=60, timeout=900)) == sorted([silent, here])
    assert status(db, beating).status == "running"
    assert status(db, hung).status == "failed" and status(db, hung).error_code == "job_timeout"
