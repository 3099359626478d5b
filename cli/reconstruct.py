"""``tigrasp reconstruct``: a closed mesh from a partial point cloud (GPIS), written as PLY.

Several views of the object (``--cloud`` and ``--viewpoint`` repeated, in one frame) are reconstructed
together, each cleaned with its own camera (pipeline.views), as ``tigrasp plan`` does.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cloud", required=True, type=Path, action="append",
                        help="point cloud (.npy .npz .ply .pcd .xyz .json; format read from content); "
                             "repeat it for several views of the object in one frame")
    parser.add_argument("--support-plane", nargs=4, type=float, metavar=("NX", "NY", "NZ", "D"),
                        help="the table n.x + d = 0 in the cloud's frame, n pointing up")
    parser.add_argument("--viewpoint", nargs=3, type=float, metavar=("X", "Y", "Z"), action="append",
                        help="camera position in the cloud's frame (default: an .npz's T_world_camera); with "
                             "several clouds, one per cloud in their order")
    parser.add_argument("--points", type=int, default=600, help="working size after downsampling")
    parser.add_argument("--out", required=True, type=Path, help="mesh file to write (.ply)")


def run(args: argparse.Namespace) -> int:
    import time

    import trimesh

    from cli.plan import read_views, table_found
    from pipeline.cloud import MIN_POINTS, CloudError, check_view
    from pipeline.params import PlanError, PlanParams
    from pipeline.run import observe, resolve_support_plane, resolve_viewpoint
    from pipeline.views import ViewsError, check_views

    missing = [str(path) for path in args.cloud if not path.is_file()]
    if missing:
        print(f"error (not_found): no file {', '.join(missing)}", file=sys.stderr)
        return 2
    if args.points < MIN_POINTS:
        print(f"error: --points must be at least {MIN_POINTS}, got {args.points}", file=sys.stderr)
        return 2
    if args.out.suffix.lower() != ".ply":
        print(f"error: --out must be a .ply file (it carries the per-vertex variance), got {args.out}",
              file=sys.stderr)
        return 2
    try:
        raw, viewpoint, views = read_views(args.cloud, args.viewpoint)
        params = PlanParams(support_plane=args.support_plane, viewpoint=viewpoint, views=views)
        if params.views is None:  # the request-time checks of tigrasp plan and the service
            check_view(raw.points, params.plane, params.camera)
        else:
            check_views(raw.points, params.plane, params.views)
        start = time.perf_counter()
        params, table = resolve_support_plane(raw, params)
        params, estimated = resolve_viewpoint(raw, params, target_points=args.points)
        cloud, result, _ = observe(raw, params, target_points=args.points)
        seconds = time.perf_counter() - start
    except (CloudError, PlanError, ViewsError) as exc:
        print(f"error ({exc.code}): {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    mesh = trimesh.Trimesh(result.vertices, result.faces, vertex_normals=result.normals, process=False)
    mesh.vertex_attributes["variance"] = result.variance  # a per-vertex scalar property in the PLY
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        mesh.export(args.out, file_type="ply")
    except OSError as exc:
        print(f"error: could not write the mesh: {exc}", file=sys.stderr)
        return 2
    d = result.diagnostics
    if table is not None:
        print(table_found(table))
    if estimated is not None:
        x, y, z = estimated
        print(f"no viewpoint given: the camera was estimated at ({x:.3f}, {y:.3f}, {z:.3f})")
    print(f"points: {len(raw.points)} read from {len(args.cloud)} view(s), {len(cloud.points)} after "
          f"cleaning, {d['n_training']} GP training")
    print(f"vertices: {len(result.vertices)}, faces: {len(result.faces)}"
          f"{'' if d['symmetry_centre'] is None else ', symmetric completion used'}")
    print(f"seconds: {seconds:.3f} (clean + reconstruct; "
          + ", ".join(f"{k} {v:.3f}" for k, v in d["seconds"].items() if k != "total") + ")")
    print(f"mesh: {args.out.resolve()}")
    return 0
