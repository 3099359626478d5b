"""The FastAPI application factory: settings -> database (migrated), admin key, runner, watchdog, routers."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version

from fastapi import FastAPI

from db.session import Database
from server.auth import install_admin_key
from server.errors import install_handlers
from server.jobs.runners import make_runner
from server.jobs.watchdog import Watchdog
from server.limits import BodyLimitMiddleware
from server.openapi import document
from server.routers import grasp_requests, health, jobs, keys, objects, reviews, tasks
from server.settings import Settings

log = logging.getLogger("tigrasp.server")


def package_version() -> str:
    try:
        return version("tigrasp")
    except PackageNotFoundError:
        return "0+unknown"


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service. Start-up applies migrations, installs TIGRASP_ADMIN_KEY, starts the job runner and the
    lost-job watchdog, and hands queued jobs (from before a restart) to the runner."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database(settings.database_url)
        db.migrate()
        if settings.admin_key is not None:
            install_admin_key(db, settings.admin_key.get_secret_value())
        runner = make_runner(settings)
        watchdog = Watchdog(db, runner, settings.watch_seconds, settings.stale_after_seconds,
                            settings.job_timeout_seconds)
        runner.start(on_lost=watchdog.kick)
        app.state.db, app.state.runner, app.state.watchdog = db, runner, watchdog
        watchdog.sweep(resubmit_all=True)
        watchdog.start()
        log.info("tigrasp %s: database %s, queue %s", app.state.version, db.dialect, runner.kind)
        try:
            yield
        finally:
            watchdog.stop()
            runner.stop()
            db.dispose()

    app = FastAPI(title="tigrasp", version=package_version(), lifespan=lifespan,
                  description="Task-informed grasping of partially observed objects (REST API v1).")
    app.state.settings = settings
    app.state.version = package_version()
    install_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    for module in (health, keys, objects, tasks, grasp_requests, jobs, reviews):
        app.include_router(module.router)

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = document(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
