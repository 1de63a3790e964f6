"""The variant registry: every built-in variant resolves; overrides apply; bad keys are InputErrors."""

import json

import numpy as np
import pytest

from tracker.errors import InputError
from tracker.search import ALGORITHMS
from tracker.variants import TABLES, VARIANTS_DIR, build_tracker, load_variant, read_toml, variant_names

PAPER_VARIANTS = {"gaussian-single", "robust-single", "robust-single-limits", "condensation", "apf", "mht", "ss",
                  "css-nolimits", "css-nosi", "css", "css-kj"}


def test_every_paper_variant_is_registered():
    assert PAPER_VARIANTS <= set(variant_names())


@pytest.mark.parametrize("name", variant_names())
def test_variant_loads_and_round_trips_to_json(name):
    v = load_variant(name)
    assert v.name == name and v.algorithm in ALGORITHMS
    assert isinstance(v.search, ALGORITHMS[v.algorithm][0])
    d = json.loads(v.to_json())
    assert set(d) == {"name", "description", "algorithm", "objective", "search", "dynamics", "budget"}
    # Every key written in the TOML is what the resolved config holds.
    for table, values in read_toml(VARIANTS_DIR / f"{name}.toml").items():
        if isinstance(values, dict):
            for key, value in values.items():
                assert d[table][key] == value, (table, key)


def _flat(v) -> dict:
    return {f"{table}.{key}": value for table in TABLES for key, value in v.to_dict()[table].items()}


# Each ablation (sections 6-7) changes one factor of its base variant: the keys named here and no other
# (a setting tuned in the base but not copied into the ablation would make the comparison unfair).
ABLATIONS = [
    ("css", "css-nolimits", {"objective.use_limits"}),
    ("css", "css-nosi", {"objective.use_interpenetration"}),
    ("css", "ss", {"search.proposal"}),
    ("css", "css-kj", {"search.kinematic_jumps"}),
    ("css", "css-fig6", {"search.mode_weights"}),
    ("robust-single", "gaussian-single", {"objective.potential"}),
    ("robust-single", "robust-single-limits", {"objective.use_limits"}),
]


@pytest.mark.parametrize("base, ablation, factor", ABLATIONS)
def test_ablations_differ_from_their_base_only_where_they_say(base, ablation, factor):
    a, b = _flat(load_variant(base)), _flat(load_variant(ablation))
    assert {k for k in a if a[k] != b[k]} == factor


def test_overrides_replace_single_keys():
    v = load_variant("css", {"search": {"scale": 4, "samples": 10}, "budget": {"evals_per_frame": 99}})
    assert v.search.scale == 4.0 and isinstance(v.search.scale, float)
    assert v.search.samples == 10 and v.budget.evals_per_frame == 99
    assert v.search.max_modes == load_variant("css").search.max_modes


@pytest.mark.parametrize("overrides, field, allowed", [
    ({"search": {"scael": 4.0}}, "search.scael", "one of samples"),
    ({"serch": {"scale": 4.0}}, "serch", "one of the tables"),
    ({"search": {"scale": "big"}}, "search.scale", "a number"),
    ({"search": {"samples": 2.5}}, "search.samples", "an integer"),
    ({"search": {"kinematic_jumps": 1}}, "search.kinematic_jumps", "true or false"),
    ({"search": {"proposal": "cauchy"}}, "search.proposal", "one of gaussian"),
    ({"search": {"scale": -1.0}}, "search.scale", "a value in"),
    ({"dynamics": {"model": "teleport"}}, "dynamics.model", "one of diffusion"),
    ({"objective": {"no_such_key": 1}}, "objective.no_such_key", "one of"),
])
def test_bad_overrides_are_input_errors(overrides, field, allowed):
    with pytest.raises(InputError) as err:
        load_variant("css", overrides, overrides_source="my.toml")
    assert err.value.source == "my.toml" and err.value.field == field
    assert allowed in err.value.allowed


@pytest.mark.parametrize("text, field, allowed", [
    ('algoritm = "css"\n', "algoritm", "one of description, algorithm, objective"),
    ('description = "d"\nalgorithm = "cs"\n', "algorithm", "one of "),
    ('algorithm = "css"\n', "description", "a one-line string"),
    ('description = "d"\nalgorithm = "css"\n[search]\nscale = -1.0\n', "search.scale", "a value in"),
    ('description = "d"\nalgorithm = "single"\n[search]\nscale = 8.0\n', "search.scale", "one of "),
    ('description = "d"\nalgorithm = "css"\nsearch = 3\n', "search", "a table of keys"),
])
def test_a_bad_variant_file_is_an_input_error_naming_file_and_key(tmp_path, monkeypatch, text, field, allowed):
    monkeypatch.setattr("tracker.variants.VARIANTS_DIR", tmp_path)
    (tmp_path / "mine.toml").write_text(text)
    with pytest.raises(InputError) as err:
        load_variant("mine")
    assert (err.value.source, err.value.field) == (str(tmp_path / "mine.toml"), field)
    assert allowed in err.value.allowed
    assert str(err.value) == f"{tmp_path / 'mine.toml'}: {field}: {err.value.allowed}"


def test_overrides_apply_after_the_file_and_are_checked_as_strictly():
    # An override may undo what the variant file sets, and is validated like the file.
    assert load_variant("css-nolimits", {"objective": {"use_limits": True}}).objective.use_limits
    with pytest.raises(InputError, match="my.toml: budget.evals_per_frame"):
        load_variant("css", {"budget": {"evals_per_frame": -5}}, overrides_source="my.toml")


def test_unknown_variant_lists_the_choices():
    with pytest.raises(InputError, match="css-kj"):
        load_variant("cs")


def test_override_file_syntax_error_names_the_file(tmp_path):
    bad = tmp_path / "o.toml"
    bad.write_text("[search\nscale = 3\n")
    with pytest.raises(InputError, match="o.toml: line 1: valid TOML"):
        read_toml(bad)


@pytest.mark.parametrize("name", variant_names())
def test_build_tracker_makes_the_algorithms_tracker(name):
    class Problem:
        dim, num_frames, fps = 2, 1, 25.0
        linear_dofs = np.zeros(2, bool)
        joint_names, limbs = ("a",), ()
        bounds = (np.full(2, -1.0), np.full(2, 1.0))

        def initial_state(self):
            from tracker.problem import InitialState
            return InitialState(np.zeros(2), 0.01 * np.eye(2))

    v = load_variant(name, {"budget": {"evals_per_frame": 20}})
    tracker = build_tracker(v, Problem(), np.random.default_rng(0))
    assert isinstance(tracker, ALGORITHMS[v.algorithm][1])
