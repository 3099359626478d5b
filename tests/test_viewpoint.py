"""The camera position of a view sent without it, estimated from the cloud (pipeline.viewpoint)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.cases import view_params
from bench.dataset import by_name, function_mae, load_dataset
from pipeline.cloud import Cloud
from pipeline.cloud_clean import clean_cloud
from pipeline.mesh_formats import load_mesh
from pipeline.params import PlanParams
from pipeline.run import observe, resolve_viewpoint
from pipeline.transfer import prepare_reference, transfer
from pipeline.viewpoint import DISTANCE, cone, estimate_viewpoint, fibonacci_sphere

TABLE = np.array([0.0, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def dataset():
    return by_name(load_dataset())


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def test_direction_sets_are_unit_and_where_asked():
    sphere = fibonacci_sphere(200)
    assert np.allclose(np.linalg.norm(sphere, axis=1), 1.0)
    assert abs(sphere.mean(axis=0)).max() < 0.01  # even over the sphere
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    cap = cone(axis, 10.0, 30)
    assert np.allclose(np.linalg.norm(cap, axis=1), 1.0)
    assert (cap @ axis >= np.cos(np.radians(10.0)) - 1e-9).all()


@pytest.mark.parametrize(("name", "index"), [("ycb_025_mug", 0), ("ycb_065-i_cups", 1),
                                             ("ycb_006_mustard_bottle", 2), ("ycb_013_apple", 0)])
def test_the_estimate_looks_from_where_the_camera_did(dataset, name, index):
    view = dataset[name].views()[index]
    points = clean_cloud(Cloud(view.points), 600, None, TABLE).points
    camera = estimate_viewpoint(points, TABLE)
    centre = points.mean(axis=0)
    assert angle_deg(camera - centre, view.viewpoint - centre) < 25.0
    # the estimate is DISTANCE from the centre of its thinned copy of the cloud
    assert camera[2] > centre[2] and np.linalg.norm(camera - centre) > DISTANCE - 0.01


def test_only_a_single_view_on_a_table_without_a_camera_is_estimated(dataset):
    view = dataset["ycb_013_apple"].views()[0]
    cloud = Cloud(view.points)
    given = view_params(view)
    assert resolve_viewpoint(cloud, given) == (given, None)
    for params in (dataclasses.replace(given, viewpoint=None, estimate_viewpoint=False),
                   PlanParams()):  # asked not to; no table to tell which side the camera was on
        assert resolve_viewpoint(cloud, params) == (params, None)
    resolved, camera = resolve_viewpoint(cloud, dataclasses.replace(given, viewpoint=None))
    assert camera is not None and resolved.viewpoint == tuple(camera.tolist())


def test_a_cup_sent_without_its_camera_gets_its_size_from_the_estimate(dataset):
    """Without a camera the rim's height is not known to be the top: the GP swells over the rim, the
    reference (the smaller e cup) is posed too tall and its rim task lands on the body. With the estimated
    camera the transfer is as good as with the true one."""
    obj = dataset["ycb_065-i_cups"]
    reference = dataset[obj.reference]
    model = prepare_reference(*load_mesh(reference.mesh_path), up=reference.rest_up)
    view = obj.views()[0]
    values = reference.function("stack")

    def stack_mae(params: PlanParams) -> float:
        params, _ = resolve_viewpoint(Cloud(view.points), params)
        cloud, recon, free = observe(Cloud(view.points), params)
        moved = transfer(model, values, recon, cloud.points, params.plane, viewpoint=params.camera, free=free)
        return function_mae(view.to_object(view.points), view.to_object(recon.vertices), moved.values,
                            np.asarray(obj.mesh.vertices), obj.function("stack"))[0]

    withheld = dataclasses.replace(view_params(view), viewpoint=None)
    without = stack_mae(dataclasses.replace(withheld, estimate_viewpoint=False))
    estimated = stack_mae(withheld)
    given = stack_mae(view_params(view))
    assert without > 0.12
    assert estimated < 0.05 and estimated < given + 0.02


def test_withheld_views_keep_their_table_and_lose_their_cameras(dataset):
    from bench.arguments import withheld
    from bench.dataset import paired_views

    views = dataset["ycb_025_mug"].views()
    assert withheld(views, False) is views
    for view in withheld(views + paired_views(views), True):
        params = view_params(view)
        assert view.viewpoint is None and params.viewpoint is None and params.views is None
        assert params.support_plane == (0.0, 0.0, 1.0, 0.0)
        assert view.T_world_camera is not None  # still a rendered view, not a cut


def test_the_estimate_turns_with_the_robots_frame(dataset):
    """The same scene in a frame turned 137 deg about the table's normal and raised 0.75 m: the estimate is
    the same camera, moved with it."""
    from scipy.spatial.transform import Rotation

    view = dataset["ycb_025_mug"].views()[1]
    R, t = Rotation.from_euler("z", 137, degrees=True).as_matrix(), np.array([0.3, -0.2, 0.75])
    points = clean_cloud(Cloud(view.points), 600, None, TABLE).points
    moved_points = points @ R.T + t
    moved_table = np.array([0.0, 0.0, 1.0, -0.75])
    camera = estimate_viewpoint(points, TABLE)
    assert np.allclose(estimate_viewpoint(moved_points, moved_table), R @ camera + t, atol=1e-6)
