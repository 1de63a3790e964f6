"""Model priors (paper section 3.2) as cost terms with analytic gradients and Gauss-Newton Hessians.

Every term acts on a slice of an objective's parameter vector (given by `index`) and evaluates to
(f, g (dim,), H (dim, dim)) over the whole vector, so an objective simply adds its terms up.

- `AnthropometricPrior`: the Gaussian N(mu_an, Sigma_an) on internal proportions x_i (and any
  shape parameters) around the standard humanoid, f = 1/2 (x - mu)^T Sigma^-1 (x - mu). Left-right
  symmetry is structural: the skeleton shares one length group between the two sides, so only one
  side's parameters exist.
- `StabiliserPrior`: the long-tailed "sticky" prior on hard-to-observe DOFs (clavicles, spine:
  JointSpec.stabilise). Per DOF a Lorentzian (Cauchy / Student-t with one degree of freedom) on the
  deviation d from the default value, f = w log(1 + d^2 / sigma^2): Gaussian with variance
  sigma^2 / (2 w) near the default, but its pull 2 w d / (sigma^2 + d^2) fades beyond sigma, so
  strong observations unstick the DOF. Its Hessian is the IRLS / Gauss-Newton one,
  2 w / (sigma^2 + d^2) (always positive, unlike the exact second derivative beyond sigma).
- `rest_prior`: an AnthropometricPrior on the other limb angles, N(rest, sd^2), that the
  initialization uses so that an angle the clicks hardly see stays near rest.
- Hard box constraints (joint limits from `SkeletonSpec.bounds()`, and `proportion_bounds` for the
  10%-around-standard box used at initialization) are the optimizer's business, not cost terms.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Protocol, Sequence

import numba
import numpy as np

from tracker.skeleton import STANDARD_STATURE_M, SkeletonSpec

STATURE_SD_M = 0.07
"""Population standard deviation of adult stature (metres), the prior's spread on stature."""

SCALE_SD = 0.05
"""Standard deviation of a segment-length scale around 1 (the 10% box is then two sigmas)."""


class PriorTerm(Protocol):
    dim: int

    def cost(self, x: np.ndarray) -> float: ...

    def add_to(self, x: np.ndarray, g: np.ndarray, H: np.ndarray) -> float:
        """Add the term's gradient into g (dim,) and its Gauss-Newton Hessian into H (dim, dim), in
        place (an objective sums its terms without a dense temporary per term); return its value."""

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]: ...


def evaluate_term(term: PriorTerm, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(f, g (dim,), H (dim, dim)) of one term on its own."""
    g, H = np.zeros(term.dim), np.zeros((term.dim, term.dim))
    return term.add_to(x, g, H), g, H


def _check_index(index: np.ndarray, dim: int, n: int, what: str) -> np.ndarray:
    index = np.asarray(index, dtype=np.int64).reshape(-1)
    if index.size != n:
        raise ValueError(f"{what}: index has {index.size} entries for {n} parameters")
    if index.size and (index.min() < 0 or index.max() >= dim or np.unique(index).size != index.size):
        raise ValueError(f"{what}: index must hold distinct positions in [0, {dim})")
    return index


@dataclass(frozen=True)
class AnthropometricPrior:
    """Gaussian prior f = 1/2 (x[index] - mean)^T precision (x[index] - mean).

    dim: length of the objective's vector. index: (P,) int positions of the prior's parameters in
    it. mean: (P,) in the parameters' units. precision: (P, P) symmetric positive definite, the
    inverse covariance Sigma_an^-1.
    """

    dim: int
    index: np.ndarray
    mean: np.ndarray
    precision: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "index", _check_index(self.index, self.dim, len(self.mean), "AnthropometricPrior"))
        object.__setattr__(self, "mean", np.asarray(self.mean, dtype=float))
        P = np.asarray(self.precision, dtype=float)
        if P.shape != (self.mean.size,) * 2 or not np.allclose(P, P.T):
            raise ValueError("AnthropometricPrior: precision must be a symmetric (P, P) matrix")
        object.__setattr__(self, "precision", P)

    def cost(self, x: np.ndarray) -> float:
        d = x[self.index] - self.mean
        return 0.5 * float(d @ self.precision @ d)

    def add_to(self, x: np.ndarray, g: np.ndarray, H: np.ndarray) -> float:
        d = x[self.index] - self.mean
        Pd = self.precision @ d
        g[self.index] += Pd
        H[np.ix_(self.index, self.index)] += self.precision
        return 0.5 * float(d @ Pd)

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        return evaluate_term(self, x)


def standard_proportions(names: Sequence[str]) -> np.ndarray:
    """The standard humanoid's value of each named proportion: 'stature' (m) or a length scale (1)."""
    return np.array([STANDARD_STATURE_M if n == "stature" else 1.0 for n in names])


def anthropometric_prior(dim: int, index: np.ndarray, names: Sequence[str], *,
                         stature_sd: float = STATURE_SD_M, scale_sd: float = SCALE_SD,
                         mean: np.ndarray | None = None) -> AnthropometricPrior:
    """Independent Gaussian prior on the named proportions (PROPORTION_NAMES entries) at `index`.

    The mean defaults to the standard humanoid; stature gets `stature_sd` (m), every length scale
    `scale_sd` (relative).
    """
    mu = standard_proportions(names) if mean is None else np.asarray(mean, dtype=float)
    sd = np.array([stature_sd if n == "stature" else scale_sd for n in names])
    return AnthropometricPrior(dim, np.asarray(index), mu, np.diag(1.0 / sd ** 2))


@dataclass(frozen=True)
class StabiliserPrior:
    """Sticky Lorentzian prior: f = sum_k weight log(1 + (x[index_k] - mean_k)^2 / sigma_k^2).

    dim: objective length; index: (S,) int positions of the stabilised DOFs; mean: (S,) default
    values (radians); sigma: (S,) radians, the width of the sticky core; weight: dimensionless.
    """

    dim: int
    index: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "index", _check_index(self.index, self.dim, len(self.mean), "StabiliserPrior"))
        object.__setattr__(self, "mean", np.asarray(self.mean, dtype=float))
        sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), self.mean.shape).copy()
        if np.any(sigma <= 0) or not self.weight >= 0:
            raise ValueError("StabiliserPrior: sigma must be positive and weight non-negative")
        object.__setattr__(self, "sigma", sigma)

    def cost(self, x: np.ndarray) -> float:
        return float(stabiliser_cost(np.ascontiguousarray(x, dtype=float), self.index, self.mean, self.sigma,
                                     float(self.weight)))

    def add_to(self, x: np.ndarray, g: np.ndarray, H: np.ndarray) -> float:
        # Compiled: it runs in every objective evaluation, where a dozen small numpy calls cost
        # more than the observation kernel's per-node work on some poses.
        return stabiliser_add(np.asarray(x, dtype=float), self.index, self.mean, self.sigma, float(self.weight), g, H)

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        return evaluate_term(self, x)


@numba.njit(cache=True, nogil=True)
def stabiliser_cost(x, index, mean, sigma, weight):
    """StabiliserPrior's f at x (D,): weight sum_k log1p((d_k / sigma_k)^2), summed in index order."""
    f = 0.0
    for k in range(index.size):
        t = (x[index[k]] - mean[k]) / sigma[k]
        f += math.log1p(t * t)
    return weight * f


@numba.njit(cache=True, nogil=True)
def stabiliser_add(x, index, mean, sigma, weight, g, H):
    """StabiliserPrior's f at x (D,), its gradient and Gauss-Newton Hessian added into g and H."""
    f = 0.0
    for k in range(index.size):
        i = index[k]
        d = x[i] - mean[k]
        denom = sigma[k] * sigma[k] + d * d
        g[i] += 2.0 * weight * d / denom
        H[i, i] += 2.0 * weight / denom
        f += math.log1p(d * d / (sigma[k] * sigma[k]))
    return weight * f


def stabiliser_prior(spec: SkeletonSpec, *, sigma: float = 0.1, weight: float = 1.0,
                     dim: int | None = None, offset: int = 0) -> StabiliserPrior:
    """The sticky prior on `spec`'s stabilised DOFs (JointSpec.stabilise), default value 0 (the
    upright rest pose) clipped into each DOF's range. The DOFs sit at `offset` + their model index in
    a vector of length `dim` (default: the joint vector itself)."""
    dim = spec.ndof if dim is None else dim
    idx = np.array([k for k, j in enumerate(spec.joints) if j.stabilise], dtype=np.int64)
    return StabiliserPrior(dim, idx + offset, _rest_values(spec, idx), np.full(idx.size, sigma), weight)


def rest_prior(spec: SkeletonSpec, sd_rad: float, dim: int) -> AnthropometricPrior:
    """Gaussian prior N(rest, sd_rad^2) on every limb angle of `spec` (not the root's, nor the
    stabilised DOFs, which have their own prior), rest = 0 clipped into the joint's range, in a
    vector of length `dim` whose first spec.ndof entries are the joint vector."""
    idx = np.array([k for k, j in enumerate(spec.joints) if j.range is not None and not j.stabilise], dtype=np.int64)
    return AnthropometricPrior(dim, idx, _rest_values(spec, idx), np.eye(idx.size) / sd_rad**2)


def _rest_values(spec: SkeletonSpec, idx: np.ndarray) -> np.ndarray:
    """The rest pose (0, clipped into each joint's range) of the DOFs idx of `spec`."""
    return np.array([float(np.clip(0.0, *spec.joints[k].range)) if spec.joints[k].range else 0.0 for k in idx])


def proportion_bounds(standard: np.ndarray, fraction: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) box of +-`fraction` around `standard` (positive values), for initialization."""
    standard = np.asarray(standard, dtype=float)
    if np.any(standard <= 0) or not 0 <= fraction < 1:
        raise ValueError("proportion_bounds: values must be positive and 0 <= fraction < 1")
    return standard * (1.0 - fraction), standard * (1.0 + fraction)
