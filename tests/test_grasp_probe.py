"""Grasp planning probed on objects that are not in the dataset (a torus, a plate lying flat, a box wider
than every stroke, a small ball), on their true surfaces and on rendered views through the whole pipeline,
each answer checked independently: the hand's boxes in every returned pose against the points it was
planned with, and what an empty answer says."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh

from pipeline.cloud import Cloud
from pipeline.grippers import GRIPPERS, Gripper
from pipeline.locomo import GraspSet, LocomoParams, plan
from pipeline.params import PlanParams
from pipeline.run import observe, region_grasps, task_region

TABLE = np.array([0.0, 0.0, 1.0, 0.0])


def on_table(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh moved to stand on z = 0, centred on the z axis."""
    mesh = mesh.copy()
    mesh.apply_translation(-np.r_[mesh.bounds.mean(axis=0)[:2], mesh.bounds[0, 2]])
    return mesh


def surface_of(mesh: trimesh.Trimesh, n: int = 5000) -> tuple[np.ndarray, np.ndarray]:
    points, face = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(points), mesh.face_normals[face]


def depth_view(mesh: trimesh.Trimesh, eye: np.ndarray, size: tuple[int, int] = (160, 120),
               noise: float = 0.0005) -> np.ndarray:
    """(N, 3) the points a pinhole camera at eye (3,), aimed at the mesh's middle with +z up, sees of the mesh
    (45 degree field of view), with depth noise (metres, seeded) along its rays."""
    legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(legacy))
    tensor = lambda v: o3d.core.Tensor(np.asarray(v, np.float32))  # noqa: E731
    rays = scene.create_rays_pinhole(45.0, tensor(mesh.bounds.mean(axis=0)), tensor(eye), tensor([0, 0, 1]),
                                     *size)
    hit = scene.cast_rays(rays)["t_hit"].numpy()
    rays = rays.numpy()[np.isfinite(hit)]
    points = rays[:, :3] + hit[np.isfinite(hit)][:, None] * rays[:, 3:]
    sight = rays[:, 3:] / np.linalg.norm(rays[:, 3:], axis=1, keepdims=True)
    return points + np.random.default_rng(0).normal(0.0, noise, (len(points), 1)) * sight


def inside_boxes(gripper: Gripper, position: np.ndarray, rotation: np.ndarray, opening: float,
                 points: np.ndarray, sweep: float, margin: float) -> int:
    """How many points (N, 3) lie in the palm or finger boxes (grippers.Gripper.boxes, extended by sweep and
    inflated by margin) of the pose (position (3,), rotation (3, 3) columns x y z): written out here, with
    no helper of the planner's."""
    local = (points - position) @ rotation  # the grasp frame's coordinates of each point
    count = 0
    for lo, hi in gripper.boxes(np.array([opening]), sweep, margin)[0]:
        count += int(np.all((local >= lo) & (local <= hi), axis=1).sum())
    return count


def torus() -> trimesh.Trimesh:
    return on_table(trimesh.creation.torus(0.04, 0.012))


@pytest.mark.parametrize("gripper", ["pg70", "franka"])
def test_no_point_lies_inside_the_hand_of_a_kept_pose(gripper):
    # the planner screens poses with its obstacle points thinned to about 7 mm, inflated by the margin: on a
    # torus's curved tube a finger's box could clip the surface between them, past the finger's face
    points, normals = surface_of(torus())
    observed = points[points[:, 0] > -0.005]  # what a camera on +x sees
    grasps = plan(points, normals, np.ones(len(points), bool), GRIPPERS[gripper], observed, TABLE)
    assert len(grasps) >= 5
    p = LocomoParams()
    obstacles = np.vstack([observed, points])
    for k in range(len(grasps)):
        assert inside_boxes(GRIPPERS[gripper], grasps.positions[k], grasps.rotations[k], grasps.openings[k],
                            obstacles, p.approach_sweep, 0.0) == 0, k


def test_a_rendered_torus_is_grasped_clear_of_its_cloud_and_reconstruction():
    # the pipeline's own stages (cleaning, reconstruction, region, planner) on a rendered view, the whole
    # torus the task's part (no transfer needed)
    eye = np.array([0.5, 0.0, 0.25])
    params = PlanParams(support_plane=tuple(TABLE), viewpoint=tuple(eye))
    cleaned, recon, _ = observe(Cloud(depth_view(torus(), eye)), params)
    g = np.ones(len(recon.vertices))
    u, _, region = task_region(recon, cleaned.points, g, params)
    grasps = region_grasps(recon, cleaned.points, g, u, region, params)
    assert len(grasps) >= 5
    p = LocomoParams()
    obstacles = np.vstack([cleaned.points, recon.vertices])
    for k in range(len(grasps)):
        assert inside_boxes(GRIPPERS["pg70"], grasps.positions[k], grasps.rotations[k], grasps.openings[k],
                            obstacles, p.approach_sweep, 0.0) == 0, k


def planned(mesh: trimesh.Trimesh, region: np.ndarray | None, gripper: str, n: int = 4000) -> GraspSet:
    points, normals = surface_of(mesh, n)
    region = np.ones(len(points), bool) if region is None else region(points)
    return plan(points, normals, region, GRIPPERS[gripper], points, TABLE)


def test_a_region_on_one_side_does_not_blame_the_stroke():
    cylinder = on_table(trimesh.creation.cylinder(radius=0.025, height=0.10, sections=64))
    # a patch of its side facing +x, 60 degrees wide: no two of its normals face each other
    grasps = planned(cylinder, lambda points: (points[:, 0] > 0.0217) & (points[:, 2] < 0.09), "pg70")
    assert len(grasps) == 0 and grasps.reason_code == "no_antipodal_pairs"
    assert grasps.reason.startswith("no two contacts in the region face each other")
    assert "fits the" not in grasps.reason  # the stroke is not what is missing
    speck = planned(cylinder, lambda points: np.arange(len(points)) == 0, "pg70")  # one vertex
    assert speck.reason_code == "no_antipodal_pairs" and "a single contact candidate" in speck.reason


def test_a_part_wider_than_the_stroke_says_how_wide():
    wide = on_table(trimesh.creation.box((0.12, 0.12, 0.12)))
    grasps = planned(wide, lambda points: np.abs(points[:, 2] - 0.06) < 0.03, "pg70", 3000)
    assert len(grasps) == 0 and grasps.reason_code == "no_antipodal_pairs"
    assert "nearest facing contacts are 120 mm apart" in grasps.reason


@pytest.mark.parametrize("name, mesh", [
    ("plate", on_table(trimesh.creation.box((0.10, 0.08, 0.006)))),
    ("ball", on_table(trimesh.creation.icosphere(3, 0.008))),  # 16 mm across, smaller than a pad
])
def test_a_part_too_low_for_the_fingertips_says_so(name, mesh):
    grasps = planned(mesh, None, "wsg50")
    assert len(grasps) == 0 and grasps.reason_code == "all_colliding"
    assert "too low on the support plane, or too small" in grasps.reason
    assert "fingertips reach 14 mm below the contacts" in grasps.reason  # 10 mm half pad, 2 + 2 mm margins


def test_a_box_wider_than_the_stroke_but_in_height_says_why_it_has_no_grasp():
    # 150 mm square and 50 mm tall: the only pairs that fit the PG-70 join its top and its bottom
    grasps = planned(on_table(trimesh.creation.box((0.15, 0.15, 0.05))), None, "pg70")
    assert len(grasps) == 0 and grasps.reason_code == "all_colliding"
    assert "every pair closes across the support plane" in grasps.reason


def test_a_hidden_part_no_camera_can_see_does_not_point_to_a_suggestion():
    # the task's part is the base of a cylinder, which stands on it: the camera did not see it, and no view
    # from above the table sees more of it, so the answer has no suggested viewpoint and must not send the
    # robot to look for one
    from pipeline.nograsp import Surface, explain

    points, _ = surface_of(on_table(trimesh.creation.cylinder(radius=0.03, height=0.12, sections=64)), 3000)
    base = points[:, 2] < 0.004
    seen = (points[:, 0] > 0.0) & ~base  # the camera's half, as a camera on +x above the table sees it
    values = base.astype(float)
    grasps = GraspSet.empty("every approach comes near the support plane", "all_colliding", {})
    params = PlanParams(support_plane=tuple(TABLE), viewpoint=(0.5, 0.0, 0.3))
    surface = Surface(points, values, seen)  # the reconstruction, and the reference as posed: the same here
    answer = explain(grasps, params, surface, values, base, surface)
    assert answer.part_hidden and answer.suggested_viewpoint is None
    assert "stats.suggested_viewpoint is null" in answer.reason
    assert "observe it from another side" not in answer.reason
