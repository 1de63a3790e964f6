"""Scene specs: every built-in scene validates; each bad scene file gets its one-line error."""

from __future__ import annotations

import math

import pytest

from simbench.cli import main
from simbench.generation.scene import load_scene_file, rest_keypoints_world, view_problem
from tracker.tomlfile import parse_toml
from simbench.generation.scenes import load_scene, scene_names, scene_summary
from tracker.errors import InputError

BASE = """\
description = "test scene"

[sequence]
fps = 25
duration_s = 1.0
image_size = [320, 240]

[camera]
fovy_deg = 45
position = [3.0, -0.4, 1.2]
look_at = [0.0, 0.0, 0.95]

[subject]
model = "body30"
texture = "stripes"

[[motion]]
name = "pivot"
start_s = 0.0
duration_s = 1.0
params = { amplitude = 0.8 }

[clutter]
background = "coffee"
props = 2
"""


def _edit(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


# (file text, expected error after "<file>: ")
BAD = [
    ("[sequence\nfps = 25\n", "line 1: valid TOML (Expected ']' at the end of a table declaration)"),
    (_edit("fps = 25", "fps = 25\nfps = 30"), "line 5: valid TOML (Cannot overwrite a value)"),
    (_edit("fps = 25", 'fps = "25"'), "sequence.fps: a number, got '25'"),
    (_edit("fps = 25", "fps = -25"), "sequence.fps: a number in (0, 1000], got -25"),
    (_edit("fps = 25", "fps = 0"), "sequence.fps: a number in (0, 1000], got 0"),
    (_edit("image_size = [320, 240]", "image_size = [0, 240]"),
     "sequence.image_size: [W, H] with each side in [16, 4096] pixels, got [0, 240]"),
    (_edit("image_size = [320, 240]", "image_size = [320]"), "sequence.image_size: [W, H] with two integers, got [320]"),
    (_edit("duration_s = 1.0\n", "duration_s = 1.0\nframes = 3\n"),
     "sequence.frames: unknown key; allowed keys are duration_s, fps, image_size"),
    (_edit("[clutter]", "[clutterr]"),
     "clutterr: unknown section; allowed are description, sequence, camera, subject, motion, clutter, "
     "lighting, render, noise, init, outputs, physics"),
    (BASE.replace("[sequence]\nfps = 25\nduration_s = 1.0\nimage_size = [320, 240]\n", ""),
     "sequence: required section is missing"),
    (_edit("fovy_deg = 45", "fovy_deg = 45\nfx = 300.0\nfy = 300.0\ncx = 160.0\ncy = 120.0"),
     "camera.fovy_deg: either fovy_deg or fx/fy/cx/cy, not both"),
    (_edit("fovy_deg = 45", "fx = 300.0\nfy = 300.0"), "camera.cx: fx, fy, cx and cy together (or fovy_deg alone)"),
    (_edit("fovy_deg = 45", "fovy_deg = 500"), "camera.fovy_deg: a number in [5, 150], got 500"),
    # Camera behind the subject: it sits in front of the subject but looks away from it.
    (_edit("look_at = [0.0, 0.0, 0.95]", "look_at = [6.0, -0.8, 1.2]"),
     "camera.position: the subject is behind the camera or closer than znear; place the camera in front of the subject"),
    # Subject not in view: the camera looks far to the side.
    (_edit("look_at = [0.0, 0.0, 0.95]", "look_at = [0.0, 3.0, 0.95]"),
     "camera.position: the whole subject in view (18 joints fall outside the 320x240 image)"),
    (_edit("look_at = [0.0, 0.0, 0.95]", "look_at = [3.0, -0.4, 0.0]"),
     "camera.look_at: a point not straight above or below the camera (image 'up' is world z)"),
    (_edit('model = "body30"', 'model = "body40"'), "subject.model: one of body34, body30, arm8, got 'body40'"),
    (_edit('texture = "stripes"', 'texture = "polka"'), "subject.texture: one of plain, stripes, loose-plaid, got 'polka'"),
    (_edit('texture = "stripes"', 'texture = "stripes"\nlength_variation = 0.2'),
     "subject.length_variation: a number in [0, 0.1], got 0.2"),
    (_edit('texture = "stripes"', 'texture = "stripes"\nstature_range = [1.2, 1.8]'),
     "subject.stature_range: 2 numbers in [1.575, 1.925], got [1.2, 1.8]"),
    (_edit('texture = "stripes"', 'texture = "stripes"\nloose_clothing = true'),
     "subject.loose_clothing: a number, got True"),
    (_edit('name = "pivot"', 'name = "moonwalk"'),
     "motion[0].name: one of arm_bend_rotate, kick, pivot, reach, squat, stand, turn, walk_in_place, wave, got 'moonwalk'"),
    # A joint range beyond the model's: the pivot amplitude is capped by the primitive's ParamSpec.
    (_edit("amplitude = 0.8", "amplitude = 3.0"), "motion[0].params.amplitude: a number in [0.1, 1.6] rad, got 3.0"),
    (_edit("amplitude = 0.8", "elbow = 1.0"),
     "motion[0].params.elbow: unknown parameter of 'pivot'; allowed: amplitude, rate_hz"),
    (_edit("start_s = 0.0\nduration_s = 1.0", "start_s = 0.5\nduration_s = 1.0"),
     "motion[0].duration_s: a segment ending by sequence.duration_s (1 s), got 1.0"),
    (_edit('background = "coffee"', 'background = "mars"'), None),  # allowed list is long: checked by prefix
    (_edit("props = 2", "props = 2.5"), "clutter.props: an integer in [0, 24], got 2.5"),
    (BASE + "\n[noise]\nsigma = -1\n", "noise.sigma: a number in [0, 50], got -1"),
    (BASE + "\n[outputs]\nmasks = 1\n", "outputs.masks: true or false, got 1"),
]


@pytest.mark.parametrize("text,expected", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_scene_gives_one_line_error(tmp_path, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_scene_file(path)
    msg = str(info.value)
    assert "\n" not in msg
    if expected is None:
        assert msg.startswith(f"{path}: clutter.background: one of collage, procedural, black, astronaut")
        assert msg.endswith("got 'mars'")
    else:
        assert msg == f"{path}: {expected}"


def test_arm8_primitives_and_sides_are_checked(tmp_path):
    arm = BASE.replace('model = "body30"', 'model = "arm8"').replace(
        "look_at = [0.0, 0.0, 0.95]", "look_at = [0.0, -0.2, 1.2]").replace("position = [3.0, -0.4, 1.2]", "position = [2.2, -0.4, 1.3]")
    path = tmp_path / "arm.toml"
    path.write_text(arm)
    with pytest.raises(InputError, match=r"motion\[0\]\.name: a primitive for arm8 \('pivot' supports body34, body30\)"):
        load_scene_file(path)
    path.write_text(arm.replace('name = "pivot"', 'name = "wave"').replace("amplitude = 0.8", 'arm = "left"'))
    with pytest.raises(InputError, match=r"motion\[0\]\.params\.arm: a side that arm8 has, got 'left'"):
        load_scene_file(path)
    path.write_text(arm.replace('texture = "stripes"', 'texture = "stripes"\nfacing_deg = 30'))
    with pytest.raises(InputError, match=r"subject\.facing_deg: 0 for arm8 \(its torso is fixed, facing \+x\), got 30"):
        load_scene_file(path)


def test_good_base_scene_parses_into_typed_spec(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(BASE)
    s = load_scene_file(path)
    assert s.name == "good" and s.sequence.num_frames == 25 and s.sequence.image_size == (320, 240)
    assert s.motion[0].params == {"amplitude": 0.8, "rate_hz": 0.4}   # defaults filled in by the primitive
    assert s.clutter.floor == "checker" and s.lighting.shadows is False and s.render.multisample is False
    K = s.camera.K(s.sequence.image_size)
    assert K[0, 0] == pytest.approx(120 / math.tan(math.radians(22.5)))


@pytest.mark.parametrize("name", scene_names())
def test_builtin_scenes_validate(name):
    s = load_scene(name)
    assert s.name == name and s.description
    K = s.camera.K(s.sequence.image_size)
    for stature in s.subject.stature_range:
        assert view_problem(K, s.camera.T_cam_world(), s.sequence.image_size,
                            rest_keypoints_world(s.subject, stature), s.camera.znear) is None


def test_builtin_scene_set_matches_the_paper_sequences():
    specs = {n: load_scene(n) for n in scene_names()}
    assert {"arm-clutter", "body-pivot-clutter", "body-complex-dark", "ci-arm", "ci-body"} <= set(specs)
    arm, pivot, dark = specs["arm-clutter"], specs["body-pivot-clutter"], specs["body-complex-dark"]
    assert (arm.sequence.duration_s, arm.sequence.fps, arm.subject.model) == (8.0, 25, "arm8")
    assert (pivot.sequence.duration_s, pivot.sequence.fps, pivot.sequence.image_size) == (3.5, 25, (640, 480))
    assert pivot.subject.model in ("body34", "body30") and pivot.subject.texture == "loose-plaid"
    assert (dark.sequence.duration_s, dark.sequence.fps, dark.subject.model, dark.clutter.background) == (4.0, 50, "body34", "black")
    for n in ("arm-clutter", "body-pivot-clutter", "ci-arm", "ci-body"):
        assert specs[n].clutter.background != "black" and specs[n].clutter.props > 0
    for n in ("ci-arm", "ci-body"):
        assert specs[n].sequence.num_frames == 40 and specs[n].sequence.image_size == (320, 240)


def test_load_scene_unknown_name_and_toml_syntax_line():
    with pytest.raises(InputError, match="no-such-scene: scene: a built-in scene"):
        load_scene("no-such-scene")
    with pytest.raises(InputError, match=r"x\.toml: line 2: valid TOML"):
        parse_toml("a = 1\nb = = 2\n", "x.toml")


def test_cli_bad_scene_exits_2_with_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(_edit("fps = 25", "fps = -1"))
    assert main(["generate", str(path), "--out", str(tmp_path / "out"), "--seed", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"simbench: error: {path}: sequence.fps: a number in (0, 1000], got -1"]
    assert not (tmp_path / "out").exists()


def test_cli_list_shows_every_builtin_scene(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [l.split()[0] for l in lines] == list(scene_names())
    assert all("frames" in l for l in lines)


def test_scene_summary_reads_what_load_scene_reads():
    # `simbench list` shows summaries (no numeric stack): they must say what the full scene says.
    for name in scene_names():
        full, summary = load_scene(name), scene_summary(name)
        assert (summary.name, summary.description, summary.model, summary.sequence) == \
            (full.name, full.description, full.subject.model, full.sequence)
    with pytest.raises(InputError, match="no-such-scene.toml: file: an existing scene .toml file"):
        scene_summary("no-such-scene")
