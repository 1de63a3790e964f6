#!/usr/bin/env bash
# The test command: set up, then run every tier (unit, render, slow). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=egl
.venv/bin/python -m pytest -q "$@"
