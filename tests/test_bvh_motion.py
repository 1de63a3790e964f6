"""Motion capture as a motion source: a [[motion]] of kind "bvh" retargeted onto the body model.

The shipped clip scenes/motions/ci-body-pivot.bvh is `simbench export --format bvh` of the
built-in scene ci-body at seed 0, so retargeting it must give back that sequence's joint angles,
and the example scene bvh-pivot (that clip on ci-body's set-up) must plan ci-body's very motion.
"""

from __future__ import annotations

import numpy as np
import pytest

from simbench.formats.bvh import bvh_text, read_bvh
from simbench.data import builtin_path, data_dir
from simbench.generation.generate import plan_sequence
from simbench.generation.motions.bvh_source import clamp_summary, load_clip, retarget
from simbench.generation.scenes import load_scene
from tracker.errors import InputError
from tracker.skeleton import SKELETONS, Proportions

CLIP = data_dir("scenes") / "motions" / "ci-body-pivot.bvh"
BODY30 = SKELETONS["body30"]
ROOT_POS = ("root_tx", "root_ty", "root_tz")


@pytest.fixture(scope="module")
def ci_body_qpos():
    return plan_sequence(load_scene("ci-body"), 0).qpos


def test_the_shipped_clip_retargets_to_the_motion_it_was_exported_from(ci_body_qpos):
    clip = retarget(read_bvh(CLIP), BODY30, None)
    angles = [i for i, n in enumerate(BODY30.dof_names) if n not in ROOT_POS]
    np.testing.assert_allclose(clip.q[:, angles], ci_body_qpos[:, angles], atol=1e-6)
    assert clip.clamped_frames == 0 and clip.fps == pytest.approx(25.0)
    # The root path is scaled by the standard pelvis height over the file subject's: one ratio.
    z = ci_body_qpos[:, BODY30.dof_names.index("root_tz")]
    ratio = clip.q[:, BODY30.dof_names.index("root_tz")] / z
    assert np.ptp(ratio) < 1e-6 and 0.8 < ratio[0] < 1.2


def test_the_example_scene_plans_the_motion_of_the_scene_it_came_from(ci_body_qpos):
    planned = plan_sequence(load_scene("bvh-pivot"), 0).qpos
    np.testing.assert_allclose(planned, ci_body_qpos, atol=1e-6)


def _scene(tmp_path, motion: str, fps: int = 25) -> str:
    text = builtin_path("scenes", "ci-body").read_text()
    start, end = text.index("[[motion]]"), text.index("[clutter]")
    text = text[:start] + motion + "\n" + text[end:]
    text = text.replace("fps = 25", f"fps = {fps}").replace("duration_s = 1.6", "duration_s = 0.8")
    path = tmp_path / "scene.toml"
    path.write_text(text)
    (tmp_path / "clips").mkdir(exist_ok=True)
    (tmp_path / "clips" / "pivot.bvh").write_text(CLIP.read_text())
    return path


def test_frame_range_and_source_rate_are_resampled_to_the_scene(tmp_path):
    path = _scene(tmp_path, '[[motion]]\nkind = "bvh"\nfile = "clips/pivot.bvh"\nframes = [10, 30]\n', fps=50)
    scene = load_scene(path)
    assert scene.motion[0].duration_s == pytest.approx(19 / 25)   # 20 source frames at 25 fps
    planned = plan_sequence(scene, 0).qpos
    clip, first, last = load_clip(scene.motion[0].params, "body30")
    elbow = BODY30.dof_names.index("l_elbow")
    np.testing.assert_allclose(planned[0:38:2, elbow], clip.q[first:last - 1, elbow], atol=1e-9)
    mid = 0.5 * (clip.q[first:last - 1, elbow] + clip.q[first + 1:last, elbow])
    np.testing.assert_allclose(planned[1:38:2, elbow], mid, atol=1e-9)   # linear between source frames


def test_cmu_names_and_a_custom_table_drive_the_bodies_they_map(tmp_path):
    text = CLIP.read_text()
    cmu = {"pelvis": "Hips", "torso": "Spine1", "head": "Head", "l_upper_arm": "LeftArm", "l_forearm": "LeftForeArm",
           "l_thigh": "LeftUpLeg", "l_shin": "LeftLeg", "r_thigh": "RightUpLeg", "r_shin": "RightLeg"}
    for ours, theirs in cmu.items():
        text = text.replace(f"JOINT {ours}\n", f"JOINT {theirs}\n").replace(f"ROOT {ours}\n", f"ROOT {theirs}\n")
    (tmp_path / "cmu.bvh").write_text(text)
    motion = read_bvh(tmp_path / "cmu.bvh")
    ref = retarget(read_bvh(CLIP), BODY30, None)
    got = retarget(motion, BODY30, {"Hips": "pelvis", "LeftUpLeg": "l_thigh", "LeftLeg": "l_shin"})
    assert set(got.driven) == {"root_tx", "root_ty", "root_tz", "root_rz", "root_ry", "root_rx", "l_hip_flex",
                               "l_hip_abd", "l_hip_rot", "l_knee"}
    from simbench.generation.motions.bvh_source import JOINT_MAPS
    preset = retarget(motion, BODY30, JOINT_MAPS["cmu"])
    for n in ("l_knee", "l_hip_flex", "r_knee", "l_elbow", "neck_flex", "spine_twist", "root_rz"):
        i = BODY30.dof_names.index(n)
        np.testing.assert_allclose(preset.q[:, i], ref.q[:, i], atol=1e-6, err_msg=n)


def test_a_t_pose_file_is_aligned_to_the_arms_down_rest(tmp_path):
    """A file whose rest pose holds the left arm out sideways: channels at zero mean abducted 90
    degrees, the upper arm turned 90 degrees down about the forward axis means hanging."""
    from simbench.formats.bvh import FROM_MODEL
    from tracker.skeleton import body_geometry

    geo = body_geometry(BODY30, Proportions())
    to_shoulder = (geo["torso"].pos + geo["l_clavicle"].pos + geo["l_upper_arm"].pos) * 100
    s = " ".join(f"{v:.6f}" for v in FROM_MODEL @ to_shoulder)
    (tmp_path / "t.bvh").write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f" JOINT LeftArm\n {{\n  OFFSET {s}\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "  JOINT LeftForeArm\n  {\n   OFFSET 30 0 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "   End Site\n   {\n    OFFSET 25 0 0\n   }\n  }\n }\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.04\n"
        "0 90 0 0 0 0 0 0 0 0 0 0\n0 90 0 0 0 0 -90 0 0 0 0 0\n")
    clip = retarget(read_bvh(tmp_path / "t.bvh"), BODY30, {"Hips": "pelvis", "LeftArm": "l_upper_arm",
                                                         "LeftForeArm": "l_forearm"})
    abd, flex = (BODY30.dof_names.index(n) for n in ("l_shoulder_abd", "l_shoulder_flex"))
    assert clip.q[0, abd] == pytest.approx(np.pi / 2, abs=1e-6) and clip.q[0, flex] == pytest.approx(0, abs=1e-6)
    # Hanging: 0 rad, held the joint-limit margin inside the range only if the range demanded it.
    assert abs(clip.q[1, abd]) < 1e-6 and abs(clip.q[1, flex]) < 1e-6


def test_angles_past_the_limits_are_clamped_and_counted(tmp_path):
    q = plan_sequence(load_scene("ci-body"), 0).qpos.copy()
    knee = BODY30.dof_names.index("l_knee")
    q[:5, knee] = -0.5                                  # hyperextended: the knee's range starts at 0
    (tmp_path / "bent.bvh").write_text(bvh_text(BODY30, Proportions(), q, 25.0))
    clip = retarget(read_bvh(tmp_path / "bent.bvh"), BODY30, None)
    assert clip.clamped_frames == 5 and dict(clip.clamped_by_dof) == {"l_knee": 5}
    assert clip.q[:5, knee] == pytest.approx(0.03)      # the limit, less the compositor's margin
    params = {"file": str(tmp_path / "bent.bvh"), "joint_map": "simbench", "frames": (0, 40), "source_fps": None,
              "root": "in_place"}
    assert "5 of 40 frames clamped to the joint limits (l_knee 5)" in clamp_summary(params, "body30")


@pytest.mark.parametrize("motion, message", [
    ('kind = "bvh"\nfile = "clips/nope.bvh"', "motion[0].file: an existing BVH file"),
    ('kind = "bvh"\nfile = "clips/pivot.bvh"\njoint_map = "mixamo"', "motion[0].joint_map: one of simbench, cmu"),
    ('kind = "bvh"\nfile = "clips/pivot.bvh"\njoint_map = { pelvis = "hips" }', "motion[0].joint_map.pelvis: a body of body30"),
    ('kind = "bvh"\nfile = "clips/pivot.bvh"\nframes = [0, 400]', "motion[0].frames: [first, last) source frame indices"),
    ('kind = "bvh"\nfile = "clips/pivot.bvh"\nroot = "float"', "motion[0].root: one of in_place, keep"),
    ('kind = "fbx"\nfile = "clips/pivot.bvh"', "motion[0].kind: 'primitive' (the default) or 'bvh'"),
])
def test_bad_bvh_motions_are_one_clear_error(tmp_path, motion, message):
    path = _scene(tmp_path, "[[motion]]\n" + motion + "\n")
    with pytest.raises(InputError) as err:
        load_scene(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_keep_follows_the_files_root_path(tmp_path):
    text = CLIP.read_text()
    head, motion = text.split("Frame Time: 0.04000000\n")
    rows = [[float(v) for v in line.split()] for line in motion.strip().splitlines()]
    for k, row in enumerate(rows):   # walk 1 cm per frame along the file's Z (the subject's forward, x)
        row[0] += k
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "walk.bvh").write_text(head + "Frame Time: 0.04000000\n"
                                                  + "\n".join(" ".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    tx = []
    for name in ("walk", "pivot"):
        path = _scene(tmp_path, f'[[motion]]\nkind = "bvh"\nfile = "clips/{name}.bvh"\nroot = "keep"\n')
        tx.append(plan_sequence(load_scene(path), 0).qpos[:, BODY30.dof_names.index("root_tx")])
    steps = np.diff(tx[0] - tx[1])   # the walk's extra path: 1 cm per frame of the file, scaled
    assert np.ptp(steps) < 1e-6 and 0.008 < steps[0] < 0.012
    in_place = plan_sequence(load_scene(_scene(tmp_path, '[[motion]]\nkind = "bvh"\nfile = "clips/walk.bvh"\n')), 0)
    assert np.ptp(in_place.qpos[:, BODY30.dof_names.index("root_tx")]) < 0.05   # the feet hold it in place
