"""Collision tests of a parallel-jaw gripper's palm and open fingers (boxes in the grasp frame, see
``pipeline.grippers``) against points and a support plane, vectorised over poses. Metres."""

from __future__ import annotations

import numpy as np

from pipeline.grippers import Gripper


def below_plane(rotations: np.ndarray, centres: np.ndarray, boxes: np.ndarray, plane: np.ndarray,
                margin: float) -> np.ndarray:
    """(G,) True where a corner of a gripper box lies below ``margin`` above the plane [nx, ny, nz, d] (n up).

    rotations: (G, 3, 3); centres: (G, 3); boxes: (G, B, 2, 3) in the grasp frame. A box's lowest corner
    takes, per axis, whichever of its min or max coordinate lowers the height along m = R^T n.
    """
    norm = np.linalg.norm(plane[:3])
    n, d = plane[:3] / norm, plane[3] / norm
    m = np.einsum("gij,i->gj", rotations, n)[:, None]  # (G, 1, 3)
    lowest = np.minimum(boxes[:, :, 0] * m, boxes[:, :, 1] * m).sum(axis=2)  # (G, B)
    return (centres @ n + d + lowest.min(axis=1)) < margin


def blocked_pairs(centres: np.ndarray, closing: np.ndarray, openings: np.ndarray, gripper: Gripper,
                  obstacles: np.ndarray, margin: float) -> np.ndarray:
    """(P,) True for contact pairs whose fingers hit an obstacle point (K, 3) at every approach angle.

    Whatever the angle about the closing axis (P, 3), each finger box contains the cylinder of radius
    min(tip, finger_width / 2) about that axis through the finger's slab, so one test per pair rules out all
    its angles. centres: (P, 3); openings: (P,).
    """
    if len(obstacles) == 0:
        return np.zeros(len(centres), bool)
    half = 0.5 * openings[:, None]
    rho = min(gripper.tip, 0.5 * gripper.finger_width) + margin
    d = obstacles[None] - centres[:, None]  # (P, K, 3)
    y = np.abs(np.einsum("pki,pi->pk", d, closing))
    radial2 = np.einsum("pki,pki->pk", d, d) - y * y
    slab = (y >= half - margin) & (y <= half + gripper.finger_thickness + margin)
    return (slab & (radial2 <= rho * rho)).any(axis=1)


def table_free(rotations_of, centres: np.ndarray, boxes: np.ndarray, plane: np.ndarray | None,
               margin: float, n_angles: int, chunk: int = 1024) -> np.ndarray:
    """(P, A) True where the pose of pair p at angle a stays above the support plane (all True without one).

    rotations_of(slice) -> (Pc, A, 3, 3) rotations of those pairs; centres: (P, 3); boxes: (P, B, 2, 3).
    """
    free = np.ones((len(centres), n_angles), bool)
    if plane is None:
        return free
    for start in range(0, len(centres), chunk):
        sl = slice(start, start + chunk)
        rot = rotations_of(sl)
        n = len(rot)
        low = below_plane(rot.reshape(-1, 3, 3), np.repeat(centres[sl], n_angles, axis=0),
                          np.repeat(boxes[sl], n_angles, axis=0), plane, margin)
        free[sl] = ~low.reshape(n, n_angles)
    return free


def hits_points(rotations: np.ndarray, centres: np.ndarray, boxes: np.ndarray,
                obstacles: np.ndarray) -> np.ndarray:
    """(G,) True where any obstacle point (K, 3) lies inside a gripper box (G, B, 2, 3) of its pose.

    rotations: (G, 3, 3); centres: (G, 3). The points' grasp-frame coordinates are three (K, 3) x (3, G)
    products (float32: micrometre precision at these sizes, half the memory traffic).
    """
    hit = np.zeros(len(centres), bool)
    if len(obstacles) == 0 or len(centres) == 0:
        return hit
    points = np.asarray(obstacles, np.float32)
    axes = rotations.astype(np.float32)
    offsets = np.einsum("gi,gia->ga", centres, rotations).astype(np.float32)  # centre in the grasp frame
    local = [points @ axes[:, :, a].T - offsets[:, a] for a in range(3)]  # 3 x (K, G)
    lo, hi = boxes[:, :, 0].astype(np.float32), boxes[:, :, 1].astype(np.float32)
    for b in range(boxes.shape[1]):
        inside = (local[1] >= lo[:, b, 1]) & (local[1] <= hi[:, b, 1])
        for a in (0, 2):
            inside &= local[a] >= lo[:, b, a]
            inside &= local[a] <= hi[:, b, a]
        hit |= inside.any(axis=0)
    return hit
