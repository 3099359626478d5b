"""Alembic environment: the server passes its connection in ``config.attributes["connection"]``; from
the command line (``alembic -c db/migrations/alembic.ini upgrade head``) the URL is TIGRASP_DATABASE_URL."""

from __future__ import annotations

import os

from alembic import context
from sqlalchemy import create_engine

from db.models import Base

config = context.config


def _run(connection) -> None:  # noqa: ANN001 (SQLAlchemy Connection)
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True,
                      compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    _run(connection)
else:
    url = os.environ.get("TIGRASP_DATABASE_URL", "sqlite:///var/tigrasp.db")
    with create_engine(url).connect() as conn:
        _run(conn)
        conn.commit()
