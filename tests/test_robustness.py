"""Inputs the project had not seen: malformed headers are CloudErrors (never another exception), common
variants of the formats are read, unit mix-ups and impossible geometry are refused with the fix, and
``tigrasp plan`` reports bad files without a traceback."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import trimesh

from bench.dataset import by_name, load_dataset
from cli import main
from pipeline.cloud import Cloud, CloudError, check_view
from pipeline.cloud_clean import clean_cloud
from pipeline.cloud_formats import read_cloud
from pipeline.shapes import MeshError, load_object

POINTS = np.random.default_rng(0).normal(size=(200, 3)) * 0.05


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _pcd(fields: str, sizes: str, types: str, counts: str, mode: str = "binary") -> bytes:
    return (f"VERSION 0.7\nFIELDS {fields}\nSIZE {sizes}\nTYPE {types}\nCOUNT {counts}\nWIDTH 3\nHEIGHT 1\n"
            f"POINTS 3\nDATA {mode}\n").encode() + b"\0" * 48


@pytest.mark.parametrize("data", [
    b"ply\nformat ascii 1.0\nelement vertex abc\nend_header\n",
    b"ply\nformat ascii 1.0\nelement vertex\nend_header\n",
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float\nend_header\n",
    _pcd("x y z", "4 4 4", "Q Q Q", "1 1 1"),
    _pcd("x y z", "4 4", "F F F", "1 1 1"),
    _pcd("x y z", "3 3 3", "F F F", "1 1 1"),
    b"[" * 100_000 + b"]" * 100_000,
    b'{"points": [[' + b"9" * 5000 + b', 0, 0]]}',
])
def test_malformed_headers_are_cloud_errors(data):
    with pytest.raises(CloudError) as info:
        read_cloud(data)
    assert info.value.code == "unreadable_cloud" and str(info.value)


def test_common_variants_are_read():
    text = "\n".join(",".join(f"{v:.9f}" for v in p) for p in POINTS)
    spaced = text.replace(",", " ")
    for data in (("\ufeff" + text).encode(), ("x,y,z\n" + text).encode(), ("X Y Z\n" + spaced).encode(),
                 _npy(POINTS.reshape(10, 20, 3))):
        np.testing.assert_allclose(read_cloud(data).points, POINTS, atol=1e-8)
    camera_first = ("ply\nformat ascii 1.0\nelement camera 1\nproperty float view_px\n"
                    f"element vertex {len(POINTS)}\nproperty float x\nproperty float y\nproperty float z\n"
                    "end_header\n1.0\n" + spaced + "\n").encode()
    np.testing.assert_allclose(read_cloud(camera_first).points, POINTS, atol=1e-6)
    dtype = np.dtype([("view_px", "<f4"), ("view_py", "<f4")])
    binary = (f"ply\nformat binary_little_endian 1.0\nelement camera 2\nproperty float view_px\n"
              f"property float view_py\nelement vertex {len(POINTS)}\nproperty double x\nproperty double y\n"
              "property double z\nend_header\n").encode() + np.zeros(2, dtype).tobytes() + POINTS.tobytes()
    np.testing.assert_array_equal(read_cloud(binary).points, POINTS)
    padded = np.zeros(len(POINTS), [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "<f4"), ("_2", "<f4")])
    padded["x"], padded["y"], padded["z"] = POINTS.T
    pcd = (f"VERSION 0.7\nFIELDS x y z _ _\nSIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1\n"
           f"WIDTH {len(POINTS)}\nHEIGHT 1\nPOINTS {len(POINTS)}\nDATA binary\n").encode() + padded.tobytes()
    np.testing.assert_allclose(read_cloud(pcd).points, POINTS, atol=1e-6)


def test_shape_errors_say_what_to_fix():
    with pytest.raises(CloudError, match="same count of numbers on each line"):
        read_cloud(b"1 2 3\n4 5\n" * 30)
    with pytest.raises(CloudError, match="real numbers") as info:
        read_cloud(_npy(POINTS.astype(complex)))
    assert info.value.code == "invalid_cloud_dtype"


def test_reference_size_is_checked_with_the_unit_hint():
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1)
    in_mm = mesh.copy().apply_scale(1000.0).export(file_type="stl")
    with pytest.raises(MeshError, match="units 'mm'") as info:
        load_object(in_mm, "a.stl")
    assert info.value.code == "implausible_size"
    with pytest.raises(MeshError) as info:
        load_object(mesh.copy().apply_scale(1e-3).export(file_type="stl"), "a.stl")
    assert info.value.code == "implausible_size"
    vertices, _, source = load_object(in_mm, "a.stl", units="mm")
    assert source == "mesh" and np.ptp(vertices, axis=0).max() == pytest.approx(0.1, rel=1e-6)


def test_check_view_refuses_impossible_geometry():
    side = POINTS * [0.2, 1, 1] + [0, 0, 0.1]  # a slab facing +x, above the table z = 0
    check_view(side, np.array([0, 0, 1, 0.0]), np.array([0.5, 0, 0.3]))
    for plane, camera, code in (([0, 0, -1, 0], None, "too_few_points"),
                                ([0, 0, 1, -1], None, "too_few_points"),
                                ([0, 0, 1, 0], [0.5, 0, -0.3], "invalid_viewpoint"),
                                (None, side[0], "invalid_viewpoint"),
                                (None, side.mean(axis=0), "invalid_viewpoint")):
        with pytest.raises(CloudError) as info:
            check_view(side, None if plane is None else np.array(plane, float),
                       None if camera is None else np.asarray(camera, float))
        assert info.value.code == code
    with pytest.raises(CloudError, match="millimetres") as info:
        check_view(side * 1000)
    assert info.value.code == "implausible_size"
    with pytest.raises(CloudError, match="in a frame near the robot") as info:
        check_view(side + [2e4, 0.0, 0.0])
    assert info.value.code == "implausible_position"
    check_view(side + [5e3, 0.0, 0.0])  # a map frame: far, but not a geodetic one


def test_a_support_plane_the_object_does_not_stand_on_is_refused():
    """A real view (the bleach cleanser, 25 cm of it seen) with its table given too low: 20 cm is accepted (a
    foot hidden behind something), 35 cm (more than the object's seen height) is refused, and says how d
    is meant."""
    view = by_name(load_dataset())["ycb_021_bleach_cleanser"].views()[0]
    check_view(view.points, np.array([0.0, 0.0, 1.0, 0.2]), view.viewpoint)
    with pytest.raises(CloudError, match="has d = -h") as info:
        check_view(view.points, np.array([0.0, 0.0, 1.0, 0.35]), view.viewpoint)
    assert info.value.code == "implausible_support_plane"
    assert info.value.details["lowest_m"] == pytest.approx(0.35, abs=0.01)
    with pytest.raises(CloudError) as info:  # the pipeline's own entry (clean_cloud) refuses it too
        clean_cloud(Cloud(view.points), support_plane=np.array([0.0, 0.0, 1.0, 0.35]))
    assert info.value.code == "implausible_support_plane"


def test_plan_reports_bad_files_without_a_traceback(tmp_path, capsys):
    cloud = tmp_path / "c.npz"
    cloud.write_bytes(b"PK\x03\x04garbage")
    task = tmp_path / "t.json"
    task.write_text(json.dumps(5))
    reference = tmp_path / "r.stl"
    reference.write_bytes(trimesh.creation.cylinder(radius=0.03, height=0.1).export(file_type="stl"))
    base = ["plan", "--reference", str(reference), "--out", str(tmp_path / "o.json")]
    assert main([*base, "--task", str(task), "--cloud", str(cloud)]) == 2
    assert "JSON object" in capsys.readouterr().err
    task.write_text(json.dumps({"points": [[0.03, 0, 0]], "values": [1]}))
    assert main([*base, "--task", str(task), "--cloud", str(cloud)]) == 2
    assert "unreadable_cloud" in capsys.readouterr().err
    np.savez(cloud, points=POINTS, T_world_camera=np.zeros(3))
    assert main([*base, "--task", str(task), "--cloud", str(cloud)]) == 2
    assert "T_world_camera" in capsys.readouterr().err
