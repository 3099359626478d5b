"""The evaluation dataset (data/dataset, or ../shared/dataset): records, views, ground truth and the
scoring rules of its README (Chamfer distance, function MAE, part success), and whether a hand can grasp a
task's part at all."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from bench.errors import DatasetError
from pipeline.meshmap import sample_surface

if TYPE_CHECKING:
    from pipeline.locomo import GraspSet

DEFAULT_DATASET = Path(__file__).resolve().parent.parent / "data" / "dataset"
RECORD_KEYS = ("class", "role", "mesh")  # besides "object", what every record must name


@dataclass(frozen=True)
class TaskDefinition:
    """points: (P, 3) metres, object frame; values: (P,) in [0, 1]; lengthscale: metres, or None (null in the
    record) for pipeline.taskfn's default from the object's size, as the API takes it."""

    points: np.ndarray
    values: np.ndarray
    lengthscale: float | None


@dataclass(frozen=True)
class View:
    """One partial observation. points: (N, 3) world frame; T_world_object, T_world_camera: (4, 4).

    ``name`` is ``view0``..``view2`` or a cut's name (``cutx1``); ``index`` is the view number or the
    cut's name.
    """

    object: str
    name: str
    index: int | str
    points: np.ndarray
    T_world_object: np.ndarray
    T_world_camera: np.ndarray | None
    cameras: tuple | None = None  # several views merged (merged_with): a pipeline.views.CameraView per view
    # requests leave the camera out (a robot that does not send its viewpoint): viewpoint is None, the
    # table stays
    camera_withheld: bool = False

    def merged_with(self, other: View) -> View:
        """This view and another of the same object (taken in another placement) as one cloud of two views,
        in this view's world frame: the other's points and camera moved by T_world_object T_world_object'^-1
        (as a robot's two views of one object that did not move). The merged view's camera is the other's."""
        from pipeline.views import CameraView

        T = self.T_world_object @ np.linalg.inv(other.T_world_object)
        moved = other.points @ T[:3, :3].T + T[:3, 3]
        camera = T @ other.T_world_camera
        cameras = (CameraView(tuple(self.viewpoint.tolist()), len(self.points)),
                   CameraView(tuple(camera[:3, 3].tolist()), len(moved)))
        return View(self.object, f"{self.name}+{other.name}", self.index, np.vstack([self.points, moved]),
                    self.T_world_object, camera, cameras)

    @property
    def viewpoint(self) -> np.ndarray | None:
        """Camera position (3,) in the world frame, or None for cuts and when withheld."""
        if self.T_world_camera is None or self.camera_withheld:
            return None
        return self.T_world_camera[:3, 3].copy()

    @property
    def support_plane(self) -> np.ndarray | None:
        """The table z = 0 as [nx, ny, nz, d] for rendered views; None for cuts (object frame, no table)."""
        return None if self.T_world_camera is None else np.array([0.0, 0.0, 1.0, 0.0])

    def to_object(self, points: np.ndarray) -> np.ndarray:
        """World-frame points (N, 3) -> object frame."""
        T = np.linalg.inv(self.T_world_object)
        return points @ T[:3, :3].T + T[:3, 3]

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Object-frame points (N, 3) -> world frame (the cloud's)."""
        T = self.T_world_object
        return points @ T[:3, :3].T + T[:3, 3]


def paired_views(views: list[View]) -> list[View]:
    """Each view merged with the next one of the list (the last with the first; View.merged_with): the
    same number of requests, two views each. A single view stays as it is."""
    if len(views) < 2:
        return list(views)
    return [view.merged_with(views[(k + 1) % len(views)]) for k, view in enumerate(views)]


@dataclass
class DatasetObject:
    root: Path
    record: dict = field(repr=False)

    @property
    def name(self) -> str:
        return self.record["object"]

    @property
    def category(self) -> str:
        return self.record["class"]

    @property
    def role(self) -> str:
        return self.record["role"]

    @property
    def reference(self) -> str | None:
        return self.record.get("reference")

    @property
    def up(self) -> np.ndarray:
        """The record's ``frame.up`` (3,): the body's axis, which need not be the way it stands (rest_up)."""
        return np.asarray((self.record.get("frame") or {}).get("up", [0, 0, 1]), float)

    @cached_property
    def rest_up(self) -> np.ndarray:
        """The object-frame direction that points up when the object rests on the table (3,): read from its
        first view (T_world_object takes it to world z), else the record's ``frame.up``. The record's up is
        the body axis, which can lean: the bleach cleanser's is 4 degrees off the way it stands, the
        banana's lies flat. A reference is prepared with it, and the simulation stands an object by it."""
        views = self.record.get("views") or []
        if not views:
            return self.up
        with np.load(self.root / views[0]["file"], allow_pickle=False) as z:
            return z["T_world_object"][:3, :3].T @ np.array([0.0, 0.0, 1.0])

    @property
    def mesh_path(self) -> Path:
        return self.root / self.record["mesh"]

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.load(self.mesh_path, force="mesh", process=False)

    @property
    def tasks(self) -> dict[str, TaskDefinition]:
        out = {}
        for name, t in (self.record.get("tasks") or {}).items():
            ell = None if t["lengthscale"] is None else float(t["lengthscale"])
            out[name] = TaskDefinition(np.asarray(t["points"], float), np.asarray(t["values"], float), ell)
        return out

    @cached_property
    def groundtruth(self) -> dict[str, np.ndarray]:
        path = self.root / "groundtruth" / f"{self.name}.npz"
        if not path.exists():
            return {}
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def function(self, task: str) -> np.ndarray:
        """f* per true-mesh vertex (V,) float."""
        return self.groundtruth[f"function_{task}"].astype(float)

    def region(self, task: str) -> np.ndarray:
        """The semantic part per true-mesh vertex (V,) bool."""
        return self.groundtruth[f"region_{task}"].astype(bool)

    def views(self) -> list[View]:
        return [self._load(v["file"], f"view{i}", i) for i, v in enumerate(self.record.get("views") or [])]

    def cuts(self) -> list[View]:
        out = []
        for c in self.record.get("cuts") or []:
            name = cut_name(c["file"])
            out.append(self._load(c["file"], name, name))
        return out

    def _load(self, file: str, name: str, index: int | str) -> View:
        with np.load(self.root / file, allow_pickle=False) as z:
            T_cam = z["T_world_camera"] if "T_world_camera" in z.files and name.startswith("view") else None
            return View(self.name, name, index, z["points"].astype(float), z["T_world_object"].astype(float),
                        None if T_cam is None else T_cam.astype(float))


def cut_name(file: str) -> str:
    """A cut's name from its file: ``clouds/NAME__cutx1.npz`` -> ``cutx1`` (the whole stem without ``__``)."""
    return Path(file).stem.split("__")[-1]


def load_dataset(root: str | Path = DEFAULT_DATASET) -> list[DatasetObject]:
    """Every object record of the dataset, sorted by name. DatasetError for a record that cannot be read,
    lacks class, role or mesh, names a file that is not there or a reference that has no record."""
    root = Path(root)
    if not (root / "index.json").exists():
        raise FileNotFoundError(f"{root} is not a dataset folder (no index.json)")
    objects = []
    for path in sorted(root.glob("*.json")):
        record = None if path.name == "index.json" else _read_record(path)
        if record is not None:
            objects.append(DatasetObject(root, record))
    names = {o.name for o in objects}
    for obj in objects:
        if obj.reference is not None and obj.reference not in names:
            raise DatasetError(f"{obj.name}.json names the reference {obj.reference!r}, which has no record "
                               f"in {root}: add {obj.reference}.json or correct the name")
    return objects


def _read_record(path: Path) -> dict | None:
    """The object record in a NAME.json, None for JSON that is not one (no "object" key); DatasetError for a
    record that is unreadable, incomplete or names a missing file."""
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path} is not readable JSON ({exc}): correct it or move it out of the folder") \
            from exc
    if not isinstance(record, dict) or "object" not in record:
        return None
    missing = [key for key in RECORD_KEYS if key not in record]
    if missing:
        raise DatasetError(f"{path} lacks {', '.join(missing)}: every object record needs object, "
                           f"{', '.join(RECORD_KEYS)}")
    files = [record["mesh"]]
    for kind in ("views", "cuts"):
        for i, entry in enumerate(record.get(kind) or []):
            if not isinstance(entry, dict) or "file" not in entry:
                raise DatasetError(f"{path}: {kind}[{i}] must be an object with a \"file\" (relative to the "
                                   "dataset folder)")
            files.append(entry["file"])
    absent = [f for f in files if not (path.parent / f).is_file()]
    if absent:
        raise DatasetError(f"{path} names {', '.join(absent)}, not in {path.parent}: add the file(s) or "
                           "correct the record")
    return record


def check_objects(objects: list[DatasetObject], groundtruth: bool = True) -> None:
    """DatasetError naming the first thing of these objects that a benchmark cannot use: a mesh that cannot
    be read or has no faces; a view or cut file without points (N, 3) and T_world_object (4, 4), or a view
    without T_world_camera (4, 4); a task definition without points, values and lengthscale, or one that
    pipeline.taskfn refuses (a point off the surface: another frame or unit); and, with ``groundtruth``, a
    task without region_TASK and function_TASK of one entry per mesh vertex."""
    for obj in objects:
        n_vertices = _check_mesh(obj)
        for entry in obj.record.get("views") or []:
            _check_cloud(obj.root / entry["file"], camera=True)
        for entry in obj.record.get("cuts") or []:
            _check_cloud(obj.root / entry["file"], camera=False)
        _check_tasks(obj)
        if groundtruth:
            _check_groundtruth(obj, n_vertices)


def _check_tasks(obj: DatasetObject) -> None:
    """DatasetError unless every task definition of the record has points (P, 3) on the mesh, values (P,) in
    [0, 1] and a positive lengthscale (metres)."""
    from pipeline.taskfn import validate_task

    for task, definition in (obj.record.get("tasks") or {}).items():
        if not isinstance(definition, dict) or not {"points", "values", "lengthscale"} <= set(definition):
            raise DatasetError(f"{obj.name}.json: task {task!r} needs points, values and lengthscale")
        try:
            validate_task(obj.mesh.vertices, definition["points"], definition["values"],
                          definition["lengthscale"])
        except (TypeError, ValueError) as exc:  # a TaskError is a ValueError
            raise DatasetError(f"{obj.name}.json: task {task!r}: {exc}") from exc


def _check_mesh(obj: DatasetObject) -> int:
    """The number of vertices of the object's mesh; DatasetError when it cannot be read or has no faces."""
    try:
        mesh = obj.mesh
        n_faces = len(mesh.faces)
    except Exception as exc:  # trimesh raises many types for broken files
        raise DatasetError(f"{obj.mesh_path} cannot be read as a mesh ({exc}): give .obj, .ply, .stl, .off "
                           "or .glb") from exc
    if n_faces == 0:
        raise DatasetError(f"{obj.mesh_path} has no faces: the object's mesh must be a triangle mesh")
    return len(mesh.vertices)


def _check_cloud(path: Path, camera: bool) -> None:
    """DatasetError unless the .npz at path holds points (N, 3) and T_world_object (4, 4), and with camera
    T_world_camera (4, 4)."""
    wanted = {"points": (None, 3), "T_world_object": (4, 4), **({"T_world_camera": (4, 4)} if camera else {})}
    try:
        with np.load(path, allow_pickle=False) as z:
            found = {key: z[key].shape for key in wanted if key in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"{path} is not a readable .npz ({exc})") from exc
    for key, shape in wanted.items():
        got = found.get(key)
        if got is None or len(got) != 2 or any(w not in (None, g) for w, g in zip(shape, got, strict=True)):
            raise DatasetError(f"{path} needs {key} of shape {' x '.join(str(w or 'N') for w in shape)}, got "
                               f"{'nothing' if got is None else ' x '.join(map(str, got))}")


def _check_groundtruth(obj: DatasetObject, n_vertices: int) -> None:
    """DatasetError unless groundtruth/NAME.npz holds region_TASK and function_TASK, (V,) each, for every task
    of the record."""
    path = obj.root / "groundtruth" / f"{obj.name}.npz"
    tasks = list(obj.record.get("tasks") or {})
    if tasks and not path.is_file():
        raise DatasetError(f"{obj.name}.json defines tasks ({', '.join(tasks)}) but there is no {path}")
    try:
        arrays = obj.groundtruth
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"{path} is not a readable .npz ({exc})") from exc
    for task in tasks:
        for key in (f"region_{task}", f"function_{task}"):
            if key not in arrays:
                raise DatasetError(f"{path} lacks {key}: give region_TASK (bool) and function_TASK (float) "
                                   f"per vertex of {obj.mesh_path.name} for every task of {obj.name}.json")
            if arrays[key].shape != (n_vertices,):
                raise DatasetError(f"{path}: {key} has shape {arrays[key].shape}, but "
                                   f"{obj.mesh_path.name} has {n_vertices} vertices: one entry per vertex (a "
                                   "mesh with texture coordinates may load with more vertices than its file "
                                   "lists: save it without them)")


def by_name(objects: list[DatasetObject]) -> dict[str, DatasetObject]:
    return {o.name: o for o in objects}


# ----------------------------------------------------------------------------------------------------------
# scoring (dataset README, "How to score a transfer")
# ----------------------------------------------------------------------------------------------------------

def chamfer_mm(vertices_a: np.ndarray, faces_a: np.ndarray, vertices_b: np.ndarray, faces_b: np.ndarray,
               n: int = 20_000) -> float:
    """Symmetric mean Chamfer distance in millimetres between two meshes (metres), both sampled by area."""
    a = sample_surface(vertices_a, faces_a, n, seed=1)[0]
    b = sample_surface(vertices_b, faces_b, n, seed=2)[0]
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(500.0 * (d_ab.mean() + d_ba.mean()))


def function_mae(observed_object: np.ndarray, reconstruction_vertices_object: np.ndarray, g: np.ndarray,
                 true_vertices: np.ndarray, f_true: np.ndarray) -> tuple[float, float]:
    """(MAE on the observed points, MAE over all true-mesh vertices).

    observed_object: (N, 3) observed points in the object frame; reconstruction_vertices_object: (M, 3) in the
    object frame with g: (M,) transferred values; true_vertices: (V, 3) with f_true: (V,).
    """
    recon_tree = cKDTree(reconstruction_vertices_object)
    true_tree = cKDTree(true_vertices)
    g_obs = g[recon_tree.query(observed_object)[1]]
    f_obs = f_true[true_tree.query(observed_object)[1]]
    g_full = g[recon_tree.query(true_vertices)[1]]
    return float(np.abs(g_obs - f_obs).mean()), float(np.abs(g_full - f_true).mean())


def part_success(contacts_object: np.ndarray, true_vertices: np.ndarray, region: np.ndarray,
                 tolerance: float = 0.01) -> np.ndarray:
    """Per grasp, whether both contacts lie within ``tolerance`` metres of a region vertex.

    contacts_object: (G, 2, 3) finger contacts in the object frame; region: (V,) bool. Returns (G,) bool.
    """
    if len(contacts_object) == 0 or not region.any():
        return np.zeros(len(contacts_object), bool)
    d, _ = cKDTree(true_vertices[region]).query(contacts_object.reshape(-1, 3))
    return (d.reshape(-1, 2) <= tolerance).all(axis=1)


def part_graspable(obj: DatasetObject, T_world_object: np.ndarray, task: str, gripper: str,
                   support_plane: np.ndarray | None = (0.0, 0.0, 1.0, 0.0)) -> bool:
    """Whether the gripper has a collision-free antipodal grasp with both contacts in the true part of the
    task, on the true mesh placed by T_world_object (4, 4) above the support plane [nx, ny, nz, d]: the
    planner run on the ground truth. A part wider than the stroke everywhere has none, whatever the method."""
    return len(part_grasps(obj, T_world_object, task, gripper, support_plane, max_grasps=1)) > 0


def part_grasps(obj: DatasetObject, T_world_object: np.ndarray, task: str, gripper: str,
                support_plane: np.ndarray | None = (0.0, 0.0, 1.0, 0.0), max_grasps: int = 20) -> GraspSet:
    """The planner's best grasps (pipeline.locomo.GraspSet, world frame) with both contacts in the task's true
    part of the true mesh placed by T_world_object (4, 4), free of that mesh and of the support plane."""
    from pipeline.grippers import GRIPPERS
    from pipeline.locomo import plan
    from pipeline.meshmap import vertex_normals

    vertices = np.asarray(obj.mesh.vertices, float) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    faces = np.asarray(obj.mesh.faces, np.int64)
    plane = None if support_plane is None else np.asarray(support_plane, float)
    return plan(vertices, vertex_normals(vertices, faces), obj.region(task), GRIPPERS[gripper], vertices,
                plane, max_grasps=max_grasps)
