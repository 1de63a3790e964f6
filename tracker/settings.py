"""How settings are declared and validated: one helper for every settings dataclass.

A settings field is `setting(default, doc, min=, max=, choices=)`: its default, a one-line meaning
and its allowed range or choices, kept in the field's metadata (the variant files, `simbench
variants` and error messages read them from there). A settings class derives from `Settings`, whose
__post_init__ checks every value once, against its field's declared type, range and choices, however
the object was made (a variant file, an override, a test's `replace`). An int given for a float field
is taken as that float; anything else of the wrong type, out of range or not among the choices is an
InputError naming the field and what it allows.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from tracker.errors import InputError


def setting(default, doc: str, *, min=None, max=None, choices=None):
    """A settings field: its default, a one-line meaning, and its allowed range or choices."""
    return dataclasses.field(default=default, metadata={"doc": doc, "min": min, "max": max, "choices": choices})


def check_value(value: Any, default: Any, meta: Mapping, source, where: str) -> Any:
    """`value` (an int as a float where the default is one; a list as a tuple where it is a tuple)
    if it has the default's type and lies within the declared range or choices; else an InputError
    (source, where, what is allowed)."""
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, kind = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, kind = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok, kind = isinstance(value, str), "a string"
    elif isinstance(default, tuple):
        ok, kind = isinstance(value, (list, tuple)), "an array"
        value = tuple(value) if ok else value
    else:
        ok, kind = True, ""
    if not ok:
        raise InputError(source, where, f"{kind}, got {value!r}")
    choices, lo, hi = meta.get("choices"), meta.get("min"), meta.get("max")
    if choices is not None and value not in choices:
        raise InputError(source, where, f"one of {', '.join(map(str, choices))}; got {value!r}")
    # Written so that NaN fails both bounds.
    if lo is not None and not value >= lo or hi is not None and not value <= hi:
        bounds = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
        raise InputError(source, where, f"a value in {bounds}, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class Settings:
    """Base of the settings dataclasses: every field is checked (and coerced) at construction."""

    def __post_init__(self):
        source = f"{type(self).__name__} settings"
        for f in dataclasses.fields(self):
            value = check_value(getattr(self, f.name), f.default, f.metadata, source, f.name)
            object.__setattr__(self, f.name, value)
