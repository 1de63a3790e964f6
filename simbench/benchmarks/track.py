"""`simbench bench track`: seconds per frame of every tracker variant on arm-clutter and body-pivot-clutter.

Each scene is generated once (seed 0) into a temporary folder; each variant then tracks its first
FRAMES frames `repeats` times (fresh tracker, same seed). Reported: the median step time over the
frames after the first (frame 0 also pays for the initialization's features) and repeats, the
median objective evaluations per frame, and the ratio to css. The initialization, common to all
variants, is timed separately.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

DESCRIPTION = "tracker variants: seconds per frame on arm-clutter and body-pivot-clutter"
RESULTS_FILE = "results/bench_track.md"
SCENES = ("arm-clutter", "body-pivot-clutter")
FRAMES = 5


def _measure(seq_dir: Path, name: str, repeats: int) -> tuple[float, float, float]:
    """(median s/frame, median evals/frame, median init s) of variant `name` on `seq_dir`."""
    from simbench.seeding import rng
    from tracker.problem import ImageTrackingProblem
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import build_tracker, load_variant

    config = load_variant(name)
    seq = load_sequence_input(seq_dir)
    times, evals, inits = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        problem = ImageTrackingProblem(seq, config.objective, rng=rng(0, "tracker", "initialization"))
        inits.append(time.perf_counter() - start)
        tracker = build_tracker(config, problem, rng(0, "tracker"))
        for t in range(min(FRAMES, problem.num_frames)):
            tracker.step(t)
        times += [s.time_s for s in tracker.stats[1:]]
        evals += [s.cost_evals for s in tracker.stats[1:]]
    return float(np.median(times)), float(np.median(evals)), float(np.median(inits))


def run(repeats: int = 3) -> str:
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.generate import generate
    from simbench.scenes import load_scene
    from tracker.variants import load_variant, variant_names

    names = variant_names()
    rows: dict[str, dict[str, tuple[float, float]]] = {n: {} for n in names}
    init_s: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-track-") as tmp:
        for scene in SCENES:
            seq_dir = generate(load_scene(scene), Path(tmp) / scene, 0, force=True, progress=False)
            for name in names:
                sec, ev, ini = _measure(Path(seq_dir), name, repeats)
                rows[name][scene] = (sec, ev)
                init_s.setdefault(scene, ini)
    lines = [
        "# Tracker variants: seconds per frame",
        "",
        f"Command: `simbench bench track --repeats {repeats}`. Median step time over frames 1-{FRAMES - 1} "
        f"of each scene (seed 0) and {repeats} repeat(s); evaluations = objective evaluations per frame; "
        "ratio = time / css time on the same scene. Initialization (shared by all variants): "
        + ", ".join(f"{s} {init_s[s]:.2f} s" for s in SCENES) + ".",
        "",
        "| variant | algorithm | " + " | ".join(f"{s} s/frame | evals | ratio" for s in SCENES) + " |",
        "|---|---|" + "---:|---:|---:|" * len(SCENES),
    ]
    for name in names:
        cells = []
        for scene in SCENES:
            sec, ev = rows[name][scene]
            cells.append(f"{sec:.3f} | {ev:.0f} | {sec / rows['css'][scene][0]:.2f}")
        lines.append(f"| {name} | {load_variant(name).algorithm} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
