#!/usr/bin/env bash
# The main job: set up, then run the whole pipeline that exists on a built-in scene.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=egl
out=${1:-runs/demo}
.venv/bin/simbench generate body-pivot-clutter --out "$out/seq" --seed 3 --force
.venv/bin/simbench preview "$out/seq"
echo "demo: sequence in $out/seq, preview in $out/seq/preview"
