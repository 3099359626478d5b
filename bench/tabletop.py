"""A view with its table left in, as a robot's cropped but unsegmented cloud shows it: the real table
(z = 0 in the view's world frame) within a radius of the object where the camera sees it, with depth noise
along the camera's rays. For scripts/table_check.py and the checks of pipeline.table.

Arrays: points (N, 3) metres, world frame (the view's).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def with_table(view, noise: float, rng: np.random.Generator, radius: float = 0.2,
               spacing: float = 0.002) -> np.ndarray:
    """The view's points (bench.dataset.View) and the real table's that its camera sees within ``radius``
    metres of the object, on a grid of ``spacing`` metres (grid points further than 3 mm from the object's
    shadow, its points cast along the camera's rays onto the table, and from its footprint), ``noise`` metres
    of depth noise along the rays."""
    camera, points = view.viewpoint, view.points
    centre = points.mean(axis=0)[:2]
    steps = np.arange(-radius, radius, spacing)
    grid = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2) + centre
    grid = grid[np.linalg.norm(grid - centre, axis=1) < radius]
    rays = points - camera
    shadow = camera[:2] + rays[:, :2] * (-camera[2] / rays[:, 2:3])  # where each ray meets z = 0
    hidden = np.vstack([shadow, points[:, :2]])
    table = np.c_[grid, np.zeros(len(grid))][cKDTree(hidden).query(grid)[0] > 0.003]
    sight = table - camera
    sight /= np.linalg.norm(sight, axis=1, keepdims=True)
    return np.vstack([points, table + rng.normal(0.0, noise, len(table))[:, None] * sight])
