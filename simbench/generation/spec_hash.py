"""The content hash of a resolved scene spec: the sequence cache's key (with the seed) and, for a
scene file, part of its results folder's name (simbench.layout.scene_key)."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
from pathlib import Path
from typing import Mapping


def _canonical(x):
    """A JSON-able, order-stable image of a spec value (dataclasses, mappings, sequences, arrays)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {"__type__": type(x).__name__,
                **{f.name: _canonical(getattr(x, f.name)) for f in dataclasses.fields(x)}}
    if isinstance(x, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (set, frozenset)):
        return sorted((_canonical(v) for v in x), key=repr)
    if isinstance(x, (list, tuple)):
        return [_canonical(v) for v in x]
    if hasattr(x, "tolist"):  # numpy arrays and scalars
        return _canonical(x.tolist())
    if isinstance(x, enum.Enum):
        return _canonical(x.value)
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x) if not isinstance(x, Path) else str(x)


def real_scene_hash(scene: str) -> str:
    """sha256 of `scene`'s resolved spec (a built-in name or a scene file) (its TOML with every default filled in; not
    where the file lies, so a moved checkout keeps its cache)."""
    from simbench.generation.scenes import load_scene
    spec = _canonical(load_scene(scene))
    spec.pop("source", None)
    text = json.dumps(spec, sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()
