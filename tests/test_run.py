"""plan_grasps end to end on a real dataset view (class transfer: mustard bottle -> bleach cleanser, pour),
request parameter validation, the no-grasp answer, artifacts, and the CLI's reference cache."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from bench.dataset import by_name, load_dataset, part_success
from pipeline.cloud import Cloud
from pipeline.params import PlanError, PlanParams
from pipeline.run import Reference, plan_grasps
from pipeline.taskfn import task_function

API_RESULT_KEYS = {"task", "frame_id", "units", "quaternion_order", "gripper", "params", "grasps", "stats"}
GRIPPER_DIMENSIONS = ("finger_length", "finger_width", "finger_thickness", "pad_length", "palm_depth",
                      "palm_width", "palm_height", "clearance")
API_GRASP_KEYS = {"rank", "score", "position", "orientation", "rotation", "width", "approach", "closing",
                  "contacts", "task_value", "uncertainty"}


@pytest.fixture(scope="module")
def dataset():
    return by_name(load_dataset())


@pytest.fixture(scope="module")
def reference(dataset):
    obj = dataset["ycb_006_mustard_bottle"]
    ref = Reference(np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces), tuple(obj.up), name=obj.name)
    ref.prepared()
    return ref


@pytest.fixture(scope="module")
def pour(dataset, reference):
    t = dataset["ycb_006_mustard_bottle"].tasks["pour"]
    return task_function(reference.vertices, t.points, t.values, t.lengthscale)


@pytest.fixture(scope="module")
def view(dataset):
    return dataset["ycb_021_bleach_cleanser"].views()[0]


@pytest.fixture(scope="module")
def planned(reference, pour, view):
    stages: list[tuple[str, float]] = []
    params = PlanParams(support_plane=[0, 0, 1, 0], viewpoint=view.viewpoint.tolist(), max_grasps=10)
    result = plan_grasps(reference, pour, Cloud(view.points), params, lambda s, f: stages.append((s, f)),
                         task="pour", frame_id="world")
    return result, stages


def test_result_follows_the_api(planned):
    result, _ = planned
    d = json.loads(json.dumps(result.to_dict()))  # JSON-serialisable as it is
    assert set(d) == API_RESULT_KEYS
    assert d["units"] == "m" and d["quaternion_order"] == "xyzw" and d["task"] == "pour"
    assert d["gripper"]["name"] == "pg70" and d["gripper"]["max_width"] == pytest.approx(0.07)
    assert all(0.0 < d["gripper"][key] < 0.25 for key in GRIPPER_DIMENSIONS)  # metres, the hand's real size
    assert d["gripper"]["finger_length"] == pytest.approx(0.06)
    assert 1 <= len(d["grasps"]) <= 10
    assert [g["rank"] for g in d["grasps"]] == list(range(len(d["grasps"])))
    for key in ("n_points", "n_reconstruction_vertices", "graspable_fraction"):
        assert key in d["stats"]
    assert 0.0 < d["stats"]["graspable_fraction"] < 1.0
    # the bottle's pose is settled by the view: nothing asks to look again
    assert d["stats"]["pose_spread_deg"] < 30 and d["stats"]["pose_ambiguous"] is False
    assert d["stats"]["suggested_viewpoint"] is None
    assert d["stats"]["estimated_viewpoint"] is None  # the request gave its camera


def test_grasp_poses_are_consistent(planned):
    result, _ = planned
    for g in result.grasps:
        assert API_GRASP_KEYS <= set(g)
        R = np.array(g["rotation"])
        assert np.allclose(Rotation.from_quat(g["orientation"]).as_matrix(), R, atol=1e-9)
        assert np.allclose(R[:, 0], g["approach"]) and np.allclose(R[:, 1], g["closing"])
        c0, c1 = np.array(g["contacts"])
        assert np.allclose(g["position"], 0.5 * (c0 + c1))
        assert g["width"] == pytest.approx(np.linalg.norm(c1 - c0))
        assert g["task_value"] > 0.5 and 0.0 <= g["uncertainty"] <= 1.0


def test_top_grasp_is_on_the_pour_part(planned, dataset, view):
    result, _ = planned
    bleach = dataset["ycb_021_bleach_cleanser"]
    contacts = view.to_object(np.array(result.grasps[0]["contacts"]))[None]
    assert part_success(contacts, np.asarray(bleach.mesh.vertices), bleach.region("pour"))[0]


@pytest.mark.parametrize("scale", [3.0, 1e200])
def test_a_support_plane_is_read_at_any_scale(reference, pour, view, planned, scale):
    """[nx, ny, nz, d] and the same plane times a factor are one table; at 1e200 the normal's squared length
    overflowed in the symmetry search (500 internal_error before)."""
    result, _ = planned
    params = PlanParams(support_plane=[0, 0, scale, 0], viewpoint=view.viewpoint.tolist(), max_grasps=10)
    scaled = plan_grasps(reference, pour, Cloud(view.points), params)
    np.testing.assert_allclose([g["contacts"] for g in scaled.grasps], [g["contacts"] for g in result.grasps],
                               atol=1e-9)


def test_a_robot_frame_gets_the_same_grasps(reference, pour, view, planned):
    """The view as a robot sends it, its table 70 cm up and its axes turned: the same grasps, moved with the
    frame (each stage works in the scene's own frame; before, this view's scores moved by 10 %). Up to
    rounding, which the reconstruction's adaptive grid and the alignment's multi-start can amplify (with 9 of
    this view's 8501 points removed, the turned frame's posed reference turned by 2 degrees more and the
    scores moved by under 1 %): so the grasps are compared as a set, a pair taken from either end."""
    result, _ = planned
    rotation = Rotation.from_euler("z", 50, degrees=True).as_matrix()
    shift = np.array([0.4, -0.2, 0.7])
    normal = rotation @ [0.0, 0.0, 1.0]
    params = PlanParams(support_plane=[*normal.tolist(), float(-normal @ shift)],
                        viewpoint=(rotation @ view.viewpoint + shift).tolist(), max_grasps=10)
    moved = plan_grasps(reference, pour, Cloud(view.points @ rotation.T + shift), params)
    assert len(moved.grasps) == len(result.grasps) > 0
    back = (np.array([g["contacts"] for g in moved.grasps]) - shift) @ rotation
    own = np.array([g["contacts"] for g in result.grasps])
    apart = np.minimum(np.abs(back[:, None] - own[None]).max(axis=(2, 3)),
                       np.abs(back[:, None, ::-1] - own[None]).max(axis=(2, 3)))  # (moved, own), metres
    assert (apart.min(axis=1) < 1e-4).all() and (apart.min(axis=0) < 1e-4).all()
    np.testing.assert_allclose([g["score"] for g in moved.grasps], [g["score"] for g in result.grasps],
                               rtol=0.01)
    approach = np.array([g["approach"] for g in moved.grasps]) @ rotation
    np.testing.assert_allclose(approach[0], result.grasps[0]["approach"], atol=1e-6)


def test_a_camera_frame_cloud_is_grasped_as_well(reference, pour, view, planned, dataset):
    """The view in its camera's optical frame (z forward, y down), as a depth driver publishes it, with the
    table tilted in that frame: as many grasps, the best in the pour band and scored about as well. (Not the
    same to the micrometre as in a turned frame: the tilt changes the rounding of every coordinate, which the
    reconstruction's adaptive grid and the alignment's multi-start amplify; measured over all the dataset's
    requests by scripts/frame_check.py --camera-frame.)"""
    result, _ = planned
    to_camera = np.linalg.inv(view.T_world_camera)
    rotation, shift = to_camera[:3, :3], to_camera[:3, 3]
    normal = rotation @ [0.0, 0.0, 1.0]
    assert abs(normal[2]) < 0.9  # the table is far from the frame's xy plane
    params = PlanParams(support_plane=[*normal.tolist(), float(-normal @ shift)], viewpoint=[0.0, 0.0, 0.0],
                        max_grasps=10)
    moved = plan_grasps(reference, pour, Cloud(view.points @ rotation.T + shift), params)
    assert len(moved.grasps) == len(result.grasps)
    assert moved.grasps[0]["score"] == pytest.approx(result.grasps[0]["score"], rel=0.1)
    best = (np.array(moved.grasps[0]["contacts"]) - shift) @ rotation
    bleach = dataset["ycb_021_bleach_cleanser"]
    assert part_success(view.to_object(best)[None], np.asarray(bleach.mesh.vertices),
                        bleach.region("pour"))[0]


def test_timings_and_progress(planned):
    result, stages = planned
    for stage in ("clean", "reconstruct", "transfer", "region", "grasps", "answer"):
        assert result.timings[stage] >= 0.0
    assert result.timings["total"] >= sum(v for k, v in result.timings.items() if k != "total") - 1e-6
    fractions = [f for _, f in stages]
    assert fractions == sorted(fractions) and stages[-1] == ("done", 1.0)


def test_result_names_its_effective_params(planned, view):
    result, _ = planned
    params = result.to_dict()["params"]
    assert params == {"k_u": 0.8, "epsilon": 0.5, "region": "uncertainty", "max_grasps": 10,
                      "gripper": "pg70", "support_plane": [0.0, 0.0, 1.0, 0.0],
                      "viewpoint": view.viewpoint.tolist(), "transfer": "default", "views": None,
                      "drop_flying_pixels": False, "table_margin": 0.002, "estimate_viewpoint": True,
                      "estimate_support_plane": True, "imply_support_plane": True}
    assert PlanParams.from_dict(params).to_dict() == params  # the job can be replayed from its Result


def test_artifacts(planned):
    result, _ = planned
    files = result.artifacts()
    assert set(files) == {"reconstruction.ply", "task_values.npy", "variance.npy", "utility.npy",
                          "region.npy", "observed.npy"}
    m = len(result.reconstruction.vertices)
    for name in ("task_values.npy", "variance.npy", "utility.npy"):
        assert np.load(io.BytesIO(files[name]), allow_pickle=False).shape == (m,)
    region = np.load(io.BytesIO(files["region.npy"]), allow_pickle=False)
    u = np.load(io.BytesIO(files["utility.npy"]), allow_pickle=False)
    assert region.dtype == bool and region.shape == (m,)
    np.testing.assert_array_equal(region, u > result.params["epsilon"])  # region=uncertainty: eq. (9)
    assert region.sum() == result.stats["n_region_vertices"] > 0
    for grasp in result.grasps:  # every contact lies in the region it was planned in
        _, nearest = cKDTree(result.reconstruction.vertices).query(grasp["contacts"])
        assert region[nearest].all()
    assert np.load(io.BytesIO(files["observed.npy"]), allow_pickle=False).shape[1] == 3
    mesh = trimesh.load(io.BytesIO(files["reconstruction.ply"]), file_type="ply", process=False)
    assert len(mesh.vertices) == m and len(mesh.faces) == len(result.reconstruction.faces)
    assert mesh.visual.vertex_colors.shape[0] == m


def test_no_grasp_is_a_result_with_a_reason(reference, view):
    params = PlanParams(support_plane=[0, 0, 1, 0], viewpoint=view.viewpoint.tolist())
    result = plan_grasps(reference, np.zeros(len(reference.vertices)), Cloud(view.points), params)
    assert result.grasps == []
    assert result.stats["reason_code"] == "empty_region"
    assert "epsilon" in result.stats["reason"]


@pytest.mark.parametrize("params, code", [
    ({"k_u": 1.5}, "invalid_k_u"),
    ({"epsilon": 1.0}, "invalid_epsilon"),
    ({"region": "everywhere"}, "invalid_region"),
    ({"gripper": "robotiq"}, "unknown_gripper"),
    ({"max_grasps": 0}, "invalid_max_grasps"),
    ({"support_plane": [0, 0, 0, 0]}, "invalid_support_plane"),
    ({"support_plane": [0, 0, 1]}, "invalid_support_plane"),
    ({"viewpoint": ["a", 0, 0]}, "invalid_viewpoint"),
    ({"k_u": 0.5, "ku": 0.5}, "unknown_param"),
    ({"viewpoint": [0.4, 0, 0.5], "views": [{"viewpoint": [0.4, 0, 0.5], "n_points": 100}]}, "invalid_views"),
    ({"views": []}, "invalid_views"),
    ({"views": [{"viewpoint": [0.4, 0], "n_points": 100}]}, "invalid_views"),
    ({"views": [{"viewpoint": [0.4, 0, 0.5], "n_points": 0}]}, "invalid_views"),
    ({"views": [{"viewpoint": [0.4, 0, 0.5], "n_points": 100, "camera": "left"}]}, "invalid_views"),
    ({"drop_flying_pixels": "yes"}, "invalid_drop_flying_pixels"),
    ({"estimate_viewpoint": 1}, "invalid_estimate_viewpoint"),
    ({"table_margin": -0.001}, "invalid_table_margin"),
    ({"table_margin": 0.2}, "invalid_table_margin"),
    ({"table_margin": "1 cm"}, "invalid_table_margin"),
])
def test_bad_params_raise_with_a_code(params, code):
    with pytest.raises(PlanError) as err:
        PlanParams.from_dict(params)
    assert err.value.code == code


def test_params_round_trip():
    d = {"k_u": 0.7, "epsilon": 0.4, "region": "observed", "max_grasps": 5, "gripper": "wsg50",
         "support_plane": [0, 0, 1, 0], "viewpoint": [0.4, 0, 0.5]}
    assert {k: v for k, v in PlanParams.from_dict(d).to_dict().items() if k in d} == d


def test_bad_task_values(reference, view):
    with pytest.raises(PlanError) as err:
        plan_grasps(reference, np.ones(3), Cloud(view.points), PlanParams())
    assert err.value.code == "invalid_task_values"


def test_cli_caches_the_reference(tmp_path, monkeypatch):
    from cli.plan import load_reference, read_task

    monkeypatch.setenv("TIGRASP_CACHE_DIR", str(tmp_path / "cache"))
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    path = tmp_path / "sphere.obj"
    mesh.export(path)
    first, cached = load_reference(path, (0, 0, 1))
    assert not cached and len(list((tmp_path / "cache").glob("reference-*.bin"))) == 1
    second, cached = load_reference(path, (0, 0, 1))
    assert cached and np.allclose(second.model.vertices, first.model.vertices)
    task = tmp_path / "task.json"
    task.write_text(json.dumps({"points": [[0, 0, 0.04]], "values": [1], "lengthscale": 0.02}))
    assert read_task(task, None)[0] == "task"


def test_cli_reads_several_views_with_their_cameras(dataset):
    """tigrasp plan --cloud A --cloud B: the clouds merged in order, each view's camera from --viewpoint or
    from its .npz's T_world_camera; a --viewpoint count that does not match the clouds is refused."""
    from cli.plan import read_views

    views = dataset["ycb_025_mug"].views()[:2]
    paths = [dataset["ycb_025_mug"].root / v["file"] for v in dataset["ycb_025_mug"].record["views"][:2]]
    cloud, viewpoint, described = read_views(paths, None)
    assert viewpoint is None and len(cloud.points) == sum(len(v.points) for v in views)
    assert np.allclose(cloud.points[:len(views[0].points)], views[0].points)
    assert described == [{"viewpoint": v.viewpoint.tolist(), "n_points": len(v.points)} for v in views]
    assert PlanParams(views=described).camera.tolist() == views[1].viewpoint.tolist()
    one, camera, none = read_views(paths[:1], [[0.4, 0.0, 0.5]])
    assert camera == [0.4, 0.0, 0.5] and none is None and len(one.points) == len(views[0].points)
    with pytest.raises(ValueError, match="2 --cloud and 1 --viewpoint"):
        read_views(paths, [[0.4, 0.0, 0.5]])


def test_observation_support_prefers_seen_surface():
    from pipeline.run import observation_support

    observed = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    support = observation_support(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0075], [0.0, 0.0, 0.1]]), observed)
    assert support[0] == pytest.approx(1.0)
    assert support[1] == pytest.approx(np.exp(-0.5))
    assert support[2] == pytest.approx(0.05)  # the floor: unseen surface stays usable


@pytest.fixture(scope="module")
def hidden_handle(dataset):
    """The pitcher's view 2, whose handle is behind the body, planned for the mug's `drink` (WSG-50)."""
    mug, pitcher = dataset["ycb_025_mug"], dataset["ycb_019_pitcher_base"]
    reference = Reference(np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces), tuple(mug.up))
    drink = mug.record["tasks"]["drink"]
    values = task_function(np.asarray(mug.mesh.vertices), drink["points"], drink["values"],
                           drink["lengthscale"])
    view = pitcher.views()[2]
    params = PlanParams(support_plane=[0, 0, 1, 0], viewpoint=view.viewpoint.tolist(), gripper="wsg50")
    return reference, values, view, params, plan_grasps(reference, values, Cloud(view.points), params)


def _azimuth(point: np.ndarray, about: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(point[1] - about[1], point[0] - about[0])))


def test_a_hidden_part_is_named_in_the_reason_with_where_to_look(dataset, hidden_handle):
    """The mug's `drink` lands on reconstructed surface that no point supports: the answer says so, and
    suggests a camera on the handle's side (at nextview.OBLIQUE to it), as far from it and as high as the
    camera was."""
    from pipeline.nextview import OBLIQUE

    *_, view, params, result = hidden_handle
    assert result.grasps == []
    assert result.stats["region_observed_fraction"] < 0.2
    assert "hidden from the camera" in result.stats["reason"]
    assert result.stats["part_hidden"] is True and result.stats["part_unseen_fraction"] > 0.9
    pitcher = dataset["ycb_019_pitcher_base"]
    V = view.to_world(np.asarray(pitcher.mesh.vertices))
    centre, handle = V.mean(0), V[pitcher.region("drink")].mean(0)
    suggested = np.array(result.stats["suggested_viewpoint"])
    turn = abs((_azimuth(suggested, centre) - _azimuth(handle, centre) + 180) % 360 - 180)
    assert abs(turn - OBLIQUE) < 15  # the handle faces the new camera (the old one was 180 degrees away)
    assert abs((_azimuth(view.viewpoint, centre) - _azimuth(handle, centre) + 180) % 360 - 180) > 150
    assert suggested[2] >= view.viewpoint[2] - 0.05
    assert 0.8 < np.linalg.norm(suggested - handle) / np.linalg.norm(view.viewpoint - handle) < 1.2


def test_looking_again_from_the_suggestion_finds_the_handle(dataset, hidden_handle):
    """A depth view rendered from the suggested viewpoint (PyBullet, as the simulation's camera) sees the
    handle, and the plan on it grasps there."""
    import dataclasses

    import pybullet as pb

    from sim.camera import capture, look_at
    from sim.scene import to_pybullet

    reference, values, view, params, result = hidden_handle
    pitcher = dataset["ycb_019_pitcher_base"]
    V = view.to_world(np.asarray(pitcher.mesh.vertices))
    eye = np.array(result.stats["suggested_viewpoint"])
    client = pb.connect(pb.DIRECT)
    try:
        shape = pb.createVisualShape(pb.GEOM_MESH, fileName=str(pitcher.mesh_path), physicsClientId=client)
        position, quaternion = to_pybullet(view.T_world_object)
        body = pb.createMultiBody(0.0, -1, shape, position, quaternion, physicsClientId=client)
        points = capture(client, body, look_at(eye, 0.5 * (V.min(0) + V.max(0))), np.random.default_rng(0))
    finally:
        pb.disconnect(physicsClientId=client)
    again = plan_grasps(reference, values, Cloud(points),
                        dataclasses.replace(params, viewpoint=tuple(eye.tolist())))
    assert again.grasps and again.stats["part_hidden"] is False and again.stats["suggested_viewpoint"] is None
    contacts = view.to_object(np.array(again.grasps[0]["contacts"]))
    assert part_success(contacts[None], np.asarray(pitcher.mesh.vertices), pitcher.region("drink"))[0]
    # both views in one request, as the robot has them: each view's points after the other's, with its camera
    views = [{"viewpoint": view.viewpoint.tolist(), "n_points": len(view.points)},
             {"viewpoint": eye.tolist(), "n_points": len(points)}]
    both = plan_grasps(reference, values, Cloud(np.vstack([view.points, points])),
                       PlanParams.from_dict({**params.to_dict(), "viewpoint": None, "views": views}))
    assert both.grasps and both.stats["n_views"] == 2 and both.params["views"] == views
    contacts = view.to_object(np.array(both.grasps[0]["contacts"]))
    assert part_success(contacts[None], np.asarray(pitcher.mesh.vertices), pitcher.region("drink"))[0]
    seen_twice = both.stats["observed_fraction"]
    assert seen_twice > max(result.stats["observed_fraction"], again.stats["observed_fraction"])


def test_grasps_on_a_pose_the_view_left_open_ask_to_look_again(dataset):
    """The pitcher's view 1 hides its handle: turns of the posed mug over 60 degrees and more either way
    explain it as well (twice the spread from which the pose is checked). `handover` (the body opposite the
    handle) finds grasps, but the best one stays on the part for few of those turns, so the answer asks to
    look again, from the side where the handle may be (away from the present camera), and `stack` (the rim,
    all round) does not ask."""
    from pipeline.ambiguity import MIN_SPREAD, MIN_SUPPORT

    mug, pitcher = dataset["ycb_025_mug"], dataset["ycb_019_pitcher_base"]
    reference = Reference(np.asarray(mug.mesh.vertices), np.asarray(mug.mesh.faces), tuple(mug.up))
    view = pitcher.views()[1]
    params = PlanParams(support_plane=[0, 0, 1, 0], viewpoint=view.viewpoint.tolist(), gripper="wsg50")
    stats = {}
    for task in ("handover", "stack"):
        t = mug.tasks[task]
        values = task_function(reference.vertices, t.points, t.values, t.lengthscale)
        result = plan_grasps(reference, values, Cloud(view.points), params)
        assert result.grasps and result.stats["pose_spread_deg"] >= 2 * MIN_SPREAD
        stats[task] = result.stats
    assert stats["handover"]["pose_ambiguous"] is True and stats["handover"]["pose_support"] < MIN_SUPPORT
    suggested = np.array(stats["handover"]["suggested_viewpoint"])
    centre = view.to_world(np.asarray(pitcher.mesh.vertices)).mean(0)
    turn = abs((_azimuth(suggested, centre) - _azimuth(view.viewpoint, centre) + 180) % 360 - 180)
    assert turn > 90
    assert stats["stack"]["pose_ambiguous"] is False and stats["stack"]["pose_support"] == 1.0
    assert stats["stack"]["suggested_viewpoint"] is None


def test_views_must_describe_the_cloud(view):
    """A views parameter whose counts do not add up to the cloud, or a view whose camera sits in its own
    points, is refused with the view named; a view's points are checked against its own camera only."""
    from pipeline.cloud import CloudError
    from pipeline.views import ViewsError, check_views, parse_views

    points, table = view.points, [0, 0, 1, 0]
    half, rest = len(points) // 2, len(points) - len(points) // 2
    camera = view.viewpoint.tolist()

    def views(second_camera: list[float], second_count: int):
        return parse_views([{"viewpoint": camera, "n_points": half},
                            {"viewpoint": second_camera, "n_points": second_count}])

    with pytest.raises(ViewsError, match=f"add up to {len(points) - 1}, but the cloud has {len(points)}"):
        check_views(points, table, views(camera, rest - 1))
    check_views(points, table, views(camera, rest))
    with pytest.raises(CloudError, match="^view 1: the viewpoint") as err:
        check_views(points, table, views(points[half:].mean(axis=0).tolist(), rest))
    assert err.value.code == "invalid_viewpoint" and err.value.details["view"] == 1


def test_plan_prints_where_to_look_again(capsys):
    from cli.plan import print_summary

    stats = {"n_grasps": 0, "graspable_fraction": 0.0, "n_reconstruction_vertices": 900,
             "reason": "the handle may be hidden", "suggested_viewpoint": [0.4, -0.25, 0.398]}
    print_summary({"task": "drink", "stats": stats, "grasps": [], "timings": {"total": 1.0}})
    out = capsys.readouterr().out
    assert "no grasp: the handle may be hidden" in out
    assert "look again from (0.400, -0.250, 0.398), then plan on both views: add --cloud NEW --viewpoint " \
           "0.400 -0.250 0.398" in out
    print_summary({"task": "drink", "stats": {**stats, "suggested_viewpoint": None}, "grasps": [],
                   "timings": {}})
    assert "look again" not in capsys.readouterr().out


def test_plan_prints_why_a_guessed_pose_asks_to_look_again(capsys):
    from cli.plan import print_summary

    grasp = {"rank": 0, "score": 0.9, "width": 0.05, "position": [0.0, 0.0, 0.1],
             "approach": [1.0, 0.0, 0.0], "task_value": 0.8}
    stats = {"n_grasps": 1, "graspable_fraction": 0.2, "n_reconstruction_vertices": 900,
             "pose_ambiguous": True, "pose_spread_deg": 140.0, "pose_support": 0.07,
             "suggested_viewpoint": [0.4, -0.25, 0.398]}
    print_summary({"task": "handover", "stats": stats, "grasps": [grasp], "timings": {"total": 1.0}})
    out = capsys.readouterr().out
    assert "the view leaves the object's turn open (±140 degrees about its axis): the best grasp stays " \
           "on the task's part for 7 % of those turns" in out
    assert "look again from (0.400, -0.250, 0.398)" in out and "#0 score 0.900" in out
