"""The Python client against a real server: typed results, error codes, and retries that honour 429."""

from __future__ import annotations

import numpy as np
import pytest
from tigrasp_live import PLAN, World, live_server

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
