"""`simbench bench tracker`: the speed of the tracker's inner loop on a real frame.

For body34 (~1000 nodes) and arm8 on a 640x480 frame: median time of per-frame feature extraction,
one cost evaluation, one cost + gradient + Gauss-Newton Hessian (the fused kernel alone and the
whole frame objective with forward kinematics and visibility, and its frozen-association view),
and one local fit (the IRLS fit_frame, and plain minimize on the full cost for comparison) from
starts 0.03 rad off the true pose;
plus the same observation derivatives through a plain numpy path (`reference_observation`, kept
here only as the benchmark's and the tests' yardstick) and the numpy/numba ratio.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from simbench.generate import generate_first_frames
from simbench.sequence import load_ground_truth
from tracker.body_model import BodyModel
from tracker.features import FeatureExtractor
from tracker.likelihood import NodeState, ObservationLikelihood
from tracker.likelihood_kernel import MAX_MATCHES
from tracker.objective import FrameObjective, ObjectiveConfig, fit_frame
from tracker.optimizer import minimize
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton
from tracker.visibility import NodeLabel


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xc, yc = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
    x0 = np.minimum(xc.astype(np.int64), w - 2)
    y0 = np.minimum(yc.astype(np.int64), h - 2)
    ax, ay = xc - x0, yc - y0
    top = img[y0, x0] + ax * (img[y0, x0 + 1] - img[y0, x0])
    bot = img[y0 + 1, x0] + ax * (img[y0 + 1, x0 + 1] - img[y0 + 1, x0])
    return np.where(inside, top + ay * (bot - top), np.nan)


def reference_observation(lik: ObservationLikelihood, state: NodeState, ancestor: np.ndarray):
    """(f, g, H) of `lik` at `state` computed the plain way: dense per-node Jacobians (N, 2, D), a
    vectorised edge search with the probabilistic fusion of each line's matches, and explicit
    J^T W J sums. Same definition as the fused kernel."""
    K, prm, F = lik.camera.K, lik.params, lik.features
    pot = prm.potential
    P, labels = state.positions, state.labels
    n, nd = len(P), len(state.axes)
    z = P[:, 2]
    front = z > 1e-6
    uv = (P @ K.T)[:, :2] / np.where(front, z, 1.0)[:, None]
    Ju = np.zeros((n, 2, 3))
    Ju[:, 0, 0], Ju[:, 0, 1], Ju[:, 0, 2] = K[0, 0] / z, K[0, 1] / z, -(uv[:, 0] - K[0, 2]) / z
    Ju[:, 1, 1], Ju[:, 1, 2] = K[1, 1] / z, -(uv[:, 1] - K[1, 2]) / z
    rel = P[:, None, :] - state.anchors[None]
    cols = np.where(state.is_hinge[None, :, None], np.cross(state.axes[None], rel), state.axes[None])
    Jp = (cols * np.asarray(ancestor, bool)[state.node_body][:, :, None]).transpose(0, 2, 1)   # (N, 3, D)
    J = Ju @ Jp                                                                                 # (N, 2, D)

    cost, g, H = 0.0, np.zeros(nd), np.zeros((nd, nd))
    measured = np.zeros(n, bool)

    # Edge matches of contour nodes (every local maximum along the normal, nearest first).
    contour = np.nonzero((labels == NodeLabel.CONTOUR) & front)[0]
    nimg = np.einsum("nij,nj->ni", Ju[contour], state.normals[contour])
    norm = np.linalg.norm(nimg, axis=1)
    keep = norm > 1e-12
    contour, nimg = contour[keep], nimg[keep] / norm[keep, None]
    win = prm.window_px
    t = np.arange(-win, win + 1)
    sx = uv[contour, 0, None] + t * nimg[:, 0, None]
    sy = uv[contour, 1, None] + t * nimg[:, 1, None]
    E = _bilinear(F.edge.astype(np.float64), sx, sy)
    e0, e1, e2 = E[:, :-2], E[:, 1:-1], E[:, 2:]
    with np.errstate(invalid="ignore"):
        peak = (e1 > prm.edge_threshold) & (e1 >= e0) & (e1 > e2)
        curv = e0 - 2 * e1 + e2
        sub = np.where(curv < 0, 0.5 * (e0 - e2) / np.where(curv < 0, curv, 1.0), 0.0)
    toff = t[1:-1][None, :] + sub
    mx = uv[contour, 0, None] + toff * nimg[:, 0, None]
    my = uv[contour, 1, None] + toff * nimg[:, 1, None]
    xi = np.rint(np.where(peak, mx, 0)).astype(np.int64)
    yi = np.rint(np.where(peak, my, 0)).astype(np.int64)
    theta = F.edge_dir[yi, xi].astype(np.float64)
    cos_tol = np.cos(np.deg2rad(prm.orientation_tol_deg))
    peak &= np.abs(np.cos(theta) * nimg[:, 0, None] + np.sin(theta) * nimg[:, 1, None]) >= cos_tol
    tt = t[1:-1]
    order = np.argsort(2 * np.abs(tt) - (tt > 0), kind="stable")
    for row, i in enumerate(contour):
        sel = order[peak[row, order]][:MAX_MATCHES]
        if sel.size == 0:
            continue
        measured[i] = True
        W = 1.0 - prm.k_motion * _bilinear(F.motion_potential.astype(np.float64), mx[row, sel], my[row, sel])
        # Probabilistic assignment: p ~ W exp(-t^2 / 2 sigma^2) over the offsets t along the line.
        p = W * np.exp(-0.5 * toff[row, sel] ** 2 / pot.sigma**2)
        if p.sum() > 0:
            t_bar, w_bar = np.sum(p * toff[row, sel]) / p.sum(), np.sum(p * W) / p.sum()
        else:
            t_bar, w_bar = toff[row, sel[0]], W[0]
        r = -t_bar  # the fused target is u + t_bar n: the residual along n is n . (u - target)
        s = w_bar * r * r
        d1 = float(pot.drho(s))
        wh = w_bar * (float(pot.second_order_weight(s)) if prm.second_order_hessian else d1)
        Jr = nimg[row] @ J[i]
        cost += 0.5 * float(pot.rho(s))
        g += d1 * w_bar * r * Jr
        H += wh * np.outer(Jr, Jr)

    # Brightness residuals of visible interior nodes (photometric motion term).
    if lik.photometric is not None:
        ppot = dataclasses.replace(pot, sigma=prm.photometric_sigma)
        img = F.intensity.astype(np.float64)
        ih, iw = img.shape
        with np.errstate(invalid="ignore"):
            inside = front & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= iw - 1) & (uv[:, 1] <= ih - 1)
        vis = np.nonzero((labels == NodeLabel.VISIBLE) & lik.photometric.valid & inside)[0]
        x, y = uv[vis, 0], uv[vis, 1]
        x0, y0 = np.minimum(x.astype(np.int64), iw - 2), np.minimum(y.astype(np.int64), ih - 2)
        ax, ay = x - x0, y - y0
        i00, i01, i10, i11 = img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]
        top, bot = i00 + ax * (i01 - i00), i10 + ax * (i11 - i10)
        r = top + ay * (bot - top) - lik.photometric.template[vis]
        grad_uv = np.stack([(1 - ay) * (i01 - i00) + ay * (i11 - i10), bot - top], axis=1)
        s = r * r
        d1 = ppot.drho(s)
        wh = ppot.second_order_weight(s) if prm.second_order_hessian else d1
        Jr = np.einsum("ni,nid->nd", grad_uv, J[vis])
        cost += 0.5 * ppot.rho(s).sum()
        g += (d1 * r) @ Jr
        H += np.einsum("n,nd,ne->de", wh, Jr, Jr)
        measured[vis] = True

    # Flow residuals of visible interior nodes (eq. 9).
    if lik.flow is not None:
        fpot = pot if prm.flow_sigma is None else dataclasses.replace(pot, sigma=prm.flow_sigma)
        vis = np.nonzero((labels == NodeLabel.VISIBLE) & lik.flow.valid & front)[0]
        d = uv[vis] - lik.flow.target[vis]
        s = (d * d).sum(axis=1)
        d1 = fpot.drho(s)
        w_par = fpot.second_order_weight(s) if prm.second_order_hessian else d1
        rn = np.sqrt(s)
        e = np.where(rn[:, None] > 0, d / np.where(rn > 0, rn, 1.0)[:, None], [1.0, 0.0])
        A = (w_par[:, None, None] * e[:, :, None] * e[:, None, :]
             + d1[:, None, None] * (np.eye(2)[None] - e[:, :, None] * e[:, None, :]))
        Jv = J[vis]
        cost += 0.5 * fpot.rho(s).sum()
        g += np.einsum("n,ni,nid->d", d1, d, Jv)
        H += np.einsum("nid,nij,nje->de", Jv, A, Jv)
        measured[vis] = True

    back = labels == NodeLabel.BACK_FACING
    occ = labels == NodeLabel.OCCLUDED
    w, h = F.image_size
    with np.errstate(invalid="ignore"):
        off = ~front | (uv[:, 0] < 0) | (uv[:, 1] < 0) | (uv[:, 0] > w - 1) | (uv[:, 1] > h - 1)
    off &= ~(back | occ | measured)
    unmeasured = ((labels == NodeLabel.CONTOUR) | (labels == NodeLabel.VISIBLE)) & ~measured & ~off
    cost += pot.nu * (back.sum() + off.sum() + prm.k_unmeasured * unmeasured.sum()) + prm.k_occ * pot.nu * occ.sum()
    scale = 1.0 / (n * pot.nu)
    return cost * scale, g * scale, H * scale


DESCRIPTION = "tracker inner loop: features, cost, cost+gradient+Hessian (numba vs numpy), local optimisation"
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
    t_numpy = _median_s(lambda: reference_observation(lik, state, model.tree.ancestor), repeats, 5)
    t_cost = _median_s(lambda: obj.cost(x), repeats, 50)
    t_cgh = _median_s(lambda: obj.cost_grad_hess(x), repeats, 50)
    frozen = obj.freeze(x)
    lim = np.isfinite(model.lower)
    x_near = x.copy()  # not the anchor itself, whose evaluation the frozen view keeps
    x_near[lim] = np.clip(x[lim] + 1e-3, model.lower[lim], model.upper[lim])
    t_frozen = _median_s(lambda: frozen.cost_grad_hess(x_near), repeats, 50)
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
        ("same, plain numpy reference", f"{t_numpy * 1e6:.0f} us"),
        ("numpy / numba ratio", f"{t_numpy / t_kernel:.0f}x"),
        ("FrameObjective.cost (FK + nodes + visibility + kernel + priors)", f"{t_cost * 1e6:.0f} us"),
        ("FrameObjective.cost_grad_hess (full: re-labels and re-associates)", f"{t_cgh * 1e6:.0f} us"),
        ("FrozenFrameObjective.cost_grad_hess (labels and edge assignments held)", f"{t_frozen * 1e6:.0f} us"),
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
