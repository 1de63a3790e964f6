"""What the tracker reads of a sequence folder, and the one-line errors for bad input (no GL)."""

import json

import cv2
import numpy as np
import pytest

from simbench.cli import main
from tracker.camera import intrinsics_from_fovy, look_at
from tracker.errors import InputError
from tracker.sequence_input import load_sequence_input, validate_frame
from tracker.skeleton import skeleton

W, H = 64, 48


def _write_sequence(root, *, meta_edit=None, init_edit=None, frame=None):
    spec = skeleton("arm8")
    K = intrinsics_from_fovy(np.radians(50), (W, H))
    T = look_at([3.0, 0.0, 1.2], [0.0, 0.0, 1.1])
    meta = {"schema_version": 1, "scene": "hand-made", "seed": 0, "fps": 25.0, "num_frames": 2,
            "image_size": [W, H], "K": K.tolist(), "T_cam_world": T.tolist(), "body_model": "arm8",
            "joint_names": list(spec.joint_names), "dof_names": list(spec.dof_names),
            "limbs": [list(l) for l in spec.limbs], "renderer": {}, "simbench_version": "test"}
    init = {"schema_version": 1, "body_model": "arm8", "frame": 0, "joint_names": list(spec.joint_names),
            "joints_2d": [[10.0 + i, 20.0] for i in range(len(spec.joint_names))], "click_noise_px": 2.0}
    if meta_edit:
        meta_edit(meta)
    if init_edit:
        init_edit(init)
    (root / "frames").mkdir(parents=True)
    (root / "meta.json").write_text(json.dumps(meta))
    (root / "init.json").write_text(json.dumps(init))
    rng = np.random.default_rng(0)
    for t in range(2):
        img = frame if frame is not None else rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        cv2.imwrite(str(root / "frames" / f"{t:06d}.png"), img)
    return root


def test_a_valid_folder_reads_back(tmp_path):
    seq = load_sequence_input(_write_sequence(tmp_path / "s"))
    assert seq.camera.image_size == (W, H) and seq.num_frames == 2 and seq.body_model == "arm8"
    assert seq.init.joints_2d.shape == (len(seq.joint_names), 2) and seq.init.click_noise_px == 2.0
    assert seq.frame(1).shape == (H, W, 3) and seq.frame(1).dtype == np.uint8


def test_unobserved_clicks_read_back_as_nan_rows(tmp_path):
    def unclick(i):
        i["joints_2d"][-1] = [None, None]
    seq = load_sequence_input(_write_sequence(tmp_path / "s", init_edit=unclick))
    assert np.isnan(seq.init.joints_2d[-1]).all() and np.isfinite(seq.init.joints_2d[:-1]).all()


def _not_rotation(m):
    m["T_cam_world"][0][0] = 2.0


def _skew_K(m):
    m["K"][1][0] = 5.0


def _nan_K(m):
    m["K"][0][2] = float("nan")


def _drop_joint(i):
    i["joint_names"] = i["joint_names"][:-1]
    i["joints_2d"] = i["joints_2d"][:-1]


@pytest.mark.parametrize("kwargs, message", [
    ({"meta_edit": _not_rotation}, "meta.json: K/T_cam_world: T_cam_world must be a rigid transform"),
    ({"meta_edit": _skew_K}, "meta.json: K/T_cam_world: K must be upper triangular"),
    ({"meta_edit": _nan_K}, "meta.json: K: finite numbers"),
    ({"meta_edit": lambda m: m.update(image_size=[0, H])}, "meta.json: image_size: [W, H] with positive"),
    ({"meta_edit": lambda m: m.update(body_model="body99")}, "meta.json: body_model: one of body34"),
    ({"init_edit": _drop_joint}, "init.json: joint_names: all joints of arm8 (spine, neck, r_shoulder, r_elbow, "
                                 "r_wrist, r_hand_tip; [null, null] in joints_2d for one not observed); "
                                 "missing r_hand_tip"),
    ({"init_edit": lambda i: i["joints_2d"].__setitem__(0, [None, 3.0])},
     "init.json: joints_2d: finite numbers, or [null, null] for an unobserved joint"),
    ({"init_edit": lambda i: i.update(joints_2d=[[None, None]] * (len(i["joints_2d"]) - 2) + i["joints_2d"][-2:])},
     "init.json: joints_2d: at least 3 observed joints, got 2"),
    ({"init_edit": lambda i: i.update(joints_2d=[[1.0, 2.0]])}, "init.json: joints_2d: shape"),
    ({"init_edit": lambda i: i.update(schema_version=7)}, "init.json: schema_version: 1, got 7"),
])
def test_bad_sequence_input_is_one_clear_error(tmp_path, kwargs, message):
    root = _write_sequence(tmp_path / "s", **kwargs)
    with pytest.raises(InputError) as exc:
        load_sequence_input(root)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_frames_of_the_wrong_size_or_depth_are_refused(tmp_path):
    # Refused by the header check, before any frame is decoded (let alone tracked).
    with pytest.raises(InputError, match="image_size: 64x48 as in meta.json, got 64x50"):
        load_sequence_input(_write_sequence(tmp_path / "a", frame=np.zeros((H + 2, W, 3), np.uint8)))
    with pytest.raises(InputError, match="dtype: 8-bit images"):
        load_sequence_input(_write_sequence(tmp_path / "b", frame=np.zeros((H, W, 3), np.uint16)))
    with pytest.raises(InputError, match="channels: RGB images"):
        load_sequence_input(_write_sequence(tmp_path / "c", frame=np.zeros((H, W), np.uint8)))
    with pytest.raises(InputError, match="channels"):
        validate_frame(np.zeros((H, W), np.uint8), (W, H), "x.png")


def test_track_cli_refuses_a_bad_camera_with_exit_2(tmp_path, capsys):
    root = _write_sequence(tmp_path / "s", meta_edit=_not_rotation)
    out = tmp_path / "t.npz"
    assert main(["track", str(root), "--variant", "robust-single", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "T_cam_world must be a rigid transform" in err[0] and not out.exists()


def _truncate_frame(root):
    path = root / "frames" / "000001.png"
    path.write_bytes(path.read_bytes()[:-40])


def _garbage_frame(root):
    (root / "frames" / "000001.png").write_bytes(b"not a png at all")


def _non_utf8_meta(root):
    path = root / "meta.json"
    path.write_bytes(path.read_bytes().replace(b'"hand-made"', b'"hand\xff-made"'))


def _meta_is_a_folder(root):
    (root / "meta.json").unlink()
    (root / "meta.json").mkdir()


def _unknown_limb(m):
    m["limbs"][1] = ["r_elbow", "l_knee"]


def _far_click(i):
    i["joints_2d"][2] = [1e9, 20.0]


@pytest.mark.parametrize("kwargs, after, file, field", [
    ({"meta_edit": lambda m: m.update(fps="25")}, None, "meta.json", "fps"),
    ({"meta_edit": lambda m: m.update(fps=None)}, None, "meta.json", "fps"),
    ({"meta_edit": lambda m: m.update(fps=float("inf"))}, None, "meta.json", "fps"),
    ({"meta_edit": lambda m: m.update(fps=0)}, None, "meta.json", "fps"),
    ({"meta_edit": lambda m: m.update(joint_names=5)}, None, "meta.json", "joint_names"),
    ({"meta_edit": lambda m: m.update(limbs="r_elbow")}, None, "meta.json", "limbs"),
    ({"meta_edit": lambda m: m.update(limbs=[["r_elbow"]])}, None, "meta.json", "limbs"),
    ({"meta_edit": _unknown_limb}, None, "meta.json", "limbs[1]"),
    ({"meta_edit": lambda m: m.update(num_frames=1)}, None, "meta.json", "num_frames"),
    ({}, _non_utf8_meta, "meta.json", "file"),
    ({}, _meta_is_a_folder, "meta.json", "file"),
    ({"init_edit": lambda i: i.update(joint_names=3)}, None, "init.json", "joint_names"),
    ({"init_edit": _far_click}, None, "init.json", "joints_2d"),
    ({}, _truncate_frame, "frames/000001.png", "frame"),
    ({}, _garbage_frame, "frames/000001.png", "frame"),
    ({}, lambda r: (r / "frames" / "000001.png").unlink(), "frames/000001.png", "frame"),
])
def test_bad_sequence_folders_exit_2_before_tracking(tmp_path, capsys, kwargs, after, file, field):
    root = _write_sequence(tmp_path / "s", **kwargs)
    if after:
        after(root)
    out = tmp_path / "t.npz"
    assert main(["track", str(root), "--variant", "robust-single", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"{root / file}: {field}: " in err[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["s"]


@pytest.mark.parametrize("case", ["folder", "parent_file"])
def test_track_out_path_is_checked_before_tracking(tmp_path, capsys, case):
    root = _write_sequence(tmp_path / "s")
    if case == "folder":
        out = tmp_path / "existing"
        out.mkdir()
    else:
        (tmp_path / "afile").write_text("x")
        out = tmp_path / "afile" / "t.npz"
    assert main(["track", str(root), "--variant", "robust-single", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and str(out) in err[0]


def test_clicks_somewhat_off_the_image_are_accepted(tmp_path):
    def off(i):
        i["joints_2d"][2] = [-0.9 * W, 1.9 * H]   # a joint out of frame, within one image size
    seq = load_sequence_input(_write_sequence(tmp_path / "s", init_edit=off))
    assert seq.init.joints_2d[2].tolist() == [-0.9 * W, 1.9 * H]
