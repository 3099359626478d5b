"""The OpenAPI document as the API really answers: every 4xx with the error body of API.md, the key header on
every /v1 route, and the grasp-request JSON body (parsed by the route itself, so FastAPI does not see it)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

from server.routers import grasp_requests

ERROR_BODY = {
    "type": "object", "required": ["error"],
    "properties": {"error": {"type": "object", "required": ["code", "message", "details"], "properties": {
        "code": {"type": "string", "description": "stable snake_case name"},
        "message": {"type": "string", "description": "what went wrong and how to fix it"},
        "details": {"type": "object"}}}},
}
ANY_ROLE = ("/v1/me",)  # routes every valid key may call: no 403
# answers that no route declares itself: (method, path) -> {status: description}
EXTRA_RESPONSES = {
    ("post", "/v1/grasp-requests"): {
        "404": "object_not_found, task_not_found, or no_reference (none of the category has the task)",
        "503": "queue_unavailable (the job queue is down: retry after Retry-After seconds)"},
    ("post", "/v1/objects"): {"413": "too_many_points (a cloud of more than 200,000 points), or a body over "
                                     "the size limit"},
    ("get", "/v1/jobs/{job_id}/artifacts/{name}"): {"409": "job_not_finished (the job has not succeeded)"},
    ("get", "/health"): {"503": "database_unavailable or queue_unavailable"},
}
_ERROR_REF = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}


def document(app: FastAPI) -> dict[str, Any]:
    schema = FastAPI.openapi(app)
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.update(grasp_requests.openapi_schemas())
    components["ErrorBody"] = ERROR_BODY
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            if path.startswith("/v1"):
                responses.setdefault("401", {"description": "missing or unknown API key"})
                if path not in ANY_ROLE:
                    responses.setdefault("403", {"description": "the key's role may not do this"})
            if operation.get("parameters") or operation.get("requestBody"):
                responses.setdefault("422", {"description": "invalid input"})
            if "{" in path:
                responses.setdefault("404", {"description": "no such resource (the code names which)"})
            if operation.get("requestBody"):
                responses.setdefault("400", {"description": "invalid_json (a body that is not JSON)"})
                responses.setdefault("413", {"description": "payload_too_large (a body over the size limit)"})
            for code, description in EXTRA_RESPONSES.get((method, path), {}).items():
                responses.setdefault(code, {"description": description})
            if path.startswith("/v1"):
                responses.setdefault("503", {"description": "database_unavailable"})
            for code, response in responses.items():
                if code[0] in "45":
                    response["content"] = _ERROR_REF
                    response["description"] = response.get("description") or "error"
    return schema
