"""The built-in scenes: the TOML files in scenes/ at the top of the checkout, by name.

simbench/data/scenes is a link to that folder, so they ship as package data and an installed wheel
has them too (as copies).

`load_scene` accepts a built-in name or a path to a .toml file, so every command that takes a
scene takes either. Names and summaries import nothing beyond the standard library (the scene
validator, simbench.generation.scene, with numpy, MuJoCo and SciPy, is imported by load_scene), so
`simbench list` starts at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from simbench.data import builtin_names, builtin_path, resolve
from simbench.generation.scene_tables import REQUIRED, Section, SequenceSpec, parse_sequence
from tracker.skeleton import SKELETONS
from tracker.tomlfile import read_toml

if TYPE_CHECKING:
    from simbench.generation.scene import SceneSpec


@dataclass(frozen=True)
class SceneSummary:
    """What `simbench list` shows of a scene: its description, body model and [sequence]."""

    name: str
    description: str
    model: str
    sequence: SequenceSpec


def scene_names() -> tuple[str, ...]:
    """Names of the built-in scenes, sorted."""
    return builtin_names("scenes")


def scene_path(name: str) -> Path:
    return builtin_path("scenes", name)


def load_scene(name_or_path: str | Path) -> SceneSpec:
    """A built-in scene by name, or the scene file at a path (InputError if neither or if invalid)."""
    from simbench.generation.scene import load_scene_file

    return load_scene_file(resolve("scenes", name_or_path, "scene"))


def scene_summary(name: str) -> SceneSummary:
    """The summary of built-in scene `name`, read as load_scene reads those tables; the rest of
    the file is not checked here (every built-in scene passes load_scene: tests/test_scene.py)."""
    path = scene_path(name)
    data, source = read_toml(path, "scene .toml file"), str(path)
    model = Section(data.get("subject", {}), source, "subject").choice("model", REQUIRED, tuple(SKELETONS))
    sequence = parse_sequence(Section(data.get("sequence", {}), source, "sequence"))
    return SceneSummary(name, data.get("description", ""), model, sequence)
