"""Does a category request get the right reference? For every view, the service's choice between references
(pipeline.selection: D2 shape distributions of the cleaned cloud against each reference's virtual depth
views) is made among all objects of the view's class, and counted right when it picks the viewed object
itself: the dataset's objects of each class (the pitcher with the mugs, as its reference is the mug), and
the procedural instances of ``tigrasp eval novel`` (its seed and counts, 3 views each, cameras 20-60 degrees
above the table). Prints, per class, how often the object itself is chosen, the mean rank it gets (0 = first)
and the median size error of the choice (|log| of the ratio of bounding-box extents, worst axis).

    .venv/bin/python scripts/selection_check.py [--whole-surface] [--seed 7] [--objects-per-class 12,10,7,7]

--whole-surface compares each cleaned cloud with the references' whole surfaces only (an ablation; until
the virtual views, the service compared the raw cloud with the whole surfaces).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import pipeline.baselines as bl
from bench.cases import view_params
from bench.dataset import DEFAULT_DATASET, load_dataset
from bench.novel import DEFAULT_COUNTS, class_counts, scene_rng
from pipeline.cloud import Cloud
from pipeline.cloud_clean import clean_points
from pipeline.mesh_formats import load_mesh
from pipeline.params import PlanParams
from pipeline.selection import MAX_POINTS, mesh_signatures, signature_distances

PLANE = (0.0, 0.0, 1.0, 0.0)


def signatures_of(vertices: np.ndarray, faces: np.ndarray, up) -> tuple[np.ndarray, np.ndarray]:
    """(view signatures, bounding-box extents (3,)) of a mesh in its object frame with its up axis."""
    upright = bl.Frame.upright(vertices, np.asarray(up, float)).to_canonical(vertices)
    return mesh_signatures(vertices, faces, up), np.ptp(upright, axis=0)


def choose(points: np.ndarray, params: PlanParams, candidates: list, whole_surface: bool) -> np.ndarray:
    """Distances (K,) from a view's points to the candidates' signatures, as the service measures them."""
    cleaned = clean_points(Cloud(points), MAX_POINTS, params.camera, params.plane)[0]
    return signature_distances(cleaned, [s[:1] if whole_surface else s for s, _ in candidates])


def score(rows: list, truth: int, distances: np.ndarray, candidates: list, label: str) -> None:
    extents = [e for _, e in candidates]
    pick = int(np.argmin(distances))
    rows.append((label, pick == truth, int((distances < distances[truth]).sum()),
                 float(np.abs(np.log(extents[pick] / extents[truth])).max())))


def dataset_rows(whole_surface: bool) -> list:
    objects = load_dataset(DEFAULT_DATASET)
    named = {o.name: o for o in objects}
    group_of = {o.name: (named[o.reference] if o.reference else o).record["class"] for o in objects}
    rows: list = []
    for cls in dict.fromkeys(group_of[o.name] for o in objects if o.record.get("tasks")):
        group = [o for o in objects if group_of[o.name] == cls and o.record.get("tasks")]
        candidates = [signatures_of(*load_mesh(o.mesh_path), o.rest_up) for o in group]
        for truth, obj in enumerate(group):
            for view in obj.views():
                distances = choose(view.points, view_params(view), candidates, whole_surface)
                score(rows, truth, distances, candidates, f"dataset {cls}")
    return rows


def procedural_rows(whole_surface: bool, seed: int, counts: dict[str, int]) -> list:
    from bench.procedural import build
    from bench.staged import Stage, place

    instances = build(counts, seed)
    candidates = {i.name: signatures_of(np.asarray(i.mesh.vertices), np.asarray(i.mesh.faces), (0, 0, 1))
                  for i in instances}
    rows: list = []
    with tempfile.TemporaryDirectory() as folder:
        for instance in instances:
            group = [i for i in instances if i.category == instance.category]
            pool = [candidates[i.name] for i in group]
            rng = scene_rng(seed, instance)
            with Stage(instance, place(rng), Path(folder)) as stage:
                for _ in range(3):
                    T_world_camera, points = stage.random_view(rng, (20.0, 60.0))
                    params = PlanParams(support_plane=PLANE, viewpoint=tuple(T_world_camera[:3, 3]))
                    distances = choose(points, params, pool, whole_surface)
                    score(rows, group.index(instance), distances, pool, f"procedural {instance.category}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--whole-surface", action="store_true", help="the references' whole surfaces only")
    parser.add_argument("--seed", type=int, default=7, help="the procedural instances and their views")
    parser.add_argument("--objects-per-class", type=class_counts, default=class_counts(DEFAULT_COUNTS))
    args = parser.parse_args()
    rows = dataset_rows(args.whole_surface)
    rows += procedural_rows(args.whole_surface, args.seed, args.objects_per_class)
    print("| views of | views | itself chosen % | mean rank | median size error |")
    print("|---|---:|---:|---:|---:|")
    for label in [*dict.fromkeys(r[0] for r in rows), "dataset", "procedural"]:
        chosen = [r for r in rows if r[0] == label or r[0].split()[0] == label]
        print(f"| {label} | {len(chosen)} | {100 * np.mean([r[1] for r in chosen]):.1f} | "
              f"{np.mean([r[2] for r in chosen]):.2f} | {np.median([r[3] for r in chosen]):.3f} |")


if __name__ == "__main__":
    main()
