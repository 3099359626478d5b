"""Parallel-jaw gripper glyphs: line segments at a grasp pose of the API's Result, true to the hand's size.

API.md's grasp frame: origin at the grasp centre (midway between the finger contacts), x = approach (from
the gripper towards the object), y = closing (one finger to the other), z = x cross y. The glyph is the hand
as the Result's ``gripper`` describes it: two fingers closed on the contacts (+-width/2 along y) from the palm
face to the fingertip, a bar at each fingertip as broad as the finger pad (along z), the palm's outline in
the x-y plane behind the palm face, and a tick along +z from the back of the palm, half the palm's height,
marking the hand's roll.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from client.models import Grasp
from web.colormap import viridis

SEGMENTS = 9  # per grasp: 2 fingers, 2 fingertip bars, 4 palm edges, the roll tick
LABEL_SEGMENT = 8  # the roll tick: its end, behind the palm, is where a label hides no surface
FRONT = 5  # the first segments of a glyph (fingers, pads, palm face): enough for the grasps not selected
_PG70 = {
    "max_width": 0.070,
    "finger_length": 0.060,
    "finger_width": 0.030,
    "pad_length": 0.020,
    "palm_depth": 0.085,
    "palm_width": 0.095,
    "palm_height": 0.075,
}


@dataclass(frozen=True)
class HandShape:
    """What a glyph needs of a gripper, metres. finger_length: along x from the palm face to the fingertip;
    tip: x of the fingertip in the grasp frame (the contacts sit mid-pad: half the pad length); finger_width:
    the pad's breadth along z; palm: depth along x, width along y, height along z."""

    finger_length: float
    tip: float
    finger_width: float
    palm_depth: float
    palm_width: float
    palm_height: float

    @classmethod
    def from_gripper(cls, gripper: dict) -> HandShape:
        """The shape of an API Result's ``gripper``. A Result stored before the service reported the hand's
        dimensions names only max_width: the PG-70's proportions scaled to that opening stand in."""
        dims = (
            gripper
            if "finger_length" in gripper
            else {k: v * float(gripper["max_width"]) / _PG70["max_width"] for k, v in _PG70.items()}
        )
        return cls(
            float(dims["finger_length"]),
            0.5 * float(dims["pad_length"]),
            float(dims["finger_width"]),
            float(dims["palm_depth"]),
            float(dims["palm_width"]),
            float(dims["palm_height"]),
        )

    def local_segments(self, width: float) -> np.ndarray:
        """The glyph in the grasp frame, (SEGMENTS, 2, 3), for fingers closed to width (metres)."""
        h, pad = 0.5 * float(width), 0.5 * self.finger_width
        face = self.tip - self.finger_length
        back = face - self.palm_depth
        w = 0.5 * self.palm_width
        return np.array(
            [
                [[face, -h, 0.0], [self.tip, -h, 0.0]],  # finger at the first contact
                [[face, h, 0.0], [self.tip, h, 0.0]],  # finger at the second contact
                [[self.tip, -h, -pad], [self.tip, -h, pad]],  # fingertip pads, their breadth along z
                [[self.tip, h, -pad], [self.tip, h, pad]],
                [[face, -w, 0.0], [face, w, 0.0]],  # palm outline: face, back, sides
                [[back, -w, 0.0], [back, w, 0.0]],
                [[face, -w, 0.0], [back, -w, 0.0]],
                [[face, w, 0.0], [back, w, 0.0]],
                [[back, 0.0, 0.0], [back, 0.0, 0.5 * self.palm_height]],  # roll tick along +z
            ]
        )


def gripper_segments(
    position: np.ndarray, rotation: np.ndarray, width: float, shape: HandShape
) -> np.ndarray:
    """Line segments (SEGMENTS, 2, 3), metres, in the grasp's (cloud) frame, for one grasp.

    position: (3,) grasp centre. rotation: (3, 3), columns = approach, closing, approach x closing.
    width: metres between the contacts. shape: the gripper's dimensions.
    """
    p = np.asarray(position, dtype=np.float64)
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ValueError(f"a grasp needs a (3,) position and a (3, 3) rotation, got {p.shape} and {R.shape}")
    return p + shape.local_segments(width) @ R.T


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
    grasps: Sequence[Grasp], shape: HandShape, selected: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """All glyphs of a Result at once: segments (SEGMENTS G, 2, 3) and per-endpoint colours (same shape,
    uint8). The selected grasp (index into grasps) is drawn in red so stepping through the list stands out.
    """
    if not grasps:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), dtype=np.uint8)
    segs = np.concatenate([gripper_segments(g.position, g.rotation, g.width, shape) for g in grasps])
    colors = np.repeat(score_colors([g.score for g in grasps]), SEGMENTS, axis=0)
    if selected is not None:
        colors[SEGMENTS * selected : SEGMENTS * (selected + 1)] = (230, 30, 30)
    return segs, np.repeat(colors[:, None, :], 2, axis=1)
