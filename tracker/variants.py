"""The variant registry: named tracker configurations, one TOML file each under tracker/variants/.

A variant fixes the search algorithm and every setting that distinguishes it: the objective (robust
potential, joint limits, interpenetration: tracker.objective.ObjectiveConfig), the algorithm's
settings (tracker.search), the dynamics and the evaluation budget. Files look like

    description = "one line"
    algorithm = "css"            # a key of tracker.search.ALGORITHMS
    [objective]                  # fields of ObjectiveConfig
    [search]                     # fields of the algorithm's settings dataclass
    [dynamics]                   # fields of DynamicsConfig
    [budget]                     # fields of BudgetConfig

Overrides (a --config TOML, or a dict) have the same tables and replace single keys. Every key is
checked against its dataclass: unknown keys, wrong types and out-of-range values are InputErrors
naming the file, the key and what is allowed. The resolved config is frozen and serialises to JSON.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tracker.errors import InputError
from tracker.tomlfile import read_toml
from tracker.objective import ObjectiveConfig
from tracker.problem import TrackingProblem
from tracker.search import ALGORITHMS
from tracker.search.base import BudgetConfig, DynamicsConfig, Tracker

VARIANTS_DIR = Path(__file__).parent / "variants"
TABLES = ("objective", "search", "dynamics", "budget")


@dataclass(frozen=True)
class VariantConfig:
    """A fully resolved variant: name, algorithm, and one frozen settings object per table."""

    name: str
    description: str
    algorithm: str
    objective: ObjectiveConfig
    search: Any
    dynamics: DynamicsConfig
    budget: BudgetConfig

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (the same tables as the TOML files, every key resolved)."""
        return {"name": self.name, "description": self.description, "algorithm": self.algorithm,
                **{t: _plain(dataclasses.asdict(getattr(self, t))) for t in TABLES}}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def variant_names() -> tuple[str, ...]:
    """Names of the built-in variants (the TOML files under tracker/variants/), sorted."""
    return tuple(sorted(p.stem for p in VARIANTS_DIR.glob("*.toml")))


def load_variant(name: str, overrides: Mapping | None = None, *, overrides_source: str | Path = "overrides"
                 ) -> VariantConfig:
    """The variant `name` resolved from its TOML plus `overrides` (same tables, single keys replaced).

    `overrides_source` names the overrides in error messages (the --config file).
    """
    if name not in variant_names():
        raise InputError("--variant", "variant", f"one of {', '.join(variant_names())}; got {name!r}")
    path = VARIANTS_DIR / f"{name}.toml"
    base = read_toml(path)
    for key in base:
        if key not in ("description", "algorithm", *TABLES):
            raise InputError(path, key, f"one of description, algorithm, {', '.join(TABLES)}")
    algorithm = base.get("algorithm")
    if algorithm not in ALGORITHMS:
        raise InputError(path, "algorithm", f"one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    description = base.get("description")
    if not isinstance(description, str):
        raise InputError(path, "description", "a one-line string")
    overrides = dict(overrides or {})
    for key, value in overrides.items():
        if key not in TABLES:
            raise InputError(overrides_source, key, f"one of the tables {', '.join(TABLES)}")
        if not isinstance(value, Mapping):
            raise InputError(overrides_source, key, "a table of keys")
    search_cls = ALGORITHMS[algorithm].settings
    classes = {"objective": ObjectiveConfig, "search": search_cls, "dynamics": DynamicsConfig,
               "budget": BudgetConfig}
    resolved = {}
    for table, cls in classes.items():
        obj = _build(cls, base.get(table, {}), path, table)
        resolved[table] = _build(cls, overrides.get(table, {}), overrides_source, table, start=obj)
    return VariantConfig(name, description, algorithm, **resolved)


def _build(cls, values: Mapping, source, table: str, start=None):
    """`start` (or the defaults of `cls`) with `values` applied; the settings class checks them
    (tracker.settings), and an error names the key as `table.key` in `source`."""
    if not isinstance(values, Mapping):
        raise InputError(source, table, "a table of keys")
    fields = [f.name for f in dataclasses.fields(cls)]
    for key in values:
        if key not in fields:
            raise InputError(source, f"{table}.{key}", f"one of {', '.join(fields)}")
    try:
        return dataclasses.replace(start if start is not None else cls(), **values)
    except InputError as exc:
        raise InputError(source, f"{table}.{exc.field}", exc.allowed) from None


def build_tracker(config: VariantConfig, problem: TrackingProblem, rng: np.random.Generator) -> Tracker:
    """The variant's tracker over `problem`, which must have been built with config.objective: a
    normal run builds both together (simbench.track_output.variant_tracker); a problem derived from
    that one (with_initial_state, from_frame) keeps its objective."""
    tracker_cls = ALGORITHMS[config.algorithm].tracker
    return tracker_cls(problem, config.search, config.dynamics, config.budget, rng)
