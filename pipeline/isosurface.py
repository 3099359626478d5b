"""Zero level set of an expensive field without evaluating it on the whole fine grid.

The field is evaluated on a coarse lattice (one vertex per ``block`` fine cells), then each level halves the
cell size only inside cells that may hold the surface: a sign change at their corners, or |f| at a corner
below ``near`` cell edges (the field is an approximate signed distance, so this catches thin parts that pass
between corners). The last level's cells grow by one fine cell, all their corners evaluated exactly, and
marching cubes runs on those cells only.

Points and lengths in metres; the field maps (q, 3) points to (q,) values, negative inside.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.ndimage import binary_dilation, map_coordinates
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

Field = Callable[[np.ndarray], np.ndarray]


def sparse_marching_cubes(field_at: Field, lo: np.ndarray, hi: np.ndarray, cell: float, block: int = 4,
                          near: float = 1.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """Mesh of {f = 0} inside the box [lo, hi] (3,) at fine cell size ``cell``; ``block`` a power of two.

    Returns vertices (M, 3), faces (F, 3) int64 oriented outwards (towards f > 0), and evaluation counts.
    Raises ValueError when the field has no zero crossing in the box.
    """
    n_blocks = np.maximum(np.ceil((hi - lo) / (cell * block)).astype(int), 1)
    shape = tuple(n_blocks * block + 1)
    values = np.zeros(shape)
    known = np.zeros(shape, bool)

    def evaluate(vertices: np.ndarray, step: int) -> None:
        """Evaluate the not yet known vertices of a stride-``step`` lattice mask."""
        lattice = (slice(None, None, step),) * 3
        index = np.argwhere(vertices & ~known[lattice]) * step
        values[tuple(index.T)] = field_at(lo + index * cell)
        known[tuple(index.T)] = True

    evaluate(np.ones(tuple(n_blocks + 1), bool), block)
    n_coarse = int(known.sum())
    active = np.ones(tuple(n_blocks), bool)
    step = block
    while True:
        lattice = values[::step, ::step, ::step]
        corners = np.stack([lattice[i:i + active.shape[0], j:j + active.shape[1], k:k + active.shape[2]]
                            for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        active &= (corners.min(axis=0) < 0) & (corners.max(axis=0) > 0) | (
            np.abs(corners).min(axis=0) < near * step * cell)
        if step == 1:
            break
        active = active.repeat(2, 0).repeat(2, 1).repeat(2, 2)
        step //= 2
        evaluate(_corner_vertices(active), step)
    cells = binary_dilation(active, np.ones((3, 3, 3), bool))  # one fine cell of margin
    evaluate(_corner_vertices(cells), 1)
    n_evaluated = int(known.sum())
    other = np.argwhere(~known)  # far from the surface: the coarse lattice's sign is all that matters
    values[~known] = map_coordinates(values[::block, ::block, ::block], (other / block).T, order=1)
    if values[known].min() >= 0 or values[known].max() <= 0:
        raise ValueError("the field has no zero crossing in the box")
    mask = np.zeros(shape, bool)
    mask[:-1, :-1, :-1] = cells  # marching cubes visits a cell through its lowest corner
    vertices, faces, _, _ = marching_cubes(values, level=0.0, spacing=(cell,) * 3, mask=mask,
                                           allow_degenerate=False)
    vertices += lo
    faces = faces.astype(np.int64)
    if signed_volume(vertices, faces) < 0:
        faces = np.ascontiguousarray(faces[:, ::-1])
    info = {"fine_cell_m": cell, "fine_shape": list(map(int, shape)), "n_coarse_evaluations": n_coarse,
            "n_evaluations": n_evaluated, "n_active_cells": int(active.sum())}
    return vertices, faces, info


def _corner_vertices(cells: np.ndarray) -> np.ndarray:
    """Vertex mask (shape + 1) of the corners of the True cells of a cell mask."""
    vertices = np.zeros(tuple(s + 1 for s in cells.shape), bool)
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                vertices[i:i + cells.shape[0], j:j + cells.shape[1], k:k + cells.shape[2]] |= cells
    return vertices


def keep_components_near(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                         distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Only the connected parts of a mesh that come within ``distance`` metres of some point (P, 3): the rest
    is surface the field invented away from the data. Returns vertices (M', 3) and re-indexed faces
    (F', 3)."""
    n = len(vertices)
    graph = coo_matrix((np.ones(3 * len(faces)), (faces.ravel(), np.roll(faces, 1, axis=1).ravel())), (n, n))
    _, label = connected_components(graph, directed=False)
    near = cKDTree(points).query(vertices, distance_upper_bound=distance)[0] <= distance
    keep_vertex = np.isin(label, np.unique(label[near]))
    new_index = np.cumsum(keep_vertex) - 1
    keep_face = keep_vertex[faces[:, 0]]
    return vertices[keep_vertex], new_index[faces[keep_face]]


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a triangle mesh (positive when the faces are oriented outwards), cubic metres. Taken
    about the vertices' centroid: for a closed mesh any point gives the same, but an open one (cut by the
    grid's box) would otherwise tell its orientation by where the frame's origin happens to be."""
    tri = vertices[faces] - vertices.mean(axis=0)
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
