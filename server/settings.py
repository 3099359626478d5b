"""Service settings from the environment (``TIGRASP_*``), e.g. TIGRASP_DATABASE_URL, TIGRASP_QUEUE."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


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
    max_body_bytes: int = 64 * 1024 * 1024
    max_attempts: int = Field(2, ge=1, le=10, description="claims of a job before a lost worker fails it")
    heartbeat_seconds: float = Field(5.0, gt=0)
    stale_after_seconds: float = Field(60.0, gt=0, description="a running job with no heartbeat this long "
                                                                    "is taken as lost")
    job_timeout_seconds: float = Field(900.0, gt=0, description="a job running longer is failed")
    watch_seconds: float = Field(5.0, gt=0, description="period of the lost-job watchdog")
    max_active_jobs_per_key: int = Field(500, ge=1, description="queued + running jobs per key (else 429)")

    @field_validator("database_url")
    @classmethod
    def _absolute_sqlite(cls, url: str) -> str:
        """A relative SQLite path is taken from the working directory, for every process alike."""
        prefix = "sqlite:///"
        if url.startswith(prefix) and not url.startswith(prefix + "/") and ":memory:" not in url:
            return prefix + str(Path(url[len(prefix):]).resolve())
        return url
