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
_ERROR_REF = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}


def document(app: FastAPI) -> dict[str, Any]:
    schema = FastAPI.openapi(app)
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.update(grasp_requests.openapi_schemas())
    components["ErrorBody"] = ERROR_BODY
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    for path, operations in schema["paths"].items():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            if path.startswith("/v1"):
                responses.setdefault("401", {"description": "missing or unknown API key"})
                if path not in ANY_ROLE:
                    responses.setdefault("403", {"description": "the key's role may not do this"})
            if operation.get("parameters") or operation.get("requestBody"):
                responses.setdefault("422", {"description": "invalid input"})
            for code, response in responses.items():
                if code.startswith("4"):
                    response["content"] = _ERROR_REF
                    response["description"] = response.get("description") or "error"
    return schema
