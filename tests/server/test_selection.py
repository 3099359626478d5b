"""Reference selection within a category (D2 shape distributions): a partial view picks the reference of its
own size and shape, whatever its pose."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation
from tigrasp_live import cylinder, partial_view

from server.jobs.selection import d2_distance, pair_distances, rank_references


def test_d2_distance_is_zero_for_the_same_shape_and_grows_with_scale() -> None:
    points = np.asarray(cylinder().sample(2000, seed=0))
    same = d2_distance(pair_distances(points, seed=1), pair_distances(points, seed=2))
    larger = d2_distance(pair_distances(points), pair_distances(points * 1.5))
    assert same < 0.002 < larger


def test_a_partial_view_picks_its_own_reference_in_any_pose() -> None:
    small = cylinder()
    tall = trimesh.creation.cylinder(radius=0.03, height=0.22, sections=40)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    meshes = [(np.asarray(m.vertices), np.asarray(m.faces)) for m in (tall, small, ball)]
    view = partial_view(600)
    turned = view @ Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix().T + [0.4, 0.1, 0.7]
    for cloud in (view, turned):
        assert int(np.argmin(rank_references(cloud, meshes))) == 1
