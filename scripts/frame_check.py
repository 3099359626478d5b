"""Do the grasps depend on the robot's choice of frame? Every test view and shared task of the dataset,
planned as ``tigrasp eval grasps`` plans them (class transfer, K_u = 0.8, epsilon = 0.5), with the scene first
moved into a robot frame: turned by YAW degrees about the table's normal and raised by HEIGHT metres, or, with
--camera-frame, into each view's camera optical frame (z forward, y down: what a depth driver publishes, the
table tilted in it); the table plane and the camera move with the cloud. --far KM puts the robot frame's
origin KM kilometres away (a map frame); --no-table sends no support plane (up is then the frame's z, or the
table found in the cloud); --withhold-viewpoint sends no camera position (the pipeline estimates one on the
table); --with-table renders each view's table back into its cloud.
Prints top-1 part success and the shares of best grasps in the wrong part, of no grasp and of requests refused
(an error answer). With --compare the requests are also planned in the dataset's own frame (with the same
table option), and those whose answer differs are listed.

    .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 [--gripper pg70] [--compare]
    .venv/bin/python scripts/frame_check.py --camera-frame [--gripper pg70] [--compare]
    .venv/bin/python scripts/frame_check.py --far 1 --no-table [--compare]
    .venv/bin/python scripts/frame_check.py --camera-frame --no-table [--with-table] [--compare]
    .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 --withhold-viewpoint [--compare]
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from bench.arguments import check_parser, run_check
from bench.cases import test_cases
from bench.dataset import View, load_dataset, part_success
from bench.tabletop import with_table
from pipeline.cloud import Cloud
from pipeline.errors import PipelineError
from pipeline.params import PlanParams
from pipeline.run import plan_grasps


def turned_and_raised(yaw: float, height: float, far: float = 0.0) -> Callable[[View], np.ndarray]:
    """The robot frame of every view (4, 4: world -> robot): turned by ``yaw`` degrees about the table's
    normal, the table ``height`` metres up, the scene ``far`` metres from the frame's origin along x (no
    motion at all for 0, 0, 0)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
    T[:3, 3] = [0.5 + far, -0.3, height] if yaw or height or far else [0.0, 0.0, 0.0]
    return lambda view: T


def camera_frame(view: View) -> np.ndarray:
    """World -> the view's camera optical frame (4, 4)."""
    return np.linalg.inv(view.T_world_camera)


def outcomes(cases: list, robot_frame: Callable[[View], np.ndarray], gripper: str,
             table: bool = True, camera: bool = True,
             table_points: bool = False) -> dict[tuple[str, str, str], str]:
    """Per request (object, view, task): "right part", "wrong part", "no grasp" or "refused (code)", planned
    with the scene moved by robot_frame(view) (4, 4: world -> the frame the robot sends); table: send the
    support plane; camera: send the viewpoint; table_points: the view's table rendered back into the cloud
    (bench.tabletop.with_table, 0.5 mm noise), as a robot that crops without segmenting sends it."""
    answers = {}
    for case in cases:
        view = case.view
        T = robot_frame(view)
        rotation, shift = T[:3, :3], T[:3, 3]
        normal = rotation @ [0.0, 0.0, 1.0]
        params = PlanParams(support_plane=[*normal.tolist(), float(-normal @ shift)] if table else None,
                            viewpoint=(rotation @ view.viewpoint + shift).tolist() if camera else None,
                            gripper=gripper,
                            max_grasps=5)
        points = with_table(view, 5e-4, np.random.default_rng(0)) if table_points else view.points
        cloud = Cloud(points @ rotation.T + shift)
        reference = case.reference
        for task in case.tasks:
            try:
                result = plan_grasps(reference.reference, reference.task_values[task], cloud, params)
            except PipelineError as exc:  # a request the service answers with an error
                answers[(case.obj.name, view.name, task)] = f"refused ({exc.code})"
                continue
            answer = "no grasp"
            if result.grasps:
                contacts = (np.array(result.grasps[0]["contacts"]) - shift) @ rotation
                right = part_success(view.to_object(contacts)[None], np.asarray(case.obj.mesh.vertices),
                                     case.obj.region(task))[0]
                answer = "right part" if right else "wrong part"
            answers[(case.obj.name, view.name, task)] = answer
    return answers


def summary(answers: dict, frame: str, gripper: str) -> str:
    shares = {kind: 100 * sum(a.startswith(kind) for a in answers.values()) / len(answers)
              for kind in ("right part", "wrong part", "no grasp", "refused")}
    return (f"{frame}, {gripper}: top-1 {shares['right part']:.1f} %, "
            f"wrong part {shares['wrong part']:.1f} %, no grasp {shares['no grasp']:.1f} %, "
            f"refused {shares['refused']:.1f} % ({len(answers)} requests)")


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--yaw", type=float, default=0.0, help="degrees about the table's normal")
    parser.add_argument("--height", type=float, default=0.0, help="metres the table is raised")
    parser.add_argument("--far", type=float, default=0.0, help="kilometres from the frame's origin")
    parser.add_argument("--no-table", action="store_true", help="send no support plane")
    parser.add_argument("--with-table", action="store_true",
                        help="render each view's table back into its cloud (a crop, not a segmentation)")
    parser.add_argument("--withhold-viewpoint", action="store_true", help="send no camera position")
    parser.add_argument("--camera-frame", action="store_true",
                        help="each view in its camera's optical frame instead (--yaw and --height unused)")
    parser.add_argument("--compare", action="store_true",
                        help="also plan in the dataset's frame and list the requests whose answer differs")
    args = parser.parse_args()

    cases = test_cases(load_dataset(args.dataset))
    if args.camera_frame:
        frame, robot_frame = "each camera's optical frame", camera_frame
    else:
        frame, robot_frame = (f"turned {args.yaw:g} deg, table +{args.height:g} m, {args.far:g} km away",
                              turned_and_raised(args.yaw, args.height, 1000.0 * args.far))
    table = not args.no_table
    camera = not args.withhold_viewpoint
    without = ("" if table else ", no support plane") + ("" if camera else ", no viewpoint") \
        + (", the table in the cloud" if args.with_table else "")
    moved = outcomes(cases, robot_frame, args.gripper, table, camera, args.with_table)
    print(summary(moved, frame + without, args.gripper))
    if args.compare:
        own = outcomes(cases, turned_and_raised(0.0, 0.0), args.gripper, table, camera, args.with_table)
        print(summary(own, "the dataset's frame" + without, args.gripper))
        differing = [key for key in own if own[key] != moved[key]]
        for obj, view, task in differing:
            print(f"  {obj} {view} {task}: {own[(obj, view, task)]} in the dataset's frame, "
                  f"{moved[(obj, view, task)]} in the robot's")
        print(f"{len(differing)} of {len(own)} requests answered differently")


if __name__ == "__main__":
    run_check(main)
