"""Transfer: self-transfer to a rotated, scaled, re-tessellated copy with every method; the orientation term
on a mirror-symmetric shape; the reference model's bytes; a real GPIS reconstruction of a mug; the region;
errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from bench.dataset import DEFAULT_DATASET, by_name, function_mae, load_dataset
from pipeline import baselines as bl
from pipeline import fmap
from pipeline.cloud import Cloud
from pipeline.cloud_clean import clean_cloud
from pipeline.mesh_formats import load_mesh
from pipeline.region import RegionError, graspable_region, utility
from pipeline.transfer import ReferenceModel, TransferError, prepare_reference, transfer


@pytest.fixture(scope="module", autouse=True)
def one_blas_thread():
    with threadpool_limits(limits=1):  # as the workers run: threads oversubscribe the shared cores
        yield


def bumpy(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid (metres) with a large bump at +x and a small one at +y: its only symmetry is the mirror
    z -> -z, so a map can be right or mirrored, as between two mugs."""
    d = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    def bump(direction: list[float]) -> np.ndarray:
        return np.exp(-((d - direction) ** 2).sum(1) / 0.08)

    r = 1 + 0.35 * bump([1, 0, 0]) + 0.2 * bump([0, 1, 0])
    vertices = d * r[:, None] * [0.05, 0.04, 0.03]
    vertices[:, 2] -= vertices[:, 2].min()  # standing on z = 0
    return vertices, np.asarray(mesh.faces)


def upper(vertices: np.ndarray) -> np.ndarray:
    """A task function that tells top from bottom (and so a map from its mirror image): (V,) in [0, 1]."""
    return 1.0 / (1.0 + np.exp(-(vertices[:, 2] - 0.03) / 0.005))


@pytest.fixture(scope="module")
def shape():
    vertices, faces = bumpy(trimesh.creation.icosphere(subdivisions=4))
    return vertices, faces, prepare_reference(vertices, faces, up=(0, 0, 1))


@pytest.fixture(scope="module")
def copy():
    """The shape re-tessellated (a UV sphere), scaled by 1.3, turned about gravity and moved; the table is
    z = 0 in its frame, and the camera saw the half facing +x (after the turn)."""
    vertices, faces = bumpy(trimesh.creation.uv_sphere(count=[40, 40]))
    theta = 0.9
    R = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    moved = 1.3 * vertices @ R.T + [0.4, -0.1, 0.0]
    normals = trimesh.Trimesh(moved, faces, process=False).vertex_normals
    seen = normals[:, 0] > 0.1
    target = trimesh.Trimesh(moved, faces, process=False)
    return target, moved[seen], upper(vertices), [0.0, 0.0, 1.0, 0.0]


@pytest.mark.parametrize(("method", "limit"), [("default", 0.03), ("icp", 0.03), ("cpd", 0.08), ("fm", 0.06)])
def test_transfer_to_rotated_scaled_retessellated_copy(shape, copy, method, limit):
    vertices, _, model = shape
    target, observed, truth, plane = copy
    result = transfer(model, upper(vertices), target, observed, plane, method)
    assert result.method == method
    assert result.values.shape == (len(target.vertices),)
    assert 0.0 <= result.values.min() and result.values.max() <= 1.0
    assert np.abs(result.values - truth).mean() < limit


def test_orientation_term_keeps_the_mirror_away(shape, copy):
    vertices, faces, model = shape
    target, _, truth, _ = copy
    source = model.spectrum
    target_spectrum = fmap.spectrum(target.vertices, target.faces, 60)
    errors = {}
    for reversing in (False, True):
        params = fmap.FMParams(orient_reversing=reversing)
        target_wks = fmap.wks(target_spectrum)[:, ::5]
        p2p, _ = fmap.functional_map(source, target_spectrum, model.wks[:, ::5], target_wks, params)
        errors[reversing] = np.abs((model.to_working @ upper(vertices))[p2p] - truth).mean()
    assert errors[False] < 0.05  # orientation-preserving: top stays top
    assert errors[True] > 0.5  # asking for the orientation-reversing map gives the mirror: the term decides


def test_the_papers_transfer_does_not_depend_on_what_ran_before(shape, copy):
    """ARPACK, left to itself, starts each eigensolve from a seed that advances with every call, which flipped
    eigenvectors and moved the fitted map (values up to 0.037 apart between two identical requests)."""
    vertices, _, model = shape
    target, observed, _, plane = copy
    first = transfer(model, upper(vertices), target, observed, plane, "fm").values
    fmap.spectrum(target.vertices, target.faces, 30)  # another request's eigensolve in between
    again = transfer(model, upper(vertices), target, observed, plane, "fm").values
    np.testing.assert_array_equal(first, again)


def test_reference_model_round_trips_through_bytes(shape, copy):
    vertices, _, model = shape
    data = model.to_bytes()
    assert b"pickle" not in data[:200]
    again = ReferenceModel.from_bytes(data)
    for name in ("vertices", "faces", "samples", "evecs", "wks", "working_vertices", "view_signatures"):
        np.testing.assert_array_equal(getattr(again, name), getattr(model, name))
    assert (again.to_working != model.to_working).nnz == 0
    assert again.meta == model.meta
    target, observed, _, plane = copy
    a = transfer(model, upper(vertices), target, observed, plane, "icp").values
    b = transfer(again, upper(vertices), target, observed, plane, "icp").values
    np.testing.assert_allclose(a, b)


def test_corrupt_model_bytes_are_refused():
    with pytest.raises(TransferError) as err:
        ReferenceModel.from_bytes(b"not a model")
    assert err.value.code == "invalid_reference_model"


def reconstructed_view(test_name: str, reference_name: str, index: int) -> tuple:
    """(test object, reference object, its view ``index``, the cleaned cloud, its GPIS reconstruction), as a
    robot's request would make them (table z = 0, camera known)."""
    from pipeline.reconstruct import reconstruct

    objects = by_name(load_dataset(DEFAULT_DATASET))
    test, ref = objects[test_name], objects[reference_name]
    view = test.views()[index]
    cloud = clean_cloud(Cloud(view.points), viewpoint=view.viewpoint, support_plane=view.support_plane)
    return test, ref, view, cloud, reconstruct(cloud, view.support_plane, view.viewpoint)


def model_of(obj) -> ReferenceModel:
    return prepare_reference(*load_mesh(obj.mesh_path), up=obj.up)


@pytest.fixture(scope="module")
def mug_view():
    test, ref, view, cloud, recon = reconstructed_view("pybullet_mug", "ycb_025_mug", 0)
    return test, ref, view, cloud, recon, {o.name: model_of(o) for o in (test, ref)}


@pytest.mark.parametrize(("mode", "limit"), [("self", 0.03), ("class", 0.08)])
def test_real_reconstruction_of_a_mug(mug_view, mode, limit):
    test, ref, view, cloud, recon, models = mug_view
    source = test if mode == "self" else ref
    values = np.stack([source.function(t) for t in ("drink", "handover")], axis=1)
    result = transfer(models[source.name], values, recon, cloud.points, view.support_plane,
                      viewpoint=view.viewpoint, scale=mode == "class")
    for i, task in enumerate(("drink", "handover")):  # drink = the handle: the mirror side would fail it
        mae, _ = function_mae(view.to_object(view.points), view.to_object(recon.vertices),
                              result.values[:, i], np.asarray(test.mesh.vertices), test.function(task))
        assert mae < limit, (task, mae)


def test_transfer_errors(shape, copy):
    vertices, _, model = shape
    target, observed, _, plane = copy
    f = upper(vertices)
    cases = [
        (dict(method="magic"), "invalid_method"),
        (dict(values=f[:-1]), "invalid_values"),
        (dict(values=np.full_like(f, np.nan)), "invalid_values"),
        (dict(target=trimesh.Trimesh(np.zeros((2, 3)), np.zeros((0, 3), int), process=False)),
         "invalid_target"),
        (dict(observed=np.zeros((2, 3))), "invalid_observed_points"),
    ]
    for change, code in cases:
        args = {"values": f, "target": target, "observed": observed, "method": "icp", **change}
        with pytest.raises(TransferError) as err:
            transfer(model, args["values"], args["target"], args["observed"], plane, args["method"])
        assert err.value.code == code


def test_utility_and_regions():
    g = np.array([0.9, 0.9, 0.2, 0.7])
    variance = np.array([0.0, 1.0, 0.5, 0.25])
    u = utility(g, variance, 0.8)
    np.testing.assert_allclose(u, [0.9, 0.9 * 0.2, 0.2 * 0.6, 0.7 * 0.8])  # eq. (8)
    observed = np.array([False, True, True, True])
    assert graspable_region("uncertainty", g, u, 0.5, observed).tolist() == [True, False, False, True]
    assert graspable_region("observed", g, u, 0.5, observed).tolist() == [False, True, False, True]
    assert graspable_region("reconstruction", g, u, 0.5, observed).tolist() == [True, True, False, True]
    np.testing.assert_allclose(utility(g, np.ones(4), 0.8), g)  # constant variance: nothing to discount
    for call, code in [(lambda: utility(g, variance, 1.5), "invalid_k_u"),
                       (lambda: utility(g, variance[:2], 0.5), "shape_mismatch"),
                       (lambda: graspable_region("nowhere", g, u, 0.5, observed), "invalid_region"),
                       (lambda: graspable_region("observed", g, u, 1.0, observed), "invalid_epsilon")]:
        with pytest.raises(RegionError) as err:
            call()
        assert err.value.code == code


def test_far_points_are_not_matched(shape):
    """The readout never invents values far from the reference: a uniform function stays uniform."""
    vertices, faces, model = shape
    ones = np.ones(len(vertices))
    assert np.allclose(model.to_working @ ones, 1.0)
    assert cKDTree(model.samples).query(model.frame.to_canonical(vertices))[0].max() < 0.01


def test_icp_start_with_no_pair_in_reach_stays_put():
    """A start whose points all lie beyond the trim distance (seen on a 35 % cut) must not break the solve."""
    from pipeline import baselines as bl

    rng = np.random.default_rng(0)
    ref = rng.normal(size=(300, 3)) * 0.05
    normals = ref / np.linalg.norm(ref, axis=1, keepdims=True)
    for anisotropic in (False, True):
        for scale in (False, True):
            (pose,) = bl.icp([bl.Pose(0.3)], ref[:50] + 1.0, ref[:0], cKDTree(ref), ref, normals, 4,
                             bl.AlignParams(anisotropic=anisotropic), scale, np.zeros(2))
            assert pose.theta == pytest.approx(0.3) and np.allclose(pose.log_s, 0.0)



def test_fixed_height_pins_the_vertical_scale_and_fits_the_horizontal_one():
    """ICP with fixed_height keeps s_z where it starts (the measured height) though the data pull it, and
    still fits s_xy; without it s_z follows the data."""
    from pipeline import baselines as bl

    rng = np.random.default_rng(1)
    angle, z = rng.uniform(0, 2 * np.pi, 1500), rng.uniform(0.0, 0.1, 1500)
    side = np.column_stack([0.03 * np.cos(angle), 0.03 * np.sin(angle), z])  # a can: side and lid
    radius = 0.03 * np.sqrt(rng.uniform(0, 1, 500))
    lid = np.column_stack([radius * np.cos(angle[:500]), radius * np.sin(angle[:500]), np.full(500, 0.1)])
    ref = np.vstack([side, lid])
    normals = np.vstack([np.column_stack([np.cos(angle), np.sin(angle), np.zeros_like(z)]),
                         np.tile([0.0, 0.0, 1.0], (500, 1))])
    target = ref[::3] * [1.2, 1.2, 1.45]
    start = np.array([0.0, np.log(1.4)])
    fits = {}
    for fixed in (False, True):
        params = bl.AlignParams(fixed_height=fixed, anisotropy_sigma=2.0)
        (pose,) = bl.icp([bl.Pose(0.0, log_s=start.copy())], target, target[:0], cKDTree(ref), ref, normals,
                         15, params, True, start)
        fits[fixed] = np.exp(pose.log_s)
    assert fits[True][1] == pytest.approx(1.4, abs=1e-6)
    assert 1.1 < fits[True][0] < 1.25  # from 1.0 towards 1.2; the prior around the start holds it back
    assert fits[False][1] == pytest.approx(1.45, abs=0.01)

@pytest.fixture(scope="module")
def pitcher_view():
    test, ref, view, cloud, recon = reconstructed_view("ycb_019_pitcher_base", "ycb_025_mug", 0)
    return test, ref, view, cloud, recon, model_of(ref)


def test_height_is_seen_only_when_the_camera_saw_above_the_top(pitcher_view):
    from pipeline.request import prepare_request

    _, _, view, cloud, recon, _ = pitcher_view
    seen = prepare_request(recon, cloud.points, view.support_plane, viewpoint=view.viewpoint)
    assert seen.height_seen()
    below = view.viewpoint * np.array([1.0, 1.0, -1.0])  # a camera under the table saw nothing above the top
    assert not prepare_request(recon, cloud.points, view.support_plane, viewpoint=below).height_seen()
    assert not prepare_request(recon, cloud.points, view.support_plane).height_seen()  # no camera


def test_class_transfer_across_proportions_mug_to_pitcher(pitcher_view):
    """The pitcher is about 1.5 times the mug's width and 3 times its height: with the height seen, the
    alignment must leave the class's proportions and find the handle."""
    test, ref, view, cloud, recon, model = pitcher_view
    values = np.stack([ref.function(t) for t in ("drink", "handover")], axis=1)
    result = transfer(model, values, recon, cloud.points, view.support_plane, viewpoint=view.viewpoint)
    s_xy, _, s_z = result.diagnostics["scale"]
    assert 1.3 < s_xy < 1.7 and 2.6 < s_z < 3.3
    for i, task in enumerate(("drink", "handover")):
        mae, _ = function_mae(view.to_object(view.points), view.to_object(recon.vertices),
                              result.values[:, i], np.asarray(test.mesh.vertices), test.function(task))
        assert mae < 0.08, (task, mae)


@pytest.mark.parametrize(("test_name", "index"), [("pybullet_mug", 2), ("ycb_019_pitcher_base", 2)])
def test_the_yaw_puts_the_handle_where_the_view_says(test_name, index):
    """pybullet_mug's view 2 sees its handle with 4 % of the points: the yaw must put the reference mug's
    handle there (within 20 degrees), not where the body alone fits a little better. The pitcher's view 2 has
    its handle straight behind the body (177 degrees from the camera), out of sight: the view allows any yaw
    that keeps it hidden, and the middle of that arc is behind (within 20 degrees; where the multi-start
    search stopped was 43 degrees off)."""
    from pipeline.request import prepare_request

    test, ref, view, cloud, recon = reconstructed_view(test_name, "ycb_025_mug", index)
    model = model_of(ref)
    result = transfer(model, ref.function("drink"), recon, cloud.points, view.support_plane,
                      viewpoint=view.viewpoint)
    request = prepare_request(recon, cloud.points, view.support_plane, viewpoint=view.viewpoint)
    true_handle = request.frame.R @ view.T_world_object[:3, :3] @ np.asarray(test.record["frame"]["handle"])
    ref_handle = model.frame_R @ np.asarray(ref.record["frame"]["handle"])
    true_yaw = np.degrees(np.arctan2(true_handle[1], true_handle[0])
                          - np.arctan2(ref_handle[1], ref_handle[0]))
    error = (result.diagnostics["yaw_deg"] - true_yaw + 180.0) % 360.0 - 180.0
    assert abs(error) < 20.0, (result.diagnostics["yaw_deg"], true_yaw % 360)


def test_turning_a_pose_about_the_body_axis():
    """Pose.turned is the pose followed by the turn about a vertical line; body_axis finds a cylinder's axis
    with a handle-like lump beside it; the cylinder looks the same turned, with the lump it does not."""
    rng = np.random.default_rng(3)
    angle = rng.uniform(0, 2 * np.pi, 2000)
    ring = np.column_stack([0.04 * np.cos(angle) + 0.1, 0.04 * np.sin(angle) - 0.2])
    body = np.column_stack([ring, rng.uniform(0, 0.1, 2000)])
    lump = np.array([0.165, -0.2, 0.05]) + rng.normal(0, 0.005, (300, 3))
    assert np.allclose(bl.body_axis(np.vstack([body, lump])), [0.1, -0.2], atol=1e-3)
    assert bl.turn_symmetric(body, np.array([0.1, -0.2]))
    assert not bl.turn_symmetric(np.vstack([body, lump]), np.array([0.1, -0.2]))

    pose = bl.Pose(0.3, np.array([0.02, -0.01]), np.log([1.2, 0.9]))
    points = rng.normal(0, 0.05, (50, 3))
    centre, degrees = np.array([0.05, 0.03]), 70.0
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    expected = pose.to_request(points)
    expected[:, :2] = centre + (expected[:, :2] - centre) @ np.array([[c, -s], [s, c]]).T
    assert np.allclose(pose.turned(centre, degrees).to_request(points), expected)


def test_the_score_pays_for_a_small_part_left_unexplained():
    """A bottle's neck is a few percent of the observed points: seen by a camera, a pose that fits the body
    exactly and leaves the neck 2 cm away must not beat one that explains every point within 1.5 mm."""
    grid = np.stack(np.meshgrid(np.linspace(0, 0.1, 31), np.linspace(0, 0.1, 31)), -1).reshape(-1, 2)
    body = np.column_stack([grid, np.zeros(len(grid))])
    neck = np.column_stack([np.full((30, 2), 0.05), np.linspace(0.02, 0.03, 30)])
    observed = np.vstack([body, neck])
    params = bl.AlignParams()

    def nothing_seen_free(X: np.ndarray) -> np.ndarray:
        return np.full(len(X), -1.0)

    body_only, _ = bl.score_points(body, observed, None, nothing_seen_free, params)
    shifted = observed + [0.0, 0.0, 0.0015]
    everything, terms = bl.score_points(shifted, observed, None, nothing_seen_free, params)
    assert everything < body_only
    assert terms["tail"] == pytest.approx(0.0015, abs=1e-4)
    # without a camera only the mean counts
    assert bl.score_points(body, observed, None, None, params)[0] < bl.score_points(shifted, observed, None,
                                                                                    None, params)[0]


def test_unseen_surface_the_reference_does_not_explain_gets_no_value(shape, copy):
    """A blob 3 cm off the back (a handle's mirrored twin in a reconstruction) has no counterpart on the
    reference: unseen, it gets no task value; the same blob where the camera saw it keeps its value."""
    vertices, _, model = shape
    target, observed, _, plane = copy
    ones = np.ones(len(vertices))
    body = np.asarray(target.vertices)
    centre = 0.5 * (body.min(0) + body.max(0))
    values = {}
    for side in ("seen", "unseen"):
        toward = observed.mean(0) - centre
        toward[2] = 0.0
        toward /= np.linalg.norm(toward) * (1 if side == "seen" else -1)
        rim = body[np.argmax(body @ toward)]
        blob = trimesh.creation.icosphere(subdivisions=2, radius=0.008)
        blob.apply_translation(rim + 0.03 * toward)
        both = trimesh.util.concatenate([target, blob])
        seen_points = np.vstack([observed, blob.vertices[blob.vertex_normals @ -toward < 0.9]]) \
            if side == "seen" else observed
        g = transfer(model, ones, both, seen_points, plane, "default").values
        values[side] = (g[: len(body)], g[len(body):])
    body_g, blob_g = values["unseen"]
    assert blob_g.max() == 0.0
    assert np.median(body_g) > 0.99
    assert values["seen"][1].min() > 0.99


def test_a_bottle_with_a_neck_takes_the_cap_from_the_mustard_bottle(tmp_path):
    """A procedural bottle 27 % taller than the mustard bottle, with a neck it lacks, seen from above its top:
    the measured height fixes s_z, so the mustard bottle's cap lands on the bottle's cap and the cap's
    unseen side keeps its open value (fitted freely, the body's fit left the cap above the posed reference,
    and its hidden side got no value)."""
    from bench.procedural import bottle
    from bench.staged import place_and_render
    from pipeline.reconstruct import reconstruct

    instance = bottle(np.random.default_rng([7, 0, 0]))  # eval novel's bottle00 and its first view
    views_rng = np.random.default_rng([7, 99, 0, 0])
    T_world_object, [(T_world_camera, points)] = place_and_render(instance, views_rng, 1, tmp_path)
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    viewpoint = T_world_camera[:3, 3]
    cloud = clean_cloud(Cloud(points), viewpoint=viewpoint, support_plane=plane)
    recon = reconstruct(cloud, plane, viewpoint)
    mustard = by_name(load_dataset(DEFAULT_DATASET))["ycb_006_mustard_bottle"]
    model = model_of(mustard)
    result = transfer(model, mustard.function("open"), recon, cloud.points, plane, viewpoint=viewpoint)
    height = instance.params["height"]
    assert result.diagnostics["scale"][2] == pytest.approx(height / model.meta["height"], rel=0.03)
    V = np.asarray(instance.mesh.vertices) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    cap = V[:, 2] >= height - instance.params["cap_height"]
    on_cap = cKDTree(V[cap]).query(recon.vertices)[0] < 0.003
    unseen = cKDTree(cloud.points).query(recon.vertices)[0] > 0.01
    assert (on_cap & unseen).sum() >= 10
    assert result.values[on_cap].mean() > 0.7 and result.values[on_cap & unseen].mean() > 0.5
