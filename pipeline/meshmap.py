"""Closest points on triangle meshes and the sparse barycentric maps they give between two meshes.

Used to carry per-vertex values between a stored mesh and its working remesh (and between any two surfaces
that lie close together). All coordinates are float64 metres.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of the point of triangle (a, b, c) closest to p; all inputs (N, 3).

    Region tests of Ericson, Real-Time Collision Detection, 5.1.5, vectorised.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    bary = np.stack([1.0 - v_in - w_in, v_in, w_in], axis=1)
    # edges and vertices, later assignments taking precedence in the order of Ericson's early returns
    cases = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.stack([0 * t_bc, 1 - t_bc, t_bc], 1)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t_ac, 0 * t_ac, t_ac], 1)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t_ab, t_ab, 0 * t_ab], 1)),
        ((d6 >= 0) & (d5 <= d6), np.tile([0.0, 0.0, 1.0], (len(p), 1))),
        ((d3 >= 0) & (d4 <= d3), np.tile([0.0, 1.0, 0.0], (len(p), 1))),
        ((d1 <= 0) & (d2 <= 0), np.tile([1.0, 0.0, 0.0], (len(p), 1))),
    ]
    for mask, value in cases:
        bary[mask] = value[mask]
    return np.nan_to_num(bary, nan=1.0 / 3.0)


def closest_points(vertices: np.ndarray, faces: np.ndarray, query: np.ndarray,
                   candidates: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each query point (Q, 3), the closest point on the mesh among the ``candidates`` faces whose
    centroids are nearest. Returns (face index (Q,), barycentric (Q, 3), distance (Q,))."""
    tri = vertices[faces]
    k = min(candidates, len(faces))
    _, cand = cKDTree(tri.mean(axis=1)).query(query, k=k)
    cand = cand.reshape(len(query), k)
    best_face = np.zeros(len(query), np.int64)
    best_bary = np.zeros((len(query), 3))
    best_d = np.full(len(query), np.inf)
    for j in range(k):
        f = cand[:, j]
        t = tri[f]
        bary = closest_point_on_triangles(query, t[:, 0], t[:, 1], t[:, 2])
        d = np.linalg.norm(np.einsum("qk,qki->qi", bary, t) - query, axis=1)
        better = d < best_d
        best_face[better], best_bary[better], best_d[better] = f[better], bary[better], d[better]
    return best_face, best_bary, best_d


def barycentric_map(vertices: np.ndarray, faces: np.ndarray, query: np.ndarray) -> sp.csr_matrix:
    """Sparse (Q, V) matrix P with P @ values = the values (V,) of the mesh read at its points closest to
    query."""
    face, bary, _ = closest_points(vertices, faces, query)
    rows = np.repeat(np.arange(len(query)), 3)
    return sp.csr_matrix((bary.ravel(), (rows, faces[face].ravel())), shape=(len(query), len(vertices)))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) of a consistently oriented mesh."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(n, faces[:, i], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area (F,) of each triangle of vertices (V, 3), faces (F, 3), in the vertices' unit squared."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def mesh_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    return float(face_areas(vertices, faces).sum())


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n points uniform by area on a triangle mesh: (points (n, 3), face index (n,), barycentric (n, 3)).

    vertices (V, 3), faces (F, 3); deterministic for a seed.
    """
    tri = vertices[faces]
    area = face_areas(vertices, faces)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    return np.einsum("nk,nki->ni", bary, tri[face]), face, bary



def edge_lengths(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) metres: edge k of each face joins its corners k and k + 1 (vertices (V, 3), faces (F, 3))."""
    tri = vertices[faces]
    return np.linalg.norm(np.roll(tri, -1, axis=1) - tri, axis=2)
