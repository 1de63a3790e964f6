"""Benchmark suites: a TOML file naming scenes x seeds x tracker variants, turned into typed jobs.

    schema_version = 1
    name = "ci"                       # optional, defaults to the file's stem: results/<name>/
    description = "..."
    scenes = ["ci-arm", "my.toml"]    # built-in scene names (simbench list) or scene files (.toml,
                                      # relative to this suite file): such a scene's results and
                                      # sequences are keyed by its name and its spec's hash
    seeds = [0, 1]
    variants = ["css", "ss"]          # tracker variants (tracker.variants); "css+oracle-flow": an
                                      # oracle run of css (simbench.oracle, diagnostics)
    [eval]                            # optional: simbench.evaluation.evaluation.EvalConfig fields
    recover_window = 10
    [overrides.css]                   # optional: per-variant tracker config overrides
    ...

Every problem (unknown scene or variant, unknown key, wrong type) is an InputError naming the suite
file and the field, raised before anything runs or is written.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Collection, Mapping

from simbench.evaluation.evaluation import EvalConfig
from simbench.layout import job_key, scene_key
from simbench.oracle import is_oracle, split_oracle
from simbench.generation.spec_hash import real_scene_hash
from tracker.errors import InputError
from tracker.tomlfile import read_toml

SCHEMA_VERSION = 1
_KEYS = {"schema_version", "name", "description", "scenes", "seeds", "variants", "eval", "overrides"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Job:
    """One benchmark job: track `variant` on the sequence generated from (`scene`, `seed`).

    A scene from a file has its `source` (absolute path) and `spec_hash` (simbench.generation.spec_hash.real_scene_hash);
    a built-in scene has neither."""

    scene: str
    seed: int
    variant: str
    source: str = ""
    spec_hash: str = ""

    @property
    def scene_key(self) -> str:
        """The scene's folder name (simbench.layout.scene_key)."""
        return scene_key(self.scene, self.spec_hash)

    @property
    def scene_ref(self) -> str:
        """What loads the scene: its file, or its built-in name."""
        return self.source or self.scene

    @property
    def key(self) -> str:
        """Its results folder relative to the suite's: <scene key>/seed-<n>/<variant>."""
        return job_key(self.scene_key, self.seed, self.variant)


@dataclass(frozen=True)
class SuiteSpec:
    """A validated suite. overrides: variant -> tracker config overrides (only for listed variants)."""

    name: str
    path: Path
    description: str
    scenes: tuple[str, ...]
    seeds: tuple[int, ...]
    variants: tuple[str, ...]
    eval: EvalConfig
    overrides: Mapping[str, Mapping]
    scene_files: Mapping[str, tuple[str, str]] = field(default_factory=lambda: MappingProxyType({}))
    """Scenes given as files: name -> (absolute path, spec hash)."""

    def jobs(self) -> tuple[Job, ...]:
        """Every (scene, seed, variant) job, scenes outermost."""
        return tuple(Job(sc, sd, v, *self.scene_files.get(sc, ("", "")))
                     for sc in self.scenes for sd in self.seeds for v in self.variants)


def _scene_files(data: dict, path: Path) -> tuple[list, dict[str, tuple[str, str]]]:
    """The suite's scene list with scene files replaced by their names, and those files' (path, hash)."""
    from simbench.generation.scenes import load_scene

    value = data.get("scenes")
    if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
        raise InputError(path, "scenes", "a non-empty list of built-in scene names or .toml scene files")
    names, files = [], {}
    for v in value:
        if not v.endswith(".toml"):
            names.append(v)
            continue
        file = (path.parent / v).resolve()
        try:
            spec = load_scene(file)
        except InputError as exc:
            raise InputError(path, "scenes", f"scene files that load; {v}: {exc}") from None
        if spec.name in files:
            raise InputError(path, "scenes", f"scene files with different names (file stems); {spec.name} twice")
        names.append(spec.name)
        files[spec.name] = (str(file), real_scene_hash(str(file)))
    return names, files


def _names(data: dict, path: Path, key: str, known: Collection[str]) -> tuple[str, ...]:
    value = data.get(key)
    if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
        raise InputError(path, key, "a non-empty list of names")
    for v in value:
        if key == "variants" and is_oracle(v):
            try:
                v = split_oracle(v)[0]  # an oracle run of a known variant (simbench.oracle)
            except InputError as exc:
                raise InputError(path, key, exc.allowed) from None
        if v not in known:
            raise InputError(path, key, f"one of {', '.join(sorted(known))}; got unknown {v!r}")
    if len(set(value)) != len(value):
        raise InputError(path, key, "names without repeats")
    return tuple(value)


def _eval_config(table, path: Path) -> EvalConfig:
    if not isinstance(table, dict):
        raise InputError(path, "eval", "a table of EvalConfig fields")
    defaults = EvalConfig()
    kinds = {f.name: type(getattr(defaults, f.name)) for f in fields(EvalConfig)}
    for k, v in table.items():
        if k not in kinds:
            raise InputError(path, f"eval.{k}", f"one of {', '.join(kinds)}")
        allowed = (int,) if kinds[k] is int else (int, float)
        if isinstance(v, bool) or not isinstance(v, allowed) or not (0 <= v < math.inf):  # NaN, inf: refused
            raise InputError(path, f"eval.{k}", f"a finite non-negative {kinds[k].__name__}, got {v!r}")
    return EvalConfig(**{k: kinds[k](v) for k, v in table.items()})


def _registry_scenes() -> Collection[str]:
    from simbench.generation.scenes import scene_names
    return tuple(scene_names())


def _registry_variants() -> Collection[str]:
    from tracker.variants import variant_names
    return tuple(variant_names())


def _check_variant_overrides(name: str, overrides: Mapping) -> None:
    from tracker.variants import load_variant
    load_variant(split_oracle(name)[0], dict(overrides), overrides_source="overrides")


def load_suite(path: str | Path, *, scenes: Collection[str] | None = None,
               variants: Collection[str] | None = None,
               check_overrides: Callable[[str, Mapping], None] | None = None) -> SuiteSpec:
    """Read and validate the suite file `path`.

    `scenes` / `variants` are the known names (default: the scene and variant registries);
    `check_overrides(variant, overrides)` raises InputError for a bad override (default: building
    the variant with tracker.variants.load_variant).
    """
    path = Path(path)
    data = read_toml(path, "suite TOML file")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise InputError(path, unknown[0], f"one of {', '.join(sorted(_KEYS))}")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise InputError(path, "schema_version", f"{SCHEMA_VERSION}, got {data.get('schema_version')!r}")
    name = data.get("name", path.stem)
    if not (isinstance(name, str) and _NAME.match(name)):
        raise InputError(path, "name", "letters, digits, '_', '.', '-' (it names the results folder)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(path, "description", "a string")
    scene_entries, scene_files = _scene_files(data, path)
    known_scenes = set(_registry_scenes() if scenes is None else scenes) | set(scene_files)
    scene_list = _names({"scenes": scene_entries}, path, "scenes", known_scenes)
    variant_list = _names(data, path, "variants", _registry_variants() if variants is None else variants)
    seeds = data.get("seeds")
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool)
                                                       and s >= 0 for s in seeds)):
        raise InputError(path, "seeds", "a non-empty list of non-negative integers")
    if len(set(seeds)) != len(seeds):
        raise InputError(path, "seeds", "integers without repeats")
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise InputError(path, "overrides", "a table of per-variant tables")
    check = _check_variant_overrides if check_overrides is None else check_overrides
    for v, table in overrides.items():
        if v not in variant_list:
            raise InputError(path, f"overrides.{v}", f"a variant of this suite ({', '.join(variant_list)})")
        if not isinstance(table, dict):
            raise InputError(path, f"overrides.{v}", "a table of tracker config overrides")
        try:
            check(v, table)
        except InputError as exc:
            raise InputError(path, f"overrides.{v}.{exc.field}", exc.allowed) from None
    return SuiteSpec(name, path, description, scene_list, tuple(seeds), variant_list,
                     _eval_config(data.get("eval", {}), path),
                     MappingProxyType({v: MappingProxyType(dict(t)) for v, t in overrides.items()}),
                     MappingProxyType(scene_files))
