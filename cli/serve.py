"""``tigrasp serve``: the REST API (uvicorn) with its job runner; loads the demo references when empty."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.service_options import (
    add_log_level,
    apply_overrides,
    configure_logging,
    load_settings,
    open_database,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--database-url",
                        help="overrides TIGRASP_DATABASE_URL (default sqlite:///var/tigrasp.db)")
    parser.add_argument("--queue", choices=["local", "celery"],
                        help="overrides TIGRASP_QUEUE (default local)")
    parser.add_argument("--workers", type=int, help="local runner processes (TIGRASP_WORKERS, default 2)")
    parser.add_argument("--demo", action=argparse.BooleanOptionalAction, default=True,
                        help="load the dataset's reference objects and tasks into an empty database")
    parser.add_argument("--dataset", help="dataset folder for --demo (default data/dataset)")
    parser.add_argument("--precompute", action="store_true",
                        help="with --demo: also precompute the references' spectral data at once")
    add_log_level(parser, "info")


def run(args: argparse.Namespace) -> int:

    import uvicorn

    from server.app import create_app
    from server.auth import create_key
    from server.seed import DATASET, load_demo, reference_records

    apply_overrides(args, {"database_url": "TIGRASP_DATABASE_URL", "queue": "TIGRASP_QUEUE",
                           "workers": "TIGRASP_WORKERS"})
    configure_logging(args.log_level)
    settings = load_settings()
    dataset = Path(args.dataset) if args.dataset else DATASET
    if args.demo and not reference_records(dataset):
        if args.dataset:
            print(f"tigrasp: --dataset {dataset} holds no reference object records (*.json with role "
                  "'reference'): give the dataset folder, or --no-demo", file=sys.stderr)
            return 2
        print(f"tigrasp: no demo references: {dataset} holds none (give --dataset)", file=sys.stderr)
    db = open_database(settings.database_url)
    if settings.admin_key is None and not _has_admin(db):
        _, secret = create_key(db, "admin (first start)", "admin")
        print(f"tigrasp: admin key (shown once, store it): {secret}", flush=True)
    if args.demo:
        stored = load_demo(db, dataset, precompute=args.precompute)
        if stored:
            print(f"tigrasp: loaded demo references: {', '.join(stored)}", flush=True)
    db.dispose()
    print(f"tigrasp: API on http://{args.host}:{args.port} (docs /docs), database {db.dialect}, "
          f"queue {settings.queue}", flush=True)
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level=args.log_level)
    return 0


def _has_admin(db) -> bool:  # noqa: ANN001 (db.session.Database, imported lazily)
    from sqlalchemy import select

    from db.models import ApiKey

    with db.session() as s:
        active = select(ApiKey.id).where(ApiKey.role == "admin", ApiKey.revoked_at.is_(None))
        return s.scalar(active) is not None
