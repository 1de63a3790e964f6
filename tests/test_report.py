"""`simbench report`: tables agree with the job folders, plots are drawn (or skipped with a reason)."""

import csv
import json

import cv2
import numpy as np
import pytest

import simbench.cli as cli
from simbench.evaluation.evaluation import METRICS
from simbench.studies.report import write_report
from simbench.skeleton_drawing import skeleton_edges
from simbench.runner import run_suite
from test_runner import FAKES, load, write_suite
from tracker.skeleton import SKELETONS


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """results/toy/: scenes toy-arm (with frames) and toy-other (without), variants good/noisy/boom."""
    tmp = tmp_path_factory.mktemp("report")
    suite = load(write_suite(tmp, variants=("good", "noisy", "boom"), seeds=(0, 1), scenes=("toy-arm", "toy-other")))
    run_suite(suite, tmp / "results", sequences=tmp / "seqs", workers=2, fns=FAKES)
    frames = tmp / "seqs" / "toy-arm" / "seed-0" / "frames"
    frames.mkdir()
    for t in range(8):
        cv2.imwrite(str(frames / f"{t:06d}.png"), np.full((240, 320, 3), 40 + 20 * t, np.uint8))
    return tmp / "results" / "toy"


def test_skeleton_edges_form_the_tree():
    for name, spec in SKELETONS.items():
        edges = skeleton_edges(spec)
        assert len(edges) == len(spec.joint_names) - 1, name   # a spanning tree of the joints
        assert len({b for _, b in edges}) == len(edges)
    names = SKELETONS["body34"].joint_names
    named = {(names[a], names[b]) for a, b in skeleton_edges(SKELETONS["body34"])}
    assert {("pelvis", "spine"), ("spine", "l_shoulder"), ("l_ankle", "l_toe"), ("pelvis", "r_hip"),
            ("neck", "head_top")} <= named


def test_report_tables_and_plots(results, tmp_path, capsys):
    assert cli.main(["report", str(results), "--out", str(tmp_path / "rep")]) == 0
    printed = capsys.readouterr().out
    rep = tmp_path / "rep"

    rows = list(csv.DictReader((rep / "summary.csv").open()))
    assert len(rows) == 12 and set(METRICS) <= set(rows[0])
    doc = json.loads((results / "toy-arm/seed-1/noisy/metrics.json").read_text())
    row = next(r for r in rows if (r["scene"], r["seed"], r["variant"]) == ("toy-arm", "1", "noisy"))
    assert float(row["mpjpe_mm"]) == pytest.approx(doc["metrics"]["mpjpe_mm"])
    assert next(r for r in rows if r["variant"] == "boom")["status"] == "failed"

    md = (rep / "summary.md").read_text()
    noisy = [json.loads((results / f"toy-other/seed-{s}/noisy/metrics.json").read_text())["metrics"]["mpjpe_mm"]
             for s in (0, 1)]
    section = md.split("## mpjpe_mm\n")[1].split("## ")[0]
    noisy_line = next(l for l in section.splitlines() if l.startswith("| noisy |"))
    assert f"{np.mean(noisy):.4g} ± {np.std(noisy, ddof=1):.2g} (2)" in noisy_line.split("|")[3]
    assert "| good | 0 ± 0 (2) | 0 ± 0 (2) |" in section
    assert "| boom | n/a, 2 failed | n/a, 2 failed |" in section
    assert "toy-arm seed 0 boom: RuntimeError: tracker exploded on purpose" in md

    for name in ("error_toy-arm", "flips_toy-arm", "frames_toy-arm", "error_toy-other", "flips_toy-other"):
        img = cv2.imread(str(rep / "plots" / f"{name}.png"))
        assert img is not None and img.shape[0] > 100 and img.std() > 1, name
    assert not (rep / "plots" / "frames_toy-other.png").exists()
    assert "skipped frames_toy-other.png: no frames" in printed


def test_frame_strip_draws_the_track_over_the_frames(results, tmp_path):
    files = write_report(results, tmp_path / "rep")
    strip = cv2.imread(str(next(p for p in files.plots if p.name == "frames_toy-arm.png")))
    # The track's skeleton is drawn in orange (BGR ~ (14, 127, 255)) somewhere over the grey frames.
    orange = (np.abs(strip.astype(int) - [14, 127, 255]).sum(axis=-1) < 60)
    assert orange.sum() > 50
