"""Suites that list scene files (relative to the suite file) beside built-in scene names: the file's
scene is keyed by its name and its spec's hash, so an edited file gets new results, never the old."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from simbench.atomic import staging_dir
from simbench.data import builtin_path
from simbench.runner import JobFns, Outcome, run_suite
from simbench.generation.spec_hash import real_scene_hash
from simbench.suite import load_suite
from test_evaluation import make_sequence
from test_runner import fake_track
from tracker.errors import InputError


def name_generate(scene: str, out_dir: Path, seed: int) -> None:
    """A fake generator that names the sequence as the real one does (a file's scene: its stem)."""
    with staging_dir(out_dir) as tmp:
        make_sequence(tmp, T=8, seed=seed, scene=Path(scene).stem if scene.endswith(".toml") else scene)


FNS = JobFns(generate=name_generate, track=fake_track, scene_hash=real_scene_hash)


def _suite(tmp_path: Path, scenes: list[str]) -> Path:
    (tmp_path / "suites" / "scenes").mkdir(parents=True, exist_ok=True)
    (tmp_path / "suites" / "scenes" / "mine.toml").write_text(builtin_path("scenes", "ci-arm").read_text())
    path = tmp_path / "suites" / "own.toml"
    path.write_text(f'schema_version = 1\nscenes = {json.dumps(scenes)}\nseeds = [0]\nvariants = ["good"]\n')
    return path


def _load(path):
    return load_suite(path, variants=("good",), check_overrides=lambda v, o: None)


def test_a_scene_file_is_named_by_its_stem_and_keyed_by_its_spec(tmp_path):
    suite = _load(_suite(tmp_path, ["ci-arm", "scenes/mine.toml"]))
    assert suite.scenes == ("ci-arm", "mine")
    builtin, own = suite.jobs()
    scene_file = tmp_path / "suites" / "scenes" / "mine.toml"
    assert builtin.key == "ci-arm/seed-0/good" and builtin.scene_ref == "ci-arm"
    assert own.source == str(scene_file.resolve()) and own.spec_hash == real_scene_hash(str(scene_file))
    assert own.key == f"mine@{own.spec_hash[:12]}/seed-0/good"


def test_an_edited_scene_file_gets_new_results(tmp_path):
    path = _suite(tmp_path, ["scenes/mine.toml"])
    first = run_suite(_load(path), tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FNS)
    again = run_suite(_load(path), tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FNS)
    assert [r.outcome for r in first.results] == [Outcome.DONE] and [r.outcome for r in again.results] == [Outcome.SKIPPED]
    scene_file = tmp_path / "suites" / "scenes" / "mine.toml"
    scene_file.write_text(scene_file.read_text().replace("fps = 25", "fps = 30"))
    edited = run_suite(_load(path), tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FNS)
    assert [r.outcome for r in edited.results] == [Outcome.DONE]
    keys = sorted(p.name for p in (tmp_path / "results" / "own").iterdir() if p.is_dir())
    assert len(keys) == 2 and all(k.startswith("mine@") for k in keys)
    record = json.loads((tmp_path / "results" / "own" / edited.results[0].job.key / "job.json").read_text())
    assert record["scene"] == "mine" and record["scene_file"] == str(scene_file.resolve())


@pytest.mark.parametrize("scenes, message", [
    (["scenes/nope.toml"], "scenes: scene files that load; scenes/nope.toml"),
    (["scenes/mine.toml", "scenes/../scenes/mine.toml"], "scenes: scene files with different names"),
    (["mine"], "scenes: one of"),
])
def test_bad_scene_entries_name_the_suite_file(tmp_path, scenes, message):
    path = _suite(tmp_path, scenes)
    with pytest.raises(InputError) as err:
        _load(path)
    assert str(path) in str(err.value) and message in str(err.value)
