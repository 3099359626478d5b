"""Mesh loading (every format, by content), cloud -> mesh, cleaning, and the working remesh on untidy real
meshes: pybullet_mug's handle is a separate closed shell, ycb_025_mug carries spurious tunnels."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from bench.dataset import DEFAULT_DATASET, by_name, load_dataset
from pipeline.mesh_formats import load_mesh
from pipeline.meshmap import closest_points, edge_lengths, face_areas, mesh_area, sample_surface
from pipeline.shapes import (
    MAX_STORED_VERTICES,
    WELD_DISTANCE,
    MeshError,
    clean_mesh,
    default_up,
    load_object,
    max_edge_length,
    weld,
    working_mesh,
)
from pipeline.shapes_cloud import MAX_UNBACKED_AREA, unbacked_area
from pipeline.taskfn import task_function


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


# ----------------------------------------------------------------------------------------------------------
# an upload that is not one clean object: several objects, unwelded copies, outliers, units, up, STL headers
# ----------------------------------------------------------------------------------------------------------

def _translation(x: float) -> np.ndarray:
    transform = np.eye(4)
    transform[0, 3] = x
    return transform


def test_two_objects_in_one_file_are_refused(sphere):
    """Two copies 25 cm apart, in one mesh or as one GLB mesh instanced by two nodes: the working mesh would
    keep one of them, so the upload says so instead."""
    copies = trimesh.util.concatenate([sphere, sphere.copy().apply_transform(_translation(0.25))])
    scene = trimesh.Scene()
    scene.add_geometry(sphere, geom_name="ball", node_name="a")
    scene.graph.update(frame_to="b", frame_from=scene.graph.base_frame, matrix=_translation(0.25),
                       geometry="ball")
    files = ((copies.export(file_type="ply"), "two.ply"), (scene.export(file_type="glb"), "two.glb"))
    for data, name in files:
        with pytest.raises(MeshError, match="one object per file") as err:
            load_object(data, name)
        assert err.value.code == "several_objects", name
        assert err.value.details["area_fraction_per_object"] == pytest.approx([0.5, 0.5], abs=0.02)
        assert err.value.details["gap_m"] == pytest.approx(0.15, abs=0.01)


@pytest.mark.parametrize("gap", [0.0, 0.015, 0.025])
def test_a_handle_shell_apart_from_its_body_or_specks_are_one_object(objects, gap):
    """pybullet_mug's handle is its own closed shell: moved up to 25 mm out from the body it is still the
    mug's, and the working mesh keeps it (bridged to the body where the offset leaves it apart), so its task
    values carry over; specks scattered around are debris, not a second object."""
    mug = objects["pybullet_mug"]
    vertices, faces = load_mesh(mug.mesh_path)
    label = trimesh.graph.connected_component_labels(
        trimesh.Trimesh(vertices, faces, process=False).face_adjacency, len(faces))
    handle = np.unique(faces[label == 0])
    vertices[handle, 1] += gap
    speck = trimesh.creation.icosphere(subdivisions=0, radius=0.0008)
    centres = np.random.default_rng(4).uniform(-0.3, 0.3, (30, 3))
    specks = [trimesh.Trimesh(speck.vertices + c, speck.faces) for c in centres]
    data = trimesh.util.concatenate([trimesh.Trimesh(vertices, faces, process=False), *specks]).export(
        file_type="ply")
    stored, kept, _ = load_object(data, "mug.ply")
    assert mesh_area(stored, kept) == pytest.approx(mesh_area(vertices, faces), rel=1e-6)
    work = working_mesh(vertices, faces)
    assert len(trimesh.Trimesh(work.vertices, work.faces, process=False).split(only_watertight=True)) == 1
    drink = mug.function("drink")
    assert (work.to_working @ drink).max() > 0.9
    assert np.abs(work.to_stored @ (work.to_working @ drink) - drink)[handle].mean() < 0.05


def test_a_far_speck_is_dropped_and_leaves_the_objects_box_as_it_is(objects):
    """A blob with 0.5 % of the area 20 cm from the mug (too large to be cleaned away as debris, too small to
    be a second object) is not stored: it would stretch the bounding box that sizes the working mesh."""
    vertices, faces = load_mesh(objects["pybullet_mug"].mesh_path)
    radius = np.sqrt(0.005 * mesh_area(vertices, faces) / (4 * np.pi))
    blob = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    blob.apply_translation(vertices.max(axis=0) + 0.2)
    data = trimesh.util.concatenate([trimesh.Trimesh(vertices, faces, process=False), blob]).export(
        file_type="ply")
    stored, kept, _ = load_object(data, "mug.ply")
    assert np.allclose(stored.min(axis=0), vertices.min(axis=0)) and np.allclose(stored.max(axis=0),
                                                                               vertices.max(axis=0))
    assert mesh_area(stored, kept) == pytest.approx(mesh_area(vertices, faces), rel=1e-6)


def test_a_small_object_beside_the_reference_is_refused_not_bridged(objects, sphere):
    """A ball with 3 % of the area 6 cm from the mug is a second object, though far smaller than the mug: the
    working mesh would have to bridge it to the mug."""
    vertices, faces = load_mesh(objects["pybullet_mug"].mesh_path)
    radius = np.sqrt(0.03 * mesh_area(vertices, faces) / (4 * np.pi))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    centre = vertices.mean(axis=0)
    ball.apply_translation([vertices[:, 0].max() + 0.06 + radius, centre[1], centre[2]])
    data = trimesh.util.concatenate([trimesh.Trimesh(vertices, faces, process=False), ball]).export(
        file_type="ply")
    with pytest.raises(MeshError, match="one object per file") as err:
        load_object(data, "mug.ply")
    assert err.value.code == "several_objects"
    assert err.value.details["area_fraction_per_object"][1] == pytest.approx(0.03, abs=0.005)
    assert err.value.details["gap_m"] == pytest.approx(0.06, abs=0.003)


def _cloud_with_outliers(mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    """n points of the mesh with their normals and 2 % more uniform in its box grown by 5 cm, with random unit
    normals (N, 6)."""
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    rng = np.random.default_rng(seed)
    stray = rng.uniform(points.min(0) - 0.05, points.max(0) + 0.05, (n // 50, 3))
    turned = rng.normal(size=stray.shape)
    turned /= np.linalg.norm(turned, axis=1, keepdims=True)
    return np.vstack([np.hstack([points, mesh.face_normals[face]]), np.hstack([stray, turned])])


def test_outliers_in_a_reference_cloud_grow_no_blobs(objects):
    """A full cloud of the mug with 2 % stray points (random normals): screened Poisson grew closed blobs
    around them, several centimetres off the mug (and moved its box, which the upright frame is built on):
    3 and 5 cm with these seeds."""
    mug = objects["ycb_025_mug"].mesh
    for seed in (2, 3):
        vertices, faces, _ = load_object(_npy(_cloud_with_outliers(mug, 5000, seed)))
        off = closest_points(mug.vertices, mug.faces, vertices[faces].mean(axis=1))[2]
        area = face_areas(vertices, faces)
        assert area[off > 0.005].sum() / area.sum() < 0.005, seed
        assert np.abs(vertices.min(0) - mug.bounds[0]).max() < 0.005, seed
        assert np.abs(vertices.max(0) - mug.bounds[1]).max() < 0.005, seed


def test_a_reference_cloud_with_inward_normals_is_turned_outward(sphere):
    points, face = trimesh.sample.sample_surface(sphere, 2000, seed=0)
    vertices, faces, _ = load_object(_npy(np.hstack([points, -sphere.face_normals[face]])))
    assert trimesh.Trimesh(vertices, faces, process=False).volume == pytest.approx(sphere.volume, rel=0.1)


def test_copies_a_hair_apart_are_welded():
    """A sphere cut into 1000 patches, each with its own vertex copies 1e-7 m off (an exporter's), and a
    triangle soup with 1e-8 or 1e-6 m jitter: the pieces are one surface, not debris dropped one by one."""
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    rng = np.random.default_rng(5)
    label = cKDTree(ball.triangles_center[rng.choice(len(ball.faces), 1000, replace=False)]).query(
        ball.triangles_center)[1]
    vertices, faces, offset = [], [], 0
    for patch in range(label.max() + 1):
        used, inverse = np.unique(ball.faces[label == patch], return_inverse=True)
        vertices.append(ball.vertices[used] + rng.normal(0, 1e-7, 3))
        faces.append(inverse.reshape(-1, 3) + offset)
        offset += len(used)
    soups = [ball.vertices[ball.faces].reshape(-1, 3) + rng.normal(0, jitter, (3 * len(ball.faces), 3))
             for jitter in (1e-8, 1e-6)]
    for v, f in [(np.vstack(vertices), np.vstack(faces)),
                 *[(soup, np.arange(len(soup)).reshape(-1, 3)) for soup in soups]]:
        stored, kept = clean_mesh(v, f)
        assert len(kept) == len(ball.faces) and len(stored) == len(ball.vertices)
        assert mesh_area(stored, kept) == pytest.approx(ball.area, rel=1e-4)
        assert trimesh.Trimesh(stored, kept, process=False).is_watertight


def test_a_tidy_mesh_keeps_its_vertices_in_the_files_order(objects, sphere):
    """Task values are stored per vertex of the stored mesh: a mesh with nothing to clean is stored as the
    file gives it, a handle shell (a second component) included."""
    for vertices, faces in ((sphere.vertices, sphere.faces), load_mesh(objects["pybullet_mug"].mesh_path)):
        stored, kept = clean_mesh(vertices, faces)
        assert np.array_equal(stored, vertices) and np.array_equal(kept, faces)


def test_centimetres_and_inches_are_scaled_and_a_wrong_unit_is_told_the_right_one(objects):
    mug = objects["ycb_025_mug"].mesh  # 15 cm across
    for units, per_metre in (("cm", 100.0), ("in", 1 / 0.0254)):
        data = mug.copy().apply_scale(per_metre).export(file_type="ply")
        vertices, _ = load_mesh(data, units=units)
        assert np.allclose(vertices, mug.vertices, atol=1e-6)
    for per_metre, sent, right in ((100.0, "m", "cm"), (1 / 0.0254, "m", "in"), (1 / 0.0254, "mm", "in"),
                                   (1000.0, "m", "mm"), (1.0, "mm", "m")):
        with pytest.raises(MeshError) as err:
            load_object(mug.copy().apply_scale(per_metre).export(file_type="ply"), "mug.ply", units=sent)
        assert err.value.code == "implausible_size"
        assert str(err.value).split("if the file is in ")[1].split(",")[0] == {
            "m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches"}[right], (per_metre, sent)


def test_a_gltf_is_y_up_by_default(sphere):
    assert default_up(sphere.export(file_type="glb"), "ball.glb").tolist() == [0.0, 1.0, 0.0]
    for kind in ("obj", "ply", "stl", "off"):
        data = sphere.export(file_type=kind)
        data = data.encode() if isinstance(data, str) else data
        assert default_up(data, f"ball.{kind}").tolist() == [0.0, 0.0, 1.0]


def test_a_binary_stl_is_read_by_its_size_whatever_its_header_count(sphere):
    data = sphere.export(file_type="stl")
    count0 = data[:80] + (0).to_bytes(4, "little") + data[84:]
    stale = data[:80] + (7).to_bytes(4, "little") + data[84:]
    for broken in (count0, stale, data + b"\0\0"):
        for name in ("ball.stl", None):
            vertices, faces = load_mesh(broken, name)
            assert len(faces) == len(sphere.faces)
            assert mesh_area(vertices, faces) == pytest.approx(sphere.area, rel=1e-4)


def test_long_thin_faces_are_split_to_the_stored_edge_bound():
    """A CAD box of 12 faces, 20 cm long: stored with no face that has two edges over max_edge_length (4.6 mm,
    2 % of its diagonal), still closed and wound alike, its own 8 corners first, its vertices as many as its
    area needs (a few times as many as equilateral faces of that edge would have)."""
    box = trimesh.creation.box((0.1, 0.2, 0.05))
    vertices, faces, _ = load_object(box.export(file_type="stl"), "box.stl")
    stored = trimesh.Trimesh(vertices, faces, process=False)
    edges = np.sort(np.linalg.norm(vertices[faces[:, [1, 2, 0]]] - vertices[faces], axis=2), axis=1)
    limit = max_edge_length(vertices, faces)
    assert edges[:, 1].max() <= limit < edges[:, 2].max() < 2 * limit
    assert stored.is_watertight and stored.is_winding_consistent
    assert abs(stored.volume / box.volume - 1) < 1e-6 and abs(stored.area / box.area - 1) < 1e-6
    np.testing.assert_allclose(np.unique(vertices[:8], axis=0), np.unique(box.vertices, axis=0))
    assert len(vertices) < 3 * box.area / (0.866 * limit**2)


def test_a_coarse_mesh_carries_a_painted_function_between_its_vertices(objects):
    """The mustard bottle decimated to 100 faces: its task function, stored per vertex and read linearly
    between them, was 0.155 off the GP on the surface on average (and the dataset's length-scale was
    refused, being below the 47 mm vertex spacing)."""
    import open3d as o3d

    mustard = objects["ycb_006_mustard_bottle"]
    dense = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mustard.mesh.vertices)),
                                      o3d.utility.Vector3iVector(np.asarray(mustard.mesh.faces)))
    coarse = dense.simplify_quadric_decimation(target_number_of_triangles=100)
    data = trimesh.Trimesh(np.asarray(coarse.vertices), np.asarray(coarse.triangles)).export(file_type="ply")
    vertices, faces, _ = load_object(data, "coarse.ply")
    task = mustard.tasks["pour"]
    g = task_function(vertices, task.points, task.values, task.lengthscale, faces)
    points, face, barycentric = sample_surface(vertices, faces, 20_000)
    stored = np.einsum("nk,nk->n", barycentric, g[faces[face]])
    direct = task_function(points, task.points, task.values, task.lengthscale)  # the GP at the surface
    assert np.abs(stored - direct).mean() < 0.01


def test_welding_never_collapses_an_edge_even_through_a_chain():
    """A fan whose rim vertices lie 3.9 um apart, each joined to the next by an edge: pairs within the 10 um
    weld distance chain the whole rim (every second vertex is 7.9 um off), which collapsed every face."""
    sections = 1600
    angle = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    rim = np.stack([1e-3 * np.cos(angle), 1e-3 * np.sin(angle), np.zeros(sections)], axis=1)
    vertices = np.vstack([[0.0, 0.0, 0.0], rim])
    step = np.arange(sections)
    faces = np.stack([np.zeros(sections, int), 1 + step, 1 + (step + 1) % sections], axis=1)
    np.testing.assert_array_equal(weld(vertices, faces, WELD_DISTANCE), faces)


def test_welding_costs_one_point_per_vertex_however_often_a_file_repeats_it():
    """An STL repeats a cylinder's cap centre once per section: the pairs of its 6,000 copies took 0.3 GB
    (a 20,000-section file took the server's whole memory); exact copies are now one point first."""
    import tracemalloc

    cylinder = trimesh.creation.cylinder(radius=0.05, height=0.25, sections=6000)
    soup = trimesh.Trimesh(*load_mesh(cylinder.export(file_type="stl"), "c.stl"), process=False)
    tracemalloc.start()
    welded = weld(np.asarray(soup.vertices), np.asarray(soup.faces), WELD_DISTANCE)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6
    assert len(np.unique(welded)) == len(cylinder.vertices)


def test_a_mesh_of_many_slivers_is_refined_within_the_stored_budget():
    """A CAD cylinder of 256 sections (slivers 1 mm wide, 20 cm long) is refined all over within a third of
    MAX_STORED_VERTICES, a closed mesh still, its own vertices first: its slivers are cut along their length
    at once (halving them stopped at 59,000 vertices with faces still too coarse; unbounded it reached
    200,000)."""
    cylinder = trimesh.creation.cylinder(radius=0.04, height=0.2, sections=256)
    vertices, faces, _ = load_object(cylinder.export(file_type="ply"), "cad.ply")
    stored = trimesh.Trimesh(vertices, faces, process=False)
    assert len(cylinder.vertices) < len(vertices) <= MAX_STORED_VERTICES // 3
    assert (np.sort(edge_lengths(vertices, faces), axis=1)[:, 1] <= max_edge_length(vertices, faces)).all()
    assert stored.is_watertight and abs(stored.volume / cylinder.volume - 1) < 1e-6
    np.testing.assert_allclose(vertices[:len(cylinder.vertices)], cylinder.vertices, atol=1e-7)  # float32


def test_a_cloud_sparser_on_one_side_is_meshed_whole():
    """A scan that saw the top of a capsule 16 times denser than its bottom: the least supported Poisson
    surface was cut by a density threshold for the whole cloud, which fell on the sparse bottom (12 % of the
    area lost in holes); it is cut now only where no point backs it (under 1 % lost)."""
    capsule = trimesh.creation.capsule(height=0.1, radius=0.03)
    points, face = trimesh.sample.sample_surface(capsule, 30_000, seed=1)
    below = points[:, 2] < np.median(points[:, 2])
    keep = ~below | (np.arange(len(points)) % 16 == 0)
    cloud = np.hstack([points[keep], capsule.face_normals[face[keep]]])
    vertices, faces, source = load_object(_npy(cloud))
    assert source == "cloud"
    assert mesh_area(vertices, faces) == pytest.approx(capsule.area, rel=0.02)
