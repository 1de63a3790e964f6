"""The robust observation likelihood of one frame (paper eqs. 5-9), over the model's surface nodes.

Nodes are labelled by tracker.visibility. Contour nodes are matched to image edges by a search
along their projected normal: every local maximum of edge energy above a threshold within the
window, with a gradient direction compatible with the normal, is kept and weighted by the
motion-boundary weight W = 1 - k S_p at the match (eq. 8). The matches of one search line are
fused by probabilistic assignment (Fig. 3e): match m gets probability p_m ~ W_m exp(-t_m^2 / 2 sigma^2)
from its offset t_m, and the node's single residual is its displacement along the normal from the
p-weighted mean match, weighted by the p-weighted mean W. (Summing one robust term per match
instead makes clutter add cost and pulls the contour towards the middle of all edges in reach.) Visible interior
nodes carry the motion term, measured from the previous pose in one of two ways. As in the paper,
through the optical flow: the node's image position at the previous pose, transported by the flow,
is where it should project now (eq. 9, FlowTargets; the transport may instead be each part's own
matched motion, tracker.part_motion, which does not smooth a thin limb into the background). Or
directly, by brightness constancy of the model's own surface (PhotometricTemplates): the node
shows now the grey level it showed in the previous frame at its previous projection. A dense flow smooths the subject's motion into the static
background at every limb boundary and shortens it (bench flow measures by how much); the direct term
compares only pixels the model covers, and its rigid parts pool the nodes' one-dimensional brightness
constraints into the part's motion. Back-facing nodes cost nu,
occluded ones k nu (out of view, behind the camera or off the image, at least nu, so that a cheap
occlusion cost never makes moving the body out of view pay); the total is normalised by 1 / (N nu)
(eq. 5), so every node contributes.
The case the paper leaves open, a visible node without a usable measurement (a contour node with no
edge in its window; an interior node without a motion measurement: first frame, flow outlier, not
visible before),
costs k_unmeasured nu, by default nu like a back-facing node: an unmeasured node says as little
about the pose as a hidden one, so neither hiding nodes nor exposing unmeasured ones changes the
cost. (Charging such nodes nothing, or more than a hidden node, makes the fit prefer poses that
expose more, or less, surface; bench drift measures it.) Flow residuals have their own scale
flow_sigma (eq. 9's rho_jf), since flow errors are not edge localisation errors, and may be
weighted by what the node's window can measure (with_aperture: a window on a stripe fixes only the
motion across it); brightness residuals theirs, photometric_sigma in grey levels.

Cost, gradient and Gauss-Newton Hessian come from the fused kernel in tracker.likelihood_kernel.
`evaluate(state, assoc)` is the cost for fixed labels (those in `state`) and fixed associations:
a smooth function of the pose, with exact gradient and Gauss-Newton Hessian. `cost` and
`cost_grad_hess` re-associate at the state they are given (the full, piecewise-smooth cost);
tracker.irls's fit holds labels and associations fixed between re-associations, and evaluates
that frozen cost through tracker.evaluator, which calls the same kernel with this frame's
arguments (`kernel_scalars`, `motion_args`, `structure`).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tracker import likelihood_kernel as kern
from tracker.likelihood_kernel import TERM_NAMES
from tracker.camera import Camera, project_cam
from tracker.features import FrameFeatures
from tracker.kinematics import Pose
from tracker.part_motion import part_motion
from tracker.robust import RobustPotential
from tracker.visibility import NodeLabel, NodeView

_LABEL_CODES = np.array([NodeLabel.VISIBLE, NodeLabel.CONTOUR, NodeLabel.BACK_FACING, NodeLabel.OCCLUDED],
                        dtype=np.int64)


@dataclass(frozen=True)
class ObservationParams:
    """Settings of the observation term.

    potential: the robust potential (sigma in pixels, also the width of the assignment
    probabilities that fuse a search line's matches). k_occ: occluded-node cost in view, in units of nu.
    k_unmeasured: cost of a visible node without a measurement, in units of nu. flow_sigma: scale
    of the flow residuals, pixels (None: the potential's sigma). photometric_sigma: scale of the
    brightness residuals of the photometric motion term, grey levels.
    window_px: half-length of the edge search line. k_motion: W = 1 - k_motion S_p.
    edge_threshold: minimum edge energy (in [0, 1)) of a match. orientation_tol_deg: largest angle
    between a match's intensity gradient and the search line. second_order_hessian: use the
    clamped curvature rho' + 2 s rho'' instead of the IRLS weight rho'.
    """

    potential: RobustPotential
    k_occ: float = 1.2
    window_px: int = 15
    k_motion: float = 0.3
    edge_threshold: float = 0.3
    orientation_tol_deg: float = 45.0
    second_order_hessian: bool = False
    k_unmeasured: float = 1.0
    flow_sigma: float | None = None
    photometric_sigma: float = 16.0


@dataclass(frozen=True)
class DofStructure:
    """How DOFs share bodies, for the kernel's per-body reduction.

    dof_set: (D,) int64, index of each DOF's ancestor column (the set of bodies it moves) among
    the S distinct ones; set_mask: (S, B) bool, those sets; pair_set: (D, D) int64, the set of
    bodies both DOFs move (the deeper DOF's set), -1 where they share none; moved: (B,) bool, the
    bodies some DOF moves (the others, like arm8's torso and head, keep one pose).
    """

    dof_set: np.ndarray
    set_mask: np.ndarray
    pair_set: np.ndarray
    moved: np.ndarray


def dof_structure(ancestor: np.ndarray) -> DofStructure:
    """DofStructure of an ancestor mask (B, D) (DOF d moves body b); the sets must form a tree.

    Memoised on the mask's contents (every frame objective of a run has the same one, and the
    pairwise scan costs milliseconds); the returned arrays are read-only.
    """
    anc = np.ascontiguousarray(ancestor, dtype=bool)
    return _dof_structure(anc.tobytes(), anc.shape)


@functools.lru_cache(maxsize=32)
def _dof_structure(mask: bytes, shape: tuple[int, int]) -> DofStructure:
    anc = np.frombuffer(mask, dtype=bool).reshape(shape)
    sets, dof_set = np.unique(anc.T, axis=0, return_inverse=True)
    dof_set = dof_set.reshape(-1).astype(np.int64)
    nd = anc.shape[1]
    pair = np.full((nd, nd), -1, dtype=np.int64)
    for d in range(nd):
        for e in range(nd):
            both = anc[:, d] & anc[:, e]
            if not both.any():
                continue
            if np.array_equal(both, anc[:, d]):
                pair[d, e] = dof_set[d]
            elif np.array_equal(both, anc[:, e]):
                pair[d, e] = dof_set[e]
            else:
                raise ValueError("ancestor mask is not a kinematic tree: two DOFs share bodies without nesting")
    out = DofStructure(dof_set, np.ascontiguousarray(sets), pair, anc.any(axis=1))
    for a in (out.dof_set, out.set_mask, out.pair_set, out.moved):
        a.setflags(write=False)
    return out


@dataclass(frozen=True)
class NodeState:
    """The model's nodes and DOFs at one pose, camera frame (OpenCV, metres).

    positions, normals: (N, 3) float64 nodes and unit outward normals; node_body: (N,) int64;
    labels: (N,) int8 NodeLabel values; axes, anchors: (D, 3) float64 DOF axes and anchors;
    is_hinge: (D,) bool.
    """

    positions: np.ndarray
    normals: np.ndarray
    node_body: np.ndarray
    labels: np.ndarray
    axes: np.ndarray
    anchors: np.ndarray
    is_hinge: np.ndarray


def node_state(view: NodeView, pose: Pose, node_body: np.ndarray, camera: Camera) -> NodeState:
    """NodeState from a visibility NodeView (camera frame) and the Pose (world) it was computed at."""
    R, t = camera.R, camera.t
    return NodeState(view.positions_cam, view.normals_cam, node_body, view.labels,
                     np.ascontiguousarray(pose.axes @ R.T), np.ascontiguousarray(pose.anchors @ R.T + t),
                     pose.is_hinge)


@dataclass(frozen=True)
class FlowTargets:
    """Where each node should project in this frame according to the flow: target (N, 2) pixels,
    valid (N,) bool (the node was visible at the previous pose, inside the image, and the flow
    there is defined and, where flagged vectors are rejected, passed the forward-backward check),
    extra_var (N,) pixels^2 added to the flow residual's squared scale (0: the configured scale);
    whiten (N, 3) or None: the symmetric square root W of each residual's 2x2 weight, as (W_uu,
    W_uv, W_vv): the residual r enters as |W r| (None: W = I, eq. 9's isotropic residual)."""

    target: np.ndarray
    valid: np.ndarray
    extra_var: np.ndarray
    whiten: np.ndarray | None = None


@dataclass(frozen=True)
class PhotometricTemplates:
    """The brightness each node showed in the previous frame: template (N,) grey levels of the
    smoothed previous frame at the node's projection under the previous pose; valid (N,) bool (the
    node was visible there and inside the image). Brightness constancy says the node shows the same
    grey level where it projects now."""

    template: np.ndarray
    valid: np.ndarray


def _front_projections(camera: Camera, positions_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) pixels of the camera-frame points (N, 3), NaN behind the camera, and (N,) bool: in front."""
    p = np.asarray(positions_cam, dtype=float)
    front = p[:, 2] > 1e-6
    uv = np.full((len(p), 2), np.nan)
    uv[front] = project_cam(camera.K, p[front])
    return uv, front


def _seen_projections(camera: Camera, image_size: tuple[int, int], prev_positions_cam: np.ndarray,
                      prev_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) pixels of the nodes at the previous pose (NaN behind the camera) and (N,) bool: the
    node was visible or on the contour there, and projected inside the image."""
    uv, front = _front_projections(camera, prev_positions_cam)
    w, h = image_size
    seen = (prev_labels == NodeLabel.VISIBLE) | (prev_labels == NodeLabel.CONTOUR)
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    return uv, seen & inside


FLOW_OUTLIER_RULES = ("reject", "robust", "weighted")
# Where eq. 9's flow targets come from: the dense flow (flow_targets), part matching
# (part_flow_targets) or Lucas-Kanade at the nodes (lk_flow_targets).
FLOW_SOURCES = ("dense", "parts", "parts+dense", "lk", "lk+dense", "parts+lk")


def flow_targets(camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                 prev_labels: np.ndarray, *, outliers: str) -> FlowTargets:
    """Flow-transported previous projections u_prev + flow(u_prev) of nodes seen at the previous pose.

    prev_positions_cam: (N, 3) camera-frame node positions at the previous pose, prev_labels (N,)
    their labels. Requires features with flow (a frame that has a predecessor). A node has a target
    where the flow sampled at its previous projection is defined (finite: an oracle's flow is NaN
    where it has none) and carries it inside the image. outliers (FLOW_OUTLIER_RULES): 'reject',
    also only where features.flow_outlier (the flow's forward-backward and brightness checks)
    passes there; 'robust', every such vector at the configured scale; 'weighted', every such
    vector with its forward-backward error e (features.flow_fb_error) as an uncertainty of its
    own: extra_var = e^2, so its residual's scale is sqrt(sigma^2 + e^2).
    """
    if outliers not in FLOW_OUTLIER_RULES:
        raise ValueError(f"outliers must be one of {FLOW_OUTLIER_RULES}, got {outliers!r}")
    if not features.has_flow:
        raise ValueError("flow_targets needs features computed with a previous frame")
    if outliers == "weighted" and features.flow_fb_error is None:
        raise ValueError("weighted flow targets need features with the forward-backward error")
    uv, valid = _seen_projections(camera, features.image_size, prev_positions_cam, prev_labels)
    w, h = features.image_size
    target, extra_var = np.zeros((len(uv), 2)), np.zeros(len(uv))
    if valid.any():
        x, y = uv[valid, 0], uv[valid, 1]
        x0 = np.minimum(x.astype(np.int64), w - 2)
        y0 = np.minimum(y.astype(np.int64), h - 2)
        ax, ay = (x - x0)[:, None], (y - y0)[:, None]
        f = features.flow
        flow = ((1 - ay) * ((1 - ax) * f[y0, x0] + ax * f[y0, x0 + 1])
                + ay * ((1 - ax) * f[y0 + 1, x0] + ax * f[y0 + 1, x0 + 1]))
        moved = uv[valid] + flow
        ok = np.isfinite(moved).all(axis=1)
        ok &= (moved[:, 0] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] >= 0) & (moved[:, 1] <= h - 1)
        xi, yi = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
        if outliers == "reject":
            ok &= ~features.flow_outlier[yi, xi]
        elif outliers == "weighted":
            extra_var[valid] = np.where(ok, np.square(features.flow_fb_error[yi, xi], dtype=float), 0.0)
        target[valid] = np.where(ok[:, None], moved, 0.0)
        valid[np.nonzero(valid)[0][~ok]] = False
    return FlowTargets(target, valid, extra_var)


def lk_flow_targets(camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                    prev_labels: np.ndarray, *, outliers: str, window_px: int, fb_threshold_px: float,
                    dense: bool = False, guess_positions_cam: np.ndarray | None = None,
                    guess_min_px: float = 0.0, guess_levels: int = 0,
                    guess_fill_only: bool = False) -> FlowTargets:
    """flow_targets' targets measured at the nodes themselves: pyramidal Lucas-Kanade (window_px
    square windows, tracker.point_tracks.LK_LEVELS levels) from each seen node's previous projection
    to this frame, then back. A node has a target where both runs converge and the target lies in
    the image; outliers (FLOW_OUTLIER_RULES) as flow_targets' with the round trip's error e in place
    of the dense checks: 'reject', also only where e <= fb_threshold_px; 'robust', every such
    vector; 'weighted', every such vector with extra_var = e^2. It tracks on features.point_tracks'
    images (by default both frames' texture, FeatureConfig.lk_texture_sigma_px), each point once
    per frame. Unlike the dense flow, a window sees only its own few pixels, so a thin limb's
    motion is not averaged with the still background beside it. guess_positions_cam: None, or (N, 3)
    camera-frame nodes of a predicted pose (ObjectiveConfig.lk_guess): a seen node whose projection
    there lies guess_min_px or more from its previous one is tracked again, at full resolution with
    guess_levels pyramid levels, starting from that prediction (with guess_fill_only, only where
    the first track gives no target), and keeps the second track's result. Through the pyramid, a
    window on a thin limb that moves far sees mostly the still background at the coarse levels and
    ends near no motion, often with a round trip that passes. dense: a seen node that Lucas-Kanade
    gives no target (a flat or ambiguous window, a failed round trip) takes flow_targets' under the
    same rule instead (flow_source 'lk+dense')."""
    if outliers not in FLOW_OUTLIER_RULES:
        raise ValueError(f"outliers must be one of {FLOW_OUTLIER_RULES}, got {outliers!r}")
    if features.point_tracks is None:
        raise ValueError("lk_flow_targets needs features of a frame with a predecessor, with point_tracks on")
    uv, valid = _seen_projections(camera, features.image_size, prev_positions_cam, prev_labels)
    target, extra_var = np.zeros((len(uv), 2)), np.zeros(len(uv))
    if valid.any():
        w, h = features.image_size
        idx = np.flatnonzero(valid)

        def kept(moved, error, ok):
            ok = ok & (moved[:, 0] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] >= 0) & (moved[:, 1] <= h - 1)
            return ok & (error <= fb_threshold_px) if outliers == "reject" else ok

        moved, error, ok = features.point_tracks.track(uv[idx], window_px)
        ok = kept(moved, error, ok)
        if guess_positions_cam is not None:
            guess, front = _front_projections(camera, np.asarray(guess_positions_cam, dtype=float)[idx])
            with np.errstate(invalid="ignore"):
                use = front & (np.linalg.norm(guess - uv[idx], axis=1) >= guess_min_px)
            if guess_fill_only:
                use &= ~ok
            if use.any():
                gm, ge, gok = features.point_tracks.track(uv[idx][use], window_px, guess=guess[use], levels=guess_levels)
                moved[use], error[use], ok[use] = gm, ge, kept(gm, ge, gok)
        if outliers == "weighted":
            extra_var[valid] = np.where(ok, np.square(error), 0.0)
        target[valid] = np.where(ok[:, None], moved, 0.0)
        valid[idx[~ok]] = False
    if not dense:
        return FlowTargets(target, valid, extra_var)
    fill = flow_targets(camera, features, prev_positions_cam, prev_labels, outliers=outliers)
    return FlowTargets(np.where(valid[:, None], target, fill.target), valid | fill.valid,
                       np.where(valid, extra_var, fill.extra_var))


def with_aperture(targets: FlowTargets, camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                  prev_labels: np.ndarray, *, window_px: int, noise: float, sigma_px: float) -> FlowTargets:
    """`targets` with each residual weighted by what the node's window in the previous frame can
    measure. A window of mean structure tensor G (tracker.point_tracks.PointTracks.structure, on
    the images Lucas-Kanade tracks) fixes a motion along G's eigenvector k to about
    noise / sqrt(lambda_k) pixels (noise: grey levels), so the residual's covariance is
    sigma_px^2 I + noise^2 G^-1 (sigma_px: the flow residual's own scale, pixels) and its weight, in
    units of sigma_px^-2, A = sigma_px^2 (sigma_px^2 I + noise^2 G^-1)^-1, with eigenvalues
    lambda_k / (lambda_k + noise^2 / sigma_px^2): about 1 across a stripe, about 0 along it,
    where the window sees no motion whatever the true one (the measured component there is about
    none of it). W = A^(1/2)."""
    if features.point_tracks is None:
        raise ValueError("with_aperture needs features of a frame with a predecessor, with point_tracks on")
    if noise <= 0.0 or sigma_px <= 0.0:
        raise ValueError(f"with_aperture needs noise > 0 and sigma_px > 0, got {noise} and {sigma_px}")
    whiten = _whitening(None, len(targets.valid))
    uv, seen = _seen_projections(camera, features.image_size, prev_positions_cam, prev_labels)
    idx = np.flatnonzero(targets.valid & seen)
    if len(idx):
        tracks = features.point_tracks
        tensor = tracks.structure(window_px)
        h, w = tensor.shape[:2]
        xi = np.clip(np.rint(uv[idx, 0]).astype(np.int64), 0, w - 1)
        yi = np.clip(np.rint(uv[idx, 1]).astype(np.int64), 0, h - 1)
        # A pixel's weight depends on the pixel alone: the frame's objectives (one per mode) share
        # most of their nodes' pixels, so each is computed once per frame pair.
        kappa = (noise / sigma_px) ** 2
        known, done = tracks.derived.setdefault(("aperture", int(window_px), kappa),
                                                (np.empty((h * w, 3)), np.zeros(h * w, dtype=bool)))
        pixel = yi * w + xi
        new = np.unique(pixel[~done[pixel]])
        if len(new):
            t = tensor.reshape(-1, 3)[new].astype(float)
            G = np.stack([np.stack([t[:, 0], t[:, 1]], -1), np.stack([t[:, 1], t[:, 2]], -1)], -2)
            lam, vec = np.linalg.eigh(G)
            lam = np.maximum(lam, 0.0)
            root = np.sqrt(lam / (lam + kappa))
            W = np.einsum("nik,nk,njk->nij", vec, root, vec)
            known[new, 0], known[new, 1], known[new, 2] = W[:, 0, 0], W[:, 0, 1], W[:, 1, 1]
            done[new] = True
        whiten[idx] = known[pixel]
    return dataclasses.replace(targets, whiten=whiten)


def track_seen_nodes(camera: Camera, features: FrameFeatures, previous: Sequence[tuple[np.ndarray, np.ndarray]],
                     window_px: int) -> None:
    """Track now, in one Lucas-Kanade run, the nodes seen at each of several previous poses
    (`previous`: (positions_cam (N, 3), labels (N,)) per pose), as lk_flow_targets from each pose
    would (window_px square windows, no guess). features.point_tracks keeps every track and a track
    depends on its point alone, so lk_flow_targets' targets are then the same as without this call:
    what changes is only that the frame's poses share one run (two OpenCV calls, each building both
    images' pyramids) instead of one run each."""
    if features.point_tracks is None:
        raise ValueError("track_seen_nodes needs features of a frame with a predecessor, with point_tracks on")
    seen = []
    for positions, labels in previous:
        uv, valid = _seen_projections(camera, features.image_size, positions, labels)
        seen.append(uv[valid])
    if seen:
        features.point_tracks.track(np.concatenate(seen), window_px)


def part_flow_targets(camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                      prev_labels: np.ndarray, node_body: np.ndarray, *,
                      fallback: tuple[FlowTargets, FlowTargets] | None = None) -> FlowTargets:
    """flow_targets' targets from part matching (tracker.part_motion): a node seen at the previous
    pose (prev_positions_cam (N, 3), prev_labels (N,)) is carried by its part's (node_body (N,))
    matched motion, where the part has one and it lands in the image. The template of each part: its
    nodes visible at the previous pose. fallback: None, part matching alone; else another
    measurement's targets of the same nodes, (every defined vector, the vectors its outlier rule
    keeps): a part whose template the first explains as well as its match does, or that has no
    unique match, keeps the second (flow_source 'parts+dense': flow_targets'; 'parts+lk':
    lk_flow_targets' with the dense fill). Requires features with both frames' grey images
    (FeatureConfig.grey)."""
    if features.prev_grey is None or features.grey is None:
        raise ValueError("part_flow_targets needs features of a frame with a predecessor, with grey on")
    uv, valid = _seen_projections(camera, features.image_size, prev_positions_cam, prev_labels)
    visible = valid & (prev_labels == NodeLabel.VISIBLE)
    uv0 = np.where(valid[:, None], uv, 0.0)
    other_motion = None
    if fallback is not None:
        # A part's pixels are judged with all the other measurement's defined vectors; its targets
        # follow that measurement's rule.
        every, kept = fallback
        other_motion = np.where(every.valid[:, None], every.target - uv0, np.nan)
    motion, matched = part_motion(features.prev_grey, features.grey, uv0, node_body, valid, visible, other_motion)
    target = uv0 + motion
    w, h = features.image_size
    with np.errstate(invalid="ignore"):
        valid = matched & (target[:, 0] >= 0) & (target[:, 0] <= w - 1) & (target[:, 1] >= 0) & (target[:, 1] <= h - 1)
    if fallback is None:
        return FlowTargets(np.where(valid[:, None], target, 0.0), valid, np.zeros(len(uv)))
    keep = ~matched & kept.valid
    return FlowTargets(np.where(valid[:, None], target, kept.target), valid | keep, np.where(keep, kept.extra_var, 0.0))


def photometric_templates(camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                          prev_labels: np.ndarray) -> PhotometricTemplates:
    """The previous frame's smoothed brightness at the projections of the nodes seen at the previous
    pose (prev_positions_cam (N, 3) camera frame, prev_labels (N,)). Requires features with a
    previous frame."""
    if features.prev_intensity is None:
        raise ValueError("photometric_templates needs features of a frame with a predecessor, with intensity on")
    uv, valid = _seen_projections(camera, features.image_size, prev_positions_cam, prev_labels)
    template = np.zeros(len(uv))
    # Sampled as the kernel samples the current frame, so equal images give zero residuals to the bit.
    kern.sample_bilinear(features.prev_intensity, uv, valid, template)
    return PhotometricTemplates(template, valid)


@dataclass(frozen=True)
class Associations:
    """Edge matches of the contour nodes at a linearisation point.

    n_match: (N,) int64; match_uv: (N, MAX_MATCHES, 2) matched pixels; match_nrm: (N, 2) unit
    image normal of each node's search line; match_w: (N, MAX_MATCHES) edge weights W (match_uv
    and match_w are unspecified beyond each node's n_match: left unwritten, not zeroed);
    fused_uv: (N, 2) pixels, fused_w: (N,) the probabilistically fused target and weight of each
    node with n_match > 0 (what the likelihood uses).
    """

    n_match: np.ndarray
    match_uv: np.ndarray
    match_nrm: np.ndarray
    match_w: np.ndarray
    fused_uv: np.ndarray
    fused_w: np.ndarray


@dataclass(frozen=True)
class _AssociationMemo:
    """Edge searches made earlier in a frame: valid (N,) bool, the nodes they cover; positions and
    normals (N, 3), where those nodes were; assoc, the results (a node matches only where it is
    again exactly there)."""

    valid: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    assoc: Associations

    @staticmethod
    def empty(n: int) -> "_AssociationMemo":
        return _AssociationMemo(np.zeros(n, bool), np.empty((0, 3)), np.empty((0, 3)),
                                Associations(np.empty(0, np.int64), np.empty((0, kern.MAX_MATCHES, 2)),
                                             np.empty((0, 2)), np.empty((0, kern.MAX_MATCHES)), np.empty((0, 2)),
                                             np.empty(0)))


@dataclass(frozen=True)
class CostBreakdown:
    """The observation cost split by term (the names in TERM_NAMES: matched contour edges, flow,
    back-facing, occluded, off-image, contour without a match, interior without flow).

    total: the normalised cost (eq. 5's 1 / (N nu) included); cost: (7,) each term's share of it
    (they sum to total); count: (7,) int64 nodes in each term.
    """

    total: float
    cost: np.ndarray
    count: np.ndarray

    def as_dict(self) -> dict[str, float]:
        return dict(zip(TERM_NAMES, (float(c) for c in self.cost)))


def _whitening(flow: FlowTargets | None, n: int) -> np.ndarray:
    """(n, 3) contiguous float64 (W_uu, W_uv, W_vv) of `flow` (FlowTargets.whiten), the identity where it has none."""
    if flow is not None and flow.whiten is not None:
        return np.ascontiguousarray(flow.whiten, dtype=float)
    out = np.zeros((n, 3))
    out[:, 0] = out[:, 2] = 1.0
    return out


class ObservationLikelihood:
    """The observation term f_o for one frame: `cost(state)` and `cost_grad_hess(state)` over the DOFs.

    camera: the frame's camera (only K is used; states are in the camera frame). features: this
    frame's FrameFeatures. ancestor: (B, D) bool of the body model. The motion evidence from the
    previous pose, either, both or neither: flow, FlowTargets (eq. 9's flow residuals); photometric,
    PhotometricTemplates (brightness constancy at the nodes). Without any, interior visible nodes
    count as unmeasured.
    """

    def __init__(self, camera: Camera, features: FrameFeatures, ancestor: np.ndarray,
                 params: ObservationParams, flow: FlowTargets | None = None,
                 photometric: PhotometricTemplates | None = None):
        self.camera, self.features, self.params = camera, features, params
        self.structure = dof_structure(ancestor)
        if photometric is not None and features.intensity is None:
            raise ValueError("a photometric motion term needs features with the frame's intensity")
        self.flow, self.photometric = flow, photometric
        self._motion_args: tuple | None = None
        self._K = np.ascontiguousarray(camera.K, dtype=np.float64)
        self._cos_tol = float(np.cos(np.deg2rad(params.orientation_tol_deg)))
        self.unmeasured_cost = float(params.k_unmeasured * params.potential.nu)
        """Cost of a visible node without a measurement (no edge match, no valid flow)."""
        flow_sigma = params.potential.sigma if params.flow_sigma is None else params.flow_sigma
        self._flow_sigma2 = float(flow_sigma) ** 2
        self._memo: _AssociationMemo | None = None
        self._node_scratch: tuple[np.ndarray, np.ndarray] | None = None
        pot, st = params.potential, self.structure
        # The accumulation kernel's arguments that are fixed for the frame, gathered once.
        self._structure_args = (st.dof_set, st.set_mask, st.pair_set, st.moved)
        self.kernel_scalars = (int(pot.code), float(pot.sigma**2), self._flow_sigma2,
                               float(params.photometric_sigma) ** 2, float(pot.nu), float(params.k_occ),
                               self.unmeasured_cost, *(int(v) for v in features.image_size),
                               bool(params.second_order_hessian))
        """likelihood_kernel.accumulate's scalar arguments for this frame: potential code, sigma^2,
        flow_sigma^2, photometric_sigma^2, nu, k_occ, the unmeasured cost, width, height, second order."""
        self.label_codes = _LABEL_CODES
        """(4,) int64 label values in accumulate's order: visible, contour, back-facing, occluded."""

    def associate(self, state: NodeState) -> Associations:
        """Edge matches (and their fusion) of the contour nodes of `state`."""
        return self._associate(state.positions, state.normals, state.labels, self._memo_for(state))

    def _associate(self, pos, nrm, labels, memo: _AssociationMemo) -> Associations:
        n = len(pos)
        # The match arrays are four fifths of the output: zeroing them cost a sixth of a search.
        out = Associations(np.zeros(n, np.int64), np.empty((n, kern.MAX_MATCHES, 2)), np.zeros((n, 2)),
                           np.empty((n, kern.MAX_MATCHES)), np.zeros((n, 2)), np.zeros(n))
        p, f, m = self.params, self.features, memo.assoc
        kern.associate(pos, nrm, labels, int(NodeLabel.CONTOUR), self._K,
                       f.edge, f.edge_dir, f.motion_potential, int(p.window_px), float(p.edge_threshold),
                       self._cos_tol, float(p.k_motion), p.potential.sigma**2, out.n_match, out.match_uv,
                       out.match_nrm, out.match_w, out.fused_uv, out.fused_w, memo.valid, memo.positions,
                       memo.normals, m.n_match, m.match_uv, m.match_nrm, m.match_w, m.fused_uv, m.fused_w)
        return out

    def _memo_for(self, state: NodeState) -> "_AssociationMemo":
        """The edge search of every node on a body no DOF moves (such a node is where it was in any
        pose of this model), made once per frame on first use, whatever those nodes' labels."""
        n = len(state.positions)
        if self._memo is not None and len(self._memo.valid) == n:
            return self._memo
        static = ~self.structure.moved[state.node_body]
        empty = _AssociationMemo.empty(n)
        if not static.any():
            self._memo = empty
            return empty
        labels = np.where(static, np.int8(NodeLabel.CONTOUR), np.int8(NodeLabel.VISIBLE))
        assoc = self._associate(state.positions, state.normals, labels, empty)
        self._memo = _AssociationMemo(static, state.positions.copy(), state.normals.copy(), assoc)
        return self._memo

    def motion_args(self, n: int) -> tuple:
        """The kernel's motion arguments (flow target, flow valid, flow extra variance, flow whitening,
        template, photometric valid, intensity) for N = n nodes; a term that is absent is all invalid."""
        if self._motion_args is None or len(self._motion_args[1]) != n:
            flow, photo = self.flow, self.photometric
            self._motion_args = (flow.target if flow else np.zeros((n, 2)),
                                 flow.valid if flow else np.zeros(n, dtype=bool),
                                 flow.extra_var if flow else np.zeros(n),
                                 _whitening(flow, n),
                                 photo.template if photo else np.zeros(n),
                                 photo.valid if photo else np.zeros(n, dtype=bool),
                                 self.features.intensity if photo else np.zeros((2, 2), np.float32))
        return self._motion_args

    def _accumulate(self, state: NodeState, assoc: Associations, derivs: bool, per_node: bool = False):
        """(f, g, H, per-node terms (N,) int8, per-node costs (N,)); the per-node arrays are fresh
        with `per_node`, else scratch that the next call overwrites."""
        n, nd = len(state.positions), len(state.axes)
        motion = self.motion_args(n)
        g, H = np.zeros(nd), np.zeros((nd, nd))
        if per_node:
            term, node_cost = np.empty(n, np.int8), np.empty(n)
        else:
            if self._node_scratch is None or len(self._node_scratch[0]) != n:
                self._node_scratch = (np.empty(n, np.int8), np.empty(n))
            term, node_cost = self._node_scratch
        f, _ = kern.accumulate(state.positions, state.node_body, state.labels, _LABEL_CODES, self._K,
                               *motion, assoc.n_match, assoc.fused_uv, assoc.match_nrm, assoc.fused_w,
                               state.axes, state.anchors, state.is_hinge, *self._structure_args,
                               *self.kernel_scalars, derivs, g, H, term, node_cost, 0, 0.0, 0)
        return f, g, H, term, node_cost

    def evaluate(self, state: NodeState, assoc: Associations, derivs: bool = True):
        """f for fixed associations and labels; with `derivs`, (f, g (D,), H (D, D)) Gauss-Newton."""
        f, g, H = self._accumulate(state, assoc, derivs)[:3]
        return (f, g, H) if derivs else f

    def unmoved_prefix(self, node_body: np.ndarray) -> int:
        """How many leading nodes lie on bodies no DOF moves (arm8's torso and head come first)."""
        moving = self.structure.moved[node_body]
        return int(np.argmax(moving)) if moving.any() else len(node_body)

    def breakdown(self, state: NodeState, assoc: Associations) -> "CostBreakdown":
        """The cost of `state` with associations `assoc`, split by what each node contributed."""
        f, _, _, term, node_cost = self._accumulate(state, assoc, False, per_node=True)
        scale = 1.0 / (len(term) * self.params.potential.nu)
        k = len(kern.TERM_NAMES)
        return CostBreakdown(float(f), np.bincount(term, weights=node_cost, minlength=k) * scale,
                             np.bincount(term, minlength=k))

    def cost(self, state: NodeState) -> float:
        return self.evaluate(state, self.associate(state), derivs=False)

    def cost_grad_hess(self, state: NodeState) -> tuple[float, np.ndarray, np.ndarray]:
        return self.evaluate(state, self.associate(state), derivs=True)
