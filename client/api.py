"""``TigraspClient``: the Python client of the REST API v1 (API.md), for robots, the viewer and scripts.

Retries: connection failures, 429, 502, 503 and 504 are retried with exponential back-off (honouring
``Retry-After``) for every request that is safe to repeat: GET/PUT/DELETE, and grasp requests, which always
carry an ``Idempotency-Key`` so that a retried POST returns the same job instead of a second one.
"""

from __future__ import annotations

import io
import json
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
import numpy as np

from client.models import (
    ARTIFACTS,
    TERMINAL,
    ApiError,
    Event,
    Health,
    Identity,
    Job,
    JobError,
    Key,
    ObjectInfo,
    Result,
    Review,
    Task,
)

_RETRY_STATUS = (429, 502, 503, 504)
_SAFE_METHODS = ("GET", "PUT", "DELETE", "HEAD")


class TigraspClient:
    """A session with one tigrasp server under one API key.

    base_url: e.g. ``http://127.0.0.1:8000``; api_key: sent as ``X-API-Key``; timeout: seconds per HTTP call
    (long polls extend it); retries: extra attempts for retryable failures; backoff: first wait in seconds.
    """

    def __init__(self, base_url: str, api_key: str | None = None, timeout: float = 30.0, retries: int = 3,
                 backoff: float = 0.5, transport: httpx.BaseTransport | None = None) -> None:
        headers = {"X-API-Key": api_key} if api_key else {}
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout,
                                  transport=transport)
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> TigraspClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------------------
    # transport
    # ------------------------------------------------------------------------------------------------------

    def _request(self, method: str, path: str, *, retry: bool | None = None, timeout: float | None = None,
                 **kwargs: Any) -> httpx.Response:
        """One API call; raises ApiError for a non-2xx answer once retries are spent."""
        retry = method in _SAFE_METHODS if retry is None else retry
        delay, attempt = self.backoff, 0
        while True:
            try:
                response = self._http.request(method, path, timeout=timeout or self.timeout, **kwargs)
            except httpx.TransportError as exc:
                # A refused connection reached no server, so even a non-idempotent request may be repeated.
                if attempt >= self.retries or not (retry or isinstance(exc, httpx.ConnectError)):
                    raise
                wait = delay
            else:
                if response.status_code in _RETRY_STATUS and retry and attempt < self.retries:
                    wait = _retry_after(response, delay)
                elif response.status_code >= 400:
                    raise _api_error(response)
                else:
                    return response
            time.sleep(wait)
            delay, attempt = delay * 2, attempt + 1

    def _json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self._request(method, path, **kwargs).json()

    # ------------------------------------------------------------------------------------------------------
    # health and keys
    # ------------------------------------------------------------------------------------------------------

    def health(self) -> Health:
        return Health.from_dict(self._json("GET", "/health"))

    def me(self) -> Identity:
        """This client's key: id, name and role (any role may ask); ApiError 401 for an unknown key."""
        return Identity.from_dict(self._json("GET", "/v1/me"))

    def create_key(self, name: str, role: str) -> Key:
        """A new key (admin only); ``Key.key`` is the secret, shown this once."""
        return Key.from_dict(self._json("POST", "/v1/keys", json={"name": name, "role": role}))

    def list_keys(self) -> list[Key]:
        return [Key.from_dict(k) for k in self._json("GET", "/v1/keys")]

    def delete_key(self, key_id: int) -> None:
        self._request("DELETE", f"/v1/keys/{key_id}")

    # ------------------------------------------------------------------------------------------------------
    # reference objects and task functions
    # ------------------------------------------------------------------------------------------------------

    def upload_object(self, source: str | Path | bytes | np.ndarray, name: str, category: str,
                      units: str = "m", up: Sequence[float] | None = None,
                      filename: str | None = None) -> ObjectInfo:
        """Store a reference object from a mesh file (.obj .ply .stl .off .glb) or a full cloud
        (.ply .pcd .npy .xyz; an (N, 3) or (N, 6) array goes as .npy). The server meshes a cloud. units: m,
        cm, mm or in; up: the object's up axis, by default +Z (+Y for a glTF, which is Y-up)."""
        if isinstance(source, np.ndarray):
            data, filename = _npy_bytes(source), filename or f"{name}.npy"
        elif isinstance(source, bytes):
            data, filename = source, filename or name
        else:
            data, filename = Path(source).read_bytes(), filename or Path(source).name
        form = {"name": name, "category": category, "units": units}
        if up is not None:
            form["up"] = ",".join(f"{float(u):g}" for u in up)
        response = self._request("POST", "/v1/objects", data=form,
                                 files={"file": (filename, data, "application/octet-stream")})
        return ObjectInfo.from_dict(response.json())

    def list_objects(self, category: str | None = None) -> list[ObjectInfo]:
        params = {"category": category} if category else None
        return [ObjectInfo.from_dict(o) for o in self._json("GET", "/v1/objects", params=params)]

    def get_object(self, object_id: int) -> ObjectInfo:
        return ObjectInfo.from_dict(self._json("GET", f"/v1/objects/{object_id}"))

    def get_mesh(self, object_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The stored mesh: vertices (V, 3) float64 metres and faces (F, 3) int64 (stable vertex indices)."""
        d = self._json("GET", f"/v1/objects/{object_id}/mesh", params={"format": "json"})
        vertices = np.asarray(d["vertices"], float).reshape(-1, 3)
        return vertices, np.asarray(d["faces"], np.int64).reshape(-1, 3)

    def get_mesh_file(self, object_id: int, fmt: str = "ply") -> bytes:
        return self._request("GET", f"/v1/objects/{object_id}/mesh", params={"format": fmt}).content

    def delete_object(self, object_id: int) -> None:
        self._request("DELETE", f"/v1/objects/{object_id}")

    def put_task(self, object_id: int, task: str, points: np.ndarray | Sequence[Sequence[float]],
                 values: np.ndarray | Sequence[float], lengthscale: float | None = None,
                 description: str = "") -> Task:
        """Define (or make a new version of) a task function from annotated points (P, 3) and values (P,)."""
        body: dict[str, Any] = {"points": np.asarray(points, float).tolist(),
                                "values": np.asarray(values, float).tolist(), "description": description}
        if lengthscale is not None:
            body["lengthscale"] = float(lengthscale)
        return Task.from_dict(self._json("PUT", _task_path(object_id, task), json=body))

    def list_tasks(self, object_id: int) -> list[Task]:
        return [Task.from_dict(t) for t in self._json("GET", f"/v1/objects/{object_id}/tasks")]

    def get_task(self, object_id: int, task: str, version: int | None = None) -> Task:
        params = {"version": version} if version is not None else None
        return Task.from_dict(self._json("GET", _task_path(object_id, task), params=params))

    def get_task_values(self, object_id: int, task: str) -> np.ndarray:
        """The task function per stored vertex (V,) in [0, 1]."""
        return np.asarray(self._json("GET", _task_path(object_id, task) + "/values")["values"], float)

    def delete_task(self, object_id: int, task: str) -> None:
        self._request("DELETE", _task_path(object_id, task))

    # ------------------------------------------------------------------------------------------------------
    # grasp requests and jobs
    # ------------------------------------------------------------------------------------------------------

    def request_grasps(self, cloud: np.ndarray, task: str, object_id: int | None = None,
                       category: str | None = None, frame_id: str = "", params: dict[str, Any] | None = None,
                       wait: float | None = None, idempotency_key: str | None = None) -> Job:
        """Submit a partial cloud (N, 3) or (N, 6: xyz + normals), metres, uploaded as ``.npy``.

        Exactly one of object_id / category. ``params``: k_u, epsilon, region, max_grasps, gripper,
        support_plane [nx, ny, nz, d], viewpoint [x, y, z], or views [{"viewpoint", "n_points"}, ...] for a
        cloud of several views in order. With ``wait`` (<= 60 s) the answer is the finished job when it ends
        in time. Returns the job (queued, or finished)."""
        request: dict[str, Any] = {"object_id": object_id, "category": category, "task": task,
                                   "frame_id": frame_id, "params": params or {}}
        headers = {"Idempotency-Key": idempotency_key or uuid.uuid4().hex}
        wait = float(wait) if wait else None
        query = {"wait": wait} if wait else None
        response = self._request(
            "POST", "/v1/grasp-requests", retry=True, headers=headers, params=query,
            timeout=self.timeout + (wait or 0.0),
            files={"cloud": ("cloud.npy", _npy_bytes(cloud), "application/octet-stream"),
                   "request": (None, json.dumps(request, default=_plain), "application/json")},
        )
        body = response.json()
        if response.status_code == 200:
            return Job.from_dict(body)
        return self.get_job(body["job_id"])

    def get_job(self, job_id: int, wait: float | None = None) -> Job:
        """The job; with ``wait`` (<= 60 s) the server answers when the job ends or time is up."""
        wait = float(wait) if wait else None
        params = {"wait": wait} if wait else None
        return Job.from_dict(self._json("GET", f"/v1/jobs/{int(job_id)}", params=params,
                                        timeout=self.timeout + (wait or 0.0)))

    def list_jobs(self, status: str | None = None, limit: int = 100, offset: int = 0) -> list[Job]:
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if status:
            params["status"] = status
        return [Job.from_dict(j) for j in self._json("GET", "/v1/jobs", params=params)]

    def cancel_job(self, job_id: int) -> None:
        self._request("DELETE", f"/v1/jobs/{job_id}")

    def wait(self, job_id: int, timeout: float = 300.0) -> Job:
        """Block until the job ends (long polls of <= 60 s); TimeoutError after ``timeout`` seconds. An API
        that stops answering meanwhile (restarting) is asked again until then: the job lives on in its
        database."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                job = self.get_job(job_id, wait=max(0.0, min(60.0, left)) or None)
            except (httpx.TransportError, ApiError) as exc:
                if isinstance(exc, ApiError) and exc.status not in _RETRY_STATUS or left <= 0:
                    raise
                time.sleep(min(self.backoff * 4, max(0.0, left)))
                continue
            if job.status in TERMINAL:
                return job
            if left <= 0:
                raise TimeoutError(f"job {job_id} still {job.status} after {timeout:g} s")

    def plan(self, cloud: np.ndarray, task: str, object_id: int | None = None, category: str | None = None,
             frame_id: str = "", params: dict[str, Any] | None = None, timeout: float = 300.0,
             idempotency_key: str | None = None) -> Result:
        """Request grasps and wait for them, ``timeout`` seconds in all; raises JobError unless the job
        succeeded. Give ``idempotency_key`` to retry a plan whose answer was lost without a second job."""
        deadline = time.monotonic() + timeout
        job = self.request_grasps(cloud, task, object_id, category, frame_id, params, wait=min(60.0, timeout),
                                  idempotency_key=idempotency_key)
        if job.status not in TERMINAL:
            job = self.wait(job.id, max(0.0, deadline - time.monotonic()))
        if job.status != "succeeded" or job.result is None:
            raise JobError(job)
        return job.result

    def events(self, job_id: int, last_event_id: str | None = None) -> Iterator[Event]:
        """The job's Server-Sent Events: ``stage`` events ({"stage", "progress"}) then one ``done``; from
        after ``last_event_id`` (an earlier stream's ``Event.id``) when given."""
        headers = {} if last_event_id is None else {"Last-Event-ID": last_event_id}
        with self._http.stream("GET", f"/v1/jobs/{job_id}/events", headers=headers,
                               timeout=httpx.Timeout(self.timeout, read=None)) as r:
            if r.status_code >= 400:
                r.read()
                raise _api_error(r)
            event, data, event_id = "message", [], last_event_id
            for line in r.iter_lines():
                if line.startswith(":"):
                    continue
                if not line:
                    if data:
                        yield Event(event, json.loads("\n".join(data)), event_id)
                        if event == "done":
                            return
                    event, data = "message", []
                elif line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data.append(line[5:].strip())
                elif line.startswith("id:"):
                    event_id = line[3:].strip()

    def get_artifact(self, job_id: int, name: str) -> bytes:
        """Bytes of one of a succeeded job's ARTIFACTS (reconstruction.ply, task_values.npy, variance.npy,
        utility.npy, region.npy, observed.npy)."""
        return self._request("GET", f"/v1/jobs/{int(job_id)}/artifacts/{_segment(name)}").content

    def get_artifact_array(self, job_id: int, name: str) -> np.ndarray:
        """A ``.npy`` artifact as an array (loaded without pickle): float64 (M,) for the per-vertex values,
        bool (M,) for region.npy, (N, 3) for observed.npy."""
        return np.load(io.BytesIO(self.get_artifact(job_id, name)), allow_pickle=False)

    def get_artifacts(self, job_id: int) -> dict[str, bytes]:
        """All of a succeeded job's ARTIFACTS by name (a result stored before region.npy existed lacks it)."""
        out = {}
        for name in ARTIFACTS:
            try:
                out[name] = self.get_artifact(job_id, name)
            except ApiError as exc:
                if exc.code != "artifact_not_found":
                    raise
        return out

    # ------------------------------------------------------------------------------------------------------
    # reviews
    # ------------------------------------------------------------------------------------------------------

    def create_review(self, job_id: int, rank: int, verdict: str, comment: str = "") -> Review:
        body = {"rank": _plain(rank) if isinstance(rank, np.generic) else rank, "verdict": verdict,
                "comment": comment}
        return Review.from_dict(self._json("POST", f"/v1/jobs/{job_id}/reviews", json=body))

    def list_reviews(self, job_id: int) -> list[Review]:
        return [Review.from_dict(r) for r in self._json("GET", f"/v1/jobs/{job_id}/reviews")]


def _segment(name: str) -> str:
    """One path segment, escaped so that it reaches the API as it is, which refuses a bad one: 'handover#2'
    must not be cut to 'handover' at the '#', nor '..' be resolved to the parent (a task path to the object,
    a DELETE of the task to one of the object). Dots are escaped as well, as the URL would otherwise drop
    a segment of them."""
    escaped = quote(str(name), safe="")
    return escaped.replace(".", "%2E") if set(str(name)) <= {"."} else escaped


def _task_path(object_id: int, task: str) -> str:
    return f"/v1/objects/{int(object_id)}/tasks/{_segment(task)}"


def _plain(value: Any) -> Any:
    """json.dumps' default for what numpy code hands over: scalars (np.float32, np.int64) and arrays."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON: send numbers, lists or numpy arrays")


def _npy_bytes(array: Any) -> bytes:
    """A cloud (an array, or what np.asarray takes) as ``.npy`` bytes. A masked array with masked points is
    refused (ValueError): its masked entries hold whatever the data had there (often zeros: points at the
    origin), and would be sent as points."""
    if np.ma.isMaskedArray(array):
        masked = np.ma.getmaskarray(array).reshape(len(array), -1).any(axis=1)
        if masked.any():
            raise ValueError(f"the cloud is a masked array with {int(masked.sum())} masked points: send the "
                             "others (cloud[~np.ma.getmaskarray(cloud).any(axis=1)]); if it holds several "
                             "views, count their points again")
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(np.ma.getdata(array)), allow_pickle=False)
    return buffer.getvalue()


def _retry_after(response: httpx.Response, default: float) -> float:
    try:
        return min(30.0, max(0.0, float(response.headers.get("Retry-After", default))))
    except ValueError:
        return default


def _api_error(response: httpx.Response) -> ApiError:
    try:
        error = response.json()["error"]
        return ApiError(response.status_code, error["code"], error["message"], error.get("details"))
    except (ValueError, KeyError, TypeError):
        return ApiError(response.status_code, "http_error", response.text[:500] or response.reason_phrase)
