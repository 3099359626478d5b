"""Whether a plan hangs on a turn the view left open, on a mug-like body with its handle behind it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.ambiguity import (
    DISTINCT_DISTANCE,
    MIN_SPREAD,
    MIN_SUPPORT,
    distinctiveness,
    pose_doubt,
    turn_support,
)
from pipeline.nextview import ARC_STEP

UP = np.array([0.0, 0.0, 1.0])
CAMERA = np.array([0.5, 0.0, 0.3])  # on the +x side; the handle is at azimuth 180, behind the body


def _azimuth(v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(v[..., 1], v[..., 0]))


@pytest.fixture(scope="module")
def mug() -> np.ndarray:
    """The posed reference's vertices (S, 3): a 4 cm radius, 12 cm tall body on z = 0 (edges <= 5 mm) and a
    handle block 5 to 7 cm from its axis at azimuth 180."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.12, sections=64)
    body = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(body.vertices, body.faces, 0.005))
    body.apply_translation([0.0, 0.0, 0.06])
    x, y, z = np.meshgrid(np.linspace(-0.07, -0.05, 5), np.linspace(-0.006, 0.006, 4),
                          np.linspace(0.03, 0.09, 13))
    return np.vstack([np.asarray(body.vertices), np.c_[x.ravel(), y.ravel(), z.ravel()]])


@pytest.fixture(scope="module")
def seen_front(mug) -> np.ndarray:
    """What the camera sees: the body's +x half."""
    return mug[mug[:, 0] > 0.0]


def _front_contacts() -> np.ndarray:
    """A grasp across the front of the body: contacts at azimuth +-30 degrees, 6 cm up."""
    return np.array([[0.04 * np.cos(a), 0.04 * np.sin(a), 0.06] for a in np.radians([30.0, -30.0])])


def test_a_grasp_on_a_part_that_turns_with_the_handle_is_doubted(mug, seen_front):
    """The task's part is the body opposite the handle (azimuth within 60 degrees of 0). Over +-120 degrees
    of open turns a grasp across the front stays on it for the turns within 30 degrees only: the pose is
    ambiguous, and the suggested camera looks at the handle's side, behind the body."""
    front = (np.abs(_azimuth(mug)) < 60) & (np.hypot(mug[:, 0], mug[:, 1]) < 0.045)
    doubt = pose_doubt(_front_contacts(), mug, front.astype(float), 120.0, seen_front, CAMERA, UP)
    expected = np.mean(np.abs(np.arange(-120, 121, ARC_STEP)) < 30 + 1e-9)
    assert doubt.support == pytest.approx(expected, abs=2 / 25) and doubt.support < MIN_SUPPORT
    assert doubt.ambiguous and doubt.spread_deg == 120.0
    assert abs(_azimuth(np.array(doubt.suggested_viewpoint))) > 90  # the camera moves round to the back


def test_a_part_all_round_the_body_is_not_doubted(mug, seen_front):
    """A band all round the body (a rim, a lower body) is under the contacts at every turn."""
    band = (mug[:, 2] > 0.03) & (mug[:, 2] < 0.09) & (np.hypot(mug[:, 0], mug[:, 1]) < 0.045)
    doubt = pose_doubt(_front_contacts(), mug, band.astype(float), 120.0, seen_front, CAMERA, UP)
    assert doubt.support == 1.0 and not doubt.ambiguous and doubt.suggested_viewpoint is None


def test_a_narrow_arc_or_no_grasp_asks_nothing(mug, seen_front):
    front = (np.abs(_azimuth(mug)) < 60).astype(float)
    narrow = pose_doubt(_front_contacts(), mug, front, MIN_SPREAD - ARC_STEP, seen_front, CAMERA, UP)
    assert narrow.support is None and not narrow.ambiguous and narrow.suggested_viewpoint is None
    assert pose_doubt(None, mug, front, 120.0, seen_front, CAMERA, UP).support is None
    assert pose_doubt(_front_contacts(), None, front, 120.0, seen_front, CAMERA, UP).support is None


def test_the_handle_is_what_a_turn_moves_off_the_body(mug):
    """A turn moves the handle off the surface, its outer side by centimetres, and the body along itself
    (within its 5 mm edges)."""
    moved = distinctiveness(mug, np.zeros(3), UP)
    handle = np.hypot(mug[:, 0], mug[:, 1]) > 0.045
    assert moved[~handle].max() < DISTINCT_DISTANCE < moved[handle].min()
    assert moved[handle].max() > 0.02


def test_turn_support_counts_the_turns_that_keep_the_contacts_on_the_part(mug):
    front = np.abs(_azimuth(mug)) < 60
    steps = np.arange(-60, 61, ARC_STEP)
    assert turn_support(_front_contacts(), mug, front, np.zeros(3), UP, 60.0) == pytest.approx(
        np.mean(np.abs(steps) < 30 + 1e-9), abs=2 / len(steps))
