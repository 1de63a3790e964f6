"""A scene file's TOML tables read with types and ranges (Section), and its [sequence] table.

Section is how simbench.generation.scene reads every table of a scene file: numbers, integers, booleans,
choices and vectors checked against what is allowed, each problem an InputError naming the file
and the `table.key`, and any key left unread an error (`done()`), so a typo never silently falls
back to a default. It and the [sequence] table need nothing beyond the standard library, so that
`simbench list` reads the frame count and image size of the built-in scenes the way the generator
does without the numeric stack the rest of a scene needs (simbench.generation.scenes.scene_summary).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from tracker.errors import InputError

# The default of a key that must be given.
REQUIRED = object()


@dataclass(frozen=True)
class SequenceSpec:
    """Timing and image size. fps: frames/s; duration_s: seconds; image_size: (W, H) pixels."""

    fps: float
    duration_s: float
    image_size: tuple[int, int]

    @property
    def num_frames(self) -> int:
        return max(1, int(round(self.duration_s * self.fps)))


class Section:
    """Typed reads of one TOML table; `done()` rejects whatever keys were not read."""

    def __init__(self, data: Any, source: str, name: str):
        if not isinstance(data, dict):
            raise InputError(source, name, "a TOML table")
        self.data, self.source, self.name, self.seen = data, source, name, set()

    def error(self, key: str, allowed: str, got: Any = None) -> InputError:
        suffix = "" if got is None else f", got {got!r}"
        return InputError(self.source, f"{self.name}.{key}", allowed + suffix)

    def take(self, key: str, default: Any):
        self.seen.add(key)
        if key not in self.data:
            if default is REQUIRED:
                raise self.error(key, "required key is missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any, lo: float, hi: float, *, lo_open: bool = False) -> float | None:
        v = self.take(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.error(key, "a number", v)
        bad = v <= lo if lo_open else v < lo
        if bad or v > hi:
            raise self.error(key, f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]", v)
        return float(v)

    def integer(self, key: str, default: Any, lo: int, hi: int) -> int:
        v = self.take(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self.error(key, f"an integer in [{lo}, {hi}]", v)
        return v

    def boolean(self, key: str, default: Any) -> bool:
        v = self.take(key, default)
        if not isinstance(v, bool):
            raise self.error(key, "true or false", v)
        return v

    def choice(self, key: str, default: Any, choices: tuple[str, ...]) -> str:
        v = self.take(key, default)
        if v not in choices:
            raise self.error(key, f"one of {', '.join(choices)}", v)
        return v

    def text(self, key: str, default: Any) -> str:
        v = self.take(key, default)
        if not isinstance(v, str):
            raise self.error(key, "a string", v)
        return v

    def vector(self, key: str, default: Any, n: int, lo: float = -1e3, hi: float = 1e3) -> tuple[float, ...] | None:
        v = self.take(key, default)
        if v is None:
            return None
        if not (isinstance(v, list) and len(v) == n
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise self.error(key, f"a list of {n} numbers", v)
        if not all(lo <= x <= hi for x in v):
            raise self.error(key, f"{n} numbers in [{lo:g}, {hi:g}]", v)
        return tuple(float(x) for x in v)

    def done(self) -> None:
        extra = sorted(set(self.data) - self.seen)
        if extra:
            raise self.error(extra[0], f"unknown key; allowed keys are {', '.join(sorted(self.seen))}")


def parse_sequence(s: Section) -> SequenceSpec:
    """The [sequence] table: fps, duration_s and image_size, all required."""
    fps = s.number("fps", REQUIRED, 0.0, 1000.0, lo_open=True)
    duration = s.number("duration_s", REQUIRED, 0.0, 600.0, lo_open=True)
    size = s.take("image_size", REQUIRED)
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in size)):
        raise s.error("image_size", "[W, H] with two integers", size)
    if not all(16 <= v <= 4096 for v in size):
        raise s.error("image_size", "[W, H] with each side in [16, 4096] pixels", size)
    s.done()
    return SequenceSpec(fps, duration, (size[0], size[1]))
