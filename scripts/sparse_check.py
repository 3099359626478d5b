"""Is a sparse cloud still one object? Every view of the dataset is thinned to N random points (``--seeds``
draws per size) and checked as a grasp request is at request time (table z = 0, the camera given): prints,
per size, how many thinned views are refused as ``several_objects`` and which. Then the other side: the
bleach cleanser's view 0 with the apple's view 0 set down 6 cm beside it, thinned alike, must still be
refused as two objects.

    .venv/bin/python scripts/sparse_check.py [--points 100,200,300] [--seeds 20] [--objects NAME ...]
"""

from __future__ import annotations

import numpy as np

from bench.arguments import add_objects, check_parser, pick_objects, run_check
from bench.cases import with_neighbour
from bench.dataset import by_name, load_dataset
from pipeline.cloud import CloudError, check_view

TABLE = np.array([0.0, 0.0, 1.0, 0.0])


def refused(points: np.ndarray, viewpoint: np.ndarray) -> bool:
    """Whether the request-time check refuses the cloud as several objects."""
    try:
        check_view(points, TABLE, viewpoint)
    except CloudError as exc:
        return exc.code == "several_objects"
    return False


def thinned(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    return points[np.random.default_rng(seed).choice(len(points), min(n, len(points)), replace=False)]


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--points", default="100,200,300", help="comma-separated cloud sizes")
    parser.add_argument("--seeds", type=int, default=20, help="random thinnings per view and size")
    add_objects(parser, "dataset objects")
    args = parser.parse_args()
    sizes = [int(v) for v in args.points.split(",") if v.strip()]
    if not sizes or min(sizes) < 50 or args.seeds < 1:
        parser.error("--points must be sizes of at least 50 (the API's minimum) and --seeds at least 1")

    objects = load_dataset(args.dataset)
    views = [(f"{o.name} {v.name}", v) for o in pick_objects(objects, args.objects) for v in o.views()]
    for n in sizes:
        misses = [(name, sum(refused(thinned(v.points, n, s), v.viewpoint) for s in range(args.seeds)))
                  for name, v in views]
        misses = [(name, k) for name, k in misses if k]
        total = sum(k for _, k in misses)
        print(f"{n} points: {total} of {len(views) * args.seeds} thinned views refused as several objects"
              + "".join(f"\n  {name}: {k} of {args.seeds}" for name, k in misses), flush=True)

    named = by_name(objects)
    view = named["ycb_021_bleach_cleanser"].views()[0]
    pair = with_neighbour(view.points, named["ycb_013_apple"].views()[0].points, 0.06)
    for n in sorted({*sizes, 1000}):
        caught = sum(refused(thinned(pair, n, s), view.viewpoint) for s in range(args.seeds))
        print(f"bleach cleanser + apple 6 cm apart, {n} points: refused {caught} of {args.seeds}")


if __name__ == "__main__":
    run_check(main)
