"""GPIS shape estimation: the kernel and eq. (2), free space and symmetry, the sparse isosurface, and whole
reconstructions of synthetic spheres and of a real dataset view."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from skimage.measure import marching_cubes

from bench.dataset import DEFAULT_DATASET, by_name, chamfer_mm, load_dataset
from pipeline.cloud import Cloud, CloudError
from pipeline.cloud_clean import clean_cloud
from pipeline.freespace import FreeSpace, find_symmetry, normal_lines_meeting
from pipeline.gpis import GPIS, pairwise_distances, thin_plate_kernel
from pipeline.isosurface import signed_volume, sparse_marching_cubes
from pipeline.reconstruct import GPISParams, reconstruct

RADIUS = 0.05
CENTRE = np.array([0.0, 0.0, RADIUS])  # a ball resting on the table z = 0
CAMERA = np.array([0.45, 0.1, 0.35])
TABLE = np.array([0.0, 0.0, 1.0, 0.0])


def _sphere(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return CENTRE + RADIUS * d / np.linalg.norm(d, axis=1, keepdims=True)


def _seen_from(points: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """The points of the sphere a camera at ``camera`` sees (a convex body: those facing it)."""
    return points[np.einsum("ij,ij->i", points - CENTRE, camera - points) > 0]


def _closed(faces: np.ndarray) -> bool:
    """Every edge is shared by exactly two faces."""
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


# ------------------------------------------------------------------------------------------------------
# the GP (eq. 2)
# ------------------------------------------------------------------------------------------------------

def test_kernel_matches_its_formula():
    R = 0.7
    r = np.linspace(0.0, R, 101)
    formula = 2 * r**3 - 3 * R * r**2 + R**3
    np.testing.assert_allclose(thin_plate_kernel(r, R), formula, rtol=1e-12, atol=1e-15)
    assert thin_plate_kernel(np.array(0.0), R) == pytest.approx(R**3)
    assert thin_plate_kernel(np.array(R), R) == pytest.approx(0.0, abs=1e-15)
    assert (np.diff(thin_plate_kernel(r, R)) < 0).all()  # decreasing with distance up to R


@pytest.fixture(scope="module")
def gp_data() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (300, 3))
    y = np.sin(2 * X[:, 0]) * X[:, 1] + 0.3 * X[:, 2]
    noise = np.full(300, 1e-6)
    return X, y, noise


def test_mean_and_variance_follow_eq_2(gp_data):
    X, y, noise = gp_data
    gp = GPIS.fit(X, y, noise)
    R = pairwise_distances(X, X).max()
    assert gp.R == pytest.approx(R)
    A = thin_plate_kernel(pairwise_distances(X, X), R) + np.diag(noise)
    Q = np.random.default_rng(4).uniform(-1.5, 1.5, (200, 3))
    k = thin_plate_kernel(pairwise_distances(X, Q), R)  # (n, q)
    mean = k.T @ np.linalg.solve(A, y)
    variance = R**3 - np.einsum("nq,nq->q", k, np.linalg.solve(A, k))
    np.testing.assert_allclose(gp.mean(Q), mean, atol=1e-8 * np.abs(mean).max())
    np.testing.assert_allclose(gp.variance(Q), np.maximum(variance, 0), atol=1e-8 * R**3)


def test_mean_interpolates_the_labels(gp_data):
    X, y, noise = gp_data
    gp = GPIS.fit(X, y, noise)
    assert np.abs(gp.mean(X) - y).max() < 1e-3 * np.abs(y).max()


def test_variance_small_at_data_and_growing_away():
    """Training points on a unit sphere and the corners of a box around it (as in a GPIS): along a ray from
    the surface outwards the variance grows from nearly nothing."""
    surface = (_sphere(400, seed=7) - CENTRE) / RADIUS
    corners = 3.0 * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    X = np.vstack([surface, corners])
    gp = GPIS.fit(X, np.r_[np.zeros(400), np.full(8, 2.0)], 1e-6)
    at_data = gp.variance(surface)
    assert at_data.max() < 1e-4 * gp.R**3
    direction = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])
    ray = np.outer(np.linspace(1.0, 2.5, 16), direction)
    v = gp.variance(ray)
    assert (np.diff(v[1:]) > 0).all()
    assert v[-1] > 1000 * at_data.max()


def test_indefinite_kernel_is_solved():
    """Dense clusters make the thin-plate matrix indefinite: the LDL^T solve must still be exact."""
    X = np.vstack([_sphere(400, seed=5), _sphere(400, seed=6) * 1.02])
    y = np.r_[np.zeros(400), np.full(400, 0.001)]
    A = thin_plate_kernel(pairwise_distances(X, X), pairwise_distances(X, X).max()) + 1e-10 * np.eye(800)
    assert np.linalg.eigvalsh(A).min() < 0  # Cholesky would fail here
    gp = GPIS.fit(X, y, 1e-10)
    np.testing.assert_allclose(A @ gp.alpha, y, atol=1e-9)


# ------------------------------------------------------------------------------------------------------
# free space, symmetry, isosurface
# ------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def seen_half() -> np.ndarray:
    return _seen_from(_sphere(3000, seed=1), CAMERA)


def test_free_space_in_front_off_silhouette_and_unknown_behind(seen_half):
    free = FreeSpace.from_view(seen_half, CAMERA)
    towards = (CAMERA - CENTRE) / np.linalg.norm(CAMERA - CENTRE)
    in_front = CENTRE + (RADIUS + 0.02) * towards
    behind = CENTRE - 0.5 * RADIUS * towards  # inside the ball, hidden
    side = CENTRE + np.cross(towards, [0, 0, 1]) / np.linalg.norm(np.cross(towards, [0, 0, 1])) * 2 * RADIUS
    clearance = free.clearance(np.array([in_front, behind, side]))
    assert clearance[0] == pytest.approx(0.02, abs=0.006)
    assert clearance[1] < 0
    assert clearance[2] == np.inf


def test_two_views_see_the_union_of_their_free_space_in_any_frame(seen_half):
    """SeenSpace: a point behind the ball for one camera and in front of it for the other is free; a point
    inside the ball is free for neither. Moved to another frame (to_frame), every clearance stays the same."""
    from pipeline.baselines import Frame
    from pipeline.freespace import SeenSpace

    opposite = CAMERA * [-1.0, -1.0, 1.0]  # the other side of the ball, as high
    views = SeenSpace((FreeSpace.from_view(seen_half, CAMERA),
                       FreeSpace.from_view(_seen_from(_sphere(3000, seed=2), opposite), opposite)))
    towards = (CAMERA - CENTRE) / np.linalg.norm(CAMERA - CENTRE)
    behind_first = CENTRE - (RADIUS + 0.02) * towards  # hidden from the first camera, seen by the second
    inside = CENTRE + 0.3 * RADIUS * towards
    first_alone = views.views[0].clearance(np.array([behind_first, inside]))
    both = views.clearance(np.array([behind_first, inside]))
    assert first_alone[0] < 0 < both[0] and both[1] < 0
    assert views.cameras.tolist() == [CAMERA.tolist(), opposite.tolist()]
    turn = Rotation.from_euler("zx", [137, 20], degrees=True).as_matrix()
    frame = Frame(turn, np.array([0.3, -0.2, 0.75]))
    X = CENTRE + np.random.default_rng(3).normal(0, RADIUS, (500, 3))
    moved = views.to_frame(frame).clearance(frame.to_canonical(X))
    here = views.clearance(X)
    assert np.array_equal(np.isfinite(moved), np.isfinite(here))
    np.testing.assert_allclose(moved[np.isfinite(here)], here[np.isfinite(here)], atol=1e-12)


def test_symmetry_axis_of_a_seen_ball(seen_half):
    free = FreeSpace.from_view(seen_half, CAMERA)
    symmetry = find_symmetry(seen_half, np.array([0.0, 0.0, 1.0]), free, margin=0.002)
    assert np.linalg.norm(symmetry.centre[:2] - CENTRE[:2]) < 0.004
    assert symmetry.violations < 0.1  # only grazing points at the silhouette


def test_symmetry_axis_of_a_can_seen_from_the_table_height():
    """A camera below the top of a can sees its side only: free space then allows a wide range of axis
    depths, and the side's normals, which all point at the axis, pick it."""
    rng = np.random.default_rng(4)
    angle, z = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(0.0, 0.12, 4000)
    axis = np.array([0.02, -0.01])
    normals = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    side = np.column_stack([axis + 0.035 * normals[:, :2], z])
    camera = np.array([0.5, 0.15, 0.1])
    seen = np.einsum("ij,ij->i", normals, camera - side) > 0
    free = FreeSpace.from_view(side[seen], camera)
    up = np.array([0.0, 0.0, 1.0])
    error = {}
    for name, given in (("normals", normals[seen]), ("free space only", None)):
        symmetry = find_symmetry(side[seen], up, free, margin=0.002, normals=given)
        error[name] = np.linalg.norm(symmetry.centre[:2] - axis)
    assert error["normals"] < 0.003
    assert error["free space only"] > 0.006  # what the view alone leaves open


def test_normal_lines_meet_on_the_axis_despite_a_handle():
    """Normals of a body of revolution all point at its axis; a third of the lines (a handle's) miss it and
    are trimmed away."""
    rng = np.random.default_rng(7)
    axis = np.array([0.1, -0.2])
    angle = rng.uniform(-1.2, 1.2, 300)
    directions = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    through = axis + 0.04 * directions
    handle = rng.uniform(-1.2, 1.2, 100)
    directions = np.vstack([directions, np.stack([np.cos(handle), np.sin(handle)], axis=1)])
    through = np.vstack([through, axis + [0.06, 0.0] + rng.normal(0, 0.01, (100, 2))])
    meeting, distance = normal_lines_meeting(through, directions)
    assert np.linalg.norm(meeting - axis) < 0.001
    assert distance < 0.001


def test_sparse_marching_cubes_equals_the_dense_grid():
    """Refining only near the crossing gives the mesh a dense evaluation gives, with far fewer evaluations."""
    def field(q):  # a torus, signed distance
        return np.hypot(np.hypot(q[:, 0], q[:, 1]) - 0.04, q[:, 2]) - 0.012

    lo, hi, cell = np.array([-0.08, -0.08, -0.04]), np.array([0.08, 0.08, 0.04]), 0.002
    vertices, faces, info = sparse_marching_cubes(field, lo, hi, cell)
    shape = info["fine_shape"]
    grid = lo + np.argwhere(np.ones(shape, bool)) * cell
    dense_v, dense_f, _, _ = marching_cubes(field(grid).reshape(shape), 0.0, spacing=(cell,) * 3,
                                            allow_degenerate=False)
    dense_v += lo
    assert info["n_evaluations"] < 0.3 * np.prod(shape)
    assert len(vertices) == len(dense_v) and len(faces) == len(dense_f)
    assert cKDTree(dense_v).query(vertices)[0].max() < 1e-9
    assert _closed(faces) and signed_volume(vertices, faces) > 0
    assert np.abs(field(vertices)).max() < 0.2 * cell


# ------------------------------------------------------------------------------------------------------
# whole reconstructions
# ------------------------------------------------------------------------------------------------------

def test_full_sphere_within_a_millimetre():
    cloud = clean_cloud(Cloud(_sphere(4000)), target_points=400)  # no table, no camera
    result = reconstruct(cloud)
    radial = np.linalg.norm(result.vertices - CENTRE, axis=1) - RADIUS
    assert np.abs(radial).mean() < 0.001
    assert np.abs(radial).max() < 0.002
    assert _closed(result.faces) and signed_volume(result.vertices, result.faces) > 0
    outward = np.einsum("ij,ij->i", result.normals, (result.vertices - CENTRE) / RADIUS)
    assert (outward > 0.9).mean() > 0.98
    assert (result.variance >= 0).all() and len(result.variance) == len(result.vertices)
    assert result.diagnostics["n_free"] == 0 and result.diagnostics["symmetry_centre"] is None


@pytest.fixture(scope="module")
def half_sphere():
    points = _seen_from(_sphere(6000, seed=2), CAMERA)
    cloud = clean_cloud(Cloud(points), target_points=400, viewpoint=CAMERA, support_plane=TABLE)
    return cloud, reconstruct(cloud, support_plane=TABLE, viewpoint=CAMERA)


@pytest.mark.parametrize("use_view", [True, False])
def test_half_sphere_closed_with_more_variance_unseen(half_sphere, use_view):
    cloud, with_view = half_sphere
    result = with_view if use_view else reconstruct(cloud)
    assert _closed(result.faces) and signed_volume(result.vertices, result.faces) > 0
    distance = cKDTree(cloud.points).query(result.vertices)[0]
    seen, unseen = distance < 0.002, distance > 0.01
    assert np.median(result.variance[unseen]) > 3 * np.median(result.variance[seen])
    if use_view:  # free space and the symmetric completion bring the back to the ball
        assert result.diagnostics["symmetry_centre"] is not None and result.diagnostics["n_free"] > 0
        radial = np.linalg.norm(result.vertices - CENTRE, axis=1) - RADIUS
        assert np.abs(radial[result.vertices[:, 2] > 0.01]).mean() < 0.002
        assert result.vertices[:, 2].min() > -0.001  # clipped at the table


def test_viewpoint_without_table(half_sphere):
    """Free space alone (no up: no symmetric completion, no clip) still gives a closed shape on the ball."""
    cloud, _ = half_sphere
    result = reconstruct(cloud, viewpoint=CAMERA)
    assert result.diagnostics["n_free"] > 0 and result.diagnostics["symmetry_centre"] is None
    assert _closed(result.faces)
    seen = cKDTree(cloud.points).query(result.vertices)[0] < 0.002
    assert np.abs(np.linalg.norm(result.vertices[seen] - CENTRE, axis=1) - RADIUS).mean() < 0.001


def test_tiny_object_keeps_resolution():
    points = CENTRE + (_sphere(2000) - CENTRE) * 0.1  # a 1 cm bead
    result = reconstruct(clean_cloud(Cloud(points), target_points=300))
    assert result.diagnostics["fine_cell_m"] < 0.0006
    assert np.abs(np.linalg.norm(result.vertices - CENTRE, axis=1) - 0.1 * RADIUS).mean() < 0.0003


def test_deterministic(half_sphere):
    cloud, first = half_sphere
    again = reconstruct(cloud, support_plane=TABLE, viewpoint=CAMERA)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(first.variance, again.variance)


def test_any_frame(half_sphere):
    """The table's normal, not the z axis, is up: the same scene in a turned frame gives the same shape."""
    cloud, first = half_sphere
    rotation = Rotation.from_euler("xyz", [70, -25, 40], degrees=True).as_matrix()
    shift = np.array([0.3, -0.2, 0.5])
    turned = Cloud(cloud.points @ rotation.T + shift, cloud.normals @ rotation.T)
    normal = rotation @ TABLE[:3]
    plane = np.r_[normal, -normal @ shift]
    result = reconstruct(turned, support_plane=plane, viewpoint=rotation @ CAMERA + shift)
    back = (result.vertices - shift) @ rotation
    assert result.diagnostics["symmetry_centre"] is not None
    radial = np.linalg.norm(back - CENTRE, axis=1) - RADIUS
    assert np.abs(radial[back[:, 2] > 0.01]).mean() < 0.002
    assert back[:, 2].min() > -0.001


def test_bad_inputs(half_sphere):
    cloud, _ = half_sphere
    with pytest.raises(CloudError) as info:
        reconstruct(Cloud(cloud.points))
    assert "clean_cloud" in str(info.value)
    with pytest.raises(CloudError) as info:
        reconstruct(cloud, support_plane=np.array([0.0, 0.0, 0.0, 1.0]))
    assert info.value.code == "invalid_support_plane"
    with pytest.raises(CloudError) as info:
        reconstruct(cloud, support_plane=np.array([0.0, 0.0, 1.0]))
    assert info.value.code == "invalid_support_plane"
    with pytest.raises(CloudError) as info:
        reconstruct(cloud, viewpoint=np.array([0.0, np.nan, 1.0]))
    assert info.value.code == "invalid_viewpoint"


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_a_robot_frame_does_not_change_the_surface():
    """A real mug view, as a robot with its table 70 cm up and its axes turned would send it: the cleaned
    cloud keeps the same points and the surface is the same one (it was built along the world's axes before,
    and moved by 2 mm on average)."""
    view = by_name(load_dataset())["ycb_025_mug"].views()[1]
    rotation = Rotation.from_euler("z", 50, degrees=True).as_matrix()
    shift = np.array([0.4, -0.2, 0.7])
    world = clean_cloud(Cloud(view.points), viewpoint=view.viewpoint, support_plane=TABLE)
    normal = rotation @ TABLE[:3]
    plane, camera = np.r_[normal, -normal @ shift], rotation @ view.viewpoint + shift
    robot = clean_cloud(Cloud(view.points @ rotation.T + shift), viewpoint=camera, support_plane=plane)
    same = cKDTree(world.points).query((robot.points - shift) @ rotation)[0] < 1e-9
    assert same.all()
    first = reconstruct(world, TABLE, view.viewpoint)
    turned = reconstruct(Cloud(world.points @ rotation.T + shift, world.normals @ rotation.T), plane, camera)
    back = (turned.vertices - shift) @ rotation
    gap = np.r_[cKDTree(first.vertices).query(back)[0], cKDTree(back).query(first.vertices)[0]]
    assert gap.mean() < 0.0006


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
@pytest.mark.parametrize("name, index, limit_mm",
                         [("ycb_006_mustard_bottle", 1, 3.0), ("ycb_017_orange", 0, 2.5)])
def test_real_view(name, index, limit_mm):
    """A bottle, and an orange whose lowest seen point is well above the table: closed, and close to the
    true mesh."""
    obj = by_name(load_dataset())[name]
    view = obj.views()[index]
    cloud = clean_cloud(Cloud(view.points), viewpoint=view.viewpoint, support_plane=view.support_plane)
    result = reconstruct(cloud, support_plane=view.support_plane, viewpoint=view.viewpoint,
                         params=GPISParams())
    T = view.T_world_object
    true_vertices = obj.mesh.vertices @ T[:3, :3].T + T[:3, 3]
    assert chamfer_mm(result.vertices, result.faces, true_vertices, np.asarray(obj.mesh.faces)) < limit_mm
    assert result.diagnostics["symmetry_centre"] is not None
    assert _closed(result.faces)
    # the completed back is a guess, and the variance says so: well up the normalised scale of eq. (8)
    v_tilde = (result.variance - result.variance.min()) / np.ptp(result.variance)
    distance = cKDTree(view.points).query(result.vertices)[0]
    assert np.median(v_tilde[distance > 0.01]) > 0.1 > 10 * np.median(v_tilde[distance < 0.003])


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_no_ghost_surface_behind_an_object_without_a_symmetric_completion():
    """The power drill's view 1: no symmetric completion, so only the exterior box says the unseen space
    behind is outside. With the box's corners, edge midpoints and face centres alone the field dipped below
    zero between them, a ghost sheet out to the box (Chamfer 7.3 mm, a tenth of the surface more than 25 mm
    from the drill); the lattice on the box's faces keeps it out."""
    obj = by_name(load_dataset())["ycb_035_power_drill"]
    view = obj.views()[1]
    cloud = clean_cloud(Cloud(view.points), viewpoint=view.viewpoint, support_plane=view.support_plane)
    true_vertices = view.to_world(np.asarray(obj.mesh.vertices))
    result = reconstruct(cloud, view.support_plane, view.viewpoint)
    assert result.diagnostics["symmetry_centre"] is None
    assert chamfer_mm(result.vertices, result.faces, true_vertices, np.asarray(obj.mesh.faces)) < 4.0
    assert np.percentile(cKDTree(true_vertices).query(result.vertices)[0], 90) < 0.015


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_a_handle_does_not_pull_the_symmetry_axis_off_the_body():
    """The pitcher's view 0 shows its handle: the handle's turned twin lands in seen-free space wherever the
    axis is, and the fewest such points lie 4-5 mm off the body's axis. Its normals meet on the axis."""
    obj = by_name(load_dataset())["ycb_019_pitcher_base"]
    view = obj.views()[0]
    cloud = clean_cloud(Cloud(view.points), viewpoint=view.viewpoint, support_plane=view.support_plane)
    spacing = float(np.median(cKDTree(cloud.points).query(cloud.points, k=2)[0][:, 1]))
    free = FreeSpace.from_view(cloud.points, view.viewpoint)
    up = view.support_plane[:3]
    T = view.T_world_object
    axis = T[:3, :3] @ np.asarray(obj.record["frame"]["origin"]) + T[:3, 3]  # a point of the body's axis
    symmetry = find_symmetry(cloud.points, up, free, max(spacing, 0.002), cloud.normals)
    assert np.linalg.norm((symmetry.centre - axis)[:2]) < 0.0015
    free_space_only = find_symmetry(cloud.points, up, free, max(spacing, 0.002))
    assert np.linalg.norm((free_space_only.centre - axis)[:2]) > 0.003


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_command_line_writes_the_mesh(tmp_path, capsys):
    import trimesh

    from cli import main

    out = tmp_path / "mesh.ply"
    cloud = DEFAULT_DATASET / "clouds" / "ycb_011_banana__view0.npz"
    assert main(["reconstruct", "--cloud", str(cloud), "--support-plane", "0", "0", "1", "0",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "vertices:" in printed and str(out.resolve()) in printed
    mesh = trimesh.load(out, process=False)
    assert len(mesh.vertices) > 500
    assert main(["reconstruct", "--cloud", str(tmp_path / "missing.npy"), "--out", str(out)]) == 2
    capsys.readouterr()
    # what tigrasp plan and the service refuse, and outputs it cannot write: one line on stderr, no traceback
    table = ["--support-plane", "0", "0", "1", "0"]
    for extra, says in ((["--viewpoint", "0.3", "0", "-0.5"], "(invalid_viewpoint)"),
                        (["--points", "0"], "--points must be at least 50"),
                        (["--out", str(tmp_path / "mesh.obj")], "--out must be a .ply file"),
                        (["--out", str(out / "under_a_file.ply")], "could not write the mesh")):
        flags = ["--out", str(out)] + extra if "--out" not in extra else extra
        assert main(["reconstruct", "--cloud", str(cloud), *table, *flags]) == 2, extra
        printed = capsys.readouterr()
        assert says in printed.err and "Traceback" not in printed.err, (extra, printed.err)


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_command_line_reconstructs_two_views_together(tmp_path, capsys):
    """--cloud A --cloud B: two views of the mug in one frame (view 1 moved into view 0's placement), each
    with the camera in its file, give one mesh on the true surface."""
    import trimesh

    from bench.dataset import by_name, load_dataset
    from cli import main

    mug = by_name(load_dataset(DEFAULT_DATASET))["ycb_025_mug"]
    first, second = mug.views()[:2]
    both = first.merged_with(second)
    files = []
    for k, (points, camera) in enumerate(((first.points, first.T_world_camera),
                                          (both.points[len(first.points):], both.T_world_camera))):
        files.append(tmp_path / f"view{k}.npz")
        np.savez(files[-1], points=points, T_world_camera=camera)
    out = tmp_path / "both.ply"
    clouds = ["--cloud", str(files[0]), "--cloud", str(files[1])]
    assert main(["reconstruct", *clouds, "--support-plane", "0", "0", "1", "0", "--out", str(out)]) == 0
    assert "read from 2 view(s)" in capsys.readouterr().out
    mesh = trimesh.load(out, process=False)
    distance, _ = cKDTree(first.to_world(np.asarray(mug.mesh.vertices))).query(mesh.vertices)
    assert np.median(distance) < 0.003


@pytest.mark.skipif(not (DEFAULT_DATASET / "index.json").exists(), reason="dataset not present")
def test_a_second_view_brings_the_surface_closer():
    """bench reconstruct --pair-views on the lemon: each pair of views, reconstructed together, is closer to
    the true mesh (Chamfer) than either view alone."""
    from bench.dataset import by_name, load_dataset
    from bench.reconstruct import bench_reconstruct

    lemon = [by_name(load_dataset(DEFAULT_DATASET))["ycb_014_lemon"]]
    alone = {c["view"]: c["chamfer_mm"] for c in bench_reconstruct(lemon)["cases"]}
    pairs = {c["view"]: c["chamfer_mm"] for c in bench_reconstruct(lemon, pair_views=True)["cases"]}
    assert sorted(pairs) == ["view0+view1", "view1+view2", "view2+view0"]
    for name, chamfer in pairs.items():
        first, second = name.split("+")
        assert chamfer < min(alone[first], alone[second]), (name, chamfer, alone)
