"""How close is the camera position that the pipeline estimates for a view sent without it
(pipeline.viewpoint) to the camera that took the view? For every view of the dataset: the angle between the
directions from the cleaned cloud's centre to the estimate and to the true camera, both distances, and the
estimate's seconds; then the median, 90th percentile and largest angle and the median seconds.

    .venv/bin/python scripts/viewpoint_check.py [--dataset data/dataset]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench.dataset import DEFAULT_DATASET, load_dataset
from pipeline.cloud import Cloud
from pipeline.cloud_clean import clean_cloud
from pipeline.viewpoint import estimate_viewpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    args = parser.parse_args()
    angles, seconds = [], []
    for obj in load_dataset(args.dataset):
        for view in obj.views():
            plane = view.support_plane
            points = clean_cloud(Cloud(view.points), 600, None, plane).points
            start = time.perf_counter()
            camera = estimate_viewpoint(points, plane)
            seconds.append(time.perf_counter() - start)
            centre = points.mean(axis=0)
            estimated, true = camera - centre, view.viewpoint - centre
            cosine = estimated @ true / np.linalg.norm(estimated) / np.linalg.norm(true)
            angles.append(float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))))
            distances = f"{np.linalg.norm(estimated):.2f} m (camera {np.linalg.norm(true):.2f} m)"
            print(f"{obj.name:28s} view {view.index}: {angles[-1]:5.1f} deg off, {distances}, "
                  f"{seconds[-1]:.2f} s", flush=True)
    print(f"{len(angles)} views: direction off by median {np.median(angles):.1f} deg, p90 "
          f"{np.percentile(angles, 90):.1f}, max {max(angles):.1f}; median {np.median(seconds):.2f} s")


if __name__ == "__main__":
    main()
