"""The API.md contract end to end over HTTP, against SQLite and against the real PostgreSQL."""

from __future__ import annotations

import io

import httpx
import numpy as np
import pytest
import trimesh
from tigrasp_live import HEIGHT, PLAN, RADIUS, World, live_server, middle_band, pg_schema

from client import ARTIFACTS, ApiError


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def world(request, tmp_path_factory) -> World:
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'tigrasp.db'}"
        with live_server(database_url=url, workers=1) as live:
            yield World(live.url, live.admin_key)
    else:
        with pg_schema() as url, live_server(database_url=url, workers=1) as live:
            yield World(live.url, live.admin_key)


@pytest.fixture(scope="module")
def finished_job(world: World):
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, frame_id="base_link",
                                     params=PLAN, wait=60)
    if not job.done:
        job = world.robot.wait(job.id, timeout=120)
    assert job.status == "succeeded", job.error
    return job


def test_health_names_database_and_queue(world: World) -> None:
    health = httpx.get(world.url + "/health").json()
    assert health["status"] == "ok" and health["queue"] == "local"
    assert health["database"] in ("sqlite", "postgresql") and health["version"]


def test_keys_are_shown_once_and_revocation_is_immediate(world: World) -> None:
    created = world.admin.create_key("temp", "robot")
    assert len(created.key) >= 43  # 32 random bytes, URL-safe
    listed = {k.id: k for k in world.admin.list_keys()}
    assert created.id in listed and listed[created.id].key is None
    raw = httpx.get(world.url + "/v1/keys", headers={"X-API-Key": world.admin._http.headers["X-API-Key"]})
    assert created.key not in raw.text
    temp = world.client("robot").__class__(world.url, created.key)
    assert temp.list_objects()
    world.admin.delete_key(created.id)
    with pytest.raises(ApiError) as err:
        temp.list_objects()
    assert err.value.status == 401 and err.value.code == "invalid_api_key"


@pytest.mark.parametrize(("role", "allowed"), [("annotator", False), ("reviewer", False), ("robot", False)])
def test_only_admin_manages_keys(world: World, role: str, allowed: bool) -> None:
    with pytest.raises(ApiError) as err:
        world.client(role).list_keys()
    assert err.value.status == 403 and err.value.code == "forbidden"


@pytest.mark.parametrize("role", ["admin", "annotator", "reviewer", "robot"])
def test_me_names_the_calling_key(world: World, role: str) -> None:
    me = (world.admin if role == "admin" else world.client(role)).me()
    assert me.role == role
    if role != "admin":
        assert (me.id, me.name) == (world.keys[role].id, world.keys[role].name)
    for headers in ({}, {"X-API-Key": "tg_not-a-key"}):
        response = httpx.get(world.url + "/v1/me", headers=headers)
        assert response.status_code == 401 and response.json()["error"]["code"].endswith("api_key")
    schema = httpx.get(world.url + "/openapi.json").json()
    responses = schema["paths"]["/v1/me"]["get"]["responses"]
    assert "401" in responses and "403" not in responses  # every valid key may ask
    me_schema = responses["200"]["content"]["application/json"]["schema"]
    assert set(schema["components"]["schemas"][me_schema["$ref"].rsplit("/", 1)[1]]["properties"]) == {
        "id", "name", "role"}


def test_the_openapi_document_names_what_the_api_answers(world: World) -> None:
    schema = httpx.get(world.url + "/openapi.json").json()
    paths = schema["paths"]
    for path, operations in paths.items():
        for method, operation in operations.items():
            if "{" in path:
                assert "404" in operation["responses"], (method, path)
            if path.startswith("/v1"):
                assert "503" in operation["responses"], (method, path)
    grasp = paths["/v1/grasp-requests"]["post"]["responses"]
    assert {"400", "404", "413", "415", "429", "503"} <= set(grasp)
    assert "409" in paths["/v1/jobs/{job_id}/artifacts/{name}"]["get"]["responses"]
    assert "413" in paths["/v1/objects"]["post"]["responses"]
    params = schema["components"]["schemas"]["PlanParamsIn"]
    assert params["additionalProperties"] is False and "transfer" in params["properties"]
    k_u = params["properties"]["k_u"]
    assert (k_u["minimum"], k_u["maximum"]) == (0, 1)


def test_objects_report_their_mesh(world: World, mesh) -> None:
    obj = world.robot.get_object(world.object.id)
    assert obj.n_vertices == len(mesh.vertices) and obj.n_faces == len(mesh.faces)
    assert obj.watertight and obj.source == "mesh" and obj.tasks == ["pour"]
    np.testing.assert_allclose(obj.bbox_min, mesh.bounds[0], atol=1e-9)
    assert abs(obj.area - mesh.area) < 1e-9
    vertices, faces = world.reviewer.get_mesh(obj.id)
    np.testing.assert_allclose(vertices, mesh.vertices)  # stable vertex order
    np.testing.assert_array_equal(faces, mesh.faces)
    assert world.robot.get_mesh_file(obj.id, "ply")[:3] == b"ply"
    assert world.robot.get_mesh_file(obj.id, "obj").count(b"\nv ") >= len(mesh.vertices) - 1
    assert [o.name for o in world.robot.list_objects(category="bottle")] == ["cylinder"]
    assert world.robot.list_objects(category="mug") == []


def test_an_object_says_its_up_axis_a_gltf_y_up_by_default(world: World, mesh) -> None:
    assert world.robot.get_object(world.object.id).up.tolist() == [0.0, 0.0, 1.0]
    lying = mesh.copy().apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    gltf = world.annotator.upload_object(lying.export(file_type="glb"), "cylinder-gltf", "gltf-test",
                                         filename="cylinder.glb")
    sent = world.annotator.upload_object(lying.export(file_type="glb"), "cylinder-gltf-z", "gltf-test",
                                         filename="cylinder.glb", up=(0, 0, 1))
    try:
        assert gltf.up.tolist() == [0.0, 1.0, 0.0] and sent.up.tolist() == [0.0, 0.0, 1.0]
    finally:
        for obj in (gltf, sent):
            world.admin.delete_object(obj.id)


def test_cloud_upload_becomes_a_mesh_and_mm_units_scale(world: World, mesh) -> None:
    points, _ = mesh.sample(3000, return_index=True)
    normals = mesh.face_normals[_]
    buffer = io.BytesIO()
    np.save(buffer, np.hstack([points * 1000.0, normals]))
    obj = world.annotator.upload_object(buffer.getvalue(), "cylinder-scan", "bottle", units="mm",
                                        filename="scan.npy")
    assert obj.source == "cloud" and obj.n_faces > 100
    assert np.all(np.abs(obj.bbox_max - mesh.bounds[1]) < 0.01)
    world.admin.delete_object(obj.id)
    with pytest.raises(ApiError) as err:
        world.robot.get_object(obj.id)
    assert err.value.status == 404 and err.value.code == "object_not_found"


def test_task_versions(world: World, mesh) -> None:
    points, values = middle_band(mesh)
    response = httpx.put(f"{world.url}/v1/objects/{world.object.id}/tasks/handover",
                         headers=world.annotator._http.headers,
                         json={"points": points.tolist(), "values": (1 - values).tolist()})
    assert response.status_code == 201 and response.json()["version"] == 1
    second = world.annotator.put_task(world.object.id, "handover", points, values, lengthscale=0.02)
    assert second.version == 2 and second.lengthscale == 0.02
    first = world.robot.get_task(world.object.id, "handover", version=1)
    np.testing.assert_allclose(first.values, 1 - values)
    g = world.robot.get_task_values(world.object.id, "handover")
    assert g.shape == (len(mesh.vertices),) and 0 <= g.min() and g.max() <= 1
    assert 0 < second.graspable_fraction < 1
    assert {t.task for t in world.robot.list_tasks(world.object.id)} == {"pour", "handover"}
    world.annotator.delete_task(world.object.id, "handover")
    with pytest.raises(ApiError) as err:
        world.robot.get_task(world.object.id, "handover")
    assert err.value.status == 404 and err.value.code == "task_not_found"
    assert world.robot.get_object(world.object.id).tasks == ["pour"]


def test_a_point_off_the_surface_is_named(world: World, mesh) -> None:
    points, values = middle_band(mesh)
    points[7] += [0.0, 0.0, 0.2]
    with pytest.raises(ApiError) as err:
        world.annotator.put_task(world.object.id, "lift", points, values)
    assert err.value.status == 422 and err.value.details.get("index") == 7


def test_grasp_job_result_and_artifacts(world: World, finished_job) -> None:
    result = finished_job.result
    assert result.reference_object_id == world.object.id and result.task == "pour"
    assert result.frame_id == "base_link" and result.raw["units"] == "m"
    assert result.raw["quaternion_order"] == "xyzw" and result.gripper["name"] == "pg70"
    assert 1 <= len(result.grasps) <= PLAN["max_grasps"]
    best = result.grasps[0]
    assert best.rank == 0 and np.isclose(np.linalg.norm(best.orientation), 1.0)
    np.testing.assert_allclose(best.rotation @ best.rotation.T, np.eye(3), atol=1e-6)
    assert result.stats["n_points"] == len(world.cloud)
    assert result.stats["part_hidden"] is False and result.stats["suggested_viewpoint"] is None
    assert set(finished_job.timings) >= {"queue_wait", "plan_grasps"}
    # the effective parameters: the request's, defaults filled in
    assert result.params["support_plane"] == PLAN["support_plane"]
    assert result.params["max_grasps"] == PLAN["max_grasps"]
    params = result.params
    assert (params["region"], params["epsilon"], params["k_u"]) == ("uncertainty", 0.5, 0.8)
    assert params["drop_flying_pixels"] is False and params["table_margin"] == 0.002
    assert 0 < result.gripper["finger_length"] < 0.2 and 0 < result.gripper["palm_width"] < 0.3
    files = world.reviewer.get_artifacts(finished_job.id)
    assert set(files) == set(ARTIFACTS)
    g = world.robot.get_artifact_array(finished_job.id, "task_values.npy")
    u = world.robot.get_artifact_array(finished_job.id, "utility.npy")
    region = world.robot.get_artifact_array(finished_job.id, "region.npy")
    assert g.shape == u.shape == region.shape == (result.stats["n_reconstruction_vertices"],)
    assert region.dtype == bool and region.sum() == result.stats["n_region_vertices"]
    np.testing.assert_array_equal(region, u > result.params["epsilon"])
    assert world.robot.get_artifact(finished_job.id, "reconstruction.ply")[:3] == b"ply"
    with pytest.raises(ApiError) as err:
        world.robot.get_artifact(finished_job.id, "secret.txt")
    assert err.value.status == 404


def test_events_end_with_done(world: World, finished_job) -> None:
    events = list(world.robot.events(finished_job.id))
    assert events[-1].event == "done" and events[-1].data == {"status": "succeeded"}
    assert all(e.event == "stage" and {"stage", "progress"} <= set(e.data) for e in events[:-1])


def test_a_reconnected_stream_resumes_after_its_last_event_id(world: World, finished_job) -> None:
    events = list(world.robot.events(finished_job.id))
    stages = [e for e in events if e.event == "stage"]
    assert [e.id for e in stages] == [f"1.{i}" for i in range(len(stages))]  # a finished job: its whole log
    middle = len(stages) // 2
    resumed = list(world.robot.events(finished_job.id, last_event_id=stages[middle].id))
    assert [e.data for e in resumed] == [e.data for e in events[middle + 1:]]
    for stale in ("2.0", "x", ""):  # another attempt's id, or none that parses: the whole log again
        assert [e.data for e in world.robot.events(finished_job.id, last_event_id=stale)] == \
            [e.data for e in events]


def test_idempotency_key_returns_the_same_job(world: World) -> None:
    first = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN,
                                       idempotency_key="retry-1")
    again = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN,
                                       idempotency_key="retry-1")
    assert again.id == first.id
    with pytest.raises(ApiError) as err:
        world.robot.request_grasps(world.cloud[:-5], "pour", object_id=world.object.id, params=PLAN,
                                   idempotency_key="retry-1")
    assert err.value.status == 409 and err.value.code == "idempotency_key_reused"
    assert world.robot.wait(first.id, timeout=120).status == "succeeded"


def test_a_cloud_with_its_table_and_no_plane_is_planned_on_the_table_found(world: World) -> None:
    """The cylinder's view with the table around it (a crop a robot did not segment), sent without
    support_plane: the table is found, its points are not the object's, and the grasps keep above it."""
    rng = np.random.default_rng(5)
    ring = rng.uniform(-0.15, 0.15, (900, 2))
    ring = ring[np.linalg.norm(ring, axis=1) > RADIUS + 0.01]
    table = np.c_[ring, rng.normal(0.0, 3e-4, len(ring))]
    plan = {k: v for k, v in PLAN.items() if k != "support_plane"}
    result = world.robot.plan(np.vstack([world.cloud, table]), "pour", object_id=world.object.id, params=plan,
                              timeout=120)
    np.testing.assert_allclose(result.stats["estimated_support_plane"], [0, 0, 1, 0], atol=2e-3)
    assert result.params["support_plane"] is None and result.grasps
    assert min(np.array(g.contacts)[:, 2].min() for g in result.grasps) > 0.01
    off = world.robot.plan(world.cloud, "pour", object_id=world.object.id,
                           params={**plan, "estimate_support_plane": False}, timeout=120)
    assert off.stats["estimated_support_plane"] is None
    # no plane sent or found: the cylinder rests at its lowest point, unless the request says it does not
    lowest = float(np.asarray(world.cloud)[:, 2].min())
    assert off.stats["implied_support_plane"][:3] == [0.0, 0.0, 1.0]
    assert -lowest - 0.01 < off.stats["implied_support_plane"][3] <= -lowest + 1e-9
    free = world.robot.plan(world.cloud, "pour", object_id=world.object.id,
                            params={**plan, "estimate_support_plane": False, "imply_support_plane": False},
                            timeout=120)
    assert free.stats["implied_support_plane"] is None and free.params["imply_support_plane"] is False


def test_category_request_names_the_chosen_reference(world: World) -> None:
    result = world.robot.plan(world.cloud, "pour", category="bottle", params=PLAN, timeout=120)
    assert result.reference_object_id == world.object.id
    selection = result.raw["selection"]
    assert selection["method"] == "d2_shape_distribution"
    assert selection["candidates"][0]["object_id"] == world.object.id


def test_a_category_request_plans_with_the_reference_of_the_clouds_size(world: World) -> None:
    """Three references of one category; the robot's view (the slim bottle's side) is planned with the one of
    its own size, and the result lists every candidate, nearest first."""
    sizes = {"tall can": (0.03, 0.22), "slim can": (RADIUS, HEIGHT), "wide can": (0.05, 0.08)}
    ids = {}
    try:
        for name, (radius, height) in sizes.items():
            mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=40).subdivide()
            mesh.apply_translation([0.0, 0.0, height / 2])
            obj = world.annotator.upload_object(mesh.export(file_type="ply"), name, "can",
                                                filename=f"{name}.ply")
            ids[name] = obj.id
            world.annotator.put_task(obj.id, "hold", *middle_band(mesh))
        result = world.robot.plan(world.cloud, "hold", category="can", params=PLAN, timeout=180)
        assert result.reference_object_id == ids["slim can"]
        candidates = result.raw["selection"]["candidates"]
        assert {c["object_id"] for c in candidates} == set(ids.values())
        assert candidates[0]["object_id"] == ids["slim can"]
        assert [c["distance"] for c in candidates] == sorted(c["distance"] for c in candidates)
    finally:
        for object_id in ids.values():
            world.admin.delete_object(object_id)


def test_cancel_a_queued_or_running_job(world: World) -> None:
    job = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    world.robot.cancel_job(job.id)
    final = world.robot.wait(job.id, timeout=60)
    assert final.status == "cancelled" and final.result is None
    with pytest.raises(ApiError) as err:
        world.robot.cancel_job(job.id)
    assert err.value.status == 409


def test_robots_see_only_their_own_jobs(world: World, finished_job) -> None:
    other = world.admin.create_key("other robot", "robot")
    stranger = world.client("robot").__class__(world.url, other.key)
    assert stranger.list_jobs() == []
    with pytest.raises(ApiError) as err:
        stranger.get_job(finished_job.id)
    assert err.value.status == 404
    assert finished_job.id in {j.id for j in world.robot.list_jobs(status="succeeded")}
    assert finished_job.id in {j.id for j in world.reviewer.list_jobs()}
    with pytest.raises(ApiError) as err:
        world.annotator.list_jobs()
    assert err.value.status == 403


def test_reviews(world: World, finished_job) -> None:
    review = world.reviewer.create_review(finished_job.id, 0, "approved", "good pour grasp")
    assert review.reviewer == "test reviewer" and review.verdict == "approved"
    assert [r.id for r in world.admin.list_reviews(finished_job.id)] == [review.id]
    with pytest.raises(ApiError) as err:
        world.robot.create_review(finished_job.id, 0, "approved")
    assert err.value.status == 403
    with pytest.raises(ApiError) as err:
        world.reviewer.create_review(finished_job.id, 999, "rejected")
    assert err.value.status == 422 and err.value.code == "invalid_rank"
