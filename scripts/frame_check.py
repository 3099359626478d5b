"""Do the grasps depend on the robot's choice of frame? Every test view and shared task of the dataset,
planned as ``tigrasp eval grasps`` plans them (class transfer, K_u = 0.8, epsilon = 0.5), with the scene first
moved into a robot frame: turned by YAW degrees about the table's normal and raised by HEIGHT metres (the
table plane and the camera moved with it). Prints top-1 part success and the no-grasp rate; run it for two
frames and compare.

    .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 [--gripper pg70]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, default=DATASET)
    parser.add_argument("--yaw", type=float, default=0.0, help="degrees about the table's normal")
    parser.add_argument("--height", type=float, default=0.0, help="metres the table is raised")
    parser.add_argument("--gripper", default="pg70")
    args = parser.parse_args()

    rotation = Rotation.from_euler("z", args.yaw, degrees=True).as_matrix()
    shift = np.array([0.5, -0.3, args.height]) if args.yaw or args.height else np.zeros(3)
    normal = rotation @ [0.0, 0.0, 1.0]
    plane = [*normal.tolist(), float(-normal @ shift)]
    right = none = total = 0
    for case in test_cases(load_dataset(args.dataset)):
        view = case.view
        params = PlanParams(support_plane=plane, viewpoint=(rotation @ view.viewpoint + shift).tolist(),
                            gripper=args.gripper, max_grasps=5)
        cloud = Cloud(view.points @ rotation.T + shift)
        for task in case.tasks:
            result = plan_grasps(case.reference.reference, case.reference.task_values[task], cloud, params)
            total += 1
            if not result.grasps:
                none += 1
                continue
            contacts = (np.array(result.grasps[0]["contacts"]) - shift) @ rotation
            right += bool(part_success(view.to_object(contacts)[None], np.asarray(case.obj.mesh.vertices),
                                       case.obj.region(task))[0])
    print(f"yaw {args.yaw:g} deg, table +{args.height:g} m, {args.gripper}: "
          f"top-1 {100 * right / total:.1f} %, no grasp {100 * none / total:.1f} % ({total} requests)")


if __name__ == "__main__":
    main()
