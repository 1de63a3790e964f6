#!/usr/bin/env bash
# The test command: set up, run every test tier (unit, render, slow), then the CI accuracy suite
# (the built-in suite ci: simbench/data/suites/ci.toml) and its gates (simbench/data/gates/ci.toml).
# Extra arguments go to pytest and skip the suite, e.g. `bash scripts/test.sh -m "not slow"` for the fast tiers only.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=egl
.venv/bin/python -m pytest -q "$@"
if [ $# -eq 0 ]; then
  # A fresh folder each time: the runner resumes finished jobs, which must not survive a code change.
  results=$(mktemp -d)
  trap 'rm -rf "$results"' EXIT
  .venv/bin/simbench run ci --results "$results" --sequences "$results/sequences" --workers 2
  .venv/bin/simbench gate "$results/ci" --gates ci --all
fi
