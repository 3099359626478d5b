"""Mesh loading (every format, by content), cloud -> mesh, cleaning, and the working remesh on untidy real
meshes: pybullet_mug's handle is a separate closed shell, ycb_025_mug carries spurious tunnels."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.meshmap import closest_points, mesh_area
from pipeline.shapes import (
    MAX_UNBACKED_AREA,
    MeshError,
    clean_mesh,
    load_mesh,
    load_object,
    unbacked_area,
    working_mesh,
)


@pytest.fixture(scope="module")
def objects():
    return by_name(load_dataset(DEFAULT_DATASET))


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=3, radius=0.05)


def _euler(vertices: np.ndarray, faces: np.ndarray) -> int:
    return trimesh.Trimesh(vertices, faces, process=False).euler_number


@pytest.mark.parametrize("kind", ["obj", "ply", "stl", "off", "glb"])
def test_every_format_loads_from_bytes_without_a_name(sphere, kind):
    data = sphere.export(file_type=kind)
    data = data.encode() if isinstance(data, str) else data
    vertices, faces = load_mesh(data)
    assert faces.shape[1] == 3 and len(faces) == len(sphere.faces)
    assert mesh_area(vertices, faces) == pytest.approx(sphere.area, rel=1e-4)


def test_a_file_named_as_another_format_is_read_by_its_content(sphere):
    for kind, name in (("obj", "m.stl"), ("ply", "m.obj"), ("stl", "m.ply"), ("off", "m.glb")):
        data = sphere.export(file_type=kind)
        vertices, faces = load_mesh(data.encode() if isinstance(data, str) else data, filename=name)
        assert len(faces) == len(sphere.faces), (kind, name)


def test_millimetres_are_scaled(sphere):
    vertices, faces = load_mesh((sphere.copy().apply_scale(1000.0)).export(file_type="ply"), units="mm")
    assert np.abs(vertices).max() == pytest.approx(0.05, rel=1e-3)
    with pytest.raises(MeshError) as err:
        load_mesh(sphere.export(file_type="ply"), units="inch")
    assert err.value.code == "invalid_units"


@pytest.mark.parametrize(("data", "code"), [
    (b"", "empty_mesh"),
    (b"\x00\x01garbage that is no mesh at all", "unsupported_mesh_format"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n0 0 0\n1 0 0\n0 1 0\n", "no_faces"),
])
def test_load_errors(data, code):
    with pytest.raises(MeshError) as err:
        load_mesh(data)
    assert err.value.code == code


def test_a_full_cloud_becomes_a_mesh(sphere):
    points = trimesh.sample.sample_surface(sphere, 4000, seed=0)[0]
    vertices, faces, source = load_object(_npy(points))
    assert source == "cloud"
    radius = np.linalg.norm(vertices, axis=1)
    assert np.abs(radius - 0.05).mean() < 2e-3
    assert abs(mesh_area(vertices, faces) / sphere.area - 1.0) < 0.1


@pytest.mark.parametrize("name", ["ycb_006_mustard_bottle", "ycb_065-a_cups"])
def test_a_full_scan_is_a_reference_and_one_view_of_it_is_refused(objects, name):
    obj = objects[name]
    scan = trimesh.sample.sample_surface(obj.mesh, 5000, seed=0)[0]  # every side, no normals
    vertices, faces, _ = load_object(_npy(scan))
    off = closest_points(obj.mesh.vertices, obj.mesh.faces, vertices)[2]
    assert np.quantile(off, 0.95) < 3e-3
    tree = cKDTree(scan)
    spacing = float(np.median(tree.query(scan, k=2)[0][:, 1]))
    assert unbacked_area(tree, spacing, vertices, faces)[0] < 0.05
    view = obj.views()[0]
    seen = view.to_object(view.points[view.points[:, 2] > 0.003])  # the table's points are no part of it
    with pytest.raises(MeshError) as err:
        load_object(_npy(seen))
    assert err.value.code == "incomplete_cloud" and "scanned from all sides" in str(err.value)
    assert err.value.details["unbacked_area_fraction"] > MAX_UNBACKED_AREA


def test_a_reference_cloud_that_is_refused_says_why(sphere):
    points, face = trimesh.sample.sample_surface(sphere, 2000, seed=0)
    colours = np.random.default_rng(1).integers(0, 256, (len(points), 3))
    for cloud, code in ((np.hstack([points, colours]), "invalid_normals"), (points[:20], "too_few_points")):
        with pytest.raises(MeshError) as err:
            load_object(_npy(cloud))
        assert err.value.code == code
    vertices, _, source = load_object(_npy(np.hstack([points, sphere.face_normals[face]])))
    assert source == "cloud" and np.abs(np.linalg.norm(vertices, axis=1) - 0.05).mean() < 2e-3


def test_zero_normals_in_a_reference_cloud_are_estimated(sphere):
    """An N x 6 cloud whose normals are all zero, or zero for half its points (a sensor that gives none
    there), is made into the sphere, the missing normals estimated and turned like their neighbours'."""
    points, face = trimesh.sample.sample_surface(sphere, 2000, seed=0)
    given = sphere.face_normals[face]
    missing = np.random.default_rng(2).random(len(points)) < 0.5
    for normals in (np.zeros_like(points), np.where(missing[:, None], 0.0, given)):
        vertices, _, source = load_object(_npy(np.hstack([points, normals])))
        assert source == "cloud" and np.abs(np.linalg.norm(vertices, axis=1) - 0.05).mean() < 2e-3


def test_a_flat_cloud_or_a_lone_triangle_is_no_reference():
    square = np.random.default_rng(3).uniform(-0.05, 0.05, (500, 3)) * [1.0, 1.0, 0.0]
    with pytest.raises(MeshError, match="cover the whole object") as err:
        load_object(_npy(square))
    assert err.value.code == "reconstruction_failed"
    with pytest.raises(MeshError, match="has 1 usable") as err:
        load_object(b"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n", filename="one.obj")
    assert err.value.code == "degenerate_mesh" and err.value.details == {"n_faces": 1, "min": 4}


def _npy(points: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, points)
    return buffer.getvalue()


def test_clean_mesh_merges_duplicates_and_drops_debris(sphere):
    debris = trimesh.creation.icosphere(subdivisions=1, radius=0.001)
    debris.apply_translation([0.2, 0, 0])
    mesh = trimesh.util.concatenate([sphere, debris])
    faces = np.vstack([mesh.faces, mesh.faces[:5], [[0, 0, 1]]])  # duplicate and degenerate faces
    vertices, cleaned = clean_mesh(mesh.vertices, faces)
    assert len(cleaned) == len(sphere.faces) and len(vertices) == len(sphere.vertices)


def test_separate_handle_shell_is_joined_not_dropped(objects):
    mug = objects["pybullet_mug"]
    vertices, faces = load_mesh(mug.mesh_path)
    assert len(trimesh.Trimesh(vertices, faces, process=False).split(only_watertight=False)) == 2
    work = working_mesh(vertices, faces)
    mesh = trimesh.Trimesh(work.vertices, work.faces, process=False)
    assert 2000 <= len(work.vertices) <= 5000
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1
    assert mesh.euler_number == 0  # one handle: genus 1
    drink = mug.function("drink")  # the handle: it must survive the remesh
    assert (work.to_working @ drink).max() > 0.9
    assert np.abs(work.to_stored @ (work.to_working @ drink) - drink).mean() < 0.02


def test_spurious_tunnels_are_closed(objects):
    vertices, faces = load_mesh(objects["ycb_025_mug"].mesh_path)
    assert _euler(vertices, faces) < 0  # handle + tunnels through the scanned wall
    work = working_mesh(vertices, faces)
    assert _euler(work.vertices, work.faces) == 0  # only the handle is left
    normals = trimesh.Trimesh(work.vertices, work.faces, process=False).vertex_normals
    assert np.einsum("ij,ij->", normals, work.vertices - work.vertices.mean(0)) > 0  # outward
