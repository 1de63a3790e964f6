"""The built-in scenes: the TOML files in scenes/ at the repository root, by name.

`load_scene` accepts a built-in name or a path to a .toml file, so every command that takes a
scene takes either.
"""

from __future__ import annotations

from pathlib import Path

import simbench
from simbench.scene import SceneSpec, load_scene_file
from tracker.errors import InputError

SCENES_DIR = Path(simbench.__file__).resolve().parents[1] / "scenes"


def scene_names() -> tuple[str, ...]:
    """Names of the built-in scenes, sorted."""
    return tuple(sorted(p.stem for p in SCENES_DIR.glob("*.toml")))


def scene_path(name: str) -> Path:
    return SCENES_DIR / f"{name}.toml"


def load_scene(name_or_path: str | Path) -> SceneSpec:
    """A built-in scene by name, or the scene file at a path (InputError if neither or if invalid)."""
    text = str(name_or_path)
    if text in scene_names():
        return load_scene_file(scene_path(text))
    path = Path(text)
    if path.suffix == ".toml" or path.exists():
        return load_scene_file(path)
    raise InputError(text, "scene", f"a built-in scene ({', '.join(scene_names())}) or a path to a .toml file")
