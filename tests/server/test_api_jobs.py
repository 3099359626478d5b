"""The local runner under load and after crashes: concurrent requests all complete; a killed worker's job, and
jobs left running by a dead server, are retried or failed with a reason; a category request gets past its
references that cannot be prepared."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import psutil
import pytest
from sqlalchemy import select
from tigrasp_live import PLAN, World, cylinder, live_server, middle_band

from client import TigraspClient
from db.arrays import to_npy
from db.models import TERMINAL_STATUSES, Job, ReferenceCache, RefObject, TaskVersion
from db.session import Database
from server.jobs.store import worker_id
from server.services.meshes import new_object

FAST = {"watch_seconds": 0.5, "stale_after_seconds": 30.0}


@pytest.fixture(scope="module")
def db_url(tmp_path_factory) -> str:
    return f"sqlite:///{tmp_path_factory.mktemp('db') / 'jobs.db'}"


@pytest.fixture(scope="module")
def world(db_url):
    with live_server(database_url=db_url, workers=2, **FAST) as live:
        yield World(live.url, live.admin_key)


def test_twenty_concurrent_requests_all_complete(world: World) -> None:
    def one(i: int) -> str:
        with TigraspClient(world.url, world.keys["robot"].key) as robot:
            job = robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN,
                                       frame_id=f"request-{i}")
            job = robot.wait(job.id, timeout=240)
            assert job.result is None or job.result.frame_id == f"request-{i}"
            return job.status

    with ThreadPoolExecutor(20) as pool:
        statuses = list(pool.map(one, range(20)))
    assert statuses == ["succeeded"] * 20


def _running_worker_pid(db: Database, job_id: int, timeout: float = 60) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with db.session() as s:
            job = s.get(Job, job_id)
            if job.status == "running" and job.worker:
                return int(job.worker.rsplit(":", 1)[1])
        time.sleep(0.02)
    raise AssertionError(f"job {job_id} never ran")


def test_a_killed_worker_process_job_is_retried(world: World, db_url: str) -> None:
    db = Database(db_url)
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    os.kill(_running_worker_pid(db, job.id), signal.SIGKILL)
    final = world.robot.wait(job.id, timeout=180)
    assert final.status == "succeeded"
    with db.session() as s:
        assert s.get(Job, job.id).attempts == 2
    db.dispose()


def _pair_running_together(world: World, db: Database, tries: int = 3) -> tuple[list, list[int]]:
    """Two grasp jobs and their worker pids, caught at a moment when both run, each in its own worker. A pair
    can run one after the other (a worker of a pool just replaced still importing while its sibling takes
    both jobs): it is left to finish, and another pair is sent."""
    for attempt in range(tries):
        jobs = [world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN,
                                           frame_id=f"beside-{attempt}-{i}") for i in range(2)]
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with db.session() as s:
                rows = [s.get(Job, job.id) for job in jobs]
                workers = [row.worker for row in rows if row.status == "running" and row.worker]
                finished = all(row.status in TERMINAL_STATUSES for row in rows)
            if len(set(workers)) == 2:
                return jobs, [int(w.rsplit(":", 1)[1]) for w in workers]
            if finished:
                break
            time.sleep(0.01)
    raise AssertionError(f"no pair of {tries} ran together")


def test_a_job_beside_a_killed_worker_loses_no_attempt(world: World, db_url: str) -> None:
    db = Database(db_url)
    (victim, sibling), pids = _pair_running_together(world, db)
    assert victim.id != sibling.id
    os.kill(pids[0], signal.SIGKILL)  # the executor then terminates the sibling's worker too
    finals = [world.robot.wait(job.id, timeout=180) for job in (victim, sibling)]
    assert [f.status for f in finals] == ["succeeded", "succeeded"]
    with db.session() as s:
        assert [s.get(Job, job.id).attempts for job in (victim, sibling)] == [2, 1]
    db.dispose()


def _exited(process: psutil.Process) -> bool:
    """Dead: a zombie, or already reaped (by the executor, between two looks)."""
    try:
        return process.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _pool_workers() -> list[psutil.Process]:
    """The local runner's worker processes (spawned children of this test process, which hosts the server)."""
    return [p for p in psutil.Process().children() if "spawn_main" in " ".join(p.cmdline())]


def test_a_worker_killed_while_idle_costs_the_next_job_no_attempt(world: World, db_url: str) -> None:
    victim = _pool_workers()[0]
    victim.kill()
    while not _exited(victim):  # dead before the request, though the executor may not have noticed yet
        time.sleep(0.005)
    db = Database(db_url)
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    final = world.robot.wait(job.id, timeout=180)
    assert final.status == "succeeded"
    with db.session() as s:
        assert s.get(Job, job.id).attempts == 1  # not claimed by a sibling of the dead worker
    db.dispose()


def _dead_worker() -> str:
    """``host:pid`` of a process that has exited (what a crashed worker leaves behind)."""
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    return worker_id().rsplit(":", 1)[0] + ":" + proc.stdout.strip()


def test_jobs_left_running_by_a_dead_server_are_recovered(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'restart.db'}"
    with live_server(database_url=url, workers=1, **FAST) as live:
        world = World(live.url, live.admin_key)
    db = Database(url)
    ids = []
    with db.write() as s:  # as a crash leaves them: running, claimed by a process that is gone
        for attempts in (1, 2):
            job = Job(owner_key_id=world.keys["robot"].id, request_hash=f"crash-{attempts}",
                      object_id=world.object.id, task="pour", task_version=world.task.version,
                      params=PLAN, cloud=to_npy(world.cloud), status="running", attempts=attempts,
                      max_attempts=2, worker=_dead_worker())
            s.add(job)
            s.flush()
            ids.append(job.id)
    with live_server(database_url=url, workers=1, **FAST) as live:
        robot = TigraspClient(live.url, world.keys["robot"].key)
        retried, exhausted = [robot.wait(i, timeout=180) for i in ids]
    assert retried.status == "succeeded" and retried.result.grasps
    assert exhausted.status == "failed" and exhausted.error["code"] == "worker_lost"
    assert "submit the request again" in exhausted.error["message"]
    with db.session() as s:
        assert s.scalars(select(Job.status).where(Job.status == "running")).all() == []
    db.dispose()


def test_a_graceful_stop_leaves_the_jobs_not_started_queued(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'stop.db'}"
    db = Database(url)
    with live_server(database_url=url, workers=1, **FAST) as live:
        world = World(live.url, live.admin_key)
        ids = [world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN,
                                          frame_id=f"stop-{i}").id for i in range(3)]
        _running_worker_pid(db, ids[0], timeout=120)
    with db.session() as s:  # the two behind it had been handed to the pool's call queue, not to a worker
        assert [(s.get(Job, i).status, s.get(Job, i).attempts) for i in ids] == \
            [("succeeded", 1), ("queued", 0), ("queued", 0)]
    with live_server(database_url=url, workers=1, **FAST) as live:  # the next start runs them
        robot = TigraspClient(live.url, world.keys["robot"].key)
        assert [robot.wait(i, timeout=180).status for i in ids[1:]] == ["succeeded"] * 2
    db.dispose()


def test_accepted_then_streamed_to_done(world: World) -> None:
    buffer = io.BytesIO()
    np.save(buffer, world.cloud)
    request = {"object_id": world.object.id, "task": "pour", "params": PLAN}
    files = {"cloud": ("c.npy", buffer.getvalue()), "request": (None, json.dumps(request))}
    response = httpx.post(f"{world.url}/v1/grasp-requests", headers={"X-API-Key": world.keys["robot"].key},
                          files=files)
    assert response.status_code == 202
    body = response.json()
    assert body["status"] == "queued" and response.headers["Location"] == body["links"]["self"]
    events = list(world.robot.events(body["job_id"]))
    stages = [e.data["stage"] for e in events if e.event == "stage"]
    assert events[-1].event == "done" and events[-1].data == {"status": "succeeded"}
    for stage in ("load", "clean", "reconstruct", "transfer", "region", "grasps", "done"):  # even short ones
        assert stage in stages, stages
    progress = [e.data["progress"] for e in events if e.event == "stage"]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert stages[-2:] == ["store", "done"]  # done once the result is stored


def test_an_uploaded_reference_is_precomputed_in_the_background(world: World, db_url: str) -> None:
    db = Database(db_url)
    with db.session() as s:
        mesh_hash = s.get(RefObject, world.object.id).mesh_hash
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        with db.session() as s:
            if s.get(ReferenceCache, mesh_hash) is not None:
                break
        time.sleep(0.2)
    with db.session() as s:
        assert len(s.get(ReferenceCache, mesh_hash).data) > 1000
    db.dispose()


def _broken_references(db: Database, category: str) -> dict[str, int]:
    """Two references with the task 'lift' that the pipeline cannot prepare, stored as rows (the upload path
    refuses them): a single triangle (degenerate_mesh), a tetrahedron whose up axis is zero (invalid_up)."""
    triangle = (np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], float), np.array([[0, 1, 2]]))
    tetrahedron = (np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float),
                   np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    ids = {}
    with db.write() as s:
        for code, (vertices, faces), up in (("degenerate_mesh", triangle, [0.0, 0.0, 1.0]),
                                            ("invalid_up", tetrahedron, [0.0, 0.0, 0.0])):
            obj = new_object(f"{category} {code}", category, vertices, faces, np.array(up), "mesh", "x.ply")
            s.add(obj)
            s.flush()
            s.add(TaskVersion(object_id=obj.id, task="lift", version=1, points=vertices.tolist(),
                              values=[1.0] * len(vertices), lengthscale=0.02,
                              vertex_values=to_npy(np.ones(len(vertices))), graspable_fraction=1.0))
            ids[code] = obj.id
    return ids


def test_a_category_request_skips_the_references_that_cannot_be_prepared(world: World, db_url: str) -> None:
    db = Database(db_url)
    mesh = cylinder()
    valid = world.annotator.upload_object(mesh.export(file_type="ply"), "toy bottle", "toy",
                                          filename="toy.ply")
    world.annotator.put_task(valid.id, "lift", *middle_band(mesh))
    broken = _broken_references(db, "toy")
    hopeless = _broken_references(db, "junk")  # a category with no usable reference at all
    try:
        job = world.robot.request_grasps(world.cloud, "lift", category="toy", params=PLAN)
        final = world.robot.wait(job.id, timeout=180)
        assert final.status == "succeeded", final.error
        assert final.result.reference_object_id == valid.id and final.result.grasps
        selection = final.result.raw["selection"]
        assert [c["object_id"] for c in selection["candidates"]] == [valid.id]  # only what was compared
        assert {s["object_id"]: s["code"] for s in selection["skipped"]} == {v: k for k, v in broken.items()}
        assert all(s["message"] for s in selection["skipped"])

        job = world.robot.request_grasps(world.cloud, "lift", category="junk", params=PLAN)
        final = world.robot.wait(job.id, timeout=60)
        assert final.status == "failed" and final.error["code"] == "no_reference"
        for code, object_id in hopeless.items():  # each reference named, with why it failed
            assert f"object {object_id} 'junk {code}' ({code}: " in final.error["message"]
    finally:
        for object_id in (valid.id, *broken.values(), *hopeless.values()):
            world.admin.delete_object(object_id)
        db.dispose()


def test_a_pool_worker_exits_when_its_server_is_killed() -> None:
    """A server killed outright (SIGKILL) runs no shutdown: its workers follow it out instead of taking jobs
    beside the next server's."""
    child = ("import os, threading, time; from server.jobs.runners import exit_with_parent; "
             "threading.Thread(target=exit_with_parent, args=(os.getppid(), 0.1), daemon=True).start(); "
             "print('watching', flush=True); time.sleep(120)")
    parent = ("import subprocess, sys, time; "
              f"c = subprocess.Popen([sys.executable, '-c', {child!r}]); print(c.pid, flush=True); "
              "time.sleep(120)")
    server = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    worker = psutil.Process(int(server.stdout.readline()))
    assert server.stdout.readline().strip() == "watching"
    time.sleep(0.5)
    assert not _exited(worker)  # it waits on its server
    server.kill()
    server.wait()
    deadline = time.monotonic() + 20.0
    while not _exited(worker):
        assert time.monotonic() < deadline, "the worker outlived its server"
        time.sleep(0.1)
