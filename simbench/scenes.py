"""The built-in scenes: the TOML files in simbench/data/scenes/ (package data), by name.

`load_scene` accepts a built-in name or a path to a .toml file, so every command that takes a
scene takes either.
"""

from __future__ import annotations

from pathlib import Path

from simbench.data import builtin_names, builtin_path, resolve
from simbench.scene import SceneSpec, load_scene_file


def scene_names() -> tuple[str, ...]:
    """Names of the built-in scenes, sorted."""
    return builtin_names("scenes")


def scene_path(name: str) -> Path:
    return builtin_path("scenes", name)


def load_scene(name_or_path: str | Path) -> SceneSpec:
    """A built-in scene by name, or the scene file at a path (InputError if neither or if invalid)."""
    return load_scene_file(resolve("scenes", name_or_path, "scene"))
