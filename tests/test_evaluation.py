"""evaluate(): metrics on hand-made sequence folders and track files, and refusal of bad tracks.

The helpers here (`make_sequence`, `make_track`) write tiny synthetic folders with the contract's
files; the runner, report and gate tests reuse them.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from simbench.atomic import write_json, write_npz
from simbench.evaluation.evaluation import METRICS, EvalConfig, evaluate, load_track, write_metrics
from tracker.errors import InputError
from simbench.sequence import GroundTruth, meta_json, write_ground_truth
from tracker.skeleton import SEGMENT_GROUPS, SKELETONS, Proportions

K = np.array([[400.0, 0.0, 159.5], [0.0, 400.0, 119.5], [0.0, 0.0, 1.0]])


def gt_motion(T: int, rng: np.random.Generator) -> np.ndarray:
    """(T, J, 3) arm8 joints in the camera frame: a chain swinging in and out of depth."""
    spec = SKELETONS["arm8"]
    J = len(spec.joint_names)
    base = np.array([0.0, 0.0, 3.0]) + rng.normal(scale=0.01, size=3)
    joints = np.zeros((T, J, 3))
    phase = np.linspace(0, 2 * np.pi, T)[:, None]
    for j in range(J):
        joints[:, j] = base + np.array([0.12 * j, 0.05 * j, 0.0]) + np.hstack(
            [0.02 * np.sin(phase), 0.02 * np.cos(phase), 0.15 * j * np.sin(phase + 0.5)])
    return joints


def make_sequence(root: Path, T: int = 12, seed: int = 0, scene: str = "toy-arm") -> Path:
    """A sequence folder with meta.json and gt.npz for arm8 (no frames: the evaluator needs none)."""
    spec = SKELETONS["arm8"]
    rng = np.random.default_rng(seed)
    joints = gt_motion(T, rng)
    uvw = joints @ K.T
    write_json(root / "meta.json", meta_json(
        scene=scene, seed=seed, fps=30.0, num_frames=T, image_size=(320, 240), K=K, T_cam_world=np.eye(4),
        body_model="arm8", joint_names=spec.joint_names, dof_names=spec.dof_names, limbs=spec.limbs,
        renderer={"backend": "none"}, version="test"))
    visible = np.ones((T, len(spec.joint_names)), bool)
    visible[0, -1] = False
    bodies = tuple(b.name for b in spec.bodies)
    props = Proportions()
    write_ground_truth(root, GroundTruth(
        qpos=np.zeros((T, spec.ndof)), joints_world=joints, joints_cam=joints,
        joints_2d=uvw[..., :2] / uvw[..., 2:], visible=visible, stature=props.stature,
        length_scales=np.ones(len(SEGMENT_GROUPS)), flesh_scales=np.ones((len(bodies), 3)),
        dof_names=spec.dof_names, joint_names=spec.joint_names, body_names=bodies, group_names=SEGMENT_GROUPS))
    return root


def make_track(path: Path, pred: np.ndarray, modes: np.ndarray | None = None,
               weights: np.ndarray | None = None, variant: str = "toy") -> Path:
    """A track.npz with `pred` (T, J, 3) as the best mode and `modes` (T, K, J, 3) behind it."""
    T = len(pred)
    modes = pred[:, None] if modes is None else modes
    Kn, D = modes.shape[1], 8
    weights = np.full((T, Kn), 1.0 / Kn) if weights is None else weights
    write_npz(path, schema_version=np.int64(1), joints_cam=pred, modes_x=np.zeros((T, Kn, D)),
              modes_cov=np.tile(np.eye(D), (T, Kn, 1, 1)), modes_w=weights, modes_joints_cam=modes,
              cost=np.zeros((T, Kn)), frame_time_s=np.full(T, 0.5), cost_evals=np.full(T, 100.0),
              variant=np.str_(variant), config=np.str_(json.dumps({"name": variant})))
    return path


def reflect_limb(joints: np.ndarray, parent: int, frames: slice) -> np.ndarray:
    """Mirror every joint from `parent` on in depth about the parent (a forwards/backwards flip)."""
    out = joints.copy()
    z0 = out[frames, parent : parent + 1, 2]
    out[frames, parent + 1 :, 2] = 2 * z0 - out[frames, parent + 1 :, 2]
    return out


def test_perfect_track_scores_zero(tmp_path):
    seq = make_sequence(tmp_path / "seq")
    gt = np.load(seq / "gt.npz")["joints_cam"]
    r = evaluate(seq, make_track(tmp_path / "track.npz", gt))
    m = r.metrics
    assert set(m) == set(METRICS)
    assert m["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert m["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert m["reproj_px"] == pytest.approx(0.0, abs=1e-9)
    assert m["pck3d_150"] == 1.0 and m["tracked_frac"] == 1.0 and m["first_lost_frame"] is None
    assert m["flip_rate"] == 0.0 and m["flip_episodes"] == 0 and m["flip_recovered_frac"] is None
    assert m["hypothesis_coverage"] == 1.0
    assert m["frame_time_median_s"] == 0.5 and m["cost_evals_mean"] == 100.0 and m["modes_mean"] == 1.0


def test_flipped_limb_is_an_episode_and_second_mode_covers_it(tmp_path):
    seq = make_sequence(tmp_path / "seq", T=12)
    gt = np.load(seq / "gt.npz")["joints_cam"]
    # r_elbow (index 3) and everything distal mirrored in depth for frames 2..7.
    pred = reflect_limb(gt, 3, slice(2, 8))
    modes = np.stack([pred, gt], axis=1)
    r = evaluate(seq, make_track(tmp_path / "track.npz", pred, modes, np.tile([0.7, 0.3], (12, 1))),
                 EvalConfig(recover_window=6))
    elbow_wrist = list(r.limbs).index(("r_elbow", "r_wrist"))
    eps = [e for e in r.flips.episodes if e.limb == elbow_wrist]
    scored = r.flips.state[:, elbow_wrist] >= 0
    assert scored[2:8].all() and scored[8]
    assert [(e.start, e.frames_to_recover) for e in eps] == [(2, 6)]
    assert r.metrics["flip_recovered_frac"] == 1.0
    assert r.metrics["hypothesis_coverage"] == 1.0      # the weaker mode was right all along
    assert r.metrics["mpjpe_mm"] > 0 and r.metrics["pa_mpjpe_mm"] < r.metrics["mpjpe_mm"]
    # Without the right mode, the flipped frames are not covered.
    r1 = evaluate(seq, make_track(tmp_path / "t1.npz", pred))
    assert r1.metrics["hypothesis_coverage"] == pytest.approx(
        1 - np.mean((r1.flips.state == 1).any(axis=1)))
    assert r1.metrics["hypothesis_coverage"] < 1.0


def test_metrics_json_roundtrip(tmp_path):
    seq = make_sequence(tmp_path / "seq")
    gt = np.load(seq / "gt.npz")["joints_cam"]
    pred = gt + 0.2
    pred[5] = np.nan                                  # a frame with no prediction counts as lost
    r = evaluate(seq, make_track(tmp_path / "track.npz", pred))
    doc = json.loads(write_metrics(r, tmp_path / "metrics.json").read_text())
    assert doc["metrics"]["first_lost_frame"] == 5
    assert doc["metrics"]["tracked_frac"] == pytest.approx(11 / 12)
    assert doc["per_frame"]["mpjpe_mm"][5] is None
    assert doc["per_frame"]["mpjpe_mm"][0] == pytest.approx(np.sqrt(3) * 200, abs=0.01)
    assert set(doc["flip_state"]) == {"r_shoulder-r_elbow", "r_elbow-r_wrist", "r_wrist-r_hand_tip"}
    assert len(doc["per_frame"]["tracked"]) == 12


@pytest.mark.parametrize("case", ["joints", "frames", "truncated", "missing_key", "names", "absent"])
def test_bad_tracks_are_one_input_error(tmp_path, case):
    seq = make_sequence(tmp_path / "seq", T=10)
    gt = np.load(seq / "gt.npz")["joints_cam"]
    path = tmp_path / "track.npz"
    if case == "joints":
        make_track(path, gt[:, :-1])
    elif case == "frames":
        make_track(path, gt[:-2])
    elif case == "truncated":
        make_track(path, gt)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif case == "missing_key":
        make_track(path, gt)
        arrays = dict(np.load(path))
        del arrays["modes_w"]
        write_npz(path, **arrays)
    elif case == "names":
        make_track(path, gt)
        arrays = dict(np.load(path))
        arrays["joint_names"] = np.array(list(reversed(SKELETONS["arm8"].joint_names)))
        write_npz(path, **arrays)
    out = tmp_path / "metrics.json"
    with pytest.raises(InputError) as err:
        write_metrics(evaluate(seq, path), out)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    expected_field = {"joints": "joints_cam", "frames": "joints_cam", "truncated": "file",
                      "missing_key": "modes_w", "names": "joint_names", "absent": "file"}[case]
    assert err.value.field == expected_field
    assert not out.exists()


def test_load_track_accepts_a_valid_track(tmp_path):
    seq = make_sequence(tmp_path / "seq")
    gt = np.load(seq / "gt.npz")["joints_cam"]
    tr = load_track(make_track(tmp_path / "track.npz", gt), seq)
    assert tr["joints_cam"].shape == gt.shape


def test_flip_trial_limb_recovery():
    from simbench.studies.flip_injection import FlipOutcome, FlipStart, limb_recovery
    limb, inj = ("r_elbow", "r_wrist"), FlipStart.INJECTED
    r = limb_recovery(np.array([-1, 1, 1, -1, 0, 1, 0]), limb, inj)
    assert (r.outcome, r.first_scored, r.frames_to_recover) == (FlipOutcome.RECOVERED, 1, 4)
    assert limb_recovery(np.array([0, 1]), limb, inj).frames_to_recover == 0
    assert limb_recovery(np.array([1, 1, 1]), limb, FlipStart.ALREADY_FLIPPED).outcome is FlipOutcome.NOT_RECOVERED
    assert limb_recovery(np.array([-1, -1]), limb, inj).outcome is FlipOutcome.NOT_SCORED
    for start in (FlipStart.IMPOSSIBLE, FlipStart.IN_IMAGE_PLANE):
        assert limb_recovery(np.array([1, 0]), limb, start).outcome is FlipOutcome.NO_TRIAL


def test_flip_recovery_must_hold_and_beat_the_frozen_start():
    from simbench.studies.flip_injection import FlipOutcome, FlipStart, limb_recovery
    limb, inj = ("r_elbow", "r_wrist"), FlipStart.INJECTED
    state = np.array([1, 0, 1, 0, -1, 0, 0, 1])
    # One right frame is not a recovery with min_hold 3; frames 3, (4 unscored), 5, 6 hold it.
    r = limb_recovery(state, limb, inj, min_hold=3)
    assert (r.outcome, r.frames_to_recover) == (FlipOutcome.RECOVERED, 3)
    assert limb_recovery(np.array([1, 0, 0, 1, 0, 0]), limb, inj, min_hold=3).outcome is FlipOutcome.NOT_RECOVERED
    # The flipped start held still comes back at frame 3 too: the motion turned the sign, not the tracker.
    frozen = np.array([1, 1, 1, 0, -1, 0, 0, 0])
    m = limb_recovery(state, limb, inj, min_hold=3, frozen_state=frozen)
    assert (m.outcome, m.frames_to_recover, m.frozen_frames_to_recover) == (FlipOutcome.MOTION, 3, 3)
    later = np.array([1, 1, 1, 1, -1, 1, 0, 0])   # held still it is right only from frame 6 (and not 3 frames)
    assert limb_recovery(state, limb, inj, min_hold=3, frozen_state=later).outcome is FlipOutcome.RECOVERED
    assert limb_recovery(state, limb, inj, min_hold=2, frozen_state=later).frozen_frames_to_recover == 6


def test_frames_without_prediction_are_counted_lost_and_reported(tmp_path):
    seq = make_sequence(tmp_path / "seq", T=12)
    gt = np.load(seq / "gt.npz")["joints_cam"]
    pred = gt.copy()
    pred[3] = np.nan          # no prediction at all
    pred[7, 2] = np.inf       # one joint missing: the frame has no (complete) prediction
    pred[9, 0, 1] = np.nan
    r = evaluate(seq, make_track(tmp_path / "track.npz", pred))
    m = r.metrics
    assert m["missing_frames"] == 3
    assert m["tracked_frac"] == pytest.approx(9 / 12) and m["first_lost_frame"] == 3
    assert m["pck3d_150"] == pytest.approx(9 / 12)        # lost joints are outside every threshold
    assert 9 / 12 - 1 / 31 <= m["pck3d_auc"] <= 9 / 12    # (exact frames pass every threshold but 0 mm)
    assert m["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)  # the mean is over the predicted frames
    doc = r.to_json()
    assert [doc["per_frame"]["mpjpe_mm"][t] for t in (3, 7, 9)] == [None] * 3
    assert not any(doc["per_frame"]["tracked"][t] for t in (3, 7, 9))
    # A complete track reports none missing.
    assert evaluate(seq, make_track(tmp_path / "full.npz", gt)).metrics["missing_frames"] == 0


def _rewrite(path: Path, **changes) -> None:
    arrays = dict(np.load(path))
    arrays.update(changes)
    write_npz(path, **arrays)


@pytest.mark.parametrize("case, field", [
    ("int_joints", "joints_cam"), ("str_joints", "joints_cam"), ("int_modes", "modes_joints_cam"),
    ("str_weights", "modes_w"), ("joints_2d_shape", "joints_cam"), ("npy", "file"),
])
def test_non_float_or_misshaped_tracks_exit_2_naming_the_field(tmp_path, capsys, case, field):
    import simbench.cli as cli
    seq = make_sequence(tmp_path / "seq", T=6)
    gt = np.load(seq / "gt.npz")["joints_cam"]
    path = make_track(tmp_path / "track.npz", gt)
    if case == "int_joints":
        _rewrite(path, joints_cam=np.rint(gt * 1000).astype(np.int64))
    elif case == "str_joints":
        _rewrite(path, joints_cam=gt.astype(str))
    elif case == "int_modes":
        _rewrite(path, modes_joints_cam=np.rint(gt[:, None]).astype(np.int32))
    elif case == "str_weights":
        _rewrite(path, modes_w=np.full((6, 1), "1.0"))
    elif case == "joints_2d_shape":
        _rewrite(path, joints_cam=gt[..., :2].copy())
    elif case == "npy":
        path = tmp_path / "track.npy"
        np.save(path, gt)
    assert cli.main(["eval", str(seq), str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and f": {field}: " in err[0]
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.parametrize("case, field", [
    ("nan_frame", "joints_cam"), ("inf_2d", "joints_2d"), ("str_joints", "joints_cam"), ("npy", "file"),
])
def test_bad_ground_truth_exits_2_naming_the_field(tmp_path, capsys, case, field):
    import simbench.cli as cli
    seq = make_sequence(tmp_path / "seq", T=6)
    gt_path = seq / "gt.npz"
    gt = dict(np.load(gt_path))
    track = make_track(tmp_path / "track.npz", gt["joints_cam"])
    if case == "nan_frame":
        gt["joints_cam"][4] = np.nan
    elif case == "inf_2d":
        gt["joints_2d"][2, 1, 0] = np.inf
    elif case == "str_joints":
        gt["joints_cam"] = gt["joints_cam"].astype(str)
    if case == "npy":
        with open(gt_path, "wb") as f:
            np.save(f, gt["joints_cam"])
    else:
        write_npz(gt_path, **gt)
    assert cli.main(["eval", str(seq), str(track)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(gt_path) in err[0] and f": {field}: " in err[0]
    if case == "nan_frame":
        assert "frame 4" in err[0]
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.parametrize("case", ["folder", "parent_file"])
def test_eval_output_path_is_checked_before_scoring(tmp_path, capsys, case):
    import simbench.cli as cli
    seq = make_sequence(tmp_path / "seq", T=6)
    track = make_track(tmp_path / "track.npz", np.load(seq / "gt.npz")["joints_cam"])
    if case == "folder":
        out = tmp_path / "out"
        out.mkdir()
    else:
        (tmp_path / "afile").write_text("x")
        out = tmp_path / "afile" / "metrics.json"
    assert cli.main(["eval", str(seq), str(track), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--json" in err[0] and str(out) in err[0]
    assert (tmp_path / "afile").read_text() == "x" if case == "parent_file" else not any(out.iterdir())


@pytest.mark.parametrize("version", [np.array("x"), np.array(1 + 0j), np.array([1])])
def test_ground_truth_with_a_non_integer_schema_version_is_one_line(tmp_path, version):
    from simbench.sequence import load_ground_truth

    np.savez(tmp_path / "gt.npz", schema_version=version)
    with pytest.raises(InputError, match="gt.npz: schema_version: 1, got"):
        load_ground_truth(tmp_path)


def test_ground_truth_with_a_damaged_member_is_one_line(tmp_path):
    from simbench.sequence import load_ground_truth

    np.savez_compressed(tmp_path / "gt.npz", schema_version=np.array(1), qpos=np.zeros((50, 40)))
    raw = bytearray((tmp_path / "gt.npz").read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 16] = b"\xff" * 16
    (tmp_path / "gt.npz").write_bytes(bytes(raw))
    with pytest.raises(InputError, match="gt.npz: file: a complete NPZ archive"):
        load_ground_truth(tmp_path)
