"""The whole method in one call: clean cloud -> GPIS -> transfer -> u -> region -> LoCoMo grasps.

``plan_grasps(reference, task_values, cloud, params, progress)`` returns a ``Result``: the API.md Result (less
``reference_object_id``, which the server fills), per-stage timings, and the artifacts as bytes. Finding no
grasp is a valid answer with a reason in ``stats``; bad input raises an error with a ``code``.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from pipeline.ambiguity import pose_doubt
from pipeline.cloud import Cloud, CloudError, unit_plane
from pipeline.cloud_clean import clean_cloud
from pipeline.freespace import SeenSpace
from pipeline.grippers import GRIPPERS, Gripper
from pipeline.locomo import GraspSet, LocomoParams, plan
from pipeline.meshmap import face_areas
from pipeline.nograsp import Surface, explain, posed_part
from pipeline.params import PlanError, PlanParams
from pipeline.reconstruct import Reconstruction, reconstruct
from pipeline.region import graspable_region, normalised_variance, utility
from pipeline.table import check_up, find_table, resting_plane
from pipeline.transfer import ReferenceModel, TransferResult, prepare_reference, transfer
from pipeline.viewpoint import estimate_viewpoint
from pipeline.views import observe_views

Progress = Callable[[str, float], None]


@dataclass
class Reference:
    """A reference object: stored mesh (vertices (S, 3), faces (F, 3), its frame, metres), up axis, and the
    precomputation (``model``), prepared on first use when None."""

    vertices: np.ndarray
    faces: np.ndarray
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    model: ReferenceModel | None = None
    name: str = ""
    id: int | None = None

    def prepared(self) -> ReferenceModel:
        if self.model is None:
            self.model = prepare_reference(self.vertices, self.faces, self.up)
        return self.model


@dataclass
class Result:
    """The outcome of one request; ``to_dict`` is the API.md Result, ``artifacts`` the files of a job."""

    task: str | None
    frame_id: str | None
    gripper: Gripper
    grasps: list[dict]
    stats: dict
    timings: dict
    observed: np.ndarray  # (N, 3) the cleaned cloud
    reconstruction: Reconstruction
    g: np.ndarray  # (M,) transferred task function
    u: np.ndarray  # (M,) utility, eq. (8)
    region: np.ndarray  # (M,) bool, the graspable region the grasps were planned in
    params: dict = field(default_factory=dict)  # PlanParams.to_dict() of the request

    def to_dict(self) -> dict:
        """The API.md Result; ``params`` holds the effective request parameters (defaults filled in), so a
        reviewer sees exactly which k_u, epsilon and region mode gave the ``region.npy`` artifact."""
        return {"task": self.task, "frame_id": self.frame_id, "units": "m", "quaternion_order": "xyzw",
                "gripper": self.gripper.to_dict(), "params": self.params, "grasps": self.grasps,
                "stats": self.stats}

    def artifacts(self) -> dict[str, bytes]:
        """API.md artifact names -> file contents; every per-vertex array follows reconstruction.ply's
        vertex order."""
        mesh = self.reconstruction
        return {"reconstruction.ply": coloured_ply(mesh.vertices, mesh.faces, self.u),
                "task_values.npy": _npy(self.g), "variance.npy": _npy(self.reconstruction.variance),
                "utility.npy": _npy(self.u), "region.npy": _npy(np.asarray(self.region, bool)),
                "observed.npy": _npy(self.observed)}


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def colour_map(values: np.ndarray) -> np.ndarray:
    """RGB uint8 (M, 3) for values (M,) in [0, 1]: dark blue (0) -> teal -> yellow (1), viridis-like."""
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
    t = np.clip(np.nan_to_num(np.asarray(values, float)), 0.0, 1.0) * (len(stops) - 1)
    k = np.minimum(t.astype(int), len(stops) - 2)
    w = (t - k)[:, None]
    return np.round((1 - w) * stops[k] + w * stops[k + 1]).astype(np.uint8)


def coloured_ply(vertices: np.ndarray, faces: np.ndarray, values: np.ndarray) -> bytes:
    """Binary little-endian PLY of a mesh with per-vertex colours of values (M,) in [0, 1]."""
    rgb = colour_map(values)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    vertex = np.zeros(len(vertices), [("p", "<f4", 3), ("c", "u1", 3)])
    vertex["p"], vertex["c"] = vertices, rgb
    face = np.zeros(len(faces), [("n", "u1"), ("i", "<i4", 3)])
    face["n"], face["i"] = 3, faces
    return header + vertex.tobytes() + face.tobytes()


def observed_mask(vertices: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(M,) bool: reconstruction vertices (M, 3) within reach of an observed point (N, 3): 2.5 x the cloud's
    median spacing, at least 5 mm."""
    tree = cKDTree(observed)
    spacing = float(np.median(tree.query(observed, k=2)[0][:, 1])) if len(observed) > 1 else 0.0
    d, _ = tree.query(vertices, distance_upper_bound=max(0.005, 2.5 * spacing))
    return np.isfinite(d)


def observation_support(vertices: np.ndarray, observed: np.ndarray, scale: float = 0.0075,
                        floor: float = 0.05) -> np.ndarray:
    """(M,) in [floor, 1]: exp(-d^2 / 2 scale^2), d = distance from each vertex (M, 3) to the observed cloud
    (N, 3). Beyond the paper: the GP variance of the thin-plate GPIS is a weak guide to invented surface
    (inner walls of hollow objects lie close to data yet are wrong), the distance to the data is a direct one;
    the floor keeps the unseen back of a convex object graspable when nothing better exists."""
    d, _ = cKDTree(observed).query(vertices)
    return np.maximum(np.exp(-0.5 * (d / scale) ** 2), floor)


def area_fraction(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray) -> float:
    """Share of the mesh area whose faces have all three vertices in mask (M,)."""
    area = face_areas(vertices, faces)
    total = float(area.sum())
    return float(area[mask[faces].all(axis=1)].sum() / total) if total > 0 else 0.0


def grasp_dicts(grasps: GraspSet, g: np.ndarray, v_tilde: np.ndarray) -> list[dict]:
    """API.md Grasp objects, best first; task_value and uncertainty are the contacts' mean g and v~."""
    quats = Rotation.from_matrix(grasps.rotations).as_quat() if len(grasps) else np.zeros((0, 4))
    out = []
    for k in range(len(grasps)):
        R, idx = grasps.rotations[k], grasps.contact_index[k]
        out.append({"rank": k, "score": float(grasps.scores[k]), "position": grasps.positions[k].tolist(),
                    "orientation": quats[k].tolist(), "rotation": R.tolist(),
                    "width": float(grasps.widths[k]), "opening": float(grasps.openings[k]),
                    "approach": R[:, 0].tolist(), "closing": R[:, 1].tolist(),
                    "contacts": grasps.contacts[k].tolist(),
                    "task_value": float(g[idx].mean()), "uncertainty": float(v_tilde[idx].mean())})
    return out


def plan_grasps(reference: Reference, task_values: np.ndarray, cloud: Cloud, params: PlanParams,
                progress: Progress | None = None, *, task: str | None = None,
                frame_id: str | None = None) -> Result:
    """Task-informed grasps on a partial cloud.

    reference: the class template; task_values: (S,) the task function on its stored vertices, in [0, 1];
    cloud: the observed points (N, 3) in the robot's frame; progress(stage, fraction in [0, 1]) is called as
    each stage starts. Raises PlanError (bad task values), CloudError (unusable cloud) and the transfer's
    errors; finding no grasp is a Result with ``stats["reason"]``.
    """
    report = progress or (lambda stage, fraction: None)
    timings: dict[str, float] = {}
    start = time.perf_counter()

    def stage(name: str, fraction: float) -> None:
        report(name, fraction)
        timings[name] = time.perf_counter()

    task_values = np.asarray(task_values, float)
    if task_values.shape != (len(reference.vertices),) or not np.isfinite(task_values).all() \
            or task_values.min() < 0.0 or task_values.max() > 1.0:
        raise PlanError(f"task_values must be {len(reference.vertices)} finite values in [0, 1], one per "
                        f"stored vertex of the reference; got shape {task_values.shape}",
                        "invalid_task_values")
    gripper = GRIPPERS[params.gripper]
    sent = params.to_dict()
    params, table = resolve_support_plane(cloud, params, stage)
    if params.plane is None:
        check_up(cloud.points, params.cameras)
    params, estimated = resolve_viewpoint(cloud, params, stage)
    cleaned, recon, seen_free = observe(cloud, params, stage)
    if reference.model is None:
        stage("prepare_reference", 0.45)
    model = reference.prepared()
    stage("transfer", 0.55)
    moved = transfer(model, task_values, recon, cleaned.points, params.plane, params.transfer,
                     viewpoint=params.camera, free=seen_free)
    stage("region", 0.8)
    g = moved.values
    u, seen, region = task_region(recon, cleaned.points, g, params)
    stage("grasps", 0.85)
    grasps = region_grasps(recon, cleaned.points, g, u, region, params)
    stage("answer", 0.95)
    implied = implied_support(cleaned.points, params)
    stats = {"n_points": int(len(cloud.points)), "n_points_cleaned": int(len(cleaned.points)),
             "n_views": 1 if params.views is None else len(params.views),
             "n_reconstruction_vertices": int(len(recon.vertices)),
             "graspable_fraction": area_fraction(recon.vertices, recon.faces, region),
             "observed_fraction": area_fraction(recon.vertices, recon.faces, seen),
             "n_region_vertices": int(region.sum()), "max_utility": float(u.max()) if len(u) else 0.0,
             "region_observed_fraction": float(seen[region].mean()) if region.any() else 0.0,
             "n_grasps": len(grasps), "transfer_method": moved.method, "planner": grasps.diagnostics,
             "estimated_viewpoint": None if estimated is None else estimated.tolist(),
             "estimated_support_plane": None if table is None else table.tolist(),
             "implied_support_plane": None if implied is None else implied.tolist(),
             "up": params.up.tolist()}
    stats.update(next_steps(grasps, params, Surface(recon.vertices, g, seen), u, region, moved, task_values,
                            cleaned.points,
                            lambda: posed_part(moved.posed, task_values, cleaned.points, params.camera,
                                               params.up, seen_free)))
    end = time.perf_counter()
    marks = list(timings.items()) + [("end", end)]
    timings = {name: t_next - t for (name, t), (_, t_next) in zip(marks, marks[1:], strict=False)}
    timings["total"] = end - start
    report("done", 1.0)
    return Result(task, frame_id, gripper, grasp_dicts(grasps, g, normalised_variance(recon.variance)), stats,
                  timings, cleaned.points, recon, g, u, region, sent)


def next_steps(grasps: GraspSet, params: PlanParams, recon: Surface, u: np.ndarray, region: np.ndarray,
               moved: TransferResult, task_values: np.ndarray, observed: np.ndarray,
               reference_part: Callable[[], Surface | None]) -> dict:
    """The answer's stats beyond the grasps, which tell a robot what to do next: part_hidden,
    suggested_viewpoint and the pose check (pose_spread_deg, pose_support, pose_ambiguous:
    pipeline.ambiguity on the top grasp); without grasps also why (nograsp.explain: reason_code, reason,
    part_unseen_fraction), whose suggested viewpoint then faces the hidden part. recon: the reconstruction
    with g and seen; u, region (M,); moved: the transfer; task_values (S,) on the reference's stored
    vertices; observed (N, 3) the cleaned cloud; reference_part() -> nograsp.posed_part's surface, asked
    for only when there is no grasp."""
    doubt = pose_doubt(grasps.contacts[0] if len(grasps) else None, moved.posed, task_values,
                       moved.diagnostics.get("yaw_spread_deg", 0.0), observed, params.camera, params.up)
    out = {"part_hidden": False, "suggested_viewpoint": doubt.suggested_viewpoint,
           "pose_spread_deg": doubt.spread_deg, "pose_support": doubt.support,
           "pose_ambiguous": doubt.ambiguous}
    if len(grasps) == 0:
        answer = explain(grasps, params, recon, u, region, reference_part())
        reason = answer.reason
        if grasps.diagnostics.get("n_table_collisions") and params.implies_support:
            reason += ("; no support_plane was sent or found, so the hand keeps above the cloud's lowest "
                       "point, where the object is taken to rest (stats.implied_support_plane): send "
                       "support_plane, or imply_support_plane false for an object that rests on nothing")
        out.update(reason_code=grasps.reason_code, reason=reason, part_hidden=answer.part_hidden,
                   suggested_viewpoint=answer.suggested_viewpoint,
                   part_unseen_fraction=answer.part_unseen_fraction)
    return out


def implied_support(observed: np.ndarray, params: PlanParams) -> np.ndarray | None:
    """The plane (4,) the grasps keep clear of when the request has no support plane, sent or found:
    where the object rests (pipeline.table.resting_plane of the cleaned cloud observed (N, 3) along
    params.up), or None with a support plane or with imply_support_plane false."""
    return resting_plane(observed, params.up) if params.implies_support else None


def collision_plane(observed: np.ndarray, params: PlanParams) -> np.ndarray | None:
    """The plane (4,) no part of the hand may pass below: the support plane, else the implied one."""
    return params.plane if params.plane is not None else implied_support(observed, params)


def resolve_support_plane(cloud: Cloud, params: PlanParams,
                          stage: Progress | None = None) -> tuple[PlanParams, np.ndarray | None]:
    """The parameters to plan with, and the estimated support plane (4,) or None. A cloud sent without
    support_plane, with estimate_support_plane, that holds the table it stands on (pipeline.table.find_table)
    is planned on that table, as if the request had given it; its points are then dropped with the table's
    band as a given plane's are. Otherwise the parameters as they are."""
    if params.support_plane is not None or not params.estimate_support_plane:
        return params, None
    (stage or (lambda name, fraction: None))("estimate_support_plane", 0.0)
    table = find_table(cloud.points, params.camera)
    if table is None:
        return params, None
    return replace(params, support_plane=tuple(table.tolist())), table


def check_gravity(cloud: Cloud, params: PlanParams) -> None:
    """At request time, the check_up that plan_grasps makes once resolve_support_plane has run: raises
    CloudError implausible_up for a cloud without support_plane whose frame's +z cannot be up, unless a table
    found in it (with estimate_support_plane) says which way is. The table is looked for only when the camera
    alone refutes +z."""
    if params.plane is not None:
        return
    try:
        check_up(cloud.points, params.cameras)
    except CloudError:
        if resolve_support_plane(cloud, params)[0].plane is None:
            raise


def resolve_viewpoint(cloud: Cloud, params: PlanParams, stage: Progress | None = None,
                      target_points: int = 600) -> tuple[PlanParams, np.ndarray | None]:
    """The parameters to plan with, and the estimated camera position (3,) or None. A single view sent
    without its viewpoint, on a support plane, with estimate_viewpoint: the viewpoint is estimated from the
    cleaned cloud (pipeline.viewpoint), since the seen-free space, the height check and the suggested
    viewpoints all need one. Otherwise the parameters as they are."""
    if params.camera is not None or params.views is not None or params.plane is None \
            or not params.estimate_viewpoint:
        return params, None
    (stage or (lambda name, fraction: None))("estimate_viewpoint", 0.0)
    cleaned = clean_cloud(cloud, target_points, None, params.plane, params.drop_flying_pixels)
    estimated = estimate_viewpoint(cleaned.points, unit_plane(params.plane))
    return replace(params, viewpoint=tuple(estimated.tolist())), estimated


def observe(cloud: Cloud, params: PlanParams, stage: Progress | None = None,
            target_points: int = 600) -> tuple[Cloud, Reconstruction, SeenSpace | None]:
    """The task-independent stages: the cleaned cloud (about ``target_points``), its GPIS reconstruction and,
    for a cloud of several views, what they saw empty (None for one view: each stage rebuilds that from the
    viewpoint). stage(name, fraction) is called as each starts."""
    mark = stage or (lambda name, fraction: None)
    mark("clean", 0.0)
    seen_free = None
    if params.views is None:
        cleaned = clean_cloud(cloud, target_points, params.camera, params.plane, params.drop_flying_pixels)
    else:
        cleaned, seen_free = observe_views(cloud, params.views, params.plane, target_points,
                                           params.drop_flying_pixels)
    mark("reconstruct", 0.05)
    recon = reconstruct(cleaned, support_plane=params.plane, viewpoint=params.camera, free=seen_free)
    return cleaned, recon, seen_free


def task_region(recon: Reconstruction, observed: np.ndarray, g: np.ndarray,
                params: PlanParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u (M,) of eq. (8), observed mask (M,), graspable region (M,) bool) for g (M,) on the reconstruction;
    observed: (N, 3) the cleaned cloud."""
    u = utility(g, recon.variance, params.k_u)
    seen = observed_mask(recon.vertices, observed)
    return u, seen, graspable_region(params.region, g, u, params.epsilon, seen)


def region_grasps(recon: Reconstruction, observed: np.ndarray, g: np.ndarray, u: np.ndarray,
                  region: np.ndarray, params: PlanParams) -> GraspSet:
    """LoCoMo grasps with contacts in the region, ranked with the utility u (or g when the region ignores
    the uncertainty) and the observation support of each contact; the hand stays above collision_plane."""
    weight = u if params.region == "uncertainty" else g
    return plan(recon.vertices, recon.normals, region, GRIPPERS[params.gripper], observed,
                collision_plane(observed, params),
                weight, observation_support(recon.vertices, observed), params.max_grasps,
                LocomoParams(table_margin=params.table_margin), params.camera)
