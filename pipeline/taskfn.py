"""Task functions on a reference mesh (paper III-B): SE-kernel GP regression from a few labelled points.

f(x) = clip(k(x, X) (K + sigma^2 I)^-1 y, 0, 1),  k(x, x') = exp(-|x - x'|^2 / 2 l^2),  sigma^2 = 1e-4.
Zero prior mean: far from every labelled point f -> 0 (not graspable). Arrays are float64, metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from pipeline.errors import PipelineError

MAX_POINTS = 100
MAX_SURFACE_DISTANCE = 0.02  # metres: a labelled point further than this from the mesh was clicked in the air
NOISE_VARIANCE = 1e-4
# Two labelled points closer than this fraction of the length-scale whose values differ by CONFLICT_JUMP or
# more ask the function to jump where the kernel cannot (a double click, a slip): the fit rings around them.
# Careful annotations keep such jumps 0.85 length-scales apart or more (the dataset's tasks).
CONFLICT_DISTANCE = 0.25
CONFLICT_JUMP = 0.5


class TaskError(PipelineError):
    """A task definition that cannot be used; the message says what to fix. ``code`` is stable snake_case."""

    default_code = "invalid_task"


def default_lengthscale(vertices: np.ndarray) -> float:
    """Length-scale (metres) for an object: 8 % of its bounding-box diagonal, within [5 mm, 5 cm].

    vertices: (V, 3). A mug (diagonal ~0.15 m) gets 1.2 cm: a few clicks then cover a part such as the handle.
    """
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(vertices, float), axis=0)))
    return float(np.clip(0.08 * diagonal, 0.005, 0.05))


def se_kernel(a: np.ndarray, b: np.ndarray, lengthscale: float) -> np.ndarray:
    """Squared-exponential kernel matrix (len(a), len(b)) between point sets a (A, 3) and b (B, 3)."""
    centre = b.mean(axis=0)  # the expanded square distance below loses precision far from the origin
    a, b = a - centre, b - centre
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * lengthscale**2))


def validate_task(vertices: np.ndarray, points: np.ndarray, values: np.ndarray,
                  lengthscale: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """Checked (points (P, 3), values (P,), lengthscale) or TaskError.

    codes: invalid_task_points, too_many_task_points, point_off_surface, invalid_task_values,
    invalid_lengthscale, conflicting_task_points.
    """
    vertices = np.asarray(vertices, float)
    points = np.asarray(points, float)
    values = np.asarray(values, float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise TaskError(f"points must be a non-empty P x 3 list, got shape {points.shape}",
                        "invalid_task_points")
    if len(points) > MAX_POINTS:
        raise TaskError(f"{len(points)} points given; use at most {MAX_POINTS}", "too_many_task_points",
                        {"n_points": len(points), "max": MAX_POINTS})
    if not np.isfinite(points).all():
        index = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise TaskError(f"point {index} is not finite", "invalid_task_points", {"index": index})
    if values.shape != (len(points),):
        raise TaskError(f"give one value per point: {len(points)} points but values of shape {values.shape}",
                        "invalid_task_values")
    bad = ~(np.isfinite(values) & (values >= 0.0) & (values <= 1.0))
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        raise TaskError(f"value {index} is {values[index]}; values must lie in [0, 1]", "invalid_task_values",
                        {"index": index, "value": float(values[index])})
    distance, _ = cKDTree(vertices).query(points)
    far = distance > MAX_SURFACE_DISTANCE
    if far.any():
        index = int(np.flatnonzero(far)[0])
        raise TaskError(
            f"point {index} {points[index].round(4).tolist()} is {distance[index] * 100:.1f} cm from the "
            "surface; "
            f"each point must lie within {MAX_SURFACE_DISTANCE * 100:.0f} cm of it (object frame, metres)",
            "point_off_surface", {"index": index, "distance": float(distance[index])})
    if lengthscale is None:
        lengthscale = default_lengthscale(vertices)
    lengthscale = float(lengthscale)
    if not (np.isfinite(lengthscale) and lengthscale > 0.0):
        raise TaskError(f"lengthscale must be a positive number of metres, got {lengthscale}",
                        "invalid_lengthscale", {"lengthscale": lengthscale})
    check_conflicts(points, values, lengthscale)
    return points, values, lengthscale


def check_conflicts(points: np.ndarray, values: np.ndarray, lengthscale: float) -> None:
    """TaskError ``conflicting_task_points`` naming the closest pair of points (P, 3) less than
    CONFLICT_DISTANCE length-scales apart whose values (P,) differ by CONFLICT_JUMP or more."""
    near = cKDTree(points).query_pairs(CONFLICT_DISTANCE * lengthscale, output_type="ndarray")
    near = near[np.abs(values[near[:, 0]] - values[near[:, 1]]) >= CONFLICT_JUMP]
    if len(near) == 0:
        return
    apart = np.linalg.norm(points[near[:, 0]] - points[near[:, 1]], axis=1)
    i, j = (int(k) for k in near[np.argmin(apart)])
    raise TaskError(f"points {i} and {j} are {1000 * apart.min():.1f} mm apart but valued {values[i]:g} and "
                    f"{values[j]:g}: at a length-scale of {1000 * lengthscale:.0f} mm the function cannot "
                    f"change that fast; move them at least {1000 * CONFLICT_DISTANCE * lengthscale:.0f} mm "
                    "apart, drop one, or give a smaller lengthscale", "conflicting_task_points",
                    {"indices": [i, j], "distance": float(apart.min()), "lengthscale": lengthscale})


def task_function(vertices: np.ndarray, points: np.ndarray, values: np.ndarray,
                  lengthscale: float | None = None) -> np.ndarray:
    """The task function at every vertex, (V,) in [0, 1].

    vertices: (V, 3) mesh vertices (object frame, metres); points: (P, 3) labelled points, 1 <= P <= 100, each
    within 2 cm of a vertex; values: (P,) labels in [0, 1]; lengthscale: metres (default:
    default_lengthscale). Raises TaskError.
    """
    points, values, ell = validate_task(vertices, points, values, lengthscale)
    K = se_kernel(points, points, ell) + NOISE_VARIANCE * np.eye(len(points))
    alpha = np.linalg.solve(K, values)
    vertices = np.asarray(vertices, float)
    out = np.empty(len(vertices))
    for start in range(0, len(vertices), 20_000):  # bounded memory for large meshes
        chunk = vertices[start:start + 20_000]
        out[start:start + 20_000] = se_kernel(chunk, points, ell) @ alpha
    return np.clip(out, 0.0, 1.0)
