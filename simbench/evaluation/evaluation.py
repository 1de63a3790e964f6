"""Score one tracker output against its sequence's ground truth: track.npz + folder -> metrics.json.

The evaluator reads predictions from disk only (it never imports the tracker). Before scoring it
checks that track.npz belongs to the sequence: same frame count and joints as meta.json, the array
shapes and float dtypes of the track.npz contract, a complete (not truncated) archive; and that
gt.npz holds finite numbers. Any mismatch is an InputError naming the file and field; nothing is
written then.

A frame whose best-mode joints (joints_cam) are not all finite is a frame with no prediction; how
it is scored is the missing-prediction rule of simbench.evaluation.metrics, and their count is the metric
`missing_frames`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from simbench.evaluation import metrics as M
from simbench.atomic import write_json
from simbench.sequence import GroundTruth, check_schema_version, load_ground_truth, read_npz
from tracker.errors import InputError
from tracker.sequence_input import GT_FILE, META_FILE

SCHEMA_VERSION = 1
TRACK_SCHEMA_VERSION = 1
METRICS_FILE = "metrics.json"

# Scalar metrics of metrics.json ("metrics"), name -> what it is. Gates and reports use these names.
METRICS: Mapping[str, str] = {
    "mpjpe_mm": "mean per-joint position error, camera frame, no alignment (mm)",
    "mpjpe_root_mm": "MPJPE after aligning the root joint (pelvis; arm8: spine) (mm)",
    "pa_mpjpe_mm": "MPJPE after per-frame similarity Procrustes alignment (mm)",
    "pck3d_150": "fraction of root-aligned joints within 150 mm",
    "pck3d_auc": "area under the root-aligned PCK curve over 0-150 mm, in [0, 1]",
    "reproj_px": "2D reprojection error of the visible joints (pixels)",
    "flip_rate": "fraction of scored (frame, limb) pairs whose depth sign is wrong",
    "flip_episodes": "number of depth flips held for at least min_hold frames",
    "flip_recovered_frac": "fraction of flip episodes recovered within recover_window frames",
    "flip_recover_frames_median": "median frames from a flip's onset to its recovery (None: none recovered)",
    "hypothesis_coverage": "fraction of frames where some mode has every limb's depth sign right",
    "limb_coverage": "fraction of scored (frame, limb) pairs where some mode has that limb's depth sign right",
    "best_mode_mpjpe_root_mm": "root-aligned MPJPE of the mode closest to the truth per frame (oracle over modes, mm)",
    "tracked_frac": "fraction of frames whose root-aligned error is below lost_threshold_mm",
    "first_lost_frame": "first frame not tracked (None: never lost)",
    "frame_time_median_s": "median tracker time per frame (s)",
    "cost_evals_mean": "mean cost-function evaluations per frame",
    "modes_mean": "mean number of live modes per frame",
    "missing_frames": "frames with no prediction (joints_cam not all finite): counted as lost, "
                      "left out of the error means (simbench.evaluation.metrics)",
}
# track.npz arrays that must hold floats (NaN marks what is missing or padded); cost_evals may be integer.
_FLOAT_ARRAYS = ("joints_cam", "modes_x", "modes_cov", "modes_w", "modes_joints_cam", "cost", "frame_time_s")


@dataclass(frozen=True)
class EvalConfig:
    """Scoring parameters (a suite's [eval] table). Depths: fraction of bone length; windows: frames."""

    min_dz_frac: float = 0.05
    min_hold: int = 3
    recover_window: int = 10
    w_min: float = 0.01
    lost_threshold_mm: float = M.PCK_THRESHOLD_MM


@dataclass(frozen=True)
class EvalResult:
    """Metrics of one track on one sequence.

    metrics: the scalars of METRICS (None where undefined, e.g. no flip episode to recover from);
    errors: JointErrors by name ('mpjpe_mm', 'mpjpe_root_mm', 'pa_mpjpe_mm'), mm; reproj_px: (T, J)
    pixels, NaN where not visible; flips: best-mode depth flips per limb; covered: (T,) bool
    hypothesis coverage; survival: per-frame tracked flags.
    """

    scene: str
    seed: int
    variant: str
    body_model: str
    joint_names: tuple[str, ...]
    limbs: tuple[tuple[str, str], ...]
    config: EvalConfig
    metrics: Mapping[str, float | int | None]
    errors: Mapping[str, M.JointErrors]
    reproj_px: np.ndarray
    flips: M.DepthFlips
    covered: np.ndarray
    survival: M.Survival

    def to_json(self) -> dict:
        """The metrics.json document (per-frame series rounded to 0.01 mm / px; NaN -> null)."""
        per_frame = {k: _series(e.per_frame) for k, e in self.errors.items()}
        per_frame["reproj_px"] = _series(_nanmean_rows(self.reproj_px))
        per_frame["hypothesis_covered"] = self.covered.astype(bool).tolist()
        per_frame["tracked"] = self.survival.tracked.astype(bool).tolist()
        limb_keys = [f"{p}-{c}" for p, c in self.limbs]
        return {
            "schema_version": SCHEMA_VERSION,
            "scene": self.scene,
            "seed": self.seed,
            "variant": self.variant,
            "body_model": self.body_model,
            "num_frames": int(len(self.covered)),
            "joint_names": list(self.joint_names),
            "limbs": [list(l) for l in self.limbs],
            "config": asdict(self.config),
            "metrics": dict(self.metrics),
            "per_joint": {k: dict(zip(self.joint_names, _series(e.per_joint))) for k, e in self.errors.items()},
            "per_limb_flip_rate": dict(zip(limb_keys, _series(self.flips.flip_rate, 4))),
            "flip_episodes": [
                {"limb": limb_keys[e.limb], "start": e.start, "frames_to_recover": e.frames_to_recover}
                for e in self.flips.episodes
            ],
            "flip_state": {k: self.flips.state[:, i].tolist() for i, k in enumerate(limb_keys)},
            "per_frame": per_frame,
        }


def _nanmean_rows(a: np.ndarray) -> np.ndarray:
    counted = np.isfinite(a).sum(axis=1)
    return np.where(counted > 0, np.nansum(a, axis=1) / np.maximum(counted, 1), np.nan)


def _scalar(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _series(a: np.ndarray, digits: int = 2) -> list:
    return [None if not np.isfinite(v) else round(float(v), digits) for v in np.asarray(a, float)]


@dataclass(frozen=True)
class _Meta:
    scene: str
    seed: int
    num_frames: int
    K: np.ndarray
    body_model: str
    joint_names: tuple[str, ...]
    limbs: np.ndarray  # (L, 2) joint indices
    limb_names: tuple[tuple[str, str], ...]


def _read_meta(seq_dir: Path) -> _Meta:
    path = seq_dir / META_FILE
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "file", "must exist (a sequence folder made by `simbench generate`)") from None
    except IsADirectoryError:
        raise InputError(path, "file", "a JSON file, got a folder") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, "file", f"valid JSON ({' '.join(str(exc).split())})") from None
    if not isinstance(meta, dict):
        raise InputError(path, "top level", "a JSON object")
    for key in ("scene", "seed", "num_frames", "K", "body_model", "joint_names", "limbs"):
        if key not in meta:
            raise InputError(path, key, "required key is missing")
    if isinstance(meta["seed"], bool) or not isinstance(meta["seed"], int):
        raise InputError(path, "seed", f"an integer, got {meta['seed']!r}")
    if not (isinstance(meta["joint_names"], list) and all(isinstance(n, str) for n in meta["joint_names"])):
        raise InputError(path, "joint_names", "a list of joint names (strings)")
    names = tuple(meta["joint_names"])
    pairs = meta["limbs"]
    if not (isinstance(pairs, list) and all(isinstance(l, list) and len(l) == 2 and all(n in names for n in l)
                                            for l in pairs)):
        raise InputError(path, "limbs", "pairs [parent, child] of names in joint_names")
    limbs = np.array([[names.index(p), names.index(c)] for p, c in pairs], int).reshape(-1, 2)
    try:
        K = np.asarray(meta["K"], float)
    except (TypeError, ValueError):
        raise InputError(path, "K", "a 3x3 matrix of numbers") from None
    if K.shape != (3, 3):
        raise InputError(path, "K", f"a 3x3 matrix, got shape {K.shape}")
    if not np.isfinite(K).all():
        raise InputError(path, "K", "finite numbers (no NaN or inf)")
    n = meta["num_frames"]
    if isinstance(n, bool) or not (isinstance(n, int) and n > 0):
        raise InputError(path, "num_frames", "a positive integer")
    return _Meta(str(meta["scene"]), meta["seed"], n, K, str(meta["body_model"]), names, limbs,
                 tuple((p, c) for p, c in pairs))


def _check_shape(path: Path, arrays: dict, key: str, shape: tuple) -> np.ndarray:
    if key not in arrays:
        raise InputError(path, key, "required array is missing")
    a = arrays[key]
    want = tuple("*" if s is None else s for s in shape)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise InputError(path, key, f"shape {want}, got {a.shape}")
    return a


def _ground_truth(seq_dir: Path, meta: _Meta) -> GroundTruth:
    """gt.npz, checked against meta.json's frames and joints."""
    gt = load_ground_truth(seq_dir)
    path = seq_dir / GT_FILE
    if gt.joint_names != meta.joint_names:
        raise InputError(path, "joint_names", f"the joints of meta.json ({meta.body_model}) in their order")
    if len(gt.joints_cam) != meta.num_frames:
        raise InputError(path, "joints_cam", f"{meta.num_frames} frames as in meta.json, got {len(gt.joints_cam)}")
    return gt


def load_track(track_path: str | Path, seq_dir: str | Path) -> dict[str, np.ndarray]:
    """track.npz checked against the sequence's meta.json: frames, joints and the contract's shapes."""
    track_path, seq_dir = Path(track_path), Path(seq_dir)
    return _validate_track(track_path, read_npz(track_path, "written by `simbench track`"), _read_meta(seq_dir))


def _validate_track(path: Path, tr: dict, meta: _Meta) -> dict[str, np.ndarray]:
    check_schema_version(path, tr, TRACK_SCHEMA_VERSION)
    T, J = meta.num_frames, len(meta.joint_names)
    if "joint_names" in tr and tuple(str(n) for n in tr["joint_names"]) != meta.joint_names:
        raise InputError(path, "joint_names", f"the {J} joints of meta.json ({meta.body_model}) in their order")
    for key in _FLOAT_ARRAYS:
        if key in tr and tr[key].dtype.kind != "f":
            raise InputError(path, key, f"a float array (metres / weights / seconds; NaN where missing), "
                                        f"got dtype {tr[key].dtype}")
    if "cost_evals" in tr and tr["cost_evals"].dtype.kind not in "iuf":
        raise InputError(path, "cost_evals", f"an integer or float array, got dtype {tr['cost_evals'].dtype}")
    jc = _check_shape(path, tr, "joints_cam", (None, None, 3))
    if jc.shape[1] != J:
        raise InputError(path, "joints_cam", f"{J} joints as in meta.json ({meta.body_model}), got {jc.shape[1]}")
    if jc.shape[0] != T:
        raise InputError(path, "joints_cam", f"{T} frames as in meta.json, got {jc.shape[0]}")
    w = _check_shape(path, tr, "modes_w", (T, None))
    K = w.shape[1]
    x = _check_shape(path, tr, "modes_x", (T, K, None))
    D = x.shape[2]
    _check_shape(path, tr, "modes_cov", (T, K, D, D))
    _check_shape(path, tr, "modes_joints_cam", (T, K, J, 3))
    _check_shape(path, tr, "cost", (T, K))
    _check_shape(path, tr, "frame_time_s", (T,))
    _check_shape(path, tr, "cost_evals", (T,))
    for key in ("variant", "config"):
        if key not in tr or tr[key].shape != () or tr[key].dtype.kind != "U":
            raise InputError(path, key, "a string")
    try:
        json.loads(str(tr["config"]))
    except json.JSONDecodeError:
        raise InputError(path, "config", "the resolved variant config as a JSON string") from None
    return tr


def evaluate(seq_dir: str | Path, track_path: str | Path, config: EvalConfig = EvalConfig()) -> EvalResult:
    """Score track.npz against the ground truth of the sequence folder `seq_dir`."""
    seq_dir, track_path = Path(seq_dir), Path(track_path)
    meta = _read_meta(seq_dir)
    tr = _validate_track(track_path, read_npz(track_path, "written by `simbench track`"), meta)
    gt = _ground_truth(seq_dir, meta)
    pred, gcam = tr["joints_cam"].astype(float), gt.joints_cam
    missing = M.missing_frames(pred)
    pred[missing] = np.nan  # a frame with any non-finite joint has no prediction at all
    root = M.root_joint_index(meta.joint_names)

    errors = {
        "mpjpe_mm": M.mpjpe_mm(pred, gcam),
        "mpjpe_root_mm": M.mpjpe_root_mm(pred, gcam, root),
        "pa_mpjpe_mm": M.pa_mpjpe_mm(pred, gcam),
    }
    reproj = M.reprojection_error_px(pred, gt.joints_2d, meta.K, gt.visible)
    flips = M.depth_flips(pred, gcam, meta.limbs, config.min_dz_frac, config.min_hold)
    covered = M.hypothesis_coverage(tr["modes_joints_cam"], tr["modes_w"], gcam, meta.limbs,
                                    config.min_dz_frac, config.w_min)
    surv = M.survival(errors["mpjpe_root_mm"].per_frame, config.lost_threshold_mm)
    root_err = M.lost_as_inf(errors["mpjpe_root_mm"].per_joint_frame, missing)
    scored = flips.state >= 0
    recover = [e.frames_to_recover for e in flips.episodes if e.frames_to_recover is not None]
    live = np.isfinite(tr["modes_w"]).sum(axis=1)
    values = {
        **{k: _scalar(e.mean) for k, e in errors.items()},
        "pck3d_150": _scalar(M.pck(root_err)),
        "pck3d_auc": _scalar(M.pck_auc(root_err)),
        "reproj_px": _scalar(np.nanmean(reproj) if np.isfinite(reproj).any() else np.nan),
        "flip_rate": _scalar((flips.state == 1).sum() / scored.sum() if scored.any() else np.nan),
        "flip_episodes": len(flips.episodes),
        "flip_recovered_frac": _scalar(M.recovered_fraction(flips.episodes, config.recover_window)),
        "flip_recover_frames_median": float(np.median(recover)) if recover else None,
        "hypothesis_coverage": _scalar(covered.mean()),
        "limb_coverage": _scalar(M.limb_coverage(tr["modes_joints_cam"], tr["modes_w"], gcam, meta.limbs,
                                                 config.min_dz_frac, config.w_min)),
        "best_mode_mpjpe_root_mm": _scalar(M.best_mode_mpjpe_mm(tr["modes_joints_cam"], tr["modes_w"], gcam, root,
                                                                config.w_min)),
        "tracked_frac": _scalar(surv.fraction),
        "first_lost_frame": surv.first_lost,
        "frame_time_median_s": _scalar(np.nanmedian(tr["frame_time_s"])),
        "cost_evals_mean": _scalar(np.nanmean(tr["cost_evals"])),
        "modes_mean": _scalar(live.mean()),
        "missing_frames": int(missing.sum()),
    }
    metrics = {k: values[k] for k in METRICS}
    return EvalResult(meta.scene, meta.seed, str(tr["variant"]), meta.body_model, meta.joint_names,
                      meta.limb_names, config, metrics, errors, reproj, flips, covered, surv)


def write_metrics(result: EvalResult, path: str | Path) -> Path:
    """Write metrics.json atomically; returns its path."""
    write_json(path, result.to_json())
    return Path(path)


def read_metrics(path: str | Path) -> dict:
    """A metrics.json written by write_metrics; InputError if it is missing or not that document."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        doc["metrics"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError):
        raise InputError(path, "metrics", "a metrics.json written by `simbench eval`") from None
    return doc
