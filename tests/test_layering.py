"""The dependency direction of DESIGN.md: tracker imports nothing from simbench."""

import ast
from pathlib import Path

import tracker

TRACKER = Path(tracker.__file__).parent


def test_no_tracker_module_imports_simbench():
    offenders = []
    for path in sorted(TRACKER.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.name}: {n}" for n in names if n == "simbench" or n.startswith("simbench.")]
    assert not offenders, offenders
