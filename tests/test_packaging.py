"""Package data and where commands write: built-in scenes, suites and gates resolve by name from
the package (importlib.resources), and benchmark tables go under the working directory."""

from __future__ import annotations

import types
from pathlib import Path

import pytest

import simbench
import simbench.cli as cli
from simbench.data import KINDS, builtin_names, builtin_path, data_dir, resolve
from tracker.errors import InputError


def test_builtin_data_lives_inside_the_package():
    package = Path(simbench.__file__).parent
    for kind in KINDS:
        assert data_dir(kind).is_relative_to(package)
        assert builtin_names(kind), kind
    assert {"ci-arm", "ci-body"} <= set(builtin_names("scenes"))
    assert {"ci", "demo", "paper"} <= set(builtin_names("suites"))
    assert builtin_names("gates") == ("ci",)


def test_resolve_takes_a_name_or_a_path_and_names_the_choices(tmp_path):
    assert resolve("suites", "ci", "suite") == builtin_path("suites", "ci")
    own = tmp_path / "mine.toml"
    assert resolve("gates", own, "--gates") == own      # a .toml path, even before it exists
    with pytest.raises(InputError) as err:
        resolve("gates", "nope", "--gates")
    assert err.value.field == "--gates" and "ci" in err.value.allowed


def test_bench_writes_under_the_working_directory(tmp_path, monkeypatch):
    target = types.SimpleNamespace(DESCRIPTION="fake", RESULTS_FILE="results/fake.md",
                                   run=lambda repeats: f"| repeats | {repeats} |\n")
    monkeypatch.setattr("simbench.benchmarks.load_target", lambda name: target)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["bench", "generate", "--repeats", "2"]) == 0
    assert (tmp_path / "results" / "fake.md").read_text() == "| repeats | 2 |\n"
