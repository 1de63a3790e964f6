"""Typed, declared parameters of motion primitives, and the segment that schedules one.

Every primitive declares its parameters as ParamSpec (a default plus a numeric range or a set of
choices), so a scene validator can check `[[motion]]` entries generically: resolve_params() fills
in defaults and raises MotionError (a ValueError carrying the offending field and what is allowed),
which the scene loader turns into an InputError naming the scene file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from tracker.skeleton import SkeletonSpec


class MotionError(ValueError):
    """A bad motion entry: `field` (e.g. 'params.arm') and `allowed` (what would be accepted)."""

    def __init__(self, field: str, allowed: str):
        self.field, self.allowed = field, allowed
        super().__init__(f"{field}: {allowed}")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: `default` fixes its type (float, int or str); numbers lie in [lo, hi],
    strings in `choices`. `unit` and `doc` are for listings and error messages."""

    default: float | int | str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    unit: str = ""
    doc: str = ""

    def __post_init__(self):
        if isinstance(self.default, str):
            if self.default not in self.choices:
                raise ValueError(f"default {self.default!r} is not among choices {self.choices}")
        elif self.lo is None or self.hi is None or not self.lo <= self.default <= self.hi:
            raise ValueError(f"numeric parameter needs lo <= default <= hi, got {self}")

    def allowed(self) -> str:
        if isinstance(self.default, str):
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = "an integer" if isinstance(self.default, int) else "a number"
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in [{self.lo:g}, {self.hi:g}]{unit}"

    def check(self, name: str, value: Any) -> float | int | str:
        """`value` converted to this parameter's type, or MotionError('params.<name>', allowed)."""
        ok = False
        if isinstance(self.default, str):
            ok = isinstance(value, str) and value in self.choices
        elif isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
            if isinstance(self.default, int):
                ok = float(value).is_integer() and self.lo <= value <= self.hi
                value = int(value) if ok else value
            else:
                ok = bool(np.isfinite(value)) and self.lo <= value <= self.hi
                value = float(value) if ok else value
        if not ok:
            raise MotionError(f"params.{name}", f"{self.allowed()}, got {value!r}")
        return value


@dataclass(frozen=True)
class MotionContext:
    """What a primitive may know: the skeleton, its segment's duration (s), the subject's base
    facing (rad about world z; the default camera looks back along -x from +x), and the neutral
    pose it moves away from (DOF name -> value)."""

    spec: SkeletonSpec
    duration_s: float
    facing_yaw: float
    neutral: Mapping[str, float]


PrimitiveFn = Callable[[MotionContext, np.ndarray, Mapping[str, Any], np.random.Generator], dict[str, np.ndarray]]


@dataclass(frozen=True)
class Primitive:
    """A parametrised motion. `fn(ctx, tau, params, rng)` returns DOF offsets from the neutral pose
    (DOF name -> (n,) array; rad or m) at local times `tau` (s, 0 at the segment start); the
    compositor fades them in and out over `ramp_s` (at most `max_ramp_fraction` of the segment).
    `persistent` primitives keep their final root offset after the segment ends (a net turn).
    `additive` primitives (idle sway) are layered on top of the others instead of cross-fading
    with them. `models` are the skeleton names it supports. `validate`, where given, checks
    parameters that are not ParamSpecs instead (simbench.generation.motions.bvh_source's file and joint map);
    `keeps_root_xy` primitives set root_tx/ty themselves (after the grounding); ramp_s = 0: no fades."""

    name: str
    doc: str
    models: tuple[str, ...]
    params: Mapping[str, ParamSpec]
    fn: PrimitiveFn
    ramp_s: float = 0.4
    max_ramp_fraction: float = 0.3
    persistent: bool = False
    additive: bool = False
    validate: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None
    keeps_root_xy: bool = False

    def resolve(self, params: Mapping[str, Any] | None) -> Mapping[str, Any]:
        """Defaults filled in and every value checked; MotionError on an unknown or bad parameter."""
        if self.validate is not None:   # parameters that are no ParamSpec (a file, a table)
            return self.validate(dict(params or {}))
        params = dict(params or {})
        unknown = sorted(set(params) - set(self.params))
        if unknown:
            allowed = ", ".join(self.params) or "no parameters"
            raise MotionError(f"params.{unknown[0]}", f"unknown parameter of {self.name!r}; allowed: {allowed}")
        return MappingProxyType({k: s.check(k, params.get(k, s.default)) for k, s in self.params.items()})


@dataclass(frozen=True)
class MotionSegment:
    """One scheduled primitive: `name` (a key of PRIMITIVES) starts at `start_s` and lasts
    `duration_s` seconds of sequence time; `params` override the primitive's defaults."""

    name: str
    start_s: float
    duration_s: float
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
