"""``GET /health``: open, reports the database and queue kinds."""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.errors import ApiError
from server.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(request: Request) -> Health:
    state = request.app.state
    try:
        state.db.ping()
    except Exception as exc:  # any driver error means the same to a probe
        raise ApiError(503, "database_unavailable",
                       f"the database does not answer: {type(exc).__name__}") from exc
    if not state.runner.healthy():
        raise ApiError(503, "queue_unavailable", f"the {state.runner.kind} job queue does not answer")
    return Health(status="ok", version=state.version, database=state.db.dialect, queue=state.runner.kind)
