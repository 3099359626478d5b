"""scripts/sensor_check.py's faults, on a real view: they move the points the way the script says, along the
camera's rays, and only the points they name."""

from __future__ import annotations

import numpy as np
import pytest

from bench.dataset import by_name, load_dataset


@pytest.fixture(scope="module")
def sensor_check(load_script):
    return load_script("sensor_check")


@pytest.fixture(scope="module")
def view():
    return by_name(load_dataset())["ycb_021_bleach_cleanser"].views()[0]


def _along_rays(view, spoilt) -> tuple[np.ndarray, np.ndarray]:
    """How far each point moved along its ray (N,) and across it (N,), metres."""
    ray = view.points - view.viewpoint
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    moved = spoilt.points - view.points
    along = np.einsum("ij,ij->i", moved, ray)
    return along, np.linalg.norm(moved - along[:, None] * ray, axis=1)


def test_the_silhouette_is_the_views_outline(sensor_check, view):
    edge = sensor_check.silhouette(view)
    assert 0.01 < edge.mean() < 0.2
    to_camera = np.linalg.inv(view.T_world_camera)
    local = view.points @ to_camera[:3, :3].T + to_camera[:3, 3]
    column = local[:, 0] / local[:, 2]
    assert edge[np.argmin(column)] and edge[np.argmax(column)]  # the leftmost and rightmost points


def test_each_fault_moves_its_points_back_along_their_rays(sensor_check, view):
    rng = np.random.default_rng(0)
    along, across = _along_rays(view, sensor_check.spoiled(view, 0.0, 0.1, 0.0, rng))
    spikes = along > 1e-9
    assert 0.08 < spikes.mean() < 0.12 and across.max() < 1e-9
    assert along[spikes].min() >= 0.005 and along[spikes].max() <= 0.05
    along, _ = _along_rays(view, sensor_check.spoiled(view, 0.0, 0.0, 1.0, rng))
    np.testing.assert_array_equal(along > 1e-9, sensor_check.silhouette(view))
    along, across = _along_rays(view, sensor_check.spoiled(view, 0.002, 0.0, 0.0, rng))
    assert along.std() == pytest.approx(0.002, rel=0.05) and across.max() < 1e-9
