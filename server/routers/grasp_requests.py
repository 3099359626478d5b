"""``POST /v1/grasp-requests`` (robot, admin): a partial cloud in, a queued job out.

The body is JSON (cloud inline) or multipart (a binary ``cloud`` file: .npy, .ply, .pcd, plus a ``request``
part with the same JSON without the cloud). Everything is checked before a job exists, so a bad request
leaves no trace in the database.
"""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, Header, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from db.arrays import to_npy
from db.models import TERMINAL_STATUSES, Job, RefObject, TaskVersion
from db.session import Database
from server.auth import Caller, require
from server.deps import DB, object_or_404
from server.errors import ApiError, from_pipeline, media_type
from server.jobs.runners import QueueUnavailable
from server.routers.jobs import Wait, read_job, wait_for_job
from server.schemas import GraspRequestFields, GraspRequestIn, JobAccepted, JobOut
from server.services.tasks import get_version
from server.settings import Settings

router = APIRouter(tags=["grasp requests"])
Robot = Annotated[Caller, Depends(require("robot"))]

_MULTIPART_SCHEMA = {
    "type": "object", "required": ["cloud", "request"],
    "properties": {"cloud": {"type": "string", "format": "binary", "description": ".npy, .ply or .pcd"},
                   "request": {"type": "string", "description": "the JSON request without 'cloud'"}},
}
_OPENAPI = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"$ref": "#/components/schemas/GraspRequestIn"}},
    "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
}}}


def openapi_schemas() -> dict[str, dict]:
    """Component schemas of the JSON body, which FastAPI does not see (the route parses its body itself)."""
    full = GraspRequestIn.model_json_schema(ref_template="#/components/schemas/{model}")
    return {**full.pop("$defs", {}), "GraspRequestIn": full}


def _invalid(exc: ValidationError, prefix: str) -> RequestValidationError:
    errors = [{**e, "loc": (prefix, *e["loc"])} for e in exc.errors(include_url=False, include_input=False)]
    return RequestValidationError(errors)


def _fields(obj: Any, prefix: str) -> GraspRequestFields:
    if not isinstance(obj, dict):
        raise ApiError(422, "validation_error", "the request must be a JSON object")
    try:
        fields = GraspRequestFields.model_validate(obj)
    except ValidationError as exc:
        raise _invalid(exc, prefix) from exc
    if (fields.object_id is None) == (fields.category is None):
        raise ApiError(422, "invalid_target", "give exactly one of object_id or category",
                       {"object_id": fields.object_id, "category": fields.category})
    return fields


def _json_cloud(cloud: Any) -> Any:
    """A JSON ``cloud`` ({"points": N x 3, "normals": N x 3 | null}) as a pipeline Cloud."""
    from pipeline.cloud import Cloud

    if not isinstance(cloud, dict) or "points" not in cloud or set(cloud) - {"points", "normals"}:
        raise ApiError(422, "invalid_cloud_shape",
                       'cloud must be {"points": [[x, y, z], ...], "normals": null}')
    try:
        points = _numbers(cloud["points"])
        normals = None if cloud.get("normals") is None else _numbers(cloud["normals"])
    except (TypeError, ValueError, OverflowError) as exc:
        raise ApiError(422, "invalid_cloud_shape", "cloud points must be a list of [x, y, z] numbers "
                       "(not strings)") from exc
    if points.ndim != 2 or points.shape[1:] != (3,):
        raise ApiError(422, "invalid_cloud_shape", f"cloud points must be N x 3, got {points.shape}",
                       {"shape": list(points.shape)})
    if normals is not None and normals.shape != points.shape:
        raise ApiError(422, "invalid_cloud_shape", f"cloud normals must be N x 3 like the points "
                       f"{points.shape}, got {normals.shape}", {"shape": list(normals.shape)})
    return Cloud(points, normals)


def _numbers(rows: Any) -> np.ndarray:
    """Nested JSON lists of numbers as float64; strings and booleans (which numpy would convert) are a
    TypeError."""
    array = np.asarray(rows)  # the lists are read once; only mixed ones (None, huge integers) once more
    if array.dtype.kind in "USb":
        raise TypeError("expected numbers")
    return array.astype(np.float64) if array.dtype.kind in "iuf" else np.asarray(rows, dtype=np.float64)


async def parse(request: Request) -> tuple[GraspRequestFields, Any]:
    """(the request fields, the cloud) from a JSON or multipart body; 400/413/415/422 on bad input.

    The body is read here; decoding and checking it (CPU work) runs in a worker thread, off the event loop.
    """
    media = media_type(request)
    if media == "application/json":
        return await run_in_threadpool(_decode_json, await request.body())
    if media == "multipart/form-data":
        form = await request.form(max_part_size=request.app.state.settings.max_body_bytes)
        part, spec = form.get("cloud"), form.get("request")
        if part is None or spec is None:
            raise ApiError(422, "missing_part", "multipart needs a 'cloud' file and a 'request' JSON part")
        text = await spec.read() if isinstance(spec, UploadFile) else spec.encode()
        data = await part.read() if isinstance(part, UploadFile) else part.encode()
        return await run_in_threadpool(_decode_multipart, text, data)
    raise ApiError(415, "unsupported_media_type", "send application/json, or multipart/form-data with a "
                   "'cloud' file and a 'request' part", {"content_type": media})


def _load_json(data: bytes, what: str) -> Any:
    try:
        return json.loads(data)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, a 5,000-digit integer
        raise ApiError(400, "invalid_json", f"{what} is not valid JSON: {exc}") from exc


def _decode_json(body: bytes) -> tuple[GraspRequestFields, Any]:
    obj = _load_json(body, "the body")
    cloud = obj.pop("cloud", None) if isinstance(obj, dict) else None
    fields = _fields(obj, "body")
    if cloud is None:
        raise ApiError(422, "missing_cloud", "the request needs a 'cloud' with 'points'")
    return fields, _checked(_json_cloud(cloud))


def _decode_multipart(request_part: bytes, cloud_part: bytes) -> tuple[GraspRequestFields, Any]:
    from pipeline.cloud import CloudError
    from pipeline.cloud_formats import read_cloud

    fields = _fields(_load_json(request_part, "the 'request' part"), "request")
    try:
        return fields, _checked(read_cloud(cloud_part))
    except CloudError as exc:
        raise from_pipeline(exc) from exc


def _checked(cloud: Any) -> Any:
    from pipeline.cloud import CloudError, validate_cloud

    try:
        return validate_cloud(cloud)
    except CloudError as exc:
        raise from_pipeline(exc) from exc


def _plan_params(fields: GraspRequestFields) -> tuple[dict[str, Any], Any]:
    """The params as stored with the job, and the pipeline's PlanParams of them (its own validation)."""
    from pipeline.params import PlanParams

    params = {k: v for k, v in fields.params.model_dump().items() if v is not None}
    try:
        return params, PlanParams.from_dict(params)
    except (ValueError, TypeError) as exc:
        raise from_pipeline(exc) if hasattr(exc, "code") else ApiError(
            422, "invalid_params", f"params: {exc}") from exc


def _check_view(cloud: Any, plan: Any) -> None:
    """The cloud against its support plane and viewpoint, or each view's points against its own camera (a
    flipped plane, a camera inside the cloud, a cloud in millimetres, point counts that do not add up), and,
    without a support plane, whether its frame's +z can be up: 422 now rather than a failed job later."""
    from pipeline.cloud import CloudError, check_view
    from pipeline.run import check_gravity
    from pipeline.views import ViewsError, check_views

    try:
        if plan.views:
            check_views(cloud.points, plan.support_plane, plan.views)
        else:
            check_view(cloud.points, plan.support_plane, plan.viewpoint)
        check_gravity(cloud, plan)
    except (CloudError, ViewsError) as exc:
        raise from_pipeline(exc) from exc


def _enqueue(db: Database, settings: Settings, caller: Caller, fields: GraspRequestFields, params: dict,
             cloud: bytes, digest: str, key: str | None) -> tuple[int, bool]:
    """(job id, created): a new queued job, or the one an earlier request with this Idempotency-Key made."""
    with db.write() as s:
        if key is not None:
            earlier = s.scalars(select(Job).where(Job.owner_key_id == caller.key_id,
                                                  Job.idempotency_key == key)).first()
            if earlier is not None:
                if earlier.request_hash != digest:
                    raise ApiError(409, "idempotency_key_reused", "this Idempotency-Key was used for a "
                                   "different request; use a new key", {"job_id": earlier.id})
                return earlier.id, False
        version = None
        if fields.object_id is not None:
            object_or_404(s, fields.object_id)
            version = get_version(s, fields.object_id, fields.task).version
        elif s.scalar(select(func.count()).select_from(TaskVersion).join(RefObject).where(
                RefObject.category == fields.category, TaskVersion.task == fields.task,
                TaskVersion.deleted_at.is_(None))) == 0:
            raise ApiError(404, "no_reference", f"no reference of category {fields.category!r} has task "
                           f"{fields.task!r}", {"category": fields.category, "task": fields.task})
        limit = settings.max_active_jobs_per_key
        active = s.scalar(select(func.count()).select_from(Job).where(
            Job.owner_key_id == caller.key_id, Job.status.in_(("queued", "running"))))
        if active >= limit:
            raise ApiError(429, "too_many_jobs", f"this key has {active} unfinished jobs (limit {limit}); "
                           "wait for some to end", {"active": active, "limit": limit},
                           headers={"Retry-After": "2"})
        job = Job(owner_key_id=caller.key_id, idempotency_key=key, request_hash=digest,
                  object_id=fields.object_id, category=fields.category, task=fields.task,
                  task_version=version,
                  frame_id=fields.frame_id, params=params, cloud=cloud, max_attempts=settings.max_attempts)
        s.add(job)
        s.flush()
        return job.id, True


def _delete(db: Database, job_id: int) -> None:
    with db.write() as s:
        s.delete(s.get(Job, job_id))


def _request_hash(fields: GraspRequestFields, cloud: bytes) -> str:
    digest = hashlib.sha256(json.dumps(fields.model_dump(mode="json"), sort_keys=True).encode())
    digest.update(cloud)
    return digest.hexdigest()


def _accepted(job_id: int, status: str) -> JSONResponse:
    body = JobAccepted(job_id=job_id, status=status,
                       links={"self": f"/v1/jobs/{job_id}", "events": f"/v1/jobs/{job_id}/events"})
    return JSONResponse(jsonable_encoder(body), status_code=202, headers={"Location": f"/v1/jobs/{job_id}"})


@router.post("/v1/grasp-requests", status_code=202, response_model=JobAccepted, openapi_extra=_OPENAPI,
             responses={200: {"model": JobOut, "description": "the finished job (with ?wait=S)"},
                        409: {"description": "Idempotency-Key reused for another request"},
                        413: {"description": "too many points or body too large"},
                        415: {"description": "unsupported media type or cloud format"},
                        429: {"description": "too many unfinished jobs for this key"}})
async def create_grasp_request(
    request: Request, db: DB, caller: Robot, wait: Wait = None,
    idempotency_key: Annotated[str | None, Header(max_length=200, pattern=r"^[\x21-\x7e]+$")] = None,
) -> JSONResponse:
    fields, cloud = await parse(request)
    params, plan = await run_in_threadpool(_plan_params, fields)
    await run_in_threadpool(_check_view, cloud, plan)
    array = cloud.points if cloud.normals is None else np.hstack([cloud.points, cloud.normals])
    blob = to_npy(np.asarray(array, np.float64))
    digest = _request_hash(fields, blob)
    state = request.app.state
    try:
        job_id, created = await run_in_threadpool(_enqueue, db, state.settings, caller, fields, params, blob,
                                                  digest, idempotency_key)
    except IntegrityError:  # the same Idempotency-Key raced in twice: the first one won
        job_id, created = await run_in_threadpool(_enqueue, db, state.settings, caller, fields, params, blob,
                                                  digest, idempotency_key)
    if created:
        try:
            await run_in_threadpool(state.runner.submit, job_id)
        except QueueUnavailable as exc:
            await run_in_threadpool(_delete, db, job_id)
            raise ApiError(503, "queue_unavailable", f"the job queue is unavailable ({exc}); retry shortly",
                           headers={"Retry-After": "5"}) from exc
    if not wait:
        return _accepted(job_id, "queued" if created else (await run_in_threadpool(read_job, db, job_id,
                                                                                     caller)).status)
    job = await wait_for_job(db, job_id, caller, wait)
    if job.status in TERMINAL_STATUSES:
        return JSONResponse(jsonable_encoder(job), status_code=200,
                            headers={"Location": f"/v1/jobs/{job_id}"})
    return _accepted(job_id, job.status)
