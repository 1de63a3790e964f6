"""`simbench bench track`: seconds per frame of every tracker variant on arm-clutter and body-pivot-clutter,
and of CSS on body34 with N = 100 samples and K = 7 modes (body-complex-dark).

Each scene is generated once (seed 0, its first FRAMES frames) into a temporary folder; each
configuration then tracks it `repeats` times (fresh tracker, same seed), the repeats taken in turns
over all configurations. Reported: the median step time over the frames after the first (frame 0
also pays for the initialization) and repeats, which includes waiting for the frame's features
(decoded and extracted in the background while the previous frame was searched,
tracker.feature_stream); the median objective evaluations and tried seeds per frame; and the ratio
to css. The initialization, common to all variants, is timed
separately. The CSS rows are also run with the features extracted in line (no prefetch), to show
what the overlap buys; the tracks are the same either way.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DESCRIPTION = "tracker variants: seconds per frame on arm-clutter and body-pivot-clutter, css N=100 K=7 on body34"
RESULTS_FILE = "results/bench_track.md"
SCENES = ("arm-clutter", "body-pivot-clutter")
FRAMES = 5
# The body34 configuration: N samples per frame, K modes kept, and a frame budget that
# lets every sample through its probe (a cap: the measured evaluations are reported).
BODY34_SCENE = "body-complex-dark"
BODY34_OVERRIDES = {"search": {"samples": 100, "max_modes": 7}, "budget": {"evals_per_frame": 1500}}


@dataclass(frozen=True)
class Timing:
    """Medians over frames 1.. and repeats: step seconds, evaluations and tried seeds per frame;
    init_s: the initialization's seconds."""

    step_s: float
    evals: float
    samples: float
    init_s: float


def _measure_once(seq_dir: Path, name: str, overrides, prefetch: bool) -> tuple[list, list, list, float]:
    """One fresh tracker over the scene's frames: (step seconds, evaluations, tried seeds) of frames
    1.. and the initialization's seconds."""
    from simbench.track_output import variant_tracker
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import load_variant

    config = load_variant(name, overrides)
    seq = load_sequence_input(seq_dir)
    start = time.perf_counter()
    tracker = variant_tracker(seq, config, seed=0, prefetch=prefetch)   # the initialization runs here
    init_s = time.perf_counter() - start
    for t in range(min(FRAMES, tracker.problem.num_frames)):
        tracker.step(t)
    stats = tracker.stats[1:]
    return [s.time_s for s in stats], [s.cost_evals for s in stats], [s.samples for s in stats], init_s


def _measure_all(configs: dict, repeats: int) -> dict:
    """Timing per configuration key, for configs {key: (seq_dir, variant, overrides, prefetch)}.
    Repeats go round the configurations, so that a slow spell of a shared machine is spread over
    every row instead of landing on the few measured during it."""
    samples = {key: ([], [], [], []) for key in configs}
    for _ in range(repeats):
        for key, (seq_dir, name, overrides, prefetch) in configs.items():
            times, evals, tried, init_s = _measure_once(seq_dir, name, overrides, prefetch)
            for store, values in zip(samples[key], (times, evals, tried, [init_s])):
                store.extend(values)
    return {key: Timing(*(float(np.median(v)) for v in acc)) for key, acc in samples.items()}


def run(repeats: int = 3) -> str:
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.generation.generate import generate_first_frames
    from tracker.variants import load_variant, variant_names

    names = variant_names()
    with tempfile.TemporaryDirectory(prefix="bench-track-") as tmp:
        dirs = {s: Path(generate_first_frames(s, Path(tmp) / s, FRAMES, 0)) for s in (*SCENES, BODY34_SCENE)}
        configs = {(scene, name): (dirs[scene], name, None, True) for scene in SCENES for name in names}
        configs.update({(scene, "inline"): (dirs[scene], "css", None, False) for scene in SCENES})
        configs[("body34", "prefetched")] = (dirs[BODY34_SCENE], "css", BODY34_OVERRIDES, True)
        configs[("body34", "inline")] = (dirs[BODY34_SCENE], "css", BODY34_OVERRIDES, False)
        timings = _measure_all(configs, repeats)
    rows = {name: {scene: timings[(scene, name)] for scene in SCENES} for name in names}
    inline = {scene: timings[(scene, "inline")] for scene in SCENES}
    body34, body34_inline = timings[("body34", "prefetched")], timings[("body34", "inline")]
    init = {s: rows["css"][s].init_s for s in SCENES}
    lines = [
        "# Tracker variants: seconds per frame",
        "",
        f"Command: `simbench bench track --repeats {repeats}`. Median step time over frames 1-{FRAMES - 1} "
        f"of each scene (seed 0) and {repeats} repeat(s) taken in turns over all rows, the wait for the frame's "
        "features included (they are decoded and extracted in a background thread while the previous frame is "
        "searched); evals = objective "
        "evaluations per frame; ratio = time / css time on the same scene. Initialization (shared by all "
        "variants): " + ", ".join(f"{s} {init[s]:.2f} s" for s in SCENES) + ".",
        "",
        "| variant | algorithm | " + " | ".join(f"{s} s/frame | evals | ratio" for s in SCENES) + " |",
        "|---|---|" + "---:|---:|---:|" * len(SCENES),
    ]
    for name in names:
        cells = []
        for scene in SCENES:
            r = rows[name][scene]
            cells.append(f"{r.step_s:.3f} | {r.evals:.0f} | {r.step_s / rows['css'][scene].step_s:.2f}")
        lines.append(f"| {name} | {load_variant(name).algorithm} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "css with the features extracted in line instead (same tracks): "
        + ", ".join(f"{s} {inline[s].step_s:.3f} s/frame (prefetched / in line: "
                    f"{rows['css'][s].step_s / inline[s].step_s:.2f})" for s in SCENES) + ".",
        "",
        f"## css on body34, N = 100 samples, K = 7 modes ({BODY34_SCENE})",
        "",
        f"Overrides {BODY34_OVERRIDES} (every sample gets at least its probe; the frame budget is a cap). "
        f"Initialization {body34.init_s:.2f} s.",
        "",
        "| features | s/frame | evals | seeds tried (samples + prior means) |",
        "|---|---:|---:|---:|",
        f"| prefetched (default) | {body34.step_s:.3f} | {body34.evals:.0f} | {body34.samples:.0f} |",
        f"| in line | {body34_inline.step_s:.3f} | {body34_inline.evals:.0f} | {body34_inline.samples:.0f} |",
    ]
    return "\n".join(lines) + "\n"
