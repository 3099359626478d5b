"""The evaluation dataset (data/dataset, or ../shared/dataset): records, views, ground truth and the
scoring rules of its README (Chamfer distance, function MAE, part success), and whether a hand can grasp a
task's part at all."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from pipeline.meshmap import sample_surface

DEFAULT_DATASET = Path(__file__).resolve().parent.parent / "data" / "dataset"


@dataclass(frozen=True)
class TaskDefinition:
    """points: (P, 3) metres, object frame; values: (P,) in [0, 1]; lengthscale: metres."""

    points: np.ndarray
    values: np.ndarray
    lengthscale: float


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

    @property
    def viewpoint(self) -> np.ndarray | None:
        """Camera position (3,) in the world frame, or None for cuts."""
        return None if self.T_world_camera is None else self.T_world_camera[:3, 3].copy()

    @property
    def support_plane(self) -> np.ndarray | None:
        """The table z = 0 as [nx, ny, nz, d] for rendered views; None for cuts (object frame, no table)."""
        return None if self.T_world_camera is None else np.array([0.0, 0.0, 1.0, 0.0])

    def to_object(self, points: np.ndarray) -> np.ndarray:
        """World-frame points (N, 3) -> object frame."""
        T = np.linalg.inv(self.T_world_object)
        return points @ T[:3, :3].T + T[:3, 3]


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
        return np.asarray(self.record.get("frame", {}).get("up", [0, 0, 1]), float)

    @property
    def mesh_path(self) -> Path:
        return self.root / self.record["mesh"]

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.load(self.mesh_path, force="mesh", process=False)

    @property
    def tasks(self) -> dict[str, TaskDefinition]:
        out = {}
        for name, t in self.record.get("tasks", {}).items():
            out[name] = TaskDefinition(np.asarray(t["points"], float), np.asarray(t["values"], float),
                                       float(t["lengthscale"]))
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
        return [self._load(v["file"], f"view{i}", i) for i, v in enumerate(self.record.get("views", []))]

    def cuts(self) -> list[View]:
        out = []
        for c in self.record.get("cuts", []):
            name = Path(c["file"]).stem.split("__")[-1]
            out.append(self._load(c["file"], name, name))
        return out

    def _load(self, file: str, name: str, index: int | str) -> View:
        with np.load(self.root / file, allow_pickle=False) as z:
            T_cam = z["T_world_camera"] if "T_world_camera" in z.files and name.startswith("view") else None
            return View(self.name, name, index, z["points"].astype(float), z["T_world_object"].astype(float),
                        None if T_cam is None else T_cam.astype(float))


def load_dataset(root: str | Path = DEFAULT_DATASET) -> list[DatasetObject]:
    """Every object record of the dataset, sorted by name."""
    root = Path(root)
    if not (root / "index.json").exists():
        raise FileNotFoundError(f"{root} is not a dataset folder (no index.json)")
    records = [json.loads(p.read_text()) for p in sorted(root.glob("*.json")) if p.name != "index.json"]
    return [DatasetObject(root, r) for r in records if "object" in r]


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
    from pipeline.grippers import GRIPPERS
    from pipeline.locomo import plan
    from pipeline.meshmap import vertex_normals

    vertices = np.asarray(obj.mesh.vertices, float) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    faces = np.asarray(obj.mesh.faces, np.int64)
    plane = None if support_plane is None else np.asarray(support_plane, float)
    grasps = plan(vertices, vertex_normals(vertices, faces), obj.region(task), GRIPPERS[gripper], vertices,
                  plane, max_grasps=1)
    return len(grasps) > 0
