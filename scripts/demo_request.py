"""One demo grasp request through the API, as a robot would send it: a partial view of the bleach bottle, task
``pour``, class reference picked by category. Prints the top grasps."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from client import TigraspClient

DATASET = Path(__file__).resolve().parent.parent / "data" / "dataset"
VIEW = DATASET / "clouds" / "ycb_021_bleach_cleanser__view0.npz"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--api", required=True)
    parser.add_argument("--key", required=True)
    args = parser.parse_args()
    with np.load(VIEW) as view:
        points, camera = view["points"], view["T_world_camera"]
    with TigraspClient(args.api, args.key, timeout=120.0) as api:
        result = api.plan(points, task="pour", category="bottle", frame_id="world",
                          params={"support_plane": [0, 0, 1, 0], "viewpoint": camera[:3, 3].tolist()})
    print(f"demo grasp request (bleach bottle, task 'pour', {len(points)} points): "
          f"{len(result.grasps)} grasps from reference object {result.reference_object_id}")
    for grasp in result.grasps[:5]:
        x, y, z = grasp.position
        ax, ay, az = grasp.approach
        print(f"  #{grasp.rank}  score {grasp.score:.3f}  task value {grasp.task_value:.2f}  "
              f"centre ({x:+.3f}, {y:+.3f}, {z:+.3f}) m  width {1000 * grasp.width:.0f} mm  "
              f"approach ({ax:+.2f}, {ay:+.2f}, {az:+.2f})")


if __name__ == "__main__":
    main()
