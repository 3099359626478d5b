"""``tigrasp worker``: Celery worker(s) taking grasp jobs from Redis (TIGRASP_REDIS_URL) for the database
at TIGRASP_DATABASE_URL. Each process runs one job at a time (solo pool, no fork); ``--concurrency N``
spawns N of them."""

from __future__ import annotations

import argparse
import os

from cli.service_options import apply_overrides, configure_logging


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--concurrency", type=int, default=1, help="worker processes (each runs one job)")
    parser.add_argument("--database-url", help="overrides TIGRASP_DATABASE_URL")
    parser.add_argument("--redis-url", help="overrides TIGRASP_REDIS_URL")
    parser.add_argument("--blas-threads", type=int, help="BLAS threads per process (TIGRASP_BLAS_THREADS)")
    parser.add_argument("--log-level", default="INFO")


def _worker(log_level: str, with_parent: bool) -> None:
    from server.jobs.celery_app import run_worker
    from server.settings import Settings

    run_worker(Settings(), loglevel=log_level, with_parent=with_parent)


def run(args: argparse.Namespace) -> int:
    import multiprocessing

    from db.session import Database
    from server.settings import Settings

    apply_overrides(args, {"database_url": "TIGRASP_DATABASE_URL", "redis_url": "TIGRASP_REDIS_URL",
                           "blas_threads": "TIGRASP_BLAS_THREADS"})
    configure_logging(args.log_level)
    os.environ["TIGRASP_QUEUE"] = "celery"
    Database(Settings().database_url).migrate()  # a worker may start before the API
    if args.concurrency <= 1:
        _worker(args.log_level, with_parent=False)
        return 0
    context = multiprocessing.get_context("spawn")
    processes = [context.Process(target=_worker, args=(args.log_level, True), daemon=False)
                 for _ in range(args.concurrency)]
    for p in processes:
        p.start()
    try:
        for p in processes:
            p.join()
    except KeyboardInterrupt:
        for p in processes:
            p.terminate()
    return max((p.exitcode or 0) for p in processes)
