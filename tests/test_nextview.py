"""The next-view suggestion on a cylinder: it sees the hidden part, keeps the camera's distance and height,
raises a camera too low to see a top, and suggests nothing the present view already covers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.nextview import (
    ARC_STEP,
    ELEVATION_RANGE,
    FULL_TURN,
    OBLIQUE,
    arc_middle_turn,
    suggest_viewpoint,
    turn_arc,
    turned,
)

UP = np.array([0.0, 0.0, 1.0])


def _cylinder_mesh() -> trimesh.Trimesh:
    """A 4 cm radius, 12 cm tall cylinder standing on z = 0, with edges of at most 5 mm."""
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.12, sections=64)
    mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.005))
    mesh.apply_translation([0.0, 0.0, 0.06])
    return mesh


@pytest.fixture(scope="module")
def cylinder():
    """The vertices of the cylinder."""
    return np.asarray(_cylinder_mesh().vertices)


@pytest.fixture(scope="module")
def cylinder_seen_from_x():
    """A dense cloud of the cylinder's surface that a camera on the +x side sees: its half and its lid."""
    points = np.asarray(trimesh.sample.sample_surface(_cylinder_mesh(), 20000, seed=0)[0])
    return points[(points[:, 0] > 0.0) | (points[:, 2] > 0.119)]


def _azimuth(v: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(v[1], v[0])))


def test_the_suggestion_faces_the_hidden_part(cylinder):
    vertices = cylinder
    camera = np.array([0.5, 0.0, 0.3])  # sees the +x side
    seen = vertices[:, 0] > 0.01
    azimuth = np.degrees(np.arctan2(vertices[:, 1], vertices[:, 0]))
    part = (np.abs(azimuth - 150) < 25) & (vertices[:, 2] > 0.03) & (vertices[:, 2] < 0.09)
    view = suggest_viewpoint(vertices, np.ones(len(vertices)), part, seen, camera, UP)
    target = vertices[part].mean(0)
    assert abs(_azimuth(view - target) - (150 - OBLIQUE)) < 10  # at an angle, turned towards the camera
    assert np.linalg.norm(view - target) == pytest.approx(np.linalg.norm(camera - target))
    elevation = np.degrees(np.arcsin((view - target)[2] / np.linalg.norm(view - target)))
    assert elevation == pytest.approx(np.degrees(np.arcsin((camera - target)[2] /
                                                           np.linalg.norm(camera - target))), abs=0.5)


def test_a_top_seen_from_too_low_is_looked_at_from_above(cylinder):
    vertices = cylinder
    camera = np.array([0.5, 0.0, 0.06])  # level with the middle: the lid is edge-on
    part = vertices[:, 2] > 0.119
    seen = np.zeros(len(vertices), bool)
    view = suggest_viewpoint(vertices, np.ones(len(vertices)), part, seen, camera, UP)
    target = vertices[part].mean(0)
    assert abs(_azimuth(view - target)) < 1  # the camera's own side
    elevation = np.degrees(np.arcsin((view - target)[2] / np.linalg.norm(view - target)))
    assert elevation == pytest.approx(ELEVATION_RANGE[1])


def test_no_suggestion_when_the_view_would_not_change(cylinder):
    vertices = cylinder
    camera = np.array([0.5, 0.0, 0.3])
    part = vertices[:, 0] > 0.035  # facing the camera already, only marked unseen
    none_seen = np.zeros(len(vertices), bool)
    g = np.ones(len(vertices))
    assert suggest_viewpoint(vertices, g, part, none_seen, camera, UP) is None
    assert suggest_viewpoint(vertices, g, part, np.ones(len(vertices), bool), camera, UP) is None
    assert suggest_viewpoint(vertices, np.zeros(len(vertices)), part, none_seen, camera, UP) is None


def _explain(cylinder, part: np.ndarray, seen: np.ndarray):
    """explain() for a plan with no antipodal pair on the cylinder, the task's part ``part`` on the posed
    reference (here the cylinder itself) and the reconstruction the seen half of it."""
    from pipeline.locomo import GraspSet
    from pipeline.nograsp import Surface, explain
    from pipeline.params import PlanParams

    vertices = cylinder
    values = part.astype(float)
    grasps = GraspSet.empty("no antipodal pair", "no_antipodal_pairs", {})
    params = PlanParams(support_plane=(0, 0, 1, 0), viewpoint=(0.5, 0.0, 0.3))
    recon = Surface(vertices, values, seen)
    return explain(grasps, params, recon, values, part & seen, Surface(vertices, values, seen))


def test_a_part_behind_the_object_is_hidden_one_round_it_is_not(cylinder):
    """A part on the far side is all unseen: the answer says it is hidden and where to look from. A band
    round the object is half seen from any side: looking again would show another half, not the part."""
    seen = cylinder[:, 0] > 0.0  # the camera's half
    azimuth = np.degrees(np.arctan2(cylinder[:, 1], cylinder[:, 0]))
    behind = (np.abs(np.abs(azimuth) - 180) < 40) & (cylinder[:, 2] > 0.03) & (cylinder[:, 2] < 0.09)
    answer = _explain(cylinder, behind, seen)
    assert answer.part_hidden and answer.part_unseen_fraction == pytest.approx(1.0)
    assert answer.suggested_viewpoint is not None and "hidden from the camera" in answer.reason
    band = (cylinder[:, 2] > 0.03) & (cylinder[:, 2] < 0.09)
    answer = _explain(cylinder, band, seen)
    assert not answer.part_hidden and answer.suggested_viewpoint is None
    assert 0.3 < answer.part_unseen_fraction < 0.7 and answer.reason == "no antipodal pair"


def test_a_hidden_part_is_put_in_the_middle_of_where_it_could_hide(cylinder):
    """A handle-like part that the alignment left at azimuth 140, where the view (camera at azimuth 0) hides
    everything from 110 to 250 degrees: it is turned to 180, the middle of that arc. A part in sight, or one
    hidden at every turn, stays where it is."""
    part = cylinder[np.abs(np.degrees(np.arctan2(cylinder[:, 1], cylinder[:, 0])) - 140) < 15]
    centre = np.array([0.0, 0.0, 0.06])

    def hidden_between(lo: float, hi: float):
        def out_of_sight(points: np.ndarray) -> bool:
            return lo < _azimuth(points.mean(0)) % 360 < hi
        return out_of_sight

    assert arc_middle_turn(part, centre, UP, hidden_between(110, 250)) == pytest.approx(40, abs=ARC_STEP)
    assert arc_middle_turn(part, centre, UP, hidden_between(150, 250)) == 0.0  # in sight where it is
    assert arc_middle_turn(part, centre, UP, lambda points: True) == 0.0
    lowest, highest = turn_arc(part, centre, UP, hidden_between(110, 250))  # 30 back, 110 on, in steps
    assert lowest == pytest.approx(-30, abs=ARC_STEP) and highest == pytest.approx(110, abs=ARC_STEP)
    assert turn_arc(part, centre, UP, lambda points: True) == FULL_TURN
    assert turn_arc(part, centre, UP, hidden_between(150, 250)) is None
    moved = centre + turned(part - centre, UP, 40.0)
    assert _azimuth(moved.mean(0)) % 360 == pytest.approx(180, abs=1) and np.allclose(moved[:, 2], part[:, 2])


def test_a_hidden_handle_is_turned_about_the_body_axis(cylinder, cylinder_seen_from_x):
    """A handle that the alignment left behind the body, off the middle of the arc the view hides, is turned
    about the body's axis, not the bounding box's middle (which the handle pulls aside): it keeps its
    distance from the body and its height, and ends up straight behind the body."""
    from pipeline.nograsp import posed_part

    camera = np.array([0.5, 0.0, 0.3])
    radius, azimuth, height = np.meshgrid(np.linspace(0.045, 0.07, 6), np.radians(np.linspace(155, 165, 5)),
                                          np.linspace(0.04, 0.08, 9))
    handle = np.c_[(radius * np.cos(azimuth)).ravel(), (radius * np.sin(azimuth)).ravel(), height.ravel()]
    posed = np.vstack([cylinder, handle])
    values = np.r_[np.zeros(len(cylinder)), np.ones(len(handle))]
    surface = posed_part(posed, values, cylinder_seen_from_x, camera, UP)
    moved = surface.vertices[len(cylinder):]
    assert _azimuth(moved.mean(0)) % 360 == pytest.approx(180, abs=2 * ARC_STEP)
    assert _azimuth(moved.mean(0)) % 360 != pytest.approx(160, abs=ARC_STEP)  # it was turned
    assert np.allclose(np.hypot(moved[:, 0], moved[:, 1]), np.hypot(handle[:, 0], handle[:, 1]), atol=1e-3)
    assert np.allclose(moved[:, 2], handle[:, 2])
    assert np.allclose(surface.vertices[:len(cylinder), 2], cylinder[:, 2])
