"""The Python client against a real server: typed results, error codes, and retries that honour 429."""

from __future__ import annotations

import numpy as np
import pytest
from tigrasp_live import PLAN, World, cylinder, live_server

from client import ApiError, TigraspClient


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'client.db'}"
    with live_server(database_url=url, workers=1, max_active_jobs_per_key=1) as live:
        yield World(live.url, live.admin_key)


def test_a_busy_key_is_told_429_and_a_retrying_client_gets_through(world: World) -> None:
    first = world.robot.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    impatient = TigraspClient(world.url, world.keys["robot"].key, retries=0)
    with pytest.raises(ApiError) as err:
        impatient.request_grasps(world.cloud, "pour", object_id=world.object.id, params=PLAN)
    assert err.value.status == 429 and err.value.code == "too_many_jobs"
    patient = TigraspClient(world.url, world.keys["robot"].key, retries=30)  # Retry-After: 2 s each
    result = patient.plan(world.cloud, "pour", object_id=world.object.id, params=PLAN, timeout=180)
    assert world.robot.get_job(first.id).status == "succeeded"
    assert result.grasps and result.reference_object_id == world.object.id


def test_typed_grasps_give_poses(world: World) -> None:
    result = world.robot.plan(world.cloud, "pour", object_id=world.object.id, params=PLAN, timeout=180)
    for grasp in result.grasps:
        pose = grasp.pose()
        np.testing.assert_allclose(pose[:3, 3], grasp.position)
        np.testing.assert_allclose(pose[:3, 0], grasp.approach, atol=1e-6)  # x = approach
        np.testing.assert_allclose(pose[:3, 1], grasp.closing, atol=1e-6)  # y = closing
        assert grasp.contacts.shape == (2, 3) and grasp.width > 0
    assert [g.rank for g in result.grasps] == list(range(len(result.grasps)))


def test_unreachable_server_raises_after_retries() -> None:
    import httpx

    from server.embedded import free_port

    dead = TigraspClient(f"http://127.0.0.1:{free_port()}", "k", retries=1, backoff=0.01)
    with pytest.raises(httpx.ConnectError):
        dead.health()


def test_the_viewers_client_reports_an_unreachable_api_as_an_api_error() -> None:
    """The viewer's panels handle ApiError: an API that does not answer must be one too, not a traceback."""
    from server.embedded import free_port
    from web.session import ViewerClient

    dead = ViewerClient(f"http://127.0.0.1:{free_port()}", "k", retries=0)
    with pytest.raises(ApiError) as err:
        dead.list_objects()
    assert err.value.status == 503 and err.value.code == "api_unreachable"
    assert "did not answer" in err.value.message


def test_a_task_name_is_sent_whole(world: World) -> None:
    """'pour#2' or 'pour?v=2' reaches the API (which refuses the name), not cut to 'pour' at the '#' or '?'
    and saved as a new version of that task."""
    before = world.annotator.get_task(world.object.id, "pour")
    for name in ("pour#2", "pour?v=2", "pour/2"):
        with pytest.raises(ApiError) as err:
            world.annotator.put_task(world.object.id, name, before.points, [0.5] * len(before.points))
        assert err.value.status in (404, 422), (name, err.value)
    assert world.annotator.get_task(world.object.id, "pour").version == before.version


def test_dot_names_reach_the_api_and_delete_nothing_else(world: World) -> None:
    """'..' was resolved by the URL to the parent: delete_task(id, '..') deleted the whole object."""
    extra = world.annotator.upload_object(cylinder().export(file_type="ply"), "cylinder-dots", "dots",
                                          filename="c.ply")
    try:
        for name in ("..", "."):
            with pytest.raises(ApiError) as err:
                world.admin.delete_task(extra.id, name)
            assert err.value.status in (404, 422), (name, err.value)
            with pytest.raises(ApiError):
                world.robot.get_task(extra.id, name)
        with pytest.raises(ApiError) as err:
            world.robot.get_artifact(1, "../../keys")
        assert err.value.status in (404, 422)
        assert world.robot.get_object(extra.id).name == "cylinder-dots"
    finally:
        world.admin.delete_object(extra.id)


def test_numpy_values_are_sent_as_numbers(world: World) -> None:
    """What a robot's numpy code hands over (np.float32, np.int64, arrays) raised TypeError in json.dumps."""
    params = {"support_plane": np.array([0.0, 0.0, 1.0, 0.0]), "k_u": np.float32(0.8),
              "max_grasps": np.int64(5)}
    job = world.robot.request_grasps(world.cloud.astype(np.float32), "pour",
                                     object_id=np.int64(world.object.id), params=params,
                                     wait=np.float32(30.0))
    job = world.robot.wait(job.id, timeout=180)
    assert job.status == "succeeded" and 0 < len(job.result.grasps) <= 5
    assert job.result.params["k_u"] == pytest.approx(0.8)
    grasp = job.result.grasps[0]
    assert grasp.opening is not None and grasp.opening >= grasp.width  # API.md: a grasp adds its opening
    review = world.reviewer.create_review(job.id, np.int64(0), "approved")
    assert review.rank == 0


def test_wait_asks_again_until_its_timeout_when_the_api_is_away() -> None:
    """An API restarting answers nothing for a while: wait() gave up after its 3 retries (3.5 s), not at its
    timeout."""
    import time

    import httpx

    from server.embedded import free_port

    away = TigraspClient(f"http://127.0.0.1:{free_port()}", "k", backoff=0.05)
    start = time.monotonic()
    with pytest.raises(httpx.ConnectError):
        away.wait(1, timeout=5.0)
    assert 5.0 <= time.monotonic() - start < 10.0


def test_a_masked_cloud_is_refused_before_it_is_sent(world: World) -> None:
    """np.asarray drops a mask: the masked points (zeros here, as a depth camera's invalid pixels often are)
    went to the server as points at the origin. They are now refused by the client, saying what to send;
    a masked array with nothing masked goes as its data."""
    cloud = np.ma.masked_array(world.cloud.copy(), mask=np.zeros(world.cloud.shape, bool))
    cloud[:10] = np.ma.masked
    cloud.data[:10] = 0.0
    with pytest.raises(ValueError, match="10 masked points"):
        world.robot.request_grasps(cloud, "pour", object_id=world.object.id, params=PLAN)
    with pytest.raises(ValueError, match="masked points"):
        world.admin.upload_object(cloud, "masked", "bottle")
    whole = np.ma.masked_array(world.cloud, mask=False)
    job = world.robot.request_grasps(whole, "pour", object_id=world.object.id, params=PLAN, wait=30)
    assert world.robot.wait(job.id, timeout=180).status == "succeeded"
