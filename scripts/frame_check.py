"""Do the grasps depend on the robot's choice of frame? Every test view and shared task of the dataset,
planned as ``tigrasp eval grasps`` plans them (class transfer, K_u = 0.8, epsilon = 0.5), with the scene first
moved into a robot frame: turned by YAW degrees about the table's normal and raised by HEIGHT metres (the
table plane and the camera moved with it). Prints top-1 part success and the no-grasp rate. With --compare
the requests are also planned in the dataset's own frame, and those whose answer differs are listed.

    .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 [--gripper pg70] [--compare]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bench.cases import test_cases
from bench.dataset import load_dataset, part_success
from pipeline.cloud import Cloud
from pipeline.run import PlanParams, plan_grasps

DATASET = Path(__file__).resolve().parent.parent / "data" / "dataset"


def outcomes(cases: list, yaw: float, height: float, gripper: str) -> dict[tuple[str, str, str], str]:
    """Per request (object, view, task): "right part", "wrong part" or "no grasp", planned with the scene
    turned by ``yaw`` degrees about the table's normal and raised by ``height`` metres."""
    rotation = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
    shift = np.array([0.5, -0.3, height]) if yaw or height else np.zeros(3)
    normal = rotation @ [0.0, 0.0, 1.0]
    plane = [*normal.tolist(), float(-normal @ shift)]
    answers = {}
    for case in cases:
        view = case.view
        params = PlanParams(support_plane=plane, viewpoint=(rotation @ view.viewpoint + shift).tolist(),
                            gripper=gripper, max_grasps=5)
        cloud = Cloud(view.points @ rotation.T + shift)
        for task in case.tasks:
            result = plan_grasps(case.reference.reference, case.reference.task_values[task], cloud, params)
            answer = "no grasp"
            if result.grasps:
                contacts = (np.array(result.grasps[0]["contacts"]) - shift) @ rotation
                right = part_success(view.to_object(contacts)[None], np.asarray(case.obj.mesh.vertices),
                                     case.obj.region(task))[0]
                answer = "right part" if right else "wrong part"
            answers[(case.obj.name, view.name, task)] = answer
    return answers


def summary(answers: dict, yaw: float, height: float, gripper: str) -> str:
    shares = {kind: 100 * sum(a == kind for a in answers.values()) / len(answers)
              for kind in ("right part", "no grasp")}
    return (f"yaw {yaw:g} deg, table +{height:g} m, {gripper}: top-1 {shares['right part']:.1f} %, "
            f"no grasp {shares['no grasp']:.1f} % ({len(answers)} requests)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, default=DATASET)
    parser.add_argument("--yaw", type=float, default=0.0, help="degrees about the table's normal")
    parser.add_argument("--height", type=float, default=0.0, help="metres the table is raised")
    parser.add_argument("--gripper", default="pg70")
    parser.add_argument("--compare", action="store_true",
                        help="also plan in the dataset's frame and list the requests whose answer differs")
    args = parser.parse_args()

    cases = test_cases(load_dataset(args.dataset))
    moved = outcomes(cases, args.yaw, args.height, args.gripper)
    print(summary(moved, args.yaw, args.height, args.gripper))
    if args.compare:
        own = outcomes(cases, 0.0, 0.0, args.gripper)
        print(summary(own, 0.0, 0.0, args.gripper))
        differing = [key for key in own if own[key] != moved[key]]
        for obj, view, task in differing:
            print(f"  {obj} {view} {task}: {own[(obj, view, task)]} in the dataset's frame, "
                  f"{moved[(obj, view, task)]} in the robot's")
        print(f"{len(differing)} of {len(own)} requests answered differently")


if __name__ == "__main__":
    main()
