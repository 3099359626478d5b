"""The Celery runner with real parts: Redis at 127.0.0.1:6379, PostgreSQL, and `tigrasp worker` processes.
A worker killed mid-job leaves its job running in the database; the API's watchdog requeues it and the next
worker finishes it. A job whose broker message was lost is sent again."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest
import redis
from tigrasp_live import PLAN, REDIS_URL, World, live_server, pg_schema

from db.models import Job
from db.session import Database

QUEUE = "tigrasp-test-" + uuid.uuid4().hex[:8]
TIGRASP = shutil.which("tigrasp") or str(Path(sys.executable).with_name("tigrasp"))


@pytest.fixture(scope="module")
def stack():
    with pg_schema() as url, live_server(database_url=url, queue="celery", redis_url=REDIS_URL,
                                          celery_queue=QUEUE, watch_seconds=0.5,
                                          stale_after_seconds=3.0) as live:
        env = {**os.environ, "TIGRASP_DATABASE_URL": url, "TIGRASP_REDIS_URL": REDIS_URL,
               "TIGRASP_CELERY_QUEUE": QUEUE, "TIGRASP_HEARTBEAT_SECONDS": "1"}
        workers: list[subprocess.Popen] = []

        def start_worker() -> subprocess.Popen:
            proc = subprocess.Popen([TIGRASP, "worker", "--log-level", "WARNING"], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            workers.append(proc)
            return proc

        db = Database(url)
        try:
            yield World(live.url, live.admin_key), db, start_worker, workers
        finally:
            for proc in workers:
                if proc.poll() is None:
                    proc.terminate()
                    proc.wait(timeout=30)
            db.dispose()
            redis.Redis.from_url(REDIS_URL).delete(QUEUE)


def _wait_status(db: Database, job_id: int, status: str, timeout: float = 90) -> Job:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with db.session() as s:
            job = s.get(Job, job_id)
        if job.status == status:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} is {job.status}, not {status}")


def test_health_reports_celery(stack) -> None:
    world, _, _, _ = stack
    assert httpx.get(world.url + "/health").json()["queue"] == "celery"


def test_a_worker_process_runs_the_job(stack) -> None:
    world, db, start_worker, _ = stack
    worker = start_worker()
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    final = world.robot.wait(job.id, timeout=180)
    assert final.status == "succeeded" and final.result.grasps
    with db.session() as s:
        assert s.get(Job, job.id).worker.endswith(f":{worker.pid}")  # solo pool: the job ran in that process


def test_a_killed_worker_job_is_recovered_by_the_next_worker(stack) -> None:
    world, db, start_worker, _ = stack
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    running = _wait_status(db, job.id, "running")
    pid = int(running.worker.rsplit(":", 1)[1])
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    requeued = _wait_status(db, job.id, "queued", timeout=30)  # the watchdog saw the dead worker
    assert requeued.stage == "requeued" and requeued.attempts == 1
    start_worker()
    final = world.robot.wait(job.id, timeout=180)
    assert final.status == "succeeded"
    with db.session() as s:
        assert s.get(Job, job.id).attempts == 2


def test_a_job_whose_message_was_lost_is_sent_again(stack) -> None:
    world, _, start_worker, workers = stack
    for proc in workers:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=30)
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    redis.Redis.from_url(REDIS_URL).delete(QUEUE)  # as a Redis restart without persistence would
    start_worker()
    assert world.robot.wait(job.id, timeout=180).status == "succeeded"
