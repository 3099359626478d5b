"""Refining a stored mesh until its faces are small enough for values read linearly between its vertices.

Two stages, both keeping the given vertices first and in their order (new vertices after them, each shared by
the faces of its edge, so a closed mesh stays closed and faces keep their winding):

- slivers (faces with two long edges and one short one, as in a CAD cylinder's sides and cap fans) have
  their long edges cut into as many equal pieces as their length needs at once, and each such face is
  filled as a strip between its two long sides: a column 1 mm wide and 20 cm long becomes one row of
  small faces, not the many that halving would leave;
- what is left too coarse is refined by longest-edge bisection.

Arrays are float64 metres; faces (F, 3) int64.
"""

from __future__ import annotations

import numpy as np

from pipeline.meshmap import edge_lengths


def subdivide_long_edges(vertices: np.ndarray, faces: np.ndarray, max_edge: float,
                         max_vertices: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """The mesh (vertices (V, 3) metres, faces (F, 3)) refined until no face has two edges longer than
    ``max_edge`` metres (every point of it is then within about max_edge of a corner; a thin face keeps its
    one long side), or until it would pass ``max_vertices``: slivers first (split_slivers), then bisection
    (bisect_long_edges)."""
    vertices, faces = split_slivers(np.asarray(vertices, float), np.asarray(faces, np.int64), max_edge,
                                    max_vertices)
    return bisect_long_edges(vertices, faces, max_edge, max_vertices)


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh's distinct edges (E, 2) as sorted vertex pairs, the edge of each face side (F, 3) (side k
    joins corners k and k + 1), and whether that side runs the edge's way (F, 3) bool."""
    sides = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2)  # (F, 3, 2)
    edges, inverse = np.unique(np.sort(sides, axis=2).reshape(-1, 2), axis=0, return_inverse=True)
    return edges, inverse.reshape(faces.shape), sides[:, :, 0] < sides[:, :, 1]


def split_slivers(vertices: np.ndarray, faces: np.ndarray, max_edge: float,
                  max_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Cut the long edges of slivers (faces with exactly two edges over ``max_edge``) into equal pieces of at
    most max_edge, where every face on the edge is a sliver, and fill each sliver as a strip between its two
    long sides (triangles zig-zag from the apex the long sides share to its short side). When the pieces
    would take the mesh past ``max_vertices`` they are lengthened alike until it fits. Faces touching no cut
    edge stay as they are."""
    length = edge_lengths(vertices, faces)
    long = length > max_edge
    sliver = long.sum(axis=1) == 2
    if not sliver.any():
        return vertices, faces
    edges, side_edge, forward = _edges(faces)
    edge_length = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
    cut = np.zeros(len(edges), bool)
    cut[side_edge[sliver][long[sliver]]] = True
    cut[side_edge[~sliver][long[~sliver]]] = False  # a fat neighbour is left to bisection, whole
    room = max_vertices - len(vertices)
    # pieces a hair shorter than max_edge, so that a file's float32 rounding leaves them short enough
    piece = (1 - 1e-4) * max_edge
    pieces = np.where(cut, np.ceil(edge_length / piece), 1).astype(np.int64)
    while (pieces - 1).sum() > room and piece < 1e6 * max_edge:
        piece *= 1.25
        pieces = np.where(cut, np.ceil(edge_length / piece), 1).astype(np.int64)
    if (pieces - 1).sum() > room or (pieces == 1).all():
        return vertices, faces
    # the inner points of edge e, from its first vertex to its second: first[e] .. first[e] + pieces[e] - 2
    first = len(vertices) + np.concatenate([[0], np.cumsum(pieces - 1)[:-1]])
    t = np.concatenate([np.arange(1, k) / k for k in pieces[pieces > 1]])
    e = np.repeat(np.arange(len(edges)), pieces - 1)
    inner = (1 - t)[:, None] * vertices[edges[e, 0]] + t[:, None] * vertices[edges[e, 1]]
    touched = (pieces[side_edge] > 1).any(axis=1)
    strips = _strips(faces[touched], length[touched], side_edge[touched], forward[touched], pieces, first)
    return np.vstack([vertices, inner]), np.vstack([faces[~touched], strips])


def _strips(faces: np.ndarray, length: np.ndarray, side_edge: np.ndarray, forward: np.ndarray,
            pieces: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Slivers (F, 3) filled as strips: each turned so that its short side is side 1 (apex a = corner 0),
    its sides a-b and a-c walked from a as polylines of their edges' pieces, and triangles laid between
    them in the order of the pieces' parameters, so that faces with the same pieces share one pattern."""
    turn = (np.argmin(length, axis=1) + 2) % 3  # the short side's opposite corner
    order = (turn[:, None] + np.arange(3)) % 3
    faces, side_edge, forward = (np.take_along_axis(x, order, axis=1) for x in (faces, side_edge, forward))
    ab, ca = side_edge[:, 0], side_edge[:, 2]
    out = []
    for k_ab, k_ca in np.unique(np.stack([pieces[ab], pieces[ca]], axis=1), axis=0):
        pick = (pieces[ab] == k_ab) & (pieces[ca] == k_ca)
        a, b, c = faces[pick].T
        # the polylines from the apex: side a-b runs its edge's way when forward, side c-a the other way
        along_b = _polyline(a, b, first[ab[pick]], k_ab, forward[pick, 0])
        along_c = _polyline(a, c, first[ca[pick]], k_ca, ~forward[pick, 2])
        for p, q, r in _strip_pattern(int(k_ab), int(k_ca)):
            out.append(np.stack([(along_b if s == 0 else along_c)[:, i] for s, i in (p, q, r)], axis=1))
    return np.vstack(out)


def _polyline(start: np.ndarray, end: np.ndarray, first: np.ndarray, k: int,
              forward: np.ndarray) -> np.ndarray:
    """(F, k + 1) vertex indices from start to end through their edge's k - 1 inner points (numbered from
    ``first`` along the edge's own way; walked backwards where the side runs against it)."""
    step = np.arange(k - 1)
    inner = np.where(forward[:, None], first[:, None] + step, first[:, None] + (k - 2 - step))
    return np.hstack([start[:, None], inner, end[:, None]])


def _strip_pattern(k_b: int, k_c: int) -> list[tuple[tuple[int, int], ...]]:
    """Triangles between two polylines from a shared apex, B of k_b pieces and C of k_c, as triples of (which
    polyline (0 for B, 1 for C), point index): the first (apex, B1, C1), then the side whose next point comes
    earlier by its share of its length advances. Wound as the face (apex, B's end, C's end)."""
    triangles = [((0, 0), (0, 1), (1, 1))]
    i = j = 1
    while i < k_b or j < k_c:
        if j == k_c or (i < k_b and (i + 1) / k_b <= (j + 1) / k_c):
            triangles.append(((0, i), (0, i + 1), (1, j)))
            i += 1
        else:
            triangles.append(((0, i), (1, j + 1), (1, j)))
            j += 1
    return triangles


def bisect_long_edges(vertices: np.ndarray, faces: np.ndarray, max_edge: float,
                      max_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Longest-edge bisection until no face has two edges longer than ``max_edge``, or until a pass would take
    the mesh past ``max_vertices``: each pass splits at its midpoint the longest edge of every such face, and
    each face is cut by how many of its edges were split (in 2, 3 or 4; a cut quad by its shorter
    diagonal)."""
    while True:
        length = edge_lengths(vertices, faces)
        coarse = np.sort(length, axis=1)[:, 1] > max_edge  # faces with two long edges
        if not coarse.any():
            break
        edges, inverse, _ = _edges(faces)
        marked = np.zeros(len(edges), bool)
        marked[inverse[coarse, np.argmax(length[coarse], axis=1)]] = True
        if len(vertices) + marked.sum() > max_vertices:
            break
        number = np.cumsum(marked) - 1 + len(vertices)  # the new vertex of each marked edge
        long = marked[inverse]
        midpoint = np.where(long, number[inverse], -1)
        vertices = np.vstack([vertices, vertices[edges[marked]].mean(axis=1)])
        faces = np.vstack([faces[~long.any(axis=1)], *_split_faces(vertices, faces, midpoint, long)])
    return vertices, faces


def _split_faces(vertices: np.ndarray, faces: np.ndarray, midpoint: np.ndarray,
                 long: np.ndarray) -> list[np.ndarray]:
    """The faces (F, 3) with split edges (long (F, 3) bool, their midpoints' indices (F, 3)) cut in two,
    three or four, each face turned first so that its split edges come first (edge k joins corners k, k+1)."""
    pieces = []
    for n_split in (1, 2, 3):
        picked = np.flatnonzero(long.sum(axis=1) == n_split)
        if not len(picked):
            continue
        pattern = long[picked]
        # the turn that puts the split edges at 0 (one), 0 and 1 (two): the unsplit edge then is 1, 2
        turn = np.argmax(pattern & ~np.roll(pattern, 1, axis=1), axis=1) if n_split < 3 else np.zeros(
            len(picked), np.int64)
        order = (turn[:, None] + np.arange(3)) % 3
        a, b, c = np.take_along_axis(faces[picked], order, axis=1).T
        m_ab, m_bc, m_ca = np.take_along_axis(midpoint[picked], order, axis=1).T
        if n_split == 1:
            pieces += [np.stack([a, m_ab, c], 1), np.stack([m_ab, b, c], 1)]
        elif n_split == 2:
            pieces.append(np.stack([m_ab, b, m_bc], 1))
            # the quad a, m_ab, m_bc, c, cut along its shorter diagonal
            short = (np.linalg.norm(vertices[a] - vertices[m_bc], axis=1)
                     <= np.linalg.norm(vertices[m_ab] - vertices[c], axis=1))[:, None]
            pieces += [np.where(short, np.stack([a, m_ab, m_bc], 1), np.stack([a, m_ab, c], 1)),
                       np.where(short, np.stack([a, m_bc, c], 1), np.stack([m_ab, m_bc, c], 1))]
        else:
            pieces += [np.stack([a, m_ab, m_ca], 1), np.stack([m_ab, b, m_bc], 1),
                       np.stack([m_ca, m_bc, c], 1), np.stack([m_ab, m_bc, m_ca], 1)]
    return pieces
