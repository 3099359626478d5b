"""The database layer: migrations equal the models (SQLite and PostgreSQL), WAL, concurrent writers, and
.npy array columns that never unpickle."""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import select, text
from tigrasp_live import pg_schema

from db.arrays import ArrayError, from_npy, to_npy
from db.models import ApiKey, Base
from db.session import Database


@pytest.fixture(params=["sqlite", "postgresql"])
def database(request, tmp_path):
    if request.param == "sqlite":
        db = Database(f"sqlite:///{tmp_path / 'db' / 't.db'}")
        yield db
        db.dispose()
    else:
        with pg_schema() as url:
            db = Database(url)
            yield db
            db.dispose()


def test_migrations_build_exactly_the_models(database: Database) -> None:
    database.migrate()
    database.migrate()  # idempotent: a restart applies nothing new
    with database.engine.connect() as c:
        assert compare_metadata(MigrationContext.configure(c), Base.metadata) == []
        assert c.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0002"


def test_sqlite_runs_in_wal_mode_and_takes_concurrent_writers(tmp_path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'wal.db'}")
    db.migrate()
    with db.engine.connect() as c:
        assert c.execute(text("PRAGMA journal_mode")).scalar() == "wal"

    def writer(i: int) -> None:
        for j in range(15):
            with db.write() as s:  # read-then-write in one transaction, as the job store does
                s.scalars(select(ApiKey)).all()
                s.add(ApiKey(name=f"k{i}-{j}", role="robot", key_hash=f"{i:04d}{j:04d}".ljust(64, "0")))

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(writer, range(8)))
    with db.session() as s:
        assert len(s.scalars(select(ApiKey)).all()) == 8 * 15
    db.dispose()


def test_arrays_round_trip_with_dtype_and_shape_checked() -> None:
    vertices = np.random.default_rng(0).random((10, 3))
    np.testing.assert_array_equal(from_npy(to_npy(vertices), "f", (None, 3)), vertices)
    with pytest.raises(ArrayError, match="shape"):
        from_npy(to_npy(vertices), "f", (None, 4))
    with pytest.raises(ArrayError, match="dtype"):
        from_npy(to_npy(vertices.astype(np.int64)), "f", (None, 3))
    with pytest.raises(ArrayError):
        to_npy(np.array([{"a": 1}], dtype=object))


def test_a_pickled_array_is_never_loaded() -> None:
    buffer = io.BytesIO()
    np.save(buffer, np.array([object()], dtype=object), allow_pickle=True)
    with pytest.raises(ArrayError, match="unreadable"):
        from_npy(buffer.getvalue(), "O", (1,))
