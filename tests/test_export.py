"""`simbench export`: each format written from a generated sequence's ground truth (and from a track)
and read back by an independent reader: numpy for the NPZ layouts, json for COCO, and for BVH a
minimal parser and forward kinematics (scipy rotations) written here, checked against gt.npz."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import simbench.cli as cli
from simbench.formats.export import H36M17, H36M17_NAMES
from simbench.formats.keypoint_formats import COCO17
from tracker.skeleton import SKELETONS

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from simbench.data import builtin_path
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    root = tmp_path_factory.mktemp("export")
    text = builtin_path("scenes", "ci-body").read_text()
    assert "duration_s = 1.6" in text
    (root / "short.toml").write_text(text.replace("duration_s = 1.6", "duration_s = 0.2"))   # 5 frames
    return generate(load_scene(root / "short.toml"), root / "seq", 2, progress=False)


def _gt(seq):
    return np.load(seq / "gt.npz", allow_pickle=False)


def test_h36m17_and_videopose3d_npz(seq, tmp_path):
    gt, names = _gt(seq), SKELETONS["body30"].joint_names
    assert cli.main(["export", str(seq), "--format", "h36m17", "--out", str(tmp_path / "h36m.npz")]) == 0
    with np.load(tmp_path / "h36m.npz", allow_pickle=False) as f:
        assert tuple(f["joint_names"]) == H36M17_NAMES and f["positions_3d_cam_mm"].shape == (len(gt["qpos"]), 17, 3)
        cam, world, uv = f["positions_3d_cam_mm"], f["positions_3d_world_mm"], f["positions_2d_px"]
    for k, (h36m, ours) in enumerate(H36M17):
        idx = [names.index(j) for j in ours]
        np.testing.assert_allclose(cam[:, k], gt["joints_cam"][:, idx].mean(axis=1) * 1000, atol=1e-9)
        np.testing.assert_allclose(world[:, k], gt["joints_world"][:, idx].mean(axis=1) * 1000, atol=1e-6)
    np.testing.assert_allclose(uv[:, 0], gt["joints_2d"][:, names.index("pelvis")], atol=1e-9)
    assert cli.main(["export", str(seq), "--format", "videopose3d", "--out", str(tmp_path / "vp.npz"),
                     "--subject", "S9", "--action", "Pivot"]) == 0
    with np.load(tmp_path / "vp.npz", allow_pickle=False) as f:
        # VideoPose3D's nested dicts, rebuilt from the flat keys as the README says.
        positions_3d = {}
        for key in f.files:
            if key.startswith("positions_3d/"):
                _, subject, action = key.split("/")
                positions_3d.setdefault(subject, {})[action] = f[key]
        np.testing.assert_allclose(positions_3d["S9"]["Pivot"], world / 1000, atol=1e-9)
        assert f["positions_2d/S9/Pivot/0"].shape == (len(gt["qpos"]), 17, 2)


def test_coco_keypoints_json(seq, tmp_path):
    gt, names = _gt(seq), SKELETONS["body30"].joint_names
    assert cli.main(["export", str(seq), "--format", "coco", "--out", str(tmp_path / "coco.json")]) == 0
    doc = json.loads((tmp_path / "coco.json").read_text())
    assert doc["categories"][0]["keypoints"] == list(COCO17.names)
    assert [im["id"] for im in doc["images"]] == list(range(len(gt["qpos"])))
    for ann in doc["annotations"]:
        t = ann["image_id"]
        kp = np.array(ann["keypoints"], float).reshape(17, 3)
        for coco, ours in (("left_wrist", "l_wrist"), ("right_ankle", "r_ankle"), ("left_hip", "l_hip")):
            i, j = COCO17.names.index(coco), names.index(ours)
            np.testing.assert_allclose(kp[i, :2], gt["joints_2d"][t, j], atol=1e-9)
            assert kp[i, 2] == (2 if gt["visible"][t, j] else 1)
        assert (kp[[COCO17.names.index(n) for n in ("nose", "left_eye", "right_ear")], 2] == 0).all()


def _parse_bvh(text):
    """Minimal independent BVH reader: joints (name, parent, offset, channels), end sites, frames."""
    tokens = text.split()
    assert tokens[0] == "HIERARCHY"
    joints, ends, stack, i = [], {}, [], 1
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            joints.append({"name": tokens[i + 1], "parent": stack[-1] if stack else None})
            i += 2
        elif tok == "End":
            ends[stack[-1]] = [float(v) for v in tokens[i + 4:i + 7]]   # End Site { OFFSET x y z }
            i += 8
        elif tok == "{":
            stack.append(joints[-1]["name"])
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            joints[-1]["offset"] = np.array([float(v) for v in tokens[i + 1:i + 4]])
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            joints[-1]["channels"] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            raise AssertionError(f"unexpected token {tok!r}")
    n_frames, dt = int(tokens[i + 2]), float(tokens[i + 5])
    frames = np.array(tokens[i + 6:], float).reshape(n_frames, -1)
    return joints, ends, frames, dt


def _bvh_fk(joints, ends, row):
    """World positions of every joint and end site of one frame (file units and axes)."""
    pos, rot, k = {}, {}, 0
    for j in joints:
        R, t = np.eye(3), np.zeros(3)
        for ch in j["channels"]:
            v = row[k]
            k += 1
            if ch.endswith("position"):
                t["XYZ".index(ch[0])] = v
            else:
                R = R @ Rotation.from_euler(ch[0].lower(), v, degrees=True).as_matrix()
        if j["parent"] is None:
            pos[j["name"]], rot[j["name"]] = j["offset"] + t, R
        else:
            p = j["parent"]
            pos[j["name"]] = pos[p] + rot[p] @ (j["offset"] + t)
            rot[j["name"]] = rot[p] @ R
    sites = {name: pos[name] + rot[name] @ np.array(off) for name, off in ends.items()}
    return pos, sites


def test_bvh_of_the_ground_truth_reproduces_its_joints(seq, tmp_path):
    gt, spec = _gt(seq), SKELETONS["body30"]
    assert cli.main(["export", str(seq), "--format", "bvh", "--out", str(tmp_path / "gt.bvh")]) == 0
    joints, ends, frames, dt = _parse_bvh((tmp_path / "gt.bvh").read_text())
    assert [j["name"] for j in joints] == [b.name for b in spec.bodies] and dt == pytest.approx(1 / 25)
    to_bvh = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], float) * 100.0   # z up, metres -> Y up, cm
    for t in range(len(frames)):
        pos, sites = _bvh_fk(joints, ends, frames[t])
        for j, kp in enumerate(spec.keypoints):
            got = pos[kp.body] if not any(kp.pos) else sites[kp.body]
            np.testing.assert_allclose(got, to_bvh @ gt["joints_world"][t, j], atol=1e-3)   # 10 micrometres


def test_a_track_exports_without_ground_truth(seq, tmp_path):
    """From a track (here the ground truth's angles as its one mode) on a folder without gt.npz."""
    import shutil

    from simbench.atomic import write_npz

    gt = _gt(seq)
    bare = tmp_path / "bare"
    shutil.copytree(seq, bare, ignore=shutil.ignore_patterns("gt.npz", "masks", "parts", "depth", "flow"))
    T, J = gt["joints_cam"].shape[:2]
    D = gt["qpos"].shape[1]
    write_npz(tmp_path / "t.npz", schema_version=np.int64(1), joints_cam=gt["joints_cam"], modes_x=gt["qpos"][:, None],
              modes_cov=np.tile(np.eye(D), (T, 1, 1, 1)), modes_w=np.ones((T, 1)), modes_joints_cam=gt["joints_cam"][:, None],
              cost=np.zeros((T, 1)), frame_time_s=np.ones(T), cost_evals=np.ones(T), variant=np.str_("toy"),
              config=np.str_("{}"))
    for fmt, name in (("coco", "t.json"), ("h36m17", "t_h36m.npz"), ("bvh", "t.bvh")):
        assert cli.main(["export", str(bare), "--track", str(tmp_path / "t.npz"), "--format", fmt,
                         "--out", str(tmp_path / name)]) == 0
    doc = json.loads((tmp_path / "t.json").read_text())
    kp = np.array(doc["annotations"][0]["keypoints"], float).reshape(17, 3)
    np.testing.assert_allclose(kp[COCO17.names.index("left_knee"), :2],
                               gt["joints_2d"][0, SKELETONS["body30"].joint_names.index("l_knee")], atol=1e-6)
    _, _, frames, _ = _parse_bvh((tmp_path / "t.bvh").read_text())
    assert frames.shape[0] == T
    assert cli.main(["export", str(bare), "--format", "coco", "--out", str(tmp_path / "x.json")]) == 2  # no gt.npz
