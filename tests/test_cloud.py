"""pipeline.cloud_formats and pipeline.cloud: every reader round-trips (from a path and from bytes); every bad
input gets its code."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from pipeline.cloud import Cloud, CloudError, validate_cloud
from pipeline.cloud_clean import clean_cloud, estimate_normals
from pipeline.cloud_formats import read_cloud


@pytest.fixture(scope="module")
def sample() -> tuple[np.ndarray, np.ndarray]:
    """200 points on a unit-radius-0.05 sphere with their outward normals (float32-exact values)."""
    rng = np.random.default_rng(0)
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = (0.05 * normals + [0.1, -0.2, 0.3]).astype(np.float32).astype(np.float64)
    return points, normals.astype(np.float32).astype(np.float64)


def _both(path: Path) -> list[Cloud]:
    """The cloud read from the path and from the file's bytes."""
    return [read_cloud(path), read_cloud(path.read_bytes()), read_cloud(str(path))]


def _o3d(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


def test_npy_xyz_and_xyz_normals(tmp_path, sample):
    points, normals = sample
    np.save(tmp_path / "a.npy", points)
    np.save(tmp_path / "b.npy", np.hstack([points, normals]).astype(np.float32))
    for cloud in _both(tmp_path / "a.npy"):
        np.testing.assert_array_equal(cloud.points, points)
        assert cloud.normals is None
    for cloud in _both(tmp_path / "b.npy"):
        np.testing.assert_allclose(cloud.points, points, atol=1e-7)
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-7)


def test_structured_npy(tmp_path, sample):
    points, normals = sample
    names = ("x", "y", "z", "normal_x", "normal_y", "normal_z")
    table = np.zeros(len(points), dtype=[(n, "<f4") for n in names])
    for i, c in enumerate("xyz"):
        table[c], table[f"normal_{c}"] = points[:, i], normals[:, i]
    np.save(tmp_path / "s.npy", table)
    cloud = read_cloud(tmp_path / "s.npy")
    np.testing.assert_allclose(cloud.points, points, atol=1e-7)
    np.testing.assert_allclose(cloud.normals, normals, atol=1e-7)


def test_npz(tmp_path, sample):
    points, normals = sample
    np.savez(tmp_path / "a.npz", points=points, normals=normals)
    np.savez_compressed(tmp_path / "b.npz", points=points)
    for cloud in _both(tmp_path / "a.npz"):
        np.testing.assert_array_equal(cloud.points, points)
        np.testing.assert_array_equal(cloud.normals, normals)
    for cloud in _both(tmp_path / "b.npz"):
        np.testing.assert_array_equal(cloud.points, points)


@pytest.mark.parametrize("ascii_", [True, False])
def test_ply_open3d(tmp_path, sample, ascii_):
    points, normals = sample
    path = tmp_path / "c.ply"
    assert o3d.io.write_point_cloud(str(path), _o3d(points, normals), write_ascii=ascii_)
    for cloud in _both(path):
        np.testing.assert_allclose(cloud.points, points, atol=1e-5)
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-5)


def test_ply_big_endian_with_faces_and_colours(tmp_path, sample):
    """A hand-written big-endian PLY with uchar colours and a face element: the vertices come back."""
    points, _ = sample
    header = (f"ply\nformat binary_big_endian 1.0\nelement vertex {len(points)}\nproperty float x\n"
              "property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
              "property uchar blue\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n").encode()
    body = np.zeros(len(points), dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("r", "u1"), ("g", "u1"),
                                        ("b", "u1")])
    body["x"], body["y"], body["z"] = points.T
    face = b"\x03" + np.array([0, 1, 2], ">i4").tobytes()
    (tmp_path / "be.ply").write_bytes(header + body.tobytes() + face)
    for cloud in _both(tmp_path / "be.ply"):
        np.testing.assert_array_equal(cloud.points, points)
        assert cloud.normals is None


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_open3d(tmp_path, sample, mode):
    points, normals = sample
    path = tmp_path / f"{mode}.pcd"
    assert o3d.io.write_point_cloud(str(path), _o3d(points, normals), write_ascii=mode == "ascii",
                                    compressed=mode == "binary_compressed")
    assert f"DATA {mode}".encode() in path.read_bytes()[:400]
    for cloud in _both(path):
        np.testing.assert_allclose(cloud.points, points, atol=1e-6)
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-6)


def test_pcd_binary_with_packed_rgb_and_count(tmp_path, sample):
    """PCL's usual layout: x y z rgb (packed in a float) plus a 3-count field; only xyz is taken."""
    points, _ = sample
    n = len(points)
    header = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb sig\nSIZE 4 4 4 4 2\nTYPE F F F F U\n"
              f"COUNT 1 1 1 1 3\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
              "DATA binary\n").encode()
    body = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4"), ("sig", "<u2", (3,))])
    body["x"], body["y"], body["z"] = points.T
    (tmp_path / "rgb.pcd").write_bytes(header + body.tobytes())
    np.testing.assert_array_equal(read_cloud(tmp_path / "rgb.pcd").points, points)
    ascii_rows = "\n".join(" ".join(f"{v:.9g}" for v in (*p, 0.0, 1, 2, 3)) for p in points)
    ascii_header = header.replace(b"DATA binary", b"DATA ascii")
    (tmp_path / "rgb_ascii.pcd").write_bytes(ascii_header + ascii_rows.encode())
    np.testing.assert_allclose(read_cloud(tmp_path / "rgb_ascii.pcd").points, points, atol=1e-7)


@pytest.mark.parametrize("ext", ["xyz", "xyzn"])
def test_xyz_open3d(tmp_path, sample, ext):
    points, normals = sample
    path = tmp_path / f"d.{ext}"
    assert o3d.io.write_point_cloud(str(path), _o3d(points, normals))
    for cloud in _both(path):
        np.testing.assert_allclose(cloud.points, points, atol=1e-9)
        if ext == "xyzn":
            np.testing.assert_allclose(cloud.normals, normals, atol=1e-9)
        else:
            assert cloud.normals is None


def test_xyz_commas_and_comments(sample):
    points, _ = sample
    text = "# x, y, z\n" + "\n".join(f"{x!r}, {y!r}, {z!r}" for x, y, z in points.tolist()) + "\n"
    np.testing.assert_array_equal(read_cloud(text.encode()).points, points)


def test_json_list_and_object(tmp_path, sample):
    points, normals = sample
    (tmp_path / "a.json").write_text(json.dumps(points.tolist()))
    (tmp_path / "b.json").write_text(json.dumps({"points": points.tolist(), "normals": normals.tolist()}))
    for cloud in _both(tmp_path / "a.json"):
        np.testing.assert_array_equal(cloud.points, points)
    for cloud in _both(tmp_path / "b.json"):
        np.testing.assert_array_equal(cloud.normals, normals)


def test_format_is_sniffed_not_named(tmp_path, sample):
    points, _ = sample
    np.save(tmp_path / "x.npy", points)
    (tmp_path / "misnamed.ply").write_bytes((tmp_path / "x.npy").read_bytes())
    np.testing.assert_array_equal(read_cloud(tmp_path / "misnamed.ply").points, points)


# ------------------------------------------------------------------------------------------------------
# errors
# ------------------------------------------------------------------------------------------------------

def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


@pytest.mark.parametrize("data, code", [
    (b"", "empty_cloud"),
    (b"\x00\x01\x02\xff\xfe" * 20, "unsupported_format"),
    (b"hello world\nthis is not a cloud\n", "unsupported_format"),
    (b"\x93NUMPY garbage", "unreadable_cloud"),
    (b"PK\x03\x04 not a zip", "unreadable_cloud"),
    (b"[[1, 2, 3], [4, 5", "unreadable_cloud"),
    (b'{"vertices": [[1, 2, 3]]}', "invalid_cloud_shape"),
    (b'{"points": [[1, 2, 3]], "normals": [[1, 0]]}', "invalid_cloud_shape"),
    (b'[["a", "b", "c"]]', "invalid_cloud_shape"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "unreadable_cloud"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nend_header\n1 2\n3 4\n",
     "invalid_cloud_shape"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n" + b"\x00" * 12, "unreadable_cloud"),
    (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n",
     "unreadable_cloud"),
    (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\n",
     "unreadable_cloud"),
    (b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n",
     "invalid_cloud_shape"),
    (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 9\nPOINTS 9\nDATA binary\n" + b"\x00" * 8,
     "unreadable_cloud"),
    (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA zipped\n",
     "unreadable_cloud"),
    (b"ply\nformat binary_middle_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n" + b"\x00" * 12, "unreadable_cloud"),
    (b"1 2\n3 4\n", "invalid_cloud_shape"),
])
def test_unreadable_inputs(data, code):
    with pytest.raises(CloudError) as info:
        read_cloud(data)
    assert info.value.code == code
    assert str(info.value)


def test_corrupt_binary_compressed_pcd(tmp_path, sample):
    points, _ = sample
    path = tmp_path / "c.pcd"
    o3d.io.write_point_cloud(str(path), _o3d(points), compressed=True)
    data = path.read_bytes()
    start = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    corrupt = data[: start + 8] + bytes(b ^ 0x5A for b in data[start + 8: start + 40]) + data[start + 40:]
    with pytest.raises(CloudError) as info:
        read_cloud(corrupt)
    assert info.value.code == "unreadable_cloud"


def _compressed_pcd(n: int, raw: int, payload: bytes) -> bytes:
    header = (f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
              f"POINTS {n}\nDATA binary_compressed\n").encode()
    return header + np.array([len(payload), raw], "<u4").tobytes() + payload


def test_compressed_pcd_back_references_repeat_what_they_just_wrote():
    """LZF: a reference closer than its length repeats the bytes before it (x y z of 2 points, 24 bytes:
    4 literal bytes, then one reference 4 back of length 20)."""
    first = np.array([0.5], "<f4").tobytes()
    payload = bytes([3]) + first + bytes([7 << 5, 20 - 9, 3])
    cloud = read_cloud(_compressed_pcd(2, 24, payload))
    np.testing.assert_array_equal(cloud.points, np.full((2, 3), 0.5))


def test_compressed_pcd_stops_at_its_declared_size():
    """A decompression bomb (each 3 bytes a 264-byte back-reference) stops once it passes the header's
    size instead of inflating 300 KB into 26 MB; a declared size the header's points do not need is refused
    before decompressing."""
    import tracemalloc

    bomb = bytes([0, 0]) + bytes([0xE0, 0xFF, 0x00]) * 100_000
    tracemalloc.start()
    with pytest.raises(CloudError, match="corrupt LZF") as info:
        read_cloud(_compressed_pcd(100, 1200, bomb))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert info.value.code == "unreadable_cloud"
    assert peak < 5e6
    with pytest.raises(CloudError, match="declares 1000000000 bytes of data, its header.s 100 points need"):
        read_cloud(_compressed_pcd(100, 10**9, bomb))


def test_bad_shapes_and_archives():
    with pytest.raises(CloudError, match="N x 3") as info:
        read_cloud(_npy(np.zeros((100, 4))))
    assert info.value.code == "invalid_cloud_shape"
    with pytest.raises(CloudError) as info:
        read_cloud(_npy(np.array(["a", "b"])))
    assert info.value.code == "invalid_cloud_dtype"
    buffer = io.BytesIO()
    np.savez(buffer, xyz=np.zeros((100, 3)))
    with pytest.raises(CloudError, match="'points'") as info:
        read_cloud(buffer.getvalue())
    assert info.value.code == "invalid_cloud_shape"


def _plane_cloud(n: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.column_stack([rng.random(n), rng.random(n), 0.01 * rng.random(n)])


@pytest.mark.parametrize("points, code", [
    (_plane_cloud(49), "too_few_points"),
    (np.tile(_plane_cloud(1000), (201, 1)), "too_many_points"),
    (np.vstack([_plane_cloud(100), [[np.nan, 0, 0]]]), "non_finite_points"),
    (np.vstack([_plane_cloud(100), [[0, np.inf, 0]]]), "non_finite_points"),
    (np.outer(np.linspace(0, 1, 100), [1.0, 2.0, 3.0]), "degenerate_cloud"),
    (np.zeros((100, 3)), "degenerate_cloud"),
    (np.zeros((100, 2)), "invalid_cloud_shape"),
])
def test_validation_errors(points, code):
    with pytest.raises(CloudError) as info:
        validate_cloud(Cloud(points))
    assert info.value.code == code


def test_validation_names_the_first_bad_point():
    points = _plane_cloud(100)
    points[[17, 40], 1] = np.nan
    with pytest.raises(CloudError, match="index 17") as info:
        validate_cloud(Cloud(points))
    assert info.value.details == {"index": 17, "count": 2}


def test_bad_normals():
    points = _plane_cloud(100)
    with pytest.raises(CloudError) as info:
        validate_cloud(Cloud(points, np.zeros((99, 3))))
    assert info.value.code == "invalid_cloud_shape"
    normals = np.ones((100, 3))
    normals[3, 0] = np.nan
    with pytest.raises(CloudError) as info:
        validate_cloud(Cloud(points, normals))
    assert info.value.code == "non_finite_points"


def test_colours_in_the_normals_columns_are_refused(sample):
    """A depth driver's xyz + RGB saved as N x 6 (0-255, or 0-1) would be read as normals: its lengths spread
    like no normals' do. Normals of one length (scaled alike, or with a few zeros) pass."""
    points, normals = sample
    colours = np.random.default_rng(4).integers(0, 256, (len(points), 3)).astype(float)
    for given in (colours, colours / 255.0):
        with pytest.raises(CloudError) as info:
            validate_cloud(Cloud(points, given))
        assert info.value.code == "invalid_normals" and "send the points alone" in str(info.value)
        with pytest.raises(CloudError) as info:
            read_and_validate(np.hstack([points, given]))
        assert info.value.code == "invalid_normals"
    scaled = 3.0 * normals
    scaled[:4] = 0.0
    validate_cloud(Cloud(points, scaled))
    validate_cloud(Cloud(points, normals.astype(np.float32).astype(float)))


def read_and_validate(array: np.ndarray) -> Cloud:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return validate_cloud(read_cloud(buffer.getvalue()))


# ------------------------------------------------------------------------------------------------------
# cleaning
# ------------------------------------------------------------------------------------------------------

def _sphere(n: int, radius: float = 0.05, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_clean_drops_outliers_downsamples_and_orients():
    points = _sphere(5000)
    outliers = np.array([[0.5, 0.5, 0.5], [-0.4, 0.3, 0.2], [0.0, -0.6, 0.1]])
    cleaned = clean_cloud(Cloud(np.vstack([points, outliers])), target_points=600)
    assert 450 <= len(cleaned.points) <= 750
    assert np.linalg.norm(cleaned.points, axis=1).max() < 0.051  # the far points are gone
    np.testing.assert_allclose(np.linalg.norm(cleaned.normals, axis=1), 1.0, atol=1e-9)
    outward = np.einsum("ij,ij->i", cleaned.normals, cleaned.points / 0.05)
    assert (outward > 0.9).mean() > 0.97
    again = clean_cloud(Cloud(np.vstack([points, outliers])), target_points=600)
    np.testing.assert_array_equal(again.points, cleaned.points)  # deterministic


def test_clean_orients_towards_the_viewpoint():
    """A cap of a sphere seen from +z: the normals point at the camera, i.e. out of the sphere."""
    points = _sphere(3000)
    points = points[points[:, 2] > 0.02]
    normals = estimate_normals(points, viewpoint=np.array([0.0, 0.0, 0.5]))
    assert (np.einsum("ij,ij->i", normals, points / 0.05) > 0.9).mean() > 0.97


def test_clean_drops_the_table_and_checks_the_plane():
    points = _sphere(3000) + [0, 0, 0.05]
    table = np.column_stack([np.random.default_rng(3).uniform(-0.1, 0.1, (2000, 2)), np.zeros(2000)])
    cleaned = clean_cloud(Cloud(np.vstack([points, table])), support_plane=np.array([0, 0, 2.0, 0]))
    assert cleaned.points[:, 2].min() > 0.003
    with pytest.raises(CloudError) as info:  # the plane above everything: the sign or offset is wrong
        clean_cloud(Cloud(points), support_plane=np.array([0, 0, 1.0, -1.0]))
    assert info.value.code == "too_few_points"


def test_clean_keeps_given_normals_normalised(sample):
    points, normals = sample
    cleaned = clean_cloud(Cloud(points, 3.0 * normals), target_points=1000)
    np.testing.assert_allclose(np.linalg.norm(cleaned.normals, axis=1), 1.0)
    truth = normals[cKDTree(points).query(cleaned.points)[1]]
    np.testing.assert_allclose(cleaned.normals, truth, atol=1e-12)


def test_clean_orients_given_normals_towards_the_camera_and_fills_zeros(sample):
    points, normals = sample
    camera = np.array([0.1, -0.2, 1.0])
    seen = np.einsum("ij,ij->i", normals, camera - points) > 0
    given = -normals[seen]  # a sensor that reports inward normals
    given[:5] = 0.0  # and some it could not compute
    cleaned = clean_cloud(Cloud(points[seen], given), target_points=1000, viewpoint=camera)
    truth = normals[seen][cKDTree(points[seen]).query(cleaned.points)[1]]
    assert (np.einsum("ij,ij->i", cleaned.normals, truth) > 0.8).all()


def test_flying_pixels_are_dropped_before_the_thinning_keeps_them():
    """A real view with a depth sensor's spikes: 3 % of its pixels 5-50 mm too deep along their rays. The
    voxel thinning keeps one point per occupied cell, so spikes scattered through the inside become a large
    share of the cleaned cloud; asked to, the cleaning drops the raw cloud's lone points first: nearly all the
    spikes and nearly no real point."""
    from bench.dataset import by_name, load_dataset
    from pipeline.cloud_clean import isolated_points

    view = by_name(load_dataset())["ycb_021_bleach_cleanser"].views()[0]
    rng = np.random.default_rng(0)
    ray = view.points - view.viewpoint
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    spikes = rng.random(len(ray)) < 0.03
    points = view.points + ray * np.where(spikes, rng.uniform(0.005, 0.05, len(ray)), 0.0)[:, None]
    alone = isolated_points(points)
    assert alone[spikes].mean() > 0.85 and alone[~spikes].mean() < 0.01
    assert isolated_points(view.points).mean() < 0.01  # a clean view keeps nearly all its points
    table = np.array([0, 0, 1.0, 0])

    def off_surface(cleaned: Cloud) -> float:
        return float((cKDTree(view.points).query(cleaned.points)[0] > 0.004).mean())

    camera = view.viewpoint
    assert off_surface(clean_cloud(Cloud(points), viewpoint=camera, support_plane=table)) > 0.1
    assert off_surface(clean_cloud(Cloud(points), viewpoint=camera, support_plane=table,
                                   drop_flying_pixels=True)) < 0.02


def test_a_cloud_that_shows_its_noisy_table_loses_all_of_it():
    """A real view cropped with its table instead of segmented: the table around the object, 1.5 mm of depth
    noise putting its points on both sides of the plane. The cleaning's band grows to the noise's 4 sigma, so
    none of the table is left, where a fixed 3 mm band kept the noise's tail as a scatter of points."""
    from bench.dataset import by_name, load_dataset
    from pipeline.cloud import TABLE_BAND, table_band

    view = by_name(load_dataset())["ycb_021_bleach_cleanser"].views()[0]
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.2, 0.2, (40000, 2)) + view.points.mean(axis=0)[:2]
    xy = xy[cKDTree(view.points[:, :2]).query(xy)[0] > 0.01]
    table = np.column_stack([xy, rng.normal(0.0, 0.0015, len(xy))])
    assert (table[:, 2] > TABLE_BAND).sum() > 300  # what a fixed band would keep
    assert table_band(view.points[:, 2]) == TABLE_BAND  # the object alone: the dataset's views
    assert table_band(view.points[:, 2] - 0.005) == TABLE_BAND  # a plane 5 mm high: the foot is not a table
    assert 0.005 < table_band(np.r_[view.points[:, 2], table[:, 2]]) < 0.007
    cleaned = clean_cloud(Cloud(np.vstack([view.points, table])), viewpoint=view.viewpoint,
                          support_plane=np.array([0, 0, 1.0, 0]))
    assert cKDTree(view.points).query(cleaned.points)[0].max() < 1e-9  # every point is the object's


def test_a_cloud_of_two_objects_is_refused_and_says_how_far_apart():
    """A real view with a neighbour in the crop (the apple's view 15 cm to the side): the transfer would take
    it for part of the object, so the request is refused with both objects' sizes and the gap. A neighbour
    nearer than OBJECT_GAP joins the object; the dataset's views are each one group."""
    from bench.cases import with_neighbour
    from bench.dataset import by_name, load_dataset
    from pipeline.cloud import OBJECT_GAP, check_one_object, check_view, separate_groups

    dataset = by_name(load_dataset())
    view = dataset["ycb_021_bleach_cleanser"].views()[0]
    apple = dataset["ycb_013_apple"].views()[0].points
    table = np.array([0, 0, 1.0, 0])
    check_view(view.points, table, view.viewpoint)

    def beside(gap: float) -> np.ndarray:
        """The cloud with the apple set down ``gap`` metres from the bleach bottle (along +y)."""
        return with_neighbour(view.points, apple, gap)

    with pytest.raises(CloudError) as info:
        check_view(beside(0.06), table, view.viewpoint)
    assert info.value.code == "several_objects" and "6.0 cm apart" in str(info.value)
    assert info.value.details["points_per_object"] == [len(view.points), len(apple)]
    assert info.value.details["gap_m"] == pytest.approx(0.06, abs=0.002)
    with pytest.raises(CloudError):
        clean_cloud(Cloud(beside(0.06)), viewpoint=view.viewpoint, support_plane=table)
    assert len(separate_groups(beside(0.5 * OBJECT_GAP))) == 1  # close neighbours are not told apart
    check_one_object(beside(0.95 * OBJECT_GAP))  # nearer than OBJECT_GAP, though apart to the voxels
    with pytest.raises(CloudError, match="3.3 cm apart"):
        check_one_object(beside(1.1 * OBJECT_GAP))
    check_one_object(beside(0.06)[: len(view.points) + len(apple) // 20])  # a glimpse of a neighbour passes
    for seed in range(5):  # thinned to 300 points, where the gap widens to 12 spacings (4 cm), still two
        thinned = beside(0.06)[np.random.default_rng(seed).choice(len(view.points) + len(apple), 300,
                                                                        replace=False)]
        with pytest.raises(CloudError, match="2 separate objects"):
            check_view(thinned, table, view.viewpoint)


def test_a_sparse_view_of_a_cup_is_one_object():
    """A cup's view thinned to 100-300 points keeps few rim points between its near wall and the far inside
    wall: holes 3 cm wide there are sampling, not space, so the grouping gap widens with the spacing."""
    from bench.dataset import by_name, load_dataset
    from pipeline.cloud import check_view

    view = by_name(load_dataset())["ycb_065-i_cups"].views()[2]
    for n in (100, 200, 300):
        for seed in range(20):
            thinned = view.points[np.random.default_rng(seed).choice(len(view.points), n, replace=False)]
            check_view(thinned, np.array([0, 0, 1.0, 0]), view.viewpoint)
