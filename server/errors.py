"""Error bodies per API.md: ``{"error": {"code", "message", "details"}}`` for every failure, never a trace."""

from __future__ import annotations

import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, IntegrityError, OperationalError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("tigrasp.server")

_HTTP_CODES = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
               405: "method_not_allowed", 406: "not_acceptable", 409: "conflict", 413: "payload_too_large",
               415: "unsupported_media_type", 422: "validation_error", 429: "too_many_requests",
               503: "service_unavailable"}


class ApiError(Exception):
    """Raised anywhere in a request: becomes its status and error body."""

    def __init__(self, status: int, code: str, message: str, details: dict[str, Any] | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.details = details or {}
        self.headers = headers


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float as its text ("inf", "nan"): JSON has no such numbers, and a huge
    but finite input (a cloud scaled by 1e200) overflows into them in a message's details."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def error_response(status: int, code: str, message: str, details: dict | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    body = {"error": {"code": code, "message": message, "details": _finite(details or {})}}
    return JSONResponse(body, status_code=status, headers=headers)


def from_pipeline(exc: Exception, status: int = 422) -> ApiError:
    """A pipeline error (CloudError, MeshError, TaskError, PlanError: ``code``, ``details``) for the API."""
    code = getattr(exc, "code", "invalid_input")
    if code == "too_many_points":
        status = 413
    elif code in ("unsupported_format", "unsupported_mesh_format"):
        status = 415
    return ApiError(status, code, str(exc), _jsonable(getattr(exc, "details", {}) or {}))


def _jsonable(details: dict) -> dict:
    return {str(k): v if isinstance(v, str | int | float | bool | type(None) | list) else str(v)
            for k, v in details.items()}


def _validation_details(exc: RequestValidationError) -> list[dict[str, Any]]:
    return [{"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")),
             "type": e.get("type", "")} for e in exc.errors()]


def media_type(request: Request) -> str:
    """The request's Content-Type without its parameters, lower case ("" when it sent none)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def _expected_media(request: Request) -> str | None:
    """The media type the request's route reads its body as (form fields and files: multipart), or None."""
    from fastapi import params

    body = getattr(request.scope.get("route"), "body_field", None)
    if body is None:
        return None
    return "multipart/form-data" if isinstance(body.field_info, params.Form) else "application/json"


def install_handlers(app: FastAPI) -> None:
    def api_response(exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.details, exc.headers)

    @app.exception_handler(ApiError)
    async def _api(_: Request, exc: ApiError) -> JSONResponse:
        return api_response(exc)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        from server.auth import authorize_route

        errors = _validation_details(exc)
        if any(e["type"] == "json_invalid" for e in errors):
            try:  # who may send is told before what is wrong with the body
                await run_in_threadpool(authorize_route, request)
            except ApiError as refused:
                return api_response(refused)
            return error_response(400, "invalid_json", "the body is not valid JSON", {"errors": errors})
        expected = _expected_media(request)
        sent = media_type(request)
        mismatch = expected is not None and sent != expected and (sent or expected != "application/json")
        if mismatch and any(e["loc"][:1] == ["body"] for e in errors):  # JSON is read without a type too
            return error_response(415, "unsupported_media_type", f"send the body as {expected}",
                                  {"content_type": sent, "expected": expected})
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        where = ".".join(first["loc"])
        return error_response(422, "validation_error", f"{where}: {first['msg']}", {"errors": errors})

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _HTTP_CODES.get(exc.status_code, "http_error")
        return error_response(exc.status_code, code, str(exc.detail), getattr(exc, "details", None),
                              getattr(exc, "headers", None))

    @app.exception_handler(IntegrityError)
    async def _integrity(_: Request, exc: IntegrityError) -> JSONResponse:
        return error_response(409, "conflict", "the change conflicts with stored data (a duplicate?)")

    @app.exception_handler(DataError)
    async def _data(_: Request, exc: DataError) -> JSONResponse:
        return error_response(422, "invalid_value", "a value does not fit its field (too long or malformed)")

    @app.exception_handler(OperationalError)
    async def _operational(_: Request, exc: OperationalError) -> JSONResponse:
        log.error("database unavailable: %s", exc)
        return error_response(503, "database_unavailable", "the database is unavailable; retry shortly",
                              headers={"Retry-After": "2"})

    @app.exception_handler(Exception)
    async def _unexpected(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error")
        return error_response(500, "internal_error", "internal error; it has been logged")
