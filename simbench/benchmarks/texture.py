"""`simbench bench texture`: how much of css's error is the subject's striped clothing.

css fails on the striped scenes (ci-arm, arm-clutter, body-complex-dark) and tracks the plaid
ones, and a Lucas-Kanade window on a stripe sees no motion along it (the aperture), so the motion
it measures there is short. This benchmark renders each striped scene as it is and with only the
subject's clothing texture replaced by each other of TEXTURES (the seed draws the same motion,
camera and clutter), and measures on each:

- the motion measurement: the default one (flow_source 'lk+dense', tracker.objective.motion_targets)
  from the true model at the true pose of t-1, measured / true motion on the moving nodes (bench
  flow's protocol: simbench.benchmarks.flow.measure_node_flow, its FRAMES from FRAME_START), median
  over the nodes pooled over the seeds, and its median end-point error;
- css started at the truth (bench accuracy's truth protocol, tracker seed = sequence seed): the
  root-aligned MPJPE and the tracked fraction, mean ± SD over the seeds, and the paired difference
  to the scene as it is (mean ± standard error over the seeds);
- the same for ORACLE_VARIANT, css fed the generator's true image motion instead of the measured
  one (simbench.oracle): what the clothing costs css apart from the motion measurement (its edges,
  and the search), labelled oracle in the report.

A diagnostic of the benchmark's scenes, not of a tracker option: only the oracle rows read the
truth while tracking, as their label says.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from simbench.benchmarks.flow import FRAMES
from simbench.benchmarks.seed_runs import map_over_sequences, score_track
from simbench.stats import mean_sd_cell, paired_difference_cell

DESCRIPTION = "css and the motion measurement on the striped scenes, as they are and in other clothing"
RESULTS_FILE = "results/texture.md"
SCENES = ("ci-arm", "arm-clutter", "body-complex-dark")
TEXTURES = ("stripes", "loose-plaid", "plain")
SEEDS = (0, 1, 2, 3, 4, 5)
VARIANT = "css"
ORACLE_VARIANT = "css+oracle-flow"
FLOW_SOURCE = "lk+dense"
# Where each scene's measured frames start: body-complex-dark's torso turns slowly over frames
# 10-100 (50 fps), where the stripes run along its motion; bench flow measures its reach instead
# (from frame 76), where the measurement finds about all of the motion in either clothing.
FRAME_START = {"body-complex-dark": 40}


def measured_frames(scene: str) -> tuple[int, ...]:
    """The frames t (motion t-1 -> t) whose motion is measured on `scene`."""
    return tuple(FRAME_START.get(scene, 0) + f for f in FRAMES)


def dressed(texture: str):
    """The scene edit that puts the subject in clothing `texture` (simbench.generation.scene.TEXTURES)."""
    def edit(spec):
        return dataclasses.replace(spec, subject=dataclasses.replace(spec.subject, texture=texture))
    return edit


def _job(args) -> tuple:
    """One (scene, texture, seed): the motion measurement's per-node ratios and end-point errors,
    and css from the truth with the measured and with the true motion (each run's root-aligned
    MPJPE and tracked fraction)."""
    scene, texture, seed, seq_dir, out_dir = args
    from simbench.benchmarks.flow import Sequence, measure_node_flow
    from simbench.oracle import split_oracle, with_oracle_overrides
    from simbench.sequence import load_ground_truth
    from simbench.track_output import run_variant
    from tracker.variants import load_variant

    flow = measure_node_flow(Sequence(seq_dir), measured_frames(scene), FLOW_SOURCE)
    start = load_ground_truth(seq_dir).qpos[0]
    scores = []
    for variant in (VARIANT, ORACLE_VARIANT):
        name, oracle = split_oracle(variant)
        config = load_variant(name, with_oracle_overrides(None, oracle))
        result = run_variant(seq_dir, config, seed=seed, oracle=oracle, start_at=start)
        m = score_track(seq_dir, result, config, Path(out_dir) / f"{scene}-{texture}-{seed}-{variant}.npz", oracle)
        scores += [m["mpjpe_root_mm"], m["tracked_frac"]]
    return (scene, texture, seed, flow.ratio.tolist(), flow.epe.tolist(), *scores)


def study(scenes=SCENES, textures=TEXTURES, seeds=SEEDS, *, workers: int = 2) -> dict:
    """{(scene, texture): {seed: (ratios, end-point errors, mpjpe_root_mm, tracked_frac, the oracle run's
    mpjpe_root_mm, its tracked_frac)}}."""
    table: dict = {}
    for texture in textures:
        done = map_over_sequences(f"bench-texture-{texture}-", scenes, seeds,
                                  lambda scene, seed, seq, tmp, tx=texture: [(scene, tx, seed, seq, tmp)],
                                  _job, workers=workers, parts=True, edit=dressed(texture))
        for scene, tx, seed, *cells in done:
            table.setdefault((scene, tx), {})[seed] = tuple(cells)
    return table


def report(table: dict, scenes=SCENES, textures=TEXTURES, seeds=SEEDS) -> str:
    lines = [
        "# The striped scenes as they are and in other clothing",
        "",
        f"Command: `simbench bench texture`. Each scene rendered with the subject's clothing texture shown "
        f"(the first: the scene as it is), sequence seeds {seeds[0]}-{seeds[-1]}. Motion: flow_source "
        f"'{FLOW_SOURCE}' (the default) from the true model at the true pose of t-1, measured / true on the moving "
        "nodes (bench flow's protocol; a node without a measurement counts as none) of frames "
        + ", ".join(f"{name} {measured_frames(name)[0]}-{measured_frames(name)[-1]}" for name in scenes)
        + f" (step {FRAMES[1] - FRAMES[0]}), median over the nodes "
        "pooled over the seeds, and the median end-point error. css: started at the truth, root-aligned MPJPE "
        "and tracked fraction, mean ± SD over the seeds; the paired difference to the scene as it is, mean ± "
        f"standard error over the seeds. {ORACLE_VARIANT} (oracle): the same css fed the generator's true image "
        "motion instead of the measured one.",
        "",
        f"| scene | clothing | measured / true | end-point error px | css MPJPE mm | paired to as it is, mm | tracked "
        f"| {ORACLE_VARIANT} (oracle) MPJPE mm | paired to as it is, mm | tracked |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for scene in scenes:
        as_is = [{s: v[k] for s, v in table[scene, textures[0]].items()} for k in (2, 4)]
        for texture in textures:
            runs = table[scene, texture]
            ratio = np.concatenate([np.asarray(v[0], float) for v in runs.values()])
            epe = np.concatenate([np.asarray(v[1], float) for v in runs.values()])
            cells = []
            for k, reference in zip((2, 4), as_is):
                mpjpe = {s: v[k] for s, v in runs.items()}
                paired = "-" if texture == textures[0] else paired_difference_cell(mpjpe, reference)
                cells.append(f"{mean_sd_cell(list(mpjpe.values()))} | {paired} | "
                             f"{mean_sd_cell([v[k + 1] for v in runs.values()])}")
            lines.append(f"| {scene} | {texture} | {np.median(ratio):.2f} | {np.median(epe):.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    return report(study())
