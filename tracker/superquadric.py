"""Superquadric ellipsoids with tapering and circular bending (Barr 1984): the tracker's flesh.

One part, in its own frame (z is the long axis), is the superquadric
    s(eta, omega) = (a1 C(eta)^e1 C(omega)^e2, a2 C(eta)^e1 S(omega)^e2, a3 S(eta)^e1)
with signed powers C^e = sign(cos)|cos|^e, then tapered along z,
    T(x, y, z) = ((1 + kx z / a3) x, (1 + ky z / a3) y, z),
then bent circularly: the z axis becomes an arc of curvature k (1/m) in the plane containing z and
the direction (cos alpha, sin alpha, 0), keeping z arc length (Solina & Bajcsy's form of Barr's bend).
Nine shape parameters x_d per part, in PARAM_NAMES order. e1, e2 in (0, 2) keep the part convex
before deformation; |kx|, |ky| < 1 and |k| * (largest cross-section radius) < 1 keep the maps
invertible.

The inside-outside function F(p) = F0(T^-1(B^-1(p))) is < 1 inside, 1 on the surface; the signed
f = F^(e1/2) - 1 (< 0 inside) behaves like a relative radial distance and feeds the
interpenetration potential exp(-f |f|^(p-1)). All functions are pure and vectorised over points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PARAM_NAMES: tuple[str, ...] = ("a1", "a2", "a3", "e1", "e2", "taper_x", "taper_y", "bend_curvature", "bend_angle")
"""x_d of one part: semi-axes (m), squareness exponents, taper factors, bend curvature (1/m), bend angle (rad)."""
NPARAM = len(PARAM_NAMES)
_SERIES = 1e-2  # below this |t|, the small-angle helpers use their Taylor series (exact to 1e-16)


@dataclass(frozen=True)
class Superquadric:
    """One part's shape in its part frame; lengths in metres, angles in radians (see the module doc)."""

    a1: float
    a2: float
    a3: float
    e1: float = 1.0
    e2: float = 1.0
    taper_x: float = 0.0
    taper_y: float = 0.0
    bend_curvature: float = 0.0
    bend_angle: float = 0.0

    def vector(self) -> np.ndarray:
        """(9,) x_d in PARAM_NAMES order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    @staticmethod
    def from_vector(x: np.ndarray) -> "Superquadric":
        x = np.asarray(x, dtype=float)
        if x.shape != (NPARAM,):
            raise ValueError(f"a superquadric has {NPARAM} parameters {PARAM_NAMES}, got shape {x.shape}")
        return Superquadric(*(float(v) for v in x))

    def invalid_reason(self) -> str | None:
        """None if the parameters describe a valid (invertible, convex-before-bending) part, else why not."""
        if min(self.a1, self.a2, self.a3) <= 0:
            return "semi-axes a1, a2, a3 must be positive"
        if not (0 < self.e1 < 2 and 0 < self.e2 < 2):
            return "exponents e1, e2 must lie in (0, 2)"
        if abs(self.taper_x) >= 1 or abs(self.taper_y) >= 1:
            return "taper factors must lie in (-1, 1)"
        reach = max(self.a1 * (1 + abs(self.taper_x)), self.a2 * (1 + abs(self.taper_y)))
        if abs(self.bend_curvature) * reach >= 1:
            return "bend curvature times the largest cross-section radius must be below 1"
        return None


# --- small-angle-safe helpers --------------------------------------------------------------------

def _sinc(t):
    return np.sinc(t / np.pi)


def _dsinc(t):
    """d/dt (sin t / t)."""
    t = np.asarray(t, dtype=float)
    small = np.abs(t) < _SERIES
    ts = np.where(small, 1.0, t)
    exact = (ts * np.cos(ts) - np.sin(ts)) / ts**2
    return np.where(small, -t / 3 + t**3 / 30 - t**5 / 840, exact)


def _cosc(t):
    """(1 - cos t) / t."""
    t = np.asarray(t, dtype=float)
    ts = np.where(t == 0, 1.0, t)
    return np.where(t == 0, 0.0, 2 * np.sin(ts / 2) ** 2 / ts)


def _dcosc(t):
    """d/dt ((1 - cos t) / t)."""
    t = np.asarray(t, dtype=float)
    small = np.abs(t) < _SERIES
    ts = np.where(small, 1.0, t)
    exact = (ts * np.sin(ts) - (1 - np.cos(ts))) / ts**2
    return np.where(small, 0.5 - t**2 / 8 + t**4 / 144 - t**6 / 5760, exact)


def _spow(c, e):
    return np.sign(c) * np.abs(c) ** e


def _log_abs(c):
    return np.log(np.abs(c))


# --- deformations --------------------------------------------------------------------------------

def taper(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) tapered points T(p)."""
    p = np.asarray(p, dtype=float)
    zr = p[..., 2] / sq.a3
    return np.stack([(1 + sq.taper_x * zr) * p[..., 0], (1 + sq.taper_y * zr) * p[..., 1], p[..., 2]], axis=-1)


def untaper(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) T^-1(p)."""
    p = np.asarray(p, dtype=float)
    zr = p[..., 2] / sq.a3
    return np.stack([p[..., 0] / (1 + sq.taper_x * zr), p[..., 1] / (1 + sq.taper_y * zr), p[..., 2]], axis=-1)


def taper_jacobian(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3, 3) dT/dp at undeformed points p."""
    p = np.asarray(p, dtype=float)
    zr = p[..., 2] / sq.a3
    J = np.zeros(p.shape + (3,))
    J[..., 0, 0] = 1 + sq.taper_x * zr
    J[..., 1, 1] = 1 + sq.taper_y * zr
    J[..., 0, 2] = sq.taper_x * p[..., 0] / sq.a3
    J[..., 1, 2] = sq.taper_y * p[..., 1] / sq.a3
    J[..., 2, 2] = 1.0
    return J


def _bend_frame(sq: Superquadric):
    return np.cos(sq.bend_angle), np.sin(sq.bend_angle)


def bend(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) bent points B(p): r -> r + (1 - k r) C, z -> (1 - k r) S with S = sin(kz)/k, C = (1 - cos kz)/k."""
    p = np.asarray(p, dtype=float)
    c, s = _bend_frame(sq)
    k, z = sq.bend_curvature, p[..., 2]
    r = c * p[..., 0] + s * p[..., 1]
    u = 1 - k * r
    dr = u * z * _cosc(k * z)
    return np.stack([p[..., 0] + dr * c, p[..., 1] + dr * s, u * z * _sinc(k * z)], axis=-1)


def unbend(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) B^-1(p), for points on the near side of the bend centre (1 - k r > 0)."""
    p = np.asarray(p, dtype=float)
    c, s = _bend_frame(sq)
    k, zb = sq.bend_curvature, p[..., 2]
    rb = c * p[..., 0] + s * p[..., 1]
    u = np.hypot(1 - k * rb, k * zb)
    r = (2 * rb - k * rb**2 - k * zb**2) / (1 + u)          # (1 - u) / k without cancellation
    z = zb if k == 0 else np.arctan2(k * zb, 1 - k * rb) / k
    dr = rb - r
    return np.stack([p[..., 0] - dr * c, p[..., 1] - dr * s, z], axis=-1)


def bend_jacobian(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3, 3) dB/dp at unbent points p."""
    p = np.asarray(p, dtype=float)
    c, s = _bend_frame(sq)
    k, z = sq.bend_curvature, p[..., 2]
    u = 1 - k * (c * p[..., 0] + s * p[..., 1])
    g = k * z
    cg, sg = np.cos(g), np.sin(g)
    # In (r, w, z) coordinates (r along the bend direction, w across it) the map's Jacobian is
    # [[cos g, 0, u sin g], [0, 1, 0], [-sin g, 0, u cos g]]; rotate it back to (x, y, z).
    E = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Jl = np.zeros(p.shape + (3,))
    Jl[..., 0, 0] = cg
    Jl[..., 0, 2] = u * sg
    Jl[..., 1, 1] = 1.0
    Jl[..., 2, 0] = -sg
    Jl[..., 2, 2] = u * cg
    return E @ Jl @ E.T


def _bend_param_derivs(sq: Superquadric, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) dB/dk and dB/dalpha at unbent points p."""
    c, s = _bend_frame(sq)
    k, z = sq.bend_curvature, p[..., 2]
    r = c * p[..., 0] + s * p[..., 1]
    w = -s * p[..., 0] + c * p[..., 1]
    u = 1 - k * r
    g = k * z
    S, C = z * _sinc(g), z * _cosc(g)
    dr_dk = -r * C + u * z**2 * _dcosc(g)
    dz_dk = -r * S + u * z**2 * _dsinc(g)
    d_k = np.stack([dr_dk * c, dr_dk * s, dz_dk], axis=-1)
    dr = u * C
    # alpha rotates the bend direction: r changes by w, and the displacement direction turns.
    d_r_d_r = np.cos(g) - 1
    d_a = np.stack([d_r_d_r * w * c - dr * s, d_r_d_r * w * s + dr * c, -np.sin(g) * w], axis=-1)
    return d_k, d_a


def deform(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) B(T(p)): taper, then bend."""
    return bend(sq, taper(sq, p))


def undeform(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(..., 3) T^-1(B^-1(p))."""
    return untaper(sq, unbend(sq, p))


# --- the surface ---------------------------------------------------------------------------------

def _base_point(sq: Superquadric, eta, omega) -> np.ndarray:
    ce, se, cw, sw = np.cos(eta), np.sin(eta), np.cos(omega), np.sin(omega)
    return np.stack([sq.a1 * _spow(ce, sq.e1) * _spow(cw, sq.e2),
                     sq.a2 * _spow(ce, sq.e1) * _spow(sw, sq.e2),
                     sq.a3 * _spow(se, sq.e1)], axis=-1)


def _base_normal(sq: Superquadric, eta, omega) -> np.ndarray:
    ce, se, cw, sw = np.cos(eta), np.sin(eta), np.cos(omega), np.sin(omega)
    return np.stack([_spow(ce, 2 - sq.e1) * _spow(cw, 2 - sq.e2) / sq.a1,
                     _spow(ce, 2 - sq.e1) * _spow(sw, 2 - sq.e2) / sq.a2,
                     _spow(se, 2 - sq.e1) / sq.a3], axis=-1)


def surface(sq: Superquadric, eta: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Deformed surface points (..., 3) and unit outward normals (..., 3) at angular coordinates.

    eta in [-pi/2, pi/2] (latitude, towards +z), omega in [-pi, pi) (longitude from +x); part frame.
    """
    eta, omega = np.broadcast_arrays(np.asarray(eta, float), np.asarray(omega, float))
    base = _base_point(sq, eta, omega)
    tapered = taper(sq, base)
    J = bend_jacobian(sq, tapered) @ taper_jacobian(sq, base)
    # Normals transform by the inverse transpose of the deformation's Jacobian (det J > 0).
    n = np.linalg.solve(np.swapaxes(J, -1, -2), _base_normal(sq, eta, omega)[..., None])[..., 0]
    return bend(sq, tapered), n / np.linalg.norm(n, axis=-1, keepdims=True)


def surface_shape_jacobian(sq: Superquadric, eta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """(..., 3, 9) d(surface point)/d(x_d) at fixed angular coordinates, part frame, PARAM_NAMES order."""
    eta, omega = np.broadcast_arrays(np.asarray(eta, float), np.asarray(omega, float))
    ce, se, cw, sw = np.cos(eta), np.sin(eta), np.cos(omega), np.sin(omega)
    base = _base_point(sq, eta, omega)
    x, y, z = base[..., 0], base[..., 1], base[..., 2]
    zero = np.zeros_like(x)
    d_base = np.zeros(base.shape + (5,))
    d_base[..., :, 0] = np.stack([x / sq.a1, zero, zero], axis=-1)
    d_base[..., :, 1] = np.stack([zero, y / sq.a2, zero], axis=-1)
    d_base[..., :, 2] = np.stack([zero, zero, z / sq.a3], axis=-1)
    d_base[..., :, 3] = np.stack([x * _log_abs(ce), y * _log_abs(ce), z * _log_abs(se)], axis=-1)
    d_base[..., :, 4] = np.stack([x * _log_abs(cw), y * _log_abs(sw), zero], axis=-1)
    d_taper = taper_jacobian(sq, base) @ d_base
    # T's explicit dependence on a3 (through z / a3) and on the taper factors.
    zr = z / sq.a3
    d_taper[..., :, 2] += np.stack([-sq.taper_x * zr * x / sq.a3, -sq.taper_y * zr * y / sq.a3, zero], axis=-1)
    tapered = taper(sq, base)
    d_kx = np.stack([zr * x, zero, zero], axis=-1)
    d_ky = np.stack([zero, zr * y, zero], axis=-1)
    out = np.empty(base.shape + (NPARAM,))
    Jb = bend_jacobian(sq, tapered)
    out[..., :, :5] = Jb @ d_taper
    out[..., :, 5] = (Jb @ d_kx[..., None])[..., 0]
    out[..., :, 6] = (Jb @ d_ky[..., None])[..., 0]
    out[..., :, 7], out[..., :, 8] = _bend_param_derivs(sq, tapered)
    return out


# --- inside-outside ------------------------------------------------------------------------------

def _f0_and_grad(sq: Superquadric, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ax, ay, az = (np.abs(p[..., i]) / a for i, a in enumerate((sq.a1, sq.a2, sq.a3)))
    gx, gy = ax ** (2 / sq.e2), ay ** (2 / sq.e2)
    g = gx + gy
    gpos = g > 0
    gs = np.where(gpos, g, 1.0)
    F = np.where(gpos, gs ** (sq.e2 / sq.e1), 0.0) + az ** (2 / sq.e1)
    lead = np.where(gpos, (2 / sq.e1) * gs ** (sq.e2 / sq.e1 - 1), 0.0)
    # |x/a|^(2/e - 1) is 0 at x = 0 for e < 2; written as g_x / |x/a| it would divide by zero.
    grad = np.stack([
        lead * ax ** (2 / sq.e2 - 1) * np.sign(p[..., 0]) / sq.a1,
        lead * ay ** (2 / sq.e2 - 1) * np.sign(p[..., 1]) / sq.a2,
        (2 / sq.e1) * az ** (2 / sq.e1 - 1) * np.sign(p[..., 2]) / sq.a3,
    ], axis=-1)
    return F, grad


def inside_outside(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(...,) F(p) of part-frame points p (..., 3): < 1 inside, 1 on the surface, > 1 outside."""
    return _f0_and_grad(sq, undeform(sq, np.asarray(p, dtype=float)))[0]


def inside_outside_grad(sq: Superquadric, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F(p) (...,) and dF/dp (..., 3) of part-frame points p (..., 3)."""
    base = undeform(sq, np.asarray(p, dtype=float))
    F, g0 = _f0_and_grad(sq, base)
    J = bend_jacobian(sq, taper(sq, base)) @ taper_jacobian(sq, base)
    # dF/dp = J^-T dF0/dbase, since p = deform(base).
    return F, np.linalg.solve(np.swapaxes(J, -1, -2), g0[..., None])[..., 0]


def signed_f(sq: Superquadric, p: np.ndarray) -> np.ndarray:
    """(...,) f = F^(e1/2) - 1 of part-frame points: < 0 inside, 0 on the surface, ~ relative radial distance."""
    return inside_outside(sq, p) ** (sq.e1 / 2) - 1


def signed_f_grad(sq: Superquadric, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f (...,) and df/dp (..., 3); the gradient is set to 0 at the part centre, where f is not differentiable."""
    F, gF = inside_outside_grad(sq, p)
    Fs = np.where(F > 0, F, 1.0)
    scale = np.where(F > 0, (sq.e1 / 2) * Fs ** (sq.e1 / 2 - 1), 0.0)
    return F ** (sq.e1 / 2) - 1, gF * scale[..., None]


# --- sampling ------------------------------------------------------------------------------------

def grid_shape(count: int) -> tuple[int, int]:
    """(n_eta, n_omega) of an angular grid with about `count` nodes: n_eta even, n_omega a multiple of 4.

    With cell-centred samples these parities keep every node off the lines where a cosine or sine
    vanishes, so signed powers and their logarithmic shape derivatives stay finite.
    """
    n_eta = max(2, 2 * int(round(np.sqrt(count / 2) / 2)))
    n_omega = max(4, 4 * int(round(count / n_eta / 4)))
    return n_eta, n_omega


def angular_grid(n_eta: int, n_omega: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell-centred grid: eta (M,), omega (M,), neighbours (M, 4) int64, M = n_eta * n_omega.

    Node m = i * n_omega + j has eta_i = -pi/2 + (i + 1/2) pi / n_eta and
    omega_j = -pi + (j + 1/2) 2 pi / n_omega; neighbours are (eta - 1, eta + 1, omega - 1, omega + 1),
    omega wrapping around, -1 past the poles.
    """
    if n_eta % 2 or n_omega % 4 or n_eta < 2:
        raise ValueError(f"need even n_eta >= 2 and n_omega a multiple of 4, got {n_eta}, {n_omega}")
    i, j = np.meshgrid(np.arange(n_eta), np.arange(n_omega), indexing="ij")
    eta = -np.pi / 2 + (i + 0.5) * np.pi / n_eta
    omega = -np.pi + (j + 0.5) * 2 * np.pi / n_omega
    idx = i * n_omega + j
    nb = np.stack([
        np.where(i > 0, idx - n_omega, -1),
        np.where(i < n_eta - 1, idx + n_omega, -1),
        i * n_omega + (j - 1) % n_omega,
        i * n_omega + (j + 1) % n_omega,
    ], axis=-1)
    return eta.ravel(), omega.ravel(), nb.reshape(-1, 4).astype(np.int64)


def ellipsoid_area(a1: float, a2: float, a3: float) -> float:
    """Surface area (m^2) of an ellipsoid, Knud Thomsen's approximation (relative error < 1.1%)."""
    p = 1.6075
    return float(4 * np.pi * (((a1 * a2) ** p + (a1 * a3) ** p + (a2 * a3) ** p) / 3) ** (1 / p))
