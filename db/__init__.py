"""Persistence: SQLAlchemy 2 models, sessions (SQLite WAL or PostgreSQL), Alembic migrations, .npy arrays."""

from db.arrays import ArrayError, from_npy, to_npy
from db.session import Database, get_database, make_engine

__all__ = ["ArrayError", "Database", "from_npy", "get_database", "make_engine", "to_npy"]
