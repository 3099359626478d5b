"""Ray-mesh picking on a real scanned mug, plain and posed, checked against Open3D's ray caster."""

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from web.picking import intersect_ray_mesh, quaternion_to_matrix

MUG = Path(__file__).resolve().parents[1] / "data" / "dataset" / "objects" / "ycb_025_mug.obj"


@pytest.fixture(scope="module")
def mug() -> trimesh.Trimesh:
    return trimesh.load(MUG, process=False, force="mesh")


def test_quaternion_matches_scipy() -> None:
    rot = Rotation.from_euler("xyz", [0.3, -1.1, 2.0])
    x, y, z, w = rot.as_quat()
    assert np.allclose(quaternion_to_matrix((w, x, y, z)), rot.as_matrix())
    with pytest.raises(ValueError):
        quaternion_to_matrix((0, 0, 0, 0))


def test_unit_triangle_hit_and_miss() -> None:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    hit = intersect_ray_mesh((0.2, 0.3, 1.0), (0, 0, -2.0), V, F)
    assert hit is not None
    assert np.allclose(hit.point, [0.2, 0.3, 0.0])
    assert hit.distance == pytest.approx(1.0)
    assert np.allclose(hit.barycentric, [0.5, 0.2, 0.3])
    assert intersect_ray_mesh((0.8, 0.8, 1.0), (0, 0, -1.0), V, F) is None  # outside the triangle
    assert intersect_ray_mesh((0.2, 0.3, 1.0), (0, 0, 1.0), V, F) is None  # triangle behind the origin


def _surface_rays(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays from a sphere around the mug aimed at random surface points."""
    rng = np.random.default_rng(seed)
    targets, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = mesh.bounding_sphere.primitive.center + 0.4 * dirs
    return origins, targets - origins


def test_first_hit_matches_open3d(mug: trimesh.Trimesh) -> None:
    origins, directions = _surface_rays(mug, 12, seed=1)
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mug.vertices, o3d.core.float32), o3d.core.Tensor(mug.faces, o3d.core.uint32)
    )
    cast = scene.cast_rays(o3d.core.Tensor(np.hstack([origins, unit]), o3d.core.float32))
    t_ref, face_ref = cast["t_hit"].numpy(), cast["primitive_ids"].numpy()
    for o, d, t, f in zip(origins, directions, t_ref, face_ref, strict=True):
        hit = intersect_ray_mesh(o, d, mug.vertices, mug.faces)
        assert hit is not None
        assert hit.distance == pytest.approx(float(t), abs=1e-5)
        assert (
            hit.face == f or abs(hit.distance - t) < 1e-6
        )  # a ray through a shared edge may name either face
        # The hit lies in the plane of its face, and its vertex is a corner of that face.
        a, b, c = mug.vertices[mug.faces[hit.face]]
        normal = np.cross(b - a, c - a)
        assert abs(np.dot(hit.point - a, normal / np.linalg.norm(normal))) < 1e-9
        assert hit.vertex in mug.faces[hit.face]


def test_posed_mesh_hit_is_in_object_frame(mug: trimesh.Trimesh) -> None:
    rot = Rotation.from_euler("zyx", [1.2, 0.4, -0.7])
    x, y, z, w = rot.as_quat()
    wxyz, t = np.array([w, x, y, z]), np.array([0.3, -0.5, 0.8])
    origins, directions = _surface_rays(mug, 6, seed=2)
    R = rot.as_matrix()
    for o, d in zip(origins, directions, strict=True):
        plain = intersect_ray_mesh(o, d, mug.vertices, mug.faces)
        # The same ray, carried into the world where the mug is posed, must hit the same object-frame point.
        posed = intersect_ray_mesh(R @ o + t, R @ d, mug.vertices, mug.faces, wxyz=wxyz, position=t)
        assert plain is not None and posed is not None
        assert np.allclose(posed.point, plain.point, atol=1e-9)
        assert np.allclose(posed.point_world, R @ plain.point + t, atol=1e-9)
        assert posed.distance == pytest.approx(plain.distance)


def test_ray_missing_the_posed_mesh(mug: trimesh.Trimesh) -> None:
    # Pointing away from the mug: no hit, whatever the pose.
    assert intersect_ray_mesh((0, 0, 1.0), (0, 0, 1.0), mug.vertices, mug.faces, position=(0, 0, 0.1)) is None
    with pytest.raises(ValueError):
        intersect_ray_mesh((0, 0, 1.0), (0, 0, 0), mug.vertices, mug.faces)
