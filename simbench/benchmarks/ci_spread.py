"""`simbench bench ci-spread`: how much the CI suite's gated metrics move across CPUs, beside how much
they move across seeds -> results/ci_spread.md. The gates (simbench/data/gates/ci.toml) are set from it.

Tracks are bit-identical for a seed on one machine but not across CPUs: numba compiles for the host
CPU and OpenCV dispatches on CPU features, and the tracker's outcome per seed is chaotic, so a last
bit can move a seed's track by many millimetres. Without another machine, the CI suite (simbench/data/suites/ci.toml)
is run under emulated other CPUs, each in fresh processes with an empty numba cache:

- native: as on this machine;
- numba-generic: NUMBA_CPU_NAME=generic (numba's code for a baseline x86-64, no host features);
- numba-haswell: NUMBA_CPU_NAME=haswell (AVX2 without AVX-512, a common CI machine);
- cv-unoptimized: OpenCV's optimized (SIMD-dispatched) code paths off (cv2.setUseOptimized(False),
  set in every process through a sitecustomize module).

Reported per gated (scene, variant, metric): the mean and standard deviation over the suite's seeds
of each setting, the standard error of the mean, and the largest shift of the mean between settings.
A gate holds on other machines when its threshold lies beyond every setting's mean by a margin of
at least three standard errors (thresholds and their numbers are written in simbench/data/gates/ci.toml).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DESCRIPTION = "CI suite's gated metrics across emulated CPUs (numba targets, OpenCV unoptimized) and seeds"
RESULTS_FILE = "results/ci_spread.md"
SUITE = "ci"   # built-in names (simbench.data)
GATES = "ci"
# Per setting: the environment it sets, and whether OpenCV's optimized paths are switched off.
SETTINGS: dict[str, tuple[dict[str, str], bool]] = {
    "native": ({}, False),
    "numba-generic": ({"NUMBA_CPU_NAME": "generic"}, False),
    "numba-haswell": ({"NUMBA_CPU_NAME": "haswell"}, False),
    "cv-unoptimized": ({}, True),
}
_SITECUSTOMIZE = "import cv2\ncv2.setUseOptimized(False)\n"


def _describe(env: dict[str, str], cv_unoptimized: bool) -> str:
    parts = [f"{k}={v}" for k, v in env.items()] + (["cv2.setUseOptimized(False)"] if cv_unoptimized else [])
    return ", ".join(parts) or "as is"


def _run_suite(root: Path, suite: Path, results: Path, setting: tuple[dict[str, str], bool], tmp: Path) -> None:
    """`simbench run` of `suite` into `results` in fresh processes under `setting`."""
    extra, cv_unoptimized = setting
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(extra)
    env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")  # compiled for this setting, not reused
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    if cv_unoptimized:
        site = tmp / "site"
        site.mkdir(exist_ok=True)
        (site / "sitecustomize.py").write_text(_SITECUSTOMIZE)
        env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = [sys.executable, "-m", "simbench.cli", "run", str(suite), "--results", str(results),
           "--sequences", str(tmp.parent / "sequences"), "--workers", "2"]
    subprocess.run(cmd, cwd=root, env=env, check=True, stdout=subprocess.DEVNULL)


def measure(root: Path, suite_file: Path, gates_file: Path) -> dict[str, dict[tuple[str, str, str], np.ndarray]]:
    """Per setting, per gated (scene, variant, metric): the (seeds,) values."""
    from simbench.studies.gate import load_gates, rule_matches
    from simbench.runner import load_results
    from simbench.suite import load_suite

    suite = load_suite(suite_file)
    rules = load_gates(gates_file)
    out: dict[str, dict[tuple[str, str, str], np.ndarray]] = {}
    with tempfile.TemporaryDirectory(prefix="ci-spread-") as tmp:
        for name, setting in SETTINGS.items():
            work = Path(tmp) / name
            work.mkdir()
            _run_suite(root, suite_file, work / "results", setting, work)
            rows = load_results(work / "results" / suite.name)
            values: dict[tuple[str, str, str], np.ndarray] = {}
            for rule in rules:
                for scene in suite.scenes:
                    for variant in suite.variants:
                        if rule_matches(rule, scene, variant):
                            vals = [r.metrics.get(rule.metric) for r in rows if r.scene == scene and r.variant == variant]
                            values[scene, variant, rule.metric] = np.array(
                                [np.nan if v is None else float(v) for v in vals])
            out[name] = values
    return out


def report(values: dict[str, dict[tuple[str, str, str], np.ndarray]]) -> str:
    settings = list(values)
    keys = sorted(values[settings[0]])
    lines = ["# CI suite spread across emulated CPUs and seeds", "",
             f"Command: `simbench bench ci-spread` ({SUITE}, gated metrics of {GATES}). Per setting: mean ± SD "
             "over the suite's seeds; SE: standard error of the native mean; shift: the largest difference "
             "between two settings' means. Settings: " + "; ".join(
                 f"{n} ({_describe(*s)})" for n, s in SETTINGS.items()) + ".",
             "", "| scene | variant | metric | " + " | ".join(settings) + " | SE | shift |",
             "|---|---|---|" + "---:|" * (len(settings) + 2)]
    for key in keys:
        means = [float(np.nanmean(values[s][key])) for s in settings]
        native = values[settings[0]][key]
        se = float(np.nanstd(native, ddof=1) / np.sqrt(np.isfinite(native).sum())) if np.isfinite(native).sum() > 1 else float("nan")
        cells = [f"{np.nanmean(values[s][key]):.3g} ± {np.nanstd(values[s][key], ddof=1):.2g}" for s in settings]
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(cells)
                     + f" | {se:.2g} | {max(means) - min(means):.2g} |")
    return "\n".join(lines) + "\n"


def run(repeats: int) -> str:
    """`repeats` is unused: each setting is one full run of the suite (the metrics are not timings)."""
    del repeats
    from simbench.data import builtin_path

    return report(measure(Path.cwd(), builtin_path("suites", SUITE), builtin_path("gates", GATES)))
