"""A simulated depth camera, as the dataset's views were made: 640 x 480, f = 525 px, Gaussian depth noise
sigma = 0.5 mm, 0.45-0.65 m from the object and 20-60 degrees above the table.

The optical frame follows the dataset: z forward, x right, y down. The cloud is back-projected from the
depth buffer into the world frame and keeps the object's pixels only (segmentation mask).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from sim.scene import pose


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics (pixels), clipping planes (m) and depth noise (m)."""

    width: int = 640
    height: int = 480
    f: float = 525.0
    near: float = 0.1
    far: float = 2.0
    noise: float = 0.0005

    def projection(self) -> list[float]:
        """OpenGL projection of this pinhole (vertical field of view from f)."""
        fov = math.degrees(2.0 * math.atan(0.5 * self.height / self.f))
        return pb.computeProjectionMatrixFOV(fov, self.width / self.height, self.near, self.far)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_camera (4, 4) of an optical frame at eye (3,) looking at target (3,), image rows downwards
    (x right, y down, z forward; world +z up)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return pose(np.stack([x, np.cross(z, x), z], axis=1), np.asarray(eye, float))


def sample_viewpoint(rng: np.random.Generator, target: np.ndarray, distance=(0.45, 0.65),
                     elevation_deg=(20.0, 60.0)) -> np.ndarray:
    """T_world_camera (4, 4) at a random distance (m), elevation above the table (deg) and azimuth around
    target (3,), looking at it."""
    r = rng.uniform(*distance)
    elevation = math.radians(rng.uniform(*elevation_deg))
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    eye = np.asarray(target, float) + r * np.array([math.cos(elevation) * math.cos(azimuth),
                                                    math.cos(elevation) * math.sin(azimuth),
                                                    math.sin(elevation)])
    return look_at(eye, target)


def render(client: int, T_world_camera: np.ndarray, model: CameraModel = CameraModel()
           ) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) metres along the optical axis, inf where nothing; segmentation (H, W) body ids)."""
    eye = T_world_camera[:3, 3]
    forward, down = T_world_camera[:3, 2], T_world_camera[:3, 1]
    view = pb.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), (-down).tolist())
    _, _, _, buffer, seg = pb.getCameraImage(model.width, model.height, view, model.projection(),
                                             renderer=pb.ER_TINY_RENDERER, physicsClientId=client)
    d = np.asarray(buffer, float).reshape(model.height, model.width)
    # OpenGL depth buffer -> metric depth along the optical axis
    depth = model.far * model.near / (model.far - (model.far - model.near) * d)
    depth[d >= 1.0] = np.inf
    return depth, np.asarray(seg, np.int64).reshape(model.height, model.width)


def depth_to_cloud(depth: np.ndarray, mask: np.ndarray, T_world_camera: np.ndarray,
                   model: CameraModel = CameraModel(), rng: np.random.Generator | None = None) -> np.ndarray:
    """World-frame points (N, 3) of the pixels in mask (H, W) with finite depth (H, W metres); Gaussian noise
    of model.noise metres is added along the depth when rng is given."""
    v, u = np.nonzero(mask & np.isfinite(depth))
    z = depth[v, u]
    if rng is not None:
        z = z + rng.normal(0.0, model.noise, len(z))
    # pixel centres; the principal point at the image centre
    x = (u + 0.5 - 0.5 * model.width) * z / model.f
    y = (v + 0.5 - 0.5 * model.height) * z / model.f
    points_camera = np.stack([x, y, z], axis=1)
    return points_camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


def capture(client: int, body: int, T_world_camera: np.ndarray, rng: np.random.Generator,
            model: CameraModel = CameraModel()) -> np.ndarray:
    """The noisy partial cloud (N, 3) of one body, world frame, as seen from T_world_camera."""
    depth, seg = render(client, T_world_camera, model)
    return depth_to_cloud(depth, seg == body, T_world_camera, model, rng)
