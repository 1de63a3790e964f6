"""Benchmark targets of `simbench bench TARGET`: a registry of measurement modules.

A target is a module `simbench.benchmarks.<name>` that defines

    DESCRIPTION: str       one line, printed by `simbench bench` before it measures
    RESULTS_FILE: str      where its report goes, relative to the working directory
                           (e.g. "results/bench_generate.md")
    run(repeats: int) -> str
                           measure (each timing repeated `repeats` times, medians reported) and
                           return the report as Markdown: a short header and a table

Benchmarks print medians and ratios; tests never assert wall-clock times.
"""

from __future__ import annotations

import importlib
from types import ModuleType

TARGETS: dict[str, str] = {
    "accuracy": "simbench.benchmarks.accuracy",
    "ci-spread": "simbench.benchmarks.ci_spread",
    "drift": "simbench.benchmarks.drift",
    "init": "simbench.benchmarks.init",
    "fit": "simbench.benchmarks.fit",
    "flips": "simbench.benchmarks.flips",
    "flow": "simbench.benchmarks.flow",
    "flow-checks": "simbench.benchmarks.flow_checks",
    "flow-oracle": "simbench.benchmarks.flow_oracle",
    "generate": "simbench.benchmarks.generate",
    "history": "simbench.benchmarks.history",
    "subject": "simbench.benchmarks.subject",
    "texture": "simbench.benchmarks.texture",
    "track": "simbench.benchmarks.track",
    "tracker": "simbench.benchmarks.tracker",
}


def load_target(name: str) -> ModuleType:
    """The module of target `name` (KeyError if unknown)."""
    return importlib.import_module(TARGETS[name])
