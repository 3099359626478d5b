"""Service settings from the environment (``TIGRASP_*``), e.g. TIGRASP_DATABASE_URL, TIGRASP_QUEUE."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIN_ADMIN_KEY_LENGTH = 16


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TIGRASP_", extra="ignore")

    database_url: str = Field("sqlite:///var/tigrasp.db",
                              description="sqlite:///path (WAL) or postgresql+psycopg://user@host/db")
    queue: Literal["local", "celery"] = "local"
    redis_url: str = "redis://127.0.0.1:6379/0"
    celery_queue: str = "tigrasp"
    admin_key: SecretStr | None = Field(None, description="this exact string becomes a valid admin key")
    workers: int = Field(2, ge=1, le=64, description="processes of the local runner's pool")
    blas_threads: int = Field(1, ge=1, le=64, description="BLAS/OpenMP threads per worker process")
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="bytes of a request body (else 413)")
    max_attempts: int = Field(2, ge=1, le=10, description="claims of a job before a lost worker fails it")
    heartbeat_seconds: float = Field(5.0, gt=0)
    stale_after_seconds: float = Field(60.0, gt=0, description="a running job with no heartbeat this long "
                                                                    "is taken as lost")
    job_timeout_seconds: float = Field(900.0, gt=0, description="a job running longer is failed")
    watch_seconds: float = Field(5.0, gt=0, description="period of the lost-job watchdog")
    max_active_jobs_per_key: int = Field(500, ge=1, description="queued + running jobs per key (else 429)")

    @field_validator("admin_key", mode="before")
    @classmethod
    def _strong_admin_key(cls, key: object) -> object:
        """An empty TIGRASP_ADMIN_KEY is none (the first start then prints one); a short one is refused."""
        if isinstance(key, str) and not key.strip():
            return None
        if isinstance(key, str) and len(key) < MIN_ADMIN_KEY_LENGTH:
            raise ValueError(f"the admin key must be at least {MIN_ADMIN_KEY_LENGTH} characters (it opens "
                             "everything); make one with: python -c \"import secrets; "
                             "print(secrets.token_urlsafe(32))\"")
        return key

    @field_validator("redis_url")
    @classmethod
    def _redis_scheme(cls, url: str) -> str:
        if url.split("://", 1)[0] not in ("redis", "rediss", "unix") or "://" not in url:
            raise ValueError("expected redis://host:port/db (or rediss://, unix://)")
        return url

    @field_validator("database_url")
    @classmethod
    def _absolute_sqlite(cls, url: str) -> str:
        """A relative SQLite path is taken from the working directory, for every process alike; a URL of
        another database is refused here rather than at the first connection."""
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError

        try:
            backend = make_url(url).get_backend_name()
        except ArgumentError:
            backend = None
        if backend not in ("sqlite", "postgresql"):
            raise ValueError("expected sqlite:///path or postgresql+psycopg://user@host/db")
        prefix = "sqlite:///"
        if url.startswith(prefix) and not url.startswith(prefix + "/") and ":memory:" not in url:
            return prefix + str(Path(url[len(prefix):]).resolve())
        return url
