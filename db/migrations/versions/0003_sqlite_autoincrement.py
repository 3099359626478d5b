"""SQLite never reuses an id: the integer primary keys become AUTOINCREMENT (PostgreSQL's sequences never
reuse one; nothing to do there).

Without it SQLite gives a new row the highest deleted id again, and a queued job, a result's
``reference_object_id`` or a review that named the deleted row names its successor. Each table is rebuilt
("move and copy"; env.py turns foreign keys off meanwhile, so dropping the old table cascades to no row).
The rebuilt table's sequence starts at its highest id, or above it where jobs still name deleted objects.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-22
"""

from alembic import op
from sqlalchemy import text

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | None = None
depends_on: str | None = None

TABLES = ("api_keys", "objects", "task_versions", "jobs", "reviews")
# the object ids ever given out, as far as the database remembers: jobs' object columns have no foreign key
# and outlive the objects they name
HIGHEST_OBJECT_ID = ("SELECT MAX((SELECT COALESCE(MAX(id), 0) FROM objects), "
                     "(SELECT COALESCE(MAX(object_id), 0) FROM jobs), "
                     "(SELECT COALESCE(MAX(reference_object_id), 0) FROM jobs))")


def _rebuild(autoincrement: bool) -> None:
    for table in TABLES:
        with op.batch_alter_table(table, recreate="always",
                                  table_kwargs={"sqlite_autoincrement": autoincrement}):
            pass  # nothing altered: the table is rebuilt with its new options


def upgrade() -> None:
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        return
    _rebuild(True)
    highest = bind.execute(text(HIGHEST_OBJECT_ID)).scalar()
    bind.execute(text("DELETE FROM sqlite_sequence WHERE name = 'objects'"))
    bind.execute(text("INSERT INTO sqlite_sequence (name, seq) VALUES ('objects', :seq)"), {"seq": highest})


def downgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        _rebuild(False)
