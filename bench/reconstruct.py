"""``tigrasp bench reconstruct``: GPIS accuracy (Chamfer distance to the true mesh) and speed on every view.

Each rendered view is cleaned and reconstructed with what a robot would send: the table z = 0 as the support
plane and the camera position from ``T_world_camera``. The true mesh is brought to the world frame with
``T_world_object`` and compared by the dataset README's symmetric mean Chamfer distance. ``seconds`` is the
wall time of clean_cloud + reconstruct (what a request pays); ``reconstruct_seconds`` the GPIS part alone;
``cpu_seconds`` the CPU time of both (all threads), which a machine shared with other work inflates less than
the wall time; the summary records the load average at the end. A view the pipeline refuses (too few
points, say) is listed under ``failed`` with its error code. With ``--pair-views`` each view is reconstructed
together with the object's next view, moved into its frame (bench.dataset.View.merged_with), as one request
of two views.
"""

from __future__ import annotations

import argparse

from bench.arguments import add_objects, add_pair_views, dataset_folder, output_file, pick_objects
from bench.report import refusal, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=None,
                        help="dataset folder (default: data/dataset)")
    parser.add_argument("--out", type=output_file, required=True,
                        help="JSON file to write; a Markdown table goes next to it (same name, .md)")
    add_objects(parser, "objects")
    add_pair_views(parser)


def run(args: argparse.Namespace) -> int:
    from bench.dataset import DEFAULT_DATASET, check_objects, load_dataset

    objects = pick_objects(load_dataset(args.dataset or DEFAULT_DATASET), args.objects)
    check_objects(objects, groundtruth=False)
    report = bench_reconstruct(objects, progress=lambda line: print(line, flush=True),
                               pair_views=args.pair_views)
    markdown = write_report(args.out, report, to_markdown(report))
    s = report["summary"]
    print(f"median Chamfer {s['median_chamfer_mm']:.2f} mm (p90 {s['p90_chamfer_mm']:.2f}), "
          f"median {s['median_seconds']:.3f} s (p90 {s['p90_seconds']:.3f}), "
          f"peak RSS {s['peak_rss_mb']:.0f} MB")
    print(f"wrote {args.out} and {markdown}")
    return 0


def bench_reconstruct(objects: list, progress=None, pair_views: bool = False) -> dict:
    """Reconstruct every view of ``objects`` (DatasetObject list), or each with the next one (pair_views);
    return {"summary", "classes", "cases", "failed"}. DatasetError when no view could be reconstructed (none,
    or the pipeline refused them all)."""
    import os
    import resource
    import time

    import numpy as np

    from bench.cases import view_params
    from bench.dataset import DatasetError, chamfer_mm, paired_views
    from pipeline.cloud import Cloud
    from pipeline.errors import PipelineError
    from pipeline.run import observe

    cases, failed = [], []
    for obj in objects:
        for view in paired_views(obj.views()) if pair_views else obj.views():
            start, cpu_start = time.perf_counter(), time.process_time()
            try:
                _, result, _ = observe(Cloud(view.points), view_params(view))
            except PipelineError as exc:
                failed.append(refusal(view, exc, **{"class": obj.category}))
                if progress:
                    progress(f"{obj.name} {view.name}: refused ({exc.code}: {exc})")
                continue
            end, cpu_end = time.perf_counter(), time.process_time()
            T = view.T_world_object
            true_vertices = obj.mesh.vertices @ T[:3, :3].T + T[:3, 3]
            chamfer = chamfer_mm(result.vertices, result.faces, true_vertices, np.asarray(obj.mesh.faces))
            case = {"object": obj.name, "class": obj.category, "view": view.name,
                    "n_points": len(view.points),
                    "n_vertices": len(result.vertices), "chamfer_mm": round(chamfer, 3),
                    "seconds": round(end - start, 4),
                    "reconstruct_seconds": round(result.diagnostics["seconds"]["total"], 4),
                    "cpu_seconds": round(cpu_end - cpu_start, 4),
                    "stages": {k: round(v, 4) for k, v in result.diagnostics["seconds"].items()},
                    "symmetric_completion": result.diagnostics["symmetry_centre"] is not None}
            cases.append(case)
            if progress:
                progress(f"{obj.name} {view.name}: {chamfer:.2f} mm, {end - start:.3f} s, "
                         f"{len(result.vertices)} vertices")
    if not cases:
        first = failed[0] if failed else None
        raise DatasetError("no view to reconstruct" if first is None else
                           f"the pipeline refused every view; the first: {first['object']} {first['view']}: "
                           f"{first['message']}")
    chamfers = np.array([c["chamfer_mm"] for c in cases])
    seconds = np.array([c["seconds"] for c in cases])
    summary = {
        "median_chamfer_mm": float(np.median(chamfers)), "p90_chamfer_mm": float(np.percentile(chamfers, 90)),
        "mean_chamfer_mm": float(chamfers.mean()),
        "median_seconds": float(np.median(seconds)), "p90_seconds": float(np.percentile(seconds, 90)),
        "median_reconstruct_seconds": float(np.median([c["reconstruct_seconds"] for c in cases])),
        "median_cpu_seconds": float(np.median([c["cpu_seconds"] for c in cases])),
        "load_average": os.getloadavg()[0],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "n_cases": len(cases),
    }
    classes = {}
    for name in sorted({c["class"] for c in cases}):
        sel = [c for c in cases if c["class"] == name]
        classes[name] = {"n_cases": len(sel),
                         "median_chamfer_mm": float(np.median([c["chamfer_mm"] for c in sel])),
                         "median_seconds": float(np.median([c["seconds"] for c in sel]))}
    return {"summary": summary, "classes": classes, "cases": cases, "failed": failed}


def to_markdown(report: dict) -> str:
    """The report as Markdown: summary, per-class medians, then one row per view."""
    s = report["summary"]
    lines = [
        "# GPIS reconstruction benchmark", "",
        f"{s['n_cases']} views. Chamfer: median {s['median_chamfer_mm']:.2f} mm, "
        f"p90 {s['p90_chamfer_mm']:.2f} mm, mean {s['mean_chamfer_mm']:.2f} mm. "
        f"Seconds (clean + reconstruct): median {s['median_seconds']:.3f}, p90 {s['p90_seconds']:.3f}. "
        f"CPU seconds: median {s['median_cpu_seconds']:.3f}. Peak RSS {s['peak_rss_mb']:.0f} MB. "
        f"Load average at the end: {s['load_average']:.1f}.", "",
        "| class | views | median Chamfer (mm) | median seconds |", "|---|---:|---:|---:|",
    ]
    lines += [f"| {name} | {c['n_cases']} | {c['median_chamfer_mm']:.2f} | {c['median_seconds']:.3f} |"
              for name, c in report["classes"].items()]
    lines += ["", "| object | view | points | vertices | Chamfer (mm) | seconds | symmetric |",
              "|---|---|---:|---:|---:|---:|---|"]
    lines += [f"| {c['object']} | {c['view']} | {c['n_points']} | {c['n_vertices']} | "
              f"{c['chamfer_mm']:.2f} | {c['seconds']:.3f} | {'yes' if c['symmetric_completion'] else 'no'} |"
              for c in report["cases"]]
    lines += [f"\nRefused: {f['object']} {f['view']} ({f['n_points']} points): {f['error']}"
              for f in report["failed"]]
    return "\n".join(lines) + "\n"
