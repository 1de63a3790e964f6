"""Accuracy gates for CI: metric thresholds per (scene, variant) checked against a results folder.

    schema_version = 1
    [[gate]]
    scene = "ci-arm"          # fnmatch pattern; "*" (the default) matches every scene
    variant = "css"           # fnmatch pattern, default "*"
    metric = "mpjpe_root_mm"  # a scalar of metrics.json (simbench.evaluation.METRICS)
    max = 80.0                # and/or min = ...
    aggregate = "mean"        # over seeds: "mean" (default) or "worst"

Each rule is checked on every (scene, variant) group it matches. A group fails when its value is
past a threshold, when one of its jobs failed, and a rule fails when it matches no results at all
(an empty results folder never passes). A metric that is undefined for every seed (None, e.g.
flip_recovered_frac with no flip to recover from) passes and is shown as n/a.
"""

from __future__ import annotations

import enum
import fnmatch
import math
from dataclasses import dataclass
from pathlib import Path

from simbench.evaluation import METRICS
from simbench.runner import JobStatus, ResultRow
from tracker.errors import InputError
from tracker.tomlfile import read_toml

SCHEMA_VERSION = 1
AGGREGATES = ("mean", "worst")
_RULE_KEYS = {"scene", "variant", "metric", "min", "max", "aggregate"}


@dataclass(frozen=True)
class GateRule:
    """One threshold: metric of the (scene, variant) groups matching the patterns, within [min, max]."""

    scene: str
    variant: str
    metric: str
    min: float | None
    max: float | None
    aggregate: str


class GateStatus(str, enum.Enum):
    PASS = "pass"
    THRESHOLD = "past threshold"
    JOB_FAILED = "job failed"
    NO_RESULTS = "no results"


@dataclass(frozen=True)
class GateCheck:
    """A rule applied to one (scene, variant) group. value: aggregated over `n` seeds (None: n/a)."""

    rule: GateRule
    scene: str
    variant: str
    value: float | None
    n: int
    status: GateStatus
    detail: str = ""

    @property
    def passed(self) -> bool:
        return self.status is GateStatus.PASS


def load_gates(path: str | Path) -> tuple[GateRule, ...]:
    """Read and validate a gates TOML file."""
    path = Path(path)
    data = read_toml(path, "gates TOML file")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise InputError(path, "schema_version", f"{SCHEMA_VERSION}, got {data.get('schema_version')!r}")
    if set(data) - {"schema_version", "gate"}:
        raise InputError(path, sorted(set(data) - {"schema_version", "gate"})[0], "only schema_version and [[gate]]")
    rules = data.get("gate")
    if not (isinstance(rules, list) and rules):
        raise InputError(path, "gate", "one or more [[gate]] tables")
    out = []
    for i, r in enumerate(rules):
        where = f"gate[{i}]"
        if set(r) - _RULE_KEYS:
            raise InputError(path, f"{where}.{sorted(set(r) - _RULE_KEYS)[0]}", f"one of {', '.join(sorted(_RULE_KEYS))}")
        if r.get("metric") not in METRICS:
            raise InputError(path, f"{where}.metric", f"one of {', '.join(METRICS)}; got {r.get('metric')!r}")
        for k in ("scene", "variant"):
            if not isinstance(r.get(k, "*"), str):
                raise InputError(path, f"{where}.{k}", "a name or fnmatch pattern (string)")
        bounds = {}
        for k in ("min", "max"):
            v = r.get(k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise InputError(path, f"{where}.{k}", "a finite number")
            bounds[k] = None if v is None else float(v)
        if bounds["min"] is None and bounds["max"] is None:
            raise InputError(path, where, "a min or max threshold (or both)")
        agg = r.get("aggregate", "mean")
        if agg not in AGGREGATES:
            raise InputError(path, f"{where}.aggregate", f"one of {', '.join(AGGREGATES)}")
        out.append(GateRule(r.get("scene", "*"), r.get("variant", "*"), r["metric"], bounds["min"], bounds["max"], agg))
    return tuple(out)


def _aggregate(values: list[float], rule: GateRule) -> float | None:
    if not values:
        return None
    if rule.aggregate == "mean":
        return sum(values) / len(values)
    # worst: the seed nearest to failing the rule (max for upper bounds, min for lower ones)
    return max(values) if rule.max is not None else min(values)


def _check_group(rule: GateRule, scene: str, variant: str, rows: list[ResultRow]) -> GateCheck:
    failed = [r for r in rows if r.status is not JobStatus.OK]
    if failed:
        seeds = ", ".join(str(r.seed) for r in failed)
        return GateCheck(rule, scene, variant, None, len(rows), GateStatus.JOB_FAILED,
                         f"seed {seeds}: {failed[0].error}")
    values = [float(r.metrics[rule.metric]) for r in rows if r.metrics.get(rule.metric) is not None]
    value = _aggregate(values, rule)
    too_low = value is not None and rule.min is not None and value < rule.min
    too_high = value is not None and rule.max is not None and value > rule.max
    if too_low or too_high:
        return GateCheck(rule, scene, variant, value, len(rows), GateStatus.THRESHOLD)
    return GateCheck(rule, scene, variant, value, len(rows), GateStatus.PASS)


def check_gates(rules: tuple[GateRule, ...], rows: tuple[ResultRow, ...]) -> tuple[GateCheck, ...]:
    """Every rule on every (scene, variant) group it matches, in rule then group order."""
    groups: dict[tuple[str, str], list[ResultRow]] = {}
    for r in rows:
        groups.setdefault((r.scene, r.variant), []).append(r)
    checks = []
    for rule in rules:
        matched = [k for k in sorted(groups)
                   if fnmatch.fnmatchcase(k[0], rule.scene) and fnmatch.fnmatchcase(k[1], rule.variant)]
        if not matched:
            checks.append(GateCheck(rule, rule.scene, rule.variant, None, 0, GateStatus.NO_RESULTS))
        checks.extend(_check_group(rule, s, v, groups[(s, v)]) for s, v in matched)
    return tuple(checks)


def format_check(c: GateCheck) -> str:
    """One line: scene, variant, metric, value vs threshold, verdict."""
    bound = " ".join(f"{k} {v:g}" for k, v in (("min", c.rule.min), ("max", c.rule.max)) if v is not None)
    value = "n/a" if c.value is None else f"{c.value:.4g}"
    detail = f" ({c.detail})" if c.detail else ""
    return (f"{c.status.value.upper():15s} {c.scene:18s} {c.variant:14s} {c.rule.metric:22s} "
            f"{c.rule.aggregate}={value} [{bound}] n={c.n}{detail}")
