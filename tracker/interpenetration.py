"""Body-part interpenetration avoidance (paper section 3.2.4): repulsive potentials between parts.

For every pair of parts (A, B) that may touch (not parent/child, not in SkeletonSpec.adjacent), the
inside-outside function of A is evaluated at B's surface nodes and vice versa, both moving with the
pose. Part A's signed function f = F^(e1/2) - 1 (tracker.superquadric: < 0 inside, a relative
radial distance) is turned into an approximate metric depth by A's smallest semi-axis a_min and
scaled by the decay length `delta`:

    h = f a_min / delta,    P(h) = exp(-h |h|^(p - 1)).

P = 1 on A's surface, exp(-h^p) outside and exp(|h|^p) inside. With the defaults (delta = 1 cm,
p = 2) a node 3 cm outside contributes 1e-4, 4 cm outside (h > H_FAR) is dropped as exactly 0, and
a node 2 cm deep contributes e^4 = 55. Beyond a depth of H_CAP delta the potential continues as its
second-order Taylor expansion, so deep overlaps keep a steep, convex push without overflowing. The
term is E = weight * sum P / N with N the model's node count, a per-node average like the
observation cost.

Derivatives are with respect to the joint DOFs. A node p of B moves relative to A's frame with
velocity (ancestor[B, d] - ancestor[A, d]) * (axis_d x (p - anchor_d)) for a hinge (axis_d for a
slide): DOFs moving both parts cancel. dh/dq = grad_world(h) . velocity; the gradient is
P'(h) dh/dq and the Gauss-Newton Hessian max(P''(h), 0) dh/dq dh/dq^T (the second derivative of h
itself is dropped). Since dh/dq_d = z . xi_d with z = (p x w, w) (w the world gradient of h) and
xi_d the DOF's twist, the kernel sums z and z z^T over a pair's couples and projects onto the DOFs
once per pair, as the likelihood kernel does per body. Culling, all inside the numba kernel:
bounding balls per part pair and per chunk of 16 nodes against A's cutoff sphere and box, then per
node the sphere, the box and a bounding ellipsoid of the cutoff level set, before the superquadric
is evaluated.

The kernel is frame-free (everything it computes is invariant under a rigid motion): a frame
objective passes the camera-frame nodes and part frames it already has, `cost(x)` and `evaluate(x)`
the world ones.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tracker.body_model import BodyModel
from tracker.kinematics import Pose
from tracker.priors import evaluate_term
from tracker.skeleton import SkeletonSpec
from tracker.superquadric import angular_grid, deform, surface, undeform

H_FAR = 4.0   # P(h) < exp(-16) beyond: not evaluated
H_CAP = 3.0   # quadratic continuation of P below h = -H_CAP
_EPS = 1e-9
_CULL_SLACK = 1e-6  # metres: covers the rounding between the culling tests and the per-node tests
_CHUNK = 16         # nodes per culling chunk (consecutive nodes of one part's angular grid)


@numba.njit(cache=True, inline="always")
def _clears(RA, dx, dy, dz, box, reach, r):
    """True when a ball of radius r centred at (dx, dy, dz) (world offset from part A's centre)
    lies wholly outside A's cutoff sphere `reach` or outside its part-frame box (half-extents
    `box`) along one of A's axes (RA: A's part-to-world rotation): then no point of the ball
    passes the per-node tests."""
    if math.sqrt(dx * dx + dy * dy + dz * dz) > reach + r:
        return True
    for i in range(3):
        if abs(RA[0, i] * dx + RA[1, i] * dy + RA[2, i] * dz) > box[i] + r:
            return True
    return False


def interpenetration_pairs(spec: SkeletonSpec) -> np.ndarray:
    """(P, 2) int64 body-index pairs (i < j) checked for interpenetration: all pairs except
    parent/child and `spec.adjacent` (flesh that touches by construction)."""
    names = [b.name for b in spec.bodies]
    excluded = {frozenset(p) for p in spec.adjacent}
    excluded |= {frozenset((b.name, b.parent)) for b in spec.bodies if b.parent}
    pairs = [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))
             if frozenset((names[i], names[j])) not in excluded]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


@numba.njit(cache=True)
def signed_f_grad_point(prm, x, y, z):
    """Signed inside-outside f (< 0 inside) of one part-frame point and df/dp (part frame).

    prm: (9,) superquadric parameters (tracker.superquadric.PARAM_NAMES). Returns (f, gx, gy, gz,
    ok); ok is False where the inverse deformation is undefined (far beyond a taper's apex or the
    bend centre): such points are treated as outside.
    """
    a1, a2, a3, e1, e2, kx, ky, k = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7]
    if e1 == 1.0 and e2 == 1.0 and kx == 0.0 and ky == 0.0 and k == 0.0:
        # Plain ellipsoid (the standard flesh): f = sqrt(F) - 1.
        F = (x / a1) ** 2 + (y / a2) ** 2 + (z / a3) ** 2
        if F <= 0.0:
            return -1.0, 0.0, 0.0, 0.0, True
        r = math.sqrt(F)
        return r - 1.0, x / (a1 * a1 * r), y / (a2 * a2 * r), z / (a3 * a3 * r), True
    c, s = 1.0, 0.0
    x1, y1, z1 = x, y, z
    if k != 0.0:
        c, s = math.cos(prm[8]), math.sin(prm[8])
        rb = c * x + s * y
        one = 1.0 - k * rb
        if one <= _EPS:
            return 1e30, 0.0, 0.0, 0.0, False
        u = math.hypot(one, k * z)
        dr = rb - (2.0 * rb - k * rb * rb - k * z * z) / (1.0 + u)
        x1, y1, z1 = x - dr * c, y - dr * s, math.atan2(k * z, one) / k
    zr = z1 / a3
    tx, ty = 1.0 + kx * zr, 1.0 + ky * zr
    if tx <= _EPS or ty <= _EPS:
        return 1e30, 0.0, 0.0, 0.0, False
    x0, y0, z0 = x1 / tx, y1 / ty, z1
    ax, ay, az = abs(x0) / a1, abs(y0) / a2, abs(z0) / a3
    gg = ax ** (2.0 / e2) + ay ** (2.0 / e2)
    F = az ** (2.0 / e1)
    lead = 0.0
    if gg > 0.0:
        F += gg ** (e2 / e1)
        lead = (2.0 / e1) * gg ** (e2 / e1 - 1.0)
    if F <= 0.0:
        return -1.0, 0.0, 0.0, 0.0, True
    g0x = lead * ax ** (2.0 / e2 - 1.0) * np.sign(x0) / a1
    g0y = lead * ay ** (2.0 / e2 - 1.0) * np.sign(y0) / a2
    g0z = (2.0 / e1) * az ** (2.0 / e1 - 1.0) * np.sign(z0) / a3
    # The gradient in p is J^-T g0 with J = d(deformed)/d(base) = Jb(tapered) Jt(base): first
    # Jt^-T (lower triangular), then Jb^-T = E Jl^-T E^T in the bend plane's (r, w, z) axes.
    vx = g0x / tx
    vy = g0y / ty
    vz = g0z - (kx * x0 / a3) * vx - (ky * y0 / a3) * vy
    if k != 0.0:
        ub = 1.0 - k * (c * x1 + s * y1)
        if ub <= _EPS:
            return 1e30, 0.0, 0.0, 0.0, False
        cg, sg = math.cos(k * z1), math.sin(k * z1)
        wr, ww = c * vx + s * vy, -s * vx + c * vy
        ur, uz = cg * wr + sg * vz / ub, -sg * wr + cg * vz / ub
        vx, vy, vz = c * ur - s * ww, s * ur + c * ww, uz
    fe = F ** (0.5 * e1)
    sc = 0.5 * e1 * fe / F
    return fe - 1.0, vx * sc, vy * sc, vz * sc, True


@numba.njit(cache=True)
def potential(h, power):
    """P(h), P'(h), P''(h) of the repulsive potential exp(-h |h|^(p-1)), continued quadratically
    below -H_CAP."""
    hh = max(h, -H_CAP)
    a = abs(hh)
    gp = -power * a ** (power - 1.0)
    gpp = -power * (power - 1.0) * a ** (power - 2.0) * (1.0 if hh > 0 else -1.0) if a > 0 else 0.0
    P = math.exp(-hh * a ** (power - 1.0))
    P1, P2 = P * gp, P * (gpp + gp * gp)
    if h < -H_CAP:
        t = h + H_CAP
        return P + P1 * t + 0.5 * P2 * t * t, P1 + P2 * t, P2
    return P, P1, P2


@numba.njit(cache=True, nogil=True)
def interpenetration_kernel(pairs, body_chunks, chunk_nodes, chunk_centre, chunk_radius, node_order, nodes, part_R, part_c, prm,
            depth_scale, radius, reach, box, ellipsoid, axes, anchors, is_hinge, ancestor, power, want, g_out, H_out,
            offset, scale, depths):
    """Sum of P over all checked (part, node) couples. If `want`, its gradient and Hessian (D DOFs)
    times `scale` are added into g_out[offset:offset + D] and the matching block of H_out.

    Part b's nodes are node_order[chunk_nodes[c]:chunk_nodes[c + 1]] for its chunks c in
    body_chunks[b]:body_chunks[b + 1]; chunk c lies within chunk_radius[c] of chunk_centre[c]
    (part frame). depths (optional, size > 0): collects (inside part, node, h) rows for tests,
    -1-terminated.
    """
    D = axes.shape[0]
    total = 0.0
    g = np.zeros(D if want else 0)
    H = np.zeros((D, D) if want else (0, 0))
    jac = np.empty(D)
    nz = np.empty(D, np.int64)
    z, zg, M = np.empty(6), np.empty(6), np.empty((6, 6))
    # DOF twists xi_d = (a_d, c_d x a_d) for a hinge (axis a, anchor c), (0, a_d) for a slide.
    xi = np.zeros((D, 6))
    for d in range(D):
        ax_, ay_, az_ = axes[d, 0], axes[d, 1], axes[d, 2]
        if is_hinge[d]:
            cx, cy, cz = anchors[d, 0], anchors[d, 1], anchors[d, 2]
            xi[d, 0], xi[d, 1], xi[d, 2] = ax_, ay_, az_
            xi[d, 3], xi[d, 4], xi[d, 5] = cy * az_ - cz * ay_, cz * ax_ - cx * az_, cx * ay_ - cy * ax_
        else:
            xi[d, 3], xi[d, 4], xi[d, 5] = ax_, ay_, az_
    nrec = 0
    for pi in range(pairs.shape[0]):
        for side in range(2):
            A = pairs[pi, side]
            B = pairs[pi, 1 - side]
            ax0, ay0, az0 = part_c[A, 0], part_c[A, 1], part_c[A, 2]
            RA = part_R[A]
            # B's nodes lie within radius[B] of its centre: if that ball clears A's cutoff, every
            # node fails the per-node tests below, so the pair is skipped without visiting them.
            if _clears(RA, part_c[B, 0] - ax0, part_c[B, 1] - ay0, part_c[B, 2] - az0, box[A], reach[A],
                       radius[B] + _CULL_SLACK):
                continue
            RB = part_R[B]
            # Per pair side, the couples' twist sums (the DOFs that move B relative to A are the
            # same for all of B's nodes): M (6, 6, upper triangle) and zg (6,), projected once.
            if want:
                M[:, :] = 0.0
                zg[:] = 0.0
            touched = False
            for ch in range(body_chunks[B], body_chunks[B + 1]):
                # The same test on each chunk of B's nodes, whose centre is fixed in B's part frame.
                u, v, w = chunk_centre[ch, 0], chunk_centre[ch, 1], chunk_centre[ch, 2]
                if _clears(RA, part_c[B, 0] + RB[0, 0] * u + RB[0, 1] * v + RB[0, 2] * w - ax0,
                           part_c[B, 1] + RB[1, 0] * u + RB[1, 1] * v + RB[1, 2] * w - ay0,
                           part_c[B, 2] + RB[2, 0] * u + RB[2, 1] * v + RB[2, 2] * w - az0,
                           box[A], reach[A], chunk_radius[ch] + _CULL_SLACK):
                    continue
                for kk in range(chunk_nodes[ch], chunk_nodes[ch + 1]):
                    n = node_order[kk]
                    px, py, pz = nodes[n, 0] - ax0, nodes[n, 1] - ay0, nodes[n, 2] - az0
                    if px * px + py * py + pz * pz > reach[A] * reach[A]:
                        continue
                    lx = RA[0, 0] * px + RA[1, 0] * py + RA[2, 0] * pz
                    ly = RA[0, 1] * px + RA[1, 1] * py + RA[2, 1] * pz
                    lz = RA[0, 2] * px + RA[1, 2] * py + RA[2, 2] * pz
                    if abs(lx) > box[A, 0] or abs(ly) > box[A, 1] or abs(lz) > box[A, 2]:
                        continue
                    if (lx / box[A, 0]) ** 2 + (ly / box[A, 1]) ** 2 + (lz / box[A, 2]) ** 2 > ellipsoid[A]:
                        continue
                    f, gx, gy, gz, ok = signed_f_grad_point(prm[A], lx, ly, lz)
                    h = f * depth_scale[A]
                    if not ok or h > H_FAR:
                        continue
                    if depths.shape[0] > 0 and nrec < depths.shape[0] - 1:
                        depths[nrec, 0], depths[nrec, 1], depths[nrec, 2] = A, n, h
                        nrec += 1
                    P, P1, P2 = potential(h, power)
                    total += P
                    if not want:
                        continue
                    # World gradient w of h at the node; dh/dq_d = sgn_d z . xi_d with z = (p x w, w).
                    wx = depth_scale[A] * (RA[0, 0] * gx + RA[0, 1] * gy + RA[0, 2] * gz)
                    wy = depth_scale[A] * (RA[1, 0] * gx + RA[1, 1] * gy + RA[1, 2] * gz)
                    wz = depth_scale[A] * (RA[2, 0] * gx + RA[2, 1] * gy + RA[2, 2] * gz)
                    x, y, zz = nodes[n, 0], nodes[n, 1], nodes[n, 2]
                    z[0], z[1], z[2] = y * wz - zz * wy, zz * wx - x * wz, x * wy - y * wx
                    z[3], z[4], z[5] = wx, wy, wz
                    curv = max(P2, 0.0)
                    for r in range(6):
                        zg[r] += P1 * z[r]
                        cz = curv * z[r]
                        for c in range(r, 6):
                            M[r, c] += cz * z[c]
                    touched = True
            if touched:
                _project_twists(M, zg, xi, ancestor, A, B, jac, nz, g, H)
    if depths.shape[0] > 0:
        depths[nrec, 0] = -1.0
    if want:
        # Scaled first, then added: the rounding of scaling the sums and adding them in numpy.
        for i in range(D):
            g_out[offset + i] += g[i] * scale
            for j in range(D):
                H_out[offset + i, offset + j] += H[i, j] * scale
    return total


@numba.njit(cache=True, inline="always")
def _project_twists(M, zg, xi, ancestor, A, B, jac, nz, g, H):
    """g += P' dh/dq and H += (curvature-weighted) dh/dq dh/dq^T of one pair side from its twist
    sums M (upper triangle) and zg, over the DOFs that move B relative to A."""
    m = 0
    for d in range(xi.shape[0]):
        sgn = (1.0 if ancestor[B, d] else 0.0) - (1.0 if ancestor[A, d] else 0.0)
        if sgn != 0.0:
            jac[m] = sgn
            nz[m] = d
            m += 1
    Mx = np.empty((6, m))
    for i in range(m):
        d = nz[i]
        acc = 0.0
        for r in range(6):
            acc += zg[r] * xi[d, r]
            v = 0.0
            for c in range(6):
                v += (M[r, c] if c >= r else M[c, r]) * xi[d, c]
            Mx[r, i] = v
        g[d] += jac[i] * acc
    for i in range(m):
        for j in range(m):
            v = 0.0
            for r in range(6):
                v += xi[nz[i], r] * Mx[r, j]
            H[nz[i], nz[j]] += jac[i] * jac[j] * v


def _culling_chunks(model: BodyModel, order: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's chunks of up to _CHUNK nodes: body_chunks (B + 1,), chunk_nodes (C + 1,) into
    `order` (the nodes sorted by part), and each chunk's centre (C, 3) and bounding radius (C,) in
    its part's frame."""
    nb = len(model.body_names)
    start = np.searchsorted(model.node_body[order], np.arange(nb + 1))
    body_chunks, chunk_nodes, centres, radii = [0], [], [], []
    for b in range(nb):
        local = (model.node_local[order[start[b]:start[b + 1]]] - model.part_offset[b]) @ model.part_rotation[b]
        for lo in range(0, len(local), _CHUNK):
            pts = local[lo:lo + _CHUNK]
            centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            chunk_nodes.append(start[b] + lo)
            centres.append(centre)
            radii.append(np.linalg.norm(pts - centre, axis=1).max())
        body_chunks.append(len(chunk_nodes))
    chunk_nodes.append(start[nb])
    return (np.array(body_chunks, np.int64), np.array(chunk_nodes, np.int64),
            np.array(centres, float).reshape(-1, 3), np.array(radii, float))


def _cutoff_geometry(model: BodyModel, depth_scale: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per part: the radius (B,) of its sampled surface, and the bounding radius (B,), part-frame
    half-extents (B, 3) `box` and axis-aligned bounding ellipsoid (B,) of the level set h = H_FAR,
    beyond which nodes are not evaluated. The ellipsoid is sum_i (p_i / box_i)^2 <= ellipsoid in
    the part frame: cheaper than the superquadric, it spares most of the box's corners.

    The level set f = c is the deformation of the base superquadric scaled by 1 + c (F0^(e1/2) is
    homogeneous of degree 1), so it is sampled as deform((1 + c) undeform(s)) over a dense angular
    grid of surface points s; 10% slack covers the gaps between samples.
    """
    nb = len(model.body_names)
    radius, reach, box, ellipsoid = np.zeros(nb), np.zeros(nb), np.zeros((nb, 3)), np.zeros(nb)
    eta, omega, _ = angular_grid(32, 64)
    for b in range(nb):
        sel = model.node_body == b
        local = (model.node_local[sel] - model.part_offset[b]) @ model.part_rotation[b]
        sq = model.shape.part(b)
        level = deform(sq, (1.0 + H_FAR / depth_scale[b]) * undeform(sq, surface(sq, eta, omega)[0]))
        radius[b] = np.linalg.norm(local, axis=1).max()
        reach[b] = 1.1 * np.linalg.norm(level, axis=1).max()
        box[b] = 1.1 * np.abs(level).max(axis=0)
        # The same 10% slack in radius: (1.1)^2 times the level set's largest value of the form.
        ellipsoid[b] = 1.21 * float(np.max(np.sum((level / box[b]) ** 2, axis=1)))
    return radius, reach, box, ellipsoid


class InterpenetrationTerm:
    """Interpenetration prior E(q) = weight * sum P / N over the joint vector of `model`.

    The joint vector sits at `offset` in an objective vector of length `dim` (default: the joint
    vector itself). `delta`: decay length (m); `power`: the exponent p. Evaluate with
    `evaluate(x)` / `cost(x)` / `add_to(x, g, H)` (a PriorTerm), or `cost_frames` / `add_frames_to`
    to reuse a forward pass.
    """

    def __init__(self, model: BodyModel, *, delta: float = 0.01, power: float = 2.0, weight: float = 1.0,
                 dim: int | None = None, offset: int = 0):
        if not (delta > 0 and power >= 2.0 and weight >= 0):
            raise ValueError("InterpenetrationTerm: need delta > 0, power >= 2 and weight >= 0")
        self.model, self.delta, self.power, self.weight = model, float(delta), float(power), float(weight)
        self.dim = model.ndof if dim is None else int(dim)
        self.offset = int(offset)
        self.pairs = interpenetration_pairs(model.spec)
        order = np.argsort(model.node_body, kind="stable")
        self._node_order = order.astype(np.int64)
        self._prm = np.ascontiguousarray(model.shape.values, dtype=float)
        a_min = self._prm[:, :3].min(axis=1)
        self._depth_scale = a_min / self.delta
        self._radius, self._reach, self._box, self._ellipsoid = _cutoff_geometry(model, self._depth_scale)
        self._chunks = _culling_chunks(model, self._node_order)
        self.norm = self.weight / model.nnodes
        """weight / N: the factor from the kernel's sum of P to E."""
        # The kernel's arguments that never change, gathered once: an evaluation is tens of
        # microseconds, of which the argument handling would otherwise be a tenth.
        self._geometry = (self.pairs, *self._chunks, self._node_order)
        self._shape = (self._prm, self._depth_scale, self._radius, self._reach, self._box, self._ellipsoid)
        self._joints_args = (model.tree.is_hinge, model.tree.ancestor, self.power)
        self._no_records = np.empty((0, 3))
        self._no_grad = (np.empty(0), np.empty((0, 0)))

    def kernel_geometry(self) -> tuple[tuple, tuple]:
        """The kernel's fixed arguments: (pairs, body_chunks, chunk_nodes, chunk_centre, chunk_radius,
        node_order) and (prm, depth_scale, radius, reach, box, ellipsoid), as interpenetration_kernel
        takes them."""
        return self._geometry, self._shape

    def _frames(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        R = np.ascontiguousarray(pose.rotations @ self.model.part_rotation)
        c = np.einsum("bij,bj->bi", pose.rotations, self.model.part_offset) + pose.origins
        return R, c

    def _run(self, nodes, part_R, part_c, axes, anchors, depths: np.ndarray, g=None, H=None) -> float:
        """The sum of P; with g and H (dim,), (dim, dim), its scaled derivatives are added into them."""
        want = g is not None
        if not want:
            g, H = self._no_grad
        total = interpenetration_kernel(*self._geometry, nodes, part_R, part_c, *self._shape, axes, anchors, *self._joints_args,
                                        want, g, H, self.offset, self.norm, depths)
        return total

    # The term is invariant under a rigid motion of everything, so the *_frames methods take the
    # model in any one frame: nodes (N, 3), part_R (B, 3, 3) and part_c (B, 3) (each part's
    # rotation and centre, tracker.body_model's part frames), DOF axes and anchors (D, 3). A frame
    # objective passes the camera-frame ones it has already computed for visibility.
    def cost_frames(self, nodes, part_R, part_c, axes, anchors) -> float:
        return self.norm * self._run(nodes, part_R, part_c, axes, anchors, self._no_records)

    def add_frames_to(self, nodes, part_R, part_c, axes, anchors, g: np.ndarray, H: np.ndarray) -> float:
        """E, its gradient and Gauss-Newton Hessian added into g (dim,) and H (dim, dim) in place."""
        if g.shape != (self.dim,) or H.shape != (self.dim, self.dim):
            raise ValueError(f"g and H must have shapes ({self.dim},) and ({self.dim}, {self.dim})")
        return self.norm * self._run(nodes, part_R, part_c, axes, anchors, self._no_records, g, H)

    def _joints(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float)[self.offset:self.offset + self.model.ndof]

    def _world(self, x: np.ndarray) -> tuple:
        pose = self.model.forward(self._joints(x))
        R, c = self._frames(pose)
        return np.ascontiguousarray(self.model.nodes_world(pose)[0]), R, c, pose.axes, pose.anchors

    def cost(self, x: np.ndarray) -> float:
        return self.cost_frames(*self._world(x))

    def add_to(self, x: np.ndarray, g: np.ndarray, H: np.ndarray) -> float:
        return self.add_frames_to(*self._world(x), g, H)

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        return evaluate_term(self, x)

    def depths(self, x: np.ndarray, max_records: int = 100000) -> np.ndarray:
        """(K, 3) rows (inside part index, node index, depth h) of every couple within the cutoff;
        h < 0 means the node is inside the part (in units of delta)."""
        rec = np.full((max_records + 1, 3), -1.0)
        self._run(*self._world(x), rec)
        end = int(np.argmax(rec[:, 0] < 0))
        return rec[:end]
