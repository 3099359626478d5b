"""Scene building from API data: API-shaped dicts and artifact bytes in, numpy arrays and viser nodes out.

Every ``show_*`` function draws into the scene it is given: the viewer always passes a client's own
``client.scene``, so what one login sees never reaches another browser.
"""

from __future__ import annotations

import io
from collections import defaultdict
from collections.abc import Sequence

import numpy as np
import trimesh
import viser
from scipy.spatial.transform import Rotation

from client import ObjectInfo, Result
from pipeline.freespace import table_axes
from web.glyphs import FRONT, LABEL_SEGMENT, SEGMENTS, HandShape, grasps_segments


class SceneDataError(ValueError):
    """API data that cannot be drawn (wrong shapes, unreadable artifact); .code names the problem."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


def read_ply_mesh(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a PLY mesh artifact (``reconstruction.ply``), vertex order kept as stored."""
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise SceneDataError("bad_artifact", f"reconstruction.ply is not a readable PLY mesh: {exc}") from exc
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def read_npy(data: bytes, name: str, shape: tuple[int | None, ...], dtype: type = np.float64) -> np.ndarray:
    """An array of dtype (float64, or bool for region.npy) from ``.npy`` artifact bytes, checked against
    shape (None = any length)."""
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise SceneDataError("bad_artifact", f"{name} is not a plain .npy array: {exc}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        raise SceneDataError("bad_artifact", f"{name} has shape {arr.shape}, expected {shape}")
    if dtype is bool and arr.dtype != bool:
        raise SceneDataError("bad_artifact", f"{name} holds {arr.dtype} values, expected bool")
    return arr.astype(dtype)


def by_category(objects: Sequence[ObjectInfo]) -> dict[str, list[ObjectInfo]]:
    """API Objects grouped by category, categories and names sorted."""
    groups: dict[str, list[ObjectInfo]] = defaultdict(list)
    for obj in objects:
        groups[obj.category].append(obj)
    return {c: sorted(groups[c], key=lambda o: o.name) for c in sorted(groups)}


def frame_camera(
    bbox_min: Sequence[float],
    bbox_max: Sequence[float],
    fov: float,
    azimuth: float = np.deg2rad(-60.0),
    elevation: float = np.deg2rad(25.0),
    margin: float = 1.15,
) -> tuple[np.ndarray, np.ndarray]:
    """(camera position (3,), look-at (3,)) so the box's bounding sphere fits a vertical field of view.

    bbox_min, bbox_max: (3,) metres, z up. fov: vertical field of view, radians. The camera sits above the
    object at the given azimuth/elevation, at the distance where the sphere (times margin) just fits.
    """
    lo, hi = np.asarray(bbox_min, dtype=np.float64), np.asarray(bbox_max, dtype=np.float64)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    distance = margin * radius / np.sin(0.5 * fov)
    direction = np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    return centre + distance * direction, centre


def aim_camera(camera: viser.CameraHandle, bbox_min: Sequence[float], bbox_max: Sequence[float]) -> None:
    """Point one client's camera at a box so that it fills the view (z up)."""
    position, look_at = frame_camera(bbox_min, bbox_max, camera.fov)
    camera.up_direction = (0.0, 0.0, 1.0)
    camera.position = position  # viser moves look_at along with position, so set look_at after it
    camera.look_at = look_at


def fresh_group(scene: viser.SceneApi, name: str) -> viser.FrameHandle:
    """An empty group node: the old node of that name goes with all its children (adding a node of the same
    name would replace the node itself but keep its children)."""
    scene.remove_by_name(name)
    return scene.add_frame(name, show_axes=False)


def show_mesh(
    scene: viser.SceneApi, name: str, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray
) -> viser.GlbHandle:
    """A mesh with per-vertex colours (V, 3) uint8 (viser's simple mesh has one colour: send it as GLB)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=colors, process=False)
    # No shadows: they cost more than the mesh itself in a software-rendered browser and hide the colours.
    return scene.add_mesh_trimesh(name, mesh, cast_shadow=False, receive_shadow=False)


def show_points(
    scene: viser.SceneApi, name: str, points: np.ndarray, color: tuple[int, int, int], size: float
) -> viser.PointCloudHandle:
    """A point cloud (N, 3) of one colour; size in metres."""
    return scene.add_point_cloud(
        name, np.asarray(points, dtype=np.float32), color, point_size=size, point_shape="circle"
    )


def show_grasps(scene: viser.SceneApi, name: str, result: Result, selected: int | None) -> None:
    """The ranked grasps of a Result as glyphs of its gripper, to size: the selected one whole (palm box
    included), thick, red and labelled with its rank and score; the others thin in score colours, fingers and
    palm face only (twenty palm boxes would bury the object, labels on all would hide it)."""
    fresh_group(scene, name)
    segs, colors = grasps_segments(result.grasps, HandShape.from_gripper(result.gripper), selected)
    mine = np.zeros(len(segs), dtype=bool)
    if selected is not None:
        mine[SEGMENTS * selected : SEGMENTS * (selected + 1)] = True
    others = ~mine & (np.arange(len(segs)) % SEGMENTS < FRONT)
    if others.any():
        scene.add_line_segments(
            f"{name}/glyphs", segs[others], colors[others], thickness=1.5, thickness_units="screen"
        )
    if selected is not None:
        g = result.grasps[selected]
        scene.add_line_segments(
            f"{name}/selected", segs[mine], colors[mine], thickness=5.0, thickness_units="screen"
        )
        scene.add_label(
            f"{name}/label",
            f"#{g.rank}  score {g.score:.3f}",
            position=segs[SEGMENTS * selected + LABEL_SEGMENT, 1],
        )


def show_camera(scene: viser.SceneApi, name: str, eye: Sequence[float], target: Sequence[float],
                label: str, color: tuple[int, int, int]) -> None:
    """A camera frustum at eye (3,) looking at target (3,) (the cloud's frame, +z up), labelled."""
    eye_, forward = np.asarray(eye, float), np.asarray(target, float) - np.asarray(eye, float)
    z = forward / np.linalg.norm(forward)
    side = np.cross(z, [0.0, 0.0, 1.0])
    x = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)  # the frustum's image down, as a camera's: x right, y down, z forward
    wxyz = Rotation.from_matrix(np.stack([x, y, z], axis=1)).as_quat(scalar_first=True)
    scale = 0.15 * float(np.linalg.norm(forward))
    scene.add_camera_frustum(f"{name}/frustum", fov=0.8, aspect=4 / 3, scale=scale, color=color, wxyz=wxyz,
                             position=eye_, thickness=2.0, thickness_units="screen")
    scene.add_label(f"{name}/label", label, position=eye_)


def show_support_plane(scene: viser.SceneApi, name: str, plane: Sequence[float], centre: Sequence[float],
                       half_width: float, color: tuple[int, int, int] = (150, 150, 150)) -> None:
    """The plane [nx, ny, nz, d] (the points x with n . x + d = 0, n of any length) as a translucent square,
    2 half_width metres across, centred where centre (3,) drops onto it, and outlined (a table seen edge-on is
    still a line)."""
    norm = float(np.linalg.norm(plane[:3]))
    u, v, n = table_axes(np.asarray(plane[:3], float))
    d = float(plane[3]) / norm
    foot = np.asarray(centre, float) - (np.asarray(centre, float) @ n + d) * n
    corners = foot + half_width * np.array([u + v, -u + v, -u - v, u - v])
    scene.add_mesh_simple(f"{name}/plane", corners.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]]),
                          color=color, opacity=0.3, side="double", cast_shadow=False, receive_shadow=False)
    outline = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    scene.add_line_segments(f"{name}/outline", outline.astype(np.float32), colors=color, thickness=1.5,
                            thickness_units="screen")
