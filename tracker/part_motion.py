"""Each body part's image motion between two frames, matched on the pixels the model covers.

A dense flow (DIS) smooths a thin limb's motion into the static background around it: on ci-arm's
fast arm it measures half of the true motion (bench flow). Here each rigid part of the model at the
previous pose is matched on its own. The grey levels of the previous frame at its visible interior
nodes' projections (a template of at most MAX_TEMPLATE nodes) are searched for in the current frame
under a 2D rigid motion: a rotation about the template's centroid (ANGLES_DEG) and a translation
within REACH times the image width, on a coarse grid (about COARSE_STEPS steps each way, on both
frames smoothed over a grid step, so fine texture does not alias between its samples) and then in
one-pixel steps and half-spacing angles around its best, refined to a fraction of a pixel by a
parabola through the scores.
The score is the template's mean Lorentzian of the grey-level residuals (scale GREY_SIGMA), so
pixels the part no longer shows (occluded, off its edge) cost a bounded amount. A part without a
unique match (some motion more than two coarse steps from the best scores within UNIQUENESS times the
best: a limb over a texture like its own) and a part with fewer than MIN_TEMPLATE visible nodes get
no measurement.

`part_motion` is the image side, pure and compiled (numba); tracker.likelihood.part_flow_targets turns
it into the flow term's targets.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

MIN_TEMPLATE = 12
MAX_TEMPLATE = 48
REACH = 1.0 / 16.0
COARSE_STEPS = 10
ANGLES_DEG = tuple(float(a) for a in range(-20, 21, 5))
GREY_SIGMA = 20.0
UNIQUENESS = 1.15


@numba.njit(cache=True, nogil=True)
def _score(img, T, ux, uy, cx, cy, ca, sa, dx, dy, s2) -> float:
    """Mean log(1 + r^2 / s2) of the template T at the points (ux, uy) rotated by (ca, sa) about
    (cx, cy) and moved by (dx, dy), img sampled bilinearly; a point off the image counts as r^2 = s2."""
    h, w = img.shape
    total = 0.0
    for i in range(T.shape[0]):
        x = ca * (ux[i] - cx) + sa * (uy[i] - cy) + cx + dx
        y = -sa * (ux[i] - cx) + ca * (uy[i] - cy) + cy + dy
        if x < 0.0 or y < 0.0 or x >= w - 1.0 or y >= h - 1.0:
            total += np.log(2.0)
            continue
        x0, y0 = int(x), int(y)
        ax, ay = x - x0, y - y0
        v = ((1.0 - ay) * ((1.0 - ax) * img[y0, x0] + ax * img[y0, x0 + 1])
             + ay * ((1.0 - ax) * img[y0 + 1, x0] + ax * img[y0 + 1, x0 + 1]))
        r = v - T[i]
        total += np.log(1.0 + r * r / s2)
    return total / T.shape[0]


@numba.njit(cache=True, nogil=True)
def _match(coarse_img, coarse_T, img, T, ux, uy, reach, step, angles, s2):
    """(angle, dx, dy, cx, cy, coarse, rival, fine) of the best rigid motion of the template T
    (coarse_T: sampled on the smoothed previous frame, matched in coarse_img; see the module
    docstring): coarse, its coarse score; rival, the best coarse score more than two steps away from
    it; fine, its score on the unsmoothed frames (at the best whole pixel)."""
    cx, cy = ux.mean(), uy.mean()
    n = (2 * reach) // step + 1
    coarse = np.empty((angles.shape[0], n, n))
    best, ka, bx, by = np.inf, 0, 0, 0
    for k in range(angles.shape[0]):
        ca, sa = np.cos(angles[k]), np.sin(angles[k])
        for j in range(n):
            for i in range(n):
                s = _score(coarse_img, coarse_T, ux, uy, cx, cy, ca, sa, -reach + i * step, -reach + j * step, s2)
                coarse[k, j, i] = s
                if s < best:
                    best, ka, bx, by = s, k, -reach + i * step, -reach + j * step
    second = np.inf
    for k in range(angles.shape[0]):
        for j in range(n):
            for i in range(n):
                if abs(-reach + i * step - bx) > 2 * step or abs(-reach + j * step - by) > 2 * step:
                    second = min(second, coarse[k, j, i])
    # One-pixel steps within a coarse step of the best, at its angle and every half spacing up to a
    # whole spacing either side (the smoothed frames blur a part's rotation as they blur its texture).
    half = 0.5 * (angles[1] - angles[0]) if angles.shape[0] > 1 else 0.0
    m = 2 * step + 3
    fine = np.empty((5, m, m))
    for k in range(5):
        a = angles[ka] + (k - 2) * half
        ca, sa = np.cos(a), np.sin(a)
        for j in range(m):
            for i in range(m):
                fine[k, j, i] = _score(img, T, ux, uy, cx, cy, ca, sa, bx - step - 1 + i, by - step - 1 + j, s2)
    kf, jf, if_ = 0, 0, 0
    low = np.inf
    for k in range(5):
        for j in range(m):
            for i in range(m):
                if fine[k, j, i] < low:
                    low, kf, jf, if_ = fine[k, j, i], k, j, i
    ox = oy = 0.0
    if 0 < if_ < m - 1:
        den = fine[kf, jf, if_ - 1] - 2.0 * low + fine[kf, jf, if_ + 1]
        if den > 0.0:
            ox = 0.5 * (fine[kf, jf, if_ - 1] - fine[kf, jf, if_ + 1]) / den
    if 0 < jf < m - 1:
        den = fine[kf, jf - 1, if_] - 2.0 * low + fine[kf, jf + 1, if_]
        if den > 0.0:
            oy = 0.5 * (fine[kf, jf - 1, if_] - fine[kf, jf + 1, if_]) / den
    return angles[ka] + (kf - 2) * half, bx - step - 1 + if_ + ox, by - step - 1 + jf + oy, cx, cy, best, second, low


@numba.njit(cache=True, nogil=True)
def _moved_score(img, T, x, y, s2) -> float:
    """_score of the template T at given points (x, y) (NaN: unexplained, as off the image)."""
    h, w = img.shape
    total = 0.0
    for i in range(T.shape[0]):
        if not (0.0 <= x[i] < w - 1.0 and 0.0 <= y[i] < h - 1.0):
            total += np.log(2.0)
            continue
        x0, y0 = int(x[i]), int(y[i])
        ax, ay = x[i] - x0, y[i] - y0
        v = ((1.0 - ay) * ((1.0 - ax) * img[y0, x0] + ax * img[y0, x0 + 1])
             + ay * ((1.0 - ax) * img[y0 + 1, x0] + ax * img[y0 + 1, x0 + 1]))
        r = v - T[i]
        total += np.log(1.0 + r * r / s2)
    return total / T.shape[0]


def _bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x, y = uv[:, 0], uv[:, 1]
    x0, y0 = np.minimum(x.astype(np.int64), w - 2), np.minimum(y.astype(np.int64), h - 2)
    ax, ay = x - x0, y - y0
    return ((1 - ay) * ((1 - ax) * img[y0, x0] + ax * img[y0, x0 + 1])
            + ay * ((1 - ax) * img[y0 + 1, x0] + ax * img[y0 + 1, x0 + 1]))


def part_motion(prev_grey: np.ndarray, grey: np.ndarray, uv: np.ndarray, node_body: np.ndarray, seen: np.ndarray,
                visible: np.ndarray, dense: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(motion (N, 2) pixels, matched (N,) bool): each node's image motion from the previous frame to
    this one, its part's matched rigid motion applied to its previous projection (matched), NaN
    where its part has no measurement.

    prev_grey, grey: (H, W) grey images of the two frames (smoothed alike); uv: (N, 2) the nodes'
    projections at the previous pose (finite where `seen`); node_body (N,): each node's part;
    seen (N,) bool: nodes that get a motion; visible (N,) bool: nodes the template may use (interior
    nodes seen at the previous pose; a subset of seen). dense: (N, 2) another measurement of each
    node's motion (a dense flow's; NaN where it has none), the motion of every seen node whose part
    has no unique match or whose template it explains at least as well as the match does (the
    same score).
    """
    h, w = grey.shape
    reach = max(1, int(round(REACH * w)))
    step = max(1, reach // COARSE_STEPS)
    prev = np.ascontiguousarray(prev_grey, np.float64)
    cur = np.ascontiguousarray(grey, np.float64)
    coarse_prev, coarse_cur = (cv2.GaussianBlur(a, (0, 0), float(step)) if step > 1 else a for a in (prev, cur))
    angles = np.deg2rad(np.array(ANGLES_DEG))
    out = np.full((len(uv), 2), np.nan)
    if dense is not None:
        out[seen] = dense[seen]
    matched = np.zeros(len(uv), bool)
    for b in np.unique(node_body[seen]):
        tpl = np.flatnonzero(visible & (node_body == b))
        if len(tpl) < MIN_TEMPLATE:
            continue
        if len(tpl) > MAX_TEMPLATE:
            tpl = tpl[np.linspace(0, len(tpl) - 1, MAX_TEMPLATE).astype(np.int64)]
        u = np.ascontiguousarray(uv[tpl], np.float64)
        T = _bilinear(prev, u)
        a, dx, dy, cx, cy, score, rival, fine = _match(coarse_cur, _bilinear(coarse_prev, u), cur, T, u[:, 0].copy(),
                                                       u[:, 1].copy(), reach, step, angles, GREY_SIGMA**2)
        nodes = np.flatnonzero(seen & (node_body == b))
        if not rival > UNIQUENESS * score:          # a flat image scores 0 everywhere: no match
            continue
        if dense is not None:
            to = u + dense[tpl]
            if _moved_score(cur, T, to[:, 0].copy(), to[:, 1].copy(), GREY_SIGMA**2) <= fine:
                continue
        matched[nodes] = True
        ca, sa = np.cos(a), np.sin(a)
        x, y = uv[nodes, 0] - cx, uv[nodes, 1] - cy
        out[nodes, 0] = ca * x + sa * y + cx + dx - uv[nodes, 0]
        out[nodes, 1] = -sa * x + ca * y + cy + dy - uv[nodes, 1]
    return out, matched
