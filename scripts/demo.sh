#!/usr/bin/env bash
# The main job: set up, generate a built-in scene, track it with CSS and two baselines, score the
# tracks against the ground truth and write a report with plots (the built-in suite demo:
# simbench/data/suites/demo.toml).
# Usage: bash scripts/demo.sh [OUT]   (default OUT: runs/demo; a rerun skips finished jobs)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=egl
out=${1:-runs/demo}
# Generates the ci-body sequences (cached in runs/sequences), tracks and scores each (scene, seed, variant).
.venv/bin/simbench run demo --results "$out"
# summary.md / summary.csv and plots/: error over time, per-limb depth flips, frames with the skeletons.
.venv/bin/simbench report "$out/demo"
echo
echo "demo: open $out/demo/summary.md first (tables), then the plots in $out/demo/plots/:"
ls "$out/demo/plots" | sed "s|^|  $out/demo/plots/|"
