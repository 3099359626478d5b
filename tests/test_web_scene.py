"""Scene building from API data: API-shaped JSON and artifact bytes into arrays, nodes and camera framing."""

import io
from pathlib import Path

import numpy as np
import pytest
import trimesh
import viser

from client import Job, ObjectInfo
from pipeline.grippers import GRIPPERS
from web import jobnotes
from web.glyphs import FRONT, SEGMENTS, HandShape, grasps_segments
from web.picking import quaternion_to_matrix
from web.review import JOB_REGION, NO_JOBS, NO_REGION, WHAT_IF, job_label, labelled_job_id, shown_region
from web.scene import (
    SceneDataError,
    by_category,
    frame_camera,
    read_npy,
    read_ply_mesh,
    show_camera,
    show_grasps,
    show_mesh,
    show_support_plane,
)

MUG = Path(__file__).resolve().parents[1] / "data" / "dataset" / "objects" / "ycb_025_mug.obj"


@pytest.fixture(scope="module")
def mug() -> trimesh.Trimesh:
    return trimesh.load(MUG, process=False, force="mesh")


@pytest.fixture(scope="module")
def server():
    s = viser.ViserServer(host="127.0.0.1", port=18731, verbose=False)
    yield s
    s.stop()


def _object(oid: int, name: str, category: str) -> ObjectInfo:
    return ObjectInfo.from_dict(
        {
            "id": oid,
            "name": name,
            "category": category,
            "n_vertices": 3,
            "n_faces": 1,
            "bbox_min": [0, 0, 0],
            "bbox_max": [1, 1, 1],
            "area": 0.5,
            "watertight": False,
            "source": "mesh",
            "tasks": [],
            "created_at": "2026-01-01T00:00:00Z",
        }
    )


def _job(result: dict | None, status: str = "succeeded") -> Job:
    return Job.from_dict(
        {
            "id": 7,
            "status": status,
            "stage": "locomo",
            "progress": 0.4,
            "created_at": "t",
            "started_at": "t",
            "finished_at": None,
            "timings": {"reconstruct": 0.91, "transfer": 0.2},
            "error": None,
            "result": result,
        }
    )


def _result(n_grasps: int) -> dict:
    grasps = []
    for i in range(n_grasps):
        R = np.eye(3)
        grasps.append(
            {
                "rank": i,
                "score": 1.0 - 0.1 * i,
                "position": [0.0, 0.0, 0.05 + 0.01 * i],
                "orientation": [0, 0, 0, 1],
                "rotation": R.tolist(),
                "width": 0.03,
                "approach": [1, 0, 0],
                "closing": [0, 1, 0],
                "contacts": [[0, -0.015, 0.05], [0, 0.015, 0.05]],
                "task_value": 0.8,
                "uncertainty": 0.2,
            }
        )
    return {
        "reference_object_id": 1,
        "task": "drink",
        "frame_id": "base_link",
        "units": "m",
        "quaternion_order": "xyzw",
        "gripper": GRIPPERS["pg70"].to_dict(),
        "params": {"k_u": 0.8, "epsilon": 0.5, "region": "uncertainty", "max_grasps": 20, "gripper": "pg70"},
        "grasps": grasps,
        "stats": {"n_points": 500},
    }


def test_artifacts_are_read_and_checked(mug: trimesh.Trimesh) -> None:
    ply = trimesh.Trimesh(mug.vertices, mug.faces, process=False).export(file_type="ply")
    V, F = read_ply_mesh(ply)
    assert V.shape == mug.vertices.shape and np.array_equal(F, mug.faces)  # vertex order kept: values align
    with pytest.raises(SceneDataError):
        read_ply_mesh(b"not a ply file")
    buf = io.BytesIO()
    np.save(buf, np.linspace(0, 1, len(V)).astype(np.float32))
    values = read_npy(buf.getvalue(), "utility.npy", (len(V),))
    assert values.dtype == np.float64 and values[-1] == 1.0
    with pytest.raises(SceneDataError) as err:
        read_npy(buf.getvalue(), "utility.npy", (len(V) + 1,))
    assert "expected" in str(err.value)
    with pytest.raises(SceneDataError):
        read_npy(b"garbage", "variance.npy", (None,))
    buf = io.BytesIO()
    np.save(buf, np.arange(len(V)) % 3 == 0)
    region = read_npy(buf.getvalue(), "region.npy", (len(V),), bool)
    assert region.dtype == bool and region.sum() == (len(V) + 2) // 3
    with pytest.raises(SceneDataError) as err:  # a float array is no region mask
        read_npy(_npy(np.linspace(0, 1, len(V))), "region.npy", (len(V),), bool)
    assert "bool" in str(err.value)


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def test_review_greys_out_what_the_job_left_out() -> None:
    u = np.array([0.1, 0.45, 0.55, 0.9])
    job_region = np.array([False, True, True, True])  # e.g. the job ran with epsilon = 0.4
    fields = {"utility.npy": u, "region.npy": job_region}
    params = {"k_u": 0.8, "epsilon": 0.4, "region": "uncertainty"}
    inside, caption = shown_region(fields, params, JOB_REGION, what_if=0.8)
    assert inside is job_region and "u > 0.40" in caption and "k_u = 0.80" in caption
    inside, caption = shown_region(fields, params, WHAT_IF, what_if=0.5)
    assert inside.tolist() == [False, False, True, True] and "0.50" in caption
    assert shown_region(fields, params, NO_REGION, 0.5) == (None, "")
    # A job from before region.npy: u > its epsilon (API.md's 0.5 when it had no params either).
    inside, caption = shown_region({"utility.npy": u}, {}, JOB_REGION, what_if=0.1)
    assert inside.tolist() == [False, False, True, True] and "predates" in caption
    assert jobnotes.region_rule({"region": "observed", "epsilon": 0.3}) == "g > 0.30 on observed points"


def test_a_job_of_several_views_shows_each_camera() -> None:
    one = jobnotes.job_cameras({"viewpoint": [0.4, 0.0, 0.5]}, {"suggested_viewpoint": None})
    assert [(key, position) for key, position, *_ in one] == [("viewpoint", [0.4, 0.0, 0.5])]
    views = {"viewpoint": None, "views": [{"viewpoint": [0.4, 0.0, 0.5], "n_points": 900},
                                          {"viewpoint": [-0.3, 0.2, 0.4], "n_points": 700}]}
    both = jobnotes.job_cameras(views, {"suggested_viewpoint": [0.0, 0.4, 0.5]})
    assert [(key, position, label) for key, position, label, _ in both] == [
        ("views/0", [0.4, 0.0, 0.5], "camera of view 0"), ("views/1", [-0.3, 0.2, 0.4], "camera of view 1"),
        ("suggested_viewpoint", [0.0, 0.4, 0.5], "look from here: the part was hidden")]
    guessed = {"suggested_viewpoint": [0.0, 0.4, 0.5], "pose_ambiguous": True, "pose_spread_deg": 140.0,
               "pose_support": 0.07}
    assert jobnotes.job_cameras(views, guessed)[-1][2] == "look from here: the pose is a guess"
    estimated = jobnotes.job_cameras({"viewpoint": None}, {"estimated_viewpoint": [0.3, 0.3, 0.5]})
    assert [(key, label) for key, _, label, _ in estimated] == [
        ("estimated_viewpoint", "camera (estimated: none was sent)")]
    assert jobnotes.pose_warning(guessed) == (
        ". **The pose is a guess:** the view leaves the object's turn open by ±140°, and the best grasp "
        "stays on the task's part for 7 % of those turns")
    settled = {"pose_ambiguous": False, "pose_spread_deg": 10.0, "pose_support": None}
    assert jobnotes.pose_warning(settled) == ""
    assert jobnotes.table_note({"estimated_support_plane": [0.0, 0.0, 1.0, -0.75]}) == (
        "; no support plane was sent: the table was found in the cloud at [0.000, 0.000, 1.000, -0.750]")
    rests = {"estimated_support_plane": None, "implied_support_plane": [0.0, 0.0, 1.0, -0.0064]}
    assert jobnotes.table_note(rests) == (
        "; no support plane was sent or found: the hand was kept above the cloud's lowest point, "
        "[0.000, 0.000, 1.000, -0.006]")
    neither = {"estimated_support_plane": None, "implied_support_plane": None}
    assert jobnotes.table_note(neither) == jobnotes.table_note({}) == ""


def test_objects_grouped_by_category() -> None:
    groups = by_category(
        [_object(1, "mug_b", "mug"), _object(2, "bottle", "bottle"), _object(3, "mug_a", "mug")]
    )
    assert list(groups) == ["bottle", "mug"]
    assert [o.name for o in groups["mug"]] == ["mug_a", "mug_b"]


def test_camera_framing_fits_the_object(mug: trimesh.Trimesh) -> None:
    lo, hi = mug.bounds
    fov = np.deg2rad(50.0)
    position, look_at = frame_camera(lo, hi, fov)
    assert np.allclose(look_at, 0.5 * (lo + hi))
    assert position[2] > look_at[2]  # from above the table
    # Every vertex is in front of the camera and inside the vertical field of view (half-angle fov/2).
    axis = (look_at - position) / np.linalg.norm(look_at - position)
    rays = mug.vertices - position
    cos = rays @ axis / np.linalg.norm(rays, axis=1)
    assert np.all(cos > np.cos(0.5 * fov))
    # and it fills the view: not much further than needed.
    assert np.arccos(cos.min()) > 0.25 * fov


def test_show_mesh_sends_vertex_colours(server: viser.ViserServer, mug: trimesh.Trimesh) -> None:
    colors = np.zeros((len(mug.vertices), 3), dtype=np.uint8)
    colors[:, 0] = np.arange(len(colors)) % 256
    handle = show_mesh(server.scene, "/object/mesh", mug.vertices, mug.faces, colors)
    sent = trimesh.load(io.BytesIO(handle.glb_data), file_type="glb", force="mesh", process=False)
    assert len(sent.vertices) == len(mug.vertices)
    # The GLB is y-up; viser turns it back, so compare positions up to that fixed rotation.
    assert np.allclose(np.sort(np.abs(sent.vertices).sum(0)), np.sort(np.abs(mug.vertices).sum(0)), rtol=1e-4)
    assert np.array_equal(sent.visual.vertex_colors[:, :3], colors)


def test_show_grasps_draws_glyphs_and_selected_label(server: viser.ViserServer) -> None:
    job = _job(_result(3))
    assert job_label(job) == "#7 succeeded - drink, 3 grasps"
    show_grasps(server.scene, "/job/grasps", job.result, selected=2)
    nodes = server.scene._handle_from_node_name
    expected, _ = grasps_segments(job.result.grasps, HandShape.from_gripper(job.result.gripper), selected=2)
    n = SEGMENTS
    front = expected[: 2 * n].reshape(2, n, 2, 3)[:, :FRONT].reshape(-1, 2, 3)  # grasps 0 and 1, no palm box
    assert np.allclose(nodes["/job/grasps/glyphs"].points, front, atol=1e-6)
    assert np.allclose(nodes["/job/grasps/selected"].points, expected[2 * n :], atol=1e-6)
    # drawn to the Result's gripper: the first finger is its finger_length long
    finger = nodes["/job/grasps/selected"].points[0]
    assert np.linalg.norm(finger[1] - finger[0]) == pytest.approx(0.06, abs=1e-6)
    assert (nodes["/job/grasps/selected"].colors == [230, 30, 30]).all()
    assert nodes["/job/grasps/label"].text == "#2  score 0.800"
    show_grasps(server.scene, "/job/grasps", _job(_result(0)).result, selected=None)
    assert "/job/grasps/glyphs" not in server.scene._handle_from_node_name  # the old glyphs went


def test_a_suggested_camera_looks_at_the_object(server: viser.ViserServer) -> None:
    eye, target = np.array([0.6, -0.2, 0.4]), np.array([0.0, 0.05, 0.1])
    show_camera(server.scene, "/job/next", eye, target, "look from here", (20, 160, 60))
    nodes = server.scene._handle_from_node_name
    frustum = nodes["/job/next/frustum"]
    R = quaternion_to_matrix(np.asarray(frustum.wxyz))
    forward = (target - eye) / np.linalg.norm(target - eye)
    assert np.allclose(R[:, 2], forward, atol=1e-6)  # viser's frustum looks along its +z
    assert R[:, 1] @ [0.0, 0.0, 1.0] < 0  # image down is down: the picture is upright
    assert np.allclose(frustum.position, eye) and nodes["/job/next/label"].text == "look from here"


def test_the_table_is_drawn_on_its_plane_under_the_object(server: viser.ViserServer) -> None:
    # a robot frame's table, tilted and 0.75 m up, n not of unit length: [2n, 2d]
    n = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    centre = np.array([0.3, 0.1, 0.82])
    d = -float(n @ (centre - 0.06 * n))  # the object's centre 6 cm above the table
    show_support_plane(server.scene, "/job/table", [*(2 * n), 2 * d], centre, 0.2)
    nodes = server.scene._handle_from_node_name
    corners = np.asarray(nodes["/job/table/plane"].vertices, float)
    assert np.allclose(corners @ n + d, 0.0, atol=1e-6)  # on the plane
    assert np.allclose(corners.mean(axis=0), centre - 0.06 * n, atol=1e-6)  # right under the object
    sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
    assert np.allclose(sides, 0.4, atol=1e-6)  # a square 2 half_width across
    assert np.allclose(nodes["/job/table/outline"].points[:, 0], corners, atol=1e-6)


def test_the_table_a_job_kept_the_hand_above() -> None:
    sent, found, lowest = [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, -0.75], [0.0, 0.0, 1.0, -0.0064]
    stats = {"estimated_support_plane": found, "implied_support_plane": None}
    assert jobnotes.job_support_plane({"support_plane": sent}, stats) == sent
    assert jobnotes.job_support_plane({"support_plane": None}, stats) == found
    rests = {"estimated_support_plane": None, "implied_support_plane": lowest}
    assert jobnotes.job_support_plane({}, rests) == lowest
    held = {"estimated_support_plane": None, "implied_support_plane": None}
    assert jobnotes.job_support_plane({}, held) is None


def test_job_list_labels_and_timings() -> None:
    running = _job(None, status="running")
    assert job_label(running) == "#7 running - locomo 40%"
    # the panel finds a job by the id its label starts with: a stale label still names the right job
    assert labelled_job_id(job_label(running)) == 7 == labelled_job_id(job_label(_job(_result(3))))
    assert labelled_job_id(NO_JOBS) is None
    table = jobnotes.timings_markdown(running.timings)
    assert "| reconstruct | 0.910 |" in table and "**1.110**" in table
    assert jobnotes.timings_markdown({}) == ""


def test_quaternion_identity() -> None:
    assert np.allclose(quaternion_to_matrix((1, 0, 0, 0)), np.eye(3))


def test_the_reference_note_names_a_category_choice_and_its_rivals() -> None:
    assert jobnotes.reference_note({"reference_object_id": 3}) == "reference #3"
    chosen = {"reference_object_id": 7, "selection": {"category": "cup", "candidates": [
        {"object_id": 7, "name": "cup e", "distance": 0.0021},
        {"object_id": 4, "name": "cup a", "distance": 0.013}]}}
    assert jobnotes.reference_note(chosen) == (
        "reference *cup e*, chosen from category *cup* (shape distance 2.1 mm; cup a 13.0 mm)")
    chosen["selection"]["candidates"][1]["distance"] = None  # stored non-finite
    assert jobnotes.reference_note(chosen).endswith("cup a ?)")
    alone = {"reference_object_id": 7, "selection": {"category": "cup", "candidates": [
        {"object_id": 7, "name": "cup e", "distance": 0.0021}]}}
    assert jobnotes.reference_note(alone) == "reference *cup e*, chosen from category *cup*"
