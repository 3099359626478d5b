"""``tigrasp sim``: the paper's simulation experiment (IV-A) in PyBullet, per class and overall.

For each test object (class transfer from its record's reference) and trial: a random placement, one depth
view, then for every task the planned grasps are tried best first and the first with a free approach is
executed (lift, rotate, shake). Reported per class: right part %, held through lift + rotate + shake %, both
(the paper's overall success: "the combined performance across all three tests, along with verification to
ensure the grasp fell within the correct region", IV-A), no-grasp %, beside the paper's Table II figures; and
right part and both over the feasible requests, those where the hand can grasp the true part at all.
Writes JSON (with one row per trial and task) and a Markdown table next to it.
"""

from __future__ import annotations

import argparse

from bench.arguments import add_objects, dataset_folder, gripper_names, output_file, pick_objects, view_count
from bench.dataset import DEFAULT_DATASET
from bench.report import pct, write_report

# the paper's Table II (simulation, PG-70): right part and lift + rotate + shake success, per class
PAPER = {"bottle": {"right_part": 96.1, "success": 88.8}, "mug": {"right_part": 92.8, "success": 85.9},
         "fruit": {"right_part": 90.0, "success": 86.8}}
CLASSES = ("bottle", "mug", "cup", "fruit", "pitcher")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=DEFAULT_DATASET, help="dataset folder")
    parser.add_argument("--out", required=True, type=output_file,
                        help="JSON to write (and a Markdown table beside)")
    parser.add_argument("--trials", type=int, default=3, help="random placements per test object")
    add_objects(parser, "test objects")
    parser.add_argument("--gripper", default="pg70", choices=gripper_names(), help="pg70 is the paper's")
    parser.add_argument("--seed", type=int, default=0, help="placements and views depend only on this")
    parser.add_argument("--max-views", type=view_count, default=2,
                        help="views per request: after an answer with a suggested viewpoint (no grasp "
                             "because the part is out of sight, or grasps on a pose the view left open), "
                             "look again from there instead of grasping (1: the first view only)")


def summarise(rows: list[dict]) -> dict:
    """Percentages over trial-task rows; a request without an executed grasp fails every measure."""
    import numpy as np

    if not rows:
        return {"n": 0}
    executed = np.array([r["executed_rank"] is not None for r in rows])

    def pct(key: str, among: np.ndarray | None = None) -> float | None:
        values = np.array([bool(r[key]) for r in rows])
        if among is not None:
            values = values[among]
        return float(100 * values.mean()) if len(values) else None

    both = np.array([r["success"] and r["right_part"] for r in rows])
    can = np.array([r["feasible"] for r in rows])
    again = np.array([r.get("views", 1) > 1 for r in rows])
    return {"n": len(rows), "right_part": pct("right_part"), "held": pct("success"),
            "success": float(100 * both.mean()),
            "success_first_view": float(100 * (both & ~again).mean()),
            "second_views": float(100 * again.mean()),
            "n_feasible": int(can.sum()), "right_part_feasible": pct("right_part", can),
            "success_feasible": float(100 * both[can].mean()) if can.any() else None,
            "no_grasp": float(100 * np.mean([r["n_grasps"] == 0 for r in rows])),
            "no_free_approach": float(100 * np.mean([r["reason_code"] == "no_free_approach" for r in rows])),
            "held_given_grasp": pct("success", executed),
            "right_part_given_grasp": pct("right_part", executed),
            "top1_right_part": pct("top1_right_part"),
            "top_reachable_used": pct("top_reachable_used", executed),
            "held_after_lift": pct("held_after_lift", executed),
            "held_after_rotate": pct("held_after_rotate", executed),
            "approach_collisions": int(sum(r["n_approach_collisions"] for r in rows)),
            "unreachable": int(sum(r["n_unreachable"] for r in rows))}


def protocol_settings() -> dict:
    """The simulation's physical settings, recorded beside the figures they produced."""
    from sim import gripper, protocol, scene

    return {"pre_grasp_m": protocol.PRE_GRASP, "lift_m": protocol.LIFT, "yaw_deg": list(protocol.YAWS),
            "tilt_deg": list(protocol.TILTS), "shake_amplitude_m": protocol.SHAKE_AMPLITUDE,
            "shake_period_s": protocol.SHAKE_PERIOD, "shakes_per_axis": protocol.SHAKES,
            "grip_force_n_per_kg": gripper.GRIP_PER_KG,
            "grip_force_range_n": [gripper.GRIP_MIN, gripper.GRIP_MAX], "friction": scene.FRICTION,
            "object_density_kg_m3": scene.DENSITY, "time_step_s": scene.TIME_STEP,
            "collision_shape": "VHACD convex decomposition (pybullet.vhacd, resolution 1e6)"}


def run(args: argparse.Namespace) -> int:
    import time

    from bench.cases import prepare
    from bench.dataset import by_name, load_dataset
    from sim.trial import run_trial

    objects = by_name(load_dataset(args.dataset))
    tests = pick_objects([o for o in objects.values() if o.role == "test" and o.reference in objects],
                         args.objects, "test objects")
    start = time.perf_counter()
    references: dict = {}
    rows: list[dict] = []
    for obj in tests:
        if obj.reference not in references:
            references[obj.reference] = prepare(objects[obj.reference])
        reference = references[obj.reference]
        tasks = [t for t in obj.tasks if t in reference.task_values]
        for trial in range(args.trials):
            trial_rows = run_trial(obj, reference, tasks, trial, args.seed, args.gripper,
                                   max_views=args.max_views)
            rows += trial_rows
            print(f"{obj.name} trial {trial}: " + ", ".join(
                f"{r['task']} {_verdict(r)}" for r in trial_rows), flush=True)
    classes = report_classes(rows)
    report = {"dataset": str(args.dataset), "gripper": args.gripper, "trials": args.trials, "seed": args.seed,
              "max_views": args.max_views,
              "objects": [o.name for o in tests], "seconds": time.perf_counter() - start,
              "protocol": protocol_settings(),
              "overall": summarise(rows),
              "per_class": {c: {**summarise([r for r in rows if r["class"] == c]), "paper": PAPER.get(c)}
                            for c in classes},
              "paper": {"table": "II (simulation, PG-70)", **PAPER}, "rows": rows}
    markdown = to_markdown(report)
    write_report(args.out, report, markdown)
    print(markdown)
    return 0


def _verdict(row: dict) -> str:
    looked = f" (view {row['views']})" if row.get("views", 1) > 1 else ""
    if row["executed_rank"] is None:
        return (row["reason_code"] or "no grasp") + looked
    return ("held" if row["success"] else f"dropped ({row['stage']})") + \
        (", right part" if row["right_part"] else ", wrong part") + looked


def report_classes(rows: list[dict]) -> list[str]:
    """The classes of the rows in table order: the dataset README's first, then any other, by name."""
    seen = {r["class"] for r in rows}
    return [c for c in CLASSES if c in seen] + sorted(seen - set(CLASSES))


def to_markdown(report: dict) -> str:
    """The per-class table, the paper's figures beside ours."""
    from sim.trial import FEASIBLE_CANDIDATES

    lines = [f"# Simulation (PyBullet, {report['gripper']}, {report['trials']} trial(s) per object, "
             f"seed {report['seed']}, up to {report.get('max_views', 1)} view(s) per request)", "",
             "| class | requests | right part % | paper | held (lift+rotate+shake) % | "
             "held in right part % | paper | held in right part, first view % | second views % | "
             "no grasp % | no free approach % | held given a grasp % | "
             "top reachable used % | approach collisions | feasible | right part % (feasible) | "
             "held in right part % (feasible) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in [*report["per_class"].items(), ("overall", report["overall"])]:
        paper = s.get("paper") or {}
        lines.append(f"| {name} | {s['n']} | {pct(s['right_part'])} | {pct(paper.get('right_part'))} | "
                     f"{pct(s['held'])} | {pct(s['success'])} | {pct(paper.get('success'))} | "
                     f"{pct(s['success_first_view'])} | {pct(s['second_views'])} | "
                     f"{pct(s['no_grasp'])} | {pct(s['no_free_approach'])} | "
                     f"{pct(s['held_given_grasp'])} | "
                     f"{pct(s['top_reachable_used'])} | {s['approach_collisions']} | {s['n_feasible']} | "
                     f"{pct(s['right_part_feasible'])} | {pct(s['success_feasible'])} |")
    lines += ["", f"{report['seconds']:.0f} s. Right part: both planned contacts within 1 cm of the task's "
              "true part. Held in right part is the paper's overall success. A request with no executed "
              "grasp fails every measure. First view: held in the right part without looking again. "
              f"Feasible: one of the {FEASIBLE_CANDIDATES} best grasps on the true part of the true mesh in "
              "that placement has an approach free of the table and of the simulated body, or the executed "
              "grasp held the part.", ""]
    return "\n".join(lines)
