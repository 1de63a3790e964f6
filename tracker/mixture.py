"""Gaussian mixtures of pose modes: the distribution every multi-hypothesis tracker propagates.

Section 3.3 of the paper represents the posterior as separate modes m_i = (mu_i, Sigma_i, pi_i), the
result of local optimization, so modes are either separated or confounded. This module holds the
mixture itself and the pure operations Figure 6 needs on it: the Bhattacharyya distance used to match
new modes to old ones (step 5), merging of samples that converged to the same mode (step 2.3),
pruning to the K best (step 4) and normalisation (step 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from tracker.optimizer import cholesky_in_place


@dataclass(frozen=True)
class GaussianMixture:
    """A weighted set of K Gaussian modes in the D-dimensional state (joint-angle) space.

    means: (K, D) mode means (radians for hinge DOFs, metres for slide DOFs).
    covs: (K, D, D) symmetric positive semi-definite covariances, same units squared.
    weights: (K,) non-negative, summing to one (K >= 1).
    """

    means: np.ndarray
    covs: np.ndarray
    weights: np.ndarray

    def __post_init__(self):
        k, d = self.means.shape
        if self.covs.shape != (k, d, d) or self.weights.shape != (k,):
            raise ValueError(f"mixture shapes disagree: means {self.means.shape}, covs {self.covs.shape}, "
                             f"weights {self.weights.shape}")
        if k == 0:
            raise ValueError("a mixture needs at least one mode")

    @property
    def size(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @classmethod
    def single(cls, mean: np.ndarray, cov: np.ndarray) -> "GaussianMixture":
        """One mode with weight one."""
        return cls(np.asarray(mean, float)[None], np.asarray(cov, float)[None], np.ones(1))

    def order(self) -> np.ndarray:
        """Mode indices by decreasing weight (stable, so ties keep their order)."""
        return np.argsort(-self.weights, kind="stable")

    def take(self, idx: np.ndarray) -> "GaussianMixture":
        """The modes `idx` with their weights renormalised."""
        idx = np.asarray(idx, dtype=int)
        return GaussianMixture(self.means[idx], self.covs[idx], normalize_weights(self.weights[idx]))


def normalize_weights(w: np.ndarray) -> np.ndarray:
    """`w` / sum(w); all-zero (or non-finite) weights become uniform rather than NaN."""
    w = np.asarray(w, dtype=float)
    total = w.sum()
    if not np.isfinite(total) or total <= 0.0:
        return np.full(w.shape, 1.0 / w.size)
    return w / total


def weights_from_costs(costs: np.ndarray, temperature: float) -> np.ndarray:
    """Normalised posterior weights pi_j ∝ exp(-cost_j / temperature) (costs are negative log likelihoods).

    Shifted by the minimum cost first so that large costs do not underflow to all-zero weights.
    """
    c = np.asarray(costs, dtype=float)
    finite = np.isfinite(c)
    if not finite.any():
        return np.full(c.shape, 1.0 / c.size)
    z = np.where(finite, -(c - c[finite].min()) / temperature, -np.inf)
    return normalize_weights(np.exp(z))


def log_weights_normalize(logw: np.ndarray) -> np.ndarray:
    """Normalised weights from unnormalised log weights (log-sum-exp stable)."""
    logw = np.asarray(logw, dtype=float)
    m = np.max(logw)
    if not np.isfinite(m):
        return np.full(logw.shape, 1.0 / logw.size)
    return normalize_weights(np.exp(logw - m))


def bhattacharyya_distance(mu_a: np.ndarray, cov_a: np.ndarray, mu_b: np.ndarray, cov_b: np.ndarray,
                           *, mean_factor: float = 0.125) -> float:
    """Bhattacharyya distance between N(mu_a, cov_a) and N(mu_b, cov_b).

    B = mean_factor * dmu^T [(Sa + Sb)/2]^-1 dmu + 1/2 log(|(Sa + Sb)/2| / sqrt(|Sa| |Sb|)).
    The textbook distance has mean_factor = 1/8; Figure 6 of the paper prints the Mahalanobis term
    without it (mean_factor = 1), which weights separation of the means more. Covariances must be
    positive definite (regularise singular ones before calling).
    """
    mu_a, mu_b = np.atleast_1d(np.asarray(mu_a, float)), np.atleast_1d(np.asarray(mu_b, float))
    return float(bhattacharyya_table(mu_a[None], np.asarray(cov_a, float)[None], mu_b[None],
                                     np.asarray(cov_b, float)[None], mean_factor=mean_factor)[0, 0])


def bhattacharyya_table(means_a: np.ndarray, covs_a: np.ndarray, means_b: np.ndarray, covs_b: np.ndarray,
                        *, mean_factor: float) -> np.ndarray:
    """(Ka, Kb) Bhattacharyya distances between the modes (Ka, D), (Ka, D, D) and (Kb, D), (Kb, D, D)
    (as bhattacharyya_distance). Raises ValueError unless every covariance involved is positive definite."""
    table = _bhattacharyya_kernel(np.ascontiguousarray(means_a, float), np.ascontiguousarray(covs_a, float),
                                  np.ascontiguousarray(means_b, float), np.ascontiguousarray(covs_b, float),
                                  float(mean_factor))
    if not np.isfinite(table).all():
        raise ValueError("Bhattacharyya distance: a covariance is not positive definite")
    return table


@numba.njit(cache=True, inline="always")
def _cholesky_logdet(a) -> float:
    """Lower Cholesky factor of the symmetric `a` in place (tracker.optimizer's); returns log|a|,
    NaN unless `a` is positive definite."""
    if not cholesky_in_place(a, 0.0):
        return np.nan
    logdet = 0.0
    for j in range(a.shape[0]):
        logdet += 2.0 * np.log(a[j, j])
    return logdet


@numba.njit(cache=True)
def _bhattacharyya_kernel(means_a, covs_a, means_b, covs_b, mean_factor):
    # Small dense factorizations by hand: a LAPACK call per pair costs more in dispatch than in
    # arithmetic at these sizes (D = 8 to 34, a few dozen pairs per frame).
    ka, d = means_a.shape
    kb = means_b.shape[0]
    work = np.empty((d, d))
    logdet_a, logdet_b = np.empty(ka), np.empty(kb)
    for j in range(ka):
        work[:] = covs_a[j]
        logdet_a[j] = _cholesky_logdet(work)
    for i in range(kb):
        work[:] = covs_b[i]
        logdet_b[i] = _cholesky_logdet(work)
    y = np.empty(d)
    out = np.empty((ka, kb))
    for j in range(ka):
        for i in range(kb):
            for r in range(d):
                for c in range(r + 1):
                    work[r, c] = 0.5 * (covs_a[j, r, c] + covs_b[i, r, c])
            logdet_s = _cholesky_logdet(work)
            # Mahalanobis term dmu^T S^-1 dmu = |L^-1 dmu|^2 by forward substitution.
            maha = 0.0
            for r in range(d):
                s = means_a[j, r] - means_b[i, r]
                for c in range(r):
                    s -= work[r, c] * y[c]
                y[r] = s / work[r, r]
                maha += y[r] * y[r]
            out[j, i] = mean_factor * maha + 0.5 * (logdet_s - 0.5 * (logdet_a[j] + logdet_b[i]))
    return out


def match_to_prior(new: GaussianMixture, prior: GaussianMixture, *, mean_factor: float) -> np.ndarray:
    """Figure 6 step 5: for each new mode j (in order of decreasing weight) the closest prior mode i.

    Closeness is the Bhattacharyya distance; a matched prior mode is discarded from further
    consideration. When more new modes survive than there are prior modes (a mode split), the pool
    of prior modes is refilled so that every new mode inherits the weight of its closest ancestor.
    Returns (K_new,) int indices into `prior`.
    """
    dist = bhattacharyya_table(new.means, new.covs, prior.means, prior.covs, mean_factor=mean_factor)
    match = np.empty(new.size, dtype=int)
    available = np.ones(prior.size, dtype=bool)
    for j in new.order():
        if not available.any():
            available[:] = True
        i = int(np.argmin(np.where(available, dist[j], np.inf)))
        match[j] = i
        available[i] = False
    return match


def log_density(mixture: GaussianMixture, x: np.ndarray) -> np.ndarray:
    """log sum_i pi_i N(x_n; mu_i, Sigma_i) at the points x (N, D): (N,). Covariances must be positive definite."""
    x = np.atleast_2d(np.asarray(x, float))
    d = mixture.dim
    terms = np.empty((x.shape[0], mixture.size))
    for i in range(mixture.size):
        chol = np.linalg.cholesky(mixture.covs[i])
        y = np.linalg.solve(chol, (x - mixture.means[i]).T)
        logdet = 2.0 * np.sum(np.log(np.diag(chol)))
        with np.errstate(divide="ignore"):
            terms[:, i] = np.log(mixture.weights[i]) - 0.5 * (np.sum(y * y, axis=0) + logdet + d * np.log(2 * np.pi))
    m = np.max(terms, axis=1, keepdims=True)
    return (m + np.log(np.sum(np.exp(terms - m), axis=1, keepdims=True)))[:, 0]


def reweight_by_prior(new: GaussianMixture, prior: GaussianMixture, *, mean_factor: float
                      ) -> tuple[GaussianMixture, np.ndarray]:
    """Figure 6 steps 5-6: pi_j <- pi_j * pi_prior[match(j)], renormalised. Returns (mixture, match)."""
    match = match_to_prior(new, prior, mean_factor=mean_factor)
    w = normalize_weights(new.weights * prior.weights[match])
    return GaussianMixture(new.means, new.covs, w), match


def near_any(x: np.ndarray, points: np.ndarray, tol: np.ndarray) -> bool:
    """Whether optimizer end point `x` (D,) is the same minimum as any row of `points` (M, D, M >= 0):
    every |x - point| within `tol` (D,)."""
    points = np.asarray(points, float).reshape(-1, np.size(x))
    return bool(np.any(np.all(np.abs(points - np.asarray(x)) <= tol, axis=1)))


def distinct_indices(points: np.ndarray, costs: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Indices of the distinct minima among optimized `points` (N, D), lowest cost kept per group.

    Points are visited by increasing cost; one is kept unless it lies within `tol` (D,) of a point
    already kept (step 2.3: "if the mode has been previously found, discard it").
    """
    points = np.asarray(points, float)
    kept: list[int] = []
    for n in np.argsort(np.asarray(costs, float), kind="stable"):
        if not np.isfinite(costs[n]):
            continue
        if not near_any(points[n], points[kept], tol):
            kept.append(int(n))
    return np.array(kept, dtype=int)


def regularize_covariance(cov: np.ndarray, floor: np.ndarray, ceiling: np.ndarray) -> np.ndarray:
    """`cov` (D, D) with its standard deviations bounded to [floor, ceiling] (D,) per DOF.

    Works in coordinates scaled by `ceiling`, where the eigenvalues are clipped to at most one, then
    adds the floor variance. Singular covariances (active joint limits, unobserved DOFs) become
    positive definite; unbounded valleys of a flat cost no longer send samples to infinity.
    """
    cov = 0.5 * (cov + cov.T)
    scale = np.asarray(ceiling, float)
    c = cov / np.outer(scale, scale)
    # LAPACK's plain QR driver: numpy's eigh goes through a threaded path that costs 1-15 ms on a
    # busy machine for D = 30, against 0.1 ms here, and every mode of every frame passes through.
    lam, vec = scipy.linalg.eigh(c, driver="ev", check_finite=False)
    lam = np.clip(lam, 0.0, 1.0)
    c = (vec * lam) @ vec.T
    return c * np.outer(scale, scale) + np.diag(np.asarray(floor, float) ** 2)
