"""Robust error potentials rho(s) on squared residuals s = r^T W r (paper section 3.1.1).

Every potential has rho(0) = 0 and rho'(0) = nu / sigma^2: a central peak of scale `sigma` (pixels)
over a background of outliers of weight `nu`. 'lorentzian' nu*log(1 + s/sigma^2) and 'leclerc'
nu*(1 - exp(-s/sigma^2)) are the paper's robust choices; 'gaussian' (s*nu/sigma^2, plain least
squares) is the non-robust baseline. First and second derivatives give the Gauss-Newton weights:
IRLS uses rho'(s); the second-order weight rho'(s) + 2 s rho''(s) (clamped at 0) is the exact
curvature of rho(r^2) along a residual.

The math lives in one scalar numba function, `rho_terms`, which the likelihood kernel calls
directly by the potential's integer code; the numpy-facing methods loop over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from tracker.errors import InputError

LORENTZIAN, LECLERC, GAUSSIAN = 0, 1, 2
POTENTIALS = {"lorentzian": LORENTZIAN, "leclerc": LECLERC, "gaussian": GAUSSIAN}


@numba.njit(cache=True, inline="always")
def rho_terms(code: int, s: float, sigma2: float, nu: float) -> tuple[float, float, float]:
    """(rho(s), rho'(s), rho''(s)) of potential `code` for a squared residual s >= 0."""
    if code == LORENTZIAN:
        d = sigma2 + s
        return nu * np.log1p(s / sigma2), nu / d, -nu / (d * d)
    if code == LECLERC:
        e = np.exp(-s / sigma2)
        return nu * (1.0 - e), nu * e / sigma2, -nu * e / (sigma2 * sigma2)
    return nu * s / sigma2, nu / sigma2, 0.0


@numba.njit(cache=True)
def _rho_array(code: int, s: np.ndarray, sigma2: float, nu: float) -> np.ndarray:
    out = np.empty((3, s.size))
    flat = s.ravel()
    for i in range(flat.size):
        out[0, i], out[1, i], out[2, i] = rho_terms(code, flat[i], sigma2, nu)
    return out


@dataclass(frozen=True)
class RobustPotential:
    """A named potential with scale `sigma` (same unit as the residual, here pixels) and outlier weight `nu`."""

    name: str
    sigma: float
    nu: float

    @property
    def code(self) -> int:
        """The integer code `rho_terms` (and the likelihood kernel) dispatch on."""
        return POTENTIALS[self.name]

    def _terms(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        if np.any(s < 0):
            raise ValueError("robust potentials take squared residuals s >= 0")
        return _rho_array(self.code, np.ascontiguousarray(s), self.sigma**2, self.nu).reshape((3,) + s.shape)

    def rho(self, s) -> np.ndarray:
        """rho(s), same shape as `s`."""
        return self._terms(s)[0]

    def drho(self, s) -> np.ndarray:
        """d rho / d s, same shape as `s` (the IRLS weight)."""
        return self._terms(s)[1]

    def d2rho(self, s) -> np.ndarray:
        """d^2 rho / d s^2, same shape as `s`."""
        return self._terms(s)[2]

    def second_order_weight(self, s) -> np.ndarray:
        """max(rho'(s) + 2 s rho''(s), 0): d^2 rho(r^2) / dr^2 halved, clamped to keep J^T W J positive."""
        t = self._terms(s)
        return np.maximum(t[1] + 2.0 * np.asarray(s, dtype=float) * t[2], 0.0)


def make_potential(name: str, sigma: float, nu: float, source: str = "objective config") -> RobustPotential:
    """The potential `name` ('lorentzian' | 'leclerc' | 'gaussian'); bad values raise InputError naming `source`."""
    if name not in POTENTIALS:
        raise InputError(source, "potential", f"one of {', '.join(POTENTIALS)}, got {name!r}")
    if not (np.isfinite(sigma) and sigma > 0):
        raise InputError(source, "sigma", f"a positive number of pixels, got {sigma!r}")
    if not (np.isfinite(nu) and nu > 0):
        raise InputError(source, "nu", f"a positive number, got {nu!r}")
    return RobustPotential(name, float(sigma), float(nu))
