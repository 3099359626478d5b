"""How much do a real depth sensor's faults cost? Every test view and shared task of the dataset, planned as
``tigrasp eval grasps`` plans its first views (class transfer, K_u = 0.8, epsilon = 0.5), after spoiling the
view's cloud the way real sensors do (the dataset's renders have 0.5 mm of Gaussian depth noise and nothing
else):

- ``--noise-mm S``: more Gaussian depth noise, S mm along each camera ray;
- ``--flying SHARE``: that share of all points pushed 5-50 mm back along their rays (spikes: a wrong depth at
  a pixel, behind the surface the neighbouring pixels see);
- ``--edge-flying SHARE``: that share of the silhouette's pixels (an empty pixel among the 8 around, in the
  dataset's 640 x 480, f = 525 px camera) pushed 5-80 mm back: mixed pixels between the object and what lies
  behind it, the usual fault of time-of-flight and stereo cameras at depth edges.

Prints top-1 part success and the no-grasp rate, and the requests that missed with the planner's reason.

    .venv/bin/python scripts/sensor_check.py --noise-mm 1.5 [--flying 0.03] [--edge-flying 0.5] \
        [--gripper wsg50] [--drop-flying-pixels]
"""

from __future__ import annotations

import numpy as np

from bench.arguments import check_parser, run_check
from bench.cases import test_cases, view_params
from bench.dataset import View, load_dataset
from bench.grasps import plan_view
from sim.camera import CameraModel

CAMERA = CameraModel()  # the dataset's: 640 x 480, f = 525 px


def silhouette(view: View) -> np.ndarray:
    """(N,) bool: the view's points whose pixel has an empty pixel among the 8 around it."""
    to_camera = np.linalg.inv(view.T_world_camera)
    local = view.points @ to_camera[:3, :3].T + to_camera[:3, 3]
    centre = [CAMERA.width / 2, CAMERA.height / 2]
    pixel = np.round(local[:, :2] / local[:, 2:3] * CAMERA.f + centre).astype(int)
    occupied = np.zeros((CAMERA.height + 2, CAMERA.width + 2), bool)
    occupied[pixel[:, 1] + 1, pixel[:, 0] + 1] = True
    edge = np.zeros(len(local), bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            edge |= ~occupied[pixel[:, 1] + 1 + di, pixel[:, 0] + 1 + dj]
    return edge


def spoiled(view: View, noise: float, flying: float, edge_flying: float, rng: np.random.Generator) -> View:
    """The view with ``noise`` metres more depth noise and its flying pixels (module docstring)."""
    ray = view.points - view.viewpoint
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    depth = rng.normal(0.0, noise, len(ray)) if noise else np.zeros(len(ray))
    spikes = rng.random(len(ray)) < flying
    depth[spikes] += rng.uniform(0.005, 0.05, int(spikes.sum()))
    mixed = silhouette(view) & (rng.random(len(ray)) < edge_flying) & ~spikes
    depth[mixed] += rng.uniform(0.005, 0.08, int(mixed.sum()))
    return View(view.object, view.name, view.index, view.points + depth[:, None] * ray, view.T_world_object,
                view.T_world_camera)


def main() -> None:
    parser = check_parser(__doc__)
    parser.add_argument("--noise-mm", type=float, default=0.0, help="more Gaussian depth noise (mm)")
    parser.add_argument("--flying", type=float, default=0.0, help="share of all points made spikes")
    parser.add_argument("--edge-flying", type=float, default=0.0, help="share of silhouette pixels mixed")
    parser.add_argument("--drop-flying-pixels", action="store_true",
                        help="plan with the request parameter drop_flying_pixels")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    rows, spoilt = [], []
    for case in test_cases(load_dataset(args.dataset)):
        view = spoiled(case.view, 1e-3 * args.noise_mm, args.flying, args.edge_flying, rng)
        spoilt.append(float(np.mean(np.linalg.norm(view.points - case.view.points, axis=1) > 0.005)))
        params = view_params(view, gripper=args.gripper, drop_flying_pixels=args.drop_flying_pixels)
        outcomes = plan_view(view, case.reference, case.tasks, params, np.asarray(case.obj.mesh.vertices),
                             case.obj.region)
        for task, outcome in outcomes.items():
            rows.append(outcome)
            if not outcome["top1"]:
                answer = (f"{outcome['n_grasps']} grasps, the best in the wrong part" if outcome["n_grasps"]
                          else f"no grasp ({outcome['reason_code']})")
                asks = ", asks to look again" if outcome["suggested_viewpoint"] else ""
                print(f"  {case.obj.name} {case.view.name} {task}: {answer}{asks}", flush=True)
    top1 = 100 * np.mean([r["top1"] for r in rows])
    none = 100 * np.mean([r["n_grasps"] == 0 for r in rows])
    dropping = ", lone points dropped" if args.drop_flying_pixels else ""
    print(f"+{args.noise_mm:g} mm noise, flying {args.flying:g}, edge flying {args.edge_flying:g}{dropping} "
          f"({100 * np.mean(spoilt):.1f} % of the points moved more than 5 mm), {args.gripper}: "
          f"top-1 {top1:.1f} %, no grasp {none:.1f} % ({len(rows)} requests)")


if __name__ == "__main__":
    run_check(main)
