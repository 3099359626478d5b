"""A real tigrasp server on a free local port (uvicorn in a thread), for tests over HTTP."""

from __future__ import annotations

import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import uvicorn
from sqlalchemy import create_engine, text

from server.app import create_app
from server.settings import Settings

PG_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
REDIS_URL = "redis://127.0.0.1:6379/0"


@dataclass
class Live:
    url: str
    admin_key: str
    settings: Settings
    app: object


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def live_server(**overrides: object) -> Iterator[Live]:
    admin = "test-admin-" + uuid.uuid4().hex
    settings = Settings(admin_key=admin, **overrides)
    app = create_app(settings)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        yield Live(f"http://127.0.0.1:{port}", admin, settings, app)
    finally:
        server.should_exit = True
        thread.join(timeout=60)


@contextmanager
def pg_schema() -> Iterator[str]:
    """A database URL for a fresh schema in the PostgreSQL ``test`` database, dropped afterwards."""
    name = "tg_" + uuid.uuid4().hex[:12]
    engine = create_engine(PG_BASE, isolation_level="AUTOCOMMIT")
    with engine.connect() as c:
        c.execute(text(f"CREATE SCHEMA {name}"))
    try:
        yield f"{PG_BASE}?options=-csearch_path%3D{name}"
    finally:
        with engine.connect() as c:
            c.execute(text(f"DROP SCHEMA {name} CASCADE"))
        engine.dispose()
