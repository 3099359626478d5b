"""The job runner interface and the embedded ``local`` runner (a spawn-based process pool, no broker).

Workers are started with ``spawn`` (Open3D and OpenBLAS are not fork-safe once used) and pin their BLAS/OpenMP
threads (threadpoolctl) so that N workers do not oversubscribe the cores.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.synchronize import Event
from typing import Protocol

from server.jobs.store import worker_id
from server.settings import Settings

log = logging.getLogger("tigrasp.jobs")

# seconds a stopped sibling's worker id is remembered: the watchdog's next sweeps see its job, long before a
# new process could be given the same pid
SPARED_MEMORY_SECONDS = 600.0
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")


class QueueUnavailable(Exception):
    """The queue refused a job (broker down)."""


class Runner(Protocol):
    kind: str

    def start(self, on_lost: Callable[[], None]) -> None:
        """Start; ``on_lost`` is called when the runner knows workers died (the watchdog then sweeps)."""

    def submit(self, job_id: int) -> None:
        """Hand a queued job to a worker; raises QueueUnavailable."""

    def prepare(self, object_id: int) -> None:
        """Precompute a new reference object's spectral data in a worker (best effort, in the background)."""

    def orphans(self, queued: list[int]) -> list[int]:
        """Of these queued jobs, those that no worker will pick up unless submitted again."""

    def spared(self) -> set[str]:
        """Worker ids (host:pid) the runner stopped itself for another worker's death: the attempt each was
        running is not the job's fault, and costs it nothing."""

    def healthy(self) -> bool: ...

    def stop(self) -> None: ...


def pin_threads(n: int) -> None:
    """Limit BLAS/OpenMP threads of this process to ``n`` (libraries loaded now and later)."""
    for var in _THREAD_VARS:
        os.environ[var] = str(n)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n)


def exit_with_parent(parent: int, interval: float = 2.0) -> None:
    """Exit this process once ``parent`` (a pid) is no longer its parent. A server killed outright (SIGKILL,
    OOM) runs no shutdown, and its pool workers would live on, taking the jobs it had handed them beside
    the next server's workers."""
    while os.getppid() == parent:
        time.sleep(interval)
    log.warning("worker %s: the server %s is gone; exiting", os.getpid(), parent)
    os._exit(1)


_stopping: Event | None = None  # in a pool worker: set once its server stops (init_pool_worker)


# What the pipeline imports inside its functions: imported at a worker's start as well, so that no job pays
# for them and no job's timeout (execute.deadline, a signal) lands inside an import, which would leave the
# module half initialised for the worker's later jobs
LAZY_IMPORTS = ("open3d", "trimesh", "skimage.measure", "scipy.sparse.csgraph", "scipy.sparse.linalg",
                "pyFM.mesh", "pyFM.functional", "pyFM.signatures.WKS_functions", "pycpd")


def init_worker(blas_threads: int) -> None:
    """Process start-up: pin threads, import the pipeline once (so the first job does not pay for it)."""
    import importlib

    pin_threads(blas_threads)
    import pipeline.run  # noqa: F401 (warm import: numpy, scipy, open3d, trimesh)

    for name in LAZY_IMPORTS:
        importlib.import_module(name)
    pin_threads(blas_threads)  # libraries loaded by that import


def follow_parent() -> None:
    """Exit this process when its parent goes (exit_with_parent, in a daemon thread)."""
    threading.Thread(target=exit_with_parent, args=(os.getppid(),), daemon=True).start()


def init_pool_worker(blas_threads: int, stopping: Event) -> None:
    """A local pool process's start-up: it follows its server's death and its stop (``stopping``)."""
    global _stopping
    _stopping = stopping
    follow_parent()
    init_worker(blas_threads)


def _run(database_url: str, job_id: int, heartbeat_seconds: float, timeout: float) -> str:
    from server.jobs.execute import run_job

    if _stopping is not None and _stopping.is_set():  # handed over before the stop: left queued, unclaimed
        return "skipped"
    return run_job(database_url, job_id, heartbeat_seconds, timeout)


def _prepare(database_url: str, object_id: int) -> bool:
    from server.jobs.execute import prepare_object

    return prepare_object(database_url, object_id)


def _live_workers(pool: ProcessPoolExecutor) -> tuple[list[str], bool]:
    """Worker ids of the pool's processes still running, and whether one of them has exited (the executor
    then breaks the pool a moment later and terminates the others). ``_processes`` is private, but the
    executor offers no public view of its workers; it is None once the pool is shut down."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    exited = set(multiprocessing.connection.wait([p.sentinel for p in processes], timeout=0))
    return [worker_id(p.pid) for p in processes if p.sentinel not in exited], bool(exited)


def _log_failure(what: str, future: Future) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.warning("%s failed: %r", what, future.exception())


class LocalRunner:
    """A pool of ``settings.workers`` spawned processes inside the server."""

    kind = "local"

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._pool: ProcessPoolExecutor | None = None
        self._inflight: dict[int, Future] = {}  # job -> its latest future (an earlier one may still fail)
        self._lock = threading.Lock()
        self._on_lost: Callable[[], None] = lambda: None
        self._spared: dict[str, float] = {}  # worker id -> when a sibling's death doomed it (monotonic s)
        self._context = multiprocessing.get_context("spawn")
        self._stopping = self._context.Event()

    def _new_pool(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(max_workers=self.settings.workers, mp_context=self._context,
                                   initializer=init_pool_worker,
                                   initargs=(self.settings.blas_threads, self._stopping))
        for _ in range(self.settings.workers):  # start (and import in) every worker now, not on first job
            pool.submit(os.getpid)
        return pool

    def start(self, on_lost: Callable[[], None]) -> None:
        self._on_lost = on_lost
        self._stopping.clear()
        self._pool = self._new_pool()

    def submit(self, job_id: int) -> None:
        with self._lock:
            if self._pool is None:
                raise QueueUnavailable("the local runner is stopped")
            live, lost_one = _live_workers(self._pool)
            if lost_one:
                # The watchdog saw the dead worker before the executor did: a job handed to that pool now
                # could be claimed by a sibling worker the executor is about to terminate, losing an attempt.
                log.warning("local pool lost a worker: starting a new one")
                self._spare(live)
                self._pool.shutdown(wait=False)
                self._pool = self._new_pool()
            job = (self.settings.database_url, job_id, self.settings.heartbeat_seconds,
                   self.settings.job_timeout_seconds)
            try:
                future = self._pool.submit(_run, *job)
            except BrokenProcessPool:
                log.warning("local pool broken: starting a new one")
                self._pool = self._new_pool()
                future = self._pool.submit(_run, *job)
            self._inflight[job_id] = future
            pool = self._pool
        future.add_done_callback(lambda f, j=job_id, p=pool: self._done(j, f, p))

    def prepare(self, object_id: int) -> None:
        with self._lock:
            if self._pool is None:
                return
            try:
                future = self._pool.submit(_prepare, self.settings.database_url, object_id)
            except BrokenProcessPool:
                return  # the next submit replaces the pool; the first job will prepare the reference
        future.add_done_callback(lambda f, o=object_id: _log_failure(f"object {o}: precomputation", f))

    def _done(self, job_id: int, future: Future, pool: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._inflight.get(job_id) is future:
                del self._inflight[job_id]
        if future.cancelled():
            return
        exc = future.exception()
        if isinstance(exc, BrokenProcessPool):
            # A worker died (killed, out of memory): its job is running in the database with a dead pid. The
            # executor fails the futures before it terminates the dead worker's siblings, so those still
            # running now are the ones it is about to stop.
            log.warning("job %s: local worker process died", job_id)
            live, _ = _live_workers(pool)
            with self._lock:
                self._spare(live)
                if self._pool is pool:  # the first failed future of that pool replaces it
                    self._pool = self._new_pool()
            threading.Thread(target=self._on_lost, daemon=True).start()
        elif exc is not None:
            log.error("job %s: runner error %r", job_id, exc)

    def orphans(self, queued: list[int]) -> list[int]:
        with self._lock:
            return [j for j in queued if j not in self._inflight]

    def _spare(self, workers: list[str]) -> None:
        """Remember workers the executor stops for a sibling's death (the caller holds the lock)."""
        now = time.monotonic()
        self._spared = {w: t for w, t in self._spared.items() if now - t < SPARED_MEMORY_SECONDS}
        self._spared.update(dict.fromkeys(workers, now))

    def spared(self) -> set[str]:
        with self._lock:
            return set(self._spared)

    def healthy(self) -> bool:
        return self._pool is not None

    def stop(self) -> None:
        """Let running jobs finish; jobs not started stay queued in the database for the next start, also
        the few (up to workers + 1) that the executor had already passed to its processes' call queue, which
        cannot be taken back: its workers skip them."""
        self._stopping.set()
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def make_runner(settings: Settings) -> Runner:
    if settings.queue == "celery":
        from server.jobs.celery_app import CeleryRunner

        return CeleryRunner(settings)
    return LocalRunner(settings)
