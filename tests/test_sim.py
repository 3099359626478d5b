"""sim/: the depth camera sees true surfaces, the floating PG-70 holds what it grasps and nothing else."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pybullet as pb
import pytest
import trimesh
from scipy.spatial import cKDTree

from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.grippers import GRIPPERS
from sim.camera import capture, look_at, sample_viewpoint
from sim.gripper import grip_force
from sim.protocol import check_approach, execute
from sim.scene import load_object, new_world, pose, table_id

HALF = np.array([0.025, 0.025, 0.05])  # a 5 x 5 x 10 cm box standing on the table
PG70 = GRIPPERS["pg70"]
SIDE = np.eye(3)  # approach +x, closing +y
TOP = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)  # approach straight down


def box_world(mass: float = 0.2) -> tuple[int, int]:
    """A world with the box standing at the origin; (client, box body)."""
    client = new_world()
    shape = {"shapeType": pb.GEOM_BOX, "halfExtents": HALF.tolist(), "physicsClientId": client}
    body = pb.createMultiBody(mass, pb.createCollisionShape(**shape), pb.createVisualShape(**shape),
                              [0.0, 0.0, HALF[2]], physicsClientId=client)
    pb.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=client)
    return client, body


def box_distance(points: np.ndarray) -> np.ndarray:
    """Unsigned distance (N,) of points (N, 3) to the box's surface."""
    q = np.abs(points - [0.0, 0.0, HALF[2]]) - HALF
    return np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


@pytest.fixture()
def box():
    client, body = box_world()
    yield client, body
    pb.disconnect(physicsClientId=client)


def test_camera_cloud_lies_on_the_box(box):
    client, body = box
    rng = np.random.default_rng(3)
    for _ in range(3):
        T = sample_viewpoint(rng, np.array([0.0, 0.0, HALF[2]]))
        distance = np.linalg.norm(T[:3, 3] - [0.0, 0.0, HALF[2]])
        assert 0.45 <= distance <= 0.65
        points = capture(client, body, T, rng)
        assert len(points) > 3000  # a 5 x 10 cm face at half a metre spans thousands of pixels
        d = box_distance(points)
        # sigma = 0.5 mm along the ray: mean |noise| 0.4 mm; nothing from the table or the background
        assert d.mean() < 0.0008 and np.percentile(d, 99) < 0.002
        # the points face the camera: all lie on faces the camera can see
        assert (points[:, 2] > -1e-3).all()


def test_camera_frame_matches_the_dataset_convention():
    T = look_at(np.array([0.5, 0.0, 0.3]), np.zeros(3))
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert T[:3, 2] @ (-T[:3, 3]) > 0  # z forward, towards the target
    assert T[2, 1] < 0  # y down in the image: points downwards in the world
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


@pytest.mark.parametrize("R, centre", [(SIDE, [0.0, 0.0, 0.06]), (TOP, [0.0, 0.0, 0.08])])
def test_gripper_holds_a_box_through_the_protocol(box, R, centre):
    client, body = box
    T = pose(R, np.array(centre))
    assert check_approach(client, PG70, T, 0.07, body) is None
    outcome = execute(client, PG70, T, 0.07, body, grip_force(0.2))
    assert outcome.success and outcome.held_after_lift and outcome.held_after_rotate
    assert abs(outcome.width - 2 * HALF[1]) < 0.002  # closed on the box's 5 cm
    z = pb.getBasePositionAndOrientation(body, physicsClientId=client)[0][2]
    assert z > HALF[2] + 0.08  # lifted with the hand, not left on the table


def test_grasp_in_empty_air_fails(box):
    client, body = box
    T = pose(SIDE, np.array([0.25, 0.2, 0.1]))
    assert check_approach(client, PG70, T, 0.07, body) is None
    outcome = execute(client, PG70, T, 0.07, body, grip_force(0.2))
    assert not outcome.success and outcome.stage == "close" and outcome.width < 0.005


def test_approach_check_finds_the_object_and_the_table(box):
    client, body = box
    # fingers open 70 mm cannot straddle the box along its 10 cm height: they run into it
    assert check_approach(client, PG70, pose(np.stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]], axis=1),
                                                  np.array([0.0, 0.0, 0.05])), 0.07, body) == "object"
    assert check_approach(client, PG70, pose(TOP, np.array([0.3, 0.0, 0.0])), 0.07, body) == "table"


@dataclass
class BoxPart:
    """A stand-in for a dataset object whose true mesh is a box standing on the table, all of it the part."""

    size: tuple[float, float, float]

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        mesh = trimesh.creation.box(self.size)
        mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.004))
        mesh.apply_translation([0.0, 0.0, 0.5 * self.size[2]])
        return mesh

    def region(self, task: str) -> np.ndarray:
        return np.ones(len(self.mesh.vertices), bool)


def test_feasibility_is_judged_against_the_simulated_body(box):
    """The true mesh's grasps must also be free of the simulated body: a true part inside it (a thinner box
    than the collision shape) has true-mesh grasps, and none of them can be reached; the body's own shape
    can be grasped."""
    from bench.dataset import part_grasps
    from sim.trial import part_reachable

    client, body = box
    thin = BoxPart((0.02, 0.02, 0.1))
    assert len(part_grasps(thin, np.eye(4), "any", "pg70")) > 0
    assert not part_reachable(client, body, thin, np.eye(4), "any", "pg70")
    assert part_reachable(client, body, BoxPart(tuple(2 * HALF)), np.eye(4), "any", "pg70")


def test_dataset_object_pose_matches_its_cloud(tmp_path):
    """The lemon placed by load_object: its camera cloud, taken into the object frame with T_world_object,
    lies on the dataset mesh (the frame bookkeeping behind part success)."""
    lemon = by_name(load_dataset(DEFAULT_DATASET))["ycb_014_lemon"]
    client = new_world()
    try:
        obj = load_object(client, lemon.mesh_path, lemon.up, 1.0, np.array([0.03, -0.02]), tmp_path)
        T = obj.T_world_object(client)
        assert pb.getContactPoints(obj.body, table_id(), physicsClientId=client)  # resting on the table
        rng = np.random.default_rng(0)
        points = capture(client, obj.body, sample_viewpoint(rng, T[:3, 3]), rng)
        T_inv = np.linalg.inv(T)
        local = points @ T_inv[:3, :3].T + T_inv[:3, 3]
        d, _ = cKDTree(np.asarray(lemon.mesh.vertices)).query(local)
        assert len(points) > 500 and np.median(d) < 0.002
        assert any(tmp_path.glob("*-vhacd.obj"))  # the decomposition is cached
    finally:
        pb.disconnect(physicsClientId=client)


@pytest.fixture(scope="module")
def lemon_and_apple():
    from bench.cases import prepare

    objects = by_name(load_dataset(DEFAULT_DATASET))
    return objects["ycb_014_lemon"], prepare(objects["ycb_013_apple"])


def test_trial_is_repeatable_for_a_seed(lemon_and_apple, tmp_path):
    """A whole trial (placement, view, plan_grasps, approach checks, protocol) gives the same row twice."""
    from sim.trial import run_trial

    lemon, apple = lemon_and_apple
    first, again = (run_trial(lemon, apple, ["stack"], 0, 7, cache=tmp_path) for _ in range(2))
    assert len(first) == 1 and first[0]["task"] == "stack" and first[0]["n_points"] > 500
    assert first[0]["n_grasps"] > 0 and first[0]["executed_rank"] is not None
    assert first[0]["feasible"] is True  # a lemon's equator fits the PG-70
    drop = {"plan_seconds"}
    assert {k: v for k, v in first[0].items() if k not in drop} == {k: v for k, v in again[0].items()
                                                                     if k not in drop}


def test_the_report_keeps_classes_the_paper_does_not_name():
    """A dataset's own class (not one of the README's) gets its row, after the README's classes."""
    from sim.cli import report_classes

    rows = [{"class": c} for c in ("beaker", "mug", "cup", "beaker", "apron")]
    assert report_classes(rows) == ["mug", "cup", "apron", "beaker"]


def test_grasps_on_a_guessed_pose_wait_for_another_view(tmp_path):
    """pybullet_mug's trial 2 (seed 0, the simulation's default) hides its handle: the WSG-50's first answer
    for `handover` has grasps but a guessed pose (stats.pose_ambiguous), so the robot looks again instead of
    grasping, and the best grasp planned on both views is in the part. Allowed one view only, the first
    answer's grasps are tried. (The PG-70's best grasps there stay in the part at every turn the view
    allows.)"""
    from bench.cases import prepare
    from sim.trial import run_trial

    objects = by_name(load_dataset(DEFAULT_DATASET))
    mug, reference = objects["pybullet_mug"], prepare(objects["ycb_025_mug"])
    looked, = run_trial(mug, reference, ["handover"], 2, 0, gripper="wsg50", cache=tmp_path)
    assert looked["views"] == 2 and looked["first_reason_code"] is None  # the first answer had grasps
    assert looked["n_grasps"] > 0 and looked["top1_right_part"] and not looked["pose_ambiguous"]
    once, = run_trial(mug, reference, ["handover"], 2, 0, gripper="wsg50", cache=tmp_path, max_views=1)
    assert once["views"] == 1 and once["n_grasps"] > 0 and once["pose_ambiguous"] is True
    assert once["executed_rank"] is not None or once["reason_code"] == "no_free_approach"
