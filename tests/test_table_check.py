"""scripts/table_check.py's faults, on a real view: the misestimated plane is the one the script describes,
the base cut takes only the points near the table, and a grasp below the real table is told from one above."""

from __future__ import annotations

import numpy as np
import pytest

from bench.dataset import by_name, load_dataset
from pipeline.grippers import GRIPPERS


@pytest.fixture(scope="module")
def table_check(load_script):
    return load_script("table_check")


@pytest.fixture(scope="module")
def view():
    return by_name(load_dataset())["ycb_021_bleach_cleanser"].views()[0]


def test_the_plane_is_moved_and_tilted_as_asked(table_check, view):
    np.testing.assert_allclose(table_check.misestimated_plane(view, -0.01, 0.0), [0, 0, 1, 0.01], atol=1e-12)
    plane = np.array(table_check.misestimated_plane(view, 0.0, 3.0))
    normal = plane[:3]
    assert np.degrees(np.arccos(normal[2])) == pytest.approx(3.0)
    centre = view.points.mean(axis=0)
    assert np.r_[centre[:2], 0.0] @ normal + plane[3] == pytest.approx(0.0, abs=1e-12)  # through the anchor
    sight = (centre - view.viewpoint)[:2]  # turned about the camera's horizontal axis: the normal leans
    lean = normal[:2]  # along the line of sight, seen from above
    assert abs(lean @ sight) / np.linalg.norm(lean) / np.linalg.norm(sight) == pytest.approx(1.0)


def test_the_base_cut_takes_the_points_near_the_table(table_check, view):
    kept = table_check.without_base(view.points, 0.01)
    assert kept[:, 2].min() > 0.01 and 0 < len(view.points) - len(kept) < 0.2 * len(view.points)
    assert np.array_equal(table_check.without_base(view.points, 0.0), view.points)


def test_a_grasp_below_the_real_table_is_found(table_check):
    gripper = GRIPPERS["pg70"]
    from_above = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # columns: approach down, ...
    for height, low in ((gripper.tip + 0.001, False), (gripper.tip - 0.001, True)):  # fingertips go lowest
        grasp = {"rotation": from_above.tolist(), "position": [0.0, 0.0, height], "opening": 0.05}
        assert table_check.reaches_table(grasp, "pg70") is low


def test_the_table_is_added_where_the_camera_sees_it(table_check, view):
    rng = np.random.default_rng(0)
    exact = table_check.with_table(view, 0.0, rng)
    np.testing.assert_array_equal(exact[: len(view.points)], view.points)
    table = exact[len(view.points):]
    assert len(table) > 10000 and np.abs(table[:, 2]).max() == 0.0
    assert np.linalg.norm(table[:, :2] - view.points.mean(axis=0)[:2], axis=1).max() < 0.2
    # a ray from the camera to a table point passes no point of the object: none lies within 2 mm of it
    rays = table[::50] - view.viewpoint
    to_points = view.points - view.viewpoint
    t = np.clip(to_points @ rays.T / np.einsum("ij,ij->i", rays, rays), 0.0, 1.0)  # (N, R)
    gaps = np.linalg.norm(to_points[:, None] - t[..., None] * rays[None], axis=2)
    assert gaps.min() > 0.002
    noisy = table_check.with_table(view, 0.0015, rng)[len(view.points):]
    assert 0.0008 < noisy[:, 2].std() < 0.0015  # the depth noise, seen along rays from above
