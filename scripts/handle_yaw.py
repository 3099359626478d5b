"""Where does the class transfer put a mug's handle? For every mug and pitcher view of the dataset and
every view of ``tigrasp eval novel``'s procedural mugs (seed 7, 3 views each), the default transfer from the
class reference (as ``eval grasps`` runs it) poses the reference mug; this prints, per view, the true handle's
azimuth from the camera's direction and the posed handle's azimuth error (degrees, both about the table's
normal), then the mean error where the handle is more than 100 degrees from the camera (behind the body) and
elsewhere.

    .venv/bin/python scripts/handle_yaw.py [--mugs 10]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bench.cases import prepare, test_cases, view_params
from bench.dataset import DEFAULT_DATASET, View, by_name, load_dataset
from bench.grasps import transferred
from bench.novel import scene_rng
from bench.procedural import build
from bench.staged import Stage, place

BEHIND = 100.0  # degrees from the camera's direction beyond which a handle counts as behind the body


def azimuth(vector: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(vector[1], vector[0])))


def wrapped(degrees: float) -> float:
    return (degrees + 180.0) % 360.0 - 180.0


def handle_error(view: View, reference, true_handle: np.ndarray) -> tuple[float, float]:
    """(true handle's azimuth from the camera, posed handle's azimuth error), degrees; true_handle (3,) the
    handle's direction in the world frame. reference: a bench.cases.PreparedReference of the reference mug."""
    frame = reference.obj.record["frame"]
    vertices = np.asarray(reference.obj.mesh.vertices)
    along = (vertices - frame["origin"]) @ np.asarray(frame["handle"])
    handle = along > np.quantile(along, 0.9)  # the reference's handle: its outermost tenth along it
    posed = transferred(view, reference, ["drink"], view_params(view))[3].posed
    posed_handle = posed[handle].mean(axis=0) - posed.mean(axis=0)
    camera = view.viewpoint - view.T_world_object[:3, 3]
    return (wrapped(azimuth(true_handle) - azimuth(camera)),
            wrapped(azimuth(posed_handle) - azimuth(true_handle)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    parser.add_argument("--mugs", type=int, default=10, help="procedural mugs (eval novel's first ones)")
    args = parser.parse_args()
    objects = load_dataset(args.dataset)
    rows = []
    for case in test_cases(objects):
        if "drink" in case.tasks and case.obj.record["frame"].get("handle"):
            true_handle = case.view.T_world_object[:3, :3] @ np.asarray(case.obj.record["frame"]["handle"])
            error = handle_error(case.view, case.reference, true_handle)
            rows.append((case.obj.name, case.view.name, *error))
    reference = prepare(by_name(objects)["ycb_025_mug"])
    seed = 7  # eval novel's default: the same mugs, placements and views
    with tempfile.TemporaryDirectory() as folder:
        for instance in build({"bottle": 0, "mug": args.mugs, "cup": 0, "fruit": 0}, seed):
            rng = scene_rng(seed, instance)
            T_world_object = place(rng)
            with Stage(instance, T_world_object, Path(folder)) as stage:
                views = [stage.random_view(rng, (20.0, 60.0)) for _ in range(3)]
            for v, (T_world_camera, points) in enumerate(views):
                view = View(instance.name, "view", v, points, T_world_object, T_world_camera)
                true_handle = T_world_object[:3, :3] @ np.array([1.0, 0.0, 0.0])  # procedural handles: +x
                rows.append((instance.name, f"view{v}", *handle_error(view, reference, true_handle)))
    for name, view_name, from_camera, error in rows:
        print(f"{name} {view_name}: handle {from_camera:+.0f} deg from the camera, "
              f"posed {error:+.0f} deg off")
    table = np.array([[abs(r[2]), abs(r[3])] for r in rows])
    behind = table[:, 0] > BEHIND
    print(f"mean |error|: {table[behind, 1].mean():.1f} deg with the handle behind the body ({behind.sum()} "
          f"views), {table[~behind, 1].mean():.1f} deg elsewhere ({(~behind).sum()} views)")


if __name__ == "__main__":
    main()
