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
    import multiprocessing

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
    context = multiprocessing.get_context("spawn")
    processes = [context.Process(target=_worker, args=(args.log_level, True), daemon=False)
                 for _ in range(args.concurrency)]
    interrupt_on_sigterm()
    for p in processes:
        p.start()
    try:
        for p in processes:
            p.join()
    except KeyboardInterrupt:  # each worker finishes its job (Celery's warm shutdown on SIGTERM), then exits
        for p in processes:
            p.terminate()
        for p in processes:
            p.join()
    return max((p.exitcode or 0) for p in processes)
