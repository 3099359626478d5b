"""Task functions: the SE-kernel regression of the dataset's definitions, and every validation error."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.cloud import point_spacing
from pipeline.taskfn import (
    TaskError,
    default_lengthscale,
    solve_task,
    surface_distance,
    task_function,
)

# A 10 cm tetrahedron: 4 vertices, its slanted face x + y + z = 0.1 about 8 cm from any vertex at its middle.
TETRAHEDRON = (np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]),
               np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
ON_SLANT = np.array([0.03, 0.03, 0.04])  # on the slanted face, 5.8 cm from the nearest vertex
SLANT_NORMAL = np.ones(3) / np.sqrt(3.0)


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


def test_a_point_on_a_big_face_is_on_the_surface():
    """Measured to the triangles, not to the nearest vertex (5.8 cm away); the default length-scale is then
    the vertex spacing (8 % of the diagonal, 1.1 cm, would reach no vertex): the face's vertices get it."""
    vertices, faces = TETRAHEDRON
    g, ell = solve_task(vertices, [ON_SLANT], [1.0], None, faces)
    assert ell == pytest.approx(0.1) == default_lengthscale(vertices)
    assert np.isfinite(g).all() and (g[1:] > 0.6).all()  # the slanted face's three vertices
    assert np.array_equal(task_function(vertices, [ON_SLANT], [1.0], faces=faces), g)
    centre, _ = solve_task(vertices, [np.full(3, 0.1 / 3)], [1.0], None, faces)  # the face's middle
    assert (centre[1:] > 0.7).all()


def test_a_point_off_a_big_face_is_named_with_its_distance_to_the_face():
    vertices, faces = TETRAHEDRON
    off = ON_SLANT + 0.03 * SLANT_NORMAL
    named = r"point 1 \[0.0473, 0.0473, 0.0573\] is 3.0 cm from the surface;"
    with pytest.raises(TaskError, match=named) as err:
        task_function(vertices, [vertices[1], off], [0.0, 1.0], faces=faces)
    assert err.value.code == "point_off_surface" and err.value.details["index"] == 1
    assert err.value.details["distance"] == pytest.approx(0.03)
    task_function(vertices, [vertices[1], ON_SLANT + 0.019 * SLANT_NORMAL], [0.0, 1.0], faces=faces)


def test_surface_distance_is_the_distance_to_the_closest_triangle(mug):
    """The KD-tree prefilter loses nothing: against every triangle, for points near and far from the mug."""
    import trimesh

    vertices, faces = np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces)
    rng = np.random.default_rng(3)
    points = vertices[rng.choice(len(vertices), 12)] + rng.normal(0.0, 0.02, (12, 3))
    triangles = vertices[faces]
    brute = np.array([np.linalg.norm(trimesh.triangles.closest_point(triangles, np.tile(p, (len(faces), 1)))
                                     - p, axis=1).min() for p in points])
    np.testing.assert_allclose(surface_distance(vertices, faces, points), brute, rtol=1e-9, atol=1e-12)
    within = surface_distance(vertices, faces, points, 0.01)
    np.testing.assert_array_equal(np.isinf(within), brute > 0.01)
    np.testing.assert_allclose(within[brute <= 0.01], brute[brute <= 0.01], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("lengthscale", [1e-300, 1e-200, 1e-30, 1e-6])
def test_a_lengthscale_below_the_vertex_spacing_is_refused(mug, lengthscale):
    """Before: 1e-300 stored NaN, 1e-6 an all-but-zero function. The advised length-scale works."""
    vertices, faces = np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces)
    task = mug.tasks["handover"]
    spacing = point_spacing(vertices)
    assert 0.001 < spacing < 0.002  # about the mesh's 2.4 mm edges
    given = re.escape(f"{lengthscale:g}")
    message = (rf"lengthscale {given} m is smaller than the mesh's vertex spacing \({spacing * 1000:.3g} "
               r"mm.* zero between the painted points; use at least 0.0015 m \(this object's default is "
               r"0.01362 m\)")
    with pytest.raises(TaskError, match=message) as err:
        task_function(vertices, task.points, task.values, lengthscale, faces)
    assert err.value.code == "invalid_lengthscale"
    assert err.value.details["min"] == spacing
    assert err.value.details["default"] == default_lengthscale(vertices)
    g = task_function(vertices, task.points, task.values, 0.0015, faces)
    assert np.isfinite(g).all() and g.max() > 0.5


@pytest.mark.parametrize("lengthscale", [0.0, -0.01])
def test_a_lengthscale_not_positive_is_refused_with_the_bounds(mug, lengthscale):
    """API.md: the message gives the bound, details.min and details.default (before: only the value)."""
    vertices = np.asarray(mug.mesh.vertices)
    with pytest.raises(TaskError, match=r"positive number of metres.*at least the mesh's vertex spacing "
                       r"0.00\d+ m \(this object's default is 0.01362 m\)") as err:
        task_function(vertices, vertices[:1], [1.0], lengthscale)
    assert err.value.details == {"lengthscale": lengthscale, "min": point_spacing(vertices),
                                 "default": default_lengthscale(vertices)}


@pytest.mark.parametrize("lengthscale", [1e3, 1e6, 1e300])
def test_a_lengthscale_beyond_a_hundred_diagonals_is_refused(mug, lengthscale):
    """Before: 1e6 gave one constant everywhere, 1e300 an OverflowError."""
    vertices = np.asarray(mug.mesh.vertices)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    given = re.escape(f"{lengthscale:g}")
    message = (rf"lengthscale {given} m is more than 100 times the object's size \(bounding-box diagonal "
               r"0.1702 m\).*use at most 17.02 m")
    with pytest.raises(TaskError, match=message) as err:
        task_function(vertices, vertices[:1], [1.0], lengthscale)
    assert err.value.code == "invalid_lengthscale" and err.value.details["max"] == 100 * diagonal
    assert np.isfinite(task_function(vertices, vertices[:1], [1.0], 17.02)).all()


def test_compute_never_returns_non_finite_values(mug):
    """The API's compute over the whole range of length-scales: values in [0, 1] or a 422, never NaN; a mesh
    so small that the kernel underflows at a length-scale it allows meets the last guard."""
    from server.errors import ApiError
    from server.services.tasks import compute

    vertices, faces = np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces)
    task = mug.tasks["handover"]
    points, values = np.asarray(task.points), np.asarray(task.values)
    spacing = point_spacing(vertices)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    refused = 0
    for ell in [1e-300, 1e-200, 1e-6, spacing * 0.999, spacing, None, 0.02, 100 * diagonal, 1e6, 1e300]:
        try:
            g, used, fraction = compute(vertices, faces, points[:1], values[:1], ell)
        except ApiError as err:
            assert err.status == 422 and err.code == "invalid_lengthscale", err.message
            refused += 1
            continue
        assert g.shape == (len(vertices),) and np.isfinite(g).all() and 0.0 <= g.min() <= g.max() <= 1.0
        assert np.isfinite(used) and 0.0 <= fraction <= 1.0
    assert refused == 6
    tiny = TETRAHEDRON[0] * 1e-170
    with pytest.raises(ApiError) as err:
        compute(tiny, TETRAHEDRON[1], tiny[:1], np.ones(1), 1e-170)
    assert err.value.status == 422 and err.value.code == "task_function_not_finite"
