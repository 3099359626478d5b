"""Where to look from next when the task's part was out of sight.

A wrist camera can move: when a plan fails because the part the task needs lies on surface the camera did not
see (a mug's handle behind its body), the answer suggests a camera position that faces that part: on the line
from the object's centre through the task-weighted centroid of the part's unseen vertices (a handle sticks out
sideways, a cap upwards, the far side of a body lies beyond the centre), turned OBLIQUE degrees towards the
present camera. The suggestion keeps the present camera's distance to the part and does not drop below its
elevation (a low view bounds the depth worst).

Arrays: vertices (M, 3) of a surface of the object (the reconstruction, or the posed reference), metres, in
the cloud's frame; camera (3,) and up (3,) in that frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# degrees above the table a suggested camera keeps to: the table hides what is below, straight down no side
ELEVATION_RANGE = (10.0, 75.0)
# degrees: a suggestion that turns the camera less than this about the part is no new view
MIN_TURN = 30.0
# degrees: the new view looks at a sideways part this far off its outward line, from the present camera's
# side. Head on, a handle is seen edge-on, its loop and the body behind it hidden; at an angle both its side
# face and the body show (the alignment needs the body, the grasp closes on the side faces).
OBLIQUE = 35.0
ARC_STEP = 10.0  # degrees between the turns turn_arc tries
FULL_TURN = (-180.0, 180.0)


def suggest_viewpoint(vertices: np.ndarray, g: np.ndarray, part: np.ndarray, seen: np.ndarray,
                      camera: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """A camera position (3,) facing the unseen vertices of ``part`` (M,) bool, weighted by the task value g
    (M,); seen (M,) bool marks vertices backed by observed points. None when no vertex of the part is unseen,
    the part sits at the object's centre, or the new view would be within MIN_TURN degrees of the present
    one."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    camera = np.asarray(camera, float)
    hidden = part & ~seen
    weight = np.where(hidden, np.clip(g, 0.0, None), 0.0)
    if weight.sum() <= 0:
        return None
    target = weight @ vertices / weight.sum()
    outward = target - 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    if np.linalg.norm(outward) < 1e-6:
        return None
    outward /= np.linalg.norm(outward)
    to_camera = camera - target
    distance = float(np.linalg.norm(to_camera))
    # a part facing up (a cap seen from too low) is looked at from the camera's own side, only higher
    sideways = np.linalg.norm(np.cross(outward, up)) > 0.25
    azimuth = _towards(outward, to_camera, up, OBLIQUE) if sideways else to_camera
    direction = _at_elevation(azimuth, up, max(_elevation(to_camera, up), _elevation(outward, up)))
    if direction is None:
        return None
    turn = np.degrees(np.arccos(np.clip(direction @ to_camera / distance, -1.0, 1.0)))
    return target + distance * direction if turn >= MIN_TURN else None


def arc_middle_turn(points: np.ndarray, centre: np.ndarray, up: np.ndarray,
                    holds: Callable[[np.ndarray], bool]) -> float:
    """Degrees about the vertical line through centre (3,) (up (3,), unit) that take points (K, 3) to the
    middle of the arc of turns, through 0, for which ``holds`` (a predicate on turned points) stays true: a
    handle behind the body may be anywhere its view would still hide it (holds: out of sight), a pose
    anywhere the view is still explained as well. The middle is the best guess, not wherever the search's
    start left it. 0 when it does not hold at 0, or holds at every turn (nothing to tell the turns apart)."""
    return arc_middle(turn_arc(points, centre, up, holds))


def arc_middle(arc: tuple[float, float] | None) -> float:
    """The middle (degrees) of a turn_arc: 0 for none, or for the full turn (nothing to tell turns apart)."""
    return 0.0 if arc is None or arc == FULL_TURN else 0.5 * (arc[0] + arc[1])


def turn_arc(points: np.ndarray, centre: np.ndarray, up: np.ndarray,
             holds: Callable[[np.ndarray], bool]) -> tuple[float, float] | None:
    """The arc of turns (lowest, highest) in degrees, through 0 and in steps of ARC_STEP, about the vertical
    line through centre (3,) (up (3,), unit) for which ``holds`` stays true of the turned points (K, 3);
    None when it does not hold at 0, FULL_TURN when it holds at every turn."""
    def holds_at(degrees: float) -> bool:
        return holds(centre + turned(points - centre, up, degrees))

    if not holds_at(0.0):
        return None
    steps = int(180 / ARC_STEP)
    ends = []
    for sign in (1.0, -1.0):
        k = 0
        while k < steps and holds_at(sign * (k + 1) * ARC_STEP):
            k += 1
        ends.append(k)
    return FULL_TURN if ends == [steps, steps] else (-ends[1] * ARC_STEP, ends[0] * ARC_STEP)


def turned(vectors: np.ndarray, up: np.ndarray, degrees: float) -> np.ndarray:
    """Vectors (..., 3) turned anticlockwise about the unit axis up (3,) by ``degrees`` (Rodrigues)."""
    angle = np.radians(degrees)
    cos, sin = np.cos(angle), np.sin(angle)
    return vectors * cos + np.cross(up, vectors) * sin + np.multiply.outer(vectors @ up, up) * (1 - cos)


def _towards(vector: np.ndarray, other: np.ndarray, up: np.ndarray, degrees: float) -> np.ndarray:
    """vector (3,) turned about up (3,, unit) by ``degrees`` towards other's azimuth (anticlockwise when other
    is exactly opposite), never past it."""
    h, o = vector - (vector @ up) * up, other - (other @ up) * up
    between = np.degrees(np.arctan2(np.cross(h, o) @ up, h @ o))
    return turned(vector, up, np.sign(between or 1.0) * min(degrees, abs(between)))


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
