"""The CLI's front door stays light: building the parser, `--help` and `simbench list` import none
of the heavy layers (numpy and what sits on it: compiled kernels, plotting, vision, renderer,
physics, Ray). Each command imports those in the function that runs it. Checked in a fresh
interpreter, so what this test process has already imported does not hide an import."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numpy", "numba", "scipy", "matplotlib", "cv2", "pyrender", "mujoco", "ray")

_PROBE = """
import contextlib, io, json, sys
import simbench.cli
parser = simbench.cli.build_parser()
{action}
print(json.dumps(sorted(m.split(".")[0] for m in sys.modules)))
"""


def _top_level_modules_after(action: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(action=action)], check=True,
                         capture_output=True, text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_building_the_parser_imports_no_heavy_layer():
    assert _top_level_modules_after("") & set(HEAVY) == set()


def test_list_and_help_import_no_heavy_layer():
    action = ("with contextlib.redirect_stdout(io.StringIO()):\n"
              "    assert simbench.cli.main(['list']) == 0\n"
              "    try:\n"
              "        parser.parse_args(['track', '--help'])\n"
              "    except SystemExit:\n"
              "        pass")
    assert _top_level_modules_after(action) & set(HEAVY) == set()


def test_the_probe_sees_an_import():
    # The check above can fail: a command that does import the numeric stack shows up.
    assert "numpy" in _top_level_modules_after("import simbench.atomic")
