"""The ``celery`` runner: jobs go through Redis to any number of ``tigrasp worker`` processes.

The broker carries only job ids; the job itself (request, state, result) lives in the database, so a lost or
duplicated message does no harm: a worker runs a job only if it can claim it (queued -> running).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

import redis
from celery import Celery

from server.jobs.runners import QueueUnavailable, follow_parent, init_worker
from server.settings import Settings

log = logging.getLogger("tigrasp.jobs")
TASK_NAME = "tigrasp.run_job"
PREPARE_NAME = "tigrasp.prepare_reference"


def make_celery(settings: Settings) -> Celery:
    app = Celery("tigrasp", broker=settings.redis_url, set_as_current=False)
    app.conf.update(
        task_default_queue=settings.celery_queue,
        task_acks_late=True,  # a message is acknowledged after the job, so a worker crash does not lose it
        worker_prefetch_multiplier=1,  # jobs are long: no worker hoards several
        task_ignore_result=True,  # results live in the database
        broker_connection_retry_on_startup=True,
        task_publish_retry_policy={"max_retries": 2, "interval_start": 0, "interval_step": 0.2,
                                   "interval_max": 0.5},
        worker_hijack_root_logger=False,
    )

    @app.task(name=TASK_NAME)
    def run_job_task(job_id: int) -> str:
        from server.jobs.execute import run_job

        return run_job(settings.database_url, int(job_id), settings.heartbeat_seconds,
                       settings.job_timeout_seconds)

    @app.task(name=PREPARE_NAME)
    def prepare_task(object_id: int) -> bool:
        from server.jobs.execute import prepare_object

        return prepare_object(settings.database_url, int(object_id))

    return app


class CeleryRunner:
    kind = "celery"

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.app = make_celery(settings)
        self._redis = redis.Redis.from_url(settings.redis_url, socket_timeout=2, socket_connect_timeout=2)
        self._seen: dict[int, float] = {}  # job id -> when this process last sent it (or first saw it queued)

    def start(self, on_lost: Callable[[], None]) -> None:
        del on_lost  # Celery workers run elsewhere: only the watchdog's heartbeats tell of their death

    def submit(self, job_id: int) -> None:
        try:
            self.app.send_task(TASK_NAME, args=[job_id], queue=self.settings.celery_queue)
        except Exception as exc:  # kombu raises several types when Redis is down
            raise QueueUnavailable(f"the Redis broker does not answer: {exc}") from exc
        self._seen[job_id] = time.monotonic()

    def prepare(self, object_id: int) -> None:
        try:
            self.app.send_task(PREPARE_NAME, args=[object_id], queue=self.settings.celery_queue)
        except Exception as exc:  # best effort: the first job prepares the reference anyway
            log.warning("object %s: precomputation not queued: %s", object_id, exc)

    def orphans(self, queued: list[int]) -> list[int]:
        """Jobs whose messages were lost (Redis restarted empty): the broker's queue is empty, yet they have
        waited longer than ``stale_after_seconds``. Sending one again is harmless: only one claim succeeds."""
        now = time.monotonic()
        self._seen = {j: self._seen.get(j, now) for j in queued}
        try:
            if self._redis.llen(self.settings.celery_queue) > 0:
                return []
        except redis.RedisError:
            return []
        return [j for j, t in self._seen.items() if now - t > self.settings.stale_after_seconds]

    def spared(self) -> set[str]:
        return set()  # a Celery worker stops only on its own

    def healthy(self) -> bool:
        try:
            return bool(self._redis.ping())
        except redis.RedisError:
            return False

    def stop(self) -> None:
        self._redis.close()


def run_worker(settings: Settings, loglevel: str = "INFO", with_parent: bool = False) -> None:
    """A Celery worker in this process (``--pool solo``: the job runs in this very process, no fork).

    Scale with more processes (``tigrasp worker --concurrency N`` spawns N of them, or more containers).
    with_parent: exit when the parent process does (one of those N); a worker started on its own outlives
    the shell that started it."""
    if with_parent:
        follow_parent()
    init_worker(settings.blas_threads)
    app = make_celery(settings)
    app.worker_main(["worker", "--pool=solo", f"--queues={settings.celery_queue}", f"--loglevel={loglevel}",
                     "--without-gossip", "--without-mingle", "--without-heartbeat",
                     f"--hostname=tigrasp-{os.getpid()}@%h"])
