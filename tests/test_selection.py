"""Choosing between the references of a category (pipeline.selection): a view's shape distribution against
each reference's, the references seen as a depth camera sees them."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from bench.cases import view_params
from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.cloud import Cloud
from pipeline.cloud_clean import clean_points
from pipeline.mesh_formats import load_mesh
from pipeline.selection import distance_quantiles, mesh_signatures, signature_distances


def test_the_distance_is_near_zero_for_the_same_shape_and_grows_with_its_scale() -> None:
    points = np.asarray(trimesh.creation.icosphere(3, 0.05).sample(2000, seed=0))
    same = np.abs(distance_quantiles(points, seed=1) - distance_quantiles(points, seed=2)).mean()
    larger = np.abs(distance_quantiles(points) - distance_quantiles(points * 1.5)).mean()
    assert same < 0.001 < 0.02 < larger


def test_a_view_picks_its_own_shape_in_any_pose_and_frame() -> None:
    small = trimesh.creation.cylinder(radius=0.025, height=0.12, sections=40)
    tall = trimesh.creation.cylinder(radius=0.03, height=0.22, sections=40)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    candidates = [mesh_signatures(np.asarray(m.vertices), np.asarray(m.faces)) for m in (tall, small, ball)]
    rng = np.random.default_rng(0)  # the small cylinder's side facing +x, standing on z = 0
    theta, z = rng.uniform(-0.45 * np.pi, 0.45 * np.pi, 900), rng.uniform(0.004, 0.12, 900)
    view = np.stack([0.025 * np.cos(theta), 0.025 * np.sin(theta), z], axis=1)
    turned = view @ Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix().T + [0.4, 0.1, 0.7]
    for cloud in (view, turned):
        points, _ = clean_points(Cloud(cloud))
        assert int(np.argmin(signature_distances(points, candidates))) == 1


@pytest.fixture(scope="module")
def dataset() -> dict:
    return by_name(load_dataset(DEFAULT_DATASET))


def test_each_fruit_view_picks_its_own_fruit_where_whole_surfaces_pick_a_smaller_one(dataset) -> None:
    """A view is shorter than its object: against whole surfaces, views of the orange matched the strawberry
    and views of the apple the lemon."""
    names = ["ycb_011_banana", "ycb_012_strawberry", "ycb_013_apple", "ycb_014_lemon", "ycb_017_orange"]
    candidates = [mesh_signatures(*load_mesh(dataset[n].mesh_path), dataset[n].rest_up) for n in names]
    whole = [c[:1] for c in candidates]
    smaller = {"ycb_013_apple": ("ycb_014_lemon", "ycb_012_strawberry"),
               "ycb_017_orange": ("ycb_014_lemon", "ycb_012_strawberry")}
    for name in names:
        for view in dataset[name].views():
            params = view_params(view)
            points, _ = clean_points(Cloud(view.points), 600, params.camera, params.plane)
            assert names[int(np.argmin(signature_distances(points, candidates)))] == name
            if name in smaller:
                assert names[int(np.argmin(signature_distances(points, whole)))] in smaller[name]
