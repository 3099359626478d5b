"""The Celery runner with real parts: Redis at 127.0.0.1:6379, PostgreSQL, and `tigrasp worker` processes.
A worker killed mid-job leaves its job running in the database; the API's watchdog requeues it and the next
worker finishes it. A job whose broker message was lost is sent again."""

from __future__ import annotations

import os
import signal
import subprocess
import time
import uuid

import httpx
import psutil
import pytest
import redis
from tigrasp_live import PLAN, REDIS_URL, TIGRASP, World, live_server, pg_schema

from cli.worker import MIN_WORKER_LIFETIME
from db.models import Job
from db.session import Database

QUEUE = "tigrasp-test-" + uuid.uuid4().hex[:8]


@pytest.fixture(scope="module")
def stack():
    with pg_schema() as url, live_server(database_url=url, queue="celery", redis_url=REDIS_URL,
                                          celery_queue=QUEUE, watch_seconds=0.5,
                                          stale_after_seconds=3.0) as live:
        env = {**os.environ, "TIGRASP_DATABASE_URL": url, "TIGRASP_REDIS_URL": REDIS_URL,
               "TIGRASP_CELERY_QUEUE": QUEUE, "TIGRASP_HEARTBEAT_SECONDS": "1"}
        workers: list[subprocess.Popen] = []
        detached: list[int] = []

        def start_worker(in_a_shell: bool = False, *options: str, **settings: str) -> subprocess.Popen:
            """A worker process (with more command-line options, and TIGRASP_* settings); in_a_shell:
            started in the background of a shell (`tigrasp worker &`) which prints its pid and stays until
            its stdin is closed, as a login shell until logout."""
            command = [TIGRASP, "worker", "--log-level", "WARNING", *options]
            if in_a_shell:
                shell = subprocess.Popen(["bash", "-c", '"$@" >/dev/null 2>&1 </dev/null & echo $!; read _',
                                          "bash", *command], env=env, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True)
                detached.append(int(shell.stdout.readline()))
                return shell
            proc = subprocess.Popen(command, env={**env, **settings}, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE)
            workers.append(proc)
            return proc

        db = Database(url)
        try:
            yield World(live.url, live.admin_key), db, start_worker, workers
        finally:
            _stop_workers(workers)
            for pid in detached:
                _stop(pid)
            db.dispose()
            redis.Redis.from_url(REDIS_URL).delete(QUEUE)


def _stop_workers(workers: list[subprocess.Popen]) -> None:
    for proc in workers:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=30)


def _stop(pid: int, timeout: float = 30) -> None:
    """SIGTERM a process that is not our child, and wait until it is gone."""
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + timeout
    while psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, f"worker {pid} did not stop"
        time.sleep(0.1)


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
    _stop_workers(workers)
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    redis.Redis.from_url(REDIS_URL).delete(QUEUE)  # as a Redis restart without persistence would
    start_worker()
    assert world.robot.wait(job.id, timeout=180).status == "succeeded"


def test_a_worker_outlives_the_shell_that_started_it(stack) -> None:
    world, _, start_worker, workers = stack
    _stop_workers(workers)
    shell = start_worker(in_a_shell=True)
    pid = psutil.Process(shell.pid).children()[0].pid
    try:
        first = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
        assert world.robot.wait(first.id, timeout=180).status == "succeeded"  # the worker is up
        shell.stdin.close()  # the shell exits (its user logged out)
        shell.wait(timeout=10)
        time.sleep(3.0)  # longer than a pool worker takes to notice its parent is gone
        assert psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        second = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
        assert world.robot.wait(second.id, timeout=180).status == "succeeded"
    finally:
        _stop(pid)


def test_a_worker_ends_a_job_past_its_timeout_itself_and_takes_the_next(stack) -> None:
    """The API's watchdog fails an overdue job in the database, but only the worker can stop computing it:
    with a 0.5 s timeout each job is ended by its worker (its id in the message), which goes on to the next
    one (it had planned on, whatever the timeout)."""
    world, _, start_worker, workers = stack
    _stop_workers(workers)
    worker = start_worker(False, TIGRASP_JOB_TIMEOUT_SECONDS="0.5")
    for _ in range(2):
        job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
        final = world.robot.wait(job.id, timeout=120)
        assert final.status == "failed" and final.error["code"] == "job_timeout", final.error
        assert f":{worker.pid})" in final.error["message"]
    _stop_workers(workers)


def _spawned(parent: psutil.Process) -> set[int]:
    """The pids of a process's live multiprocessing workers (not its resource tracker)."""
    pids = set()
    for child in parent.children():
        try:
            if child.status() != psutil.STATUS_ZOMBIE and "spawn_main" in " ".join(child.cmdline()):
                pids.add(child.pid)
        except psutil.Error:  # gone, or a zombie, as we looked
            continue
    return pids


def test_a_worker_of_several_that_dies_is_replaced(stack) -> None:
    """`tigrasp worker --concurrency 2`: a worker killed (or gone out of a stuck job) after its start-up is
    replaced, so the capacity holds; the replacement takes jobs."""
    world, _, start_worker, workers = stack
    _stop_workers(workers)
    parent = psutil.Process(start_worker(False, "--concurrency", "2").pid)
    deadline = time.monotonic() + 60
    while len(_spawned(parent)) < 2:
        assert time.monotonic() < deadline, "the workers did not start"
        time.sleep(0.2)
    first = _spawned(parent)
    time.sleep(MIN_WORKER_LIFETIME + 0.5)  # a worker that dies sooner failed to start: it is not replaced
    os.kill(min(first), signal.SIGKILL)
    while not _spawned(parent) - first:
        assert time.monotonic() < deadline + 30, "no worker replaced the killed one"
        time.sleep(0.2)
    assert len(_spawned(parent)) == 2
    for _ in range(2):
        job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
        assert world.robot.wait(job.id, timeout=180).status == "succeeded"
    _stop_workers(workers)
