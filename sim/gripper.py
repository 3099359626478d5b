"""A floating parallel-jaw gripper in PyBullet, built from the planner's own model (pipeline.grippers).

The body's base frame is the grasp frame (origin at the grasp centre, x = approach, y = closing): the palm is
a box behind the palm face, each finger a box link on a prismatic joint along -y / +y whose coordinate is the
distance of its pad from the centre. The base is carried by a fixed constraint moved pose by pose (a robot arm
that tracks a Cartesian path); the fingers are position-controlled with a force limit, so once they touch the
object they squeeze it with that force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation, Slerp

from pipeline.grippers import Gripper
from sim.scene import FRICTION, TIME_STEP, pose, to_pybullet

# Grip force per finger (N), set from the object's weight as an operator sets a PG 70 (up to 200 N) for the
# part: GRIP_PER_KG x mass within [GRIP_MIN, GRIP_MAX]. A fixed 60 N made 50 g fruit jitter out of the
# grasp in Bullet's solver (fruit held 44-72 % vs 94 % at 20 N); a fixed 20 N let the 0.43 kg bottle slip.
GRIP_PER_KG = 100.0
GRIP_MIN, GRIP_MAX = 10.0, 80.0
FINGER_SPEED = 0.08  # m/s, about the PG 70's jaw speed
ARM_FORCE = 2000.0  # N the constraint may use to hold the hand on its path
FINGERS = (0, 1)  # link indices of the -y and +y fingers
# Torsional friction of a pad (m): a flat pad pressed on a curved surface touches over a patch of a few mm,
# which resists turning about the grasp axis (about mu * 2/3 * patch radius); Bullet's convex contacts are
# points without it. Bullet combines each body's coefficient times the other's lateral friction (1 here), and
# objects carry none, so this is the pad-object value.
PAD_TORSION = 0.003


@dataclass
class SimGripper:
    """A gripper body in a world; T: the pose (4, 4) its constraint holds it at."""

    client: int
    body: int
    constraint: int
    model: Gripper
    T: np.ndarray
    force: float  # N per finger

    def set_fingers(self, q: float) -> None:
        """Put both pads at q metres from the centre at once (before a motion starts)."""
        for link in FINGERS:
            pb.resetJointState(self.body, link, q, physicsClientId=self.client)
            self._drive(link, q)

    def _drive(self, link: int, q: float) -> None:
        pb.setJointMotorControl2(self.body, link, pb.POSITION_CONTROL, targetPosition=q, force=self.force,
                                 maxVelocity=FINGER_SPEED, physicsClientId=self.client)

    def teleport(self, T: np.ndarray) -> None:
        """Put the hand at pose T (4, 4) without simulating the way there."""
        position, quaternion = to_pybullet(T)
        pb.resetBasePositionAndOrientation(self.body, position, quaternion, physicsClientId=self.client)
        pb.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self.hold(T)

    def hold(self, T: np.ndarray) -> None:
        """Make the constraint pull the hand to pose T (4, 4)."""
        position, quaternion = to_pybullet(T)
        pb.changeConstraint(self.constraint, position, quaternion, maxForce=ARM_FORCE,
                            physicsClientId=self.client)
        self.T = T

    def move(self, T: np.ndarray, seconds: float) -> None:
        """Track a straight line (position) and a slerp (orientation) from the current pose to T in time."""
        steps = max(1, round(seconds / TIME_STEP))
        start = self.T
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start[:3, :3], T[:3, :3]])))
        for k in range(1, steps + 1):
            s = k / steps
            s = 3 * s * s - 2 * s ** 3  # smooth start and stop
            self.hold(pose(slerp(s).as_matrix(), (1 - s) * start[:3, 3] + s * T[:3, 3]))
            pb.stepSimulation(physicsClientId=self.client)

    def close(self, seconds: float = 1.0) -> None:
        """Drive both fingers shut with the grip force and let them squeeze for the given time."""
        for link in FINGERS:
            self._drive(link, 0.0)
        wait(self.client, seconds)

    def finger_positions(self) -> np.ndarray:
        """(2,) the pads' distances from the centre, metres."""
        return np.array([pb.getJointState(self.body, link, physicsClientId=self.client)[0]
                         for link in FINGERS])

    def touches(self, body: int, link: int | None = None, distance: float = 0.0) -> bool:
        """Whether the hand (or one of its links) is within distance of (or penetrating) another body."""
        kwargs = {} if link is None else {"linkIndexA": link}
        return bool(pb.getClosestPoints(self.body, body, distance, physicsClientId=self.client, **kwargs))

    def penetrates(self, body: int, depth: float = 0.001) -> bool:
        """Whether any part of the hand sinks deeper than depth (m) into another body."""
        points = pb.getClosestPoints(self.body, body, 0.0, physicsClientId=self.client)
        return any(p[8] < -depth for p in points)

    def remove(self) -> None:
        pb.removeConstraint(self.constraint, physicsClientId=self.client)
        pb.removeBody(self.body, physicsClientId=self.client)


def wait(client: int, seconds: float) -> None:
    for _ in range(max(1, round(seconds / TIME_STEP))):
        pb.stepSimulation(physicsClientId=client)


def grip_force(mass: float) -> float:
    """Grip force per finger (N) for an object of mass kg."""
    return float(np.clip(GRIP_PER_KG * mass, GRIP_MIN, GRIP_MAX))


def spawn(client: int, model: Gripper, T: np.ndarray, q: float, force: float = GRIP_MIN) -> SimGripper:
    """A gripper body at pose T (4, 4), pads at q metres from the centre, held there by its constraint;
    force: the grip force per finger (N)."""
    x_face = model.tip - model.finger_length
    depth, width, height = model.palm
    palm = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[depth / 2, width / 2, height / 2],
                                   collisionFramePosition=[x_face - depth / 2, 0, 0], physicsClientId=client)
    fingers = [pb.createCollisionShape(
        pb.GEOM_BOX,
        halfExtents=[model.finger_length / 2, model.finger_thickness / 2, model.finger_width / 2],
        collisionFramePosition=[x_face + model.finger_length / 2, sign * model.finger_thickness / 2, 0],
        physicsClientId=client) for sign in (-1.0, 1.0)]
    position, quaternion = to_pybullet(T)
    body = pb.createMultiBody(
        1.0, palm, -1, position, quaternion,
        linkMasses=[0.05, 0.05], linkCollisionShapeIndices=fingers, linkVisualShapeIndices=[-1, -1],
        linkPositions=[[0, 0, 0], [0, 0, 0]], linkOrientations=[[0, 0, 0, 1]] * 2,
        linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
        linkParentIndices=[0, 0], linkJointTypes=[pb.JOINT_PRISMATIC] * 2,
        linkJointAxis=[[0, -1, 0], [0, 1, 0]], physicsClientId=client)
    for link in (-1, *FINGERS):
        pb.changeDynamics(body, link, lateralFriction=FRICTION, spinningFriction=PAD_TORSION,
                          physicsClientId=client)
    constraint = pb.createConstraint(body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], position,
                                     childFrameOrientation=quaternion, physicsClientId=client)
    hand = SimGripper(client, body, constraint, model, T, force)
    hand.hold(T)
    hand.set_fingers(q)
    return hand
