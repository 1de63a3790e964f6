"""simbench.layout: the one place that builds and parses <scene>/seed-<n>/<variant>."""

from pathlib import Path

import pytest

from simbench.layout import (FlipPlace, JobPlace, flip_dir, flip_files, job_files, job_key, parse_job_dir, penetration_path, scene_key,
                             sequence_dir, sequence_ready, staging_levels)
from simbench.suite import Job


def test_job_paths_are_built_and_parsed_back(tmp_path):
    assert scene_key("ci-arm") == "ci-arm"
    assert scene_key("mine", "0123456789abcdef" * 4) == "mine@0123456789ab"
    key = job_key("mine@0123456789ab", 3, "css+oracle-flow")
    assert key == "mine@0123456789ab/seed-3/css+oracle-flow"
    assert parse_job_dir(tmp_path, tmp_path / key) == JobPlace("mine@0123456789ab", 3, "css+oracle-flow")
    assert Job("mine", 3, "css", "/x/mine.toml", "0123456789abcdef").key == "mine@0123456789ab/seed-3/css"
    assert sequence_dir(tmp_path, "ci-arm", 2) == tmp_path / "ci-arm" / "seed-2"
    assert flip_dir(tmp_path, "arm-clutter", 1, "css", 40) == (
        tmp_path / "claims/flip-injection/arm-clutter/seed-1/css/frame-40")
    assert penetration_path(tmp_path, "arm-clutter", 1, "css.v2") == (
        tmp_path / "claims/interpenetration/arm-clutter/seed-1/css.v2.json")


@pytest.mark.parametrize("rel", ["a/seed-1", "a/seed-1/css/extra", "a/run-1/css", "a/seed-x/css"])
def test_parse_refuses_what_is_not_a_job_path(tmp_path, rel):
    with pytest.raises(ValueError):
        parse_job_dir(tmp_path, tmp_path / rel)


def test_job_files_skip_hidden_folders_and_staging_levels_reach_them(tmp_path):
    for rel in ("b/seed-0/css", "a/seed-1/ss", "a/seed-1/.ss.12.partial", ".a.old/seed-1/ss", "a/other/ss"):
        (tmp_path / rel).mkdir(parents=True)
        (tmp_path / rel / "job.json").write_text("{}")
    assert [p.relative_to(tmp_path).as_posix() for p in job_files(tmp_path, "job.json")] == [
        "a/seed-1/ss/job.json", "b/seed-0/css/job.json"]
    found = {p.relative_to(tmp_path).as_posix() for level in staging_levels() for p in tmp_path.glob(level + ".*")}
    assert found == {".a.old", "a/seed-1/.ss.12.partial"}


def test_sequence_ready_needs_meta_and_ground_truth(tmp_path):
    assert not sequence_ready(tmp_path)
    (tmp_path / "meta.json").write_text("{}")
    assert not sequence_ready(tmp_path)
    (tmp_path / "gt.npz").write_bytes(b"")
    assert sequence_ready(tmp_path)


def test_flip_trial_folders_are_found_and_parsed_back_with_their_frame(tmp_path):
    made = [flip_dir(tmp_path, "arm-clutter", 1, "css", 40), flip_dir(tmp_path, "arm-clutter", 1, "css", 0),
            flip_dir(tmp_path, "body@0123456789ab", 0, "css-kj", 7)]
    ignored = [tmp_path / "claims/flip-injection/arm-clutter/seed-1/css/.frame-3.1.partial",  # staging
               tmp_path / "claims/flip-injection/arm-clutter/seed-1/css/frame-x",
               tmp_path / "claims/flip-injection/arm-clutter/seed-x/css/frame-3",
               tmp_path / "claims/flip-injection/arm-clutter/seed-1/css"]  # the pre-frame layout
    for d in made + ignored:
        d.mkdir(parents=True, exist_ok=True)
        (d / "flip_trial.json").write_text("{}")
    found = list(flip_files(tmp_path, "flip_trial.json"))
    assert [p for _, p in found] == sorted(d / "flip_trial.json" for d in made)
    assert {place for place, _ in found} == {FlipPlace(JobPlace("arm-clutter", 1, "css"), 40),
                                             FlipPlace(JobPlace("arm-clutter", 1, "css"), 0),
                                             FlipPlace(JobPlace("body@0123456789ab", 0, "css-kj"), 7)}
