"""How much does the class transfer's scale decide, and does its consistency score see it? For views or cuts
of a test object, the one-scale alignment that ``eval transfer``'s ``icp`` and ``default`` start from
(``baselines.align``) is refitted (yaw and position; the reference stays upright) at fixed multiples of its
scale factor; this prints, per multiple, the consistency score (``baselines.score_pose``, in millimetres;
lower is better), its terms and the function MAE of every task on the observed points, read through the
reposed reference as ``icp`` reads it.

    .venv/bin/python scripts/scale_sweep.py [--object ycb_021_bleach_cleanser] [--views cutx1 cutz3]
        [--factors 0.8 0.9 ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import pipeline.baselines as bl
from bench.cases import view_params
from bench.dataset import DEFAULT_DATASET, by_name, function_mae, load_dataset
from pipeline.cloud import Cloud
from pipeline.mesh_formats import load_mesh
from pipeline.request import prepare_request
from pipeline.run import observe
from pipeline.transfer import prepare_reference, read_through_pose

FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5)


def sweep(obj, reference, model, view, factors: tuple[float, ...]) -> list[str]:
    """Lines of the table for one view or cut: factor, scale, score and its terms, MAE per task."""
    cloud, recon, seen_free = observe(Cloud(view.points), view_params(view))
    up = None if view.support_plane is not None else obj.rest_up
    request = prepare_request(recon, cloud.points, view.support_plane, up, view.viewpoint, free=seen_free)
    tasks = [t for t in obj.tasks if t in reference.tasks]
    values = np.stack([reference.function(t) for t in tasks], axis=1)
    params, ref_tree = bl.AlignParams(anisotropic=False), cKDTree(model.samples)
    alignment = bl.align(model.samples, model.sample_normals, request.observed, request.vertices, True,
                         params, request.free_clearance, ref_tree)
    observed_object, recon_object = view.to_object(view.points), view.to_object(recon.vertices)
    true_vertices = np.asarray(obj.mesh.vertices)
    lines = [f"{obj.name} {view.index}: tasks {', '.join(tasks)}"]
    for factor in factors:
        log_s = np.full(2, alignment.pose.log_s[0] + np.log(factor))
        kept = alignment.candidates[: params.n_keep]
        starts = [bl.Pose(pose.theta, pose.t.copy(), log_s.copy()) for _, pose in kept]
        poses = bl.icp(starts, request.observed, request.vertices[: params.n_fine_points], ref_tree,
                       model.samples, model.sample_normals, params.fine_iterations, params, False, log_s)
        scored = [bl.score_pose(p, request.observed, model.samples, request.vertex_tree,
                                request.free_clearance, params) for p in poses]
        best = int(np.argmin([score for score, _ in scored]))
        g = np.clip(read_through_pose(model, values, poses[best], request.vertices), 0.0, 1.0)
        mae = [function_mae(observed_object, recon_object, g[:, i], true_vertices, obj.function(t))[0]
               for i, t in enumerate(tasks)]
        score, terms = scored[best]
        lines.append(f"  x{factor:.2f} scale {np.exp(log_s[0]):.3f} score {1000 * score:.2f} mm ("
                     + ", ".join(f"{k} {1000 * v:.2f}" for k, v in terms.items()) + ") MAE "
                     + " ".join(f"{t}={m:.3f}" for t, m in zip(tasks, mae, strict=True)))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    parser.add_argument("--object", default="ycb_021_bleach_cleanser", help="a test object of the dataset")
    parser.add_argument("--views", nargs="+", default=["cutx1", "cutz3"],
                        help="view indices or cut names, as eval transfer names them")
    parser.add_argument("--factors", nargs="+", type=float, default=list(FACTORS),
                        help="multiples of the fitted scale factor")
    args = parser.parse_args()
    named = by_name(load_dataset(args.dataset))
    if args.object not in named or not named[args.object].record.get("reference"):
        raise SystemExit(f"{args.object} is not a test object of {args.dataset}")
    obj = named[args.object]
    reference = named[obj.reference]
    model = prepare_reference(*load_mesh(reference.mesh_path), up=reference.rest_up)
    views = {str(v.index): v for v in obj.views() + obj.cuts()}
    unknown = [v for v in args.views if v not in views]
    if unknown:
        raise SystemExit(f"no view {', '.join(unknown)} of {obj.name}; choose from {', '.join(views)}")
    for name in args.views:
        print("\n".join(sweep(obj, reference, model, views[name], tuple(args.factors))))


if __name__ == "__main__":
    main()
