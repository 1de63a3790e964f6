"""The fused numba kernels of the observation likelihood: association, then cost + gradient + J^T W J.

`associate` searches, for every contour node, along its projected normal and records every edge
match (a local maximum of edge energy along the search line, above a threshold, with a compatible
gradient direction), with its motion-boundary weight W = 1 - k S_p, and fuses them into one target
by probabilistic assignment. `accumulate` evaluates the
cost of eqs. 5-9 for fixed associations and labels and, in the same pass, its gradient and
Gauss-Newton Hessian with respect to the joint DOFs.

Everything is in the camera frame (node positions, DOF axes and anchors), so the projection
Jacobian needs no rotation. Jacobians are never formed per node and DOF. The position Jacobian
column of DOF d at a point p is L(p) xi_d with L(p) = [-[p]_x, I] and the DOF's twist xi_d = (axis, anchor x axis) for a
hinge, (0, axis) for a slide. A residual with gradient q (3,) with respect to the node position then has the twist-space gradient z = (p x q, q) (6,), so each
node adds a rank-1 term w z z^T to a 6x6 matrix M_b and b z to a 6-vector of its body b. Summing
those over the bodies a DOF moves gives g_d = xi_d . sum_b w_b and
H_de = xi_d^T (sum over bodies both move) M_b xi_e: O(N) work per node plus O(B D + D^2) at the end.
Because the bodies two DOFs both move are those moved by the deeper one (a kinematic tree), the
per-pair sums reduce to one per distinct ancestor column (`dof_set`, `pair_set`).

Image conventions (tracker.camera): OpenCV camera frame, pixel (0, 0) at the top-left pixel centre.
"""

from __future__ import annotations

import numba
import numpy as np

from tracker.robust import rho_terms

MAX_MATCHES = 8
"""Edge matches kept per contour node (the nearest along the search line first)."""

_MIN_DEPTH = 1e-6

# What each node contributed (accumulate's node_term output), see tracker.likelihood.CostBreakdown.
TERM_EDGE, TERM_FLOW, TERM_BACK, TERM_OCC, TERM_OFF, TERM_MISS, TERM_NOFLOW = 0, 1, 2, 3, 4, 5, 6
TERM_NAMES = ("edge", "flow", "back_facing", "occluded", "off_image", "contour_no_match", "interior_no_flow")
"""("flow" and "interior_no_flow" are the motion term, whichever measures it: flow and/or brightness.)"""


@numba.njit(cache=True, inline="always")
def _inside(img, x, y):
    h, w = img.shape
    return x >= 0.0 and y >= 0.0 and x <= w - 1.0 and y <= h - 1.0


@numba.njit(cache=True, inline="always")
def _bilinear(img, x, y):
    """img (H, W) sampled at (x, y) pixels; NaN outside the image."""
    if not _inside(img, x, y):
        return np.nan
    return _bilinear_inside(img, x, y)


@numba.njit(cache=True, inline="always")
def _bilinear_inside(img, x, y):
    """img (H, W) sampled at (x, y) pixels, a point known to be inside the image."""
    h, w = img.shape
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    ax = x - x0
    ay = y - y0
    top = img[y0, x0] + ax * (img[y0, x0 + 1] - img[y0, x0])
    bot = img[y0 + 1, x0] + ax * (img[y0 + 1, x0 + 1] - img[y0 + 1, x0])
    return top + ay * (bot - top)


@numba.njit(cache=True, inline="always")
def _bilinear_and_gradient(img, x, y):
    """img (H, W) at (x, y) inside the image, as _bilinear_inside, and the interpolant's own
    derivatives d/dx, d/dy there (so a gradient built on them is exact)."""
    h, w = img.shape
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    ax = x - x0
    ay = y - y0
    i00, i01, i10, i11 = img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]
    top = i00 + ax * (i01 - i00)
    bot = i10 + ax * (i11 - i10)
    return top + ay * (bot - top), (1.0 - ay) * (i01 - i00) + ay * (i11 - i10), bot - top


@numba.njit(cache=True, nogil=True)
def sample_bilinear(img, uv, valid, out):
    """out[i] <- img (H, W) at pixel uv[i] (N, 2) for every i with valid[i] (points inside the image),
    interpolated exactly as accumulate's photometric term interpolates."""
    for i in range(uv.shape[0]):
        if valid[i]:
            out[i] = _bilinear_inside(img, uv[i, 0], uv[i, 1])


@numba.njit(cache=True, inline="always")
def _project(K, p):
    """Pixel (u, v) of camera-frame point p and the gradients of u, (a0, a1, a2), and of v,
    (0, b1, b2), with respect to p; u = v = NaN behind the camera. Scalars only: no allocation."""
    x, y, z = p[0], p[1], p[2]
    if z <= _MIN_DEPTH:
        return np.nan, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0
    iz = 1.0 / z
    u = (K[0, 0] * x + K[0, 1] * y) * iz + K[0, 2]
    v = K[1, 1] * y * iz + K[1, 2]
    return u, v, K[0, 0] * iz, K[0, 1] * iz, -(u - K[0, 2]) * iz, K[1, 1] * iz, -(v - K[1, 2]) * iz


@numba.njit(cache=True, inline="always")
def _same_node(pos, nrm, memo_pos, memo_nrm, i):
    return (pos[i, 0] == memo_pos[i, 0] and pos[i, 1] == memo_pos[i, 1] and pos[i, 2] == memo_pos[i, 2]
            and nrm[i, 0] == memo_nrm[i, 0] and nrm[i, 1] == memo_nrm[i, 1] and nrm[i, 2] == memo_nrm[i, 2])


@numba.njit(cache=True, nogil=True)
def associate(pos, nrm, label, contour_code, K, edge, edge_dir, motion_potential,
              window, edge_threshold, cos_tol, k_motion, sigma2, n_match, match_uv, match_nrm, match_w,
              fused_uv, fused_w, memo_valid, memo_pos, memo_nrm, memo_n_match, memo_match_uv, memo_match_nrm,
              memo_match_w, memo_fused_uv, memo_fused_w):
    """Edge matches of the contour nodes at the linearisation point (written into the match arrays).

    pos, nrm: (N, 3) camera-frame node positions (m) and unit normals; label: (N,) node labels.
    memo_*: earlier results of this kernel on the same feature maps, for the nodes with memo_valid
    (N,) set, at positions memo_pos and normals memo_nrm (each array indexed like its output): a
    contour node exactly there is copied instead of searched (the nodes of bodies no DOF moves).
    edge, edge_dir, motion_potential: (H, W) float32 feature maps. window: search half-length (px).
    sigma2: squared inlier scale of the potential (px^2), the width of the assignment probabilities.
    Outputs: n_match (N,) int64; match_uv (N, MAX_MATCHES, 2) matched pixels; match_nrm (N, 2) the
    unit image normal of the search line; match_w (N, MAX_MATCHES) edge weights W = 1 - k S_p;
    fused_uv (N, 2), fused_w (N,): the matches of each node fused by probabilistic assignment
    (Fig. 3e): match m has probability p_m proportional to W_m exp(-t_m^2 / (2 sigma^2)), t_m its
    offset along the search line; the fused target is the p-weighted mean match and its weight the
    p-weighted mean W. A single fused residual per node keeps clutter (many matches on one line)
    from piling up cost, and the target moves continuously as matches enter or leave the window.
    """
    n_nodes = pos.shape[0]
    ns = 2 * window + 1
    energy = np.empty(ns)
    for i in range(n_nodes):
        n_match[i] = 0
        if label[i] != contour_code:
            continue
        if memo_valid[i] and _same_node(pos, nrm, memo_pos, memo_nrm, i):
            n_match[i] = memo_n_match[i]
            for c in range(2):
                match_nrm[i, c] = memo_match_nrm[i, c]
                fused_uv[i, c] = memo_fused_uv[i, c]
            for m in range(MAX_MATCHES):
                match_uv[i, m, 0] = memo_match_uv[i, m, 0]
                match_uv[i, m, 1] = memo_match_uv[i, m, 1]
                match_w[i, m] = memo_match_w[i, m]
            fused_w[i] = memo_fused_w[i]
            continue
        u, v, a0, a1, a2, b1, b2 = _project(K, pos[i])
        if not np.isfinite(u):
            continue
        # The image normal is the projection of the surface normal: d(u, v)/d(p) . n.
        nu_ = a0 * nrm[i, 0] + a1 * nrm[i, 1] + a2 * nrm[i, 2]
        nv_ = b1 * nrm[i, 1] + b2 * nrm[i, 2]
        norm = np.sqrt(nu_ * nu_ + nv_ * nv_)
        if norm < 1e-12:
            continue
        nx, ny = nu_ / norm, nv_ / norm
        match_nrm[i, 0] = nx
        match_nrm[i, 1] = ny
        # A search line with both ends inside the image lies inside it: no per-sample test.
        if _inside(edge, u - window * nx, v - window * ny) and _inside(edge, u + window * nx, v + window * ny):
            for s in range(ns):
                t = s - window
                energy[s] = _bilinear_inside(edge, u + t * nx, v + t * ny)
        else:
            for s in range(ns):
                t = s - window
                energy[s] = _bilinear(edge, u + t * nx, v + t * ny)
        count = 0
        p_sum, t_sum, w_sum = 0.0, 0.0, 0.0
        # Nearest candidates first, so a full buffer drops the farthest matches.
        for step in range(2 * window - 1):
            off = (step + 1) // 2 if step % 2 == 1 else -(step // 2)
            s = off + window
            e0, e1, e2 = energy[s - 1], energy[s], energy[s + 1]
            if not (e1 > edge_threshold and e1 >= e0 and e1 > e2):  # NaN compares False: off-image
                continue
            curv = e0 - 2.0 * e1 + e2
            t = off + (0.5 * (e0 - e2) / curv if curv < 0.0 else 0.0)
            mx, my = u + t * nx, v + t * ny
            xi, yi = int(mx + 0.5), int(my + 0.5)
            theta = edge_dir[yi, xi]
            if abs(np.cos(theta) * nx + np.sin(theta) * ny) < cos_tol:
                continue
            sp = _bilinear(motion_potential, mx, my)
            w_edge = 1.0 - k_motion * sp
            match_uv[i, count, 0] = mx
            match_uv[i, count, 1] = my
            match_w[i, count] = w_edge
            p = w_edge * np.exp(-0.5 * t * t / sigma2)
            p_sum += p
            t_sum += p * t
            w_sum += p * w_edge
            count += 1
            if count == MAX_MATCHES:
                break
        n_match[i] = count
        if count > 0 and p_sum > 0.0:
            t_bar = t_sum / p_sum
            fused_uv[i, 0] = u + t_bar * nx
            fused_uv[i, 1] = v + t_bar * ny
            fused_w[i] = w_sum / p_sum
        elif count > 0:
            # Every W is 0 (k_motion = 1 far from motion boundaries): the nearest match, weightless.
            fused_uv[i, 0] = match_uv[i, 0, 0]
            fused_uv[i, 1] = match_uv[i, 0, 1]
            fused_w[i] = match_w[i, 0]


@numba.njit(cache=True, inline="always")
def _add_rank1(M, g, b, p, q0, q1, q2, weight, force):
    """M[b] (6, 6, upper triangle) += weight z z^T and g[b] (6,) += force z, z = (p x q, q)."""
    z = (p[1] * q2 - p[2] * q1, p[2] * q0 - p[0] * q2, p[0] * q1 - p[1] * q0, q0, q1, q2)
    for r in range(6):
        g[b, r] += force * z[r]
        wz = weight * z[r]
        for c in range(r, 6):
            M[b, r, c] += wz * z[c]


@numba.njit(cache=True, nogil=True)
def accumulate(pos, node_body, label, codes, K, flow_target, flow_valid, flow_extra2, flow_whiten, template, photo_valid,
               intensity, n_match, fused_uv, match_nrm, fused_w,
               axes, anchors, is_hinge, dof_set, set_mask, pair_set, moved,
               potential, sigma2, flow_sigma2, photo_sigma2, nu, k_occ, unmeasured_cost, width, height, second_order,
               want_derivs, grad, hess, node_term, node_cost, start, start_cost, split):
    """Observation cost (eqs. 5-9, normalised by 1 / (N nu)) for fixed labels and associations.

    codes: (4,) label values (visible, contour, back-facing, occluded). The motion term of a visible
    interior node is the sum of what it has: with flow_valid (N,), the flow residual u - flow_target
    (N, 2 pixels: the node's flow-transported previous position; squared scale flow_sigma2 plus the
    vector's own flow_extra2 (N,) pixels^2), whitened by flow_whiten (N, 3): (W_uu, W_uv, W_vv) of the
    symmetric W, the residual entering as |W r| (the identity: eq. 9's residual); with
    photo_valid (N,), the brightness residual intensity(u) - template (N,) (grey levels; intensity
    (H, W) sampled bilinearly, with the exact derivative of that interpolant; scale photo_sigma2).
    Contour nodes with n_match > 0
    use their fused edge target (fused_uv, fused_w, along the search normal match_nrm; potential
    scale sigma2); back-facing nodes add nu, occluded ones k_occ nu in view and max(k_occ, 1) nu out
    of it (behind the camera, off the width x height image), visible nodes off the image nu, and
    visible nodes without a measurement (a contour node with no edge in its window, an interior
    node without a valid motion measurement) `unmeasured_cost`. With
    `want_derivs`, grad (D,) and hess (D, D) receive the gradient and the Gauss-Newton Hessian:
    IRLS weights rho'(s), or with `second_order` the clamped curvature rho'(s) + 2 s rho''(s)
    along each residual. node_term (N,) int8 and node_cost (N,) float64 receive each node's TERM_*
    code and its unnormalised cost. Returns the cost and the running (unnormalised) sum before node
    `split`. The loop starts at node `start` from the running sum `start_cost`: nodes before it
    are taken as they were when that sum was returned (node_term and node_cost not written there),
    which is exact for nodes that add no derivatives and hold their labels and associations.
    """
    visible_code, contour_code, back_code, occ_code = codes[0], codes[1], codes[2], codes[3]
    n_nodes = pos.shape[0]
    nb = set_mask.shape[1]
    M = np.zeros((nb, 6, 6))
    wb = np.zeros((nb, 6))
    # A body that no DOF moves (`moved` False: the arm model's torso and head) has a constant cost:
    # its twist sums are never read, so its nodes skip the derivative work.
    cost = start_cost
    split_cost = start_cost
    for i in range(start, n_nodes):
        if i == split:
            split_cost = cost
        lab = label[i]
        if lab == back_code:
            cost += nu
            node_term[i], node_cost[i] = TERM_BACK, nu
            continue
        u, v, a0, a1, a2, b1, b2 = _project(K, pos[i])
        off = not np.isfinite(u) or u < 0.0 or v < 0.0 or u > width - 1.0 or v > height - 1.0
        if lab == occ_code:
            # A hidden node is cheap only where the camera looks: out of view (behind the camera,
            # off the image) it costs at least a visible node off the image, so with k_occ < 1
            # moving the body out of view never pays.
            c = max(k_occ, 1.0) * nu if off else k_occ * nu
            cost += c
            node_term[i], node_cost[i] = (TERM_OFF if off else TERM_OCC), c
            continue
        b = node_body[i]
        if lab == contour_code and n_match[i] > 0 and np.isfinite(u):
            nx, ny = match_nrm[i, 0], match_nrm[i, 1]
            w = fused_w[i]
            r = nx * (u - fused_uv[i, 0]) + ny * (v - fused_uv[i, 1])
            s = w * r * r
            rho, d1, d2 = rho_terms(potential, s, sigma2, nu)
            c = 0.5 * rho
            node_term[i] = TERM_EDGE
            force = d1 * w * r
            weight = w * (max(d1 + 2.0 * s * d2, 0.0) if second_order else d1)
            if want_derivs and moved[b]:
                _add_rank1(M, wb, b, pos[i], nx * a0, nx * a1 + ny * b1, nx * a2 + ny * b2, weight, force)
        elif lab == visible_code and np.isfinite(u) and (flow_valid[i] or (photo_valid[i] and _inside(intensity, u, v))):
            c = 0.0
            node_term[i] = TERM_FLOW
            if flow_valid[i]:
                ru = u - flow_target[i, 0]
                rv = v - flow_target[i, 1]
                wuu, wuv, wvv = flow_whiten[i, 0], flow_whiten[i, 1], flow_whiten[i, 2]
                du = wuu * ru + wuv * rv
                dv = wuv * ru + wvv * rv
                s = du * du + dv * dv
                rho, d1, d2 = rho_terms(potential, s, flow_sigma2 + flow_extra2[i], nu)
                c += 0.5 * rho
                if want_derivs and moved[b]:
                    # Split the 2x2 weight into the whitened residual's direction e (curvature
                    # d1 + 2 s d2 when second-order) and its perpendicular (d1): two rank-1 terms,
                    # each on the image-plane functional e^T W.
                    rn = np.sqrt(s)
                    ex, ey = (du / rn, dv / rn) if rn > 0.0 else (1.0, 0.0)
                    w_par = max(d1 + 2.0 * s * d2, 0.0) if second_order else d1
                    pu, pv = ex * wuu + ey * wuv, ex * wuv + ey * wvv
                    qu, qv = -ey * wuu + ex * wuv, -ey * wuv + ex * wvv
                    _add_rank1(M, wb, b, pos[i], pu * a0, pu * a1 + pv * b1, pu * a2 + pv * b2, w_par, d1 * rn)
                    _add_rank1(M, wb, b, pos[i], qu * a0, qu * a1 + qv * b1, qu * a2 + qv * b2, d1, 0.0)
            if photo_valid[i] and _inside(intensity, u, v):
                value, gu, gv = _bilinear_and_gradient(intensity, u, v)
                r = value - template[i]
                s = r * r
                rho, d1, d2 = rho_terms(potential, s, photo_sigma2, nu)
                c += 0.5 * rho
                if want_derivs and moved[b]:
                    # dr/d(u, v) = (gu, gv): the interpolant's own derivative, so the gradient is exact.
                    weight = max(d1 + 2.0 * s * d2, 0.0) if second_order else d1
                    _add_rank1(M, wb, b, pos[i], gu * a0, gu * a1 + gv * b1, gu * a2 + gv * b2, weight, d1 * r)
        elif off:
            c = nu
            node_term[i] = TERM_OFF
        elif lab == contour_code:
            c = unmeasured_cost
            node_term[i] = TERM_MISS
        else:
            c = unmeasured_cost
            node_term[i] = TERM_NOFLOW
        cost += c
        node_cost[i] = c
    if split >= n_nodes:
        split_cost = cost
    scale = 1.0 / (n_nodes * nu)
    if not want_derivs:
        return cost * scale, split_cost
    _reduce(M, wb, axes, anchors, is_hinge, dof_set, set_mask, pair_set, scale, grad, hess)
    return cost * scale, split_cost


@numba.njit(cache=True)
def _reduce(M, wb, axes, anchors, is_hinge, dof_set, set_mask, pair_set, scale, grad, hess):
    """Per-body twist sums -> gradient and Hessian over the DOFs (see the module docstring)."""
    nset, nb = set_mask.shape
    nd = axes.shape[0]
    Ms = np.zeros((nset, 6, 6))
    ws = np.zeros((nset, 6))
    for k in range(nset):
        for b in range(nb):
            if set_mask[k, b]:
                for r in range(6):
                    ws[k, r] += wb[b, r]
                    for c in range(r, 6):
                        Ms[k, r, c] += M[b, r, c]
        for r in range(6):
            for c in range(r):
                Ms[k, r, c] = Ms[k, c, r]
    xi = np.zeros((nd, 6))
    for d in range(nd):
        a = axes[d]
        if is_hinge[d]:
            o = anchors[d]
            xi[d, 0], xi[d, 1], xi[d, 2] = a[0], a[1], a[2]
            xi[d, 3] = o[1] * a[2] - o[2] * a[1]
            xi[d, 4] = o[2] * a[0] - o[0] * a[2]
            xi[d, 5] = o[0] * a[1] - o[1] * a[0]
        else:
            xi[d, 3], xi[d, 4], xi[d, 5] = a[0], a[1], a[2]
    y = np.empty(6)
    for d in range(nd):
        k = dof_set[d]
        acc = 0.0
        for r in range(6):
            acc += xi[d, r] * ws[k, r]
            t = 0.0
            for c in range(6):
                t += Ms[k, r, c] * xi[d, c]
            y[r] = t
        grad[d] = acc * scale
        for e in range(nd):
            if pair_set[d, e] == k:
                t = 0.0
                for r in range(6):
                    t += y[r] * xi[e, r]
                hess[d, e] = t * scale
                hess[e, d] = t * scale
            elif pair_set[d, e] < 0:
                hess[d, e] = 0.0
