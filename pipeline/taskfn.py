"""Task functions on a reference mesh (paper III-B): SE-kernel GP regression from a few labelled points.

f(x) = clip(k(x, X) (K + sigma^2 I)^-1 y, 0, 1),  k(x, x') = exp(-|x - x'|^2 / 2 l^2),  sigma^2 = 1e-4.
Zero prior mean: far from every labelled point f -> 0 (not graspable). Arrays are float64, metres.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from pipeline.cloud import point_spacing
from pipeline.errors import PipelineError
from pipeline.meshmap import closest_point_on_triangles

MAX_POINTS = 100
MAX_SURFACE_DISTANCE = 0.02  # metres: a labelled point further than this from the mesh was clicked in the air
NOISE_VARIANCE = 1e-4
# The function is stored at the vertices: with a length-scale below the mesh's vertex spacing (point_spacing)
# a painted value reaches its nearest vertex only (a vertex one spacing away gets exp(-1/2) of it at the
# bound, then it falls fast), and the function is zero between the painted points. Beyond
# MAX_LENGTHSCALE_DIAGONALS bounding-box diagonals the kernel is 1 to within 1 - exp(-1/2e4) = 5e-5 (less
# than NOISE_VARIANCE) across the whole object: the function is one constant everywhere, whatever the points.
# Further out l^2 overflows past 1e154 (OverflowError), and below 1e-154 it underflows to 0 (NaN values).
MAX_LENGTHSCALE_DIAGONALS = 100.0
# Two labelled points closer than this fraction of the length-scale whose values differ by CONFLICT_JUMP or
# more ask the function to jump where the kernel cannot (a double click, a slip): the fit rings around them.
# Careful annotations keep such jumps 0.85 length-scales apart or more (the dataset's tasks).
CONFLICT_DISTANCE = 0.25
CONFLICT_JUMP = 0.5


class TaskError(PipelineError):
    """A task definition that cannot be used; the message says what to fix. ``code`` is stable snake_case."""

    default_code = "invalid_task"


def default_lengthscale(vertices: np.ndarray, spacing: float | None = None) -> float:
    """Length-scale (metres) for an object: 8 % of its bounding-box diagonal, within [5 mm, 5 cm], and at
    least the mesh's vertex spacing (so that the vertices carry the function, see point_spacing).

    vertices: (V, 3); spacing: point_spacing(vertices) when already known. A mug (diagonal ~0.15 m) gets
    1.2 cm: a few clicks then cover a part such as the handle. Only coarse meshes (a 10 cm tetrahedron, its
    vertices 10 cm apart) get their spacing instead.
    """
    vertices = np.asarray(vertices, float)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    spacing = point_spacing(vertices) if spacing is None else spacing
    return max(float(np.clip(0.08 * diagonal, 0.005, 0.05)), spacing)


def surface_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                     upper: np.ndarray | float = np.inf) -> np.ndarray:
    """(P,) distance (metres) from each point (P, 3) to the closest point of the triangles faces (F, 3) over
    vertices (V, 3), where that distance is at most upper (scalar or (P,)); inf where it is more.

    Triangles are prefiltered by a KD-tree on their centroids (a triangle within d of p has its centroid
    within d + the triangle's radius about its centroid), so a point costs the triangles near it, not all F.
    """
    vertices = np.asarray(vertices, float)
    points = np.asarray(points, float).reshape(-1, 3)
    upper = np.broadcast_to(np.asarray(upper, float), (len(points),))
    out = np.full(len(points), np.inf)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(points) == 0:
        return out
    triangles = vertices[faces]
    centre = triangles.mean(axis=1)
    radius = np.linalg.norm(triangles - centre[:, None], axis=2).max(axis=1)
    tree, reach = cKDTree(centre), float(radius.max())
    near = [np.asarray(tree.query_ball_point(p, u + reach), np.int64) if np.isfinite(u)
            else np.arange(len(faces)) for p, u in zip(points, upper, strict=True)]
    point = np.repeat(np.arange(len(points)), [len(n) for n in near])  # (point, triangle) pairs
    face = np.concatenate(near)
    t = triangles[face]
    bary = closest_point_on_triangles(points[point], t[:, 0], t[:, 1], t[:, 2])
    d = np.linalg.norm(np.einsum("qk,qki->qi", bary, t) - points[point], axis=1)
    d[~np.isfinite(d) | (d > upper[point])] = np.inf  # a degenerate triangle's vertices are in its neighbours
    np.minimum.at(out, point, d)
    return out


def se_kernel(a: np.ndarray, b: np.ndarray, lengthscale: float) -> np.ndarray:
    """Squared-exponential kernel matrix (len(a), len(b)) between point sets a (A, 3) and b (B, 3)."""
    centre = b.mean(axis=0)  # the expanded square distance below loses precision far from the origin
    a, b = a - centre, b - centre
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * np.square(np.float64(lengthscale))))  # inf, not OverflowError


def validate_task(vertices: np.ndarray, points: np.ndarray, values: np.ndarray, lengthscale: float | None,
                  faces: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Checked (points (P, 3), values (P,), lengthscale) or TaskError.

    faces: (F, 3) the mesh's triangles: a point's distance to the surface is then to the closest point on
    them; without faces, to the nearest vertex (an upper bound, too strict on meshes with big triangles).
    lengthscale: None for default_lengthscale; else between point_spacing and MAX_LENGTHSCALE_DIAGONALS
    bounding-box diagonals.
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
    check_on_surface(vertices, faces, points)
    lengthscale = check_lengthscale(vertices, lengthscale)
    check_conflicts(points, values, lengthscale)
    return points, values, lengthscale


def check_on_surface(vertices: np.ndarray, faces: np.ndarray | None, points: np.ndarray) -> None:
    """TaskError ``point_off_surface`` naming the first point (P, 3) further than MAX_SURFACE_DISTANCE from
    the triangles faces (F, 3) over vertices (V, 3) (from the nearest vertex without faces)."""
    outside = np.maximum(np.maximum(vertices.min(axis=0) - points, points - vertices.max(axis=0)), 0.0)
    distance = np.hypot(np.hypot(outside[:, 0], outside[:, 1]), outside[:, 2])  # to the bounding box
    sane = distance < 1e6  # metres: further out a KD-tree's squared distances overflow (a point at 1e200)
    distance[sane] = cKDTree(vertices).query(points[sane])[0]  # vertices lie on the surface: an upper bound
    if faces is not None and len(faces):
        check = np.flatnonzero((distance > MAX_SURFACE_DISTANCE) & sane)  # the others are near a vertex
        if len(check):
            exact = surface_distance(vertices, faces, points[check], MAX_SURFACE_DISTANCE)
            distance[check] = np.minimum(distance[check], exact)
    far = np.flatnonzero(distance > MAX_SURFACE_DISTANCE)
    if len(far) == 0:
        return
    index = int(far[0])
    if faces is not None and len(faces) and sane[index]:  # the exact distance of the one point named
        distance[index] = min(distance[index], float(surface_distance(
            vertices, faces, points[index:index + 1], distance[index] * (1 + 1e-9))[0]))
    what = "" if faces is not None and len(faces) else " (its nearest vertex)"
    raise TaskError(
        f"point {index} {points[index].round(4).tolist()} is {_length(distance[index])} from the surface"
        f"{what}; "
        f"each point must lie within {MAX_SURFACE_DISTANCE * 100:.0f} cm of it (object frame, metres)",
        "point_off_surface", {"index": index, "distance": float(distance[index])})


def _length(metres: float) -> str:
    return f"{metres * 100:.1f} cm" if metres < 10.0 else f"{metres:.3g} m"


def check_lengthscale(vertices: np.ndarray, lengthscale: float | None) -> float:
    """The length-scale to use (metres): the default for None, else the given one if the mesh vertices (V, 3)
    can carry a function of it, between point_spacing and MAX_LENGTHSCALE_DIAGONALS bounding-box diagonals;
    TaskError ``invalid_lengthscale`` otherwise (details: lengthscale and the bound it breaks)."""
    spacing = point_spacing(vertices)
    if lengthscale is None:
        return default_lengthscale(vertices, spacing)
    lengthscale = float(lengthscale)
    default = default_lengthscale(vertices, spacing)
    if not (np.isfinite(lengthscale) and lengthscale > 0.0):
        raise TaskError(f"lengthscale must be a positive number of metres, got {lengthscale}: use at "
                        f"least the mesh's vertex spacing {spacing:.4g} m (this object's default is "
                        f"{default:.4g} m)", "invalid_lengthscale",
                        {"lengthscale": lengthscale, "min": spacing, "default": default})
    if lengthscale < spacing:
        at_least = math.ceil(spacing * 1e4) / 1e4  # 0.1 mm up: what the message advises passes
        raise TaskError(
            f"lengthscale {lengthscale:g} m is smaller than the mesh's vertex spacing "
            f"({spacing * 1000:.3g} mm, the median distance between neighbouring vertices): a painted value "
            "would reach its nearest vertex only and the function would be zero between the painted points; "
            f"use at least {at_least:g} m (this object's default is {default:.4g} m), or a finer mesh",
            "invalid_lengthscale", {"lengthscale": lengthscale, "min": spacing, "default": default})
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    largest = MAX_LENGTHSCALE_DIAGONALS * diagonal
    if diagonal > 0.0 and lengthscale > largest:
        raise TaskError(
            f"lengthscale {lengthscale:g} m is more than {MAX_LENGTHSCALE_DIAGONALS:g} times the object's "
            f"size (bounding-box diagonal {diagonal:.4g} m): the function would be one constant over the "
            f"whole object; use at most {math.floor(largest * 1e3) / 1e3:g} m (this object's default is "
            f"{default:.4g} m)", "invalid_lengthscale", {"lengthscale": lengthscale, "max": largest,
                                                         "default": default})
    return lengthscale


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
                  lengthscale: float | None = None, faces: np.ndarray | None = None) -> np.ndarray:
    """The task function at every vertex, (V,) in [0, 1].

    vertices: (V, 3) mesh vertices (object frame, metres); points: (P, 3) labelled points, 1 <= P <= 100, each
    within 2 cm of the surface (of the triangles faces (F, 3) when given, else of the nearest vertex); values:
    (P,) labels in [0, 1]; lengthscale: metres (default: default_lengthscale; see check_lengthscale for the
    range). Raises TaskError.
    """
    return solve_task(vertices, points, values, lengthscale, faces)[0]


def solve_task(vertices: np.ndarray, points: np.ndarray, values: np.ndarray, lengthscale: float | None = None,
               faces: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(task_function's values (V,) in [0, 1], the length-scale used in metres). Raises TaskError, also
    ``task_function_not_finite`` should the numbers overflow (never stores NaN)."""
    vertices = np.asarray(vertices, float)
    points, values, ell = validate_task(vertices, points, values, lengthscale, faces)
    with np.errstate(all="ignore"):  # an under- or overflow is caught below, not warned about
        K = se_kernel(points, points, ell) + NOISE_VARIANCE * np.eye(len(points))
        if not np.isfinite(K).all():
            raise _not_finite(ell, "between the points")
        alpha = np.linalg.solve(K, values)  # K is positive definite: SE kernel + noise
        out = np.empty(len(vertices))
        for start in range(0, len(vertices), 20_000):  # bounded memory for large meshes
            chunk = vertices[start:start + 20_000]
            out[start:start + 20_000] = se_kernel(chunk, points, ell) @ alpha
    if not np.isfinite(out).all():  # np.clip would keep NaN
        raise _not_finite(ell, f"at {int((~np.isfinite(out)).sum())} vertices")
    return np.clip(out, 0.0, 1.0), ell


def _not_finite(lengthscale: float, where: str) -> TaskError:
    return TaskError(f"the task function came out non-finite {where}: the kernel under- or overflows at a "
                     f"lengthscale of {lengthscale:g} m on this mesh; check the units of the mesh, the "
                     "points and the lengthscale", "task_function_not_finite", {"lengthscale": lengthscale})
