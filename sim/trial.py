"""One simulated trial: place a test object at random on the table, take one depth view, plan task-informed
grasps with the class reference (pipeline.run.plan_grasps) for each task, and execute the best grasp whose
approach is free, then score it. When the answer suggests a viewpoint (stats.suggested_viewpoint: no grasp
because the task's part is out of sight, or grasps whose part hangs on a pose the view left open,
stats.pose_ambiguous), the robot looks again from there instead of executing, and plans on the views so far
together (params ``views``), up to max_views views per task; the last view's grasps are executed whatever
its answer.

Per task: right part (both planned contacts within 1 cm of the task's true part, dataset README), protocol
success (sim.protocol), whether the top-ranked reachable grasp was the one used, how many grasps were skipped
because the approach ran into the object or under the table, and whether the hand can grasp the true part at
all in this placement, in the simulation (part_reachable, or the executed grasp held it).
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from pathlib import Path

import numpy as np
import pybullet as pb

from bench.cases import PreparedReference
from bench.dataset import DatasetObject, part_grasps, part_success
from pipeline.cloud import Cloud, CloudError
from pipeline.grippers import GRIPPERS
from pipeline.params import PlanParams
from pipeline.run import plan_grasps
from pipeline.views import stack_views
from sim.camera import capture, look_at, sample_viewpoint
from sim.gripper import grip_force
from sim.protocol import check_approach, execute, grasp_pose
from sim.scene import DEFAULT_CACHE, SimObject, load_object, new_world, pose, to_pybullet

PLACEMENT_RADIUS = 0.05  # m: the object's table position, uniform in a disc about the origin
FEASIBLE_CANDIDATES = 20  # true-mesh grasps tried by part_reachable, as many as a request returns


def trial_rng(seed: int, name: str, trial: int) -> np.random.Generator:
    """A generator that depends only on (seed, object, trial): runs are repeatable and independent of the
    order or the subset of objects."""
    return np.random.default_rng([seed, zlib.crc32(name.encode()), trial])


def run_trial(obj: DatasetObject, reference: PreparedReference, tasks: list[str], trial: int, seed: int,
              gripper: str = "pg70", cache: Path = DEFAULT_CACHE, max_views: int = 2) -> list[dict]:
    """One placement and view of obj, every task in tasks; one row (dict) per task. ``views`` in a row: how
    many views its plan took (the last one's outcome is the row's)."""
    rng = trial_rng(seed, obj.name, trial)
    yaw = rng.uniform(0.0, 2 * np.pi)
    r, phi = PLACEMENT_RADIUS * np.sqrt(rng.uniform()), rng.uniform(0.0, 2 * np.pi)
    client = new_world()
    try:
        position = np.array([r * np.cos(phi), r * np.sin(phi)])
        body = load_object(client, obj.mesh_path, obj.rest_up, yaw, position, cache)
        T_world_object = body.T_world_object(client)
        lo, hi = pb.getAABB(body.body, physicsClientId=client)
        centre = 0.5 * (np.asarray(lo) + np.asarray(hi))
        T_world_camera = sample_viewpoint(rng, centre)
        points = capture(client, body.body, T_world_camera, rng)
        base = {"object": obj.name, "class": obj.category, "trial": trial, "yaw": float(yaw),
                "n_points": int(len(points)), "mass": body.mass}
        params = PlanParams(support_plane=(0.0, 0.0, 1.0, 0.0), viewpoint=tuple(T_world_camera[:3, 3]),
                            gripper=gripper)
        rows = []
        for task in tasks:
            row = {"views": 1, **_plan_and_execute(client, body, T_world_object, obj, reference, task, points,
                                                   params, may_look_again=max_views > 1)}
            seen = [(points, T_world_camera[:3, 3])]
            while row["views"] < max_views and row["suggested_viewpoint"]:
                eye = np.asarray(row["suggested_viewpoint"])  # the camera moves there, aimed at the object
                seen.append((capture(client, body.body, look_at(eye, centre), rng), eye))
                merged, views = stack_views(seen)  # one request of every view so far
                again = dataclasses.replace(params, viewpoint=None, views=views)
                row = {"views": row["views"] + 1, "first_reason_code": row.get("first_reason_code",
                                                                                row["reason_code"]),
                       **_plan_and_execute(client, body, T_world_object, obj, reference, task, merged,
                                           again, may_look_again=row["views"] + 1 < max_views)}
            held = row["success"] and row["right_part"]  # a grasp that worked shows the part can be grasped
            feasible = held or part_reachable(client, body.body, obj, T_world_object, task, gripper)
            rows.append({**base, "task": task, "feasible": feasible, **row})
        return rows
    finally:
        pb.disconnect(physicsClientId=client)


def part_reachable(client: int, body: int, obj: DatasetObject, T_world_object: np.ndarray, task: str,
                   gripper: str) -> bool:
    """Whether the hand can grasp the task's true part here in the simulation: one of the FEASIBLE_CANDIDATES
    best grasps the planner finds on the true mesh (bench.dataset.part_grasps) has a straight approach free
    of the table and of the simulated body, whose collision shape (a convex decomposition) is coarser than
    the mesh. On the pitcher's rim none of them is: the true mesh alone would call its ``stack`` feasible."""
    model = GRIPPERS[gripper]
    grasps = part_grasps(obj, T_world_object, task, gripper, max_grasps=FEASIBLE_CANDIDATES)
    return any(check_approach(client, model, grasp_pose(grasps.rotations[k], grasps.positions[k]),
                              float(grasps.openings[k]), body) is None for k in range(len(grasps)))


def _plan_and_execute(client: int, body: SimObject, T_world_object: np.ndarray, obj: DatasetObject,
                      reference: PreparedReference, task: str, points: np.ndarray,
                      params: PlanParams, may_look_again: bool = False) -> dict:
    """Plan for one task on the captured cloud (N, 3), try grasps best first, execute the first free one.
    may_look_again: an answer with grasps and a suggested viewpoint is not executed (the robot looks again
    first)."""
    row: dict = {"n_grasps": 0, "reason_code": None, "executed_rank": None, "first_reachable_rank": None,
                 "top_reachable_used": False, "n_approach_collisions": 0, "n_unreachable": 0,
                 "right_part": False, "top1_right_part": False, "success": False, "stage": None,
                 "held_after_lift": False, "held_after_rotate": False, "suggested_viewpoint": None}
    start = time.perf_counter()
    try:
        result = plan_grasps(reference.reference, reference.task_values[task], Cloud(points), params,
                             task=task)
    except CloudError as exc:
        row.update(reason_code=exc.code, reason=str(exc), plan_seconds=time.perf_counter() - start)
        return row
    row["plan_seconds"] = time.perf_counter() - start
    grasps = result.grasps
    row["n_grasps"] = len(grasps)
    row["pose_ambiguous"] = bool(result.stats.get("pose_ambiguous"))
    if not grasps or (may_look_again and result.stats.get("suggested_viewpoint")):
        row.update(reason_code=result.stats.get("reason_code"), reason=result.stats.get("reason"),
                   suggested_viewpoint=result.stats.get("suggested_viewpoint"),
                   part_unseen_fraction=result.stats.get("part_unseen_fraction"))
        return row
    contacts = np.array([g["contacts"] for g in grasps], float).reshape(-1, 3)
    T_object_world = np.linalg.inv(T_world_object)
    contacts = (contacts @ T_object_world[:3, :3].T + T_object_world[:3, 3]).reshape(-1, 2, 3)
    right = part_success(contacts, np.asarray(obj.mesh.vertices), obj.region(task))
    row["top1_right_part"] = bool(right[0])
    model = GRIPPERS[params.gripper]
    for g in grasps:
        T = grasp_pose(np.array(g["rotation"]), np.array(g["position"]))
        blocked = check_approach(client, model, T, g["opening"], body.body)
        if blocked == "table":
            row["n_unreachable"] += 1
            continue
        if row["first_reachable_rank"] is None:
            row["first_reachable_rank"] = g["rank"]
        if blocked == "object":
            row["n_approach_collisions"] += 1
            continue
        _reset(client, body, T_world_object)
        outcome = execute(client, model, T, g["opening"], body.body, grip_force(body.mass))
        row.update(executed_rank=g["rank"], top_reachable_used=g["rank"] == row["first_reachable_rank"],
                   right_part=bool(right[g["rank"]]), success=outcome.success, stage=outcome.stage,
                   held_after_lift=outcome.held_after_lift, held_after_rotate=outcome.held_after_rotate,
                   closed_width=outcome.width, planned_width=g["width"])
        break
    else:
        row["reason_code"] = "no_free_approach"
    _reset(client, body, T_world_object)
    return row


def _reset(client: int, body: SimObject, T_world_object: np.ndarray) -> None:
    """Put the object back where the camera saw it, at rest."""
    position, quaternion = to_pybullet(T_world_object @ pose(np.eye(3), body.com))
    pb.resetBasePositionAndOrientation(body.body, position, quaternion, physicsClientId=client)
    pb.resetBaseVelocity(body.body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
