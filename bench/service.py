"""``tigrasp bench service``: grasp requests per second and latency (median, p90) for N concurrent clients
through the REST API with the local runner, and the service's overhead over ``plan_grasps`` itself.

The service runs in this process (uvicorn thread + spawned worker pool) on a fresh SQLite database holding the
dataset's references; each client is a TigraspClient uploading the same real partial view (.npy) and waiting
for its result. Overhead per request = end-to-end latency - the plan_grasps seconds measured inside the
worker (it includes the queue wait, shown apart); the direct in-process plan_grasps time on the same input
is reported beside it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bench.arguments import dataset_folder, output_file, pick_objects
from bench.errors import DatasetError
from bench.report import write_report

DEFAULT_LEVELS = "1,4,16"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--clients", default=DEFAULT_LEVELS, help="concurrency levels, comma-separated")
    parser.add_argument("--requests", type=int, default=0,
                        help="requests per level (default: max(4, N))")
    parser.add_argument("--workers", type=int, default=2, help="local runner processes")
    parser.add_argument("--object", default="ycb_021_bleach_cleanser",
                        help="dataset object whose view 0 is sent")
    parser.add_argument("--task", default="pour")
    parser.add_argument("--dataset", type=dataset_folder, default=None,
                        help="dataset folder (default data/dataset)")
    parser.add_argument("--out", type=output_file, default=None,
                        help="JSON report path (a Markdown table is printed)")


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if values else float("nan")


def run_level(url: str, key: str, n_clients: int, n_requests: int, cloud: np.ndarray, object_id: int,
              task: str, params: dict) -> dict:
    """``n_requests`` grasp requests from ``n_clients`` concurrent clients; latency = submit -> result."""
    from client import TigraspClient

    def one(i: int) -> tuple[float, float, float, str]:
        with TigraspClient(url, key, timeout=120) as api:
            t0 = time.perf_counter()
            job = api.request_grasps(cloud, task, object_id=object_id, params=params, wait=60)
            if not job.done:
                job = api.wait(job.id, timeout=600)
            latency = time.perf_counter() - t0
            timings = job.timings
            return latency, timings.get("plan_grasps", np.nan), timings.get("queue_wait", np.nan), job.status

    start = time.perf_counter()
    with ThreadPoolExecutor(n_clients) as pool:
        rows = list(pool.map(one, range(n_requests)))
    wall = time.perf_counter() - start
    latencies = [r[0] for r in rows]
    overheads = [r[0] - r[1] for r in rows]
    return {"clients": n_clients, "requests": n_requests, "succeeded": sum(r[3] == "succeeded" for r in rows),
            "wall_s": wall, "requests_per_s": n_requests / wall,
            "latency_median_s": percentile(latencies, 50), "latency_p90_s": percentile(latencies, 90),
            "plan_grasps_in_worker_median_s": percentile([r[1] for r in rows], 50),
            "queue_wait_median_s": percentile([r[2] for r in rows], 50),
            "overhead_median_s": percentile(overheads, 50), "overhead_p90_s": percentile(overheads, 90)}


def direct_plan_seconds(vertices: np.ndarray, faces: np.ndarray, g: np.ndarray, cloud: np.ndarray,
                        params: dict, blas_threads: int, repeats: int = 3) -> float:
    """Median seconds of plan_grasps in this process, reference precomputed (as the service caches it) and
    BLAS threads pinned as in a worker."""
    from pipeline.cloud import Cloud
    from pipeline.params import PlanParams
    from pipeline.run import Reference, plan_grasps
    from server.jobs.runners import pin_threads

    pin_threads(blas_threads)
    reference = Reference(vertices, faces)
    reference.prepared()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan_grasps(reference, g, Cloud(cloud), PlanParams.from_dict(params))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def markdown(report: dict) -> str:
    lines = [f"Service benchmark: {report['object']} view 0, task {report['task']}, local runner with "
             f"{report['workers']} workers; plan_grasps alone: {report['direct_plan_grasps_median_s']:.2f} s "
             "(median, in-process).", "",
             "| clients | requests | ok | req/s | latency median (s) | latency p90 (s) "
             "| plan_grasps in worker (s) | queue wait (s) | overhead median (s) | overhead p90 (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["levels"]:
        lines.append(f"| {r['clients']} | {r['requests']} | {r['succeeded']} | {r['requests_per_s']:.2f} | "
                     f"{r['latency_median_s']:.2f} | {r['latency_p90_s']:.2f} | "
                     f"{r['plan_grasps_in_worker_median_s']:.2f} | {r['queue_wait_median_s']:.2f} | "
                     f"{r['overhead_median_s']:.2f} | "
                     f"{r['overhead_p90_s']:.2f} |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from bench.dataset import DEFAULT_DATASET, load_dataset
    from client import TigraspClient
    from db.session import Database
    from server.embedded import serve_in_thread
    from server.seed import load_demo
    from server.settings import Settings

    root = args.dataset or DEFAULT_DATASET
    objects = load_dataset(root)
    target = pick_objects([o for o in objects if o.views()], [args.object], "objects with views")[0]
    tasks = sorted({t for o in objects if o.role == "reference" and o.category == target.category
                    for t in o.tasks})
    if args.task not in tasks:
        raise DatasetError(f"no {target.category} reference has the task {args.task!r}; choose from "
                           f"{', '.join(tasks) or 'none (the class has no reference)'}")
    view = target.views()[0]
    params = {"support_plane": view.support_plane.tolist(), "viewpoint": view.viewpoint.tolist()}
    levels = [int(n) for n in args.clients.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/bench.db"
        db = Database(url)
        db.migrate()
        load_demo(db, root, precompute=True)
        admin = "bench-admin-key-" + str(time.time_ns())
        settings = Settings(database_url=url, admin_key=admin, workers=args.workers)
        with serve_in_thread(settings) as base:
            api = TigraspClient(base, admin)
            robot = api.create_key("bench robot", "robot").key
            reference = next(o for o in api.list_objects(target.category) if args.task in o.tasks)
            vertices, faces = api.get_mesh(reference.id)
            g = api.get_task_values(reference.id, args.task)
            run_level(base, robot, 1, args.workers, view.points, reference.id, args.task, params)  # warm-up
            rows = [run_level(base, robot, n, args.requests or max(4, n), view.points, reference.id,
                              args.task, params) for n in levels]
        db.dispose()
    report = {"object": args.object, "task": args.task, "reference": reference.name, "workers": args.workers,
              "n_points": int(len(view.points)), "levels": rows,
              "direct_plan_grasps_median_s": direct_plan_seconds(vertices, faces, g, view.points, params,
                                                                 settings.blas_threads)}
    print(markdown(report))
    if args.out:
        write_report(args.out, report, markdown(report))
    return 0 if all(r["succeeded"] == r["requests"] for r in rows) else 1
