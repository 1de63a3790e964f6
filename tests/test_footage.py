"""`simbench import`: keypoint files of other tools to init.json, footage to a sequence folder, and the
round trip (a generated sequence exported as a lossless video plus COCO keypoints, imported, tracked)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import simbench.cli as cli
from simbench.formats.footage import CameraSettings, read_keypoints
from simbench.formats.keypoint_formats import COCO17, OPENPOSE_BODY25
from tracker.camera import project_cam, world_to_cam
from tracker.errors import InputError
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import SKELETONS

BODY = SKELETONS["body30"].joint_names


def _coco_keypoints(rng, v=2):
    kp = rng.uniform(10, 300, (17, 2))
    flat = np.concatenate([kp, np.full((17, 1), v)], axis=1).reshape(-1).tolist()
    return kp, flat


def test_coco_results_map_to_the_model_joints_and_lack_the_rest(tmp_path):
    rng = np.random.default_rng(0)
    kp, flat = _coco_keypoints(rng)
    _, other = _coco_keypoints(rng)
    other[2::3] = [0.0] * 17                      # a second person with nothing observed, and a later image
    path = tmp_path / "results.json"
    path.write_text(json.dumps([{"image_id": 3, "keypoints": other, "score": 0.9},
                                {"image_id": 3, "keypoints": flat, "score": 0.5},
                                {"image_id": 7, "keypoints": other, "score": 1.0}]))
    j = read_keypoints(path, "coco", BODY)
    name = COCO17.names.index
    assert np.allclose(j[BODY.index("l_wrist")], kp[name("left_wrist")])
    assert np.allclose(j[BODY.index("r_knee")], kp[name("right_knee")])
    assert np.allclose(j[BODY.index("pelvis")], (kp[name("left_hip")] + kp[name("right_hip")]) / 2)
    assert np.allclose(j[BODY.index("neck")], (kp[name("left_shoulder")] + kp[name("right_shoulder")]) / 2)
    unobserved = {BODY[i] for i in np.flatnonzero(np.isnan(j).any(axis=1))}
    assert unobserved == {"spine", "head_top", "l_toe", "r_toe"}


def test_openpose_body25_and_csv_clicks(tmp_path):
    rng = np.random.default_rng(1)
    kp = rng.uniform(10, 300, (25, 2))
    conf = np.ones((25, 1))
    conf[OPENPOSE_BODY25.names.index("LElbow")] = 0.0
    path = tmp_path / "frame_000000_keypoints.json"
    path.write_text(json.dumps({"people": [{"pose_keypoints_2d": np.hstack([kp, conf]).reshape(-1).tolist()}]}))
    j = read_keypoints(path, "openpose", BODY)
    assert np.allclose(j[BODY.index("pelvis")], kp[OPENPOSE_BODY25.names.index("MidHip")])
    assert np.allclose(j[BODY.index("l_toe")], kp[OPENPOSE_BODY25.names.index("LBigToe")])
    assert np.isnan(j[BODY.index("l_elbow")]).all()
    csv = tmp_path / "clicks.csv"
    csv.write_text("joint,x,y\npelvis,10,20\nneck,11.5,5\nl_wrist,,\n")
    c = read_keypoints(csv, "csv", BODY)
    assert np.allclose(c[BODY.index("neck")], (11.5, 5)) and np.isnan(c[BODY.index("l_wrist")]).all()
    assert np.isfinite(c).all(axis=1).sum() == 2
    csv.write_text("joint,x,y\nnose,1,2\n")
    with pytest.raises(InputError, match="line 2: a joint of the model"):
        read_keypoints(csv, "csv", BODY)


def test_level_camera_looks_along_x_from_its_height():
    cam = CameraSettings(fovy_deg=45.0, height_m=1.3)
    T = cam.T_cam_world()
    p = world_to_cam(T, np.array([[4.0, 0.0, 1.3], [4.0, 1.0, 1.3], [4.0, 0.0, 2.0]]))
    assert np.allclose(p[0], (0, 0, 4)) and p[1, 0] < 0 and p[2, 1] < 0   # +y world is left, up is up
    K = cam.intrinsics((320, 240))
    assert np.allclose(project_cam(K, p[:1]), [[159.5, 119.5]])
    tilted = CameraSettings(pitch_deg=10.0, height_m=1.3).T_cam_world()
    assert world_to_cam(tilted, np.array([[4.0, 0.0, 1.3]]))[0, 1] < 0   # tilted down: the horizon rises


def _images(folder, n, size=(64, 48), suffix=".jpg"):
    folder.mkdir()
    rng = np.random.default_rng(2)
    for t in range(n):
        cv2.imwrite(str(folder / f"img{t:03d}{suffix}"), rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8))


def test_a_jpg_folder_and_csv_clicks_make_a_folder_the_tracker_reads(tmp_path, capsys):
    _images(tmp_path / "jpg", 3)
    csv = tmp_path / "clicks.csv"
    csv.write_text("joint,x,y\n" + "\n".join(f"{n},{10 + i},{5 + i}" for i, n in enumerate(BODY[:8])) + "\n")
    out = tmp_path / "seq"
    assert cli.main(["import", str(tmp_path / "jpg"), "--keypoints", str(csv), "--out", str(out),
                     "--K", "60,60,32,24", "--fps", "10"]) == 0
    seq = load_sequence_input(out)
    assert seq.num_frames == 3 and seq.fps == 10 and seq.camera.image_size == (64, 48)
    assert np.allclose(seq.camera.K, [[60, 0, 32], [0, 60, 24], [0, 0, 1]])
    assert np.isnan(seq.init.joints_2d[8:]).all() and np.isfinite(seq.init.joints_2d[:8]).all()
    # A second import into the same folder is refused; bad clicks leave nothing behind.
    assert cli.main(["import", str(tmp_path / "jpg"), "--keypoints", str(csv), "--out", str(out)]) == 2
    csv.write_text("joint,x,y\nl_wrist,1,2\n")
    assert cli.main(["import", str(tmp_path / "jpg"), "--keypoints", str(csv), "--out", str(tmp_path / "b")]) == 2
    assert "pelvis" in capsys.readouterr().err and not (tmp_path / "b").exists()


@pytest.mark.slow
@pytest.mark.render
def test_exported_video_and_coco_import_tracks_like_the_generated_folder(tmp_path):
    """Generated sequence -> lossless FFV1 video + COCO JSON of its true 2D joints -> import -> track,
    against tracking the generated folder itself (a level camera, so `--camera-height` states it)."""
    from simbench.data import builtin_path
    from simbench.evaluation.evaluation import evaluate
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene
    from simbench.sequence import load_ground_truth
    from simbench.track_output import track_to_file

    text = builtin_path("scenes", "ci-body").read_text()
    for a, b in (("duration_s = 1.6", "duration_s = 0.4"), ("position = [2.9, -0.5, 1.15]", "position = [3.6, 0.0, 1.0]"),
                 ("look_at = [0.0, 0.0, 0.9]", "look_at = [0.0, 0.0, 1.0]"), ("click_noise_px = 2.0", "click_noise_px = 0.0")):
        assert a in text
        text = text.replace(a, b)
    text = text.replace("jitter = { position_m = 0.03, angle_deg = 0.5 }", "jitter = { position_m = 0.0, angle_deg = 0.0 }")
    (tmp_path / "level.toml").write_text(text)
    gen = generate(load_scene(tmp_path / "level.toml"), tmp_path / "gen", 1, progress=False)
    assert cli.main(["export", str(gen), "--format", "coco", "--out", str(tmp_path / "gt.coco.json")]) == 0
    frames = sorted((gen / "frames").glob("*.png"))
    first = cv2.imread(str(frames[0]))
    video = cv2.VideoWriter(str(tmp_path / "gen.mkv"), cv2.VideoWriter_fourcc(*"FFV1"), 25, first.shape[1::-1])
    for f in frames:
        video.write(cv2.imread(str(f)))
    video.release()
    imp = tmp_path / "imp"
    assert cli.main(["import", str(tmp_path / "gen.mkv"), "--keypoints", str(tmp_path / "gt.coco.json"),
                     "--out", str(imp), "--fovy-deg", "45", "--camera-height", "1.0", "--click-noise-px", "0"]) == 0
    a, b = load_sequence_input(gen), load_sequence_input(imp)
    assert a.num_frames == b.num_frames and np.array_equal(a.camera.K, b.camera.K) and a.fps == b.fps
    assert all(np.array_equal(a.frame(t), b.frame(t)) for t in range(a.num_frames))   # lossless
    gt = load_ground_truth(gen)
    direct = [i for i, n in enumerate(BODY) if n not in ("pelvis", "neck", "spine", "head_top", "l_toe", "r_toe")]
    assert np.allclose(b.init.joints_2d[direct], gt.joints_2d[0][direct], atol=1e-6)
    assert np.linalg.norm(b.init.joints_2d[0] - gt.joints_2d[0, 0]) < 1.0   # pelvis: the hips' mean
    small = {"budget": {"evals_per_frame": 150, "evals_per_optimization": 30}, "search": {"samples": 6}}
    errors = []
    for seq in (gen, imp):
        track = track_to_file(seq, "css", tmp_path / f"{seq.name}.npz", seed=0, overrides=small)
        errors.append(evaluate(gen, track).metrics["mpjpe_root_mm"])   # imp's camera frame is gen's
    # Measured 70.9 (generated folder) against 75.1 mm (imported): COCO has no head top, spine or toes.
    assert abs(errors[0] - errors[1]) < 10.0, errors
    # Looking at the track of the imported footage, which has no ground truth.
    assert not (imp / "gt.npz").exists()
    assert cli.main(["preview", str(imp), "--track", str(tmp_path / "imp.npz"), "--tiles", "2"]) == 0
    sheet = cv2.imread(str(imp / "preview" / "imp_contact_sheet.png"))
    assert sheet is not None and sheet.shape[1] == 4 * 320   # the contact sheet: rows of four tiles
    assert (imp / "preview" / "imp.mp4").stat().st_size > 1000
    assert cli.main(["preview", str(imp)]) == 2          # nothing to draw: no gt.npz, no --track


def test_left_and_right_limbs_are_drawn_in_different_colours():
    from simbench.generation.preview import draw_skeleton
    from simbench.skeleton_drawing import LEFT_RGB, RIGHT_RGB

    names = ("pelvis", "l_hip", "r_hip")
    img = draw_skeleton(np.zeros((100, 100, 3), np.uint8), np.array([[50.0, 50], [50, 10], [50, 90]]), None,
                        names, ((0, 1), (0, 2)), width=3)
    assert tuple(img[25, 50]) == LEFT_RGB and tuple(img[75, 50]) == RIGHT_RGB
