"""One seed per sequence or run, split into independent, named random streams.

A `SeedSequence(seed)` is spawned into child streams keyed by name (motion, subject, clutter,
camera, noise, tracker), so changing how many numbers one component draws never changes what
another component sees. The child key is derived from the stream's name, not from its position in
a list, so adding a stream later leaves the existing ones untouched. Sub-streams (for example
'subject' / 'texture') nest the same way.
"""

from __future__ import annotations

import zlib

import numpy as np

STREAMS = ("motion", "subject", "clutter", "camera", "noise", "tracker")


def _key(name: str) -> int:
    # crc32 is stable across processes and Python versions (unlike hash()).
    return zlib.crc32(name.encode("utf-8"))


def seed_sequence(seed: int, stream: str, *sub: str) -> np.random.SeedSequence:
    """The SeedSequence of `stream` (one of STREAMS), optionally of a named sub-stream below it."""
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r}; choose from {', '.join(STREAMS)}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=tuple(_key(n) for n in (stream, *sub)))


def rng(seed: int, stream: str, *sub: str) -> np.random.Generator:
    """A fresh Generator for `stream` (and sub-streams) of `seed`: same arguments, same numbers."""
    return np.random.default_rng(seed_sequence(seed, stream, *sub))
