"""``tigrasp eval novel``: are the grasps in the right part on objects the method has never seen?

Procedural bottles, mugs (handle joined, or a separate shell), tapered cups and round fruit (bench.procedural)
are put on the table at a random yaw, rendered from random viewpoints by the simulated depth camera (as the
dataset's views were made), and planned like a robot's requests: the table [0, 0, 1, 0] and the camera
position given, class transfer from the dataset's reference of the class. One reconstruction and one transfer
serve all the tasks of a view (as in ``eval grasps``); the region and grasps are per task.

Scored as ``eval grasps`` scores: top-1 (the best grasp has both contacts within 1 cm of the true part), top-5
(the share of the five best that do), no grasp (with the planner's reason code), and feasibility (the planner
run on the true mesh at its placement, with the true part as the region: a part no grasp of this hand can
reach counts as infeasible), over all requests and over the feasible ones.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from bench.arguments import (
    add_withhold_viewpoint,
    dataset_folder,
    gripper_names,
    output_file,
    view_count,
    withheld_with_more_views,
)
from bench.dataset import DEFAULT_DATASET
from bench.errors import DatasetError
from bench.grasps import summarise
from bench.procedural import CLASSES
from bench.report import pct, write_report

# the dataset's reference of each class (round fruit: the apple, not the banana)
REFERENCES = {"bottle": "ycb_006_mustard_bottle", "mug": "ycb_025_mug", "cup": "ycb_065-e_cups",
              "fruit": "ycb_013_apple"}
DEFAULT_COUNTS = "12,10,7,7"


def class_counts(value: str) -> dict[str, int]:
    """argparse type of --objects-per-class: four non-negative integers (bottle, mug, cup, fruit), not all
    0; returns class -> count."""
    try:
        counts = [int(v) for v in value.split(",")]
    except ValueError:
        counts = []
    if len(counts) != len(CLASSES) or min(counts) < 0 or sum(counts) == 0:
        raise argparse.ArgumentTypeError(f"give {len(CLASSES)} comma-separated counts "
                                         f"({', '.join(CLASSES)}), non-negative and not all 0, such as "
                                         f"{DEFAULT_COUNTS}; got {value!r}")
    return dict(zip(CLASSES, counts, strict=True))


def elevation_range(value: str) -> tuple[float, float]:
    """argparse type of --elevation: "LO,HI" degrees above the table, 0 <= LO <= HI <= 89."""
    try:
        lo, hi = (float(v) for v in value.split(","))
    except ValueError:
        lo, hi = 1.0, 0.0
    if not 0.0 <= lo <= hi <= 89.0:
        raise argparse.ArgumentTypeError(f"--elevation must be LO,HI in degrees above the table with "
                                         f"0 <= LO <= HI <= 89, such as 20,60; got {value!r}")
    return lo, hi


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=DEFAULT_DATASET,
                        help="dataset folder (its class references are used)")
    parser.add_argument("--out", required=True, type=output_file, help="JSON to write (and a Markdown table)")
    parser.add_argument("--gripper", default="pg70", choices=gripper_names(), help="pg70 is the paper's")
    parser.add_argument("--objects-per-class", type=class_counts, default=class_counts(DEFAULT_COUNTS),
                        help=f"instances of {', '.join(CLASSES)} (default {DEFAULT_COUNTS})")
    parser.add_argument("--views", type=view_count, default=3, help="rendered views per object")
    parser.add_argument("--seed", type=int, default=7, help="the objects, their yaw and the views")
    parser.add_argument("--elevation", type=elevation_range, default=(20.0, 60.0),
                        help="camera elevation range, degrees above the table (default 20,60: the dataset's)")
    parser.add_argument("--max-views", type=view_count, default=1,
                        help="views per request: after an answer with a suggested viewpoint (no grasp, or "
                             "grasps on a pose the view left open), look again from there (default 1: each "
                             "rendered view on its own)")
    add_withhold_viewpoint(parser)


def evaluate_view(instance, reference, T_world_object, T_world_camera, points, feasible: dict[str, bool],
                  gripper: str, withhold_viewpoint: bool = False) -> list[dict]:
    """One row per task of one rendered view: top-1 / top-5 part success, grasps found, the no-grasp reason
    and the answer's suggested_viewpoint.

    reference: a bench.cases.PreparedReference of the class; points: (N, 3) world frame; feasible: task ->
    whether the hand can grasp the true part at all; withhold_viewpoint: the request leaves the camera out."""
    import numpy as np

    from bench.dataset import View
    from bench.grasps import plan_view

    view = View(instance.name, "view", 0, points, T_world_object, T_world_camera,
                camera_withheld=withhold_viewpoint)
    tasks = [t for t in instance.regions if t in reference.task_values]
    outcomes = plan_view(view, reference, tasks, params_for(gripper)(view),
                         np.asarray(instance.mesh.vertices), instance.region)
    base = {"object": instance.name, "class": instance.category, "n_points": int(len(points))}
    if instance.category == "mug":
        base["handle"] = "separate" if instance.params["separate_handle"] else "joined"
    return [{**base, "task": task, "feasible": feasible[task], **outcomes[task]} for task in tasks]


def params_for(gripper: str):
    """View -> the request parameters of a view (bench.cases.view_params) for this gripper."""
    from bench.cases import view_params

    return lambda view: view_params(view, gripper=gripper)


def summary(rows: list[dict]) -> dict:
    """bench.grasps.summarise's figures, and the count of each no-grasp reason code."""
    reasons = Counter(r["reason_code"] for r in rows if r["n_grasps"] == 0)
    return {**summarise(rows), "no_grasp_reasons": dict(sorted(reasons.items()))}


def scene_rng(seed: int, instance):
    """The random stream an instance is placed and seen with (bench.staged.place, then its views): its own,
    so that instance i is seen the same whatever the counts of the others."""
    import numpy as np

    index = int(instance.name[len(instance.category):])
    return np.random.default_rng([seed, 99, CLASSES.index(instance.category), index])


def evaluate(references: dict, counts: dict[str, int], n_views: int, seed: int, gripper: str,
             progress=None, elevation: tuple[float, float] = (20.0, 60.0),
             max_views: int = 1, withhold_viewpoint: bool = False) -> tuple[list[dict], list[dict]]:
    """Build, place, render (cameras ``elevation`` degrees above the table) and plan every instance; with
    max_views > 1 a request answered with a suggested viewpoint (bench.grasps.wants_view) looks again from
    there (the first views are the same either way); withhold_viewpoint: the requests leave the cameras
    out (the pipeline estimates them). references: class -> PreparedReference. Returns
    (rows, objects): a row per view and task, and each object's drawn parameters and placement."""
    import math
    import tempfile

    import numpy as np

    from bench.dataset import part_graspable
    from bench.grasps import look_again
    from bench.procedural import build
    from bench.staged import Stage, place

    rows, objects = [], []
    instances = build(counts, seed)
    with tempfile.TemporaryDirectory() as folder:
        for n, instance in enumerate(instances, 1):
            rng = scene_rng(seed, instance)
            T_world_object = place(rng)
            feasible = {t: part_graspable(instance, T_world_object, t, gripper) for t in instance.regions}
            objects.append({"object": instance.name, "class": instance.category, "params": instance.params,
                            "yaw_deg": math.degrees(math.atan2(T_world_object[1, 0], T_world_object[0, 0])),
                            "n_vertices": len(instance.mesh.vertices), "feasible": feasible})
            reference, true_vertices = references[instance.category], np.asarray(instance.mesh.vertices)
            with Stage(instance, T_world_object, Path(folder)) as stage:
                views = [stage.random_view(rng, elevation) for _ in range(n_views)]
                for v, (T_world_camera, points) in enumerate(views):
                    first = evaluate_view(instance, reference, T_world_object, T_world_camera, points,
                                          feasible, gripper, withhold_viewpoint)
                    seen = (points, T_world_camera[:3, 3])
                    view_rows = [look_again(stage, {**r, "view": v}, seen, reference, params_for(gripper),
                                            true_vertices, instance.region, rng, max_views) for r in first]
                    rows += view_rows
                    if progress:
                        progress(f"[{n}/{len(instances)}] {instance.name} view{v}: "
                                 + ", ".join(f"{r['task']} {_outcome(r)}" for r in view_rows))
    return rows, objects


def _outcome(row: dict) -> str:
    looked = f" (view {row['views']})" if row.get("views", 1) > 1 else ""
    return ("ok" if row["top1"] else ("miss" if row["n_grasps"] else f"none ({row['reason_code']})")) + looked


def load_references(dataset: Path, counts: dict[str, int]) -> dict:
    """class -> PreparedReference for the classes asked for; SystemExit naming a missing reference."""
    from bench.cases import prepare
    from bench.dataset import by_name, load_dataset

    named = by_name(load_dataset(dataset))
    missing = [REFERENCES[c] for c in CLASSES if counts[c] and REFERENCES[c] not in named]
    if missing:
        raise DatasetError(f"the dataset {dataset} lacks the class reference(s) {', '.join(missing)}")
    return {c: prepare(named[REFERENCES[c]]) for c in CLASSES if counts[c]}


def report(rows: list[dict], objects: list[dict], settings: dict) -> dict:
    """The JSON report: {"summary", "per_class", "per_class_task", "rows"}."""
    classes = [c for c in CLASSES if any(r["class"] == c for r in rows)]
    pairs = [(c, t) for c in classes for t in dict.fromkeys(r["task"] for r in rows if r["class"] == c)]
    return {"summary": {**settings, **summary(rows), "objects": objects},
            "per_class": {c: summary([r for r in rows if r["class"] == c]) for c in classes},
            "per_class_task": {f"{c}/{t}": summary([r for r in rows if (r["class"], r["task"]) == (c, t)])
                               for c, t in pairs},
            "rows": rows}


def run(args: argparse.Namespace) -> int:
    import time

    from threadpoolctl import threadpool_limits

    conflict = withheld_with_more_views(args)
    if conflict:
        print(conflict)
        return 2
    start = time.perf_counter()
    with threadpool_limits(limits=1):  # as a worker does: BLAS threads oversubscribe busy cores badly
        references = load_references(args.dataset, args.objects_per_class)
        rows, objects = evaluate(references, args.objects_per_class, args.views, args.seed, args.gripper,
                                 progress=lambda line: print(line, flush=True), elevation=args.elevation,
                                 max_views=args.max_views, withhold_viewpoint=args.withhold_viewpoint)
    settings = {"dataset": str(args.dataset), "gripper": args.gripper, "seed": args.seed, "views": args.views,
                "max_views": args.max_views, "withhold_viewpoint": args.withhold_viewpoint,
                "elevation_deg": list(args.elevation),
                "objects_per_class": args.objects_per_class,
                "references": {c: REFERENCES[c] for c in references}, "seconds": time.perf_counter() - start}
    result = report(rows, objects, settings)
    markdown = to_markdown(result)
    table = write_report(args.out, result, markdown)
    print(markdown)
    print(f"wrote {args.out} and {table}")
    return 0


def _line(name: str, s: dict) -> str:
    reasons = ", ".join(f"{k} {v}" for k, v in s["no_grasp_reasons"].items()) or "-"
    return (f"| {name} | {s['n']} | {pct(s['top1'])} | {pct(s['top5'])} | {pct(s['no_grasp'])} | "
            f"{pct(s['top1_given_grasp'])} | {s['n_feasible']} | {pct(s['top1_feasible'])} | "
            f"{pct(s['no_grasp_feasible'])} | {pct(s['top1_first_view'])} | {pct(s['second_views'])} | "
            f"{reasons} |")


def to_markdown(result: dict) -> str:
    s = result["summary"]
    head = ("| requests | top-1 % | top-5 % | no grasp % | top-1 given a grasp % | feasible | "
            "top-1 % (feasible) | no grasp % (feasible) | top-1 % (first view) | second views % | "
            "no-grasp reasons |")
    rule = "|---" * 12 + "|"
    counts = ", ".join(f"{n} {c}" for c, n in s["objects_per_class"].items())
    low, high = s["elevation_deg"]
    cameras = ", sent without their cameras" if s.get("withhold_viewpoint") else ""
    lines = [f"# Grasp part success on procedural objects ({s['gripper']}, seed {s['seed']}: {counts}; "
             f"{s['views']} views each from {low:g}-{high:g} degrees above the table, up to "
             f"{s.get('max_views', 1)} per request{cameras}; {s['seconds']:.0f} s)",
             "",
             "| class " + head, rule]
    lines += [_line(c, v) for c, v in result["per_class"].items()] + [_line("overall", s), ""]
    lines += ["## Per class and task", "", "| class/task " + head, rule]
    lines += [_line(k, v) for k, v in result["per_class_task"].items()]
    lines += ["", "Feasible: the gripper has a collision-free antipodal grasp on the true part of the true "
              "mesh as it rests on the table; the other requests have no grasp for this hand to find."]
    return "\n".join(lines) + "\n"
