"""``tigrasp eval grasps``: are the grasps in the right part? Class transfer on every test view and task.

Part success (dataset README): both finger contacts within 1 cm of a vertex of the task's true part.
Top-1: the best grasp; top-5: the share of the (up to) five best grasps that succeed; a request with no grasp
counts as a failure in both, and in the no-grasp rate. The K_u sweep (paper Fig. 5) repeats the region and
grasp stages for K_u in [0, 1] on the same reconstruction and transfer (they do not depend on K_u).

Feasibility: whether the gripper can grasp the true part at all, whatever the method. The planner runs on the
true mesh as it rests on the table, with the true part as its region and the whole mesh as the obstacle: a
part wider than the stroke everywhere (a pitcher's body for a 70 mm hand) has no grasp to find. Figures are
given over all requests and over the feasible ones, so that the method and the hand are not confused.
"""

from __future__ import annotations

import argparse

from bench.arguments import (
    add_pair_views,
    add_withhold_viewpoint,
    dataset_folder,
    gripper_names,
    output_file,
    view_count,
    withheld_cases,
    withheld_with_more_views,
)
from bench.dataset import DEFAULT_DATASET
from bench.report import pct, write_report
from bench.transfer import METHODS

DEFAULT_SWEEP = "0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=DEFAULT_DATASET, help="dataset folder")
    parser.add_argument("--out", required=True, type=output_file, help="JSON to write (and a Markdown table)")
    parser.add_argument("--gripper", default="pg70", choices=gripper_names(), help="pg70 is the paper's")
    parser.add_argument("--transfer", default="default", choices=METHODS, help="transfer method")
    parser.add_argument("--k-u", type=float, default=0.8, help="K_u of the headline figures")
    parser.add_argument("--epsilon", type=float, default=0.5)
    parser.add_argument("--k-u-sweep", default=DEFAULT_SWEEP, help="comma-separated K_u values for Fig. 5")
    parser.add_argument("--limit", type=int, help="only the first N test views (a quick look)")
    parser.add_argument("--max-views", type=view_count, default=1,
                        help="views per request at the headline K_u: after an answer with a suggested "
                             "viewpoint (no grasp, or grasps on a pose the view left open), render the "
                             "object from there and plan again (default 1: the dataset's views alone)")
    add_pair_views(parser)
    add_withhold_viewpoint(parser)


def transferred(view, reference, tasks: list[str], params) -> tuple:
    """The task-independent stages of a request for a View and a bench.cases.PreparedReference: (cleaned
    cloud, reconstruction, g (M, T) the tasks' functions transferred in one alignment, the TransferResult
    (its ``posed``: the reference's stored vertices as posed (S, 3) or None), what several views saw empty
    or None: pipeline.run.observe)."""
    import numpy as np

    from pipeline.cloud import Cloud
    from pipeline.run import observe
    from pipeline.transfer import transfer

    cleaned, recon, seen_free = observe(Cloud(view.points), params)
    values = np.stack([reference.task_values[t] for t in tasks], axis=1)
    moved = transfer(reference.reference.prepared(), values, recon, cleaned.points, params.plane,
                     params.transfer, viewpoint=params.camera, free=seen_free)
    return cleaned, recon, moved.values.reshape(len(recon.vertices), -1), moved, seen_free


def grasp_outcome(view, cleaned, recon, g, params, true_vertices, truth, moved, task_values,
                  posed=None) -> dict:
    """Region, grasps and part success for one task: g (M,) on the reconstruction; true_vertices (V, 3) and
    truth (V,) bool, the true part, in the object frame; moved: the TransferResult, task_values (S,) the task
    on the reference's stored vertices; posed: the posed reference's part for the task
    (pipeline.nograsp.posed_part) or None. Returns the row fields n_grasps, top1, top5, reason_code (None
    when a grasp is found), planner_seconds and, as a request's answer gives them (pipeline.run.next_steps),
    part_hidden, pose_ambiguous, suggested_viewpoint and part_unseen_fraction."""
    from bench.dataset import part_success
    from pipeline.nograsp import Surface
    from pipeline.run import next_steps, region_grasps, task_region

    u, seen, region = task_region(recon, cleaned.points, g, params)
    grasps = region_grasps(recon, cleaned.points, g, u, region, params)
    contacts = view.to_object(grasps.contacts.reshape(-1, 3)).reshape(-1, 2, 3)
    ok = part_success(contacts, true_vertices, truth)
    steps = next_steps(grasps, params, Surface(recon.vertices, g, seen), u, region, moved, task_values,
                       cleaned.points, lambda: posed)
    return {"n_grasps": len(grasps), "top1": bool(ok[0]) if len(ok) else False,
            "top5": float(ok[:5].mean()) if len(ok) else 0.0, "reason_code": grasps.reason_code,
            "planner_seconds": grasps.diagnostics.get("seconds"), "part_hidden": steps["part_hidden"],
            "pose_ambiguous": steps["pose_ambiguous"], "suggested_viewpoint": steps["suggested_viewpoint"],
            "part_unseen_fraction": steps.get("part_unseen_fraction")}


def wants_view(row: dict) -> bool:
    """Whether an answer asks to look again: a suggested viewpoint, given with no grasp when the part was out
    of sight and with grasps when their part hangs on a pose the view left open (pose_ambiguous)."""
    return bool(row.get("suggested_viewpoint"))


def refused(code: str) -> dict:
    """The row fields of a request the pipeline refused (an error answer: no grasp, its code as reason)."""
    return {"n_grasps": 0, "top1": False, "top5": 0.0, "reason_code": code, "planner_seconds": None,
            "part_hidden": False, "pose_ambiguous": False, "suggested_viewpoint": None,
            "part_unseen_fraction": None}


def plan_view(view, reference, tasks: list[str], params, true_vertices, region) -> dict[str, dict]:
    """grasp_outcome per task of one view (one transfer for all): reference a bench.cases.PreparedReference,
    true_vertices (V, 3) object frame, region(task) -> (V,) bool the true part."""
    from pipeline.cloud import Cloud
    from pipeline.errors import PipelineError
    from pipeline.nograsp import posed_part
    from pipeline.run import resolve_viewpoint

    try:
        params, _ = resolve_viewpoint(Cloud(view.points), params)  # a withheld camera: estimated
        cleaned, recon, g_all, moved, seen_free = transferred(view, reference, tasks, params)
    except PipelineError as exc:
        return {task: refused(exc.code) for task in tasks}
    return {task: grasp_outcome(view, cleaned, recon, g_all[:, t], params, true_vertices, region(task), moved,
                                reference.task_values[task],
                                posed_part(moved.posed, reference.task_values[task], cleaned.points,
                                           params.camera, params.up, seen_free))
            for t, task in enumerate(tasks)}


def look_again(stage, row: dict, first_view: tuple, reference, params_for, true_vertices, region, rng,
               max_views: int) -> dict:
    """A row answered with a suggested viewpoint (no grasp, or grasps on an ambiguous pose: wants_view),
    planned again once a view is rendered from there (bench.staged.Stage, the camera aimed at the object),
    up to max_views views: the last plan's outcome, with ``views`` and the first view's ``first_top1``. Each
    plan is on every view so far, as one request of several views (params ``views``). first_view: (points
    (N, 3), camera position (3,)) of the row's own view, world frame; params_for(View) -> PlanParams."""

    from bench.dataset import View
    from pipeline.views import stack_views

    first, row = row, {**row, "views": row.get("views", 1)}
    seen = [first_view]
    while row["views"] < max_views and wants_view(row):
        T_world_camera, points = stage.view_from(row["suggested_viewpoint"], rng)
        seen.append((points, T_world_camera[:3, 3]))
        merged, cameras = stack_views(seen)
        view = View(stage.instance.name, "view", 0, merged, stage.T_world_object, T_world_camera, cameras)
        outcome = plan_view(view, reference, [row["task"]], params_for(view), true_vertices, region)
        row = {**row, **outcome[row["task"]], "views": row["views"] + 1}
    return {**row, "first_top1": first["top1"]}


def evaluate_case(case, gripper: str, method: str, epsilon: float, sweep: list[float]) -> list[dict]:
    """One row per task and K_u for a test view: top-1 / top-5 part success and the number of grasps. A view
    the pipeline refuses (too few points, say) is a request answered with an error: no grasp, its code as
    the reason."""
    import dataclasses

    import numpy as np

    from bench.cases import view_params
    from bench.dataset import part_graspable
    from pipeline.cloud import Cloud
    from pipeline.errors import PipelineError
    from pipeline.nograsp import posed_part
    from pipeline.run import resolve_viewpoint

    params = view_params(case.view, gripper=gripper, transfer=method, epsilon=epsilon)
    try:
        params, _ = resolve_viewpoint(Cloud(case.view.points), params)  # a withheld camera: estimated
        cleaned, recon, g_all, moved, _ = transferred(case.view, case.reference, case.tasks, params)
        refusal = None
    except PipelineError as exc:
        refusal = refused(exc.code)
    vertices = np.asarray(case.obj.mesh.vertices)
    rows = []
    for t, task in enumerate(case.tasks):
        truth = case.obj.region(task)
        can = part_graspable(case.obj, case.view.T_world_object, task, gripper, case.view.support_plane)
        values = case.reference.task_values[task]
        part = None if refusal else posed_part(moved.posed, values, cleaned.points, params.camera, params.up)
        for k_u in sweep:
            p = dataclasses.replace(params, k_u=k_u)
            outcome = refusal or grasp_outcome(case.view, cleaned, recon, g_all[:, t], p, vertices, truth,
                                               moved, values, part)
            rows.append({"object": case.obj.name, "class": case.obj.category, "view": case.view.name,
                         "task": task, "k_u": k_u, "feasible": can, **outcome})
    return rows


def summarise(rows: list[dict]) -> dict:
    """Percentages over rows: top-1, top-5, no-grasp, top-1 among requests with a grasp; mean grasps found;
    the share of feasible requests (see feasible) and top-1 and no-grasp over them; top-1 of the first views
    alone and the share of requests that looked again (--max-views)."""
    import numpy as np

    if not rows:
        return {"n": 0}
    top1 = np.array([r["top1"] for r in rows], float)
    found = np.array([r["n_grasps"] > 0 for r in rows])
    can = np.array([r["feasible"] for r in rows])
    return {"n": len(rows), "top1": 100 * top1.mean(), "top5": 100 * np.mean([r["top5"] for r in rows]),
            "no_grasp": 100 * (1 - found.mean()),
            "top1_given_grasp": 100 * top1[found].mean() if found.any() else None,
            "mean_grasps": float(np.mean([r["n_grasps"] for r in rows])),
            "n_feasible": int(can.sum()),
            "top1_feasible": 100 * top1[can].mean() if can.any() else None,
            "no_grasp_feasible": 100 * (1 - found[can].mean()) if can.any() else None,
            "top1_first_view": 100 * np.mean([r.get("first_top1", r["top1"]) for r in rows]),
            "second_views": 100 * np.mean([r.get("views", 1) > 1 for r in rows])}


def looked_again(case, rows: list[dict], args: argparse.Namespace, n: int) -> list[dict]:
    """The case's rows, those at the headline K_u answered with a suggested viewpoint (wants_view) planned
    again on the dataset object rendered from there (bench.staged; camera noise from a stream per case)."""
    import dataclasses
    import tempfile

    import numpy as np

    from bench.cases import view_params
    from bench.staged import Stage

    def params_for(view):
        return dataclasses.replace(view_params(view, gripper=args.gripper, transfer=args.transfer,
                                               epsilon=args.epsilon), k_u=args.k_u)

    todo = [r["k_u"] == round(args.k_u, 3) and wants_view(r) for r in rows]
    if not any(todo):
        return rows
    rng = np.random.default_rng([0, n])
    vertices = np.asarray(case.obj.mesh.vertices)
    with tempfile.TemporaryDirectory() as folder, Stage(case.obj, case.view.T_world_object, folder) as stage:
        first_view = (case.view.points, case.view.viewpoint)
        return [look_again(stage, r, first_view, case.reference, params_for, vertices, case.obj.region, rng,
                           args.max_views) if again else r for r, again in zip(rows, todo, strict=True)]


def paired(cases: list) -> list:
    """Each case with its view merged with the next view of the same object (the first after the last):
    bench.dataset.paired_views, one request of two views."""
    import dataclasses

    from bench.dataset import paired_views

    out = []
    for name in dict.fromkeys(case.obj.name for case in cases):
        same = [case for case in cases if case.obj.name == name]
        out += [dataclasses.replace(case, view=view)
                for case, view in zip(same, paired_views([c.view for c in same]), strict=True)]
    return out


def run(args: argparse.Namespace) -> int:
    import time

    from bench.cases import PAPER_PART_SUCCESS, test_cases
    from bench.dataset import load_dataset

    if args.pair_views and args.max_views > 1:
        print("--pair-views plans two views already: give it without --max-views")
        return 2
    conflict = withheld_with_more_views(args)
    if conflict:
        print(conflict)
        return 2
    sweep = sorted({round(float(k), 3) for k in args.k_u_sweep.split(",")} | {round(args.k_u, 3)})
    start = time.perf_counter()
    cases = test_cases(load_dataset(args.dataset), args.limit)
    if args.pair_views:
        cases = paired(cases)
    cases = withheld_cases(cases, args.withhold_viewpoint)
    rows: list[dict] = []
    for n, case in enumerate(cases, 1):
        case_rows = evaluate_case(case, args.gripper, args.transfer, args.epsilon, sweep)
        if args.max_views > 1:
            case_rows = looked_again(case, case_rows, args, n)
        rows += case_rows
        head = [r for r in case_rows if r["k_u"] == round(args.k_u, 3)]
        print(f"[{n}/{len(cases)}] {case.obj.name} {case.view.name}: "
              + ", ".join(f"{r['task']} {'ok' if r['top1'] else ('none' if not r['n_grasps'] else 'miss')}"
                          + (f" (view {r['views']})" if r.get("views", 1) > 1 else "") for r in head),
              flush=True)
    headline = [r for r in rows if r["k_u"] == round(args.k_u, 3)]
    classes = sorted({r["class"] for r in headline})
    report = {
        "dataset": str(args.dataset), "gripper": args.gripper, "transfer": args.transfer, "k_u": args.k_u,
        "epsilon": args.epsilon, "max_views": args.max_views, "pair_views": args.pair_views,
        "withhold_viewpoint": args.withhold_viewpoint,
        "seconds": time.perf_counter() - start,
        "overall": summarise(headline),
        "per_class": {c: {**summarise([r for r in headline if r["class"] == c]),
                          "paper_top1": PAPER_PART_SUCCESS.get(c)} for c in classes},
        "per_object_task": {f"{o}/{t}": summarise([r for r in headline if (r["object"], r["task"]) == (o, t)])
                            for o, t in sorted({(r["object"], r["task"]) for r in headline})},
        "k_u_sweep": [{"k_u": k, **summarise([r for r in rows if r["k_u"] == k])} for k in sweep],
        "paper": {"part_success": PAPER_PART_SUCCESS, "note": "Table II, simulation, PG-70; Fig. 5 for K_u"},
        "targets": {"top1": 95.0, "no_grasp": 2.0},
        "rows": rows,
    }
    markdown = to_markdown(report)
    write_report(args.out, report, markdown)
    print(markdown)
    return 0


def to_markdown(report: dict) -> str:
    views = "two views merged" if report.get("pair_views") else f"up to {report.get('max_views', 1)} view(s)"
    if report.get("withhold_viewpoint"):
        views += " without their cameras (estimated)"
    lines = [f"# Grasp part success (class transfer, {report['gripper']}, transfer {report['transfer']}, "
             f"K_u = {report['k_u']}, epsilon = {report['epsilon']}, {views} per request)", "",
             "| class | requests | top-1 % | top-5 % | no grasp % | top-1 given a grasp % | feasible | "
             "top-1 % (feasible) | no grasp % (feasible) | top-1 % (first view) | second views % | "
             "paper top-1 % |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in [*report["per_class"].items(), ("overall", report["overall"])]:
        lines.append(f"| {name} | {s['n']} | {pct(s['top1'])} | {pct(s['top5'])} | {pct(s['no_grasp'])} | "
                     f"{pct(s['top1_given_grasp'])} | {s['n_feasible']} | {pct(s['top1_feasible'])} | "
                     f"{pct(s['no_grasp_feasible'])} | {pct(s['top1_first_view'])} | "
                     f"{pct(s['second_views'])} | {pct(s.get('paper_top1'))} |")
    lines += ["", "Feasible: the gripper has a collision-free antipodal grasp on the true part of the true "
              "mesh as it rests on the table; the other requests have no grasp for this hand to find."]
    lines += ["", "## K_u sweep (paper Fig. 5)", "", "| K_u | top-1 % | no grasp % | mean grasps found |",
              "|---|---|---|---|"]
    lines += [f"| {s['k_u']} | {pct(s['top1'])} | {pct(s['no_grasp'])} | {s['mean_grasps']:.1f} |"
              for s in report["k_u_sweep"]]
    return "\n".join(lines) + "\n"
