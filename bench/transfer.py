"""``tigrasp eval transfer``: task-function transfer accuracy (function MAE) of every method, and the paper's
Table I partiality study.

For every test object's views (and its cuts, as the bleach cleanser's) the cloud is cleaned and reconstructed
once, as a robot's request would be (views: table z = 0 and the camera; cuts: object frame, up = object z, no
camera); then each class task is transferred with every method from the class reference (``class``) and from
the object itself (``self``), and scored by the dataset README: MAE on the observed points and over all true
vertices.
One alignment is shared by the methods of one view and mode (``transfer(cache=...)``); ``seconds`` of a case
is what its method added, so ``default`` (run first) carries the alignment's cost, as a request would.
A view the pipeline refuses (too few points, say) is listed under ``failed`` with its error code, not scored.
"""

from __future__ import annotations

import argparse
import time

from bench.arguments import (
    add_objects,
    add_pair_views,
    add_withhold_viewpoint,
    dataset_folder,
    output_file,
    pick_objects,
    withheld,
)
from bench.report import pct, refusal, write_report

METHODS = ("default", "fm", "icp", "cpd")
MODES = ("self", "class")
TABLE_TASKS = ("open", "pour")  # the paper's Table I averages these two (other objects: all their tasks)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=None,
                        help="dataset folder (default: data/dataset)")
    parser.add_argument("--out", type=output_file, required=True,
                        help="JSON file to write; the Markdown tables go next to it (same name, .md)")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of " +
                        ", ".join(METHODS))
    parser.add_argument("--modes", default=",".join(MODES), help="self, class or both")
    add_objects(parser, "test objects")
    add_pair_views(parser)
    add_withhold_viewpoint(parser)


def run(args: argparse.Namespace) -> int:
    from bench.dataset import DEFAULT_DATASET, load_dataset

    methods = [m for m in args.methods.split(",") if m]
    modes = [m for m in args.modes.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS)) + sorted(set(modes) - set(MODES))
    if unknown:
        print(f"unknown method or mode: {', '.join(unknown)}")
        return 2
    from threadpoolctl import threadpool_limits

    from bench.cases import test_objects

    objects = load_dataset(args.dataset or DEFAULT_DATASET)
    pick_objects(test_objects(objects), args.objects, "test objects")
    check_scored(objects, args.objects)
    with threadpool_limits(limits=1):  # as a worker does: BLAS threads oversubscribe busy cores badly
        report = evaluate(objects, methods, modes, args.objects,
                          progress=lambda line: print(line, flush=True), pair_views=args.pair_views,
                          withhold_viewpoint=args.withhold_viewpoint)
        report["withhold_viewpoint"] = args.withhold_viewpoint
    markdown = write_report(args.out, report, to_markdown(report))
    print(to_markdown(report))
    print(f"wrote {args.out} and {markdown}")
    return 0


def check_scored(objects: list, only: list[str] | None = None) -> None:
    """DatasetError when there is no test object to score, or when one or its reference lacks what scoring
    reads (bench.dataset.check_objects, ground truth included: class transfer reads the reference's)."""
    from bench.cases import check_test_objects, test_objects
    from bench.dataset import DatasetError

    tests = test_objects(objects, only)
    if not tests:
        raise DatasetError("the dataset has no object with role \"test\" and a reference to transfer from")
    check_test_objects(objects, tests, reference_groundtruth=True)


def evaluate(objects: list, methods: list[str], modes: list[str], only: list[str] | None = None,
             progress=None, pair_views: bool = False, withhold_viewpoint: bool = False) -> dict:
    """Run the study on DatasetObjects; returns {"summary", "table1", "cases", "views", "failed"}. pair_views:
    each view is planned together with the object's next one (bench.dataset.View.merged_with);
    withhold_viewpoint: the views' requests leave their cameras out (bench.dataset.View.camera_withheld)."""
    from bench.cases import test_objects
    from bench.dataset import by_name, paired_views
    from pipeline.errors import PipelineError
    from pipeline.mesh_formats import load_mesh
    from pipeline.transfer import prepare_reference

    named = by_name(objects)
    models: dict = {}

    def model(name: str):
        if name not in models:
            obj = named[name]
            models[name] = prepare_reference(*load_mesh(obj.mesh_path), up=obj.rest_up)
        return models[name]

    cases, views, failed = [], [], []
    for obj in test_objects(objects, only):
        views_of = paired_views(obj.views()) if pair_views else obj.views()
        for view in withheld(views_of, withhold_viewpoint) + obj.cuts():
            try:
                entry, view_cases = evaluate_view(obj, view, named[obj.reference], model, methods, modes,
                                                  progress)
            except PipelineError as exc:  # an unusable cloud: a request answered with an error
                failed.append(refusal(view, exc, label="index"))
                if progress:
                    progress(f"{obj.name} {view.name}: not scored ({exc.code}: {exc})")
                continue
            views.append(entry)
            cases += view_cases
    return {"summary": summarise(cases, views), "table1": table1(cases, views, named), "cases": cases,
            "views": views, "failed": failed}


def evaluate_view(obj, view, reference, model, methods: list[str], modes: list[str],
                  progress=None) -> tuple[dict, list[dict]]:
    """One view or cut of a test object: clean and reconstruct once, then transfer the tasks it shares with
    itself (self) or its reference (class) by every method. model(name) gives a prepared ReferenceModel.
    Returns (the view's entry: Chamfer mm and seconds, the cases: one per mode, method and task)."""
    import numpy as np

    from bench.cases import view_params
    from bench.dataset import chamfer_mm, function_mae
    from pipeline.cloud import Cloud
    from pipeline.run import observe, resolve_viewpoint
    from pipeline.transfer import transfer

    true_vertices = np.asarray(obj.mesh.vertices)
    is_cut = view.T_world_camera is None
    start = time.perf_counter()
    params, _ = resolve_viewpoint(Cloud(view.points), view_params(view))  # a withheld camera: estimated
    cloud, recon, seen_free = observe(Cloud(view.points), params)
    seconds_recon = time.perf_counter() - start
    observed_object = view.to_object(view.points)
    recon_object = view.to_object(recon.vertices)
    up = None if view.support_plane is not None else obj.rest_up  # cuts: object frame
    entry = {"object": obj.name, "view": view.index, "n_points": len(view.points),
             "chamfer_mm": chamfer_mm(recon_object, recon.faces, true_vertices, obj.mesh.faces),
             "reconstruct_seconds": seconds_recon}
    cache: dict = {}  # shared by every method and mode of this view
    cases = []
    for mode in modes:
        ref = obj if mode == "self" else reference
        tasks = [t for t in obj.tasks if t in ref.tasks]
        if not tasks:
            continue
        values = np.stack([ref.function(t) for t in tasks], axis=1)
        for method in methods:
            result = transfer(model(ref.name), values, recon, cloud.points, view.support_plane, method,
                              viewpoint=params.camera, up=up, scale=mode == "class", cache=cache,
                              free=seen_free)
            for i, task in enumerate(tasks):
                mae, mae_full = function_mae(observed_object, recon_object, result.values[:, i],
                                             true_vertices, obj.function(task))
                cases.append({"object": obj.name, "view": view.index, "task": task, "method": method,
                              "mode": mode, "mae": mae, "mae_full": mae_full,
                              "seconds": result.diagnostics["seconds"],
                              "cpu_seconds": result.diagnostics["cpu_seconds"], "cut": is_cut})
            if progress:
                done = cases[-len(tasks):]
                progress(f"{obj.name} {view.name} {mode} {method}: MAE "
                         + " ".join(f"{c['task']}={c['mae']:.3f}" for c in done)
                         + f" ({result.diagnostics['seconds']:.2f} s)")
    return entry, cases


def _median(xs: list[float]) -> float | None:
    import numpy as np

    return float(np.median(xs)) if xs else None


def summarise(cases: list[dict], views: list[dict]) -> dict:
    """Medians per (mode, method) on views, on cuts with >= 40 % of the points and on the smallest cut."""
    out: dict = {"n_cases": len(cases), "n_views": len(views)}
    for mode in MODES:
        for method in METHODS:
            sel = [c for c in cases if c["mode"] == mode and c["method"] == method]
            if not sel:
                continue
            on_views = [c for c in sel if not c["cut"]]
            out[f"{mode}/{method}"] = {
                "median_mae_views": _median([c["mae"] for c in on_views]),
                "median_mae_full_views": _median([c["mae_full"] for c in on_views]),
                "median_mae_cuts": _median([c["mae"] for c in sel if c["cut"]]),
                "median_mae_all": _median([c["mae"] for c in sel]),
                "median_seconds": _median(list({(c["object"], c["view"]): c["seconds"]
                                                for c in sel}.values())),
                "median_cpu_seconds": _median(list({(c["object"], c["view"]): c["cpu_seconds"]
                                                    for c in sel}.values())),
            }
    return out


def table_tasks(scored: set[str]) -> list[str]:
    """The tasks a Table I row averages: the paper's open and pour when the object has both, else every task
    it was scored on."""
    return list(TABLE_TASKS) if set(TABLE_TASKS) <= scored else sorted(scored)


def table1(cases: list[dict], views: list[dict], named: dict) -> list[dict]:
    """The paper's Table I rows: per cut of every test object with cuts (in its record's order), % of points
    (None when the record does not give it), Chamfer (mm), and the class-transfer MAE of the row's ``tasks``
    (mean; bench.transfer.table_tasks) for every method. A cut that was not scored has no row."""
    from bench.dataset import cut_name

    rows = []
    for obj_name in sorted({c["object"] for c in cases if c["cut"]}):
        scored = [c for c in cases if c["object"] == obj_name and c["cut"] and c["mode"] == "class"]
        tasks = table_tasks({c["task"] for c in scored})
        for entry in named[obj_name].record["cuts"]:
            cut = cut_name(entry["file"])
            chamfer = [v["chamfer_mm"] for v in views if v["object"] == obj_name and v["view"] == cut]
            if not chamfer:
                continue
            row = {"object": obj_name, "cut": cut, "fraction_of_points": entry.get("fraction_of_points"),
                   "chamfer_mm": chamfer[0], "tasks": tasks}
            for method in METHODS:
                sel = [c["mae"] for c in scored
                       if c["view"] == cut and c["method"] == method and c["task"] in tasks]
                if sel:
                    row[method] = sum(sel) / len(sel)
            rows.append(row)
    return rows


def to_markdown(report: dict) -> str:
    def fmt(x) -> str:
        return "-" if x is None else f"{x:.3f}"

    cameras = ", views sent without their cameras" if report.get("withhold_viewpoint") else ""
    lines = [f"## Function MAE (median over views x tasks; observed points / all true vertices{cameras})", "",
             "| mode | method | views | views (full) | cuts | median s | median CPU s |",
             "|---|---|---|---|---|---|---|"]
    for key, s in report["summary"].items():
        if "/" in key:
            mode, method = key.split("/")
            cells = [s["median_mae_views"], s["median_mae_full_views"], s["median_mae_cuts"],
                     s["median_seconds"], s["median_cpu_seconds"]]
            lines.append(f"| {mode} | {method} | " + " | ".join(fmt(x) for x in cells) + " |")
    rows = report["table1"]
    present = [m for m in METHODS if any(m in r for r in rows)]
    if rows:
        tasks = list(dict.fromkeys(t for r in rows for t in r["tasks"]))
        several = len({r["object"] for r in rows}) > 1
        lines += ["", f"## Table I: partiality (class transfer, mean MAE of {' and '.join(tasks)})", "",
                  "| cut | % pts | CD (mm) | MAE [" + ", ".join(present) + "] |", "|---|---|---|---|"]
        for r in rows:
            cut = f"{r['object']} {r['cut']}" if several else r["cut"]
            fraction = None if r["fraction_of_points"] is None else 100 * r["fraction_of_points"]
            lines.append(f"| {cut} | {pct(fraction)} | {r['chamfer_mm']:.2f} | ["
                         + ", ".join(fmt(r.get(m)) for m in present) + "] |")
    for f in report["failed"]:
        lines.append(f"\nNot scored: {f['object']} {f['view']} ({f['n_points']} points): {f['error']}")
    return "\n".join(lines) + "\n"
