"""docs/design.md stays true: the keys its file-contract tables list are the keys the code writes,
and every project file it names exists. (Its layer tables are checked by test_layering.py.)"""

import re
from pathlib import Path

import numpy as np

from simbench.sequence import GroundTruth, init_json, meta_json, write_ground_truth
from simbench.track_output import track_arrays
from test_track_cli import _frame
from tracker.search.base import StepStats, TrackResult
from tracker.variants import load_variant

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"


def documented_keys(heading: str) -> set[str]:
    """The first-column `key`s of the table under the design document's heading `heading`."""
    text = DESIGN.read_text(encoding="utf-8")
    match = re.search(rf"^#+ {re.escape(heading)}\n(.*?)(?=^#)", text, re.S | re.M)
    assert match, f"{DESIGN.name} has no section {heading!r}"
    return set(re.findall(r"^\| `(\w+)` \|", match.group(1), re.M))


def test_meta_and_init_json_keys_are_the_documented_ones():
    meta = meta_json(scene="s", seed=0, fps=25.0, num_frames=2, image_size=(4, 3), K=np.eye(3),
                     T_cam_world=np.eye(4), body_model="arm8", joint_names=("a",), dof_names=("q",),
                     limbs=(), renderer={}, version="0")
    assert set(meta) == documented_keys("meta.json")
    init = init_json(body_model="arm8", joint_names=("a",), joints_2d=np.zeros((1, 2)), click_noise_px=2.0)
    assert set(init) == documented_keys("init.json")


def test_gt_npz_keys_are_the_documented_ones(tmp_path):
    t, j, b, g = 2, 3, 2, 1
    gt = GroundTruth(np.zeros((t, 4)), np.zeros((t, j, 3)), np.zeros((t, j, 3)), np.zeros((t, j, 2)),
                     np.ones((t, j), bool), 1.7, np.ones(g), np.ones((b, 3)), ("q0", "q1", "q2", "q3"),
                     ("j0", "j1", "j2"), ("b0", "b1"), ("g0",))
    write_ground_truth(tmp_path, gt)
    with np.load(tmp_path / "gt.npz", allow_pickle=False) as f:
        assert set(f.files) == documented_keys("gt.npz")


def test_track_npz_keys_are_the_documented_ones():
    frames = (_frame(0, 1), _frame(1, 2))
    stats = tuple(StepStats(t, f.modes.size, 1, 1, 1, 0.1) for t, f in enumerate(frames))
    assert set(track_arrays(TrackResult(frames, stats), load_variant("css"))) == documented_keys("track.npz")


def test_every_file_the_design_document_names_exists():
    # Paths with placeholders (<suite>, *.toml) are patterns, not files.
    text = DESIGN.read_text(encoding="utf-8")
    named = set(re.findall(r"\b(?:tracker|simbench|tests|docs|scripts|results)/[\w./-]*\w\.(?:py|toml|md|json)\b",
                           text))
    assert named, "the pattern finds no paths"
    assert sorted(p for p in named if not (ROOT / p).is_file()) == []
