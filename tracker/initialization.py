"""Model initialization from 2D joint clicks in the first frame (paper section 5): pose and body model.

Three stages, each a run of the constrained optimizer (tracker.optimizer) on one parameter vector
z = (q (D,), x (P,)) with x the body model's flat parameters (internal proportions x_i, then the
superquadric shapes x_d, left and right tied: BodyModel.param_names). Parameters a stage does not
estimate are held by equal lower and upper bounds. Hard joint limits apply throughout.

1. Joint angles q and proportions x_i under the joint reprojection cost (tracker.joint_reprojection)
   with the clicks' stated noise as sigma (the clicks are data: the term is their negative log
   likelihood, so it weighs properly against the anthropometric prior), the bone-tilt Occam factor
   of that noise (`BoneTiltTerm`: without it the fit tilts bones out of the image plane to absorb
   the noise and lands the body too close to the camera; every stage carries it), the stance prior
   of a body standing on the known floor (`StanceTerm`: feet flat on it, pelvis over the ankles; it
   fixes the overall scale against distance that clicks leave open), the +-10% box
   around the standard humanoid, the stabiliser prior, the rest prior (every limb angle ~
   N(rest, rest_sd_rad^2): an angle the clicks hardly see, like the upper arm's twist when the
   elbow is nearly straight, otherwise absorbs the click noise and ends at a joint limit; on
   ci-arm it did so in all six seeds, and css then tracked the wrong arm even with the true flow)
   and the interpenetration term. Several starts: the root
   is placed on the pelvis click's viewing ray at the depth guess (`_depth_guess`: the standard
   body's bones against their clicked lengths, noise-aware), upright, facing toward the camera, away
   from it, and in both profiles, each with the limbs at rest and with perturbations of the limb
   angles drawn from `rng` (`starts` in all). Every start gets a short probe; only the lowest few
   are optimized to convergence. Then every limb of the best is flipped in depth
   (tracker.depth_flip) and refitted: forward/backward limb slopes are near-ties of the
   click cost. The lowest cost wins. Flesh shape does not affect joint positions, so clicks say
   nothing about it: stage 1 leaves x_d at the standard.
2. Volumetric parameters (cross-section semi-axes a1, a2 and tapers of every part) from the image
   contour: contour nodes (tracker.visibility) matched to edges along their normals
   (tracker.likelihood's association) with a robust potential, plus the joint reprojection term and
   a Gaussian prior on the shape; q and x_i fixed.
3. Everything of stages 1-2 refined together under the same terms.

Stages 2-3 need the frame (its features); with clicks only they are skipped (status SKIPPED).

The contour term of initialization is sum over contour nodes of rho(W r^2) / (2 nu) (matched nodes,
r and W the residual to and the weight of the node's fused match) or 1/2 (unmatched), times
`contour_weight`: the observation likelihood's contour part without its
1 / N normalisation, so that one contour node weighs like one robust pixel residual, comparable to
a click. The interpenetration term uses the body model at the start of the stage (its geometry
changes little within a stage).

Monocular initialization is ambiguous in depth (overall scale against distance; each limb's
forward/backward slope): the result reports the pose covariance, the root's standard deviation along
the viewing ray (`depth_sd_m`), every start's final cost, and the first mixture (`hypotheses`): the
final estimate plus the distinct near-tie interpretations of stage 1 and of the limb flips, each with
its own covariance and a weight from its cost (`_hypotheses`), so the tracker starts multi-modal.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera, cam_to_world, project_cam
from tracker.depth_flip import flip_limb
from tracker.features import FeatureExtractor, FrameFeatures
from tracker.interpenetration import InterpenetrationTerm
from tracker.joint_reprojection import JointReprojectionCost, projection_jacobian
from tracker.kinematics import PROPORTION_NAMES, point_jacobian
from tracker.likelihood import ObservationLikelihood, ObservationParams, node_state
from tracker.mixture import weights_from_costs
from tracker.model_view import ModelView
from tracker.optimizer import OptimizeResult, Status, minimize
from tracker.priors import (AnthropometricPrior, anthropometric_prior, proportion_bounds, rest_prior,
                            stabiliser_prior, standard_proportions)
from tracker.robust import make_potential
from tracker.settings import Settings, setting
from tracker.sequence_input import InitClicks
from tracker.superquadric import NPARAM, PARAM_NAMES
from tracker.visibility import NodeLabel, view_nodes

_ROOT_T = ("root_tx", "root_ty", "root_tz")
_MIN_BONE_M = 0.15   # bones shorter than this are too noisy for the depth guess
MIN_CLICK_SD_PX = 0.5
"""Floor on the click term's sigma (pixels): clicks are data, never exact constraints."""
_VOLUMETRIC = ("a1", "a2", "taper_x", "taper_y")


@dataclass(frozen=True)
class InitConfig(Settings):
    """Settings of `initialize` (section 5's three stages)."""

    sigma_px: float = setting(2.0, "click noise scale of the joint reprojection term (pixels) when the clicks "
                              "state none (InitClicks.click_noise_px)", min=1e-6)
    proportion_tolerance: float = setting(0.1, "the box around the standard proportions (0.1 = +-10%)",
                                          min=0.0, max=0.99)
    shape_tolerance: float = setting(0.25, "box on the cross-section semi-axes (relative)", min=0.0, max=0.99)
    taper_limit: float = setting(0.3, "box on the tapers", min=0.0)
    shape_sd: float = setting(0.1, "prior sd of the semi-axes (relative) and tapers (absolute)", min=1e-9)
    contour_sigma_px: float = setting(3.0, "scale of the robust contour term (pixels)", min=1e-6)
    contour_weight: float = setting(1.0, "weight of the robust contour term", min=0.0)
    starts: int = setting(8, "stage-1 starts in all, shared among the root headings (the first per heading with "
                          "the limbs at rest, the others with limb angles ~ N(0, start_sd_rad))", min=1)
    probe_iter: int = setting(25, "iterations every stage-1 start gets before the keep_starts lowest are optimized "
                              "to convergence (early rejection)", min=1)
    keep_starts: int = setting(3, "stage-1 starts optimized to convergence", min=1)
    flip_iter: int = setting(40, "iterations of the refit of a limb-flipped or alternative hypothesis", min=1)
    contour_iter: int = setting(15, "iterations of stages 2 and 3", min=0)
    max_hypotheses: int = setting(5, "interpretations the first mixture keeps at most", min=1)
    hypothesis_cost_gap: float = setting(6.0, "an interpretation is kept within this stage-1 cost of the best "
                                         "(negative log likelihood units)", min=0.0)
    hypothesis_tol_m: float = setting(0.05, "kept interpretations differ from each other by more than this "
                                      "somewhere in their joints (metres)", min=0.0)
    start_sd_rad: float = setting(0.4, "spread of the perturbed stage-1 starts' limb angles (radians)", min=0.0)
    stabiliser_sigma_rad: float = setting(0.1, "width of the sticky prior's core (radians)", min=1e-6)
    stabiliser_weight: float = setting(1.0, "weight of the sticky prior", min=0.0)
    rest_sd_rad: float = setting(0.5, "spread of the Gaussian prior that holds each limb angle near the rest pose "
                                 "where the clicks do not fix it (0: none)", min=0.0)
    interpenetration_weight: float = setting(1.0, "weight of the non-interpenetration prior (0 disables)", min=0.0)
    max_iter: int = setting(200, "iterations per optimization", min=1)
    lam0: float = setting(1.0, "the optimizer's initial damping: far from the solution a cautious first step "
                          "lands in a bad joint-limit corner less often", min=0.0)
    bone_tilt_weight: float = setting(1.0, "weight of the click noise's Occam factor on bone tilts "
                                      "(BoneTiltTerm); 0 disables (the plain MAP, biased toward the camera)",
                                      min=0.0)
    stance_prior: bool = setting(True, "the standing prior (StanceTerm): soles on the floor, pelvis over the "
                                 "ankles; off for a subject that does not stand in the first frame")
    contact_sd_m: float = setting(0.02, "scale of the stance prior's floor contact (metres)", min=1e-6)
    balance_sd_m: float = setting(0.02, "scale of the stance prior's balance, pelvis over the ankles (metres): "
                                  "a standing body sways by a centimetre or two", min=1e-6)
    floor_z_m: float = setting(0.0, "height of the floor plane in the world frame (metres, world z up: simbench "
                               "scenes and `simbench import --camera-height` put it at 0)")


class StageStatus(enum.Enum):
    RAN = "ran"
    SKIPPED = "skipped"     # no frame features given: stages 2-3 need the image contour


@dataclass(frozen=True)
class StageResult:
    """One stage: its name, whether it ran, the optimizer's final cost/status/iterations/evaluations
    (status None when skipped), and for stage 1 the final cost of every start (S,)."""

    name: str
    outcome: StageStatus
    cost: float
    status: Status | None
    iterations: int
    cost_evals: int
    start_costs: tuple[float, ...] = ()


@dataclass(frozen=True)
class InitResult:
    """The initial pose and body model.

    model: BodyModel with the estimated proportions and shapes. q: (D,) joint vector (MuJoCo qpos
    order, metres/radians). covariance: (D, D) pose covariance (marginal over the estimated body
    parameters; zero rows/columns for DOFs on a limit): the spread of the first mixture. stages:
    per-stage outcomes. reprojection_px: (J,) pixel distance of each projected joint from its click.
    depth_sd_m: standard deviation of the root along the camera ray through it (None without root
    DOFs): the monocular depth ambiguity, not hidden. hypotheses: the first mixture, the final
    estimate (q, covariance) first, then the alternative interpretations (InitHypothesis).
    """

    model: BodyModel
    q: np.ndarray
    covariance: np.ndarray
    stages: tuple[StageResult, ...]
    reprojection_px: np.ndarray
    depth_sd_m: float | None
    hypotheses: tuple["InitHypothesis", ...]


@dataclass(frozen=True)
class InitHypothesis:
    """One interpretation of the first frame, a component of the tracker's first mixture.

    q: (D,) joint vector (MuJoCo qpos order, metres/radians) for InitResult.model; covariance: (D, D)
    its pose covariance (same units squared); cost: the final stage's objective at q (a negative log
    likelihood, dimensionless); weight: exp(-cost) normalised over the hypotheses.
    """

    q: np.ndarray
    covariance: np.ndarray
    cost: float
    weight: float = 1.0


@dataclass(frozen=True)
class BoneTiltTerm:
    """The click noise's Occam factor for each bone's tilt out of the image plane:
    f = weight sum_b 1/2 log(1 + e_b^2 / s^2), e_b = f_px (c_z - p_z) / z_b the bone's out-of-plane
    extent in pixels (camera z of child minus parent over their mean depth, times the focal length),
    s the click noise of a length (sqrt(2) sigma_px).

    Why: a bone of image length l = (f L / z) cos(theta) lying in the image plane (theta = 0) has
    dl/dtheta = 0, so its clicked length, noise and all, can only be met by the body's scale; tilted,
    dl/dtheta = e_b and the tilt fits the length noise exactly. The joint MAP over (depth, tilts)
    therefore prefers every bone tilted and the body foreshortened nearer the camera (ci-body, 2 px
    clicks: the root 10-25 cm too close; noise-free clicks: within the stature prior's reach). The
    likelihood of the depth with each tilt integrated out carries the factor
    integral exp(-(l(theta) - l_obs)^2 / 2 s^2) dtheta ~ s / sqrt(s^2 + e_b^2) (Laplace, with the
    in-plane case capped at the noise scale): this term, a Cox-Reid adjustment of the profile
    likelihood per bone. Bones of the skeleton's `limbs` with both clicks present.
    """

    parent: np.ndarray
    child: np.ndarray
    camera: Camera
    focal_px: float
    s_px: float
    weight: float

    @staticmethod
    def for_model(model: BodyModel, camera: Camera, joints_2d: np.ndarray, s_px: float,
                  weight: float) -> "BoneTiltTerm | None":
        names = model.joint_names
        ok = np.all(np.isfinite(joints_2d), axis=1)
        pairs = [(names.index(p), names.index(c)) for p, c in model.spec.limbs]
        pairs = [(i, j) for i, j in pairs if ok[i] and ok[j]]
        if not pairs:
            return None
        i, j = (np.array(v, dtype=np.int64) for v in zip(*pairs))
        return BoneTiltTerm(i, j, camera, float(np.sqrt(camera.K[0, 0] * camera.K[1, 1])), float(s_px), float(weight))

    def _extent(self, keypoints_world: np.ndarray):
        pc = self.camera.world_to_cam(keypoints_world)
        zp, zc = pc[self.parent, 2], pc[self.child, 2]
        zm = 0.5 * (zp + zc)
        return self.focal_px * (zc - zp) / zm, zp, zc, zm

    def cost(self, keypoints_world: np.ndarray) -> float:
        e = self._extent(keypoints_world)[0]
        return self.weight * 0.5 * float(np.sum(np.log1p((e / self.s_px) ** 2)))

    def cost_grad_hess(self, keypoints_world: np.ndarray, jacobian: np.ndarray):
        """(f, g, H) over the variables of jacobian (J, 3, n) d(keypoints_world)/dx; H the
        Lorentzian's positive IRLS form."""
        e, zp, zc, zm = self._extent(keypoints_world)
        dz = np.einsum("j,kjn->kn", self.camera.R[2], jacobian)             # (J, n) d(camera z)/dx
        # e = f (zc - zp) / zm, zm = (zp + zc) / 2
        de_dzc = self.focal_px * (1.0 / zm - 0.5 * (zc - zp) / zm ** 2)
        de_dzp = self.focal_px * (-1.0 / zm - 0.5 * (zc - zp) / zm ** 2)
        de = de_dzc[:, None] * dz[self.child] + de_dzp[:, None] * dz[self.parent]   # (b, n)
        s2 = self.s_px ** 2
        u = 1.0 / (s2 + e * e)                                              # d/d(e^2) of 1/2 log(1 + e^2/s2), x2
        f = self.weight * 0.5 * float(np.sum(np.log1p(e * e / s2)))
        g = self.weight * de.T @ (u * e)
        H = self.weight * (de.T * u) @ de
        return f, g, H


@dataclass(frozen=True)
class StanceTerm:
    """A body standing on the floor in the first frame: its feet flat on the floor and its weight
    over them. f = sum_p log(1 + h_p^2 / s_c^2) + log(1 + |b|^2 / s_b^2), with h_p the heights above
    the floor of each foot's toe and heel (SkeletonSpec.feet: the heel's height is the ankle's less
    its height above the sole, exact for a flat foot) and b the horizontal offset of the root
    keypoint (the pelvis, near a standing body's centre of mass) from the mean of the ankles.

    Why: clicks fix a monocular body only up to overall scale against distance (a 5 % taller body
    5 % further away projects the same), and the stature prior is as wide as people are; with
    near-vertical legs the pelvis's depth relative to the feet changes a leg's image length only to
    second order, so a body leaning 10 cm toward or away from the camera fits the clicks as well as
    an upright one; and a foot pointing away from the camera instead of toward it fits its two
    clicks with the ankle 20 cm off in depth. The floor is known (the camera's pose is in the world
    frame, floor at z = floor_z_m), and the rays through a flat foot's ankle and toe clicks meet
    it at one depth and one heading; balance puts the pelvis over the ankles. The potentials are
    Cauchy log densities, each sole point on its own, so a lifted foot or a body off balance in the
    first frame (a step, a jump, a lunge) is pulled with a bounded force rather than dragged into place.
    """

    ankle: np.ndarray
    toe: np.ndarray
    ankle_height_m: np.ndarray
    root: int
    floor_z: float
    contact_sd_m: float
    balance_sd_m: float

    @staticmethod
    def for_model(model: BodyModel, joints_2d: np.ndarray, config: "InitConfig") -> "StanceTerm | None":
        """The term for `model` with its feet and root keypoint clicked; None where the skeleton has
        no feet or no root translation, where one of them is unclicked, or where the config disables it."""
        names, spec = model.joint_names, model.spec
        clicked = {n for n, row in zip(names, joints_2d) if np.all(np.isfinite(row))}
        wanted = {n for foot in spec.feet for n in foot} | {spec.root_keypoint}
        if (not config.stance_prior or not spec.feet or not wanted <= clicked
                or not set(_ROOT_T) <= set(model.dof_names)):
            return None
        ankle = np.array([names.index(a) for a, _ in spec.feet], dtype=np.int64)
        toe = np.array([names.index(t) for _, t in spec.feet], dtype=np.int64)
        return StanceTerm(ankle, toe, model.keypoint_local[ankle, 2] - model.keypoint_local[toe, 2],
                          names.index(spec.root_keypoint), config.floor_z_m, config.contact_sd_m,
                          config.balance_sd_m)

    def _parts(self, kw: np.ndarray, jac: np.ndarray | None):
        h = np.concatenate([kw[self.toe, 2], kw[self.ankle, 2] - self.ankle_height_m]) - self.floor_z   # (2F,)
        b = kw[self.root, :2] - kw[self.ankle, :2].mean(axis=0)
        if jac is None:
            return h, b, None, None
        dh = np.concatenate([jac[self.toe, 2], jac[self.ankle, 2]])                        # (2F, n)
        db = jac[self.root, :2] - jac[self.ankle, :2].mean(axis=0)                         # (2, n)
        return h, b, dh, db

    def _value(self, h: np.ndarray, b: np.ndarray) -> float:
        return float(np.sum(np.log1p(h * h / self.contact_sd_m ** 2)) + np.log1p(b @ b / self.balance_sd_m ** 2))

    def cost(self, keypoints_world: np.ndarray) -> float:
        return self._value(*self._parts(keypoints_world, None)[:2])

    def cost_grad_hess(self, keypoints_world: np.ndarray, jacobian: np.ndarray):
        """(f, g, H) over the variables of jacobian (J, 3, n) d(keypoints_world)/dx; H the Cauchy
        potentials' positive IRLS form."""
        h, b, dh, db = self._parts(keypoints_world, jacobian)
        uh = 2.0 / (self.contact_sd_m ** 2 + h * h)                       # 2 d f / d(h^2), per point
        ub = 2.0 / (self.balance_sd_m ** 2 + b @ b)
        g = dh.T @ (uh * h) + ub * (db.T @ b)
        H = (dh.T * uh) @ dh + ub * (db.T @ db)
        return self._value(h, b), g, H


class _FitObjective:
    """Objective over z = (q, x) for one stage: clicks, priors, interpenetration and optionally contour."""

    def __init__(self, base: BodyModel, camera: Camera, joints_2d: np.ndarray, config: InitConfig,
                 lower: np.ndarray, upper: np.ndarray, z_std: np.ndarray, z_start: np.ndarray,
                 shape_index: np.ndarray, features: FrameFeatures | None, sigma_px: float | None = None):
        D, npr = base.ndof, len(PROPORTION_NAMES)
        self.base, self.camera, self.config = base, camera, config
        self.dim = D + len(base.param_names)
        self.lower, self.upper = lower, upper
        self._D = D
        self._jrc = JointReprojectionCost(base, camera, joints_2d, sigma_px or config.sigma_px, fit_proportions=True,
                                          proportion_tolerance=config.proportion_tolerance)
        self._priors = [
            anthropometric_prior(self.dim, np.arange(D, D + npr), PROPORTION_NAMES),
            stabiliser_prior(base.spec, sigma=config.stabiliser_sigma_rad, weight=config.stabiliser_weight,
                             dim=self.dim),
        ]
        if config.rest_sd_rad > 0:
            self._priors.append(rest_prior(base.spec, config.rest_sd_rad, self.dim))
        if shape_index.size:
            sd = _shape_sd(base, z_std, shape_index, config)
            self._priors.append(AnthropometricPrior(self.dim, shape_index, z_std[shape_index], np.diag(sd ** -2.0)))
        self._tilt = None
        if config.bone_tilt_weight > 0:
            self._tilt = BoneTiltTerm.for_model(base, camera, joints_2d, np.sqrt(2.0) * (sigma_px or config.sigma_px),
                                                config.bone_tilt_weight)
        stance = StanceTerm.for_model(base, joints_2d, config)
        # Terms of the 3D keypoints: (f, g, H) from the keypoints and their Jacobian.
        self._keypoint_terms = [t for t in (self._tilt, stance) if t is not None]
        self._collide = None
        if config.interpenetration_weight > 0:
            self._collide = InterpenetrationTerm(base.with_param_vector(z_start[D:]),
                                                 weight=config.interpenetration_weight, dim=self.dim)
        self._contour = None
        if features is not None:
            potential = make_potential("lorentzian", config.contour_sigma_px, 1.0)
            self._contour = ObservationLikelihood(camera, features, base.tree.ancestor, ObservationParams(potential))

    def _terms(self, z: np.ndarray, want: bool):
        D = self._D
        zq = z[:D + len(PROPORTION_NAMES)]
        if want:
            f, gj, Hj = self._jrc.cost_grad_hess(zq)
            g = np.zeros(self.dim)
            H = np.zeros((self.dim, self.dim))
            n = gj.size
            g[:n] += gj
            H[:n, :n] += Hj
            if self._keypoint_terms:
                kj = self._jrc.keypoints_world_jacobian(zq)
                for term in self._keypoint_terms:
                    ft, gt, Ht = term.cost_grad_hess(*kj)
                    f += ft
                    g[:n] += gt
                    H[:n, :n] += Ht
        else:
            f, g, H = self._jrc.cost(zq), None, None
            if self._keypoint_terms:
                kw = self._jrc.keypoints_world(zq)
                f += sum(term.cost(kw) for term in self._keypoint_terms)
        terms = list(self._priors) + ([self._collide] if self._collide is not None else [])
        for term in terms:
            if want:
                f += term.add_to(z, g, H)
            else:
                f += term.cost(z)
        if self._contour is not None:
            fc, gc, Hc = self._contour_term(z, want)
            f += fc
            if want:
                g, H = g + gc, H + Hc
        return f, g, H

    def _contour_term(self, z: np.ndarray, want: bool):
        D, cfg = self._D, self.config
        model = self.base.with_param_vector(z[D:])
        pose = model.forward(z[:D])
        view = view_nodes(model, pose, self.camera)
        assoc = self._contour.associate(node_state(view, pose, model.node_body, self.camera))
        contour = view.labels == NodeLabel.CONTOUR
        idx = np.flatnonzero(contour & (assoc.n_match > 0))
        unmatched = int(np.count_nonzero(contour)) - idx.size
        pot = self._contour.params.potential
        uv = project_cam(self.camera.K, view.positions_cam[idx])                       # (k, 2)
        nrm = assoc.match_nrm[idx]                                                     # (k, 2)
        # One residual per node, to its search line's fused match, as the tracker's likelihood
        # has it: a robust term per match pulls the contour towards the middle of every edge in
        # reach, the limb's far side and its texture included, and thinned the fitted flesh. Fused
        # (bench init, six seeds): cross-sections / true on ci-body 0.92 -> 0.93, body-pivot-clutter
        # 0.88 -> 0.89; with a stronger contour (shape_sd 0.3, contour_weight 5, 60 iterations)
        # 0.82-0.90 against 0.80-0.86 per part; css from the clicks on arm-clutter -10.7 +- 2.5 mm
        # (paired, lower on all six seeds), the other scenes within their spread.
        r = np.einsum("kc,kc->k", nrm, uv - assoc.fused_uv[idx])
        w = assoc.fused_w[idx]
        s = w * r * r
        scale = cfg.contour_weight / pot.nu
        f = scale * (0.5 * float(np.sum(pot.rho(s))) + 0.5 * pot.nu * unmatched)
        if not want:
            return f, None, None
        d1 = pot.drho(s)
        force = d1 * w * r                                                             # (k,)
        weight = d1 * w
        # d r / d p_world: n^T d(pixel)/d(p_cam) R.
        qn = np.einsum("kc,kcj->kj", nrm, projection_jacobian(self.camera.K, view.positions_cam[idx])) @ self.camera.R
        pos_w = model.nodes_world(pose)[0][idx]
        jac = np.concatenate([point_jacobian(pose, model.node_body[idx], pos_w),
                              model.node_param_jacobian(pose)[idx]], axis=2)          # (k, 3, dim)
        drdz = np.einsum("kj,kjd->kd", qn, jac)
        g = scale * drdz.T @ force
        H = scale * (drdz.T * weight) @ drdz
        return f, g, H

    def cost(self, z: np.ndarray) -> float:
        return float(self._terms(np.asarray(z, dtype=float), False)[0])

    def cost_grad_hess(self, z: np.ndarray):
        return self._terms(np.asarray(z, dtype=float), True)


def _shape_sd(base: BodyModel, z_ref: np.ndarray, index: np.ndarray, config: InitConfig) -> np.ndarray:
    """Prior sd of shape parameters: relative for semi-axes, absolute for tapers."""
    names = [base.param_names[i - base.ndof].split(".")[1] for i in index]
    return np.array([config.shape_sd * (z_ref[i] if n.startswith("a") else 1.0) for i, n in zip(index, names)])


def _volumetric_index(model: BodyModel) -> np.ndarray:
    """Positions in z of every part key's cross-section semi-axes and tapers."""
    D, npr = model.ndof, len(PROPORTION_NAMES)
    cols = [PARAM_NAMES.index(n) for n in _VOLUMETRIC]
    return np.array([D + npr + k * NPARAM + c for k in range(len(model.shape_keys)) for c in cols], dtype=np.int64)


def _stage_bounds(model: BodyModel, z: np.ndarray, z_std: np.ndarray, config: InitConfig, free_q: bool,
                  free_props: bool, shape_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on z: joint limits, the boxes around the standard proportions and shapes (z_std);
    parameters the stage does not estimate are fixed at z."""
    D, npr = model.ndof, len(PROPORTION_NAMES)
    p_lo, p_hi = model.param_bounds()
    lo = np.concatenate([model.lower, p_lo])
    hi = np.concatenate([model.upper, p_hi])
    box_lo, box_hi = proportion_bounds(standard_proportions(PROPORTION_NAMES), config.proportion_tolerance)
    lo[D:D + npr] = np.maximum(lo[D:D + npr], box_lo)
    hi[D:D + npr] = np.minimum(hi[D:D + npr], box_hi)
    for i in shape_index:
        if model.param_names[i - D].endswith((".a1", ".a2")):
            lo[i] = max(lo[i], z_std[i] * (1 - config.shape_tolerance))
            hi[i] = min(hi[i], z_std[i] * (1 + config.shape_tolerance))
        else:
            lo[i], hi[i] = max(lo[i], -config.taper_limit), min(hi[i], config.taper_limit)
    fixed = np.ones(z.size, dtype=bool)
    fixed[shape_index] = False
    if free_q:
        fixed[:D] = False
    if free_props:
        fixed[D:D + npr] = False
    lo[fixed], hi[fixed] = z[fixed], z[fixed]
    return lo, hi


def _depth_guess(model: BodyModel, camera: Camera, joints_2d: np.ndarray, sigma_px: float) -> float:
    """Root depth (metres along the optical axis) at which the standard body's bones match their clicks.

    A bone (a limb of the skeleton: its length does not depend on the pose) of length L clicked l px
    long gives depth <= f L / l, with equality when it lies parallel to the image plane. The least
    foreshortened bone is the tightest bound, but the plain minimum over bones also picks the
    largest click-noise excursion (a few pixels on bones a few tens of pixels long), which biases
    the guess toward the camera; each bound is therefore relaxed by one standard deviation of its
    click noise (sqrt(2) sigma_px on a length), and the median of the three tightest is taken.
    3 m when no bone is usable.
    """
    rest = model.keypoints(model.forward(np.zeros(model.ndof)))
    names = model.joint_names
    ok = np.all(np.isfinite(joints_2d), axis=1)
    bounds = []
    for p, c in model.spec.limbs:
        i, j = names.index(p), names.index(c)
        length_m = float(np.linalg.norm(rest[i] - rest[j]))
        length_px = float(np.linalg.norm(joints_2d[i] - joints_2d[j])) if ok[i] and ok[j] else 0.0
        if length_m > _MIN_BONE_M and length_px > 4.0 * sigma_px:
            bounds.append(length_m / length_px * (1.0 + np.sqrt(2.0) * sigma_px / length_px))
    focal = float(np.sqrt(camera.K[0, 0] * camera.K[1, 1]))
    return focal * float(np.median(sorted(bounds)[:3])) if bounds else 3.0


def _root_starts(model: BodyModel, camera: Camera, joints_2d: np.ndarray, sigma_px: float) -> list[np.ndarray]:
    """Upright root placements on the pelvis click's viewing ray at the depth guess, four headings."""
    q = np.zeros(model.ndof)
    names = model.dof_names
    if not all(n in names for n in _ROOT_T + ("root_rz",)) or "pelvis" not in model.joint_names:
        return [q]
    depth = _depth_guess(model, camera, joints_2d, sigma_px)
    u = joints_2d[model.joint_names.index("pelvis")]
    ray = np.linalg.solve(camera.K, np.array([u[0], u[1], 1.0]))
    root = cam_to_world(camera.T_cam_world, depth * ray / ray[2])
    to_cam = camera.center_world - root
    toward = float(np.arctan2(to_cam[1], to_cam[0]))
    starts = []
    for heading in (0.0, np.pi, 0.5 * np.pi, -0.5 * np.pi):
        s = q.copy()
        s[[names.index(n) for n in _ROOT_T]] = root
        s[names.index("root_rz")] = toward + heading
        starts.append(s)
    return starts


def _run(objective: _FitObjective, z0: np.ndarray, config: InitConfig, max_iter: int | None = None) -> OptimizeResult:
    return minimize(objective, z0, max_iter=config.max_iter if max_iter is None else max_iter,
                    gtol=1e-8, xtol=1e-10, ftol=1e-10, lam0=config.lam0)


def _stage_result(name: str, res: OptimizeResult, start_costs: tuple[float, ...] = ()) -> StageResult:
    return StageResult(name, StageStatus.RAN, res.cost, res.status, res.iterations, res.cost_evals, start_costs)


def _distinct(view: ModelView, q: np.ndarray, others: list[np.ndarray], tol_m: float) -> bool:
    """q's joints differ from every one of `others`' by more than tol_m somewhere (camera frame)."""
    j = view.joints_cam(q)
    return all(np.max(np.linalg.norm(j - view.joints_cam(o), axis=1)) > tol_m for o in others)


def _stage1(model: BodyModel, camera: Camera, joints_2d: np.ndarray, config: InitConfig, sigma_px: float,
            z_std: np.ndarray, rng: np.random.Generator) -> tuple[list[OptimizeResult], tuple[float, ...], _FitObjective]:
    """Stage 1 from several starts with early rejection; the converged results, best first.

    Every start is optimized for `probe_iter` iterations; only the `keep_starts` lowest are
    optimized to convergence (a start whose probe cost is far above the best rarely overtakes it:
    its limbs sit in the wrong joint-limit corner). Returns the converged results sorted by cost,
    the final cost of every start (probe cost for the rejected ones) and the stage's objective.
    """
    D = model.ndof
    none = np.array([], dtype=np.int64)
    lo, hi = _stage_bounds(model, z_std, z_std, config, True, True, none)
    objective = _FitObjective(model, camera, joints_2d, config, lo, hi, z_std, z_std, none, None, sigma_px)
    non_root = np.array([not n.startswith("root_") for n in model.dof_names])
    roots = _root_starts(model, camera, joints_2d, sigma_px)
    probes = []
    for q0 in roots:
        for k in range(max(1, config.starts // len(roots))):
            q = q0.copy()
            if k:
                q[non_root] += rng.normal(0.0, config.start_sd_rad, int(non_root.sum()))
            probes.append(_run(objective, np.concatenate([q, z_std[D:]]), config, config.probe_iter))
    order = np.argsort([p.cost for p in probes], kind="stable")
    costs = [p.cost for p in probes]
    finished = []
    for i in order[:config.keep_starts]:
        res = _run(objective, probes[i].x, config, config.max_iter - config.probe_iter)
        res = res if res.cost <= probes[i].cost else probes[i]
        costs[i] = res.cost
        finished.append(res)
    finished.sort(key=lambda r: r.cost)
    return finished, tuple(costs), objective


def _flip_candidates(model: BodyModel, camera: Camera, objective: _FitObjective, best: OptimizeResult,
                     config: InitConfig) -> list[OptimizeResult]:
    """Stage-1 optima reached from `best` with one limb flipped in depth (tracker.depth_flip), each refitted."""
    D = model.ndof
    fitted = model.with_param_vector(best.x[D:])
    view = ModelView(fitted, camera)
    names = model.joint_names
    out = []
    for p, c in model.spec.limbs:
        q = flip_limb(view, best.x[:D], (names.index(p), names.index(c)), fitted.lower, fitted.upper)
        if q is not None:
            out.append(_run(objective, np.concatenate([q, best.x[D:]]), config, config.flip_iter))
    return out


def _hypotheses(model: BodyModel, camera: Camera, joints_2d: np.ndarray, config: InitConfig, sigma_px: float,
                z_std: np.ndarray, final: OptimizeResult, candidates: list[OptimizeResult]) -> tuple[InitHypothesis, ...]:
    """The first mixture: the final estimate, then the distinct near-tie interpretations of the clicks.

    Each candidate within `hypothesis_cost_gap` of the best stage-1 cost is refitted, pose only, under
    stage 1's terms (clicks, priors, interpenetration) with the final body model, so that all
    hypotheses share one body. Every hypothesis, the final estimate included, is scored by that
    objective: with the stated click noise it is a negative log likelihood, so the weights are
    exp(-cost). The contour term is left out of the weights: it counts hundreds of strongly
    correlated nodes as independent, so its differences are no log-likelihood ratios. The final
    estimate comes first (the single-hypothesis trackers start from it); at most `max_hypotheses`.
    """
    D = model.ndof
    none = np.array([], dtype=np.int64)
    view = ModelView(model.with_param_vector(final.x[D:]), camera)
    lo, hi = _stage_bounds(model, final.x, z_std, config, True, False, none)
    pose_objective = _FitObjective(model, camera, joints_2d, config, lo, hi, z_std, final.x, none, None, sigma_px)
    hyps = [InitHypothesis(final.x[:D], final.covariance[:D, :D], pose_objective.cost(final.x))]
    best_cost = min(c.cost for c in candidates)
    for cand in sorted(candidates, key=lambda r: r.cost):
        if len(hyps) >= config.max_hypotheses or cand.cost > best_cost + config.hypothesis_cost_gap:
            break
        if not _distinct(view, cand.x[:D], [h.q for h in hyps], config.hypothesis_tol_m):
            continue
        res = _run(pose_objective, np.concatenate([cand.x[:D], final.x[D:]]), config, config.flip_iter)
        if np.all(np.isfinite(res.x)) and _distinct(view, res.x[:D], [h.q for h in hyps], config.hypothesis_tol_m):
            hyps.append(InitHypothesis(res.x[:D], res.covariance[:D, :D], float(res.cost)))
    w = weights_from_costs(np.array([h.cost for h in hyps]), 1.0)
    return tuple(dataclasses.replace(h, weight=float(wi)) for h, wi in zip(hyps, w))


def initialize(model: BodyModel, camera: Camera, clicks: InitClicks,
               frame: FrameFeatures | np.ndarray | None = None, *, rng: np.random.Generator,
               config: InitConfig | None = None) -> InitResult:
    """Initial pose, body model, pose covariance and first mixture from the first frame's joint clicks.

    model: the standard-humanoid BodyModel of the sequence's skeleton (its node grid is kept).
    clicks: InitClicks in model.joint_names order; their stated click_noise_px (floored at
    MIN_CLICK_SD_PX: a click is never exact) sets the click term's sigma, else config.sigma_px.
    frame: the first frame's FrameFeatures, or its (H, W, 3) uint8 RGB image (features are
    extracted), or None (clicks only: stages 2-3 skipped). rng: the tracker's random stream
    (stage-1 start perturbations).
    """
    config = config or InitConfig()
    if tuple(clicks.joint_names) != tuple(model.joint_names):
        raise ValueError(f"clicks name joints {clicks.joint_names}, the model has {model.joint_names}")
    sigma_px = config.sigma_px if clicks.click_noise_px is None else max(clicks.click_noise_px, MIN_CLICK_SD_PX)
    features = frame
    if isinstance(frame, np.ndarray):
        features = FeatureExtractor(image_size=camera.image_size).extract(None, frame, source="initial frame")
    joints_2d = np.asarray(clicks.joints_2d, dtype=float)
    D = model.ndof
    z_std = np.concatenate([np.zeros(D), model.param_vector()])

    # Stage 1: pose and proportions from the clicks, several starts, then the limb flips of the best.
    finished, start_costs, stage1 = _stage1(model, camera, joints_2d, config, sigma_px, z_std, rng)
    best = finished[0]
    candidates = finished + _flip_candidates(model, camera, stage1, best, config)
    best = min(candidates, key=lambda r: r.cost)
    stages = [_stage_result("pose_and_proportions", best, start_costs)]
    final = best

    if features is None:
        stages += [StageResult(n, StageStatus.SKIPPED, final.cost, None, 0, 0) for n in ("volumetric", "full")]
    else:
        z1 = best.x
        shape_index = _volumetric_index(model)
        lo, hi = _stage_bounds(model, z1, z_std, config, False, False, shape_index)
        res2 = _run(_FitObjective(model, camera, joints_2d, config, lo, hi, z_std, z1, shape_index, features, sigma_px),
                    z1, config, config.contour_iter)
        stages.append(_stage_result("volumetric", res2))
        lo, hi = _stage_bounds(model, res2.x, z_std, config, True, True, shape_index)
        res3 = _run(_FitObjective(model, camera, joints_2d, config, lo, hi, z_std, res2.x, shape_index, features,
                                  sigma_px), res2.x, config, config.contour_iter)
        stages.append(_stage_result("full", res3))
        final = res3

    hyps = _hypotheses(model, camera, joints_2d, config, sigma_px, z_std, final, candidates)
    fitted = model.with_param_vector(final.x[D:])
    q, cov = final.x[:D], final.covariance[:D, :D]
    reproj = np.linalg.norm(camera.project(fitted.keypoints(fitted.forward(q))) - joints_2d, axis=1)
    return InitResult(fitted, q, cov, tuple(stages), reproj, _depth_sd(model, camera, q, cov), hyps)


def _depth_sd(model: BodyModel, camera: Camera, q: np.ndarray, cov: np.ndarray) -> float | None:
    names = model.dof_names
    if not all(n in names for n in _ROOT_T):
        return None
    i = [names.index(n) for n in _ROOT_T]
    ray = q[i] - camera.center_world
    ray /= np.linalg.norm(ray)
    return float(np.sqrt(max(ray @ cov[np.ix_(i, i)] @ ray, 0.0)))
