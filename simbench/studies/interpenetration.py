"""Self-interpenetration of a track's modes, measured with MuJoCo contacts, and its cache.

The paper's non-self-intersection constraint (section 3.3) keeps the tracked modes physically
feasible; without it they may converge to poses where the body passes through itself. This
measures that on the ground-truth subject's body model (gt.npz's proportions, meta.json's body
model) posed at each live mode, and caches the measurement beside the suite's results, tagged with
the job it measured, so that it is redone only when the job is rerun.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simbench.atomic import write_json
from simbench.generation.posecheck import INTERPENETRATION_TOL_M
from tracker.errors import InputError
from tracker.sequence_input import read_meta

SCHEMA_VERSION = 1  # of the cache file (simbench.layout.penetration_path)


@dataclass(frozen=True)
class Penetration:
    """Self-interpenetration of a track's modes on the GT subject's MuJoCo body model.

    any_mode_m: (T,) deepest overlap (metres, >= 0) over the frame's live modes (NaN: no live mode);
    best_mode_m: (T,) that of the best mode (the one behind joints_cam); tol_m: the overlap that
    counts as interpenetrating (posecheck's tolerance for generated poses).
    """

    any_mode_m: np.ndarray
    best_mode_m: np.ndarray
    tol_m: float

    @property
    def any_mode_frac(self) -> float:
        """Fraction of frames where some live mode interpenetrates deeper than tol_m."""
        return float(np.mean(np.nan_to_num(self.any_mode_m) > self.tol_m))

    @property
    def best_mode_frac(self) -> float:
        return float(np.mean(np.nan_to_num(self.best_mode_m) > self.tol_m))

    @property
    def max_mm(self) -> float:
        return float(np.nanmax(self.any_mode_m) * 1000.0) if np.isfinite(self.any_mode_m).any() else 0.0


def _best_mode(modes_joints_cam: np.ndarray, joints_cam: np.ndarray) -> np.ndarray:
    """(T,) index of the mode whose joints are joints_cam (the best mode), -1 where none is finite."""
    d = np.linalg.norm(np.nan_to_num(modes_joints_cam - joints_cam[:, None], nan=np.inf), axis=-1).max(-1)
    return np.where(np.isfinite(d).any(1), np.argmin(d, axis=1), -1)


def track_penetration(track_path: str | Path, seq_dir: str | Path, *, w_min: float = 0.01,
                      tol_m: float = INTERPENETRATION_TOL_M) -> Penetration:
    """Pose the GT subject's body model (gt.npz's proportions, meta.json's body model) at every live
    mode (weight > w_min) of track.npz's modes_x and take MuJoCo's deepest self-contact."""
    import mujoco

    from simbench.generation.bodies import load_model
    from simbench.evaluation.evaluation import load_track
    from simbench.generation.posecheck import max_self_penetration
    from simbench.sequence import load_ground_truth
    from tracker.skeleton import skeleton

    seq_dir = Path(seq_dir)
    tr = load_track(track_path, seq_dir)
    gt = load_ground_truth(seq_dir)
    body = read_meta(seq_dir)["body_model"]
    model = load_model(skeleton(body), gt.proportions())
    x, w = tr["modes_x"].astype(float), tr["modes_w"].astype(float)
    if x.shape[2] != model.nq:
        raise InputError(track_path, "modes_x", f"{model.nq} parameters per mode ({body} qpos order), got {x.shape[2]}")
    data = mujoco.MjData(model)
    live = np.isfinite(w) & (np.nan_to_num(w, nan=-np.inf) > w_min) & np.isfinite(x).all(-1)
    best = _best_mode(tr["modes_joints_cam"].astype(float), tr["joints_cam"].astype(float))
    T, K = w.shape
    depth = np.full((T, K), np.nan)
    for t, k in zip(*np.nonzero(live | (np.arange(K)[None] == best[:, None]))):
        if np.isfinite(x[t, k]).all():
            depth[t, k] = max_self_penetration(model, data, x[t, k])[0]
    any_mode = np.where(live.any(1), np.max(np.where(live, depth, -np.inf), axis=1), np.nan)
    best_mode = np.array([depth[t, b] if b >= 0 else np.nan for t, b in enumerate(best)])
    return Penetration(any_mode, best_mode, float(tol_m))


def write_penetration(path: Path, pen: Penetration, job_finished_at: str | None) -> None:
    """Cache a measurement beside the suite, tagged with the job it measured (its finished_at)."""
    write_json(path, {"schema_version": SCHEMA_VERSION, "job_finished_at": job_finished_at, "tol_m": pen.tol_m,
                      "any_mode_m": [None if not np.isfinite(v) else round(float(v), 5) for v in pen.any_mode_m],
                      "best_mode_m": [None if not np.isfinite(v) else round(float(v), 5) for v in pen.best_mode_m]})


def read_penetration(path: Path, job_finished_at: str | None) -> Penetration | None:
    """The cached measurement if it exists and measured this very job, else None."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        if doc.get("job_finished_at") != job_finished_at:
            return None
        arr = lambda k: np.array([np.nan if v is None else v for v in doc[k]], float)
        return Penetration(arr("any_mode_m"), arr("best_mode_m"), float(doc["tol_m"]))
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None
