"""The sampling study's report: Table 1, Figure 13 and Figure 5 of the paper, beside the paper's numbers.

`write_minima_report(out_dir, results, spectra)` writes, atomically:
  table1.csv   one row per seed, method and scale (every RunSummary field);
  table1.md    Table 1's layout (mean ± sd over seeds), the paper's Table 1, and each claim of the
               paper side by side with what was measured, saying plainly where they differ;
  figure13.png distributions of unoptimized samples and of minima found versus parameter distance,
               standard deviations and cost, CSS vs SS, at the largest scale (pooled over seeds);
  figure5.png  principal standard deviations at a minimum, log scale, per body model, with
               sigma_max / sigma_min;
  study.json   the configuration, the per-seed summaries and the spectra, machine-readable.
The verdicts are computed from the measurements; nothing here is tuned towards the paper.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, fields
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402
import numpy as np  # noqa: E402

from simbench.atomic import write_bytes, write_json  # noqa: E402
from simbench.studies.minima import (  # noqa: E402
    MinimaStudyResult, RunSummary, SamplingMethod, StartingMinimum, std_distance,
)

# The paper's Table 1 (Sminchisescu & Triggs 2003): (method, scale) -> (minima, dist unopt, dist opt,
# sd unopt, sd opt, cost unopt, cost opt); None where the paper prints a dash.
PAPER_TABLE1 = {
    ("CSS", 1.0): (8, 1.148, 2.55242, 10.9351, 47.6042, 116.951, 8.49689),
    ("CSS", 4.0): (59, 3.21239, 2.9474, 35.2918, 55.3163, 1995.12, 6.98109),
    ("CSS", 8.0): (180, 4.969, 3.34661, 75.1119, 109.813, 16200.8, 7.09866),
    ("SS", 1.0): (0, 0.199367, None, 24.5274, None, 273.509, None),
    ("SS", 4.0): (11, 0.767306, 2.04928, 96.1519, 39.0745, 4291.12, 6.28014),
    ("SS", 8.0): (42, 1.47262, 2.54884, 188.157, 56.8268, 16856.1, 6.96481),
}
PAPER_CONDITION = {"arm8": 350.0, "body34": 2000.0}
_COLUMNS = ("n_minima", "median_distance_unopt", "median_distance_opt", "median_sd_unopt", "median_sd_opt",
            "median_cost_unopt", "median_cost_opt")
_COLOURS = {SamplingMethod.CSS: "tab:blue", SamplingMethod.SS: "tab:orange"}


def _stat(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def _fmt(mean: float, sd: float) -> str:
    if not np.isfinite(mean):
        return "—"
    digits = 3 if abs(mean) < 100 else 1
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def _paper_fmt(v) -> str:
    return "—" if v is None else f"{v:g}"


def aggregate(results: Mapping[int, MinimaStudyResult]) -> dict[tuple[SamplingMethod, float], dict[str, tuple[float, float]]]:
    """(method, scale) -> column -> (mean, sd over seeds) of the Table 1 columns."""
    per: dict[tuple[SamplingMethod, float], list[RunSummary]] = {}
    for res in results.values():
        for key, summ in res.summaries().items():
            per.setdefault(key, []).append(summ)
    return {key: {c: _stat([getattr(s, c) for s in summs]) for c in _COLUMNS} for key, summs in per.items()}


def _table1_rows(results: Mapping[int, MinimaStudyResult]) -> list[dict]:
    rows = []
    for seed, res in results.items():
        for (method, scale), summ in res.summaries().items():
            rows.append({"seed": seed, "method": method.value, "scale": scale, **asdict(summ)})
    return rows


def table1_csv(results: Mapping[int, MinimaStudyResult]) -> str:
    buf = io.StringIO()
    names = ["seed", "method", "scale"] + [f.name for f in fields(RunSummary)]
    writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for row in _table1_rows(results):
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def _claims(agg, results: Mapping[int, MinimaStudyResult], spectra: Mapping[str, StartingMinimum]) -> list[str]:
    """The paper's claims, each beside the measurement and a verdict computed from it."""
    scales = sorted({s for _, s in agg})

    def per_scale(key: str, css_wins, fmt: str, won: str) -> tuple[str, str]:
        """(measured text, verdict) of 'CSS beats SS on `key` at every scale'."""
        css = {s: agg[SamplingMethod.CSS, s][key][0] for s in scales}
        ss = {s: agg[SamplingMethod.SS, s][key][0] for s in scales}
        wins = [s for s in scales if css_wins(css[s], ss[s])]
        text = "; ".join(f"s={s:g}: CSS {css[s]:{fmt}}, SS {ss[s]:{fmt}}" for s in scales)
        verdict = "agrees" if len(wins) == len(scales) else (
            f"differs: CSS {won} only at s = {', '.join(f'{s:g}' for s in wins) or 'no scale'}")
        return text, verdict

    out = []
    counts, verdict = per_scale("n_minima", lambda c, s: c > s, ".1f", "finds more")
    out.append(f"| CSS finds more minima than SS at every scale (paper: CSS 8/59/180, SS 0/11/42 at s = 1/4/8) "
               f"| mean minima per seed: {counts} | {verdict} |")
    costs, verdict = per_scale("median_cost_unopt", lambda c, s: c < s, ".4g", "lower")
    out.append(f"| Median unoptimized cost of CSS samples is lower than SS's at each scale "
               f"(paper: 117 vs 274, 1995 vs 4291, 16201 vs 16856) | {costs} | {verdict} |")
    # The paper states this one at s = 4 and 8 only (its SS found no minima at s = 1).
    opt = [(s, agg[SamplingMethod.CSS, s]["median_cost_opt"][0], agg[SamplingMethod.SS, s]["median_cost_opt"][0])
           for s in scales if s in (4.0, 8.0)]
    both = [(s, c, d) for s, c, d in opt if np.isfinite(c) and np.isfinite(d)]
    text = "; ".join(f"s={s:g}: CSS {c:.4g}, SS {d:.4g}" for s, c, d in both) or "no minima to compare at s = 4, 8"
    ss_lower = [s for s, c, d in both if d < c]
    verdict = ("agrees" if both and len(ss_lower) == len(both) else
               "not comparable" if not both else
               f"differs: SS lower only at s = {', '.join(f'{s:g}' for s in ss_lower) or 'no scale'}")
    out.append(f"| SS's minima have slightly lower median cost than CSS's (paper: 6.28 vs 6.98 at s=4, 6.96 vs 7.10 at s=8) "
               f"| {text} | {verdict} |")
    for model, start in spectra.items():
        paper = PAPER_CONDITION.get(model)
        ratio = start.condition
        if paper is None:
            continue
        within = 0.5 <= ratio / paper <= 2.0
        verdict = "same order (within 2x)" if within else f"differs ({ratio / paper:.2g}x the paper's)"
        out.append(f"| sigma_max / sigma_min at a minimum, {model}: about {paper:g} | {ratio:.4g} "
                   f"({len(start.std_devs)} sampled directions, {start.flat_directions} flat left out) | {verdict} |")
    return out


def table1_markdown(results: Mapping[int, MinimaStudyResult], spectra: Mapping[str, StartingMinimum]) -> str:
    agg = aggregate(results)
    first = next(iter(results.values()))
    cfg = first.config
    st = cfg.settings
    n_seeds = len(results)
    lines = [
        "# Sampling study (paper section 7): Table 1, Figure 13, Figure 5",
        "",
        f"Model {cfg.model}, joint parameters only (body dimensions fixed at the subject's). Pose source: {first.source}.",
        f"Cost: 3D-joint to 2D-joint reprojection (sigma {cfg.sigma_px:g} px) plus the tracker's priors; joint limits hard.",
        f"N = {st.samples} samples per method and scale, scales {', '.join(f'{s:g}' for s in st.scales)}, "
        f"seeds {', '.join(str(s) for s in results)} ({n_seeds}); optimizer cap {st.max_iter} iterations.",
        "CSS draws N(mu, s Sigma); SS draws N(mu, R^2 I) with R^n = prod_k sqrt(s lambda_k) (equal volume), both in "
        "the subspace free at the starting minimum (DOFs on a joint limit and flat directions, Hessian eigenvalue "
        "< 1e-9 of the largest, left out), then projected onto the joint limits and optimized.",
        "Seeds vary the samples only; the pose is fixed by the source.",
        f"Merge tolerance: parameter distance <= {st.merge.param:g} (metres/radians) and cost difference <= "
        f"{st.merge.cost_rel:g} x max(1, |cost|); the starting minimum is not counted. A sample that hits the "
        "iteration cap counts only if it sits on a minimum a converged sample reached (it never adds one); the "
        "others are the 'Not converged' column.",
        "Distances are Euclidean in the raw parameters; standard deviations are Mahalanobis distances in the unscaled "
        "Sigma. Unopt columns: medians over samples; Opt columns: medians over the new minima found.",
        f"Starting minimum cost per seed: {', '.join(f'{r.start.cost:.4g}' for r in results.values())}.",
        "",
        f"## Measured (mean ± sd over {n_seeds} seeds)",
        "",
        "| Method | Scale | Number of minima | Distance unopt | Distance opt | Std devs unopt | Std devs opt "
        "| Cost unopt | Cost opt | Not converged |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method in SamplingMethod:
        for s in st.scales:
            a = agg[method, s]
            nc = [r.summaries()[method, s].n_not_converged for r in results.values()]
            per_seed = "/".join(str(r.summaries()[method, s].n_minima) for r in results.values())
            lines.append(
                f"| {method.value} | {s:g} | {_fmt(*a['n_minima'])} ({per_seed}) | "
                + " | ".join(_fmt(*a[c]) for c in _COLUMNS[1:]) + f" | {sum(nc)} of {st.samples * n_seeds} |")
    lines += [
        "",
        "## The paper's Table 1 (34-DOF body, sample count not stated)",
        "",
        "| Method | Scale | Number of minima | Distance unopt | Distance opt | Std devs unopt | Std devs opt "
        "| Cost unopt | Cost opt |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (method, s), vals in PAPER_TABLE1.items():
        lines.append(f"| {method} | {s:g} | " + " | ".join(_paper_fmt(v) for v in vals) + " |")
    lines += [
        "",
        "## The paper's claims beside the measurements",
        "",
        "| Paper | Measured here | Verdict |",
        "|---|---|---|",
        *_claims(agg, results, spectra),
        "",
        "Absolute values are not comparable with the paper's: its cost has a different scale (its own "
        "likelihood weights and priors), its sample count is not stated, and its pose and camera differ. "
        "Only the comparisons between CSS and SS at equal volume carry over. The spectra's spread also differs: "
        "the paper's Figure 5 comes from its own models and cost, the spectra here from the 2D-joint cost alone "
        "(fewer residuals per DOF, flat directions left out).",
        "",
    ]
    return "\n".join(lines)


def _hist(ax, data: Mapping[SamplingMethod, np.ndarray], log: bool, xlabel: str, ylabel: str) -> None:
    finite = np.concatenate([v[np.isfinite(v)] for v in data.values()] + [np.empty(0)])
    if log:
        finite = finite[finite > 0]
    if not len(finite):
        ax.text(0.5, 0.5, "none", ha="center", va="center", transform=ax.transAxes)
    else:
        lo, hi = finite.min(), finite.max()
        log = log and hi >= 10.0 * lo  # within one decade a log axis shows no labelled ticks
        if hi <= lo:
            hi = lo + 1.0
        bins = np.geomspace(lo, hi, 30) if log else np.linspace(lo, hi, 30)
        for method, v in data.items():
            ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.5, color=_COLOURS[method],
                    label=f"{method.value} ({len(v)})")
        if log:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.legend(fontsize=7)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def figure13_png(results: Mapping[int, MinimaStudyResult]) -> bytes:
    """Samples (top) and minima found (bottom) vs parameter distance, std devs and cost at the largest scale."""
    scale = max(next(iter(results.values())).config.settings.scales)
    quantities = {m: {"samples": [[], [], []], "minima": [[], [], []]} for m in SamplingMethod}
    for res in results.values():
        mu, cov = res.start.x, res.start.covariance
        for run in res.runs:
            if run.scale != scale:
                continue
            mx = run.minima.x[run.minima.new]
            for key, x, f in (("samples", run.samples_x, run.samples_cost),
                              ("minima", mx, run.minima.cost[run.minima.new])):
                q = quantities[run.method][key]
                q[0].append(np.linalg.norm(x - mu, axis=1))
                q[1].append(std_distance(x, mu, cov) if len(x) else np.empty(0))
                q[2].append(f)
    fig, axes = plt.subplots(2, 3, figsize=(11, 6))
    labels = ("parameter space distance", "standard deviations", "cost")
    for row, key in enumerate(("samples", "minima")):
        for col in range(3):
            data = {m: np.concatenate(quantities[m][key][col] + [np.empty(0)]) for m in SamplingMethod}
            _hist(axes[row, col], data, log=col > 0, xlabel=labels[col],
                  ylabel="number of samples" if key == "samples" else "number of minima")
    fig.suptitle(f"Figure 13 analogue: scale {scale:g}, unoptimized samples (top) and minima found (bottom), "
                 f"{len(results)} seeds pooled", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def figure5_png(spectra: Mapping[str, StartingMinimum]) -> bytes:
    """Principal standard deviations at a minimum, descending, log scale, one curve per body model."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for model, start in spectra.items():
        sd = start.std_devs
        ax.semilogy(np.arange(1, len(sd) + 1), sd, "o-", ms=3,
                    label=f"{model}: sigma_max/sigma_min = {start.condition:.3g}")
    ax.set_xlabel("eigenvalue index")
    ax.set_ylabel("standard deviation (sqrt of covariance eigenvalue)")
    ax.set_title("Figure 5 analogue: covariance spectra at a minimum", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _json_num(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def study_json(results: Mapping[int, MinimaStudyResult], spectra: Mapping[str, StartingMinimum]) -> dict:
    first = next(iter(results.values()))
    cfg = first.config
    return {
        "schema_version": 1,
        "config": {
            "model": cfg.model, "sequence_folder": None if cfg.sequence is None else cfg.sequence.name,
            "sigma_px": cfg.sigma_px, "scales": list(cfg.settings.scales), "samples": cfg.settings.samples,
            "max_iter": cfg.settings.max_iter, "merge": asdict(cfg.settings.merge),
        },
        "source": first.source,
        "seeds": {
            str(seed): {
                "start_cost": res.start.cost, "start_status": res.start.status,
                "runs": [{"method": m.value, "scale": s, **{k: _json_num(v) if isinstance(v, float) else v
                                                            for k, v in asdict(summ).items()}}
                         for (m, s), summ in res.summaries().items()],
            }
            for seed, res in results.items()
        },
        "spectra": {model: {"std_devs": [float(v) for v in st.std_devs], "condition": st.condition,
                            "paper_condition": PAPER_CONDITION.get(model)} for model, st in spectra.items()},
    }


def write_minima_report(out_dir: str | Path, results: Mapping[int, MinimaStudyResult],
                        spectra: Mapping[str, StartingMinimum]) -> list[Path]:
    """Write the report files into out_dir (each atomically); returns their paths."""
    out = Path(out_dir)
    files = {
        "table1.csv": table1_csv(results).encode(),
        "table1.md": table1_markdown(results, spectra).encode(),
        "figure13.png": figure13_png(results),
        "figure5.png": figure5_png(spectra),
    }
    for name, data in files.items():
        write_bytes(out / name, data)
    write_json(out / "study.json", study_json(results, spectra))
    return [out / n for n in (*files, "study.json")]
