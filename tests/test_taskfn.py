"""Task functions: the SE-kernel regression of the dataset's definitions, and every validation error."""

from __future__ import annotations

import numpy as np
import pytest

from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.taskfn import TaskError, default_lengthscale, task_function


@pytest.fixture(scope="module")
def mug():
    return by_name(load_dataset(DEFAULT_DATASET))["ycb_025_mug"]


def test_reproduces_the_dataset_ground_truth(mug):
    vertices = np.asarray(mug.mesh.vertices)
    for name, task in mug.tasks.items():
        f = task_function(vertices, task.points, task.values, task.lengthscale)
        assert f.shape == (len(vertices),)
        assert np.abs(f - mug.function(name)).max() < 1e-5, name


def test_values_in_unit_interval_and_zero_far_away(mug):
    vertices = np.asarray(mug.mesh.vertices)
    top = vertices[np.argmax(vertices[:, 2])]
    f = task_function(vertices, top[None], [1.0], lengthscale=0.01)
    assert f.min() >= 0.0 and f.max() <= 1.0
    assert f[np.argmax(vertices[:, 2])] > 0.95
    assert f[np.linalg.norm(vertices - top, axis=1) > 0.06].max() < 1e-6


def test_default_lengthscale_follows_object_size(mug):
    ell = default_lengthscale(np.asarray(mug.mesh.vertices))
    assert 0.005 <= ell <= 0.05
    assert default_lengthscale(np.asarray(mug.mesh.vertices) * 0.5) < ell
    f = task_function(np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.vertices)[:1], [1.0])
    assert f.max() > 0.9


@pytest.mark.parametrize(("points", "values", "lengthscale", "code", "message"), [
    (np.zeros((0, 3)), [], None, "invalid_task_points", "non-empty"),
    (np.zeros((101, 3)), np.zeros(101), None, "too_many_task_points", "at most 100"),
    ([[0.0, 0.0, np.nan]], [1.0], None, "invalid_task_points", "point 0 is not finite"),
    ("surface2", [1.0, 1.2], None, "invalid_task_values", "value 1 is 1.2"),
    ("surface2", [1.0], None, "invalid_task_values", "one value per point"),
    ("surface2", [1.0, 0.0], -0.01, "invalid_lengthscale", "positive"),
    ("surface2", [1.0, 0.0], 0.0, "invalid_lengthscale", "positive"),
])
def test_validation_errors(mug, points, values, lengthscale, code, message):
    vertices = np.asarray(mug.mesh.vertices)
    if isinstance(points, str):
        points = vertices[:2]
    with pytest.raises(TaskError, match=message) as err:
        task_function(vertices, points, values, lengthscale)
    assert err.value.code == code


def test_point_off_the_surface_is_named(mug):
    vertices = np.asarray(mug.mesh.vertices)
    points = np.vstack([vertices[:3], vertices[np.argmax(vertices[:, 2])] + [0.0, 0.0, 0.05]])
    with pytest.raises(TaskError, match="point 3 .* cm from the surface") as err:
        task_function(vertices, points, [1, 0, 1, 0])
    assert err.value.code == "point_off_surface"
    assert err.value.details["index"] == 3


def test_a_jump_the_kernel_cannot_make_is_refused(mug):
    """The handle task with one click doubled 1 mm away and the opposite value (a slip): refused, naming both
    points; the same click given twice with the same value is harmless."""
    task = mug.tasks["handover"]
    vertices = np.asarray(mug.mesh.vertices)
    points, values = np.asarray(task.points), np.asarray(task.values)
    slip = np.vstack([points, points[5] + [0.001, 0.0, 0.0]])
    with pytest.raises(TaskError, match=r"points 5 and 64 are 1.0 mm apart but valued") as err:
        task_function(vertices, slip, np.r_[values, float(values[5] < 0.5)], task.lengthscale)
    assert err.value.code == "conflicting_task_points" and err.value.details["indices"] == [5, 64]
    twice = task_function(vertices, np.vstack([points, points[5]]), np.r_[values, values[5]],
                          task.lengthscale)
    assert np.abs(twice - mug.function("handover")).max() < 0.02


def test_the_function_does_not_depend_on_the_frame_origin(mug):
    """The kernel's distances are taken near the points: the same task on the mug moved 1 km away."""
    task = mug.tasks["pour"] if "pour" in mug.tasks else next(iter(mug.tasks.values()))
    vertices = np.asarray(mug.mesh.vertices)
    here = task_function(vertices, task.points, task.values, task.lengthscale)
    far = task_function(vertices + 1000.0, np.asarray(task.points) + 1000.0, task.values, task.lengthscale)
    assert np.abs(far - here).max() < 1e-6
