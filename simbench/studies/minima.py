"""The sampling study of the paper's section 7: how many distinct minima CSS and spherical sampling find.

From one minimum `mu` of a cost (with covariance `Sigma`), draw N samples per scale s, either
covariance-scaled (N(mu, s Sigma), CSS) or spherical (N(mu, R^2 I), SS, with R chosen so that the
sphere's volume equals that of the scaled CSS ellipsoid), project them onto the joint limits,
optimize each one, and merge the optimized samples into distinct minima. Per method and scale the
study reports the number of new minima (the starting one excluded) and, for unoptimized samples and
for the minima found, the median parameter-space distance from `mu`, the median distance in standard
deviations (Mahalanobis distance in the unscaled Sigma) and the median cost: the columns of Table 1.
Both samplers move in the same subspace: the DOFs free at the starting minimum, less the flat
directions along which the cost does not change (there the variance would be infinite).

`explore_minima` is the study on any objective (the objective protocol: dim, lower, upper, cost,
cost_grad_hess); `run_minima_study` sets it up on the 3D-joint to 2D-joint reprojection cost of a
generated sequence (or of a synthetic pose when no sequence is given), joint parameters only, body
dimensions fixed at the subject's; `run_minima` is what `simbench minima` runs: the sequences
(given, or generated from each model's built-in scene), one replicate per seed and Figure 5's
spectra.

Merge rule: two optimized samples are the same minimum when their parameter distance is at most
`MergeTolerance.param` (Euclidean over the raw parameters: metres for the root translation, radians
for angles) and their costs differ by at most `MergeTolerance.cost_rel * max(1, |f1|, |f2|)`.
"""

from __future__ import annotations

import enum
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from simbench import seeding
from simbench.sequence import load_ground_truth
from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at
from tracker.errors import InputError
from tracker.joint_reprojection import JointReprojectionCost
from tracker.mixture import GaussianMixture
from tracker.optimizer import Objective, minimize
from tracker.priors import PriorTerm, stabiliser_prior
from tracker.sampling import ProposalKind, draw_proposals, project_to_bounds, spherical_radius
from tracker.sequence_input import META_FILE, load_sequence_input, read_meta
from tracker.skeleton import Proportions, skeleton

FLAT_REL = 1e-9
"""Hessian eigenvalues below this fraction of the largest are flat directions (std-dev ratio > ~3e4)."""
_SUBSPACE_REL = 1e-12  # covariance eigenvalues below this (relative) are the zeros left by FLAT_REL


class SamplingMethod(str, enum.Enum):
    """How the samples around the starting minimum are drawn."""

    CSS = "CSS"  # covariance scaled: N(mu, s Sigma)
    SS = "SS"    # spherical, volume matched to the scaled CSS ellipsoid: N(mu, R(s)^2 I)


@dataclass(frozen=True)
class MergeTolerance:
    """When two optimized samples count as one minimum (see the module docstring)."""

    param: float = 0.05
    cost_rel: float = 0.01

    def same(self, x1: np.ndarray, f1: float, xs: np.ndarray, fs: np.ndarray) -> np.ndarray:
        """(K,) bool: which of the minima (xs (K, D), fs (K,)) are the same minimum as (x1, f1)."""
        close_x = np.linalg.norm(xs - x1, axis=1) <= self.param
        close_f = np.abs(fs - f1) <= self.cost_rel * np.maximum(1.0, np.maximum(np.abs(fs), abs(f1)))
        return close_x & close_f


@dataclass(frozen=True)
class MinimaSet:
    """Distinct minima among M optimized samples.

    x: (K, D) one representative per minimum (its lowest-cost sample; the reference itself when
    given, as row 0); cost: (K,); hits: (K,) int, samples that ended there; labels: (M,) int,
    row of `x` each sample belongs to; has_reference: row 0 is the starting minimum.
    """

    x: np.ndarray
    cost: np.ndarray
    hits: np.ndarray
    labels: np.ndarray
    has_reference: bool

    @property
    def new(self) -> slice:
        """Rows of the minima other than the starting one."""
        return slice(1 if self.has_reference else 0, None)

    @property
    def n_new(self) -> int:
        return len(self.cost) - (1 if self.has_reference else 0)


def merge_minima(
    x: np.ndarray, cost: np.ndarray, tol: MergeTolerance,
    reference: tuple[np.ndarray, float] | None = None,
) -> MinimaSet:
    """Group optimized samples x (M, D) with costs (M,) into distinct minima.

    Samples are taken in increasing cost, so each minimum is represented by its lowest-cost sample;
    a sample joins the nearest existing minimum that `tol` calls the same, else starts a new one.
    `reference` (x0 (D,), f0), the starting minimum, is minimum 0 so samples that fell back into it
    are not counted as new.
    """
    x = np.asarray(x, dtype=float)
    cost = np.asarray(cost, dtype=float)
    reps_x: list[np.ndarray] = []
    reps_f: list[float] = []
    hits: list[int] = []
    if reference is not None:
        reps_x.append(np.asarray(reference[0], dtype=float))
        reps_f.append(float(reference[1]))
        hits.append(0)
    labels = np.empty(len(cost), dtype=np.int64)
    for i in np.argsort(cost, kind="stable"):
        if reps_x:
            xs = np.asarray(reps_x)
            same = tol.same(x[i], cost[i], xs, np.asarray(reps_f))
            if same.any():
                j = int(np.argmin(np.where(same, np.linalg.norm(xs - x[i], axis=1), np.inf)))
                labels[i] = j
                hits[j] += 1
                continue
        labels[i] = len(reps_x)
        reps_x.append(x[i].copy())
        reps_f.append(float(cost[i]))
        hits.append(1)
    d = x.shape[1] if x.ndim == 2 else 0
    return MinimaSet(
        np.asarray(reps_x, dtype=float).reshape(-1, d), np.asarray(reps_f, dtype=float),
        np.asarray(hits, dtype=np.int64), labels, reference is not None,
    )


def absorb_unconverged(minima: MinimaSet, x: np.ndarray, cost: np.ndarray, tol: MergeTolerance) -> tuple[MinimaSet, np.ndarray]:
    """Count samples that hit the iteration cap (x (M, D), cost (M,)) at the minima they already sit on.

    Such a sample is at a minimum when `tol` calls it the same as one of `minima` (typically the
    optimizer crawling on at a minimum without meeting a stopping test); it never creates a new
    one. Returns the minima with their hits updated and (M,) labels, -1 where none matched.
    """
    labels = np.full(len(cost), -1, dtype=np.int64)
    for i in range(len(cost)):
        same = tol.same(x[i], cost[i], minima.x, minima.cost)
        if same.any():
            labels[i] = int(np.argmin(np.where(same, np.linalg.norm(minima.x - x[i], axis=1), np.inf)))
    hits = minima.hits + np.bincount(labels[labels >= 0], minlength=len(minima.hits))
    return MinimaSet(minima.x, minima.cost, hits, minima.labels, minima.has_reference), labels


def std_distance(x: np.ndarray, mu: np.ndarray, covariance: np.ndarray, rel_floor: float = _SUBSPACE_REL) -> np.ndarray:
    """(M,) Mahalanobis distances of x (M, D) from mu (D,) in `covariance` (D, D): distance in standard deviations.

    Directions of (numerically) zero variance, e.g. those an active bound pins, are left out
    rather than counted as infinitely far: both samplers are judged on the same subspace.
    """
    lam, vec = np.linalg.eigh(np.asarray(covariance, dtype=float))
    keep = lam > rel_floor * max(lam.max(), 0.0)
    proj = (np.atleast_2d(x) - mu) @ vec[:, keep]
    return np.sqrt(np.sum(proj**2 / lam[keep], axis=1))


@dataclass(frozen=True)
class RunSummary:
    """One row of Table 1 for one seed. Distances: raw parameter units (metres / radians); costs: objective units.

    `*_unopt` are medians over all samples after projection onto the limits; `*_opt` over the new
    minima found (NaN when none were found). `n_not_converged` counts samples whose optimization
    stopped without converging away from every minimum found; they are left out of the minima.
    """

    n_minima: int
    median_distance_unopt: float
    median_distance_opt: float
    median_sd_unopt: float
    median_sd_opt: float
    median_cost_unopt: float
    median_cost_opt: float
    n_not_converged: int


def _median(v: np.ndarray) -> float:
    return float(np.median(v)) if len(v) else float("nan")


@dataclass(frozen=True)
class SamplingRun:
    """N samples of one method at one scale, before and after local optimization.

    samples_x: (N, D) drawn and projected onto the limits; samples_cost: (N,); optimized_x: (N, D);
    optimized_cost: (N,); converged: (N,) bool (optimizer status); minima: the distinct minima of the
    converged samples with the starting minimum as reference (hits also count the unconverged samples
    that sit on one of them); at_minimum: (N,) bool, the sample ended at one of `minima`; radius: the SS radius (parameter
    units), NaN for CSS; cost_evals: objective evaluations spent by the optimizations.
    """

    method: SamplingMethod
    scale: float
    samples_x: np.ndarray
    samples_cost: np.ndarray
    optimized_x: np.ndarray
    optimized_cost: np.ndarray
    converged: np.ndarray
    minima: MinimaSet
    at_minimum: np.ndarray
    radius: float
    cost_evals: int

    def summary(self, mu: np.ndarray, covariance: np.ndarray) -> RunSummary:
        mx = self.minima.x[self.minima.new]
        return RunSummary(
            n_minima=self.minima.n_new,
            median_distance_unopt=_median(np.linalg.norm(self.samples_x - mu, axis=1)),
            median_distance_opt=_median(np.linalg.norm(mx - mu, axis=1)),
            median_sd_unopt=_median(std_distance(self.samples_x, mu, covariance)),
            median_sd_opt=_median(std_distance(mx, mu, covariance)) if len(mx) else float("nan"),
            median_cost_unopt=_median(self.samples_cost),
            median_cost_opt=_median(self.minima.cost[self.minima.new]),
            n_not_converged=int(np.count_nonzero(~self.at_minimum)),
        )


@dataclass(frozen=True)
class ExploreSettings:
    """The study's knobs: scales s, samples N per method and scale, the optimizer's iteration cap, the merge rule."""

    scales: tuple[float, ...] = (1.0, 4.0, 8.0)
    samples: int = 100
    max_iter: int = 500
    merge: MergeTolerance = MergeTolerance()


@dataclass(frozen=True)
class StartingMinimum:
    """The minimum the samples start from.

    x: (D,); cost: f(x); covariance: (D, D) inverse Hessian of the free DOFs restricted to its
    observable subspace: zero rows/columns for the DOFs held on a joint limit (`active`, (D,) bool)
    and zero variance along the `flat_directions` eigen-directions where the cost does not change
    (e.g. the twist of a limb whose keypoints lie on its axis). Their variance would be infinite and
    sampling along them changes nothing, so the study leaves them out; status: the optimizer's
    status name.
    """

    x: np.ndarray
    cost: float
    covariance: np.ndarray
    active: np.ndarray
    flat_directions: int
    status: str

    def subspace(self) -> tuple[np.ndarray, np.ndarray]:
        """(basis (D, r) orthonormal, variances (r,) descending): the directions both samplers move along."""
        lam, vec = np.linalg.eigh(self.covariance)
        keep = lam > _SUBSPACE_REL * max(float(lam.max()), 0.0)
        order = np.argsort(lam[keep])[::-1]
        return vec[:, keep][:, order], lam[keep][order]

    @property
    def std_devs(self) -> np.ndarray:
        """Principal standard deviations, descending (Figure 5)."""
        return np.sqrt(self.subspace()[1])

    @property
    def condition(self) -> float:
        """sigma_max / sigma_min: the spread of the principal standard deviations."""
        s = self.std_devs
        return float(s[0] / s[-1])


_PROPOSAL = {SamplingMethod.CSS: ProposalKind.GAUSSIAN, SamplingMethod.SS: ProposalKind.SPHERICAL}


def observable_covariance(H: np.ndarray, active: np.ndarray, flat_rel: float = FLAT_REL) -> tuple[np.ndarray, int]:
    """(covariance (D, D), number of flat directions) from the Hessian H (D, D) at a minimum (pure).

    The inverse of H on the free DOFs (not `active`) over its eigen-directions with eigenvalue above
    `flat_rel` times the largest; zero on the active DOFs and along the flat directions.
    """
    D = H.shape[0]
    cov = np.zeros((D, D))
    free = np.flatnonzero(~np.asarray(active, bool))
    if free.size == 0:
        return cov, 0
    w, V = np.linalg.eigh(0.5 * (H[np.ix_(free, free)] + H[np.ix_(free, free)].T))
    keep = w > flat_rel * max(float(w.max()), 0.0)
    cov[np.ix_(free, free)] = (V[:, keep] / w[keep]) @ V[:, keep].T
    return cov, int(free.size - np.count_nonzero(keep))


def find_minimum(objective: Objective, x0: np.ndarray, max_iter: int) -> StartingMinimum:
    """Optimize from x0 to the starting minimum and take its observable covariance there."""
    res = minimize(objective, x0, max_iter=max_iter)
    cov, flat = observable_covariance(res.hessian, res.active)
    return StartingMinimum(res.x, res.cost, cov, res.active, flat, res.status.value)


def explore_minima(
    objective: Objective, start: StartingMinimum, settings: ExploreSettings, rng: np.random.Generator,
) -> tuple[SamplingRun, ...]:
    """The study around `start`: for each scale, CSS then SS samples, each projected and optimized.

    Both samplers move along the same subspace, `start.subspace()` (DOFs on a limit and flat
    directions keep their value in the samples; the optimizer may still move them), so the spherical
    sampler's volume is matched in the space the CSS ellipsoid spans. Each (scale, method) pair
    draws from its own child stream of `rng`.
    """
    basis, variances = start.subspace()
    rank = len(variances)
    # Sample the subspace's coordinates (a diagonal Gaussian), then map back and project onto the limits.
    mixture = GaussianMixture.single(np.zeros(rank), np.diag(variances))
    unbounded = np.full(rank, np.inf)
    lower, upper = np.asarray(objective.lower, float), np.asarray(objective.upper, float)
    pairs = [(s, m) for s in settings.scales for m in SamplingMethod]
    runs = []
    for (scale, method), stream in zip(pairs, rng.spawn(len(pairs))):
        draw = draw_proposals(stream, mixture, settings.samples, scale, _PROPOSAL[method], -unbounded, unbounded)
        xs = project_to_bounds(start.x + draw.samples @ basis.T, lower, upper)
        f0 = np.array([objective.cost(x) for x in xs])
        results = [minimize(objective, x, max_iter=settings.max_iter) for x in xs]
        xo = np.array([res.x for res in results]).reshape(xs.shape)
        fo = np.array([res.cost for res in results])
        ok = np.array([res.converged for res in results], dtype=bool)
        minima = merge_minima(xo[ok], fo[ok], settings.merge, reference=(start.x, start.cost))
        minima, stuck = absorb_unconverged(minima, xo[~ok], fo[~ok], settings.merge)
        at_minimum = ok.copy()
        at_minimum[~ok] = stuck >= 0
        radius = spherical_radius(np.diag(variances), scale) if method is SamplingMethod.SS else float("nan")
        runs.append(SamplingRun(method, float(scale), xs, f0, xo, fo, ok, minima, at_minimum, radius,
                                int(sum(res.cost_evals for res in results))))
    return tuple(runs)


@dataclass(frozen=True)
class PoseProblem:
    """One pose to study: the subject's model, the camera, the observed 2D joints and the pose behind them.

    joints_2d: (J, 2) pixels (the user's clicks, with their noise); q_true: (D,) the pose that
    produced them (MuJoCo qpos order; the optimization starts there); source: where it came from.
    """

    model: BodyModel
    camera: Camera
    joints_2d: np.ndarray
    q_true: np.ndarray
    source: str


class JointObjective:
    """The joint-reprojection cost plus the tracker's prior terms, in the objective protocol.

    The priors are tracker.priors terms (`cost`, `evaluate` -> (f, g, H) over the whole vector);
    the joint limits are the box (lower, upper) the optimizer enforces.
    """

    def __init__(self, base: JointReprojectionCost, priors: Sequence[PriorTerm]):
        self.base, self.priors = base, tuple(priors)
        self.dim, self.lower, self.upper = base.dim, base.lower, base.upper

    def cost(self, x: np.ndarray) -> float:
        return float(self.base.cost(x)) + sum(p.cost(x) for p in self.priors)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        f, g, H = self.base.cost_grad_hess(x)
        f, g, H = float(f), np.array(g, dtype=float), np.array(H, dtype=float)
        for p in self.priors:
            f += p.add_to(x, g, H)
        return f, g, H


def joint_objective(problem: PoseProblem, sigma_px: float) -> JointObjective:
    """The study's cost for `problem`: joints_2d reprojection with sigma_px plus the stabiliser prior."""
    base = JointReprojectionCost(problem.model, problem.camera, problem.joints_2d, sigma_px)
    return JointObjective(base, (stabiliser_prior(problem.model.spec),))


def sequence_problem(seq_dir: str | Path, model: str) -> PoseProblem:
    """Frame 0 of a generated sequence: the user's clicks (init.json), the camera (meta.json), and the
    true pose and subject (gt.npz) - the body dimensions are fixed at the subject's, the
    optimization starts at the true pose."""
    seq_dir = Path(seq_dir)
    seq = load_sequence_input(seq_dir)
    if seq.body_model != model:
        raise InputError(seq_dir / META_FILE, "body_model", f"{model!r} for this study, got {seq.body_model!r}")
    gt = load_ground_truth(seq_dir)
    meta = read_meta(seq_dir)
    body = BodyModel(skeleton(model), gt.proportions(), nodes_total=100)
    return PoseProblem(body, seq.camera, seq.init.joints_2d, gt.qpos[0],
                       f"frame 0 of a sequence generated from scene '{meta.get('scene')}' with seed "
                       f"{meta.get('seed')} (init.json clicks, subject and starting pose from gt.npz)")


_IMAGE_SIZE = (640, 480)
_FOVY = np.deg2rad(50.0)


def synthetic_problem(model_name: str, rng: np.random.Generator, click_noise_px: float = 2.0) -> PoseProblem:
    """A pose drawn inside the joint limits, seen by a camera in front of the subject, clicked with noise.

    Limited DOFs are uniform over the middle 60% of their range (stabilised ones near their rest
    value 0); the root stands the pelvis at its rest height, facing the camera within +-0.8 rad.
    """
    spec = skeleton(model_name)
    model = BodyModel(spec, Proportions(), nodes_total=100)
    q = np.zeros(spec.ndof)
    for k, j in enumerate(spec.joints):
        if j.range is None:
            continue
        lo, hi = j.range
        if j.stabilise:
            q[k] = np.clip(rng.normal(0.0, 0.05), lo, hi)
        else:
            q[k] = lo + (hi - lo) * rng.uniform(0.2, 0.8)
    names = spec.dof_names
    if "root_tz" in names:
        q[names.index("root_tz")] = 0.530 * model.props.stature
        q[names.index("root_rz")] = rng.uniform(-0.8, 0.8)
        q[names.index("root_ry")] = rng.uniform(-0.15, 0.15)
        q[names.index("root_rx")] = rng.uniform(-0.15, 0.15)
    joints = model.keypoints(model.forward(q))
    target = joints.mean(axis=0)
    extent = float(np.ptp(joints, axis=0).max())
    distance = max(2.0, 1.4 * extent / np.tan(0.5 * _FOVY))
    camera = Camera(intrinsics_from_fovy(_FOVY, _IMAGE_SIZE),
                    look_at(target + np.array([distance, 0.0, 0.2]), target), _IMAGE_SIZE)
    clicks = camera.project(joints) + rng.normal(0.0, click_noise_px, size=(len(joints), 2))
    return PoseProblem(model, camera, clicks, q,
                       f"synthetic {model_name} pose within limits, camera at {distance:.2f} m, "
                       f"clicks with {click_noise_px:g} px noise")


@dataclass(frozen=True)
class MinimaStudyConfig:
    """What to study. model: body model name; sequence: a generated sequence folder whose frame-0
    clicks (init.json) and true pose and subject (gt.npz) define the problem, or None for a synthetic
    pose drawn from the study's rng; sigma_px: the reprojection cost's pixel noise; start_max_iter:
    the optimizer cap for the starting minimum; settings: the sampling knobs."""

    model: str = "body34"
    sequence: Path | None = None
    sigma_px: float = 2.0
    start_max_iter: int = 2000
    settings: ExploreSettings = ExploreSettings()


@dataclass(frozen=True)
class MinimaStudyResult:
    """One replicate (one seed) of the study: the starting minimum and every (method, scale) run."""

    config: MinimaStudyConfig
    source: str
    q_true: np.ndarray
    start: StartingMinimum
    runs: tuple[SamplingRun, ...]

    def summaries(self) -> dict[tuple[SamplingMethod, float], RunSummary]:
        """(method, scale) -> its Table 1 row, in run order."""
        return {(r.method, r.scale): r.summary(self.start.x, self.start.covariance) for r in self.runs}


def study_problem(model: str, sequence: Path | None, rng: np.random.Generator) -> PoseProblem:
    """The pose problem of a sequence folder, or a synthetic one drawn from rng."""
    return synthetic_problem(model, rng) if sequence is None else sequence_problem(sequence, model)


def run_minima_study(config: MinimaStudyConfig, rng: np.random.Generator) -> MinimaStudyResult:
    """Section 7's study once: the starting minimum of the joint cost, then CSS and SS at every scale.

    `rng` is split into a 'pose' stream (the synthetic pose, unused for a sequence) and a
    'samples' stream, so changing the sample count never changes the pose.
    """
    pose_rng, sample_rng = rng.spawn(2)
    problem = study_problem(config.model, config.sequence, pose_rng)
    objective = joint_objective(problem, config.sigma_px)
    start = find_minimum(objective, problem.q_true, config.start_max_iter)
    runs = explore_minima(objective, start, config.settings, sample_rng)
    return MinimaStudyResult(config, problem.source, problem.q_true, start, runs)


# The built-in scene each body model's pose comes from when no sequence folder is given.
DEFAULT_SCENES = {"body34": "body-complex-dark", "body30": "ci-body", "arm8": "ci-arm"}


@dataclass(frozen=True)
class MinimaRun:
    """One `simbench minima` run. model: the study model; sequence: its sequence folder, or None for
    its DEFAULT_SCENES scene generated with scene_seed (every spectrum model's pose comes from its
    own scene so); synthetic: poses drawn within the joint limits for every model instead;
    sigma_px, settings: as in MinimaStudyConfig; seeds: one replicate each (the tracker's 'minima'
    stream of each seed); spectrum_models: the models whose spectra Figure 5 shows, each at its own
    pose (the study model's is its first replicate's starting minimum)."""

    model: str = "body34"
    sequence: Path | None = None
    synthetic: bool = False
    scene_seed: int = 0
    sigma_px: float = 2.0
    settings: ExploreSettings = ExploreSettings()
    seeds: tuple[int, ...] = (0, 1, 2)
    spectrum_models: tuple[str, ...] = ("arm8", "body34")


@dataclass(frozen=True)
class MinimaRunResult:
    """results: seed -> that replicate, in seed order; spectra: model -> the starting minimum whose
    spectrum Figure 5 shows, in spectrum_models order."""

    results: dict[int, MinimaStudyResult]
    spectra: dict[str, StartingMinimum]


def _generated(model: str, scene_seed: int, work: Path) -> Path:
    # Imported here: the generator loads the GL renderer, which synthetic and given-sequence runs never need.
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    name = DEFAULT_SCENES[model]
    return generate(load_scene(name), work / name, scene_seed, force=False, progress=False)


def run_minima(run: MinimaRun,
               on_replicate: Callable[[int, MinimaStudyResult], None] | None = None) -> MinimaRunResult:
    """The whole study of section 7: each model's pose problem, one replicate per seed (reported to
    on_replicate as it finishes) and the spectra. Generated sequences live in a temporary folder
    for the run's length only."""
    with tempfile.TemporaryDirectory(prefix="simbench-minima-") as tmp:
        sequences: dict[str, Path | None] = {}
        for model in dict.fromkeys((run.model, *run.spectrum_models)):
            if run.synthetic:
                sequences[model] = None
            elif model == run.model and run.sequence is not None:
                sequences[model] = Path(run.sequence)
            else:
                sequences[model] = _generated(model, run.scene_seed, Path(tmp))
        config = MinimaStudyConfig(model=run.model, sequence=sequences[run.model], sigma_px=run.sigma_px,
                                   settings=run.settings)
        results = {}
        for seed in run.seeds:
            results[seed] = run_minima_study(config, seeding.rng(seed, "tracker", "minima"))
            if on_replicate is not None:
                on_replicate(seed, results[seed])
        spectra = {}
        for model in run.spectrum_models:
            if model == run.model:
                spectra[model] = results[run.seeds[0]].start
                continue
            problem = study_problem(model, sequences[model], seeding.rng(run.seeds[0], "tracker", "minima", model))
            spectra[model] = find_minimum(joint_objective(problem, run.sigma_px), problem.q_true,
                                          config.start_max_iter)
    return MinimaRunResult(results, spectra)
