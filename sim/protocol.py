"""Executing one grasp and testing it: pre-grasp, straight approach, close, then lift, rotate and shake.

Held (the paper's IV-A protocol, after its ref. [30]: lift, rotate, shake): after lifting 12 cm, turning +90
and -90 degrees about the vertical, tilting 30 degrees about the horizontal axis across the approach and
back, and shaking (3 oscillations of 3 cm up-down, then side to side), the object still touches both pads
and not the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from pipeline.grippers import Gripper
from sim.gripper import SimGripper, spawn, wait
from sim.scene import TIME_STEP, pose, table_id

PRE_GRASP = 0.10  # m back along the approach axis
LIFT = 0.12  # m
SHAKE_AMPLITUDE = 0.03  # m
SHAKE_PERIOD = 0.5  # s
SHAKES = 3
YAWS = (90.0, -90.0, 0.0)  # degrees about the vertical, in turn
TILTS = (30.0, 0.0)  # degrees about the horizontal across the approach, in turn


@dataclass(frozen=True)
class Outcome:
    """What happened to one grasp: ``stage`` is the last stage passed (approach, close, lift, rotate, shake)
    and success whether the object was held to the end."""

    success: bool
    stage: str
    held_after_lift: bool
    held_after_rotate: bool
    width: float  # m between the pads when closed


def grasp_pose(rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """T_world_grasp (4, 4) of a planned grasp (rotation columns: approach, closing, normal)."""
    return pose(np.asarray(rotation, float), np.asarray(position, float))


def approach_path(T: np.ndarray, steps: int = 12) -> list[np.ndarray]:
    """Poses (4, 4) from the pre-grasp (PRE_GRASP back along the approach x) to the grasp pose T."""
    return [pose(T[:3, :3], T[:3, 3] - (1 - s) * PRE_GRASP * T[:3, 0]) for s in np.linspace(0, 1, steps)]


def check_approach(client: int, model: Gripper, T: np.ndarray, opening: float, obj: int) -> str | None:
    """Kinematic check of the straight approach with open fingers: None when free, ``"table"`` when the hand
    would go below the table (unreachable), ``"object"`` when it would run into the object."""
    hand = spawn(client, model, T, 0.5 * opening)
    try:
        for T_k in approach_path(T):
            hand.teleport(T_k)
            hand.set_fingers(0.5 * opening)
            pb.performCollisionDetection(physicsClientId=client)
            if hand.penetrates(table_id()):
                return "table"
            if hand.penetrates(obj):
                return "object"
        return None
    finally:
        hand.remove()


def held(hand: SimGripper, obj: int) -> bool:
    """The object touches both pads (within 2 mm) and not the table."""
    return all(hand.touches(obj, link, 0.002) for link in (0, 1)) \
        and not pb.getContactPoints(obj, table_id(), physicsClientId=hand.client)


def execute(client: int, model: Gripper, T: np.ndarray, opening: float, obj: int, force: float) -> Outcome:
    """Run the whole protocol for a grasp pose T (4, 4) with pre-grasp opening (m) and grip force (N per
    finger); the hand is removed after."""
    hand = spawn(client, model, approach_path(T)[0], 0.5 * opening, force)
    try:
        hand.move(T, 1.0)
        hand.close()
        width = float(hand.finger_positions().sum())
        if not all(hand.touches(obj, link, 0.002) for link in (0, 1)):
            return Outcome(False, "close", False, False, width)
        up = pose(T[:3, :3], T[:3, 3] + [0.0, 0.0, LIFT])
        hand.move(up, 1.2)
        wait(client, 0.3)
        after_lift = held(hand, obj)
        for R in _rotations(T):
            hand.move(pose(R @ T[:3, :3], up[:3, 3]), 0.8)
        wait(client, 0.3)
        after_rotate = held(hand, obj)
        _shake(hand, up)
        wait(client, 0.5)
        return Outcome(held(hand, obj), "shake", after_lift, after_rotate, width)
    finally:
        hand.remove()


def _rotations(T: np.ndarray) -> list[np.ndarray]:
    """World rotations applied in turn: +90 and -90 degrees about the vertical, back, a 30 degree tilt about
    the horizontal axis perpendicular to the approach, and back."""
    tilt_axis = np.cross([0.0, 0.0, 1.0], T[:3, 0])
    if np.linalg.norm(tilt_axis) < 1e-6:  # top-down approach: tilt about the closing axis
        tilt_axis = T[:3, 1]
    tilt_axis = tilt_axis / np.linalg.norm(tilt_axis)
    yaw = [Rotation.from_euler("z", a, degrees=True).as_matrix() for a in YAWS]
    tilt = [Rotation.from_rotvec(np.radians(a) * tilt_axis).as_matrix() for a in TILTS]
    return yaw + tilt


def _shake(hand: SimGripper, T: np.ndarray) -> None:
    """SHAKES oscillations up-down, then side to side, about pose T (4, 4)."""
    steps = round(SHAKES * SHAKE_PERIOD / TIME_STEP)
    for axis in (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])):
        for k in range(1, steps + 1):
            offset = SHAKE_AMPLITUDE * np.sin(2 * np.pi * k * TIME_STEP / SHAKE_PERIOD) * axis
            hand.hold(pose(T[:3, :3], T[:3, 3] + offset))
            pb.stepSimulation(physicsClientId=hand.client)
