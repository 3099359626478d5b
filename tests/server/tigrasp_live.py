"""Real tigrasp servers for tests over HTTP (server.embedded), and a fresh PostgreSQL schema per module."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from sqlalchemy import create_engine, text

from server.embedded import serve_in_thread
from server.settings import Settings

PG_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
REDIS_URL = "redis://127.0.0.1:6379/0"


@dataclass
class Live:
    url: str
    admin_key: str
    settings: Settings


@contextmanager
def live_server(**overrides: object) -> Iterator[Live]:
    """A server with a fresh admin key (TIGRASP_ADMIN_KEY) and the given settings."""
    admin = "test-admin-" + uuid.uuid4().hex
    settings = Settings(admin_key=admin, **overrides)
    with serve_in_thread(settings) as url:
        yield Live(url, admin, settings)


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
