"""The variant registry: every built-in variant resolves; overrides apply; bad keys are InputErrors."""

import json

import numpy as np
import pytest

from tracker.errors import InputError
from tracker.search import ALGORITHMS
from tracker.variants import VARIANTS_DIR, build_tracker, load_variant, read_toml, variant_names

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


def test_ablations_differ_from_css_only_where_they_say():
    css = load_variant("css")
    assert css.objective.use_limits and css.objective.use_interpenetration
    assert css.search.scale == 8.0 and css.search.proposal == "gaussian" and not css.search.kinematic_jumps
    assert not load_variant("css-nolimits").objective.use_limits
    assert not load_variant("css-nosi").objective.use_interpenetration
    assert load_variant("ss").search.proposal == "spherical"
    assert load_variant("css-kj").search.kinematic_jumps
    assert load_variant("gaussian-single").objective.potential == "gaussian"
    assert load_variant("mht").dynamics.model == "constant_velocity"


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
