"""LoCoMo planner and gripper models on synthetic shapes standing on a table (z = 0)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.grippers import GRIPPERS
from pipeline.locomo import (
    GraspSet,
    LocomoParams,
    antipodal_pairs,
    contact_likelihood,
    distinct_pairs,
    grasp_rotations,
    plan,
    zero_moment_shift,
)

TABLE = np.array([0.0, 0.0, 1.0, 0.0])
FRICTION = 45.0


def surface_of(mesh: trimesh.Trimesh, n: int = 5000) -> tuple[np.ndarray, np.ndarray]:
    points, face = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(points), mesh.face_normals[face]


def standing_box() -> trimesh.Trimesh:
    box = trimesh.creation.box((0.05, 0.04, 0.10))
    box.apply_translation((0.0, 0.0, 0.05))
    return box


def standing_cylinder() -> trimesh.Trimesh:
    cylinder = trimesh.creation.cylinder(radius=0.025, height=0.12, sections=64)
    cylinder.apply_translation((0.0, 0.0, 0.06))
    return cylinder


@pytest.fixture(scope="module", params=["box", "cylinder"])
def scene(request) -> dict:
    mesh = standing_box() if request.param == "box" else standing_cylinder()
    points, normals = surface_of(mesh)
    observed = points[points[:, 0] > -0.005]  # what a camera on +x sees
    grasps = plan(points, normals, np.ones(len(points), bool), GRIPPERS["pg70"], observed, TABLE)
    dense = trimesh.sample.sample_surface(mesh, 20000, seed=1)[0]
    return {"points": points, "normals": normals, "observed": observed, "dense": dense, "grasps": grasps}


def gripper_world_boxes_hit(grasps: GraspSet, k: int, points: np.ndarray) -> bool:
    """Independent check: the points in grasp k's frame (R^T (p - c)) inside a palm or finger box."""
    gripper = GRIPPERS["pg70"]
    local = (points - grasps.positions[k]) @ grasps.rotations[k]
    for lo, hi in gripper.boxes(grasps.openings[k : k + 1])[0]:
        if np.all((local >= lo) & (local <= hi), axis=1).any():
            return True
    return False


def lowest_corner(grasps: GraspSet, k: int) -> float:
    boxes = GRIPPERS["pg70"].boxes(grasps.openings[k : k + 1])[0]
    corners = np.array([[b[i][0], b[j][1], b[m][2]] for b in boxes for i in (0, 1) for j in (0, 1)
                        for m in (0, 1)])
    return float((corners @ grasps.rotations[k].T + grasps.positions[k])[:, 2].min())


def test_grasps_found_and_ranked(scene):
    grasps = scene["grasps"]
    assert grasps.reason is None
    assert 5 <= len(grasps) <= 20
    assert np.all(np.diff(grasps.scores) <= 1e-12)
    assert np.all((grasps.scores > 0) & (grasps.scores <= 1))


def test_grasps_are_antipodal_and_inside_the_stroke(scene):
    grasps, normals = scene["grasps"], scene["normals"]
    cos = np.cos(np.radians(FRICTION))
    for k in range(len(grasps)):
        i, j = grasps.contact_index[k]
        axis = grasps.contacts[k, 1] - grasps.contacts[k, 0]
        width = np.linalg.norm(axis)
        axis /= width
        assert normals[i] @ axis <= -cos + 1e-9  # contact 0's outward normal faces away from contact 1
        assert normals[j] @ axis >= cos - 1e-9
        assert width == pytest.approx(grasps.widths[k])
        assert width < GRIPPERS["pg70"].max_width
        assert width <= grasps.openings[k] <= GRIPPERS["pg70"].max_width


def test_grasps_are_collision_free_against_cloud_and_table(scene):
    grasps = scene["grasps"]
    for k in range(len(grasps)):
        assert not gripper_world_boxes_hit(grasps, k, scene["observed"])
        assert lowest_corner(grasps, k) > 0.0
        # and against the object itself (its unseen back too), densely sampled anew
        assert not gripper_world_boxes_hit(grasps, k, scene["dense"])


def test_poses_are_proper_rotations_in_the_documented_frame(scene):
    grasps = scene["grasps"]
    for k in range(len(grasps)):
        R = grasps.rotations[k]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        c0, c1 = grasps.contacts[k]
        # origin midway between the contacts, y = closing (from one finger to the other), z = x × y
        assert np.allclose(grasps.positions[k], 0.5 * (c0 + c1))
        # the closing axis runs from contact 0's finger to contact 1's; each contact lies on its pad, within
        # the candidate spacing of the closing line through the origin
        assert (c1 - c0) @ R[:, 1] > 0.0
        for c in (c0, c1):
            offset = c - grasps.positions[k]
            assert np.linalg.norm(offset - (offset @ R[:, 1]) * R[:, 1]) <= LocomoParams().candidate_spacing
        assert np.allclose(R[:, 2], np.cross(R[:, 0], R[:, 1]))
        # x = approach: the palm lies behind the grasp centre, on -x
        palm = GRIPPERS["pg70"].boxes(grasps.openings[k : k + 1])[0, 0]
        assert palm[1, 0] < 0.0


def test_no_near_duplicates(scene):
    grasps = scene["grasps"]
    for a in range(len(grasps)):
        for b in range(a):
            same_place = np.linalg.norm(grasps.positions[a] - grasps.positions[b]) < 0.01
            same_approach = grasps.rotations[a][:, 0] @ grasps.rotations[b][:, 0] > np.cos(np.radians(45))
            same_axis = abs(grasps.rotations[a][:, 1] @ grasps.rotations[b][:, 1]) > np.cos(np.radians(45))
            assert not (same_place and same_approach and same_axis)


def test_region_on_one_half_gives_contacts_only_there():
    points, normals = surface_of(standing_cylinder())
    upper = points[:, 2] > 0.06
    grasps = plan(points, normals, upper, GRIPPERS["pg70"], points[points[:, 0] > 0], TABLE)
    assert len(grasps) > 0
    assert np.all(upper[grasps.contact_index])
    assert np.all(grasps.contacts[:, :, 2] > 0.06)


def test_empty_region_returns_no_grasps_with_a_reason():
    points, normals = surface_of(standing_box(), 1000)
    grasps = plan(points, normals, np.zeros(len(points), bool), GRIPPERS["pg70"], points, TABLE)
    assert len(grasps) == 0
    assert grasps.reason_code == "empty_region"
    assert "empty" in grasps.reason


def test_object_wider_than_the_stroke_has_no_pairs():
    wide = trimesh.creation.box((0.12, 0.12, 0.12))
    wide.apply_translation((0, 0, 0.06))
    points, normals = surface_of(wide, 3000)
    middle = np.abs(points[:, 2] - 0.06) < 0.03  # the sides' middle band: no corner pairs fit
    grasps = plan(points, normals, middle, GRIPPERS["pg70"], points, TABLE)
    assert len(grasps) == 0
    assert grasps.reason_code == "no_antipodal_pairs"
    # the WSG 50 opens 110 mm but this box is 120 mm across
    assert len(plan(points, normals, middle, GRIPPERS["wsg50"], points, TABLE)) == 0


def test_a_flat_object_is_grasped_from_above_not_through_the_table():
    slab = trimesh.creation.box((0.03, 0.10, 0.02))
    slab.apply_translation((0, 0, 0.01))
    points, normals = surface_of(slab, 3000)
    grasps = plan(points, normals, np.ones(len(points), bool), GRIPPERS["franka"], points, TABLE)
    assert len(grasps) > 0
    for k in range(len(grasps)):
        assert grasps.rotations[k][2, 0] < -0.45  # approach has a downward component
        boxes = GRIPPERS["franka"].boxes(grasps.openings[k : k + 1])[0]
        corners = np.array([[b[i][0], b[j][1], b[m][2]] for b in boxes for i in (0, 1) for j in (0, 1)
                            for m in (0, 1)])
        assert (corners @ grasps.rotations[k].T + grasps.positions[k])[:, 2].min() > 0.0


def test_a_cup_wider_than_the_stroke_is_pinched_through_its_wall_from_above():
    # 75 mm across with a 2.5 mm wall, sampled about 1.5 mm apart (finer than the candidates' 4 mm voxels,
    # so the two faces of the wall are rarely straight across from each other)
    cup = trimesh.creation.annulus(r_min=0.035, r_max=0.0375, height=0.08, sections=128)
    cup.apply_translation((0.0, 0.0, 0.04))
    points, normals = surface_of(cup, 20000)
    grasps = plan(points, normals, np.ones(len(points), bool), GRIPPERS["pg70"], points, TABLE)
    assert len(grasps) >= 5
    dense = trimesh.sample.sample_surface(cup, 40000, seed=1)[0]
    for k in range(len(grasps)):
        assert not gripper_world_boxes_hit(grasps, k, dense)
    for k in range(5):  # the best pinch the wall from above, closing square to it
        assert grasps.widths[k] < 0.006 and grasps.rotations[k][2, 0] < -0.9
        radial = np.append(grasps.positions[k][:2], 0.0) / np.linalg.norm(grasps.positions[k][:2])
        assert abs(grasps.rotations[k][:, 1] @ radial) > np.cos(np.radians(5.0))


def test_zero_moment_shift_is_small_on_flat_faces_and_large_at_edges():
    points, _ = surface_of(standing_box(), 8000)
    centre_of_face = np.array([[0.025, 0.0, 0.05]])
    edge = np.array([[0.025, 0.02, 0.05]])
    flat = np.linalg.norm(zero_moment_shift(points, centre_of_face, 0.01))
    sharp = np.linalg.norm(zero_moment_shift(points, edge, 0.01))
    assert flat < 0.001
    assert sharp > 0.002
    likelihood = contact_likelihood(np.array([[flat, 0, 0], [sharp, 0, 0]]), 0.0025)
    assert likelihood[0] > 0.9 > likelihood[1]


def test_antipodal_pairs_respect_the_friction_cone_and_width():
    # 0-1 face each other; 0-2 lie 59 degrees off the closing line; 0-3 are wider than the stroke
    points = np.array([[0, 0, 0], [0.03, 0, 0], [0.03, 0.05, 0], [0.2, 0, 0]], float)
    normals = np.array([[-1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]], float)
    pairs, widths = antipodal_pairs(points, normals, 0.002, 0.065, FRICTION)
    assert pairs.tolist() == [[0, 1]]
    assert widths[0] == pytest.approx(0.03)


def test_distinct_pairs_check_every_cells_best_before_any_alternative():
    # pairs 0-2 share a cell, 3-4 another (1 cm away), all closing along x
    centres = np.array([[0, 0, 0], [0.001, 0, 0], [0, 0.001, 0], [0.01, 0, 0], [0.011, 0, 0]], float)
    axes = np.tile([1.0, 0.0, 0.0], (5, 1))
    score = np.array([0.9, 0.5, 0.2, 0.8, 0.7])
    assert distinct_pairs(centres, axes, score, 0.005).tolist() == [0, 3]
    assert distinct_pairs(centres, axes, score, 0.005, per_cell=2).tolist() == [0, 3, 4, 1]
    assert sorted(distinct_pairs(centres, axes, score, 0.005, per_cell=3).tolist()) == [0, 1, 2, 3, 4]


def test_grasp_rotations_sample_approaches_about_the_axis():
    axis = np.array([[0.3, -0.5, 0.8]]) / np.linalg.norm([0.3, -0.5, 0.8])
    R = grasp_rotations(axis, 12)[0]
    assert R.shape == (12, 3, 3)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 1], axis)
    assert np.allclose(R[:, :, 0] @ axis[0], 0.0)
    angles = np.degrees(np.arccos(np.clip(R[:-1, :, 0] @ R[1:, :, 0].T, -1, 1).diagonal()))
    assert np.allclose(angles, 30.0)


def test_gripper_models_are_data_with_published_strokes():
    assert GRIPPERS["pg70"].max_width == pytest.approx(0.070)
    assert GRIPPERS["franka"].max_width == pytest.approx(0.080)
    assert GRIPPERS["wsg50"].max_width == pytest.approx(0.110)
    for gripper in GRIPPERS.values():
        boxes = gripper.boxes(np.array([0.04]))[0]
        palm, left, right = boxes
        assert left[1, 1] == pytest.approx(-0.02) and right[0, 1] == pytest.approx(0.02)  # inner faces
        assert left[1, 0] == pytest.approx(gripper.tip) == pytest.approx(right[1, 0])
        assert palm[1, 0] == pytest.approx(gripper.tip - gripper.finger_length)
        assert gripper.to_dict()["convention"].startswith("origin = grasp centre")


def test_a_part_as_wide_as_the_stroke_says_so():
    cylinder = trimesh.creation.cylinder(radius=0.0335, height=0.12, sections=64)  # 67 mm, PG-70 opens 70
    cylinder.apply_translation((0.0, 0.0, 0.06))
    points, normals = surface_of(cylinder)
    grasps = plan(points, normals, np.ones(len(points), bool), GRIPPERS["pg70"], points, TABLE)
    assert len(grasps) == 0 and grasps.reason_code == "all_colliding"
    assert "as wide as the pg70's 70 mm stroke" in grasps.reason
    assert len(plan(points, normals, np.ones(len(points), bool), GRIPPERS["wsg50"], points, TABLE)) > 0
