"""tracker.settings: every settings dataclass checks its values once, at construction."""

import dataclasses
import math

import pytest

from tracker.errors import InputError
from tracker.objective import ObjectiveConfig
from tracker.search.base import BudgetConfig
from tracker.search.css import CSSConfig
from tracker.settings import Settings, check_value, setting


@dataclasses.dataclass(frozen=True)
class _Toy(Settings):
    rate: float = setting(1.0, "a rate", min=0.0, max=2.0)
    count: int = setting(3, "a count", min=1)
    mode: str = setting("a", "a mode", choices=("a", "b"))
    on: bool = setting(True, "a switch")


def test_an_int_for_a_float_field_becomes_that_float():
    toy = _Toy(rate=1)
    assert toy.rate == 1.0 and isinstance(toy.rate, float)
    assert isinstance(CSSConfig(scale=4).scale, float)


@pytest.mark.parametrize("kwargs, field, allowed", [
    ({"rate": 2.5}, "rate", "a value in [0.0, 2.0]"),
    ({"rate": math.nan}, "rate", "a value in"),
    ({"rate": "fast"}, "rate", "a number"),
    ({"rate": True}, "rate", "a number"),
    ({"count": 0}, "count", "a value in [1, inf]"),
    ({"count": 2.0}, "count", "an integer"),
    ({"count": False}, "count", "an integer"),
    ({"mode": "c"}, "mode", "one of a, b"),
    ({"on": 1}, "on", "true or false"),
])
def test_bad_values_are_input_errors_naming_the_field(kwargs, field, allowed):
    with pytest.raises(InputError) as err:
        _Toy(**kwargs)
    assert err.value.field == field and allowed in err.value.allowed


def test_replace_is_checked_too():
    with pytest.raises(InputError, match="sigma"):
        dataclasses.replace(ObjectiveConfig(), sigma=-1.0)
    with pytest.raises(InputError, match="evals_per_frame"):
        BudgetConfig(evals_per_frame=0)


def test_check_value_turns_a_list_into_the_tuple_a_field_holds():
    assert check_value([1, 2], (0, 0), {}, "file", "key") == (1, 2)
