"""Ray-mesh picking: turn viser's click ray into a point on the (possibly posed) mesh.

Viser reports a click on a scene node as a ray (origin, direction) in world coordinates, not as the hit point;
the hit is found here by a vectorised Moller-Trumbore test against every triangle, after taking the ray
into the mesh's own frame (the node's pose ``wxyz``, ``position``), so the returned point is in the object
frame and lies on the surface by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Hit:
    """The first surface point that a ray meets.

    point: (3,) float64, metres, mesh (object) frame. point_world: (3,) the same point in the world frame.
    face: index of the triangle hit. barycentric: (3,) weights of the face's vertices (sum 1).
    distance: metres from the ray origin along the unit direction. vertex: the face vertex nearest the hit.
    """

    point: np.ndarray
    point_world: np.ndarray
    face: int
    barycentric: np.ndarray
    distance: float
    vertex: int


def quaternion_to_matrix(wxyz: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion in viser's (w, x, y, z) order; normalised first."""
    q = np.asarray(wxyz, dtype=np.float64)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} has no direction: give a non-zero (w, x, y, z)")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def intersect_ray_mesh(
    origin: np.ndarray | tuple[float, float, float],
    direction: np.ndarray | tuple[float, float, float],
    vertices: np.ndarray,
    faces: np.ndarray,
    wxyz: np.ndarray | tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    position: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    eps: float = 1e-12,
) -> Hit | None:
    """First intersection of a world-frame ray with a triangle mesh placed at pose (wxyz, position).

    origin, direction: (3,) world frame (direction need not be unit). vertices: (V, 3) metres, mesh frame.
    faces: (F, 3) int vertex indices. wxyz, position: the mesh node's pose, world_from_mesh.
    Returns None when the ray misses every triangle (or only meets it behind the origin). Both triangle sides
    count, so a click on an inner wall (a mug's inside) picks that wall.
    """
    R = quaternion_to_matrix(wxyz)
    t = np.asarray(position, dtype=np.float64)
    d_world = np.asarray(direction, dtype=np.float64)
    length = np.linalg.norm(d_world)
    if not np.isfinite(length) or length < eps:
        raise ValueError("ray direction must be a finite non-zero vector")
    d_world = d_world / length
    # Ray into the mesh frame: x_mesh = R^T (x_world - t); rotation keeps the direction unit.
    o = R.T @ (np.asarray(origin, dtype=np.float64) - t)
    d = R.T @ d_world

    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > eps
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - v0
    u = np.einsum("ij,ij->i", s, p) * inv_det
    q = np.cross(s, e1)
    v = (q @ d) * inv_det
    dist = np.einsum("ij,ij->i", e2, q) * inv_det
    # Small tolerance on the barycentric bounds so a ray through a shared edge is not lost between two faces.
    tol = 1e-9
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (dist > eps)
    if not hit.any():
        return None
    candidates = np.flatnonzero(hit)
    best = int(candidates[np.argmin(dist[candidates])])
    bary = np.array([1.0 - u[best] - v[best], u[best], v[best]])
    point = bary @ np.stack([v0[best], v1[best], v2[best]])
    return Hit(
        point=point,
        point_world=R @ point + t,
        face=best,
        barycentric=bary,
        distance=float(dist[best]),
        vertex=int(F[best, int(np.argmax(bary))]),
    )
