"""How much does a reconstruction move when the cloud changes a little? Every view of the dataset is
reconstructed as ``tigrasp bench reconstruct`` does (clean, GPIS; table z = 0 and the camera given), once as
it is and once per seed with a random ``--share`` of its points removed (a sensor's dropouts: the same
surface, sampled a little differently). Prints, per view, the Chamfer distance of each run (mm), then the
median and p90 over the views of the Chamfer as given and of the spread (largest minus smallest of a view's
runs), and the views that spread most.

    .venv/bin/python scripts/stability_check.py [--share 0.01] [--seeds 3] [--objects NAME ...]
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.arguments import add_objects, check_parser, pick_objects, run_check
from bench.cases import view_params
from bench.dataset import View, chamfer_mm, load_dataset
from pipeline.cloud import Cloud
from pipeline.run import observe


def thinned(view: View, share: float, seed: int) -> View:
    """The view without a random ``share`` of its points."""
    keep = np.random.default_rng(seed).random(len(view.points)) >= share
    return replace(view, points=view.points[keep])


def chamfer_of(view: View, true_vertices: np.ndarray, true_faces: np.ndarray) -> float:
    """Chamfer distance (mm) of the view's reconstruction to the true mesh (world frame)."""
    _, result, _ = observe(Cloud(view.points), view_params(view))
    return chamfer_mm(result.vertices, result.faces, true_vertices, true_faces)


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--share", type=float, default=0.01, help="share of each view's points removed")
    parser.add_argument("--seeds", type=int, default=3, help="thinned runs per view")
    add_objects(parser, "dataset objects")
    args = parser.parse_args()
    if not 0.0 < args.share < 0.5 or args.seeds < 1:
        parser.error("--share must be in (0, 0.5) and --seeds at least 1")

    rows = []
    for obj in pick_objects(load_dataset(args.dataset), args.objects):
        faces = np.asarray(obj.mesh.faces)
        for view in obj.views():
            truth = view.to_world(np.asarray(obj.mesh.vertices))
            runs = [chamfer_of(v, truth, faces) for v in
                    [view] + [thinned(view, args.share, seed) for seed in range(1, args.seeds + 1)]]
            rows.append((f"{obj.name} {view.name}", runs))
            print(f"  {obj.name} {view.name}: " + " ".join(f"{c:.2f}" for c in runs), flush=True)
    given = np.array([runs[0] for _, runs in rows])
    spread = np.array([np.ptp(runs) for _, runs in rows])
    print(f"{len(rows)} views, {100 * args.share:g} % of the points removed, {args.seeds} seeds: Chamfer as "
          f"given median {np.median(given):.2f} mm (p90 {np.percentile(given, 90):.2f}); spread per view "
          f"median {np.median(spread):.2f} mm, p90 {np.percentile(spread, 90):.2f}, max {spread.max():.2f}")
    for k in np.argsort(-spread)[:5]:
        name, runs = rows[k]
        low, high = min(runs), max(runs)
        print(f"  spread {spread[k]:.2f} mm: {name} ({low:.2f}-{high:.2f}, as given {runs[0]:.2f})")


if __name__ == "__main__":
    run_check(main)
