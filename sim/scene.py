"""The simulated workcell: a PyBullet world (DIRECT mode) with a table at z = 0 and one test object on it.

The object's collision shape is a VHACD convex decomposition of its mesh (cached under var/cache/sim by the
mesh's content hash), its visual shape the mesh itself (what the depth camera sees). Poses are 4 x 4 matrices
in metres; the object frame is the mesh's own frame, as in the dataset's T_world_object.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import trimesh
from scipy.spatial.transform import Rotation

DEFAULT_CACHE = Path("var") / "cache" / "sim"  # from the working directory: the package's folder is not ours
TIME_STEP = 1.0 / 240.0
FRICTION = 1.0  # rubber finger pads on plastic / fruit skin
DENSITY = 400.0  # kg / m^3 of the object's convex hull: light household objects (0.05-0.5 kg)


class SimError(RuntimeError):
    """A simulation that cannot be set up; ``code`` is stable snake_case, the message says what to fix."""

    def __init__(self, message: str, code: str = "sim_error") -> None:
        super().__init__(message)
        self.code = code


def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4 x 4 rigid transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def to_pybullet(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(position, quaternion xyzw) of a 4 x 4 transform."""
    return T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()


def from_pybullet(position, quaternion) -> np.ndarray:
    """4 x 4 transform of a PyBullet (position, quaternion xyzw)."""
    return pose(Rotation.from_quat(quaternion).as_matrix(), np.asarray(position, float))


@contextmanager
def _quiet_stdout():
    """Silence C-level stdout (VHACD prints its progress there)."""
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def convex_decomposition(mesh_path: Path, cache: Path = DEFAULT_CACHE) -> Path:
    """The VHACD decomposition of an OBJ mesh (one convex hull per ``o`` group), cached by content hash."""
    digest = hashlib.sha256(mesh_path.read_bytes()).hexdigest()[:16]
    out = cache / f"{mesh_path.stem}-{digest}-vhacd.obj"
    if not out.exists():
        cache.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp.obj")
        with tempfile.TemporaryDirectory() as log_dir, _quiet_stdout():
            # VHACD's defaults at a fine voxel grid: about 2 mm mean deviation on the bottles, 1.4 on the cups
            pb.vhacd(str(mesh_path), str(tmp), str(Path(log_dir) / "vhacd.log"), resolution=1_000_000)
        if not tmp.exists():
            raise SimError(f"VHACD produced nothing for {mesh_path}", "vhacd_failed")
        tmp.replace(out)  # atomic: parallel runs never read half a file
    return out


@dataclass
class SimObject:
    """A body in the world; com: (3,) its centre of mass in the object (mesh) frame."""

    body: int
    com: np.ndarray
    mass: float
    mesh: trimesh.Trimesh

    def T_world_object(self, client: int) -> np.ndarray:
        """The object frame in the world (4, 4); PyBullet reports the pose of the inertial frame."""
        T_world_com = from_pybullet(*pb.getBasePositionAndOrientation(self.body, physicsClientId=client))
        return T_world_com @ pose(np.eye(3), -self.com)


def new_world() -> int:
    """A fresh DIRECT-mode physics client with gravity and a static table (a plane at z = 0)."""
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    pb.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, numSolverIterations=100, physicsClientId=client)
    # the camera keeps object pixels only, so the table needs no visual shape
    table = pb.createMultiBody(0.0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client),
                               physicsClientId=client)
    pb.changeDynamics(table, -1, lateralFriction=FRICTION, physicsClientId=client)
    return client


def table_id() -> int:
    """The table is the first body of every world."""
    return 0


def load_object(client: int, mesh_path: Path, up: np.ndarray, yaw: float, xy: np.ndarray,
                cache: Path = DEFAULT_CACHE) -> SimObject:
    """Place a mesh on the table: its ``up`` axis (3,) turned onto +z, turned by ``yaw`` (rad) about z, its
    lowest point just above z = 0 at table position ``xy`` (2,), then let it settle. Returns the body."""
    mesh = trimesh.load(mesh_path, force="mesh", process=False)
    hull = mesh.convex_hull
    mass = float(np.clip(DENSITY * hull.volume, 0.05, 0.5))
    com = np.asarray(mesh.center_mass if mesh.is_watertight else hull.center_mass, float)
    collision = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(convex_decomposition(mesh_path, cache)),
                                        physicsClientId=client)
    visual = pb.createVisualShape(pb.GEOM_MESH, fileName=str(mesh_path), rgbaColor=[0.8, 0.5, 0.2, 1],
                                  physicsClientId=client)
    up = np.asarray(up, float) / np.linalg.norm(up)
    align, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up])
    R = Rotation.from_euler("z", yaw).as_matrix() @ align.as_matrix()
    lowest = float((mesh.vertices @ R.T)[:, 2].min())
    T_world_object = pose(R, np.array([xy[0], xy[1], 0.002 - lowest]))
    position, quaternion = to_pybullet(T_world_object)
    body = pb.createMultiBody(mass, collision, visual, position, quaternion,
                              baseInertialFramePosition=com.tolist(), physicsClientId=client)
    # no spinning friction of its own: the pads carry the grasp's torsional friction (sim.gripper)
    pb.changeDynamics(body, -1, lateralFriction=FRICTION, spinningFriction=0.0, physicsClientId=client)
    obj = SimObject(body, com, mass, mesh)
    settle(client, obj)
    return obj


def settle(client: int, obj: SimObject, max_steps: int = 480) -> None:
    """Step until the object is at rest (or max_steps): the pose the camera sees is the pose it keeps."""
    for step in range(max_steps):
        pb.stepSimulation(physicsClientId=client)
        if step > 24:
            v, w = pb.getBaseVelocity(obj.body, physicsClientId=client)
            if np.linalg.norm(v) < 1e-3 and np.linalg.norm(w) < 1e-2:
                return
