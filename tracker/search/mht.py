"""Multiple-hypothesis tracking after Cham & Rehg (1999) and Heap & Hogg (1998), in 3D.

A Gaussian mixture of modes refined by local optimization, like CSS, but with the sampling of the
original methods (paper section 6.1 and Figure 8d): each seed is drawn within the mode's own
(unscaled) covariance support around the dynamically predicted mean (constant velocity in Cham &
Rehg's process model, set in the variant's dynamics) and then randomised by fixed, near-spherical
dynamical noise. The rest of the frame (merging, weighting, pruning, matching) is the shared
mixture-search pipeline, so the comparison isolates the proposal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.mixture import GaussianMixture
from tracker.sampling import Draw, choose_components, gaussian_noise, project_to_bounds
from tracker.search.base import per_dof
from tracker.settings import setting
from tracker.search.css import MixtureSearchConfig, MixtureSearchTracker


@dataclass(frozen=True)
class MHTConfig(MixtureSearchConfig):
    """Cham & Rehg sampling: mode covariance support plus spherical dynamical noise."""

    noise_std_rad: float = setting(0.1, "dynamical noise on every angle (rad)", min=0.0)
    noise_std_m: float = setting(0.05, "dynamical noise on every translation (m)", min=0.0)


class MHTTracker(MixtureSearchTracker):
    settings: MHTConfig

    def _propose(self, prior: GaussianMixture, n: int) -> Draw:
        comp = choose_components(self.rng, prior.weights, n)
        z = self.rng.standard_normal((n, prior.dim))
        seeds = np.empty((n, prior.dim))
        for i in np.unique(comp):
            sel = comp == i
            seeds[sel] = prior.means[i] + z[sel] @ np.linalg.cholesky(prior.covs[i]).T
        std = per_dof(self.problem.linear_dofs, self.settings.noise_std_rad, self.settings.noise_std_m)
        seeds += gaussian_noise(self.rng, std, n)
        return Draw(project_to_bounds(seeds, self._lower, self._upper), comp)
