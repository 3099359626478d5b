#!/usr/bin/env bash
# `make run`: reconstruct a demo object's partial view and report where the mesh went.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p var/demo
.venv/bin/tigrasp reconstruct --cloud data/dataset/clouds/ycb_006_mustard_bottle__view0.npz \
  --support-plane 0 0 1 0 --out var/demo/reconstruction.ply
