"""The table left in a cloud sent without support_plane (pipeline.table): found in a robot's frame on real
dataset views with their table rendered back in (bench.tabletop), never found in a view of the object alone,
and the grasps then planned on it land in the task's part."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.dataset import by_name, load_dataset, part_success
from bench.tabletop import with_table
from pipeline.cloud import Cloud, CloudError
from pipeline.collision import below_plane
from pipeline.grippers import GRIPPERS
from pipeline.params import PlanError, PlanParams
from pipeline.run import Reference, check_gravity, plan_grasps, resolve_support_plane
from pipeline.table import find_table
from pipeline.taskfn import task_function

TURN = Rotation.from_euler("xyz", [25, -40, 137], degrees=True).as_matrix()
SHIFT = np.array([0.3, -0.2, 0.75])


@pytest.fixture(scope="module")
def dataset():
    return by_name(load_dataset())


def test_no_view_of_an_object_alone_is_taken_for_a_table(dataset):
    """Flat faces (the wood block's, the sponge's), rims (cups, mugs) and bands across fruit hold as many
    points as a table would, in any frame, with or without the camera."""
    for obj in dataset.values():
        for view in obj.views():
            turned = view.points @ TURN.T + SHIFT
            assert find_table(view.points) is None, (obj.name, view.index)
            assert find_table(turned) is None, (obj.name, view.index)
            assert find_table(turned, TURN @ view.viewpoint + SHIFT) is None, (obj.name, view.index)


@pytest.mark.parametrize("name, index", [("ycb_021_bleach_cleanser", 0), ("ycb_065-g_cups", 1),
                                         ("ycb_013_apple", 2), ("ycb_019_pitcher_base", 0),
                                         ("ycb_036_wood_block", 1)])
def test_the_table_left_in_a_view_is_found_in_a_robots_frame(dataset, name, index):
    obj = dataset[name]
    view = obj.views()[index]
    scene = with_table(view, 0.002, np.random.default_rng(0)) @ TURN.T + SHIFT  # noisier than the dataset
    up = TURN @ [0.0, 0.0, 1.0]
    for camera in (None, TURN @ view.viewpoint + SHIFT):
        plane = find_table(scene, camera)
        assert plane is not None
        assert np.degrees(np.arccos(plane[:3] @ up)) < 0.5
        assert abs(plane[3] + up @ SHIFT) < 1e-3  # metres: the table through the shifted origin


@pytest.fixture(scope="module")
def mustard(dataset) -> Reference:
    """The mustard bottle as the reference."""
    obj = dataset["ycb_006_mustard_bottle"]
    return Reference(np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces), tuple(obj.up))


def mustard_task(dataset, reference: Reference, name: str) -> np.ndarray:
    """The mustard bottle's task ``name`` on its stored vertices."""
    t = dataset["ycb_006_mustard_bottle"].tasks[name]
    return task_function(reference.vertices, t.points, t.values, t.lengthscale)


@pytest.fixture(scope="module")
def mustard_pour(dataset, mustard) -> tuple[Reference, np.ndarray]:
    """The mustard bottle as the reference, and its pour function on the stored vertices."""
    return mustard, mustard_task(dataset, mustard, "pour")


def test_a_view_with_its_table_and_no_plane_is_grasped_in_the_part(dataset, mustard_pour):
    """The bleach bottle with its table, no support plane and no camera: without the table found, every one
    of the five best grasps missed the pour band (the table's points were taken for the object)."""
    reference, pour = mustard_pour
    bleach = dataset["ycb_021_bleach_cleanser"]
    view = bleach.views()[0]
    scene = Cloud(with_table(view, 0.0005, np.random.default_rng(0)))
    result = plan_grasps(reference, pour, scene, PlanParams(max_grasps=5))
    np.testing.assert_allclose(result.stats["estimated_support_plane"], [0, 0, 1, 0], atol=1e-3)
    assert result.stats["estimated_viewpoint"] is not None and len(result.grasps) == 5
    contacts = view.to_object(np.array([g["contacts"] for g in result.grasps]))
    assert part_success(contacts, np.asarray(bleach.mesh.vertices), bleach.region("pour")).all()
    assert result.params["support_plane"] is None  # what the request sent
    np.testing.assert_allclose(result.stats["up"], [0, 0, 1], atol=1e-3)


def test_a_camera_frame_cloud_without_a_plane_is_refused_unless_its_table_says_which_way_is_up(
        dataset, mustard_pour):
    """The object alone in its camera's optical frame (z forward), sent without support_plane: +z, taken for
    up, is the line of sight, and the camera lies half a metre under the object. Before, it was planned
    standing on its side, and none of the bleach bottle's three views had its best grasp in the pour band;
    now it is refused with what to send. The same cloud with its table, or in a frame with z up, is
    planned."""
    reference, pour = mustard_pour
    for view in dataset["ycb_021_bleach_cleanser"].views():
        to_camera = np.linalg.inv(view.T_world_camera)
        alone = view.points[view.points[:, 2] > 0.003]
        optical = Cloud(alone @ to_camera[:3, :3].T + to_camera[:3, 3])
        with pytest.raises(CloudError) as err:
            plan_grasps(reference, pour, optical, PlanParams(viewpoint=(0.0, 0.0, 0.0)))
        assert err.value.code == "implausible_up" and "support_plane" in str(err.value)
        assert err.value.details["camera_below_m"] > 0.3
        scene = with_table(view, 0.0005, np.random.default_rng(0)) @ to_camera[:3, :3].T + to_camera[:3, 3]
        check_gravity(Cloud(scene), PlanParams(viewpoint=(0.0, 0.0, 0.0)))
        check_gravity(Cloud(alone), PlanParams(viewpoint=tuple(view.viewpoint)))
        with pytest.raises(CloudError):
            check_gravity(Cloud(scene), PlanParams(viewpoint=(0.0, 0.0, 0.0), estimate_support_plane=False))


def test_the_estimate_can_be_turned_off_and_a_given_plane_is_kept(dataset):
    view = dataset["ycb_021_bleach_cleanser"].views()[0]
    scene = Cloud(with_table(view, 0.0005, np.random.default_rng(0)))
    off = PlanParams(estimate_support_plane=False)
    assert resolve_support_plane(scene, off) == (off, None)
    given = PlanParams(support_plane=(0.0, 0.0, 1.0, 0.001))
    assert resolve_support_plane(scene, given) == (given, None)
    with pytest.raises(PlanError) as err:
        PlanParams(estimate_support_plane="yes")
    assert err.value.code == "invalid_estimate_support_plane"


def reach_below(grasps: list[dict], plane: np.ndarray, gripper: str = "pg70") -> np.ndarray:
    """(G,) whether each grasp's palm or open fingers come below the plane."""
    if not grasps:
        return np.zeros(0, bool)
    boxes = GRIPPERS[gripper].boxes(np.array([g["opening"] for g in grasps]))
    return below_plane(np.array([g["rotation"] for g in grasps]), np.array([g["position"] for g in grasps]),
                       boxes, plane, 0.0)


def test_a_segmented_view_without_a_plane_is_grasped_from_above_where_it_rests(dataset, mustard):
    """The bleach bottle's views without their table (segmented) and sent without support_plane, task
    handover (the lower body): nothing in the cloud says where the table is, so before, the hand came from
    below the bottle, through the table, in the best grasp of views 0 and 2. The object rests at its lowest
    point, and the hand stays above it."""
    handover = mustard_task(dataset, mustard, "handover")
    table = np.array([0.0, 0.0, 1.0, 0.0])
    below_without = 0
    for view in dataset["ycb_021_bleach_cleanser"].views():
        cloud = Cloud(view.points)
        params = PlanParams(viewpoint=tuple(view.viewpoint))
        result = plan_grasps(mustard, handover, cloud, params)
        assert result.grasps and not reach_below(result.grasps, table).any()
        implied = np.array(result.stats["implied_support_plane"])
        np.testing.assert_allclose(implied[:3], [0, 0, 1], atol=1e-9)
        assert -0.01 < implied[3] <= 0.0  # the cleaned cloud's lowest point, at most 1 cm above the table
        assert result.params["imply_support_plane"] and result.stats["estimated_support_plane"] is None
        free = plan_grasps(mustard, handover, cloud, replace(params, imply_support_plane=False))
        assert free.stats["implied_support_plane"] is None
        below_without += bool(reach_below(free.grasps[:1], table).any())
    assert below_without >= 2
    assert plan_grasps(mustard, handover, Cloud(view.points),
                       PlanParams(support_plane=(0.0, 0.0, 1.0, 0.0))).stats["implied_support_plane"] is None
    with pytest.raises(PlanError) as err:
        PlanParams(imply_support_plane=1)
    assert err.value.code == "invalid_imply_support_plane"


def test_an_answer_held_back_by_the_implied_plane_says_so(dataset):
    """pybullet_mug's lower body (store) is wider than the PG-70's stroke except from below: with no plane
    sent or found, the only poses reach under the mug, into the plane through its lowest point, and the
    answer says what that plane is and how to send the real one."""
    mug = dataset["ycb_025_mug"]
    reference = Reference(np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces), tuple(mug.up))
    t = mug.tasks["store"]
    store = task_function(reference.vertices, t.points, t.values, t.lengthscale)
    view = dataset["pybullet_mug"].views()[1]
    result = plan_grasps(reference, store, Cloud(view.points), PlanParams(viewpoint=tuple(view.viewpoint)))
    assert not result.grasps and result.stats["planner"]["n_table_collisions"] > 0
    assert result.stats["implied_support_plane"] is not None
    assert "send support_plane, or imply_support_plane false" in result.stats["reason"]
