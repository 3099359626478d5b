"""Alembic environment: the server passes its connection in ``config.attributes["connection"]``; from
the command line (``alembic -c db/migrations/alembic.ini upgrade head``) the URL is TIGRASP_DATABASE_URL."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from alembic import context
from sqlalchemy import Connection, create_engine

from db.models import Base

config = context.config


@contextmanager
def _sqlite_foreign_keys_off(connection: Connection) -> Iterator[None]:
    """SQLite rebuilds a table to alter it (batch "move and copy"): with foreign keys on, dropping the old
    table would delete, or set to null, the rows of other tables that refer to it. The pragma only changes
    outside a transaction, so the migrations' work is committed (or rolled back) before it is turned back on,
    lest the pooled connection go on without foreign keys."""
    driver = connection.connection.driver_connection
    was = driver.execute("PRAGMA foreign_keys").fetchone()[0]
    driver.execute("PRAGMA foreign_keys=OFF")
    if driver.execute("PRAGMA foreign_keys").fetchone()[0]:
        raise RuntimeError("migrations must start outside a transaction (SQLite foreign keys stay on)")
    try:
        yield
        broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
        if broken:
            raise RuntimeError(f"migrations broke foreign keys (table, rowid, parent, fk): {broken[:10]}")
        connection.commit()
    except BaseException:
        connection.rollback()
        raise
    finally:
        driver.execute(f"PRAGMA foreign_keys={int(was)}")


def _run(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True,
                      compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


def _migrate(connection: Connection) -> None:
    if connection.dialect.name == "sqlite":
        with _sqlite_foreign_keys_off(connection):
            _run(connection)
    else:
        _run(connection)


connection = config.attributes.get("connection")
if connection is not None:
    _migrate(connection)
else:
    url = os.environ.get("TIGRASP_DATABASE_URL", "sqlite:///var/tigrasp.db")
    with create_engine(url).connect() as conn:
        _migrate(conn)
        conn.commit()
