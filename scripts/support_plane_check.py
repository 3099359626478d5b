"""How often pipeline.table finds the table left in a cloud sent without support_plane, and how often it
takes an object's own surface for one. Every view of the dataset (and, with --procedural, 2 views from 5-75
degrees above the table of each of eval novel's 72 procedural instances, seeds 7 and 23):

- the object alone (as the dataset's views are), in the dataset's frame and in a turned, raised one, with and
  without the camera: any plane found is a false table;
- with its table rendered back in (bench.tabletop: within --radius of the object where the camera sees it, a
  grid of --spacing, --noise of depth noise), in the turned frame: found within 0.5 degrees and 1 mm?

    .venv/bin/python scripts/support_plane_check.py [--radius 0.2] [--spacing 0.002] [--noise 0.0005] \
        [--procedural]
"""

from __future__ import annotations

import tempfile

import numpy as np
from scipy.spatial.transform import Rotation

from bench.arguments import check_parser, run_check
from bench.dataset import View, load_dataset
from bench.tabletop import with_table
from pipeline.table import find_table

TURN = Rotation.from_euler("xyz", [25, -40, 137], degrees=True).as_matrix()
SHIFT = np.array([0.3, -0.2, 0.75])


def views(dataset, procedural: bool):
    """(name, View) of every dataset view, then of the procedural instances' views."""
    for obj in load_dataset(dataset):
        for view in obj.views():
            yield f"{obj.name} {view.name}", view
    if not procedural:
        return
    from bench.procedural import build
    from bench.staged import place_and_render

    with tempfile.TemporaryDirectory() as folder:
        for seed in (7, 23):
            for instance in build({"bottle": 12, "mug": 10, "cup": 7, "fruit": 7}, seed):
                rng = np.random.default_rng([seed, 99])
                T_world_object, shots = place_and_render(instance, rng, 2, folder, elevation=(5.0, 75.0))
                for k, (T_world_camera, points) in enumerate(shots):
                    yield f"{instance.name} seed {seed} view{k}", View(instance.name, f"view{k}", k, points,
                                                                       T_world_object, T_world_camera)


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--radius", type=float, default=0.2, help="metres of table around the object")
    parser.add_argument("--spacing", type=float, default=0.002, help="metres between the table's points")
    parser.add_argument("--noise", type=float, default=0.0005, help="depth noise sigma, metres")
    parser.add_argument("--procedural", action="store_true", help="also eval novel's procedural instances")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    up = TURN @ [0.0, 0.0, 1.0]
    false_tables, found, seen = 0, 0, 0
    for name, view in views(args.dataset, args.procedural):
        seen += 1
        camera = TURN @ view.viewpoint + SHIFT
        alone = view.points @ TURN.T + SHIFT
        wrong = [find_table(view.points), find_table(alone), find_table(alone, camera)]
        false_tables += sum(p is not None for p in wrong)
        scene = with_table(view, args.noise, rng, args.radius, args.spacing) @ TURN.T + SHIFT
        for plane in (find_table(scene), find_table(scene, camera)):
            right = plane is not None and np.degrees(np.arccos(min(1.0, plane[:3] @ up))) < 0.5 \
                and abs(plane[3] + up @ SHIFT) < 1e-3
            found += right
            if not right:
                print(f"  {name}: the table {'missed' if plane is None else 'found off'}", flush=True)
    print(f"{seen} views: the object alone taken for a table {false_tables} times of {3 * seen}; the table "
          f"(radius {args.radius:g} m, spacing {1000 * args.spacing:g} mm, noise {1000 * args.noise:g} mm) "
          f"found within 0.5 deg and 1 mm {found} times of {2 * seen}")


if __name__ == "__main__":
    run_check(main)
