"""``tigrasp reconstruct``: a closed mesh from one partial point cloud (GPIS), written as PLY."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cloud", required=True, type=Path,
                        help="point cloud (.npy .npz .ply .pcd .xyz .json; format read from content)")
    parser.add_argument("--support-plane", nargs=4, type=float, metavar=("NX", "NY", "NZ", "D"),
                        help="the table n.x + d = 0 in the cloud's frame, n pointing up")
    parser.add_argument("--viewpoint", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="camera position in the cloud's frame (default: an .npz's T_world_camera)")
    parser.add_argument("--points", type=int, default=600, help="working size after downsampling")
    parser.add_argument("--out", required=True, type=Path, help="mesh file to write (.ply)")


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    import trimesh

    from pipeline.cloud import CloudError, clean_cloud
    from pipeline.cloud_formats import read_cloud
    from pipeline.reconstruct import reconstruct

    if not args.cloud.is_file():
        print(f"error (not_found): no file {args.cloud}")
        return 2
    data = args.cloud.read_bytes()
    viewpoint = np.array(args.viewpoint) if args.viewpoint is not None else _camera_of(data)
    plane = None if args.support_plane is None else np.array(args.support_plane)
    try:
        raw = read_cloud(data)
        start = time.perf_counter()
        cloud = clean_cloud(raw, target_points=args.points, viewpoint=viewpoint, support_plane=plane)
        result = reconstruct(cloud, support_plane=plane, viewpoint=viewpoint)
        seconds = time.perf_counter() - start
    except CloudError as exc:
        print(f"error ({exc.code}): {exc}")
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.Trimesh(result.vertices, result.faces, vertex_normals=result.normals, process=False)
    mesh.vertex_attributes["variance"] = result.variance  # a per-vertex scalar property in the PLY
    mesh.export(args.out, file_type=args.out.suffix.lstrip(".").lower() or "ply")
    d = result.diagnostics
    print(f"points: {len(raw.points)} read, {len(cloud.points)} after cleaning, "
          f"{d['n_training']} GP training")
    print(f"vertices: {len(result.vertices)}, faces: {len(result.faces)}"
          f"{'' if d['symmetry_centre'] is None else ', symmetric completion used'}")
    print(f"seconds: {seconds:.3f} (clean + reconstruct; "
          + ", ".join(f"{k} {v:.3f}" for k, v in d["seconds"].items() if k != "total") + ")")
    print(f"mesh: {args.out.resolve()}")
    return 0


def _camera_of(data: bytes):
    """The camera position stored with a dataset view (.npz bytes with T_world_camera), else None."""
    import io

    import numpy as np

    if data[:4] != b"PK\x03\x04":
        return None
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return z["T_world_camera"][:3, 3].astype(float) if "T_world_camera" in z.files else None
