"""Unusual input over HTTP: every bad request is a 4xx with the API.md error body that names what to fix
(never a 500), nothing is stored for it, and valid-but-unusual uploads work."""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest
from test_api_errors import grasp_multipart, npy, snapshot
from tigrasp_live import World, cylinder, live_server

from db.models import RefObject
from db.session import Database

BAD_PCD = (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE Q Q Q\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\n"
           b"DATA binary\n" + b"\0" * 36)
BAD_PLY = b"ply\nformat ascii 1.0\nelement vertex abc\nend_header\n"
CAMERA = [0.4, 0.0, 0.1]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'robustness.db'}"
    with live_server(database_url=url, workers=1) as live:
        world = World(live.url, live.admin_key)
        world.db = Database(url)
        yield world
        world.db.dispose()


def _error(response: httpx.Response, status: int, code: str) -> dict:
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["code"] == code and error["message"] and isinstance(error["details"], dict)
    return error


def _grasp(world: World, headers: dict | None = None, **kwargs: object) -> httpx.Response:
    return httpx.post(f"{world.url}/v1/grasp-requests", timeout=30,
                      headers={"X-API-Key": world.keys["robot"].key, **(headers or {})}, **kwargs)


def test_malformed_cloud_files_are_422_not_500(world):
    before = _stored(world)
    request = {"object_id": world.object.id, "task": "pour"}
    for data in (BAD_PCD, BAD_PLY, b"[" * 100_000 + b"]" * 100_000):
        error = _error(_grasp(world, **grasp_multipart(data, request)), 422, "unreadable_cloud")
        assert "could not read" in error["message"] or "header" in error["message"]
    body = b'{"object_id": %d, "task": "pour", "cloud": {"points": [[%s, 0, 0]]}}' % (world.object.id,
                                                                                      b"9" * 5000)
    _error(_grasp(world, content=body, headers={"content-type": "application/json"}), 400, "invalid_json")
    assert _stored(world) == before


def test_geometry_that_cannot_work_is_refused_at_request_time(world):
    before = _stored(world)
    good = {"object_id": world.object.id, "task": "pour", "cloud": {"points": world.cloud.tolist()}}
    down = _error(_grasp(world, json={**good, "params": {"support_plane": [0, 0, -1, 0]}}), 422,
                  "too_few_points")
    assert "sign" in down["message"] and down["details"]["n_above"] == 0
    below = {"support_plane": [0, 0, 1, 0], "viewpoint": [0.4, 0, -0.2]}
    _error(_grasp(world, json={**good, "params": below}), 422, "invalid_viewpoint")
    _error(_grasp(world, json={**good, "params": {"viewpoint": world.cloud[0].tolist()}}), 422,
           "invalid_viewpoint")
    mm = {**good, "cloud": {"points": (world.cloud * 1000).tolist()}}
    assert "millimetres" in _error(_grasp(world, json=mm), 422, "implausible_size")["message"]
    normals = {**good, "cloud": {"points": world.cloud.tolist(), "normals": world.cloud[:10].tolist()}}
    assert "(10, 3)" in _error(_grasp(world, json=normals), 422, "invalid_cloud_shape")["message"]
    assert _stored(world) == before


def test_a_cloud_of_two_views_is_planned_as_one(world):
    """Two views in one request (params ``views``): counts that do not add up, views next to a viewpoint and
    a camera in its own view's points are refused at request time, naming the view; the cylinder's two
    sides, each with its own camera, are planned together."""
    back = world.cloud * [-1.0, -1.0, 1.0]  # the side a camera at -x sees
    request = {"object_id": world.object.id, "task": "pour",
               "cloud": {"points": np.vstack([world.cloud, back]).tolist()}}
    views = [{"viewpoint": CAMERA, "n_points": len(world.cloud)},
             {"viewpoint": [-0.4, 0.0, 0.1], "n_points": len(back)}]

    def params(**extra: object) -> dict:
        return {**request, "params": {"support_plane": [0, 0, 1, 0], **extra}}

    before = _stored(world)
    short = [views[0], {**views[1], "n_points": len(back) - 1}]
    assert "add up to" in _error(_grasp(world, json=params(views=short)), 422, "invalid_views")["message"]
    _error(_grasp(world, json=params(viewpoint=CAMERA, views=views)), 422, "invalid_views")
    inside = [views[0], {**views[1], "viewpoint": back[0].tolist()}]
    error = _error(_grasp(world, json=params(views=inside)), 422, "invalid_viewpoint")
    assert error["message"].startswith("view 1: ") and error["details"]["view"] == 1
    assert _stored(world) == before
    response = _grasp(world, json=params(views=views), params={"wait": 60})
    assert response.status_code == 200, response.text
    job = response.json()
    assert job["status"] == "succeeded", job["error"]
    assert job["result"]["stats"]["n_views"] == 2 and job["result"]["params"]["views"] == views


def test_unusual_but_valid_clouds_are_accepted(world):
    """A CSV with a header and a BOM, an organised H x W x 3 array, duplicated points, and the table plane in
    the cloud: each is queued."""
    request = {"object_id": world.object.id, "task": "pour", "params": {"support_plane": [0, 0, 1, 0],
                                                                          "viewpoint": CAMERA}}
    csv = ("\ufeffx,y,z\n" + "\n".join(",".join(f"{v:.6f}" for v in p) for p in world.cloud)).encode()
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(-0.2, 0.2, 300), rng.uniform(-0.2, 0.2, 300), np.zeros(300)])
    for data in (csv, npy(world.cloud.reshape(10, 15, 3)), npy(np.repeat(world.cloud, 3, axis=0)),
                 npy(np.vstack([world.cloud, table]))):
        response = _grasp(world, **grasp_multipart(data, request))
        assert response.status_code == 202, response.text


def test_reference_in_the_wrong_unit_is_refused_with_the_fix(world):
    before = _stored(world)
    annotator = {"X-API-Key": world.keys["annotator"].key}
    big = cylinder().apply_scale(1000.0).export(file_type="stl")
    response = httpx.post(f"{world.url}/v1/objects", headers=annotator, timeout=30,
                          files={"file": ("mm.stl", big)}, data={"name": "in-mm", "category": "bottle"})
    assert "units 'mm'" in _error(response, 422, "implausible_size")["message"]
    tiny = cylinder().apply_scale(1e-3).export(file_type="stl")
    response = httpx.post(f"{world.url}/v1/objects", headers=annotator, timeout=30,
                          files={"file": ("tiny.stl", tiny)}, data={"name": "tiny", "category": "bottle"})
    _error(response, 422, "implausible_size")
    assert _stored(world) == before
    response = httpx.post(f"{world.url}/v1/objects", headers=annotator, timeout=30,
                          files={"file": ("mm.stl", big)},
                          data={"name": "名前 " + "ä" * 190, "category": "bottle", "units": "mm"})
    assert response.status_code == 201, response.text
    assert response.json()["name"] == "名前 " + "ä" * 190
    assert np.allclose(response.json()["bbox_max"], [0.025, 0.025, 0.12], atol=1e-6)


def _stored(world: World) -> dict[str, int]:
    """Row counts of what a request could add; the earlier tests' jobs and uploads still fill artifacts and
    the reference cache in the background."""
    return {k: v for k, v in snapshot(world.db).items() if k in ("objects", "task_versions", "jobs")}


def test_huge_flat_or_lone_geometry_is_a_422_not_a_500(world):
    """Finite input whose size overflows to inf in an error's details (JSON has no inf), a flat cloud or a
    single triangle as a reference: each a 422 that says what is wrong, on a connection that stays usable;
    an up axis of huge components is normalised, not zeroed."""
    before = _stored(world)
    annotator = {"X-API-Key": world.keys["annotator"].key}
    square = np.random.default_rng(3).uniform(-0.05, 0.05, (500, 3)) * [1.0, 1.0, 0.0]
    triangle = b"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n"
    robot = {"X-API-Key": world.keys["robot"].key}
    huge = {"object_id": world.object.id, "task": "pour", "cloud": {"points": (world.cloud * 1e160).tolist()}}
    with httpx.Client(base_url=world.url, timeout=30) as http:
        error = _error(http.post("/v1/grasp-requests", json=huge, headers=robot), 422, "implausible_size")
        assert error["details"]["size_m"] > 1e150
        for name, file, code in (("flat", ("flat.npy", npy(square)), "reconstruction_failed"),
                                 ("triangle", ("one.obj", triangle), "degenerate_mesh")):
            response = http.post("/v1/objects", headers=annotator, files={"file": file},
                                 data={"name": name, "category": "bottle"})
            _error(response, 422, code)
        assert _stored(world) == before
        response = http.post("/v1/objects", headers=annotator, files={"file": ("c.stl", cylinder().export(
            file_type="stl"))}, data={"name": "tilted", "category": "bottle", "up": "1e200,1e200,0"})
    assert response.status_code == 201, response.text
    with world.db.session() as session:
        stored = session.get(RefObject, response.json()["id"])
        assert np.allclose(stored.up, [0.5 ** 0.5, 0.5 ** 0.5, 0.0])


def test_an_error_body_is_json_whatever_its_details_hold():
    """JSON has no inf or NaN: a detail that overflowed to one is sent as its text, not a 500."""
    from server.errors import error_response

    response = error_response(422, "x", "m", {"size_m": float("inf"), "pair": [1.0, float("nan")],
                                              "nested": {"d": float("-inf")}})
    assert json.loads(response.body)["error"]["details"] == {"size_m": "inf", "pair": [1.0, "nan"],
                                                             "nested": {"d": "-inf"}}


def test_a_bad_pcd_reference_upload_is_a_4xx(world):
    response = httpx.post(f"{world.url}/v1/objects", headers={"X-API-Key": world.keys["annotator"].key},
                          timeout=30, files={"file": ("x.pcd", BAD_PCD)},
                          data={"name": "bad-pcd", "category": "bottle"})
    assert response.status_code in (415, 422), response.text
    assert "TYPE" in response.json()["error"]["message"]


def test_request_part_json_is_checked(world):
    response = _grasp(world, **grasp_multipart(npy(world.cloud), {"object_id": world.object.id}))
    _error(response, 422, "validation_error")
    response = _grasp(world, files={"cloud": ("c.npy", npy(world.cloud)), "request": (None, "{")})
    assert json.loads(response.text)["error"]["code"] == "invalid_json"
