"""`simbench bench flow-checks`: which flow vectors css should trust, judged by tracking.

css runs on arm and full-body scenes, sequence seeds 0-5, tracker seed = sequence seed, once per row
and protocol (bench accuracy's two): started at the true pose of frame 0 (the body model fitted to
the clicks, the initialization's covariance), and from the clicks (a normal run). The rows differ
only in how the measured flow's outliers are found and used (tracker.features.FeatureConfig.
backward_preset, the forward-backward check's backward flow; tracker.objective.ObjectiveConfig.
flow_outliers, whether the motion term drops the flagged vectors or weighs each vector by its own
forward-backward error). No run reads the ground truth
but for the truth protocol's start and the score.

Cells: mean ± SD over the seeds of the root-aligned MPJPE (mm) and of the tracked fraction, and the
mean paired difference to the first row (the default) with its standard error (negative: lower).
"""

from __future__ import annotations

from pathlib import Path

from simbench.benchmarks.seed_runs import map_over_sequences, score_track
from simbench.stats import mean_sd_cell, paired_difference_cell

DESCRIPTION = ("css with the flow's outlier check as it is, with a coarse backward flow, without rejection, and "
               "with each vector weighted by its forward-backward error")
RESULTS_FILE = "results/flow_checks.md"
SCENES = ("ci-arm", "ci-body", "ci-body-skinned", "arm-clutter", "body-pivot-clutter")
SEEDS = (0, 1, 2, 3, 4, 5)
VARIANT = "css"
# Row label -> (FeatureConfig overrides, ObjectiveConfig overrides); the first row is the reference.
ROWS: dict[str, tuple[dict, dict]] = {
    "matched backward flow, flagged vectors dropped (default)": ({}, {}),
    "coarse backward flow ('ultrafast'), flagged vectors dropped": ({"backward_preset": "ultrafast"}, {}),
    "every vector used ('robust')": ({}, {"flow_outliers": "robust"}),
    "every vector used, its scale grown by its forward-backward error ('weighted')":
        ({}, {"flow_outliers": "weighted"}),
}
# Where css starts: the true pose of frame 0, or the initialization from the clicks (a normal run).
PROTOCOLS = ("truth", "clicks")


def _job(args) -> tuple:
    """One (scene, seed, row, protocol) run; its root-aligned MPJPE and tracked fraction."""
    scene, seed, row, protocol, seq_dir, out_dir = args
    from simbench.sequence import load_ground_truth
    from simbench.track_output import variant_tracker
    from tracker.features import FeatureConfig
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import load_variant

    features, objective = ROWS[row]
    config = load_variant(VARIANT, {"objective": objective} if objective else None)
    start = load_ground_truth(seq_dir).qpos[0] if protocol == "truth" else None
    result = variant_tracker(load_sequence_input(seq_dir), config, seed=seed, features=FeatureConfig(**features),
                             start_at=start).run()
    path = Path(out_dir) / f"{scene}-{seed}-{list(ROWS).index(row)}-{protocol}.npz"
    m = score_track(seq_dir, result, config, path)
    return scene, seed, row, protocol, m["mpjpe_root_mm"], m["tracked_frac"]


def study(scenes=SCENES, seeds=SEEDS, rows=tuple(ROWS), protocols=PROTOCOLS, *, workers: int = 2) -> dict:
    """{(protocol, scene, row): {seed: (mpjpe_root_mm, tracked_frac)}}."""
    done = map_over_sequences("bench-flow-checks-", scenes, seeds,
                              lambda scene, seed, seq, tmp: [(scene, seed, row, p, seq, tmp)
                                                             for p in protocols for row in rows],
                              _job, workers=workers)
    table: dict = {}
    for scene, seed, row, protocol, mpjpe, tracked in done:
        table.setdefault((protocol, scene, row), {})[seed] = (mpjpe, tracked)
    return table


def report(table: dict, scenes=SCENES, seeds=SEEDS, rows=tuple(ROWS), protocols=PROTOCOLS) -> str:
    first = rows[0]
    lines = [
        "# Which flow vectors css trusts: the outlier check, judged by tracking",
        "",
        f"Command: `simbench bench flow-checks`. {VARIANT}, sequence seeds {seeds[0]}-{seeds[-1]}, tracker seed = "
        "sequence seed, started at the true pose of frame 0 (truth) or from the clicks; rows differ only in the "
        "backward flow of the forward-backward check (FeatureConfig.backward_preset) and in whether the motion "
        "term drops the flagged vectors or weighs each vector by its own forward-backward error "
        "(ObjectiveConfig.flow_outliers). Cells: mean ± SD over the seeds; MPJPE "
        "root-aligned, mm; paired: the mean over seeds of the row's MPJPE minus the default row's, ± its standard "
        "error (negative: lower error than the default).",
        "",
        "| start | scene | flow check | MPJPE mm | paired vs default mm | tracked |",
        "|---|---|---|---:|---:|---:|",
    ]
    for protocol in protocols:
        for scene in scenes:
            ref = {k: v[0] for k, v in table[protocol, scene, first].items()}
            for row in rows:
                cells = table[protocol, scene, row]
                mpjpe = mean_sd_cell([c[0] for c in cells.values()])
                tracked = mean_sd_cell([c[1] for c in cells.values()])
                paired = "-" if row == first else paired_difference_cell({k: v[0] for k, v in cells.items()}, ref)
                lines.append(f"| {protocol} | {scene} | {row} | {mpjpe} | {paired} | {tracked} |")
    return "\n".join(lines) + "\n"


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    return report(study())
