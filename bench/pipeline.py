"""``tigrasp bench pipeline``: how long one grasp request takes, stage by stage, on every test view.

Each test view is one request (class transfer, the first task the test object shares with its reference) with
the reference precomputed, as in the service; the cold cost of preparing each reference is reported apart.
A request the pipeline refuses (a view with too few points, say) is listed under ``failed`` with its code.
"""

from __future__ import annotations

import argparse

from bench.arguments import add_withhold_viewpoint, dataset_folder, gripper_names, output_file, withheld_cases
from bench.dataset import DEFAULT_DATASET
from bench.report import refusal, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=dataset_folder, default=DEFAULT_DATASET, help="dataset folder")
    parser.add_argument("--out", required=True, type=output_file, help="JSON to write (and a Markdown table)")
    parser.add_argument("--gripper", default="pg70", choices=gripper_names())
    parser.add_argument("--all-tasks", action="store_true", help="one request per task, not per view")
    parser.add_argument("--limit", type=int, help="only the first N test views")
    add_withhold_viewpoint(parser)


def run(args: argparse.Namespace) -> int:
    import os
    import platform
    import resource
    import time

    from bench.cases import percentiles, test_cases, view_params
    from bench.dataset import load_dataset
    from pipeline.cloud import Cloud
    from pipeline.errors import PipelineError
    from pipeline.run import plan_grasps

    start = time.perf_counter()
    cases = test_cases(load_dataset(args.dataset), args.limit, groundtruth=False)
    cases = withheld_cases(cases, args.withhold_viewpoint)
    requests, failed = [], []
    for case in cases:
        params = view_params(case.view, gripper=args.gripper)
        for task in case.tasks if args.all_tasks else case.tasks[:1]:
            try:
                result = plan_grasps(case.reference.reference, case.reference.task_values[task],
                                     Cloud(case.view.points), params, task=task)
            except PipelineError as exc:
                failed.append(refusal(case.view, exc, task=task))
                print(f"{case.obj.name} {case.view.name} {task}: refused ({exc.code}: {exc})", flush=True)
                continue
            requests.append({"object": case.obj.name, "view": case.view.name, "task": task,
                             "reference": case.reference.obj.name, "n_points": len(case.view.points),
                             "n_grasps": len(result.grasps), "timings": result.timings,
                             "planner": result.stats["planner"]})
            print(f"{case.obj.name} {case.view.name} {task}: {result.timings['total']:.2f} s, "
                  f"{len(result.grasps)} grasps", flush=True)
    stages = sorted({s for r in requests for s in r["timings"] if s != "total"})
    references = {c.reference.obj.name: c.reference.seconds for c in cases}
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
        "n_requests": len(requests), "gripper": args.gripper, "withhold_viewpoint": args.withhold_viewpoint,
        "end_to_end": percentiles([r["timings"]["total"] for r in requests]),
        "stages": {s: percentiles([r["timings"][s] for r in requests if s in r["timings"]]) for s in stages},
        "reference_preparation_cold": {"per_reference": references,
                                       **percentiles(list(references.values()))},
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "target_median_s": 1.5, "paper_seconds": 25.0, "seconds": time.perf_counter() - start,
        "requests": requests, "failed": failed,
    }
    markdown = to_markdown(report)
    write_report(args.out, report, markdown)
    print(markdown)
    return 0


def to_markdown(report: dict) -> str:
    cameras = ", views sent without their cameras" if report.get("withhold_viewpoint") else ""
    lines = [f"# Pipeline speed ({report['n_requests']} requests, {report['machine']['cpus']} CPUs, "
             f"reference precomputed{cameras})", "",
             "| stage | median s | p90 s | max s |", "|---|---|---|---|"]
    rows = [*report["stages"].items(), ("end to end", report["end_to_end"])]
    lines += [f"| {name} | {s['median']:.3f} | {s['p90']:.3f} | {s['max']:.3f} |"
              for name, s in rows if s["n"]]
    cold = report["reference_preparation_cold"]
    lines += ["", f"Reference preparation (cold, once per reference): median {cold['median']:.2f} s over "
              f"{cold['n']}; peak memory {report['peak_memory_mb']:.0f} MB; target median end to end "
              f"<= {report['target_median_s']} s (paper: about {report['paper_seconds']:.0f} s, 4 cores)."]
    lines += [f"\nRefused: {f['object']} {f['view']} {f['task']} ({f['n_points']} points): {f['error']}"
              for f in report["failed"]]
    return "\n".join(lines) + "\n"
