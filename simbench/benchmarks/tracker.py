"""`simbench bench tracker`: the speed of the tracker's inner loop on a real frame.

For body34 (~1000 nodes) and arm8 on a 640x480 frame: median time of per-frame feature extraction,
one cost evaluation, one cost + gradient + Gauss-Newton Hessian (the fused kernel alone and the
whole frame objective with forward kinematics and visibility, and its frozen-association view),
a profile of the frozen evaluation (its one compiled call alone, and the parts of that call each
measured on its own, through its Python wrapper), and one local fit (the IRLS fit_frame, and plain minimize on the full cost for comparison) from
starts 0.03 rad off the true pose. (That the kernel computes what a plain numpy implementation does
is a test: tests/test_likelihood.py against tests/likelihood_reference.py.)
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from simbench.generation.generate import generate_first_frames
from simbench.sequence import load_ground_truth
from tracker.body_model import BodyModel
from tracker.features import FeatureExtractor
from tracker.irls import fit_frame
from tracker.objective import FrameObjective, ObjectiveConfig
from tracker.optimizer import minimize
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton
from tracker.visibility import NodeLabel


DESCRIPTION = "tracker inner loop: features, cost, cost+gradient+Hessian, local optimisation"
RESULTS_FILE = "results/bench_tracker.md"
SCENES = (("body-complex-dark", "body34"), ("arm-clutter", "arm8"))


def _median_s(fn, repeats: int, inner: int) -> float:
    """Median over `repeats` rounds of the mean time of `inner` calls, seconds."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return float(np.median(times))


def _real_frames(scene_name: str, tmp: Path):
    """Two consecutive rendered frames of `scene_name` with its camera and ground-truth poses."""
    out = generate_first_frames(scene_name, tmp / scene_name, 3, seed=3)
    return load_sequence_input(out), load_ground_truth(out)


def _measure(scene_name: str, expected_body: str, repeats: int, tmp: Path) -> list[tuple[str, str]]:
    seq, gt = _real_frames(scene_name, tmp)
    if seq.body_model != expected_body:
        raise ValueError(f"scene {scene_name} uses {seq.body_model}, the benchmark expects {expected_body}")
    cam = seq.camera
    model = BodyModel(skeleton(seq.body_model), nodes_total=1000)
    f0, f1 = seq.frame(0), seq.frame(1)
    extractor = FeatureExtractor(image_size=cam.image_size)
    extractor.extract(f0, f1)
    t_feat = _median_s(lambda: extractor.extract(f0, f1), repeats, 10)
    feats = extractor.extract(f0, f1)
    obj = FrameObjective(model, cam, feats, gt.qpos[0], ObjectiveConfig())
    x = gt.qpos[1].copy()
    obj.cost_grad_hess(x)
    state = obj._state(x)[0]
    lik = obj.likelihood
    t_kernel = _median_s(lambda: lik.cost_grad_hess(state), repeats, 200)
    t_kernel_cost = _median_s(lambda: lik.cost(state), repeats, 200)
    t_cost = _median_s(lambda: obj.cost(x), repeats, 50)
    t_cgh = _median_s(lambda: obj.cost_grad_hess(x), repeats, 50)
    frozen = obj.freeze(x)
    lim = np.isfinite(model.lower)
    x_near = x.copy()  # not the anchor itself, whose evaluation the frozen view keeps
    x_near[lim] = np.clip(x[lim] + 1e-3, model.lower[lim], model.upper[lim])
    t_frozen = _median_s(lambda: frozen.cost_grad_hess(x_near), repeats, 50)
    # The profile: the compiled call without the frozen view's Python, and its parts one by one.
    ev, record = obj.evaluator, frozen.record
    t_call = _median_s(lambda: ev.frozen_cost_grad_hess(record, x_near, False), repeats, 50)
    near_state, near_parts = obj._state(x_near)
    t_place = _median_s(lambda: ev.place(x_near, near_state, near_parts), repeats, 50)
    held = dataclasses.replace(near_state, labels=frozen.labels)
    t_obs = _median_s(lambda: lik.evaluate(held, frozen.assoc), repeats, 50)
    g, H = np.zeros(obj.dim), np.zeros((obj.dim, obj.dim))
    frames = (near_state.positions, near_parts.rotations, near_parts.centres, near_state.axes, near_state.anchors)
    t_inter = _median_s(lambda: obj.interpenetration.add_frames_to(*frames, g, H), repeats, 50)
    t_freeze = _median_s(lambda: obj.freeze(x), repeats, 50)
    rng = np.random.default_rng(0)
    starts = []
    for _ in range(max(repeats, 5)):
        x0 = x.copy()
        x0[lim] = np.clip(x[lim] + rng.normal(0.0, 0.03, lim.sum()), model.lower[lim], model.upper[lim])
        starts.append(x0)

    def timed_fits(fit):
        out = []
        for x0 in starts:
            t0 = time.perf_counter()
            r = fit(x0)
            out.append((time.perf_counter() - t0, r.iterations, r.cost_evals))
        return np.median(np.array(out), axis=0)

    t_irls, it_irls, ev_irls = timed_fits(lambda x0: fit_frame(obj, x0))
    t_live, it_live, ev_live = timed_fits(lambda x0: minimize(obj, x0, max_iter=30))
    labels = np.bincount(state.labels, minlength=len(NodeLabel))
    return [
        ("nodes (visible/contour/back/occluded)", f"{model.nnodes} ({'/'.join(map(str, labels))}), {model.ndof} DOFs"),
        ("feature extraction, 640x480 (edges + DIS flow fwd/bwd + checks)", f"{t_feat * 1e3:.1f} ms"),
        ("observation cost, kernel (association + cost)", f"{t_kernel_cost * 1e6:.0f} us"),
        ("observation cost + gradient + GN Hessian, fused numba kernel (association included)", f"{t_kernel * 1e6:.0f} us"),
        ("FrameObjective.cost (FK + nodes + visibility + kernel + priors)", f"{t_cost * 1e6:.0f} us"),
        ("FrameObjective.cost_grad_hess (full: re-labels and re-associates)", f"{t_cgh * 1e6:.0f} us"),
        ("FrozenFrameObjective.cost_grad_hess (labels and edge assignments held)", f"{t_frozen * 1e6:.0f} us"),
        ("of it: the one compiled call (FrameEvaluator.frozen_cost_grad_hess)", f"{t_call * 1e6:.1f} us"),
        ("its parts on their own: forward kinematics + all nodes placed", f"{t_place * 1e6:.1f} us"),
        ("its parts on their own: observation kernel + derivatives, held labels (ObservationLikelihood.evaluate)",
         f"{t_obs * 1e6:.1f} us"),
        ("its parts on their own: interpenetration + derivatives (InterpenetrationTerm.add_frames_to)",
         f"{t_inter * 1e6:.1f} us"),
        ("FrameObjective.freeze (full state + association)", f"{t_freeze * 1e6:.0f} us"),
        ("local fit, IRLS fit_frame (iterations / evaluations, medians)",
         f"{t_irls * 1e3:.1f} ms ({it_irls:.0f} / {ev_irls:.0f})"),
        ("local fit, plain minimize on the full cost, max 30 iterations (iterations / evaluations)",
         f"{t_live * 1e3:.1f} ms ({it_live:.0f} / {ev_live:.0f})"),
    ]


def run(repeats: int) -> str:
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench_tracker_") as tmp:
        for scene_name, body in SCENES:
            rows[body] = _measure(scene_name, body, repeats, Path(tmp))
    names = [r[0] for r in rows["body34"]]
    lines = [
        "# simbench bench tracker",
        "",
        f"Medians of {repeats} rounds on a real rendered frame pair (scenes {', '.join(s for s, _ in SCENES)}, "
        "ground-truth pose of frame 1, default ObjectiveConfig; flow anchored at frame 0's pose).",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
        f"load average at the end {os.getloadavg()[0]:.1f} (other jobs inflate every number).",
        "",
        "| measurement | body34 | arm8 |",
        "|---|---|---|",
    ]
    for i, name in enumerate(names):
        lines.append(f"| {name} | {rows['body34'][i][1]} | {rows['arm8'][i][1]} |")
    return "\n".join(lines) + "\n"
