"""Every 4xx of API.md answers with its error body and leaves the database as it was."""

from __future__ import annotations

import io
import json
import time

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select
from tigrasp_live import PLAN, World, live_server

from bench.dataset import DEFAULT_DATASET
from db.models import Base
from db.session import Database

LIMIT = 8 * 2**20  # a smaller body limit than the 64 MB default, so the oversize test stays light


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'errors.db'}"
    with live_server(database_url=url, workers=1, max_body_bytes=LIMIT) as live:
        world = World(live.url, live.admin_key)
        world.db = Database(url)
        await_reference_cache(world.db)
        yield world
        world.db.dispose()


def snapshot(db: Database) -> dict[str, int]:
    with db.session() as s:
        return {t.name: s.scalar(select(func.count()).select_from(t)) for t in Base.metadata.sorted_tables}


def await_reference_cache(db: Database, timeout: float = 120.0) -> None:
    """Wait for the upload's background preparation to store the reference model, so the snapshots the
    test compares see only what the error requests change."""
    deadline = time.monotonic() + timeout
    while snapshot(db)["reference_cache"] == 0:
        assert time.monotonic() < deadline, "the uploaded reference was never prepared"
        time.sleep(0.2)


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def grasp_multipart(cloud: bytes, request: dict) -> dict:
    return {"files": {"cloud": ("cloud.bin", cloud, "application/octet-stream"),
                      "request": (None, json.dumps(request), "application/json")}}


def cases(world: World) -> list[tuple[str, str, str, dict, int, str]]:
    """(label, method, path, httpx kwargs incl. headers, status, code)."""
    robot = {"X-API-Key": world.keys["robot"].key}
    annotator = {"X-API-Key": world.keys["annotator"].key}
    oid = world.object.id
    good = {"object_id": oid, "task": "pour", "params": PLAN}
    cloud = world.cloud.tolist()
    two_objects = np.vstack([world.cloud, world.cloud + [0.3, 0.0, 0.0]]).tolist()  # a neighbour 30 cm away
    far_away = (world.cloud + 2e6).tolist()
    # the camera 40 cm out along +x looking back at the cylinder, in its optical frame (z forward, y down)
    camera_axes = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns x, y, z
    optical = ((world.cloud - [0.4, 0.0, 0.06]) @ camera_axes).tolist()
    nan_cloud = world.cloud.copy()
    nan_cloud[3, 1] = np.nan
    mesh_file = {"file": ("x.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "text/plain")}
    view = np.load(DEFAULT_DATASET / "clouds" / "ycb_006_mustard_bottle__view0.npz")["points"]
    one_view = {"file": ("scan.npy", npy(view[view[:, 2] > 0.003]), "application/octet-stream")}
    return [
        ("no key", "GET", "/v1/objects", {}, 401, "missing_api_key"),
        ("bad key", "GET", "/v1/objects", {"headers": {"X-API-Key": "tg_nope"}}, 401, "invalid_api_key"),
        ("robot uploads", "POST", "/v1/objects",
         {"headers": robot, "files": mesh_file, "data": {"name": "x", "category": "y"}}, 403, "forbidden"),
        ("annotator plans", "POST", "/v1/grasp-requests",
         {"headers": annotator, "json": {**good, "cloud": {"points": cloud}}}, 403, "forbidden"),
        ("duplicate name", "POST", "/v1/objects",
         {"headers": annotator, "files": mesh_file, "data": {"name": "cylinder", "category": "y"}},
         409, "object_exists"),
        ("unreadable mesh", "POST", "/v1/objects",
         {"headers": annotator, "files": {"file": ("x.bin", bytes(range(256)) * 4, "application/x")},
          "data": {"name": "junk", "category": "y"}}, 415, "unsupported_mesh_format"),
        ("one depth view as a reference", "POST", "/v1/objects",
         {"headers": annotator, "files": one_view, "data": {"name": "half", "category": "bottle"}}, 422,
         "incomplete_cloud"),
        ("bad up", "POST", "/v1/objects",
         {"headers": annotator, "files": mesh_file, "data": {"name": "z", "category": "y", "up": "0,0"}},
         422, "invalid_up"),
        ("two objects", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "cloud": {"points": two_objects}}}, 422, "several_objects"),
        ("floating over its table", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {**PLAN, "support_plane": [0.0, 0.0, 1.0, 0.5]},
                                     "cloud": {"points": cloud}}}, 422, "implausible_support_plane"),
        ("a frame 2000 km away", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {}, "cloud": {"points": far_away}}}, 422,
         "implausible_position"),
        ("a camera's optical frame without support_plane", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"viewpoint": [0.0, 0.0, 0.0]},
                                     "cloud": {"points": optical}}}, 422, "implausible_up"),
        ("too few points", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "cloud": {"points": cloud[:49]}}}, 422, "too_few_points"),
        ("too many points", "POST", "/v1/grasp-requests",
         {"headers": robot, **grasp_multipart(npy(np.random.default_rng(0).random((200_001, 3))), good)},
         413, "too_many_points"),
        ("colours in the normals' columns", "POST", "/v1/grasp-requests",
         {"headers": robot, **grasp_multipart(npy(np.hstack([world.cloud, np.random.default_rng(0).integers(
             0, 256, world.cloud.shape)])), good)}, 422, "invalid_normals"),
        ("NaN", "POST", "/v1/grasp-requests",
         {"headers": robot, **grasp_multipart(npy(nan_cloud), good)}, 422, "non_finite_points"),
        ("NaN in JSON", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "application/json"},
          "content": json.dumps({**good, "cloud": {"points": nan_cloud.tolist()}})}, 422,
         "non_finite_points"),
        ("wrong cloud format", "POST", "/v1/grasp-requests",
         {"headers": robot, **grasp_multipart(b"\xff\xfe" * 500, good)}, 415, "unsupported_format"),
        ("wrong media type", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "text/plain"}, "content": b"hello"}, 415,
         "unsupported_media_type"),
        ("malformed JSON", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "application/json"}, "content": b"{nope"}, 400,
         "invalid_json"),
        ("JSON nested too deep", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "application/json"}, "content": b"[" * 200_000}, 400,
         "invalid_json"),
        ("unknown object", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "object_id": 999_999, "cloud": {"points": cloud}}}, 404,
         "object_not_found"),
        ("unknown task", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "task": "juggle", "cloud": {"points": cloud}}}, 404,
         "task_not_found"),
        ("unknown category", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {"category": "piano", "task": "pour", "cloud": {"points": cloud}}}, 404,
         "no_reference"),
        ("object and category", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "category": "bottle", "cloud": {"points": cloud}}}, 422,
         "invalid_target"),
        ("bad params", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"k_u": 3.0}, "cloud": {"points": cloud}}}, 422,
         "invalid_k_u"),
        ("flying-pixel switch not a boolean", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"drop_flying_pixels": "perhaps"},
                                     "cloud": {"points": cloud}}}, 422, "validation_error"),
        ("implied-support switch not a boolean", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"imply_support_plane": "sometimes"},
                                     "cloud": {"points": cloud}}}, 422, "validation_error"),
        *[(f"{name} sent as {value!r}", "POST", "/v1/grasp-requests",  # not coerced: true is not 1
           {"headers": robot, "json": {**good, "params": {**PLAN, name: value}, "cloud": {"points": cloud}}},
           422, "validation_error")
          for name, value in (("estimate_viewpoint", "yes"), ("estimate_viewpoint", 1),
                              ("imply_support_plane", 0), ("drop_flying_pixels", "true"), ("k_u", "0.5"),
                              ("k_u", True), ("epsilon", False), ("max_grasps", True), ("max_grasps", "5"),
                              ("table_margin", "0.01"), ("viewpoint", ["0.4", 0, 0.1]))],
        ("object id sent as text", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "object_id": str(oid), "cloud": {"points": cloud}}}, 422,
         "validation_error"),
        ("cloud coordinates sent as text", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "cloud": {"points": [[str(x) for x in p] for p in cloud]}}}, 422,
         "invalid_cloud_shape"),
        # who may send is told before what is wrong with the body
        *[(f"malformed JSON {label}", method, route,
           {"headers": {**headers, "Content-Type": "application/json"}, "content": b"{bad"}, status, code)
          for method, route in (("POST", "/v1/keys"), ("PUT", f"/v1/objects/{oid}/tasks/lift"),
                                ("POST", "/v1/jobs/1/reviews"))
          for label, headers, status, code in (("without a key", {}, 401, "missing_api_key"),
                                               ("with a robot's key", robot, 403, "forbidden"))],
        ("JSON to the upload", "POST", "/v1/objects",
         {"headers": annotator, "json": {"name": "x", "category": "y"}}, 415, "unsupported_media_type"),
        ("a form to key creation", "POST", "/v1/keys",
         {"headers": {"X-API-Key": world.admin._http.headers["X-API-Key"]},
          "data": {"name": "x", "role": "robot"}}, 415, "unsupported_media_type"),
        ("malformed JSON with the right key", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": {**annotator, "Content-Type": "application/json"}, "content": b"{bad"}, 400,
         "invalid_json"),
        ("table margin out of range", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"table_margin": 0.5}, "cloud": {"points": cloud}}},
         422, "invalid_table_margin"),
        ("misspelt param", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"ku": 0.5}, "cloud": {"points": cloud}}}, 422,
         "unknown_param"),
        ("too many grasps", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"max_grasps": 5000}, "cloud": {"points": cloud}}},
         422, "invalid_max_grasps"),
        ("unknown gripper", "POST", "/v1/grasp-requests",
         {"headers": robot, "json": {**good, "params": {"gripper": "hand"}, "cloud": {"points": cloud}}}, 422,
         "unknown_gripper"),
        ("wait too long", "POST", "/v1/grasp-requests?wait=61",
         {"headers": robot, "json": {**good, "cloud": {"points": cloud}}}, 422, "validation_error"),
        ("oversize body", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "application/octet-stream"}, "content": b"0" * (LIMIT + 1)},
         413, "payload_too_large"),
        ("oversize chunked body", "POST", "/v1/grasp-requests",
         {"headers": {**robot, "Content-Type": "application/json"},
          "content": iter([b"[" + b"0," * (LIMIT // 2)] * 2)}, 413, "payload_too_large"),
        ("task point far away", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": annotator, "json": {"points": [[0, 0, 0.05], [0.5, 0, 0]], "values": [1, 0]}}, 422,
         "point_off_surface"),
        ("task point at 1e200 m", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": annotator, "json": {"points": [[1e200, 0, 0]], "values": [1]}}, 422,
         "point_off_surface"),
        *[(f"lengthscale {ell:g}", "PUT", f"/v1/objects/{oid}/tasks/lift",
           {"headers": annotator, "json": {"points": [[0.025, 0, 0.05]], "values": [1], "lengthscale": ell}},
           422, "invalid_lengthscale") for ell in (1e-300, 1e-6, 0.0, -0.01, 1e6)],
        ("task value > 1", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": annotator, "json": {"points": [[0.03, 0, 0.05]], "values": [2]}}, 422,
         "validation_error"),
        ("task value > 1, JSON sent without a content type", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": annotator, "content": json.dumps({"points": [[0.03, 0, 0.05]], "values": [2]})}, 422,
         "validation_error"),
        ("task points that conflict", "PUT", f"/v1/objects/{oid}/tasks/lift",
         {"headers": annotator, "json": {"points": [[0.025, 0, 0.05], [0.025, 0.001, 0.05]],
                                         "values": [1, 0]}}, 422, "conflicting_task_points"),
        ("task on unknown object", "PUT", "/v1/objects/999999/tasks/lift",
         {"headers": annotator, "json": {"points": [[0.03, 0, 0.05]], "values": [1]}}, 404,
         "object_not_found"),
        ("unknown job", "GET", "/v1/jobs/999999", {"headers": robot}, 404, "job_not_found"),
        ("unknown route", "GET", "/v1/nothing", {"headers": robot}, 404, "not_found"),
    ]


def test_every_4xx_has_its_error_body_and_changes_nothing(world: World) -> None:
    before = snapshot(world.db)
    with httpx.Client(base_url=world.url, timeout=60) as http:
        for label, method, path, kwargs, status, code in cases(world):
            response = http.request(method, path, **kwargs)
            assert response.status_code == status, (label, response.text[:300])
            body = response.json()
            assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "details"}, label
            assert body["error"]["code"] == code, (label, body)
            assert body["error"]["message"] and "Traceback" not in response.text, label
            assert snapshot(world.db) == before, label


def test_an_oversize_body_names_the_limit_declared_or_chunked(world: World) -> None:
    robot = {"X-API-Key": world.keys["robot"].key, "Content-Type": "application/json"}
    for content in (b"0" * (LIMIT + 1), iter([b"[" + b"0," * (LIMIT // 2)] * 2)):
        response = httpx.post(f"{world.url}/v1/grasp-requests", headers=robot, content=content, timeout=60)
        assert response.status_code == 413
        assert response.json()["error"]["details"] == {"max_bytes": LIMIT}
