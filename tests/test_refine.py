"""The refinement of stored meshes (pipeline.refine): slivers cut along their length, the rest bisected."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from pipeline.meshmap import edge_lengths, face_areas
from pipeline.refine import _strip_pattern, subdivide_long_edges


def _coarse(vertices: np.ndarray, faces: np.ndarray, max_edge: float) -> int:
    """How many faces still have two edges longer than max_edge."""
    return int((np.sort(edge_lengths(vertices, faces), axis=1)[:, 1] > max_edge).sum())


def _farthest_from_a_vertex(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Metres from the surface point farthest from every vertex (over 20,000 points sampled by area)."""
    points = trimesh.sample.sample_surface(trimesh.Trimesh(vertices, faces, process=False), 20_000, seed=0)[0]
    return float(cKDTree(vertices).query(points)[0].max())


@pytest.mark.parametrize("k_b, k_c", [(1, 2), (2, 1), (3, 3), (4, 7), (9, 5)])
def test_a_strip_covers_its_face_once_and_keeps_its_winding(k_b, k_c):
    """Laid on a sliver, the strip's triangles cover it exactly (their areas add up to its own, all wound
    like it) and use each polyline point."""
    apex, end_b, end_c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.9, 0.05, 0])
    line_b = [apex + (end_b - apex) * i / k_b for i in range(k_b + 1)]
    line_c = [apex + (end_c - apex) * j / k_c for j in range(k_c + 1)]
    triangles = np.array([[(line_b if s == 0 else line_c)[i] for s, i in corners]
                          for corners in _strip_pattern(k_b, k_c)])
    normal_z = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])[:, 2]
    assert len(triangles) == k_b + k_c - 1
    assert (normal_z > 0).all()
    assert 0.5 * normal_z.sum() == pytest.approx(0.5 * np.cross(end_b - apex, end_c - apex)[2])
    used = {corner for corners in _strip_pattern(k_b, k_c) for corner in corners}
    assert used == {(0, i) for i in range(k_b + 1)} | {(1, j) for j in range(1, k_c + 1)}


def test_a_cad_cylinder_is_refined_with_a_vertex_row_per_piece_of_its_height():
    """64 sections, 10 cm high, 4 mm pieces: the slivers of the sides (4 mm wide) and of the cap fans are cut
    along their length, so about 5,500 vertices do (halving gave 17,600); every face is fine, the mesh is
    closed and encloses the same volume, and no surface point is more than 3 mm from a vertex."""
    cylinder = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64)
    vertices, faces = subdivide_long_edges(cylinder.vertices, cylinder.faces, 0.004)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert len(vertices) < 7_000
    assert _coarse(vertices, faces, 0.004) == 0
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(cylinder.volume, rel=1e-9)
    assert _farthest_from_a_vertex(vertices, faces) < 0.003
    np.testing.assert_array_equal(vertices[:len(cylinder.vertices)], cylinder.vertices)


def _fans_in_a_ball(n_points: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """A coarse icosphere (5 cm; fat faces of 3-4 cm edges) whose two faces on one edge are replaced by fans
    of slivers from their far corners to n_points on that edge: (vertices (V, 3), faces (F, 3)), closed."""
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    vertices, faces = np.asarray(ball.vertices), np.asarray(ball.faces)
    b, c = faces[0, 1], faces[0, 2]
    other = next(k for k, f in enumerate(faces) if k and {b, c} <= set(f))
    a = faces[0, 0]
    d = next(v for v in faces[other] if v not in (b, c))
    t = np.linspace(0.0, 1.0, n_points + 2)[1:-1, None]
    line = len(vertices) + np.arange(n_points)
    vertices = np.vstack([vertices, (1 - t) * vertices[b] + t * vertices[c]])
    chain = np.concatenate([[b], line, [c]])
    fan_a = np.stack([np.full(n_points + 1, a), chain[:-1], chain[1:]], axis=1)  # wound as a, b, c
    fan_d = np.stack([np.full(n_points + 1, d), chain[1:], chain[:-1]], axis=1)  # the neighbour runs c to b
    keep = np.ones(len(faces), bool)
    keep[[0, other]] = False
    return vertices, np.vstack([faces[keep], fan_a, fan_d])


def test_fat_faces_beside_slivers_are_bisected_and_the_mesh_stays_closed():
    """Where slivers meet fat faces (a fan's outer sides are a fat face's edges), the slivers are cut along
    their inner sides only and bisection does the rest: every face is fine and every edge shared."""
    vertices, faces = _fans_in_a_ball()
    before = trimesh.Trimesh(vertices, faces, process=False)
    assert before.is_watertight and before.is_winding_consistent
    refined, refined_faces = subdivide_long_edges(vertices, faces, 0.004)
    mesh = trimesh.Trimesh(refined, refined_faces, process=False)
    assert _coarse(refined, refined_faces, 0.004) == 0
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(before.volume, rel=1e-9)
    assert face_areas(refined, refined_faces).sum() == pytest.approx(before.area, rel=1e-9)
    np.testing.assert_array_equal(refined[:len(vertices)], vertices)


def test_past_the_budget_the_pieces_grow_alike_and_the_vertex_count_holds():
    """A 1024-section cylinder would need about 106,000 vertices at 4.6 mm: with a budget of 60,000 every
    sliver is cut in longer pieces alike, the count stays within it, and the surface is still covered (no
    point more than 5 mm from a vertex; halving left points 12.5 mm away)."""
    cylinder = trimesh.creation.cylinder(radius=0.04, height=0.2, sections=1024)
    vertices, faces = subdivide_long_edges(cylinder.vertices, cylinder.faces, 0.0046, max_vertices=60_000)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert len(vertices) <= 60_000
    assert mesh.is_watertight and mesh.volume == pytest.approx(cylinder.volume, rel=1e-9)
    assert _farthest_from_a_vertex(vertices, faces) < 0.005
