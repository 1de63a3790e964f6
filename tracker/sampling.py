"""Proposal distributions built from a mixture of modes: covariance-scaled and spherical sampling.

Covariance Scaled Sampling (section 4.2, Figure 6 steps 1-2) draws from the mixture with every
covariance inflated by a scale s, so samples reach beyond the basin of the mode they came from, along
the valleys where the cost is shallowest. The shape of the tails is a choice: Gaussian (the paper's
experiments), heavy-tailed Student-t, or a regular pattern along the lowest-curvature (largest
variance) eigen-directions. Spherical sampling (SS, section 7) is the comparison: an isotropic
Gaussian whose volume matches the scaled CSS ellipsoid. Samples outside the joint limits are projected
back onto them, so the sampled distribution respects the physical constraints.

All functions are pure; randomness only comes from the Generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from tracker.mixture import GaussianMixture


class ProposalKind(str, Enum):
    """How samples are spread around each (scaled) mode."""

    GAUSSIAN = "gaussian"
    STUDENT_T = "student_t"
    REGULAR = "regular"
    SPHERICAL = "spherical"


@dataclass(frozen=True)
class Draw:
    """Proposal samples. samples: (N, D) state vectors; component: (N,) int index of the source mode."""

    samples: np.ndarray
    component: np.ndarray


def project_to_bounds(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Samples (..., D) projected onto the box [lower, upper] (the joint limits; +-inf = unbounded)."""
    return np.minimum(np.maximum(x, lower), upper)


def choose_components(rng: np.random.Generator, weights: np.ndarray, n: int) -> np.ndarray:
    """(n,) component indices, each drawn with probability weights[i] (step 2.1)."""
    return rng.choice(weights.size, size=n, p=weights)


def _chol(cov: np.ndarray) -> np.ndarray:
    # The covariances reaching the sampler are regularised (positive definite); the jitter only guards
    # against round-off on nearly singular ones.
    d = cov.shape[0]
    jitter = 1e-12 * max(float(np.trace(cov)) / d, 1e-300)
    return np.linalg.cholesky(0.5 * (cov + cov.T) + jitter * np.eye(d))


def spherical_radius(cov: np.ndarray, scale: float) -> float:
    """Standard deviation R of the sphere whose volume equals the scaled CSS ellipsoid of `cov`.

    The ellipsoid with standard deviations sqrt(s * lambda_k) has volume ∝ prod_k sqrt(s * lambda_k);
    the sphere's is ∝ R^D, so R is their geometric mean: R = sqrt(s) * |cov|^(1 / 2D).
    """
    sign, logdet = np.linalg.slogdet(cov)
    if sign <= 0:
        raise ValueError("spherical_radius needs a positive definite covariance")
    return float(np.sqrt(scale) * np.exp(logdet / (2.0 * cov.shape[0])))


def regular_offsets(cov: np.ndarray, scale: float, n: int, directions: int) -> np.ndarray:
    """(n, D) offsets on a regular pattern along the `directions` largest-variance eigen-directions.

    Points sit at +-k * sqrt(s * lambda) along each direction, k = 1, 2, ..., cycling through the
    directions (largest variance first) and both signs, so n points cover the valleys evenly.
    """
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    order = np.argsort(lam)[::-1][:max(1, min(directions, cov.shape[0]))]
    steps = np.sqrt(scale * np.clip(lam[order], 0.0, None))
    m = order.size
    out = np.empty((n, cov.shape[0]))
    for idx in range(n):
        ring, rest = divmod(idx, 2 * m)
        e, sign = divmod(rest, 2)
        out[idx] = (ring + 1) * (1.0 - 2.0 * sign) * steps[e] * vec[:, order[e]]
    return out


def draw_proposals(rng: np.random.Generator, mixture: GaussianMixture, n: int, scale: float,
                   kind: ProposalKind, lower: np.ndarray, upper: np.ndarray, *,
                   student_dof: float = 3.0, regular_directions: int = 4) -> Draw:
    """N samples from the scaled proposal sum_i pi_i P(mu_i, s Sigma_i), projected onto the limits.

    GAUSSIAN: N(mu_i, s Sigma_i); STUDENT_T: multivariate t with `student_dof` degrees of freedom and
    scale matrix s Sigma_i; REGULAR: the deterministic pattern of `regular_offsets`, each component
    getting a share of points proportional to its weight; SPHERICAL: N(mu_i, R_i^2 I) with R_i from
    `spherical_radius(Sigma_i, s)`. The mixture's covariances must be positive definite.
    """
    kind = ProposalKind(kind)
    d = mixture.dim
    if kind is ProposalKind.REGULAR:
        counts = np.floor(mixture.weights * n).astype(int)
        # Largest remainders first, so the counts sum to n and follow the weights.
        short = n - counts.sum()
        counts[np.argsort(-(mixture.weights * n - counts), kind="stable")[:short]] += 1
        comp = np.repeat(np.arange(mixture.size), counts)
        samples = np.concatenate([
            mixture.means[i] + regular_offsets(mixture.covs[i], scale, int(c), regular_directions)
            for i, c in enumerate(counts) if c > 0
        ]) if n else np.empty((0, d))
        return Draw(project_to_bounds(samples, lower, upper), comp)

    comp = choose_components(rng, mixture.weights, n)
    z = rng.standard_normal((n, d))
    samples = np.empty((n, d))
    for i in np.unique(comp):
        sel = comp == i
        if kind is ProposalKind.SPHERICAL:
            offsets = spherical_radius(mixture.covs[i], scale) * z[sel]
        else:
            offsets = np.sqrt(scale) * z[sel] @ _chol(mixture.covs[i]).T
        samples[sel] = mixture.means[i] + offsets
    if kind is ProposalKind.STUDENT_T:
        # t = gaussian / sqrt(chi2_nu / nu): the same direction, a heavy-tailed radius.
        g = rng.chisquare(student_dof, size=n) / student_dof
        samples = mixture.means[comp] + (samples - mixture.means[comp]) / np.sqrt(g)[:, None]
    return Draw(project_to_bounds(samples, lower, upper), comp)


def gaussian_noise(rng: np.random.Generator, std: np.ndarray, n: int) -> np.ndarray:
    """(n, D) zero-mean Gaussian noise with per-DOF standard deviations `std` (D,)."""
    return rng.standard_normal((n, std.size)) * std
