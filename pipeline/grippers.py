"""Parallel-jaw gripper models as data: stroke, finger and palm boxes in the grasp frame.

Grasp frame (API.md): origin at the grasp centre (midway between the finger contacts), x = approach (from the
gripper towards the object), y = closing (from one finger to the other), z = x × y. Metres.

The fingers and the palm are boxes, the usual collision model of a parallel-jaw hand. Dimensions:
- ``pg70``: Schunk PG 70 (the paper's gripper). 35 mm stroke per jaw (70 mm opening); housing collision box
  75 x 95 x 85 mm and 30 x 10 x 60 mm flat jaws, as in the Schunk ROS description (schunk_description/pg70).
- ``franka``: Franka Emika Hand. 80 mm maximum opening (40 mm per finger); fingers 54 mm long and about 20 mm
  wide; hand body about 204 x 63 mm with the finger base 58.4 mm from the flange (franka_description).
- ``wsg50``: Weiss Robotics WSG 50. 110 mm stroke (55 mm per finger); housing about 146 x 50 x 72 mm
  (datasheet); standard flat fingers about 20 mm wide and 60 mm long.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONVENTION = "origin = grasp centre, x = approach, y = closing"


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper; all lengths in metres.

    max_width: the widest opening between the finger pads (the stroke). finger_length: along x, from the
    palm face to the fingertip. finger_width: along z (the pad's breadth). finger_thickness: along y.
    pad_length: the contact pad at the tip along x; the contacts sit at its middle, so the tip reaches
    pad_length / 2 past the grasp centre. palm: (depth along x, width along y, height along z). clearance: how
    much wider than the object (per side) the fingers open before closing, within the stroke.
    """

    name: str
    max_width: float
    finger_length: float
    finger_width: float
    finger_thickness: float
    pad_length: float
    palm: tuple[float, float, float]
    clearance: float = 0.01

    @property
    def tip(self) -> float:
        """x of the fingertip in the grasp frame."""
        return 0.5 * self.pad_length

    def opening(self, width: np.ndarray) -> np.ndarray:
        """Pre-grasp opening (G,) for contact distances (G,): width + 2 clearance, capped by the stroke."""
        return np.minimum(np.asarray(width, float) + 2.0 * self.clearance, self.max_width)

    def boxes(self, opening: np.ndarray, sweep: float = 0.0, margin: float = 0.0) -> np.ndarray:
        """Axis-aligned boxes of palm and open fingers in the grasp frame, (G, 3, 2, 3): [palm, finger -y,
        finger +y] x [min corner, max corner] x xyz, for openings (G,).

        sweep: the boxes are extended back along -x by this distance, covering the straight approach from the
        pre-grasp pose. margin: every box is inflated by this much on each side (sensor noise, pose error).
        """
        opening = np.atleast_1d(np.asarray(opening, float))
        g = len(opening)
        x_palm_face = self.tip - self.finger_length
        depth, width, height = self.palm
        out = np.empty((g, 3, 2, 3))
        out[:, 0, 0] = (x_palm_face - depth - sweep, -0.5 * width, -0.5 * height)
        out[:, 0, 1] = (x_palm_face, 0.5 * width, 0.5 * height)
        half = 0.5 * opening
        for k, sign in ((1, -1.0), (2, 1.0)):
            inner, outer = sign * half, sign * (half + self.finger_thickness)
            out[:, k, 0, 0] = x_palm_face - sweep
            out[:, k, 1, 0] = self.tip
            out[:, k, 0, 1] = np.minimum(inner, outer)
            out[:, k, 1, 1] = np.maximum(inner, outer)
            out[:, k, 0, 2] = -0.5 * self.finger_width
            out[:, k, 1, 2] = 0.5 * self.finger_width
        out[:, :, 0] -= margin
        out[:, :, 1] += margin
        return out

    def to_dict(self) -> dict:
        """The API.md ``gripper`` object of a Result: name, stroke and convention, plus the hand's dimensions
        (metres) so that a viewer can draw it true to size: fingers (length along x from the palm face to the
        tip, width along z, thickness along y), the pad length, and the palm box (depth along x, width along
        y, height along z) behind the palm face, which lies at x = pad_length / 2 - finger_length."""
        depth, width, height = self.palm
        return {"name": self.name, "max_width": self.max_width, "convention": CONVENTION,
                "finger_length": self.finger_length, "finger_width": self.finger_width,
                "finger_thickness": self.finger_thickness, "pad_length": self.pad_length,
                "palm_depth": depth, "palm_width": width, "palm_height": height, "clearance": self.clearance}


GRIPPERS: dict[str, Gripper] = {
    "pg70": Gripper("pg70", max_width=0.070, finger_length=0.060, finger_width=0.030, finger_thickness=0.010,
                    pad_length=0.020, palm=(0.085, 0.095, 0.075)),
    "franka": Gripper("franka", max_width=0.080, finger_length=0.054, finger_width=0.020,
                      finger_thickness=0.012, pad_length=0.018, palm=(0.058, 0.204, 0.063)),
    "wsg50": Gripper("wsg50", max_width=0.110, finger_length=0.060, finger_width=0.020,
                     finger_thickness=0.012, pad_length=0.020, palm=(0.072, 0.146, 0.050)),
}
