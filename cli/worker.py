"""``tigrasp worker``: Celery worker(s) taking grasp jobs from Redis (TIGRASP_REDIS_URL) for the database
at TIGRASP_DATABASE_URL. Each process runs one job at a time (solo pool, no fork); ``--concurrency N``
spawns N of them."""

from __future__ import annotations

import argparse
import os

from cli.service_options import (
    add_log_level,
    apply_overrides,
    configure_logging,
    interrupt_on_sigterm,
    load_settings,
    open_database,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--concurrency", type=int, default=1, help="worker processes (each runs one job)")
    parser.add_argument("--database-url", help="overrides TIGRASP_DATABASE_URL")
    parser.add_argument("--redis-url", help="overrides TIGRASP_REDIS_URL")
    parser.add_argument("--blas-threads", type=int, help="BLAS threads per process (TIGRASP_BLAS_THREADS)")
    add_log_level(parser, "info")


def _worker(log_level: str, with_parent: bool) -> None:
    from server.jobs.celery_app import run_worker

    run_worker(load_settings(), loglevel=log_level.upper(), with_parent=with_parent)


def _redis_answers(url: str) -> bool:
    """Whether the broker at ``url`` answers; says why not on stderr (Celery would retry it for minutes)."""
    import sys

    import redis

    try:
        redis.Redis.from_url(url, socket_connect_timeout=5).ping()
    except (redis.RedisError, OSError) as exc:
        print(f"tigrasp: cannot reach Redis at {url}: {exc}", file=sys.stderr)
        return False
    return True


def run(args: argparse.Namespace) -> int:
    apply_overrides(args, {"database_url": "TIGRASP_DATABASE_URL", "redis_url": "TIGRASP_REDIS_URL",
                           "blas_threads": "TIGRASP_BLAS_THREADS"})
    configure_logging(args.log_level)
    os.environ["TIGRASP_QUEUE"] = "celery"
    settings = load_settings()
    open_database(settings.database_url).dispose()  # migrated: a worker may start before the API
    if not _redis_answers(settings.redis_url):
        return 2
    if args.concurrency <= 1:
        _worker(args.log_level, with_parent=False)
        return 0
    return _supervise(args.concurrency, args.log_level)


# a worker that dies after running this long (killed, or out of a stuck job) is replaced; one that dies
# sooner failed to start, and starting it again would fail again
MIN_WORKER_LIFETIME = 10.0


def _supervise(n: int, log_level: str) -> int:
    """Run n worker processes until SIGTERM or Ctrl-C; a worker that dies on its own (not exit 0) after
    MIN_WORKER_LIFETIME is replaced. Returns the highest exit status of those not replaced (a signal's
    number for one killed by it)."""
    import logging
    import multiprocessing
    import time
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    started: dict[multiprocessing.process.BaseProcess, float] = {}
    statuses = [0]

    def start() -> None:
        process = context.Process(target=_worker, args=(log_level, True), daemon=False)
        process.start()
        started[process] = time.monotonic()

    interrupt_on_sigterm()
    try:
        for _ in range(n):
            start()
        while started:
            wait([p.sentinel for p in started])
            for process in [p for p in started if p.exitcode is not None]:
                lived = time.monotonic() - started.pop(process)
                if process.exitcode == 0 or lived < MIN_WORKER_LIFETIME:
                    statuses.append(process.exitcode)
                    continue
                logging.getLogger("tigrasp.worker").warning(
                    "worker %s exited with status %s after %.0f s: starting another", process.pid,
                    process.exitcode, lived)
                start()
    except KeyboardInterrupt:  # each worker finishes its job (Celery's warm shutdown on SIGTERM), then exits
        for process in started:
            process.terminate()
        for process in started:
            process.join()
            statuses.append(process.exitcode or 0)
    return max(abs(s or 0) for s in statuses)
