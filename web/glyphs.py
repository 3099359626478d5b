"""Parallel-jaw gripper glyphs: line segments drawn at a grasp pose of the API's Result.

API.md's grasp frame: origin at the grasp centre (midway between the finger contacts), x = approach (from the
gripper towards the object), y = closing (one finger to the other), z = x cross y. The glyph is two fingers at
+-width/2 along y reaching from the palm to just past the contacts, the palm bar joining them, and a stem
behind the palm along -x, so the approach reads at a glance.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from client.models import Grasp
from web.colormap import viridis


def gripper_segments(
    position: np.ndarray,
    rotation: np.ndarray,
    width: float,
    finger_length: float,
    tip_overshoot: float = 0.25,
) -> np.ndarray:
    """Line segments (5, 2, 3), metres, in the grasp's (cloud) frame, for one grasp.

    position: (3,) grasp centre. rotation: (3, 3), columns = approach, closing, approach x closing.
    width: metres between the contacts. finger_length: metres from the palm to the contact line (the stem
    behind the palm is as long). tip_overshoot: fraction of finger_length the fingers reach past the contacts.
    Segments: left finger, right finger, palm, stem, and a short tick along z marking the hand's roll.
    """
    p = np.asarray(position, dtype=np.float64)
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ValueError(f"a grasp needs a (3,) position and a (3, 3) rotation, got {p.shape} and {R.shape}")
    x, y, z = R[:, 0], R[:, 1], R[:, 2]
    half, tip = 0.5 * float(width), tip_overshoot * finger_length
    palm_left = p - finger_length * x - half * y
    palm_right = p - finger_length * x + half * y
    palm_mid = p - finger_length * x
    stem_end = palm_mid - finger_length * x
    return np.stack(
        [
            [palm_left, p - half * y + tip * x],
            [palm_right, p + half * y + tip * x],
            [palm_left, palm_right],
            [palm_mid, stem_end],
            [stem_end, stem_end + 0.3 * finger_length * z],
        ]
    )


def score_colors(scores: Sequence[float]) -> np.ndarray:
    """Glyph colours (G, 3) uint8 by score relative to the best: the dark end of viridis for the best, its
    green for the weakest (the bright yellow end would vanish on the viewer's white background)."""
    s = np.asarray(scores, dtype=np.float64)
    if s.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    top = float(s.max())
    relative = s / top if top > 0 else np.ones_like(s)
    return viridis(0.75 * (1.0 - relative))


def grasps_segments(
    grasps: Sequence[Grasp], finger_length: float, selected: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """All glyphs of a Result at once: segments (5G, 2, 3) and per-endpoint colours (5G, 2, 3) uint8.

    The selected grasp (index into grasps) is drawn in red so stepping through the list stands out.
    """
    if not grasps:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), dtype=np.uint8)
    segs = np.concatenate([gripper_segments(g.position, g.rotation, g.width, finger_length) for g in grasps])
    colors = np.repeat(score_colors([g.score for g in grasps]), 5, axis=0)
    if selected is not None:
        colors[5 * selected : 5 * selected + 5] = (230, 30, 30)
    return segs, np.repeat(colors[:, None, :], 2, axis=1)


def finger_length_for(gripper: dict) -> float:
    """Glyph finger length (metres) for an API Result's gripper: half its maximum opening, the proportions
    of the PG-70, Franka hand and WSG-50 (the API gives the opening, not the finger size)."""
    return 0.5 * float(gripper["max_width"])
