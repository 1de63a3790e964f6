"""`simbench bench generate`: generator speed on body-pivot-clutter at 640x480.

End to end (`simbench.generation.generate.generate`: subject, motion, clutter, rendering, ground truth and
PNG writing) against the bare pyrender render time of the same scene in the same run: one full
pyrender render (subject + clutter, every frame) per frame, the obvious renderer. Also the
generator's own render step (the subject z-composited over a once-rendered clutter layer) so the
report shows where the time goes. The scene's skinned twin (body-pivot-clutter-skinned, the same
subject, motion, camera and clutter with one skinned mesh: simbench.generation.skin_mesh) is timed end to end
in the same runs, against the geoms scene, with its own render step (skinning, the GL render with
its garment, the part and triangle maps) and, for both subjects, the set-up before the first frame
(plan_sequence: subject, motion, camera, clutter, and the twin's mesh, weights and garment sway).
Each timing is repeated and the median taken; the first generate of the process (GL context
creation, shader compilation) is a warm-up and not timed. What that leaves out, a user's
`simbench generate` pays: its start-up (interpreter, imports, scene, motion plan, GL context, until
its first frame is done) is timed on the command itself, run as a fresh process, with its whole run.
Wall time and process CPU time are both reported: on a shared machine only the latter is stable.
"""

from __future__ import annotations

import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from simbench.generation.generate import build_renderer, generate, plan_sequence
from simbench.generation.scenes import load_scene

DESCRIPTION = ("generator frames/s end to end vs. bare pyrender render time, geoms and skinned subject "
               "(body-pivot-clutter, 640x480)")
RESULTS_FILE = "results/bench_generate.md"
SCENE, SEED = "body-pivot-clutter", 3
SKINNED_SCENE = f"{SCENE}-skinned"


def _timed(fn) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process: all its threads, llvmpipe's included) of fn()."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


# The generator's tqdm progress bar, "generate <scene>:   1%|▏   | 1/88 [00:04<...]": frames done.
_BAR_COUNT = re.compile(r"\| ?(\d+)/\d+ \[")


def startup(argv: list[str]) -> tuple[float, float, float]:
    """(seconds from the start of process `argv` to its first frame, its whole run's wall seconds,
    its CPU seconds) for a `simbench generate` command line with its progress bar on (not --quiet):
    drawn at every frame here (TQDM_MININTERVAL=0), the bar says when frame 0 is done."""
    env = dict(os.environ, TQDM_MININTERVAL="0", TQDM_MINITERS="1")
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    first, text = None, ""
    while chunk := proc.stderr.read1(4096):
        text = (text + chunk.decode("utf-8", "replace"))[-8192:]
        if first is None and any(int(n) >= 1 for n in _BAR_COUNT.findall(text)):
            first = time.perf_counter() - t0
    status = proc.wait()
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    tail = text.replace("\r", "\n").strip().splitlines()[-1:] or ["no output"]
    if status != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {status}: {tail[0]}")
    if first is None:
        raise RuntimeError(f"{' '.join(argv)} showed no frame done on its progress bar: {tail[0]}")
    return first, wall, (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)


def _render_loop(renderer, plan, parts: bool = False) -> None:
    """Every frame's render (with the part map, and a skinned subject's triangle map, if `parts`),
    a swaying garment's vertices given."""
    for t in range(plan.qpos.shape[0]):
        cloth = {} if plan.garment_track is None else {"garment": plan.garment_track[t]}
        renderer.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=parts, **cloth)


def run(repeats: int = 3) -> str:
    scene, skinned = load_scene(SCENE), load_scene(SKINNED_SCENE)
    T = scene.sequence.num_frames
    w, h = scene.sequence.image_size
    e2e, bare, ours, e2e_skin, fresh, setup, setup_skin, ours_skin = [], [], [], [], [], [], [], []
    with tempfile.TemporaryDirectory(prefix="bench-generate-") as tmp:
        out = Path(tmp) / "seq"
        command = [sys.executable, "-m", "simbench.cli", "generate", SCENE, "--out", str(Path(tmp) / "cli-seq"),
                   "--seed", str(SEED), "--force"]
        generate(scene, out, SEED, force=True, progress=False)  # warm-up
        generate(skinned, out, SEED, force=True, progress=False)  # warm-up of the skinned path's kernels
        for _ in range(repeats):
            e2e.append(_timed(lambda: generate(scene, out, SEED, force=True, progress=False)))
            e2e_skin.append(_timed(lambda: generate(skinned, out, SEED, force=True, progress=False)))
            setup.append(_timed(lambda: plan_sequence(scene, SEED)))
            setup_skin.append(_timed(lambda: plan_sequence(skinned, SEED)))
            plan, plan_skin = plan_sequence(scene, SEED), plan_sequence(skinned, SEED)
            full = build_renderer(plan, composite=False)
            bare.append(_timed(lambda: _render_loop(full, plan)))
            renderer = build_renderer(plan)
            ours.append(_timed(lambda: _render_loop(renderer, plan)))
            renderer_skin = build_renderer(plan_skin)
            ours_skin.append(_timed(lambda: _render_loop(renderer_skin, plan_skin, parts=True)))
            fresh.append(startup(command))
    (e2e_s, e2e_c), (bare_s, bare_c), (ours_s, ours_c), (skin_s, skin_c), (set_s, set_c), (sets_s, sets_c), \
        (ourss_s, ourss_c) = (np.median(np.array(v), axis=0)
                              for v in (e2e, bare, ours, e2e_skin, setup, setup_skin, ours_skin))
    first_s, cli_s, cli_c = np.median(np.array(fresh), axis=0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    info = renderer.info
    rows = [
        ("end to end (generate)", e2e_s, e2e_c),
        ("bare pyrender render, full scene per frame", bare_s, bare_c),
        ("generator render step (subject over cached clutter)", ours_s, ours_c),
        ("set-up before the first frame (plan_sequence)", set_s, set_c),
        (f"end to end, skinned twin (`{SKINNED_SCENE}`)", skin_s, skin_c),
        ("generator render step, skinned twin (skinning, garment; part and triangle maps, as the flow needs)",
         ourss_s, ourss_c),
        ("set-up, skinned twin (plan_sequence: mesh, weights, garment sway too)", sets_s, sets_c),
        ("`simbench generate` as a fresh process, start-up included", cli_s, cli_c),
    ]
    lines = [
        f"# simbench bench generate",
        "",
        f"Scene `{SCENE}` (seed {SEED}): {T} frames at {w}x{h}; medians of {repeats} runs.",
        f"Machine: {os.cpu_count()} CPUs, load average {load:.2f} at the end; {platform.python_implementation()} "
        f"{platform.python_version()}; renderer {info.backend} on {info.gl_renderer} ({info.gl_vendor}).",
        "",
        "| what | wall s | wall ms / frame | frames / s | CPU ms / frame |",
        "|---|---:|---:|---:|---:|",
    ]
    lines += [f"| {name} | {s:.2f} | {1000 * s / T:.1f} | {T / s:.1f} | {1000 * c / T:.1f} |" for name, s, c in rows]
    lines += [f"| `simbench generate` start-up: process start to its first frame | {first_s:.2f} | - | - | - |"]
    lines += [
        "",
        f"Ratio end-to-end / bare render: **{e2e_s / bare_s:.2f}** (target <= 1.5); "
        f"end-to-end frames/s: **{T / e2e_s:.1f}** (target >= 20). End to end over the generator's own "
        f"render step: {e2e_s / ours_s:.2f} (the cost of set-up, ground truth, noise and PNG writing).",
        f"Skinned subject: **{T / skin_s:.1f}** frames/s end to end (target >= 20), "
        f"{skin_s / e2e_s:.2f} x the geoms scene's wall time and {skin_c / e2e_c:.2f} x its CPU time "
        "(mesh set-up, skinning, triangle rasterisation for parts and flow, mesh visibility included); "
        f"of its {1000 * skin_c / T:.0f} CPU ms / frame, {1000 * ourss_c / T:.0f} are its render step and "
        f"{1000 * sets_c / T:.0f} its set-up (amortised over the {T} frames).",
        f"A fresh `simbench generate` process: **{first_s:.2f} s** from its start to its first frame "
        "(interpreter, imports, scene, motion plan, GL context), "
        f"**{T / cli_s:.1f}** frames/s over its whole run.",
        "CPU ms / frame counts every thread of the process (llvmpipe's and the PNG writers'): it does "
        "not depend on what else the machine runs, while wall times do (see the load average).",
        "",
    ]
    return "\n".join(lines)
