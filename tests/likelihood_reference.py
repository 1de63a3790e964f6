"""A plain numpy implementation of the observation likelihood's cost, gradient and Gauss-Newton
Hessian (tracker/likelihood_kernel.py computes the same in one fused numba kernel): the yardstick
tests/test_likelihood.py checks the kernel against."""

from __future__ import annotations

import dataclasses

import numpy as np

from tracker.likelihood import NodeState, ObservationLikelihood
from tracker.likelihood_kernel import MAX_MATCHES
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
        # The whitened residual W r and its Jacobian W J (FlowTargets.whiten; none: W = I).
        if lik.flow.whiten is None:
            W = np.broadcast_to(np.eye(2), (len(vis), 2, 2))
        else:
            wv = lik.flow.whiten[vis]
            W = np.stack([np.stack([wv[:, 0], wv[:, 1]], -1), np.stack([wv[:, 1], wv[:, 2]], -1)], -2)
        d = np.einsum("nij,nj->ni", W, uv[vis] - lik.flow.target[vis])
        s = (d * d).sum(axis=1)
        # Each vector's own scale: sqrt(sigma^2 + extra_var).
        pots = [dataclasses.replace(fpot, sigma=float(np.sqrt(fpot.sigma**2 + v))) for v in lik.flow.extra_var[vis]]
        rho = np.array([p.rho(si) for p, si in zip(pots, s)])
        d1 = np.array([p.drho(si) for p, si in zip(pots, s)])
        w_par = np.array([p.second_order_weight(si) for p, si in zip(pots, s)]) if prm.second_order_hessian else d1
        rn = np.sqrt(s)
        e = np.where(rn[:, None] > 0, d / np.where(rn > 0, rn, 1.0)[:, None], [1.0, 0.0])
        A = (w_par[:, None, None] * e[:, :, None] * e[:, None, :]
             + d1[:, None, None] * (np.eye(2)[None] - e[:, :, None] * e[:, None, :]))
        Jv = np.einsum("nij,njd->nid", W, J[vis])
        cost += 0.5 * rho.sum()
        g += np.einsum("n,ni,nid->d", d1, d, Jv)
        H += np.einsum("nid,nij,nje->de", Jv, A, Jv)
        measured[vis] = True

    back = labels == NodeLabel.BACK_FACING
    w, h = F.image_size
    with np.errstate(invalid="ignore"):
        off = ~front | (uv[:, 0] < 0) | (uv[:, 1] < 0) | (uv[:, 0] > w - 1) | (uv[:, 1] > h - 1)
    off &= ~(back | measured)
    occ = labels == NodeLabel.OCCLUDED
    off_occ, off, occ = occ & off, off & ~occ, occ & ~off
    unmeasured = ((labels == NodeLabel.CONTOUR) | (labels == NodeLabel.VISIBLE)) & ~measured & ~off
    cost += (pot.nu * (back.sum() + off.sum() + prm.k_unmeasured * unmeasured.sum())
             + pot.nu * (prm.k_occ * occ.sum() + max(prm.k_occ, 1.0) * off_occ.sum()))
    scale = 1.0 / (n * pot.nu)
    return cost * scale, g * scale, H * scale
