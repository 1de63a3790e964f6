"""Accuracy gates for CI: metric thresholds per (scene, variant) checked against a results folder.

    schema_version = 1
    [[gate]]
    scene = "ci-arm"          # fnmatch pattern; "*" (the default) matches every scene
    variant = "css"           # fnmatch pattern, default "*"
    metric = "mpjpe_root_mm"  # a scalar of metrics.json (simbench.evaluation.evaluation.METRICS)
    max = 80.0                # and/or min = ...
    aggregate = "mean"        # over seeds: "mean" (default) or "worst"

Each rule is checked on every (scene, variant) group it matches, among the job folders and the
groups the suite declares (suite.json, written by `simbench run` at the results root). The gate
refuses to pass what it cannot see; a group fails, with one line saying which, when:

- it has fewer seeds than the suite declares (or the results folder has no suite.json, so the
  declared seeds are unknown): MISSING SEEDS;
- one of its jobs failed: JOB FAILED;
- the gated metric is null or not a finite number for some seed (undefined, e.g.
  flip_recovered_frac with no flip to recover from, or a NaN track): NO VALUE;
- its aggregate is past a threshold (strictly: a value equal to min or max passes): PAST THRESHOLD.

An oracle run (simbench.oracle: a variant fed ground-truth features, named 'css+oracle-flow') is
matched only by a variant pattern that names the oracle ('css+oracle-flow', '*+oracle-*'): its
accuracy is a diagnostic, never what a gate on 'css' or '*' vouches for.

A rule fails when it matches no group at all (an empty results folder never passes). Only the
declared seeds are aggregated; a job folder of a seed the suite no longer declares is ignored.
"""

from __future__ import annotations

import enum
import fnmatch
import math
from dataclasses import dataclass
from pathlib import Path

from simbench.evaluation.evaluation import METRICS
from simbench.oracle import TAG as ORACLE_TAG, is_oracle
from simbench.runner import SUITE_FILE, JobStatus, ResultRow, SuiteRecord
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
    MISSING_SEEDS = "missing seeds"
    NO_VALUE = "no value"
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
        if not isinstance(r, dict):
            raise InputError(path, where, "a [[gate]] table")
        if set(r) - _RULE_KEYS:
            raise InputError(path, f"{where}.{sorted(set(r) - _RULE_KEYS)[0]}", f"one of {', '.join(sorted(_RULE_KEYS))}")
        if not isinstance(r.get("metric"), str) or r["metric"] not in METRICS:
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


def _aggregate(values: list[float], rule: GateRule) -> tuple[float, bool]:
    """(the value shown, whether it is past a threshold). values: one finite number per seed."""
    if rule.aggregate == "mean":
        value = sum(values) / len(values)
        return value, _past(value, value, rule)
    # worst: the seed nearest to failing the rule, each bound checked on its own extreme
    lo, hi = min(values), max(values)
    if rule.min is not None and lo < rule.min:
        return lo, True
    return (hi if rule.max is not None else lo), _past(lo, hi, rule)


def _past(lo: float, hi: float, rule: GateRule) -> bool:
    """Strictly past a bound: a value equal to min or max passes."""
    return (rule.min is not None and lo < rule.min) or (rule.max is not None and hi > rule.max)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _seeds(seeds) -> str:
    return ", ".join(str(s) for s in seeds)


def _check_group(rule: GateRule, scene: str, variant: str, rows: list[ResultRow],
                 suite: SuiteRecord | None) -> GateCheck:
    def check(status: GateStatus, detail: str = "", value: float | None = None) -> GateCheck:
        return GateCheck(rule, scene, variant, value, len(rows), status, detail)

    if suite is None:
        return check(GateStatus.MISSING_SEEDS, f"the suite's declared seeds are unknown: no {SUITE_FILE} "
                                               "in the results folder (write it with `simbench run`)")
    rows = [r for r in rows if r.seed in suite.seeds]
    missing = [s for s in suite.seeds if s not in {r.seed for r in rows}]
    if missing:
        return check(GateStatus.MISSING_SEEDS, f"seed {_seeds(missing)} of the declared {_seeds(suite.seeds)} "
                                               "has no job folder")
    failed = [r for r in rows if r.status is not JobStatus.OK]
    if failed:
        return check(GateStatus.JOB_FAILED, f"seed {_seeds(r.seed for r in failed)}: {failed[0].error}")
    undefined = [r for r in rows if not _finite(r.metrics.get(rule.metric))]
    if undefined:
        shown = undefined[0].metrics.get(rule.metric)
        return check(GateStatus.NO_VALUE, f"seed {_seeds(r.seed for r in undefined)}: {rule.metric} is "
                                          f"{'null' if shown is None else repr(shown)}, not a finite number")
    value, past = _aggregate([float(r.metrics[rule.metric]) for r in rows], rule)
    return check(GateStatus.THRESHOLD if past else GateStatus.PASS, value=value)


def rule_matches(rule: GateRule, scene: str, variant: str) -> bool:
    """Whether `rule` gates the (scene, variant) group: fnmatch on both, except that an oracle run
    (simbench.oracle) is gated only by a variant pattern that names the oracle: its accuracy is a
    diagnostic, and 'css' or '*' must not pass on it."""
    return (fnmatch.fnmatchcase(scene, rule.scene) and fnmatch.fnmatchcase(variant, rule.variant)
            and (not is_oracle(variant) or ORACLE_TAG in rule.variant))


def check_gates(rules: tuple[GateRule, ...], rows: tuple[ResultRow, ...],
                suite: SuiteRecord | None) -> tuple[GateCheck, ...]:
    """Every rule on every (scene, variant) group it matches, in rule then group order.

    suite: what the results folder's suite.json declares (runner.read_suite_record); None (not
    recorded) fails every matched group, since missing seeds could not be seen.
    """
    groups: dict[tuple[str, str], list[ResultRow]] = {}
    if suite is not None:  # the declared groups only: folders of an older, larger suite are not gated
        groups = {(sc, v): [] for sc in suite.scenes for v in suite.variants}
    for r in rows:
        if suite is None or (r.scene, r.variant) in groups:
            groups.setdefault((r.scene, r.variant), []).append(r)
    checks = []
    for rule in rules:
        matched = [k for k in sorted(groups) if rule_matches(rule, *k)]
        if not matched:
            checks.append(GateCheck(rule, rule.scene, rule.variant, None, 0, GateStatus.NO_RESULTS))
        checks.extend(_check_group(rule, s, v, groups[(s, v)], suite) for s, v in matched)
    return tuple(checks)


def format_check(c: GateCheck) -> str:
    """One line: scene, variant, metric, value vs threshold, verdict."""
    bound = " ".join(f"{k} {v:g}" for k, v in (("min", c.rule.min), ("max", c.rule.max)) if v is not None)
    value = "n/a" if c.value is None else f"{c.value:.4g}"
    detail = f" ({c.detail})" if c.detail else ""
    return (f"{c.status.value.upper():15s} {c.scene:18s} {c.variant:14s} {c.rule.metric:22s} "
            f"{c.rule.aggregate}={value} [{bound}] n={c.n}{detail}")
