"""What if the table is not where the robot says? Every test view and shared task of the dataset, planned
as ``tigrasp eval grasps`` plans its first views (class transfer, K_u = 0.8, epsilon = 0.5), with the support
plane given wrong or the object's base cut away, as a robot's table estimate and segmentation get them wrong:

- ``--offset-mm D``: the plane D mm above the real table (negative: below it, where grasps may reach into the
  real table);
- ``--tilt-deg A``: the plane turned A degrees about the camera's horizontal axis, through the point of the
  real table under the object's centre;
- ``--base-cut-mm H``: the points within H mm of the real table removed (a segmentation that drops the table's
  inliers with that threshold takes the object's foot too);
- ``--table-points S``: the cloud shows the table too, as a cropped but unsegmented view does: the real table
  within 20 cm of the object where the camera sees it (not in the object's shadow), on a 2 mm grid, with S mm
  of Gaussian depth noise along the camera's rays;
- ``--no-plane``: the request sends no support plane (with ``--table-points`` the service then finds the
  table among the cloud's points, pipeline.table; the figures say how often and how far off), and with
  ``--no-estimate`` it does not look for one (as before pipeline.table); without a plane the hand stays above
  the cloud's lowest point, where the object rests, and with ``--no-imply`` it does not
  (imply_support_plane false, as before pipeline.table.resting_plane);
- ``--table-margin M``: the request's table_margin, metres.

Prints top-1 part success, the no-grasp rate and how many first grasps reach below the real table (their palm
or open fingers, pipeline.grippers' boxes), and the requests that missed or reached it.

    .venv/bin/python scripts/table_check.py --offset-mm -10 [--tilt-deg 3] [--base-cut-mm 10] \
        [--table-points 1.5] [--no-plane [--no-estimate] [--no-imply]] [--table-margin 0.012] \
        [--gripper wsg50]
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from bench.arguments import check_parser, run_check
from bench.cases import test_cases, view_params
from bench.dataset import View, load_dataset, part_success
from bench.tabletop import with_table
from pipeline.cloud import Cloud
from pipeline.collision import below_plane
from pipeline.grippers import GRIPPERS
from pipeline.params import PlanParams
from pipeline.run import plan_grasps

TABLE = np.array([0.0, 0.0, 1.0, 0.0])  # the dataset's real table, world frame


def misestimated_plane(view: View, offset: float, tilt_deg: float) -> list[float]:
    """The table [nx, ny, nz, d] moved ``offset`` metres up and turned ``tilt_deg`` degrees about the
    camera's horizontal axis, through the real table's point under the view's centroid."""
    right = np.cross(view.points.mean(axis=0) - view.viewpoint, TABLE[:3])
    normal = Rotation.from_rotvec(np.radians(tilt_deg) * right / np.linalg.norm(right)).apply(TABLE[:3])
    anchor = np.r_[view.points.mean(axis=0)[:2], offset]
    return [*normal.tolist(), float(-normal @ anchor)]


def without_base(points: np.ndarray, height: float) -> np.ndarray:
    """The points (N, 3, world frame) higher than ``height`` metres above the real table; all of them, those
    the depth noise put just below the table too, for 0."""
    return points[points[:, 2] > height] if height else points


def reaches_table(grasp: dict, gripper: str) -> bool:
    """Whether the grasp's palm or open fingers come below the real table."""
    boxes = GRIPPERS[gripper].boxes(np.array([grasp["opening"]]))
    low = below_plane(np.array([grasp["rotation"]]), np.array([grasp["position"]]), boxes, TABLE, 0.0)
    return bool(low[0])


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--offset-mm", type=float, default=0.0, help="the plane this far above the table")
    parser.add_argument("--tilt-deg", type=float, default=0.0, help="the plane turned by this much")
    parser.add_argument("--base-cut-mm", type=float, default=0.0, help="points this near the table removed")
    parser.add_argument("--table-points", type=float, help="the table in the cloud, this depth noise (mm)")
    parser.add_argument("--no-plane", action="store_true", help="send no support plane")
    parser.add_argument("--no-estimate", action="store_true", help="with --no-plane: do not find the table")
    parser.add_argument("--no-imply", action="store_true",
                        help="with --no-plane: let the hand pass below the cloud's lowest point")
    parser.add_argument("--table-margin", type=float, default=PlanParams.table_margin)
    parser.add_argument("--seed", type=int, default=1, help="of the table's depth noise")
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    answers, found = [], []
    for case in test_cases(load_dataset(args.dataset)):
        view = case.view
        points = without_base(view.points, 1e-3 * args.base_cut_mm)
        if args.table_points is not None:
            points = with_table(replace(view, points=points), 1e-3 * args.table_points, rng)
        cloud = Cloud(points)
        plane = None if args.no_plane else misestimated_plane(view, 1e-3 * args.offset_mm, args.tilt_deg)
        params = replace(view_params(view, gripper=args.gripper, table_margin=args.table_margin),
                         support_plane=plane, estimate_support_plane=not args.no_estimate,
                         imply_support_plane=not args.no_imply)
        for task in case.tasks:
            result = plan_grasps(case.reference.reference, case.reference.task_values[task], cloud, params)
            if result.stats["estimated_support_plane"] is not None:
                found.append(np.array(result.stats["estimated_support_plane"]))
            request = f"{case.obj.name} {view.name} {task}"
            if not result.grasps:
                answers.append("no grasp")
                print(f"  {request}: no grasp ({result.stats['reason_code']})", flush=True)
                continue
            best = result.grasps[0]
            contacts = view.to_object(np.array(best["contacts"]))[None]
            right = part_success(contacts, np.asarray(case.obj.mesh.vertices), case.obj.region(task))[0]
            answers.append("right part" if right else "wrong part")
            low = reaches_table(best, args.gripper)
            if low or not right:
                print(f"  {request}: the best grasp {'in' if right else 'outside'} the part"
                      f"{', reaching below the real table' if low else ''}", flush=True)
            answers[-1] += ", low" if low else ""
    share = {kind: 100 * np.mean([a.startswith(kind) for a in answers])
             for kind in ("right part", "no grasp")}
    low = sum(a.endswith(", low") for a in answers)
    table = "" if args.table_points is None else f", the table in the cloud ({args.table_points:g} mm noise)"
    if args.no_plane:
        tilt = [np.degrees(np.arccos(min(1.0, p[:3] @ TABLE[:3]))) for p in found]
        print(f"no plane sent: the table found in {len(found)} of {len(answers)} requests"
              + (f", at most {max(tilt):.2f} deg and {1000 * max(abs(p[3]) for p in found):.2f} mm off"
                 if found else ""))
        table += ", no plane sent" + (", none looked for" if args.no_estimate else "") \
            + (", none implied" if args.no_imply else "")
    print(f"plane {args.offset_mm:+g} mm, tilted {args.tilt_deg:g} deg, base cut {args.base_cut_mm:g} mm"
          f"{table}, table_margin {args.table_margin:g} m, {args.gripper}: "
          f"top-1 {share['right part']:.1f} %, no grasp {share['no grasp']:.1f} %, "
          f"{low} best grasps below the real table ({len(answers)} requests)")


if __name__ == "__main__":
    run_check(main)
