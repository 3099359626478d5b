"""Where to look from next when the task's part was out of sight.

A wrist camera can move: when a plan fails because the part the task needs lies on surface the camera did not
see (a mug's handle behind its body), the answer suggests a camera position that faces that part. The part's
outward direction is the task-weighted mean normal of its unseen reconstruction vertices: the transfer put
the reference's part there, and a camera along that normal sees it head on. The suggestion keeps the present
camera's distance to the part and does not drop below its elevation (a low view bounds the depth worst).

Arrays: vertices (M, 3) and normals (M, 3) of the reconstruction, metres, in the cloud's frame; camera (3,)
and up (3,) in that frame.
"""

from __future__ import annotations

import numpy as np

# degrees above the table a suggested camera keeps to: the table hides what is below, straight down no side
ELEVATION_RANGE = (10.0, 75.0)
# degrees: a suggestion that turns the camera less than this about the part is no new view
MIN_TURN = 30.0


def suggest_viewpoint(vertices: np.ndarray, normals: np.ndarray, g: np.ndarray, part: np.ndarray,
                      seen: np.ndarray, camera: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """A camera position (3,) facing the unseen vertices of ``part`` (M,) bool, weighted by the task value g
    (M,); seen (M,) bool marks vertices backed by observed points. None when no vertex of the part is unseen,
    the part has no outward direction, or the new view would be within MIN_TURN degrees of the present one."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    camera = np.asarray(camera, float)
    hidden = part & ~seen
    weight = np.where(hidden, np.clip(g, 0.0, None), 0.0)
    if weight.sum() <= 0:
        return None
    target = weight @ vertices / weight.sum()
    outward = weight @ normals
    if np.linalg.norm(outward) < 1e-9 * weight.sum():
        return None
    outward /= np.linalg.norm(outward)
    to_camera = camera - target
    distance = float(np.linalg.norm(to_camera))
    # a part facing up (a cap seen from too low) is looked at from the camera's own side, only higher
    azimuth = outward if np.linalg.norm(np.cross(outward, up)) > 0.25 else to_camera
    direction = _at_elevation(azimuth, up, max(_elevation(to_camera, up), _elevation(outward, up)))
    if direction is None:
        return None
    turn = np.degrees(np.arccos(np.clip(direction @ to_camera / distance, -1.0, 1.0)))
    return target + distance * direction if turn >= MIN_TURN else None


def _elevation(vector: np.ndarray, up: np.ndarray) -> float:
    """Degrees of vector (3,) above the plane normal to up (3,, unit)."""
    return float(np.degrees(np.arcsin(np.clip(vector @ up / np.linalg.norm(vector), -1.0, 1.0))))


def _at_elevation(vector: np.ndarray, up: np.ndarray, elevation: float) -> np.ndarray | None:
    """The unit vector with vector's azimuth about up and ``elevation`` degrees (clipped to ELEVATION_RANGE);
    None when vector points straight up or down (no azimuth)."""
    horizontal = vector - (vector @ up) * up
    if np.linalg.norm(horizontal) < 1e-6:
        return None
    angle = np.radians(np.clip(elevation, *ELEVATION_RANGE))
    return np.cos(angle) * horizontal / np.linalg.norm(horizontal) + np.sin(angle) * up
