"""Where the camera was, for a single-view cloud sent without its viewpoint.

A depth camera sees every point of its view unoccluded, so the camera lies where the cloud looks most
visible: the viewpoint is the position above the table from which hidden-point removal (Katz et al., 2007,
open3d's ``hidden_point_removal``) keeps the most points, searched on a sphere about the cloud, coarse to
fine. From below, a single view's shell is as visible as from the front (its inner side faces the back), so
only positions above the support plane are tried: the table hides everything under it. The distance is not
measured (a view's perspective says little about it); the estimate is placed at ``DISTANCE``, or further for
a large object, as cameras look at tabletop objects. Measured (README, "Without the camera's position"):
the estimate's direction is a median 9.4 deg off the camera's over the dataset's views, and the class
transfer and the grasps are then as good as with the true camera.

Arrays: points (N, 3) metres in the cloud frame; plane (4,) [nx, ny, nz, d] with a unit normal pointing up.
"""

from __future__ import annotations

import numpy as np

DISTANCE = 0.6  # metres from the cloud's centre, at least DIAMETERS cloud diameters
DIAMETERS = 3.0
N_POINTS = 400  # points the visibility is counted on (a thinned copy of the cloud)
N_COARSE = 120  # directions on the upper half sphere in the first pass
REFINE = ((12.0, 24), (4.0, 24))  # (cone half-angle in degrees, directions) of each refining pass
RADIUS_FACTOR = 100.0  # hidden-point removal's flipping radius, in camera-to-point distances


def fibonacci_cap(n: int, depth: float) -> np.ndarray:
    """n unit vectors (n, 3) spread evenly (a Fibonacci lattice) over the cap of the sphere about +z down to
    z = 1 - depth (depth 2: the whole sphere)."""
    i = np.arange(n) + 0.5
    z = 1.0 - depth * i / n  # uniform in area over the cap
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n unit vectors (n, 3) spread evenly over the sphere."""
    return fibonacci_cap(n, 2.0)


def visible_fraction(cloud, camera: np.ndarray) -> float:
    """Share of an open3d cloud's points that hidden-point removal keeps from camera (3,)."""
    points = np.asarray(cloud.points)
    reach = float(np.linalg.norm(points - camera, axis=1).max())
    _, kept = cloud.hidden_point_removal(camera, RADIUS_FACTOR * reach)
    return len(kept) / len(points)


def estimate_viewpoint(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """The camera position (3,) of a single-view cloud (N, 3) resting on the support plane (4,)."""
    import open3d as o3d

    from pipeline.cloud_clean import scene_frame
    from pipeline.voxels import voxel_downsample, voxel_for_count

    # searched in the scene's frame (the table's normal up), so the estimate turns with the scene, whatever
    # the robot's axes
    frame = scene_frame(np.asarray(points, float), plane, None)
    points = frame.to_canonical(np.asarray(points, float))
    if len(points) > N_POINTS:
        points = points[voxel_downsample(points, voxel_for_count(points, N_POINTS))]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    centre = points.mean(axis=0)
    distance = max(DISTANCE, DIAMETERS * float(np.linalg.norm(np.ptp(points, axis=0))))

    def best_of(directions: np.ndarray) -> np.ndarray:
        directions = directions[directions[:, 2] >= 0.0]  # above the table (module docstring)
        seen = [visible_fraction(cloud, centre + distance * d) for d in directions]
        return directions[int(np.argmax(seen))]

    direction = best_of(fibonacci_sphere(2 * N_COARSE))
    for half_angle, count in REFINE:
        direction = best_of(np.vstack([direction, cone(direction, half_angle, count)]))
    return frame.from_canonical((centre + distance * direction)[None])[0]


def cone(axis: np.ndarray, half_angle_deg: float, n: int) -> np.ndarray:
    """n unit vectors (n, 3) spread over the cap of half_angle_deg about the unit axis (3,)."""
    local = fibonacci_cap(n, 1.0 - np.cos(np.radians(half_angle_deg)))
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return local @ np.stack([e1, e2, axis])
