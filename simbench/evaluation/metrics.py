"""Benchmark metrics: pure functions of predicted and ground-truth joints (no I/O).

Inputs are camera-frame joints in metres, shape (T, J, 3) (OpenCV frame: z forward, the depth),
and boolean masks (T, J) of the joints that count. Outputs are in millimetres or pixels, with the
unit in the name.

The missing-prediction rule (the one rule; simbench.evaluation.evaluation applies it and reports the count as
`missing_frames`): a joint whose prediction is not finite is missing, and the evaluator treats a
frame with any missing joint as a frame with no prediction at all (`missing_frames`). Missing
joints are left out of the error means (MPJPE, PA-MPJPE, reprojection: no error can be computed,
so those means are over the predicted frames, and `missing_frames` says how many were not) and
count as lost wherever a metric gives a verdict: not tracked (`survival`), outside every PCK
threshold (`pck`, through `lost_as_inf`), and no depth sign scored.

Depth flips follow the paper's forwards/backwards ambiguity: for a limb (parent, child) the sign of
z_child - z_parent says whether the child is nearer or farther than the parent. That sign only
means something where the ground truth limb is clearly out of the image plane, so it is scored
only where the GT |dz| exceeds a fraction of the bone length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MM_PER_M = 1000.0
PCK_THRESHOLD_MM = 150.0
# Thresholds of the PCK curve whose mean is the AUC: 0, 5, ..., 150 mm.
PCK_AUC_THRESHOLDS_MM = np.linspace(0.0, PCK_THRESHOLD_MM, 31)


@dataclass(frozen=True)
class JointErrors:
    """Euclidean joint errors in millimetres.

    per_joint_frame: (T, J), NaN where masked out; per_frame: (T,) mean over counted joints (NaN if
    none); per_joint: (J,) mean over counted frames; mean: over every counted (frame, joint).
    """

    per_joint_frame: np.ndarray
    per_frame: np.ndarray
    per_joint: np.ndarray
    mean: float


@dataclass(frozen=True)
class FlipEpisode:
    """A depth flip of limb `limb` (index into the limbs) starting at frame `start`.

    `frames_to_recover`: frames from onset to the first scored frame with the right sign again;
    None if the flip lasts to the end of the sequence.
    """

    limb: int
    start: int
    frames_to_recover: int | None


@dataclass(frozen=True)
class DepthFlips:
    """Per-limb depth-sign errors of the best mode.

    state: (T, L) int8, 1 flipped, 0 right, -1 not scored (GT limb near the image plane or the
    prediction missing); flip_rate: (L,) flipped fraction of scored frames (NaN if none scored);
    episodes: flips held at least `min_hold` frames, in (limb, start) order.
    """

    state: np.ndarray
    flip_rate: np.ndarray
    episodes: tuple[FlipEpisode, ...]


@dataclass(frozen=True)
class Survival:
    """Tracking survival: tracked: (T,) bool, frame error below the threshold; first_lost: first
    frame that was not tracked, None if every frame was."""

    tracked: np.ndarray
    fraction: float
    first_lost: int | None


def _mask(pred: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Counted joints: the given mask (default all) and a finite prediction. (T, J) bool."""
    finite = np.all(np.isfinite(pred), axis=-1)
    return finite if mask is None else finite & np.asarray(mask, bool)


def _summarise(err_m: np.ndarray, mask: np.ndarray) -> JointErrors:
    err = np.where(mask, err_m * MM_PER_M, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_frame = np.nansum(err, axis=1) / mask.sum(axis=1)
        per_joint = np.nansum(err, axis=0) / mask.sum(axis=0)
    mean = float(np.nansum(err) / mask.sum()) if mask.any() else float("nan")
    return JointErrors(err, np.where(mask.any(axis=1), per_frame, np.nan),
                       np.where(mask.any(axis=0), per_joint, np.nan), mean)


def mpjpe_mm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> JointErrors:
    """Mean per-joint position error, no alignment. pred, gt: (T, J, 3) metres, same frame."""
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    m = _mask(pred, mask)
    return _summarise(np.linalg.norm(np.nan_to_num(pred - gt), axis=-1), m)


def root_joint_index(joint_names: tuple[str, ...] | list[str]) -> int:
    """The joint both skeletons are aligned on: 'pelvis' where the model has one (body34/body30),
    else the first joint (arm8's 'spine', its fixed torso)."""
    return list(joint_names).index("pelvis") if "pelvis" in joint_names else 0


def _root_aligned_error(pred: np.ndarray, gt: np.ndarray, root: int,
                        mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3) error of `pred` translated per frame so its root joint meets gt's (0 where a joint
    is missing) and the (T, J) mask of the joints that count: none in a frame whose predicted root
    is missing."""
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    m = _mask(pred, mask) & np.isfinite(pred[:, root : root + 1]).all(axis=-1)
    aligned = pred - pred[:, root : root + 1] + gt[:, root : root + 1]
    return np.nan_to_num(aligned - gt), m


def mpjpe_root_mm(pred: np.ndarray, gt: np.ndarray, root: int, mask: np.ndarray | None = None) -> JointErrors:
    """MPJPE after translating each frame so the root joints coincide. A frame whose predicted root
    is missing counts no joints."""
    err, m = _root_aligned_error(pred, gt, root, mask)
    return _summarise(np.linalg.norm(err, axis=-1), m)


def along_ray_mm(pred: np.ndarray, gt: np.ndarray, root: int, mask: np.ndarray | None = None) -> JointErrors:
    """The part of the root-aligned error (mpjpe_root_mm) along each true joint's viewing ray: |e . r|
    with e the joint's root-aligned error and r the unit ray from the camera centre to the true
    joint. What a monocular camera cannot see to first order is this part; the rest lies across
    the ray, where the image shows it. A frame whose predicted root is missing counts no joints."""
    err, m = _root_aligned_error(pred, gt, root, mask)
    gt = np.asarray(gt, float)
    ray = gt / np.linalg.norm(gt, axis=-1, keepdims=True)
    return _summarise(np.abs(np.sum(err * ray, axis=-1)), m)


def similarity_align(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Per-frame similarity Procrustes: `pred` mapped by the scale s, rotation R (det +1) and
    translation t minimising sum over counted joints of |s R p + t - g|^2 (Umeyama 1991).

    pred, gt: (T, J, 3); returns (T, J, 3) aligned pred (NaN where pred is missing). Frames with
    fewer than 3 counted joints are returned unaligned.
    """
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    m = _mask(pred, mask)
    w = m[..., None].astype(float)
    n = np.maximum(m.sum(axis=1), 1)[:, None, None]
    p = np.nan_to_num(pred)
    mu_p, mu_g = (w * p).sum(1, keepdims=True) / n, (w * gt).sum(1, keepdims=True) / n
    p0, g0 = (p - mu_p) * w, (gt - mu_g) * w
    U, S, Vt = np.linalg.svd(np.einsum("tji,tjk->tik", g0, p0))
    # Reflection fix: flip the weakest axis so R is a proper rotation.
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    D = np.ones((len(pred), 3))
    D[:, 2] = d
    R = U @ (D[:, :, None] * Vt)
    var_p = (p0**2).sum(axis=(1, 2))
    s = np.where(var_p > 0, (S * D).sum(1) / np.where(var_p > 0, var_p, 1.0), 1.0)
    aligned = s[:, None, None] * np.einsum("tik,tjk->tji", R, p - mu_p) + mu_g
    ok = m.sum(axis=1) >= 3
    out = np.where(ok[:, None, None], aligned, pred)
    return np.where(np.isfinite(pred), out, np.nan)


def pa_mpjpe_mm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> JointErrors:
    """MPJPE after per-frame similarity Procrustes alignment (`similarity_align`)."""
    aligned = similarity_align(pred, gt, mask)
    return mpjpe_mm(aligned, gt, mask)


def missing_frames(pred: np.ndarray) -> np.ndarray:
    """(T,) bool: frames of pred (T, J, 3) with some joint not finite (no prediction)."""
    return ~np.all(np.isfinite(np.asarray(pred, float)), axis=(1, 2))


def lost_as_inf(errors_mm: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """errors_mm (T, J) with the joints of the `missing` (T,) frames set to +inf: lost for `pck`."""
    return np.where(np.asarray(missing, bool)[:, None], np.inf, errors_mm)


def pck(errors_mm: np.ndarray, threshold_mm: float = PCK_THRESHOLD_MM) -> float:
    """Fraction of counted joints with error <= threshold. errors_mm: any shape, NaN = not counted,
    +inf = counted and beyond every threshold (a lost joint)."""
    e = np.asarray(errors_mm, float)
    e = e[~np.isnan(e)]
    return float(np.mean(e <= threshold_mm)) if e.size else float("nan")


def pck_auc(errors_mm: np.ndarray, thresholds_mm: np.ndarray = PCK_AUC_THRESHOLDS_MM) -> float:
    """Area under the PCK curve over `thresholds_mm` (default 0..150 mm, 5 mm steps), normalised to [0, 1]."""
    return float(np.mean([pck(errors_mm, t) for t in thresholds_mm]))


def reprojection_error_px(pred_cam: np.ndarray, gt_2d: np.ndarray, K: np.ndarray,
                          mask: np.ndarray | None = None) -> np.ndarray:
    """(T, J) pixel distance between the projection of pred_cam (T, J, 3, camera frame) with K and
    gt_2d (T, J, 2); NaN where masked out, missing or behind the camera."""
    pred_cam = np.asarray(pred_cam, float)
    m = _mask(pred_cam, mask) & (np.nan_to_num(pred_cam[..., 2]) > 0)
    uvw = np.nan_to_num(pred_cam) @ np.asarray(K, float).T
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = uvw[..., :2] / uvw[..., 2:3]
    return np.where(m, np.linalg.norm(np.nan_to_num(uv - gt_2d), axis=-1), np.nan)


def limb_dz(joints_cam: np.ndarray, limbs: np.ndarray) -> np.ndarray:
    """(..., L) depth of child minus depth of parent, metres. limbs: (L, 2) joint indices (parent, child)."""
    j = np.asarray(joints_cam, float)
    limbs = np.asarray(limbs, int).reshape(-1, 2)
    return j[..., limbs[:, 1], 2] - j[..., limbs[:, 0], 2]


def scored_limbs(gt_cam: np.ndarray, limbs: np.ndarray, min_dz_frac: float = 0.05) -> np.ndarray:
    """(T, L) bool: the GT limb's |dz| exceeds `min_dz_frac` times its GT bone length."""
    gt_cam = np.asarray(gt_cam, float)
    limbs = np.asarray(limbs, int).reshape(-1, 2)
    bone = np.linalg.norm(gt_cam[:, limbs[:, 1]] - gt_cam[:, limbs[:, 0]], axis=-1)
    return np.abs(limb_dz(gt_cam, limbs)) > min_dz_frac * bone


def depth_sign_right(pred_cam: np.ndarray, gt_cam: np.ndarray, limbs: np.ndarray) -> np.ndarray:
    """(..., L) bool: the predicted limb has the GT's depth sign. pred_cam: (..., J, 3) where
    leading axes after the first (e.g. modes) broadcast against gt_cam (T, J, 3)."""
    s_pred = np.sign(limb_dz(pred_cam, limbs))
    s_gt = np.sign(limb_dz(gt_cam, limbs))
    while s_gt.ndim < s_pred.ndim:
        s_gt = s_gt[:, None]
    return s_pred == s_gt


def flip_episodes(flipped: np.ndarray, scored: np.ndarray, min_hold: int = 3) -> list[tuple[int, int | None]]:
    """Flip episodes of one limb: (start, frames_to_recover or None).

    flipped, scored: (T,) bool. An episode starts at a scored flipped frame and ends at the next
    scored frame with the right sign; unscored frames in between carry the state (the sign is
    meaningless there, neither right nor wrong). It counts only if it lasts >= `min_hold` frames
    (or runs to the end of the sequence after at least that many).
    """
    out: list[tuple[int, int | None]] = []
    start = None
    for t, (f, s) in enumerate(zip(np.asarray(flipped, bool), np.asarray(scored, bool))):
        if not s:
            continue
        if f and start is None:
            start = t
        elif not f and start is not None:
            if t - start >= min_hold:
                out.append((start, t - start))
            start = None
    if start is not None and len(flipped) - start >= min_hold:
        out.append((start, None))
    return out


def depth_flips(pred_cam: np.ndarray, gt_cam: np.ndarray, limbs: np.ndarray,
                min_dz_frac: float = 0.05, min_hold: int = 3) -> DepthFlips:
    """Depth-sign errors of pred_cam (T, J, 3) against gt_cam per limb (L, 2 joint indices)."""
    pred_cam = np.asarray(pred_cam, float)
    limbs = np.asarray(limbs, int).reshape(-1, 2)
    present = np.all(np.isfinite(pred_cam[:, limbs.ravel()]), axis=-1).reshape(len(pred_cam), -1, 2).all(-1)
    scored = scored_limbs(gt_cam, limbs, min_dz_frac) & present
    flipped = ~depth_sign_right(np.nan_to_num(pred_cam), gt_cam, limbs) & scored
    state = np.where(scored, flipped.astype(np.int8), np.int8(-1)).astype(np.int8)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = flipped.sum(0) / scored.sum(0)
    rate = np.where(scored.any(0), rate, np.nan)
    episodes = tuple(
        FlipEpisode(l, start, rec)
        for l in range(len(limbs))
        for start, rec in flip_episodes(flipped[:, l], scored[:, l], min_hold)
    )
    return DepthFlips(state, rate, episodes)


def recovered_fraction(episodes: tuple[FlipEpisode, ...], window: int) -> float:
    """Fraction of flip episodes that recovered within `window` frames (NaN if there are none)."""
    if not episodes:
        return float("nan")
    return float(np.mean([e.frames_to_recover is not None and e.frames_to_recover <= window for e in episodes]))


def hypothesis_coverage(modes_joints_cam: np.ndarray, modes_w: np.ndarray, gt_cam: np.ndarray,
                        limbs: np.ndarray, min_dz_frac: float = 0.05, w_min: float = 0.01) -> np.ndarray:
    """(T,) bool: some mode with weight > w_min has every scored limb's depth sign right.

    modes_joints_cam: (T, K, J, 3), modes_w: (T, K) NaN-padded past the live modes. A frame with no
    scored limb is covered by any live mode; a frame with no live mode is not covered.
    """
    mj = np.asarray(modes_joints_cam, float)
    live = _live_modes(mj, modes_w, w_min)
    scored = scored_limbs(gt_cam, limbs, min_dz_frac)  # (T, L)
    right = depth_sign_right(np.nan_to_num(mj), gt_cam, limbs)  # (T, K, L)
    mode_ok = np.all(right | ~scored[:, None, :], axis=-1) & live
    return mode_ok.any(axis=1)


def _live_modes(modes_joints_cam: np.ndarray, modes_w: np.ndarray, w_min: float) -> np.ndarray:
    """(T, K) bool: the mode exists (finite weight above w_min, finite joints)."""
    mj, w = np.asarray(modes_joints_cam, float), np.asarray(modes_w, float)
    return np.isfinite(w) & (np.nan_to_num(w, nan=-np.inf) > w_min) & np.all(np.isfinite(mj), axis=(2, 3))


def limb_coverage(modes_joints_cam: np.ndarray, modes_w: np.ndarray, gt_cam: np.ndarray, limbs: np.ndarray,
                  min_dz_frac: float = 0.05, w_min: float = 0.01) -> float:
    """Fraction of scored (frame, limb) pairs where some live mode (weight > w_min) has that limb's
    depth sign right: unlike hypothesis_coverage, the right signs may come from different modes.
    NaN when no pair is scored. Shapes as hypothesis_coverage."""
    live = _live_modes(modes_joints_cam, modes_w, w_min)
    scored = scored_limbs(gt_cam, limbs, min_dz_frac)  # (T, L)
    right = depth_sign_right(np.nan_to_num(np.asarray(modes_joints_cam, float)), gt_cam, limbs)  # (T, K, L)
    some = np.any(right & live[:, :, None], axis=1)
    return float(some[scored].mean()) if scored.any() else float("nan")


def best_mode_mpjpe_mm(modes_joints_cam: np.ndarray, modes_w: np.ndarray, gt_cam: np.ndarray, root: int,
                       w_min: float = 0.01) -> float:
    """Oracle over modes: per frame the root-aligned MPJPE (mm) of the live mode closest to the truth,
    averaged over the frames that have a live mode (NaN if none has). What the mixture holds, not
    what it chose."""
    mj = np.asarray(modes_joints_cam, float)
    gt = np.asarray(gt_cam, float)
    live = _live_modes(mj, modes_w, w_min)
    aligned = (mj - mj[:, :, root:root + 1]) - (gt - gt[:, root:root + 1])[:, None]
    # A mode with a non-finite joint is not live; zeroed (not nan_to_num's 1.8e308, whose square
    # overflows) so that its error is finite and then masked.
    err = np.linalg.norm(np.where(np.isfinite(aligned), aligned, 0.0), axis=-1).mean(axis=-1) * 1e3  # (T, K)
    best = np.where(live, err, np.inf).min(axis=1)
    ok = np.isfinite(best)
    return float(best[ok].mean()) if ok.any() else float("nan")


def survival(frame_error_mm: np.ndarray, threshold_mm: float = PCK_THRESHOLD_MM) -> Survival:
    """Frames tracked: per-frame error (T,) mm strictly below `threshold_mm`; NaN (nothing
    predicted) counts as lost."""
    e = np.asarray(frame_error_mm, float)
    tracked = np.isfinite(e) & (np.nan_to_num(e, nan=np.inf) < threshold_mm)
    lost = np.flatnonzero(~tracked)
    return Survival(tracked, float(tracked.mean()) if tracked.size else float("nan"),
                    int(lost[0]) if lost.size else None)
