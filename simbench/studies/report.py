"""Benchmark report of a results folder: summary tables and plots, regenerated from the job folders.

summary.csv has one row per job (every scalar of metrics.json); summary.md has a variant x scene
table per headline metric with the mean, standard deviation and count over seeds, and lists the
failed jobs. plots/ holds per scene: the root-aligned 3D error over time per variant (mean over
seeds, min-max band), a per-limb depth-flip timeline of each variant (first seed), and a strip of
frames with the best mode's projected skeleton over the ground truth's.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from simbench.atomic import write_bytes
from simbench.evaluation.evaluation import METRICS, METRICS_FILE, read_metrics
from simbench.runner import TRACK_FILE, JobStatus, ResultRow, load_results
from simbench.skeleton_drawing import edge_rgb, skeleton_edges
from simbench.stats import Stat, missing_as_nan
from tracker.camera import project_cam
from tracker.sequence_input import FRAMES_DIR, frame_name, read_meta
from tracker.skeleton import skeleton

# Metrics shown in summary.md, in this order (all of METRICS go to summary.csv).
HEADLINE = ("mpjpe_mm", "mpjpe_root_mm", "pa_mpjpe_mm", "pck3d_auc", "reproj_px", "flip_rate",
            "flip_recovered_frac", "hypothesis_coverage", "tracked_frac", "frame_time_median_s")
STRIP_FRAMES = 5


@dataclass(frozen=True)
class ReportFiles:
    """What `write_report` wrote. plots: PNG paths; skipped: plots not drawn, with the reason."""

    summary_csv: Path
    summary_md: Path
    plots: tuple[Path, ...]
    skipped: tuple[str, ...]


def _num(x: float, digits: int) -> str:
    # Round-off residue (1e-15 mm of a perfect track) reads as 0.
    return f"{0.0 if abs(x) < 1e-9 else x:.{digits}g}"


def _cell(values: Sequence[float | None], n_failed: int) -> str:
    s = Stat.of(values)
    failed = f", {n_failed} failed" if n_failed else ""
    if s.n == 0:
        return f"n/a{failed}"
    return (f"{_num(s.mean, 4)} ± {_num(s.sd, 2)} ({s.n}{failed})" if s.n > 1 else f"{_num(s.mean, 4)} (1{failed})")


def summary_csv(rows: Sequence[ResultRow]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["scene", "seed", "variant", "status", *METRICS, "error"])
    for r in rows:
        vals = ["" if r.metrics.get(k) is None else r.metrics[k] for k in METRICS]
        w.writerow([r.scene, r.seed, r.variant, r.status.value, *vals, r.error or ""])
    return out.getvalue()


def summary_md(rows: Sequence[ResultRow], title: str) -> str:
    scenes = sorted({r.scene for r in rows})
    variants = sorted({r.variant for r in rows})
    lines = [f"# {title}", "", f"{len(rows)} jobs, {len(scenes)} scenes, {len(variants)} variants. "
             "Cells: mean ± sample SD over seeds (number of seeds with the metric defined, failed jobs).", ""]
    for metric in HEADLINE:
        lines += [f"## {metric}", "", METRICS[metric], "",
                  "| variant | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes)]
        for v in variants:
            cells = []
            for s in scenes:
                group = [r for r in rows if r.scene == s and r.variant == v]
                cells.append(_cell([r.metrics.get(metric) for r in group if r.status is JobStatus.OK],
                                   sum(r.status is not JobStatus.OK for r in group)))
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
        lines.append("")
    failed = [r for r in rows if r.status is not JobStatus.OK]
    if failed:
        lines += ["## Failed jobs", ""] + [f"- {r.scene} seed {r.seed} {r.variant}: {r.error}" for r in failed] + [""]
    return "\n".join(lines)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _metrics_doc(row: ResultRow) -> dict:
    return read_metrics(row.job_dir / METRICS_FILE)


def plot_error_over_time(scene: str, rows: Sequence[ResultRow], fps: float | None) -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.add_subplot()
    for v in sorted({r.variant for r in rows}):
        runs = [missing_as_nan(_metrics_doc(r)["per_frame"]["mpjpe_root_mm"]) for r in rows if r.variant == v]
        T = min(len(s) for s in runs)
        e = np.stack([s[:T] for s in runs])
        t = np.arange(T) / fps if fps else np.arange(T)
        with np.errstate(all="ignore"):
            ax.plot(t, np.nanmean(e, axis=0), label=f"{v} ({len(runs)} seeds)")
            ax.fill_between(t, np.nanmin(e, axis=0), np.nanmax(e, axis=0), alpha=0.2)
    ax.set_xlabel("time (s)" if fps else "frame")
    ax.set_ylabel("root-aligned 3D error (mm)")
    ax.set_title(f"{scene}: 3D joint error over time (mean over seeds, min-max band)")
    ax.legend(fontsize=8)
    return _png(fig)


def plot_flip_timeline(scene: str, rows: Sequence[ResultRow]) -> bytes:
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 1.2 + 1.1 * len(rows)), layout="constrained")
    cmap = ListedColormap(["#d9d9d9", "#4daf4a", "#e41a1c"])  # not scored, right, flipped
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, r in zip(axes, rows):
        state = _metrics_doc(r)["flip_state"]
        img = np.array([state[k] for k in state], float) + 1.0
        ax.imshow(img, aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=2)
        ax.set_yticks(range(len(state)), list(state), fontsize=7)
        ax.set_title(f"{r.variant} (seed {r.seed})", fontsize=9, loc="left")
    axes[-1].set_xlabel("frame   (green: right depth sign, red: flipped, grey: not scored)")
    fig.suptitle(f"{scene}: per-limb depth flips of the best mode")
    return _png(fig)


def plot_frame_strip(scene: str, rows: Sequence[ResultRow]) -> bytes:
    """Rows: variants; columns: evenly spaced frames, GT skeleton (white) under the track's, each limb in
    its side's colour (simbench.skeleton_drawing)."""
    import cv2
    from matplotlib.figure import Figure

    from simbench.sequence import load_ground_truth

    seq = Path(rows[0].record["sequence_dir"])
    meta = read_meta(seq)
    K = np.asarray(meta["K"], float)
    edges = skeleton_edges(skeleton(meta["body_model"]))
    names = tuple(meta["joint_names"])
    gt2d = load_ground_truth(seq).joints_2d
    ts = np.unique(np.linspace(0, meta["num_frames"] - 1, STRIP_FRAMES).round().astype(int))
    fig = Figure(figsize=(2.4 * len(ts), 2.0 * len(rows) + 0.4), layout="constrained")
    axes = fig.subplots(len(rows), len(ts), squeeze=False)
    for i, r in enumerate(rows):
        with np.load(r.job_dir / TRACK_FILE, allow_pickle=False) as z:
            pred = project_cam(K, z["joints_cam"])
        for j, t in enumerate(ts):
            ax = axes[i, j]
            img = cv2.imread(str(seq / FRAMES_DIR / frame_name(int(t))), cv2.IMREAD_COLOR)
            ax.imshow(img[..., ::-1])
            for a, b in edges:
                rgb = np.array(edge_rgb(names, a, b)) / 255.0
                ax.plot(gt2d[t, [a, b], 0], gt2d[t, [a, b], 1], color="white", lw=3.0, alpha=0.7)
                ax.plot(gt2d[t, [a, b], 0], gt2d[t, [a, b], 1], color=rgb, lw=1.0, alpha=0.6, ls=":")
                ax.plot(pred[t, [a, b], 0], pred[t, [a, b], 1], color=rgb, lw=1.6)
            ax.scatter(pred[t, :, 0], pred[t, :, 1], s=6, color="black", zorder=3)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"frame {t}", fontsize=8)
            if j == 0:
                ax.set_ylabel(r.variant, fontsize=8)
    fig.suptitle(f"{scene} seed {rows[0].seed}: best mode (solid; left blue, right orange) over ground truth (white, dotted)", fontsize=9)
    return _png(fig)


def _first_seed_rows(rows: Sequence[ResultRow]) -> list[ResultRow]:
    """Per variant, its successful job of the lowest seed."""
    out: dict[str, ResultRow] = {}
    for r in sorted(rows, key=lambda r: r.seed):
        out.setdefault(r.variant, r)
    return [out[v] for v in sorted(out)]


def write_report(results_dir: str | Path, out_dir: str | Path | None = None) -> ReportFiles:
    """Write summary.csv, summary.md and plots/ for the results folder results/<suite>/."""
    results_dir = Path(results_dir)
    out = Path(out_dir) if out_dir is not None else results_dir
    rows = load_results(results_dir)
    paths = [out / "summary.csv", out / "summary.md"]
    write_bytes(paths[0], summary_csv(rows).encode("utf-8"))
    write_bytes(paths[1], summary_md(rows, f"Benchmark results: {results_dir.name}").encode("utf-8"))
    plots, skipped = [], []
    for scene in sorted({r.scene for r in rows}):
        ok = [r for r in rows if r.scene == scene and r.status is JobStatus.OK]
        if not ok:
            skipped.append(f"{scene}: no successful job")
            continue
        seq = Path(ok[0].record["sequence_dir"])
        try:
            fps = float(read_meta(seq)["fps"])
        except (OSError, ValueError, KeyError):
            fps = None
        firsts = _first_seed_rows(ok)
        drawn = [(f"error_{scene}.png", lambda: plot_error_over_time(scene, ok, fps)),
                 (f"flips_{scene}.png", lambda: plot_flip_timeline(scene, firsts))]
        same_seq = [r for r in firsts if r.seed == firsts[0].seed]
        if (seq / FRAMES_DIR / frame_name(0)).is_file():
            drawn.append((f"frames_{scene}.png", lambda: plot_frame_strip(scene, same_seq)))
        else:
            skipped.append(f"frames_{scene}.png: no frames at {seq / FRAMES_DIR}")
        for name, draw in drawn:
            write_bytes(out / "plots" / name, draw())
            plots.append(out / "plots" / name)
    return ReportFiles(paths[0], paths[1], tuple(plots), tuple(skipped))
