"""The database layer: migrations equal the models (SQLite and PostgreSQL), ids never reused (a migrated
SQLite database's too), WAL, concurrent writers, and .npy array columns that never unpickle."""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from sqlalchemy import delete, select, text
from sqlalchemy.orm import Session
from tigrasp_live import pg_schema

from db.arrays import ArrayError, from_npy, to_npy
from db.models import ApiKey, Artifact, Base, Job, RefObject, Review, TaskVersion
from db.session import MIGRATIONS, Database
from server.services.meshes import new_object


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
        assert c.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0003"
        if database.dialect == "sqlite":  # what compare_metadata does not look at
            created = dict(c.execute(text("SELECT name, sql FROM sqlite_master WHERE type = 'table'")).all())
            for table in Base.metadata.tables.values():
                wanted = table.dialect_options["sqlite"]["autoincrement"]
                assert ("AUTOINCREMENT" in created[table.name]) == wanted, table.name


TETRAHEDRON = (np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float),
               np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))


def _graph(s: Session, tag: str) -> dict[type, int]:
    """A key, an object with a task, a job on it with an artifact and a review: each table's new id."""
    key = ApiKey(name=f"key {tag}", role="robot", key_hash=tag.ljust(64, "0"))
    obj = new_object(f"tetrahedron {tag}", "toy", *TETRAHEDRON, np.array([0.0, 0.0, 1.0]), "mesh", "t.ply")
    s.add_all([key, obj])
    s.flush()
    task = TaskVersion(object_id=obj.id, task="lift", version=1, points=[[0, 0, 0]], values=[1.0],
                       lengthscale=0.02, vertex_values=to_npy(np.ones(4)), graspable_fraction=1.0)
    job = Job(owner_key_id=key.id, request_hash=tag, object_id=obj.id, reference_object_id=obj.id,
              task="lift", task_version=1, params={}, cloud=to_npy(np.zeros((4, 3))), status="succeeded")
    s.add_all([task, job])
    s.flush()
    review = Review(job_id=job.id, rank=0, verdict="approved", reviewer=key.name, reviewer_key_id=key.id)
    s.add_all([review, Artifact(job_id=job.id, name="mesh", data=b"x")])
    s.flush()
    return {ApiKey: key.id, RefObject: obj.id, TaskVersion: task.id, Job: job.id, Review: review.id}


def _delete(s: Session, ids: dict[type, int]) -> None:
    for model in (Review, Job, TaskVersion, RefObject, ApiKey):  # children first
        s.execute(delete(model).where(model.id == ids[model]))


def test_a_deleted_rows_id_is_never_given_again(database: Database) -> None:
    """A job, a result or a review naming a deleted object (key, job...) must not come to name a new one."""
    database.migrate()
    with database.write() as s:
        _graph(s, "a")
        last = _graph(s, "b")
    _recreate(database, last, "c")


def _recreate(db: Database, deleted: dict, name: str) -> None:
    """Delete those rows and make a new graph of rows: each new id is above the deleted one of its table."""
    with db.write() as s:
        _delete(s, deleted)
    with db.write() as s:
        again = _graph(s, name)
    for model, deleted_id in deleted.items():
        assert again[model] > deleted_id, model.__tablename__


def _rows(db: Database) -> dict[str, list]:
    with db.engine.connect() as c:
        return {table: c.execute(text(f"SELECT * FROM {table} ORDER BY rowid")).all()
                for table in Base.metadata.tables}


def test_a_sqlite_database_of_0002_keeps_its_rows_and_reuses_no_id_after_the_upgrade(tmp_path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'old.db'}")
    with db.engine.connect() as c:
        config = Config()
        config.set_main_option("script_location", str(MIGRATIONS))
        config.attributes["connection"] = c
        command.upgrade(config, "0002")
        c.commit()
    with db.write() as s:
        kept = _graph(s, "kept")
        gone = _graph(s, "gone")
        queued = Job(owner_key_id=kept[ApiKey], request_hash="queued", object_id=gone[RefObject], task="lift",
                     params={}, cloud=to_npy(np.zeros((4, 3))))
        s.add(queued)
    with db.write() as s:
        _delete(s, gone)  # the queued job still names the deleted object
    before = _rows(db)
    assert before["task_versions"] and before["reviews"] and before["artifacts"]

    db.migrate()
    assert _rows(db) == before  # foreign keys were off: no cascade, no owner set to null
    with db.write() as s:
        again = _graph(s, "again")
    assert again[RefObject] > gone[RefObject]  # the highest id a job names, though its row was gone
    _recreate(db, again, "last")
    with db.session() as s:  # the rebuilt tables' foreign keys hold, and are enforced again
        assert s.execute(text("PRAGMA foreign_keys")).scalar() == 1
    with db.write() as s:
        s.execute(delete(RefObject).where(RefObject.id == kept[RefObject]))
    with db.session() as s:
        assert s.scalars(select(TaskVersion.id).where(TaskVersion.object_id == kept[RefObject])).all() == []
    db.dispose()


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


def test_an_interrupted_demo_load_leaves_nothing_and_the_next_start_loads_it_all(tmp_path, monkeypatch):
    """Ctrl-C during the first start's demo load had stored the first references one by one: later starts
    saw a database that was not empty and never loaded the rest."""
    from server import seed
    from server.services import meshes

    db = Database(f"sqlite:///{tmp_path / 'demo.db'}")
    db.migrate()
    ingest, calls = meshes.ingest, []

    def interrupted_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return ingest(*args, **kwargs)

    monkeypatch.setattr(meshes, "ingest", interrupted_third)
    with pytest.raises(KeyboardInterrupt):
        seed.load_demo(db)
    with db.session() as s:
        assert s.scalars(select(RefObject.name)).all() == []
    monkeypatch.setattr(meshes, "ingest", ingest)
    stored = seed.load_demo(db)
    assert len(stored) == len(seed.reference_records()) >= 3
    db.dispose()
