"""``tigrasp plan``: task-informed grasps on a partial cloud, from a reference mesh and a task definition.

Several views of the object (``--cloud`` and ``--viewpoint`` repeated, in the same order, all in one frame)
are planned on together, as a request with ``views``: the robot looked again where an answer suggested.

The reference's precomputation is cached on disk ($TIGRASP_CACHE_DIR, default var/cache), keyed by the hash of
the mesh file and its up axis, so a second run on the same reference skips it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

DEFAULT_CACHE = Path("var") / "cache"  # from the working directory: an installed package's folder is not ours


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reference", required=True, type=Path,
                        help="reference mesh (.obj .ply .stl .off .glb) or full cloud, object frame, metres")
    parser.add_argument("--task", required=True, type=Path,
                        help='task JSON {"points", "values", "lengthscale"}, or a dataset record')
    parser.add_argument("--task-name", help="which of a dataset record's tasks to use (e.g. pour)")
    parser.add_argument("--cloud", required=True, type=Path, action="append",
                        help="partial cloud (.npy .npz .ply .pcd .xyz .json; format read from content); "
                             "repeat it for several views of the object in one frame")
    parser.add_argument("--units", choices=("m", "cm", "mm", "in"), default="m",
                        help="the reference file's length unit, in: inches (the cloud is always metres)")
    parser.add_argument("--up", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="the reference's up axis in its own frame (default +Z; +Y for a .glb, which "
                             "glTF makes Y-up)")
    parser.add_argument("--k-u", type=float, default=0.8, help="uncertainty gain K_u in [0, 1], eq. (8)")
    parser.add_argument("--epsilon", type=float, default=0.5, help="region threshold on u (or g)")
    parser.add_argument("--region", default="uncertainty",
                        choices=("uncertainty", "observed", "reconstruction"))
    parser.add_argument("--max-grasps", type=int, default=20)
    parser.add_argument("--gripper", default="pg70", help="pg70 (default), franka or wsg50")
    parser.add_argument("--transfer", default="default", help="transfer method: default, fm, icp or cpd")
    parser.add_argument("--support-plane", nargs=4, type=float, metavar=("NX", "NY", "NZ", "D"),
                        help="the table n.x + d = 0 in the cloud's frame, n pointing up")
    parser.add_argument("--viewpoint", nargs=3, type=float, metavar=("X", "Y", "Z"), action="append",
                        help="camera position in the cloud's frame (default: an .npz's T_world_camera); with "
                             "several clouds, one per cloud in their order")
    parser.add_argument("--drop-flying-pixels", action="store_true",
                        help="remove the cloud's lone points first (a sensor's spikes, mixed edge pixels)")
    parser.add_argument("--no-estimate-viewpoint", action="store_true",
                        help="without --viewpoint, plan without a camera position instead of estimating one "
                             "from the cloud (which needs --support-plane)")
    parser.add_argument("--no-estimate-support-plane", action="store_true",
                        help="without --support-plane, plan without a table instead of finding the one the "
                             "object stands on among the cloud's points")
    parser.add_argument("--no-imply-support-plane", action="store_true",
                        help="without a support plane, sent or found, let the hand pass below the cloud's "
                             "lowest point (an object held or hanging, resting on nothing)")
    parser.add_argument("--table-margin", type=float,
                        help="metres the hand stays above the support plane (default 0.002; more for a plane "
                             "that is an estimate)")
    parser.add_argument("--frame-id", default="", help="the cloud's frame name, copied into the result")
    parser.add_argument("--artifacts", type=Path, help="folder for reconstruction.ply, task_values.npy, ...")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the reference cache")
    parser.add_argument("--out", required=True, type=Path, help="result JSON to write")


def cache_dir() -> Path:
    return Path(os.environ.get("TIGRASP_CACHE_DIR") or DEFAULT_CACHE)


def reference_key(mesh_bytes: bytes, up) -> str:
    """sha256 of the mesh file's bytes and the up axis: the cache key of a reference's precomputation."""
    import hashlib

    import numpy as np

    from pipeline.transfer import FORMAT_VERSION

    digest = hashlib.sha256(mesh_bytes)
    digest.update(np.asarray(up, np.float64).tobytes())
    digest.update(f"v{FORMAT_VERSION}".encode())
    return digest.hexdigest()


def load_reference(path: Path, up, use_cache: bool = True, units: str = "m"):
    """(Reference, whether it came from the cache); ``units``: the mesh file's (pipeline.shapes.UNITS);
    ``up``: its up axis (3,), or None for the format's default (pipeline.shapes.default_up)."""
    import numpy as np

    from pipeline.run import Reference
    from pipeline.shapes import default_up, load_object
    from pipeline.transfer import ReferenceModel

    data = path.read_bytes()
    vertices, faces, _ = load_object(data, filename=path.name, units=units)
    up = default_up(data, path.name) if up is None else up
    reference = Reference(vertices, faces, tuple(up), name=path.stem)
    key = reference_key(data if units == "m" else data + b"\0units=" + units.encode(), up)
    file = cache_dir() / f"reference-{key}.bin"
    if use_cache and file.exists():
        try:
            model = ReferenceModel.from_bytes(file.read_bytes())
            if len(model.vertices) == len(vertices) and np.allclose(model.vertices, vertices):
                reference.model = model
                return reference, True
        except (ValueError, KeyError, OSError):
            pass  # stale or damaged: prepare again and overwrite
    model = reference.prepared()
    if use_cache:
        file.parent.mkdir(parents=True, exist_ok=True)
        tmp = file.with_suffix(".tmp")
        tmp.write_bytes(model.to_bytes())
        tmp.replace(file)
    return reference, False


def read_task(path: Path, name: str | None) -> tuple[str, dict]:
    """(task name, {"points", "values", "lengthscale"}) from a task JSON or a dataset record (its only task
    when it has one and no name is given)."""
    import json

    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f'{path} is not valid JSON ({exc}): the task file holds {{"points", "values", '
                         '"lengthscale"}} or a dataset record') from exc
    if not isinstance(record, dict):
        raise ValueError(f'{path} must hold a JSON object {{"points", "values", "lengthscale"}} or a dataset '
                         "record")
    if "tasks" in record or ("object" in record and "points" not in record):  # a task names its object too
        tasks = record.get("tasks") or {}
        if not isinstance(tasks, dict) or not tasks:
            raise ValueError(f"{path} is a dataset record without task definitions: give another record or a "
                             'task JSON {"points", "values", "lengthscale"}')
        if name is None and len(tasks) == 1:
            name = next(iter(tasks))
        if name not in tasks:
            raise ValueError(f"{path} holds tasks {', '.join(tasks)}: choose one with --task-name")
        where, task = f"{path}: task {name!r}", tasks[name]
    else:
        where, task, name = str(path), record, name or record.get("task") or path.stem
    if not isinstance(task, dict) or "points" not in task or "values" not in task:
        raise ValueError(f'{where} needs "points" and "values" (and optionally "lengthscale")')
    return name, task


def _camera_of(path: Path):
    """The camera position of an .npz cloud's ``T_world_camera`` (4 x 4), or None (not an .npz, none given,
    or an unreadable archive, which reading the cloud reports)."""
    import io
    import zipfile

    import numpy as np

    data = path.read_bytes()
    if data[:4] != b"PK\x03\x04":
        return None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if "T_world_camera" not in z.files:
                return None
            pose = np.asarray(z["T_world_camera"], float)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError):
        return None
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"{path}: T_world_camera must be a finite 4 x 4 pose, got shape {pose.shape}; "
                         "or give --viewpoint X Y Z")
    return pose[:3, 3].tolist()


def read_views(paths: list[Path], viewpoints: list | None) -> tuple:
    """(cloud, viewpoint, views) for PlanParams from the --cloud files and --viewpoint triples: one cloud
    with its viewpoint (or its .npz camera, or none), or several merged in order with a ``views`` entry each
    (pipeline.views). Raises ValueError saying what is missing."""
    import numpy as np

    from pipeline.cloud import Cloud
    from pipeline.cloud_formats import read_cloud

    if viewpoints and len(viewpoints) != len(paths):
        raise ValueError(f"{len(paths)} --cloud and {len(viewpoints)} --viewpoint: give one viewpoint per "
                         "cloud, in the same order (or none, to read each .npz's T_world_camera)")
    clouds = [read_cloud(path) for path in paths]
    cameras = viewpoints or [_camera_of(path) for path in paths]
    if len(paths) == 1:
        return clouds[0], cameras[0], None
    missing = [str(path) for path, camera in zip(paths, cameras, strict=True) if camera is None]
    if missing:
        raise ValueError(f"several views need each one's camera: give --viewpoint X Y Z for every cloud "
                         f"(none in {', '.join(missing)})")
    normals = None
    if any(c.normals is not None for c in clouds):  # zero normals are estimated when the cloud is cleaned
        normals = np.vstack([np.zeros_like(c.points) if c.normals is None else c.normals for c in clouds])
    views = [{"viewpoint": list(camera), "n_points": len(c.points)}
             for c, camera in zip(clouds, cameras, strict=True)]
    return Cloud(np.vstack([c.points for c in clouds]), normals), None, views


def run(args: argparse.Namespace) -> int:
    import json
    import time

    from pipeline.cloud import CloudError, check_view, validate_cloud
    from pipeline.params import PlanError, PlanParams
    from pipeline.run import plan_grasps
    from pipeline.shapes import MeshError
    from pipeline.taskfn import TaskError, task_function
    from pipeline.transfer import TransferError
    from pipeline.views import ViewsError, check_views

    try:
        task_name, task = read_task(args.task, args.task_name)
        cloud, viewpoint, views = read_views(args.cloud, args.viewpoint)
        params = PlanParams(k_u=args.k_u, epsilon=args.epsilon, region=args.region,
                            max_grasps=args.max_grasps, gripper=args.gripper,
                            support_plane=args.support_plane, transfer=args.transfer,
                            viewpoint=viewpoint, views=views, drop_flying_pixels=args.drop_flying_pixels,
                            estimate_viewpoint=not args.no_estimate_viewpoint,
                            estimate_support_plane=not args.no_estimate_support_plane,
                            imply_support_plane=not args.no_imply_support_plane,
                            **({} if args.table_margin is None else {"table_margin": args.table_margin}))
        cloud = validate_cloud(cloud)  # a bad cloud fails before the reference's preparation
        if params.views is None:
            check_view(cloud.points, params.plane, params.camera)
        else:
            check_views(cloud.points, params.plane, params.views)
        t0 = time.perf_counter()
        reference, cached = load_reference(args.reference, args.up, not args.no_cache, args.units)
        t_reference = time.perf_counter() - t0
        values = task_function(reference.vertices, task["points"], task["values"], task.get("lengthscale"),
                               reference.faces)
        result = plan_grasps(reference, values, cloud, params, task=task_name, frame_id=args.frame_id,
                             progress=lambda stage, fraction: print(f"  {fraction:4.0%} {stage}", flush=True))
    except (PlanError, CloudError, MeshError, TaskError, TransferError, ViewsError) as exc:
        print(f"error ({exc.code}): {exc}", file=sys.stderr)
        if exc.code == "point_off_surface" and args.units != "m":
            print(f"  the task's points are metres in the reference's frame: --units {args.units} scales the "
                  "reference file only", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # the API.md Result: no database here, so no stored object or task version to name
    out = {**result.to_dict(), "reference_object_id": None, "task_version": None,
           "timings": {"reference": t_reference, **result.timings},
           "reference": {"name": reference.name, "cached": cached}, "params": result.params}
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
        if args.artifacts:
            args.artifacts.mkdir(parents=True, exist_ok=True)
            for name, data in result.artifacts().items():
                (args.artifacts / name).write_bytes(data)
    except OSError as exc:
        print(f"error: could not write the result: {exc}", file=sys.stderr)
        return 2
    print_summary(out)
    print(f"result: {args.out.resolve()}")
    if args.artifacts:
        print(f"artifacts: {args.artifacts.resolve()}")
    return 0


def table_found(plane) -> str:
    """The line that reports a support plane [nx, ny, nz, d] found in a cloud sent without one."""
    numbers = ", ".join(f"{v:.4f}" for v in plane)
    return f"no support plane given: the table was found in the cloud at [{numbers}]"


def print_summary(result: dict, top: int = 5) -> None:
    stats, timings = result["stats"], result["timings"]
    print(f"task {result['task']!r}: {stats['n_grasps']} grasps, graspable fraction "
          f"{stats['graspable_fraction']:.2f}, {stats['n_reconstruction_vertices']} reconstruction vertices")
    if stats.get("estimated_support_plane"):
        print(table_found(stats["estimated_support_plane"]))
    if stats.get("estimated_viewpoint"):
        x, y, z = stats["estimated_viewpoint"]
        print(f"no viewpoint given: the camera was estimated at ({x:.3f}, {y:.3f}, {z:.3f})")
    if not result["grasps"]:
        print(f"no grasp: {stats['reason']}")
    elif stats.get("pose_ambiguous"):
        print(f"the view leaves the object's turn open (±{stats['pose_spread_deg']:.0f} degrees about its "
              f"axis): the best grasp stays on the task's part for {100 * stats['pose_support']:.0f} % of "
              f"those turns")
    if stats.get("suggested_viewpoint"):
        x, y, z = stats["suggested_viewpoint"]
        print(f"look again from ({x:.3f}, {y:.3f}, {z:.3f}), then plan on both views: add --cloud NEW "
              f"--viewpoint {x:.3f} {y:.3f} {z:.3f}")
    for g in result["grasps"][:top]:
        p, a = g["position"], g["approach"]
        print(f"  #{g['rank']} score {g['score']:.3f} width {1000 * g['width']:.1f} mm at "
              f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) approach ({a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f}) "
              f"task value {g['task_value']:.2f}")
    print("seconds: " + ", ".join(f"{k} {v:.3f}" for k, v in timings.items()))
