"""track.npz layout, `simbench track` / `simbench variants`, and end-to-end tracking of generated sequences."""

import json

import numpy as np
import pytest

from simbench.cli import main
from simbench.track_output import track_arrays
from tracker.mixture import GaussianMixture
from tracker.search.base import FrameEstimate, StepStats, TrackResult
from tracker.variants import load_variant, variant_names

DESIGN_KEYS = {"joints_cam", "modes_x", "modes_cov", "modes_w", "modes_joints_cam", "cost", "frame_time_s",
               "cost_evals", "variant", "config", "schema_version"}


def _frame(t, k, d=3, j=2):
    rng = np.random.default_rng(t)
    w = rng.random(k)
    modes = GaussianMixture(rng.normal(size=(k, d)), np.stack([np.eye(d)] * k), w / w.sum())
    joints = rng.normal(size=(k, j, 3))
    return FrameEstimate(t, modes, rng.random(k), joints, modes.means[0], joints[0])


def test_track_arrays_follow_the_design_and_pad_with_nan():
    frames = (_frame(0, 1), _frame(1, 3), _frame(2, 2))
    stats = tuple(StepStats(t, f.modes.size, 5, f.modes.size, 10 * t, 0.5 + t) for t, f in enumerate(frames))
    arrays = track_arrays(TrackResult(frames, stats), load_variant("css"))
    assert set(arrays) == DESIGN_KEYS
    assert arrays["modes_x"].shape == (3, 3, 3) and arrays["modes_cov"].shape == (3, 3, 3, 3)
    assert arrays["modes_joints_cam"].shape == (3, 3, 2, 3) and arrays["joints_cam"].shape == (3, 2, 3)
    np.testing.assert_array_equal(np.isnan(arrays["modes_w"]), [[0, 1, 1], [0, 0, 0], [0, 0, 1]])
    assert np.isnan(arrays["cost"][0, 1:]).all() and np.isnan(arrays["modes_x"][2, 2]).all()
    np.testing.assert_array_equal(arrays["modes_x"][1], frames[1].modes.means)
    np.testing.assert_array_equal(arrays["joints_cam"][2], frames[2].estimate_joints_cam)
    np.testing.assert_array_equal(arrays["cost_evals"], [0, 10, 20])
    assert str(arrays["variant"]) == "css" and json.loads(str(arrays["config"]))["search"]["scale"] == 8.0
    assert all(a.dtype != object for a in arrays.values())


def test_variants_command_prints_one_line_each(capsys):
    assert main(["variants"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list(variant_names())


@pytest.mark.parametrize("extra, message", [
    (["--variant", "nope"], "--variant: variant: one of"),
    (["--config", "{bad}"], "search.scael"),
    (["--seed", "-3"], "--seed: seed"),
])
def test_track_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, message):
    bad = tmp_path / "bad.toml"
    bad.write_text("[search]\nscael = 3.0\n")
    extra = [str(bad) if a == "{bad}" else a for a in extra]
    out = tmp_path / "track.npz"
    assert main(["track", str(tmp_path / "missing-seq"), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("simbench: error: ") and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_track_missing_sequence_exits_2(tmp_path, capsys):
    out = tmp_path / "t.npz"
    assert main(["track", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "sequence folder" in capsys.readouterr().err and not out.exists()


# --- end to end on generated sequences (slow) ------------------------------------------------------

# A small budget keeps these to seconds; the accuracy gates live in the evaluator's suites.
SMALL = "[budget]\nevals_per_frame = 150\nevals_per_optimization = 30\n[search]\nsamples = 6\n"


@pytest.fixture(scope="module")
def ci_arm(tmp_path_factory):
    import os
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene
    return generate(load_scene("ci-arm"), tmp_path_factory.mktemp("seq") / "ci-arm", 0, progress=False)


@pytest.mark.slow
@pytest.mark.render
def test_track_cli_writes_a_valid_track_and_is_deterministic(ci_arm, tmp_path):
    import json as _json
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    outs = []
    for k in range(2):
        out = tmp_path / f"track{k}.npz"
        assert main(["track", str(ci_arm), "--variant", "css", "--config", str(cfg), "--seed", "3",
                     "--out", str(out), "--no-progress"]) == 0
        outs.append(np.load(out, allow_pickle=False))
    a, b = outs
    meta = _json.loads((ci_arm / "meta.json").read_text())
    t_count, j_count = meta["num_frames"], len(meta["joint_names"])
    assert set(a.files) == DESIGN_KEYS
    assert a["joints_cam"].shape == (t_count, j_count, 3)
    k = a["modes_w"].shape[1]
    assert a["modes_joints_cam"].shape == (t_count, k, j_count, 3) and 1 <= k <= 7
    np.testing.assert_allclose(np.nansum(a["modes_w"], axis=1), 1.0)
    assert np.all(a["cost_evals"] <= 150) and np.all(a["frame_time_s"] > 0)
    assert _json.loads(str(a["config"]))["budget"]["evals_per_frame"] == 150
    # Same seed, same track, bit for bit (features avoid alignment-dependent SIMD rounding).
    for key in ("joints_cam", "modes_x", "modes_w", "cost"):
        np.testing.assert_array_equal(a[key], b[key])
    # Joints in front of the camera, and the track stays near the subject (not lost at infinity).
    assert np.all(a["joints_cam"][..., 2] > 0.5) and np.all(np.abs(a["joints_cam"]) < 10)


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("variant", [v for v in variant_names() if v != "css"])
def test_every_other_variant_writes_a_valid_track(ci_arm, tmp_path, variant):
    from simbench.evaluation.evaluation import evaluate
    from simbench.track_output import track_to_file
    out = track_to_file(ci_arm, variant, tmp_path / "t.npz", seed=0,
                        overrides={"budget": {"evals_per_frame": 60, "evals_per_optimization": 20}})
    arr = np.load(out, allow_pickle=False)
    assert set(arr.files) == DESIGN_KEYS
    assert str(arr["variant"]) == variant and np.isfinite(arr["joints_cam"]).all()
    assert np.all(arr["cost_evals"] <= 60)
    # The evaluator accepts it: shapes, joints and frames match the sequence.
    assert np.isfinite(evaluate(ci_arm, out).metrics["mpjpe_mm"])


@pytest.mark.slow
@pytest.mark.render
def test_tracking_never_needs_the_ground_truth(ci_arm, tmp_path):
    """The same track from a copy of the sequence without gt.npz, masks/, parts/ or depth/."""
    import shutil
    bare = tmp_path / "bare"
    shutil.copytree(ci_arm, bare, ignore=shutil.ignore_patterns("gt.npz", "masks", "parts", "depth"))
    assert not (bare / "gt.npz").exists()
    small = {"budget": {"evals_per_frame": 40, "evals_per_optimization": 20}}
    from simbench.track_output import track_to_file
    a = np.load(track_to_file(ci_arm, "robust-single", tmp_path / "a.npz", seed=1, overrides=small), allow_pickle=False)
    b = np.load(track_to_file(bare, "robust-single", tmp_path / "b.npz", seed=1, overrides=small), allow_pickle=False)
    np.testing.assert_array_equal(a["joints_cam"], b["joints_cam"])
