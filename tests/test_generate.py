"""The generator end to end: folder contract, determinism, atomicity, refusal to overwrite, and the
physical plausibility of every built-in scene's motion. Generation tests need GL (render-marked)."""

from __future__ import annotations

import json
import math

from pathlib import Path

import numpy as np
import pytest

from simbench.generation.bodies import load_model
from simbench.cli import main
from simbench.generation.motions import MotionSegment, synthesize
from simbench.generation.posecheck import INTERPENETRATION_TOL_M, check_trajectory
from simbench.generation.scenes import load_scene, scene_names
from simbench.seeding import STREAMS, rng
from simbench.sequence import load_flow, load_ground_truth
from simbench.generation.subject import draw_proportions
from tracker.errors import InputError
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton

META_KEYS = {"schema_version", "scene", "seed", "fps", "num_frames", "image_size", "K", "T_cam_world",
             "body_model", "joint_names", "dof_names", "limbs", "renderer", "simbench_version"}


def test_seed_streams_are_named_independent_and_reproducible():
    draws = {s: rng(7, s).random(4) for s in STREAMS}
    assert len({tuple(v) for v in draws.values()}) == len(STREAMS)
    np.testing.assert_array_equal(rng(7, "motion").random(4), draws["motion"])
    assert not np.array_equal(rng(8, "motion").random(4), draws["motion"])
    assert not np.array_equal(rng(7, "subject", "texture").random(4), draws["subject"])
    with pytest.raises(ValueError):
        rng(7, "weather")


@pytest.mark.parametrize("name", scene_names())
def test_builtin_scene_motion_is_within_limits_and_does_not_interpenetrate(name):
    scene = load_scene(name)
    spec = skeleton(scene.subject.model)
    sub = scene.subject
    for seed in (0, 1):
        props = draw_proportions(rng(seed, "subject"), stature_range=sub.stature_range,
                                 length_variation=sub.length_variation, flesh_variation=sub.flesh_variation,
                                 loose_clothing=sub.loose_clothing)
        segments = [MotionSegment(m.name, m.start_s, m.duration_s, m.params) for m in scene.motion]
        qpos = synthesize(spec, props, segments, scene.sequence.fps, scene.sequence.num_frames, rng(seed, "motion"),
                          facing_yaw=math.radians(sub.facing_deg), origin_xy=sub.position)
        report = check_trajectory(load_model(spec, props), qpos, scene.sequence.fps, stride=2)
        assert report.ok(INTERPENETRATION_TOL_M), (name, seed, report)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    from simbench.generation.generate import generate

    root = tmp_path_factory.mktemp("gen")
    out = {}
    for name in ("ci-arm", "ci-body"):
        out[name] = generate(load_scene(name), root / f"{name}-1", seed=1, progress=False)
    out["ci-arm-again"] = generate(load_scene("ci-arm"), root / "ci-arm-1-again", seed=1, progress=False)
    out["ci-arm-2"] = generate(load_scene("ci-arm"), root / "ci-arm-2", seed=2, progress=False)
    return out


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm", "ci-body"])
def test_folder_matches_the_contract(generated, name):
    seq_dir = generated[name]
    scene = load_scene(name)
    meta = json.loads((seq_dir / "meta.json").read_text())
    assert set(meta) == META_KEYS
    assert meta["renderer"]["backend"].startswith("pyrender") and meta["renderer"]["gl_vendor"]
    seq = load_sequence_input(seq_dir)
    T, J = scene.sequence.num_frames, len(seq.joint_names)
    assert seq.num_frames == T == 40 and seq.camera.image_size == (320, 240)
    assert sorted(p.name for p in (seq_dir / "frames").iterdir()) == [f"{t:06d}.png" for t in range(T)]
    assert seq.frame(T - 1).shape == (240, 320, 3)
    assert seq.limbs == skeleton(scene.subject.model).limbs
    for sub, wanted in (("masks", scene.outputs.masks), ("depth", scene.outputs.depth), ("parts", scene.outputs.parts)):
        assert (seq_dir / sub).is_dir() == wanted
        if wanted:
            assert len(list((seq_dir / sub).iterdir())) == T
    # flow/ (on by default): the true forward flow into frames 1..T-1.
    assert scene.outputs.flow
    assert sorted(p.name for p in (seq_dir / "flow").iterdir()) == [f"{t:06d}.npz" for t in range(1, T)]
    assert load_flow(seq_dir, T - 1).shape == (240, 320, 2)

    gt = load_ground_truth(seq_dir)
    assert gt.qpos.shape == (T, len(meta["dof_names"])) and gt.visible.shape == (T, J)
    # The 2D and camera-frame joints are the world joints seen through meta.json's camera.
    np.testing.assert_allclose(seq.camera.world_to_cam(gt.joints_world), gt.joints_cam, atol=1e-9)
    np.testing.assert_allclose(seq.camera.project(gt.joints_world), gt.joints_2d, atol=1e-6)
    assert gt.visible.mean() > 0.7
    # The subject is a drawn one, not the standard humanoid, and round-trips through the arrays.
    props = gt.proportions()
    assert props.stature != 1.75 and gt.flesh_scales.shape == (len(gt.body_names), 3)
    # init.json: frame-0 joints with the scene's click noise (non-zero, of the asked size).
    err = seq.init.joints_2d - gt.joints_2d[0]
    assert 0 < np.sqrt(np.mean(err ** 2)) < 3 * scene.init.click_noise_px


@pytest.mark.render
def test_masks_cover_the_visible_joints_and_depth_is_metric(generated):
    import cv2

    seq_dir = generated["ci-arm"]
    gt = load_ground_truth(seq_dir)
    mask = cv2.imread(str(seq_dir / "masks" / "000010.png"), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(seq_dir / "depth" / "000010.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255} and depth.dtype == np.uint16
    on = mask > 0
    u, v = np.rint(gt.joints_2d[10, gt.visible[10]]).astype(int).T
    assert on[v, u].mean() >= 0.8
    # Subject depth (mm) lies just in front of the joints' camera depth.
    z = depth[on].astype(float) / 1000.0
    assert abs(np.median(z) - np.median(gt.joints_cam[10, :, 2])) < 0.3


@pytest.mark.render
def test_same_seed_is_identical_and_different_seeds_differ(generated):
    a, b, c = generated["ci-arm"], generated["ci-arm-again"], generated["ci-arm-2"]
    with np.load(a / "gt.npz") as za, np.load(b / "gt.npz") as zb, np.load(c / "gt.npz") as zc:
        assert za.files == zb.files
        for k in za.files:
            np.testing.assert_array_equal(za[k], zb[k])
        assert not np.allclose(za["qpos"], zc["qpos"])
        assert not np.allclose(za["flesh_scales"], zc["flesh_scales"])
    assert (a / "init.json").read_bytes() == (b / "init.json").read_bytes()
    assert (a / "init.json").read_bytes() != (c / "init.json").read_bytes()
    for t in (0, 39):
        name = f"frames/{t:06d}.png"
        assert (a / name).read_bytes() == (b / name).read_bytes()
        assert (a / name).read_bytes() != (c / name).read_bytes()
    for t in (1, 39):
        name = f"flow/{t:06d}.npz"
        assert (a / name).read_bytes() == (b / name).read_bytes()
    meta_a, meta_c = (json.loads((d / "meta.json").read_text()) for d in (a, c))
    assert meta_a["T_cam_world"] != meta_c["T_cam_world"]        # camera jitter is per seed


@pytest.mark.render
def test_interrupted_generate_leaves_no_folder(tmp_path, monkeypatch):
    from simbench.generation import generate as gen
    from simbench.generation.render import SceneRenderer

    real = SceneRenderer.render
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(SceneRenderer, "render", failing)
    out = tmp_path / "seq"
    with pytest.raises(KeyboardInterrupt):
        gen.generate(load_scene("ci-arm"), out, seed=3, progress=False)
    assert len(calls) == 5
    assert list(tmp_path.iterdir()) == []


@pytest.mark.render
def test_existing_folder_is_refused_without_force(generated, tmp_path, capsys):
    from simbench.generation.generate import generate

    existing = generated["ci-body"]
    before = (existing / "gt.npz").read_bytes()
    with pytest.raises(InputError, match="--out: a folder that does not exist yet"):
        generate(load_scene("ci-body"), existing, seed=9, progress=False)
    assert main(["generate", "ci-body", "--out", str(existing), "--seed", "9", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"simbench: error: {existing}: --out:")
    assert (existing / "gt.npz").read_bytes() == before


@pytest.mark.render
def test_force_replaces_and_preview_writes_sheet_and_video(tmp_path):
    out = tmp_path / "seq"
    out.mkdir()
    (out / "meta.json").write_text("{}")      # a (broken) sequence folder: --force may replace it
    (out / "stale.txt").write_text("old")
    assert main(["generate", "ci-arm", "--out", str(out), "--seed", "4", "--force", "--quiet"]) == 0
    assert not (out / "stale.txt").exists() and (out / "gt.npz").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]   # no .seq.old left behind
    assert main(["preview", str(out), "--tiles", "4"]) == 0
    import cv2

    sheet = cv2.imread(str(out / "preview" / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[1] == 4 * 320
    assert (out / "preview" / "preview.mp4").stat().st_size > 1000


@pytest.mark.render
def test_motion_blur_changes_pixels_not_ground_truth(tmp_path):
    from simbench.generation.generate import generate
    from simbench.generation.scenes import scene_path

    base = scene_path("ci-arm").read_text().replace("duration_s = 1.6", "duration_s = 0.24")
    sharp, blurred = tmp_path / "sharp.toml", tmp_path / "blurred.toml"
    sharp.write_text(base)
    blurred.write_text(base + "\n[noise]\nmotion_blur = 0.8\nblur_samples = 3\n")
    a = generate(load_scene(sharp), tmp_path / "a", seed=5, progress=False)
    b = generate(load_scene(blurred), tmp_path / "b", seed=5, progress=False)
    ga, gb = load_ground_truth(a), load_ground_truth(b)
    np.testing.assert_array_equal(ga.joints_2d, gb.joints_2d)
    fa, fb = load_sequence_input(a).frame(3), load_sequence_input(b).frame(3)
    changed = np.any(fa != fb, axis=2)
    assert 0 < changed.mean() < 0.2     # only around the moving arm; the static clutter is untouched


def test_generate_benchmark_target_is_registered():
    from simbench.benchmarks import TARGETS, load_target

    target = load_target("generate")
    assert TARGETS["generate"] == target.__name__
    assert target.RESULTS_FILE == "results/bench_generate.md" and target.DESCRIPTION and callable(target.run)


def test_ground_truth_reader_rejects_bad_files(tmp_path):
    with pytest.raises(InputError, match="gt.npz: file: must exist"):
        load_ground_truth(tmp_path)
    np.savez(tmp_path / "gt.npz", schema_version=np.array(99))
    with pytest.raises(InputError, match="gt.npz: schema_version: 1, got"):
        load_ground_truth(tmp_path)
    np.savez(tmp_path / "gt.npz", schema_version=np.array(1), qpos=np.zeros((3, 4)))
    with pytest.raises(InputError, match="gt.npz: joints_world: required array is missing"):
        load_ground_truth(tmp_path)


@pytest.mark.parametrize("case", ["user_folder", "file", "parent_file", "one_frame"])
def test_generate_refuses_what_it_must_not_replace_or_cannot_make(tmp_path, capsys, case):
    out = tmp_path / "seq"
    scene = "ci-arm"
    if case == "user_folder":      # a folder that is not a sequence: --force must leave it alone
        out.mkdir()
        (out / "thesis.tex").write_text("years of work")
    elif case == "file":
        out.write_text("a user's file")
    elif case == "parent_file":
        (tmp_path / "afile").write_text("x")
        out = tmp_path / "afile" / "seq"
    else:
        from simbench.generation.scenes import scene_path
        scene = str(tmp_path / "short.toml")
        Path(scene).write_text(scene_path("ci-arm").read_text().replace("duration_s = 1.6", "duration_s = 0.001"))
    before = {p.name: (p.read_bytes() if p.is_file() else None) for p in tmp_path.rglob("*")}
    assert main(["generate", scene, "--out", str(out), "--seed", "0", "--force", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert ("duration_s" in err[0]) if case == "one_frame" else (str(out) in err[0] and "--out" in err[0])
    assert {p.name: (p.read_bytes() if p.is_file() else None) for p in tmp_path.rglob("*")} == before
