"""The work of one grasp job, in a worker process (local pool or Celery): claim, plan, store.

Progress from ``plan_grasps`` is written to the job row (throttled) and doubles as a heartbeat; a heartbeat
thread covers long stages. When a write finds the job no longer ours (cancelled, or given up for lost), the
computation is abandoned at the next progress report.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from db.arrays import from_npy
from db.models import Job, ReferenceCache, RefObject, TaskVersion
from db.session import Database, get_database
from pipeline.errors import PipelineError
from server.errors import ApiError
from server.jobs import store
from server.services import meshes, tasks

if TYPE_CHECKING:
    from pipeline.cloud import Cloud
    from pipeline.params import PlanParams
    from pipeline.transfer import ReferenceModel

log = logging.getLogger("tigrasp.jobs")


class JobAborted(Exception):
    """The job was cancelled or taken over while we worked on it."""


class JobFailure(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class JobTimedOut(BaseException):
    """The job's deadline passed. A BaseException, as KeyboardInterrupt is, so that no ``except Exception``
    on the way (a reader that turns any error into a format error) takes it for something else."""

    code = "job_timeout"


# seconds a job may overrun its timeout inside one long C call (which a signal cannot break into) before its
# process exits: a worker never stays stuck on a job that was given up
EXIT_GRACE = 60.0
STUCK_EXIT_CODE = 70  # EX_SOFTWARE: what a runner or supervisor sees when a stuck worker gave up


@contextmanager
def deadline(timeout: float | None, grace: float = EXIT_GRACE) -> Iterator[None]:
    """Raise JobTimedOut in this thread once ``timeout`` seconds have passed (SIGALRM: at the
    next Python instruction, so a stage deep in one long C call finishes that call first); when even that
    does not come within ``grace`` seconds more, exit the process with STUCK_EXIT_CODE. Off the main thread,
    where Python handles no signals, or without a timeout, only the watchdog's timeout applies."""
    if timeout is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    start = time.monotonic()

    def expire(signum: int, frame: Any) -> None:
        left = timeout - (time.monotonic() - start)
        if left > 1e-3:  # an alarm set before ours (a test runner's timeout) came first: it is its turn
            outer.clear()
            signal.setitimer(signal.ITIMER_REAL, left)
            if callable(previous):
                previous(signum, frame)
            return
        raise JobTimedOut(f"the job ran longer than {timeout:g} s (worker {store.worker_id()}); send a "
                          "smaller cloud or raise TIGRASP_JOB_TIMEOUT_SECONDS")

    def stuck() -> None:
        log.error("a job overran its %g s timeout by %g s inside one call: this worker exits", timeout, grace)
        logging.shutdown()
        os._exit(STUCK_EXIT_CODE)

    previous = signal.signal(signal.SIGALRM, expire)
    earlier = signal.setitimer(signal.ITIMER_REAL, timeout)[0]
    outer = [earlier] if earlier > 0 else []  # an alarm set before ours, still to come
    if 0 < earlier < timeout:
        signal.setitimer(signal.ITIMER_REAL, earlier)
    last_resort = threading.Timer(timeout + grace, stuck)
    last_resort.daemon = True
    last_resort.start()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        last_resort.cancel()
        if outer:  # the alarm set before ours, for the time it has left
            signal.setitimer(signal.ITIMER_REAL, max(earlier - (time.monotonic() - start), 1e-3))


class Reporter:
    """Progress callback ``(stage, fraction)`` for plan_grasps: stage, progress and the stage log go to the
    job row (throttled within a stage), which doubles as a heartbeat."""

    def __init__(self, db: Database, job_id: int, attempt: int, min_interval: float = 0.25) -> None:
        self.db, self.job_id, self.attempt, self.min_interval = db, job_id, attempt, min_interval
        self.stage: str | None = None
        self.log: list[list] = []  # [[stage, progress], ...]: what an event stream replays
        self.last = 0.0
        self.lost = threading.Event()

    def __call__(self, stage: str, fraction: float) -> None:
        if self.lost.is_set():
            raise JobAborted
        if stage == "done":  # the pipeline's end; the job's comes once its result is stored (store.finish)
            return
        now = time.monotonic()
        if stage != self.stage or now - self.last >= self.min_interval:
            if stage != self.stage:
                self.log.append([stage[:64], round(float(fraction), 4)])
            self.stage, self.last = stage, now
            if not store.touch(self.db, self.job_id, self.attempt, stage, fraction, list(self.log)):
                self.lost.set()
                raise JobAborted

    def beat(self, interval: float, stop: threading.Event) -> None:
        while not stop.wait(interval):
            try:
                mine = store.touch(self.db, self.job_id, self.attempt)
            except Exception:  # the database away for a while: beat again, the watchdog judges the silence
                log.warning("job %s: heartbeat not stored", self.job_id, exc_info=True)
                continue
            if not mine:
                self.lost.set()
                return


def run_job(database_url: str, job_id: int, heartbeat_seconds: float = 5.0,
            timeout: float | None = None) -> str:
    """Run a queued job to its end; returns its final status ("skipped" if another worker has it). A job
    planning for longer than ``timeout`` seconds fails with ``job_timeout`` (deadline)."""
    db = get_database(database_url)
    attempt = store.claim(db, job_id, store.worker_id())
    if attempt is None:
        return "skipped"
    reporter = Reporter(db, job_id, attempt)
    stop = threading.Event()
    beat = threading.Thread(target=reporter.beat, args=(heartbeat_seconds, stop), daemon=True)
    beat.start()
    timings: dict[str, float] = {}
    try:
        with deadline(timeout):
            result, artifacts, reference_id, version = _plan(db, job_id, reporter, timings)
        ok = store.finish(db, job_id, attempt, result, timings, artifacts, reference_id, version,
                          reporter.log + [["done", 1.0]])
        return "succeeded" if ok else "abandoned"
    except JobAborted:
        return "abandoned"
    except (Exception, JobTimedOut) as exc:  # every failure ends the job with a reason, never leaves it open
        if isinstance(exc, PipelineError | JobFailure | ApiError | JobTimedOut):
            code, message = exc.code, str(exc)
        else:  # a bug, or the database away (SQLAlchemy's own .code is no error code of ours)
            log.exception("job %s failed", job_id)
            code, message = "internal_error", f"{type(exc).__name__}: {exc}"
        try:
            store.fail(db, job_id, attempt, code, message, timings)
        except Exception:  # the heartbeat stops with this attempt: the watchdog requeues the job
            log.exception("job %s: its failure (%s) could not be stored", job_id, code)
            return "lost"
        return "failed"
    finally:
        stop.set()


@dataclass
class Candidate:
    """A reference object with the task, read from the database: what planning with it needs."""

    id: int
    name: str
    mesh_hash: str
    up: list
    vertices: np.ndarray
    faces: np.ndarray
    g: np.ndarray
    task_version: int


def _plan(db: Database, job_id: int, report: Reporter,
          timings: dict[str, float]) -> tuple[dict, dict, int, int]:
    from pipeline.cloud import Cloud
    from pipeline.params import PlanParams
    from pipeline.run import Reference, plan_grasps

    t0 = time.perf_counter()
    report("load", 0.0)
    with db.session() as s:
        job = s.get(Job, job_id)
        queued_for = (job.started_at - job.created_at).total_seconds() if job.started_at else 0.0
        timings["queue_wait"] = max(0.0, queued_for)
        cloud_array = from_npy(job.cloud, "f", (None, None))
        params = PlanParams.from_dict(dict(job.params))
        cloud = Cloud(np.ascontiguousarray(cloud_array[:, :3]),
                      np.ascontiguousarray(cloud_array[:, 3:6]) if cloud_array.shape[1] == 6 else None)
        candidates = _candidates(s, job)
        task, frame_id, category = job.task, job.frame_id, job.category
    timings["load"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report("prepare_reference", 0.0)
    skipped: list[dict] = []
    if category is None:
        models = [reference_model(db, c.mesh_hash, c.vertices, c.faces, c.up) for c in candidates]
    else:
        candidates, models, skipped = _prepare_category(db, job_id, candidates, category, task)
    timings["prepare_reference"] = time.perf_counter() - t0
    best, selection = 0, None
    if category is not None:
        t0 = time.perf_counter()
        report("select_reference", 0.0)
        best, selection = _select(candidates, models, cloud, params, category, skipped)
        timings["select_reference"] = time.perf_counter() - t0
    chosen = candidates[best]
    reference = Reference(chosen.vertices, chosen.faces, up=tuple(chosen.up), model=models[best],
                          name=chosen.name, id=chosen.id)
    t0 = time.perf_counter()
    planned = plan_grasps(reference, chosen.g, cloud, params, progress=report, task=task, frame_id=frame_id)
    timings["plan_grasps"] = time.perf_counter() - t0
    timings.update({f"plan.{k}": float(v) for k, v in (planned.timings or {}).items()})
    report("store", 1.0)
    result = planned.to_dict()
    result["reference_object_id"] = chosen.id
    result["task_version"] = chosen.task_version
    if selection is not None:
        result["selection"] = selection
    return _finite(result), planned.artifacts(), chosen.id, chosen.task_version


def _candidate(obj: RefObject, version: TaskVersion) -> Candidate:
    vertices, faces = meshes.mesh_arrays(obj)
    return Candidate(obj.id, obj.name, obj.mesh_hash, list(obj.up), vertices, faces,
                     tasks.vertex_values(version, len(vertices)), version.version)


def _candidates(s: Session, job: Job) -> list[Candidate]:
    """The requested object with its task version, or every reference of the requested category that has the
    task (its latest version)."""
    if job.object_id is not None:
        obj = s.get(RefObject, job.object_id)
        if obj is None:
            raise JobFailure("object_not_found", f"reference object {job.object_id} was deleted")
        try:
            return [_candidate(obj, tasks.get_version(s, obj.id, job.task, job.task_version))]
        except ApiError as exc:
            raise JobFailure("task_not_found", f"task {job.task!r} of object {obj.id} was deleted") from exc
    candidates = []
    for obj in s.scalars(select(RefObject).where(RefObject.category == job.category).order_by(RefObject.id)):
        versions = tasks.active_versions(s, obj.id, job.task)
        if versions:
            candidates.append(_candidate(obj, versions[0]))
    if not candidates:
        raise JobFailure("no_reference", f"no reference of category {job.category!r} has task {job.task!r}")
    return candidates


def _prepare_category(db: Database, job_id: int, candidates: list[Candidate], category: str,
                      task: str) -> tuple[list[Candidate], list[ReferenceModel], list[dict]]:
    """The category's references that can be prepared, their models, and the others with the reason each
    failed: one unusable reference (a mesh or up axis stored before uploads were checked) must not fail
    requests that another reference can serve. Fails the job only when none can be prepared."""
    usable, models, skipped = [], [], []
    for c in candidates:
        try:
            models.append(reference_model(db, c.mesh_hash, c.vertices, c.faces, c.up))
            usable.append(c)
        except PipelineError as exc:  # that reference is unusable; the others can still serve the request
            log.warning("job %s: reference object %s (%r) skipped: %s: %s", job_id, c.id, c.name, exc.code,
                        exc)
            skipped.append({"object_id": c.id, "name": c.name, "code": exc.code, "message": str(exc)})
    if not usable:
        reasons = "; ".join(f"object {r['object_id']} {r['name']!r} ({r['code']}: {r['message']})"
                            for r in skipped)
        raise JobFailure("no_reference", f"no reference of category {category!r} with task {task!r} could be "
                         f"prepared: {reasons}")
    return usable, models, skipped


def _select(candidates: list[Candidate], models: list[ReferenceModel], cloud: Cloud, params: PlanParams,
            category: str, skipped: list[dict]) -> tuple[int, dict]:
    """The index of the category's reference whose shape distribution, as a depth camera sees it, is nearest
    the cleaned cloud's (pipeline.selection), and the result's account of the choice (the references that
    could not be prepared apart: they were not compared)."""
    from pipeline.cloud_clean import clean_points
    from pipeline.selection import MAX_POINTS, signature_distances

    cleaned, _ = clean_points(cloud, MAX_POINTS, params.camera, params.plane, params.drop_flying_pixels)
    distances = signature_distances(cleaned, [m.view_signatures for m in models])
    ranked = sorted(zip(candidates, distances, strict=True), key=lambda c: c[1])
    return int(np.argmin(distances)), {
        "method": "d2_shape_distribution",
        "description": "the category's reference with this task whose distribution of distances between "
                       "surface-point pairs (pose-invariant, size-aware) is nearest the cleaned cloud's, the "
                       "reference seen as a depth camera sees it from above the table (its nearest view; "
                       "earth mover's distance, metres)",
        "category": category,
        "candidates": [{"object_id": c.id, "name": c.name, "distance": float(d)} for c, d in ranked],
        "skipped": skipped,
    }


def reference_model(db: Database, mesh_hash: str, vertices: np.ndarray, faces: np.ndarray, up: list) -> Any:
    """The reference's precomputation from the cache (by mesh hash), computed and stored on a miss."""
    from pipeline.transfer import ReferenceModel, prepare_reference

    with db.session() as s:
        row = s.get(ReferenceCache, mesh_hash)
        data = row.data if row is not None else None
    if data is not None:
        try:
            return ReferenceModel.from_bytes(data)
        except Exception:  # a cache written by another pipeline version: recompute
            log.warning("cached reference model %s is unreadable; recomputing", mesh_hash[:12])
    t0 = time.perf_counter()
    model = prepare_reference(vertices, faces, up=tuple(up))
    try:
        with db.write() as s:
            s.merge(ReferenceCache(mesh_hash=mesh_hash, data=model.to_bytes(),
                                   seconds=time.perf_counter() - t0))
    except IntegrityError:  # another worker stored it first
        pass
    return model


def prepare_object(database_url: str, object_id: int) -> bool:
    """Fill the reference cache for a stored object ahead of its first grasp request; False if it is gone."""
    db = get_database(database_url)
    with db.session() as s:
        obj = s.get(RefObject, object_id)
        if obj is None:
            return False
        vertices, faces = meshes.mesh_arrays(obj)
        mesh_hash, up = obj.mesh_hash, obj.up
    reference_model(db, mesh_hash, vertices, faces, up)
    return True


def _finite(value: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
