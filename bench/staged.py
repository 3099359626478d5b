"""A procedural object alone on an invisible table, seen by the simulated depth camera (sim.camera).

``place`` draws its pose, ``Stage`` keeps a PyBullet world with just the object drawn while views are taken
(first the random ones, later any an answer suggests), ``place_and_render`` does both for n views.
Arrays: T_world_object, T_world_camera (4, 4); points (N, 3) metres, world frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def place(rng: np.random.Generator) -> np.ndarray:
    """T_world_object (4, 4): a random yaw, within 5 cm of the origin, on the table."""
    from scipy.spatial.transform import Rotation

    from sim.scene import pose

    yaw = rng.uniform(0.0, 2.0 * np.pi)
    r, phi = 0.05 * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
    return pose(Rotation.from_euler("z", yaw).as_matrix(), np.array([r * np.cos(phi), r * np.sin(phi), 0.0]))


class Stage:
    """The instance's mesh drawn at T_world_object in its own PyBullet world (a context manager): only the
    object is drawn, the camera keeps its pixels by segmentation, the table needs no shape."""

    def __init__(self, instance, T_world_object: np.ndarray, folder: Path) -> None:
        self.instance, self.T_world_object, self.folder = instance, T_world_object, Path(folder)
        V = np.asarray(instance.mesh.vertices) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
        self.centre = 0.5 * (V.min(0) + V.max(0))

    def __enter__(self) -> Stage:
        import pybullet as pb

        from sim.scene import to_pybullet

        path = self.folder / f"{self.instance.name}.obj"
        self.instance.mesh.export(path)
        self.client = pb.connect(pb.DIRECT)
        visual = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path), physicsClientId=self.client)
        position, quaternion = to_pybullet(self.T_world_object)
        self.body = pb.createMultiBody(0.0, -1, visual, position, quaternion, physicsClientId=self.client)
        return self

    def __exit__(self, *exc) -> None:
        import pybullet as pb

        pb.disconnect(physicsClientId=self.client)

    def random_view(self, rng: np.random.Generator, elevation: tuple[float, float]) -> tuple:
        """(T_world_camera, noisy points) from a random camera ``elevation`` degrees above the table."""
        from sim.camera import sample_viewpoint

        T_world_camera = sample_viewpoint(rng, self.centre, elevation_deg=elevation)
        return T_world_camera, self.capture(T_world_camera, rng)

    def view_from(self, eye: np.ndarray, rng: np.random.Generator) -> tuple:
        """(T_world_camera, noisy points) from a camera at eye (3,), aimed at the object's centre."""
        from sim.camera import look_at

        T_world_camera = look_at(np.asarray(eye, float), self.centre)
        return T_world_camera, self.capture(T_world_camera, rng)

    def capture(self, T_world_camera: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        from sim.camera import capture

        return capture(self.client, self.body, T_world_camera, rng)


def place_and_render(instance, rng: np.random.Generator, n_views: int, folder: Path,
                     elevation: tuple[float, float] = (20.0, 60.0)) -> tuple:
    """Put the instance on the table (place) and render n_views noisy partial clouds from cameras
    ``elevation`` degrees above the table. Returns (T_world_object, [(T_world_camera, points)])."""
    T_world_object = place(rng)
    with Stage(instance, T_world_object, folder) as stage:
        return T_world_object, [stage.random_view(rng, elevation) for _ in range(n_views)]
