"""Shared test configuration: off-screen GL through EGL (Mesa llvmpipe on CPU-only machines)."""

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
