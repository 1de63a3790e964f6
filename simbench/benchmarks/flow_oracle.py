"""`simbench bench flow-oracle`: how much of css's error is the flow, and which part of the flow.

css is started at the true pose of frame 0 (bench accuracy's truth protocol: the body model fitted
to the clicks, the initialization's covariance, tracker seed = sequence seed, 300 evaluations per
frame) and tracks every frame of SCENES, sequence seeds 0-5, once per row:

- measured: the variant as users run it (its flow_source: Lucas-Kanade at the nodes, the DIS flow
  where it has none);
- measured, DIS alone: the dense flow term on the DIS flow and its forward-backward outlier mask
  (flow_source 'dense'), the measurement the rows below mix with the truth;
- oracle: the generator's true image motion (simbench.oracle, as `css+oracle-flow`);
- oracle, shortened: the true motion times SHORT_FACTOR, about the median measured / true of the
  DIS flow on the moving nodes of ci-arm (results/bench_flow.md): the cost of a flow that is short;
  and times each of SCALE_FACTORS, the shortfall of Lucas-Kanade where it has a target (0.82-0.87
  on arm-clutter's moving nodes, bench flow);
- oracle, smooth noise: the true motion plus an unbiased error of NOISE_SD_PX per component
  (median end-point error 1.18 times that, about Lucas-Kanade's 0.5-1.3 px on four of the five
  scenes), blurred over NOISE_CORRELATION_PX (a Gaussian's sigma), correlated as a windowed
  measurement's is: the cost of an error that is noise, not bias;
- oracle, measured outliers: the true motion with the measured flow's outlier mask (no motion
  measurement where DIS has none): the cost of the missing coverage;
- measured where valid, oracle elsewhere: DIS where it passes its own checks, the truth where it
  does not: the cost of the measured values themselves.

Every row but the first two is an oracle run (it reads flow/ of the sequence), labelled as such,
and like `css+oracle-flow` runs the dense flow term alone (simbench.oracle.with_oracle_overrides):
the true motion reaches no other motion measurement. Cells: mean ± SD over the seeds of the
root-aligned MPJPE (mm) and the tracked fraction.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from simbench.benchmarks.seed_runs import map_over_sequences, score_track
from simbench.seeding import rng as seeded_rng
from simbench.stats import mean_sd_cell
from tracker.objective import ObjectiveConfig

DESCRIPTION = "css from the truth with the measured flow, the true flow, and the true flow degraded one way at a time"
RESULTS_FILE = "results/flow_oracle.md"
SCENES = ("ci-arm", "ci-body", "arm-clutter", "body-complex-dark")
SEEDS = (0, 1, 2, 3, 4, 5)
VARIANT = "css"
SHORT_FACTOR = 0.6
SCALE_FACTORS = (0.9, 0.8)
# Per-component standard deviations (px at 640 px wide) and the Gaussian correlation length of the noise.
NOISE_SD_PX = (0.5, 1.0)
NOISE_CORRELATION_PX = 6.0
# The tracker's own pixel scales are given at this width (ObjectiveConfig.reference_width_px).
REFERENCE_WIDTH_PX = ObjectiveConfig().reference_width_px
MEASURED = "measured"
DIS_ALONE = "measured, DIS alone"


def true_flow(true: np.ndarray, measured_flow: np.ndarray, measured_outlier: np.ndarray, rng: np.random.Generator):
    """The true motion as it is: (flow (H, W, 2), NaN where it is undefined; outlier (H, W), there).
    Every mix takes these arguments: the true flow, the measured flow and its outlier mask of one
    frame, and that frame's random stream (used by the noisy mixes only)."""
    bad = ~np.isfinite(true).all(axis=2)
    return np.where(bad[..., None], np.float32(np.nan), true).astype(np.float32), bad


def scaled(factor: float) -> Callable:
    """The mix that multiplies the true motion by `factor`."""
    def mix(true, measured_flow, measured_outlier, rng):
        flow, bad = true_flow(true, measured_flow, measured_outlier, rng)
        return flow * np.float32(factor), bad
    return mix


shortened = scaled(SHORT_FACTOR)


def smooth_noise(sd_px: float) -> Callable:
    """The mix that adds to the true motion a zero-mean Gaussian field of `sd_px` per component (at
    REFERENCE_WIDTH_PX wide, scaled with the frame), white noise blurred over NOISE_CORRELATION_PX
    and rescaled to that standard deviation."""
    def mix(true, measured_flow, measured_outlier, rng):
        flow, bad = true_flow(true, measured_flow, measured_outlier, rng)
        scale = flow.shape[1] / REFERENCE_WIDTH_PX
        white = rng.standard_normal(flow.shape).astype(np.float32)
        field = np.stack([cv2.GaussianBlur(white[..., k], (0, 0), NOISE_CORRELATION_PX * scale) for k in range(2)], -1)
        field *= np.float32(sd_px * scale / field.std())
        return flow + field, bad
    return mix


def with_measured_outliers(true, measured_flow, measured_outlier, rng):
    flow, bad = true_flow(true, measured_flow, measured_outlier, rng)
    # NaN: no motion measurement at all there, whichever ObjectiveConfig.flow_outliers the variant uses.
    return np.where(measured_outlier[..., None], np.float32(np.nan), flow), bad | measured_outlier


def measured_where_valid(true, measured_flow, measured_outlier, rng):
    flow, bad = true_flow(true, measured_flow, measured_outlier, rng)
    return np.where(measured_outlier[..., None], flow, measured_flow).astype(np.float32), bad & measured_outlier


# Row label -> how the oracle's flow is made from (true flow, measured flow, measured outliers).
ROWS: dict[str, Callable | None] = {
    MEASURED: None,
    DIS_ALONE: None,
    "oracle": true_flow,
    f"oracle, shortened (x{SHORT_FACTOR})": shortened,
    **{f"oracle, shortened (x{f})": scaled(f) for f in SCALE_FACTORS},
    **{f"oracle, smooth noise ({sd} px)": smooth_noise(sd) for sd in NOISE_SD_PX},
    "oracle, measured outliers": with_measured_outliers,
    "measured where valid, oracle elsewhere": measured_where_valid,
}


@dataclasses.dataclass(frozen=True)
class MixedFlowOracle:
    """A tracker.feature_stream.FeatureOracle stand-in whose flow mixes the true motion `true(t)`
    (H, W, 2, NaN where undefined) with the measured one by `mix` (one of ROWS' functions); frame t's
    random stream is the sequence seed's 'noise' / 'flow-oracle' / t (the same run, the same noise)."""

    true: Callable[[int], np.ndarray]
    mix: Callable
    seed: int

    def apply(self, t: int, features):
        if not features.has_flow:
            return features
        rng = seeded_rng(self.seed, "noise", "flow-oracle", str(t))
        flow, outlier = self.mix(np.asarray(self.true(t), np.float32), features.flow, features.flow_outlier, rng)
        # A mix has no forward-backward error of its own: a 'weighted' motion term refuses it.
        return dataclasses.replace(features, flow=flow, flow_outlier=outlier, flow_fb_error=None)


def row_config(row: str):
    """The resolved variant config of a row: the variant as it is ('measured'), on the DIS flow alone
    (DIS_ALONE), or as a flow oracle runs it (every mix)."""
    from simbench.oracle import with_oracle_overrides
    from tracker.variants import load_variant

    if row == MEASURED:
        return load_variant(VARIANT)
    if row == DIS_ALONE:
        return load_variant(VARIANT, {"objective": {"flow_source": "dense"}})
    return load_variant(VARIANT, with_oracle_overrides(None, ("flow",)))


def _job(args) -> tuple:
    """One (scene, seed, row) run from the truth; returns its root-aligned MPJPE and tracked fraction."""
    scene, seed, row, seq_dir, out_dir = args
    from simbench.sequence import load_flow, load_ground_truth
    from simbench.track_output import variant_tracker
    from tracker.sequence_input import load_sequence_input

    config = row_config(row)
    mix = ROWS[row]
    oracle = None if mix is None else MixedFlowOracle(lambda t: load_flow(seq_dir, t), mix, seed)
    result = variant_tracker(load_sequence_input(seq_dir), config, seed=seed, oracle=oracle,
                             start_at=load_ground_truth(seq_dir).qpos[0]).run()
    path = Path(out_dir) / f"{scene}-{seed}-{list(ROWS).index(row)}.npz"
    m = score_track(seq_dir, result, config, path, () if mix is None else ("flow",))
    return scene, row, m["mpjpe_root_mm"], m["tracked_frac"]


def study(scenes=SCENES, seeds=SEEDS, rows=tuple(ROWS), *, workers: int = 2) -> dict:
    """{(scene, row): [(mpjpe_root_mm, tracked_frac) per seed]}."""
    done = map_over_sequences("bench-flow-oracle-", scenes, seeds,
                              lambda scene, seed, seq, tmp: [(scene, seed, row, seq, tmp) for row in rows],
                              _job, workers=workers)
    table: dict = {}
    for scene, row, mpjpe, tracked in done:
        table.setdefault((scene, row), []).append((mpjpe, tracked))
    return table


def report(table: dict, scenes=SCENES, seeds=SEEDS, rows=tuple(ROWS)) -> str:
    lines = [
        "# css and the flow: measured, true, and true degraded one way at a time",
        "",
        f"Command: `simbench bench flow-oracle`. {VARIANT} started at the true pose of frame 0 (bench accuracy's "
        f"truth protocol), scenes {', '.join(scenes)}, sequence seeds {seeds[0]}-{seeds[-1]}, tracker seed = sequence "
        "seed. Every row but the two measured ones is an oracle run (the generator's true image motion, "
        "flow/, through the dense flow term alone). "
        "Shortened: the true motion times the factor shown; smooth noise: the true motion plus a zero-mean "
        f"Gaussian error of the standard deviation shown per component (at {REFERENCE_WIDTH_PX} px wide), white "
        f"noise blurred with a Gaussian of sigma {NOISE_CORRELATION_PX:g} px; measured outliers: no motion "
        "measurement where the measured flow fails its own checks; measured where valid: DIS's values where they "
        "pass those checks, the truth elsewhere. Cells: mean ± SD over the seeds; MPJPE root-aligned, mm.",
        "",
        "| scene | flow | MPJPE mm | tracked |",
        "|---|---|---:|---:|",
    ]
    for scene in scenes:
        for row in rows:
            cells = table[scene, row]
            mpjpe, tracked = mean_sd_cell([c[0] for c in cells]), mean_sd_cell([c[1] for c in cells])
            lines.append(f"| {scene} | {row} | {mpjpe} | {tracked} |")
    return "\n".join(lines) + "\n"


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    return report(study())
