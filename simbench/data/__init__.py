"""The data files shipped inside the package: built-in scenes, suites and gates (TOML).

    simbench/data/scenes/<name>.toml    scene specs (`simbench list`, `simbench generate NAME`); the
                                        folder links to scenes/ at the top of the checkout, which
                                        holds them with their assets (scenes/motions/*.bvh)
    simbench/data/suites/<name>.toml    benchmark suites (`simbench run NAME`)
    simbench/data/gates/<name>.toml     accuracy gates (`simbench gate ... --gates NAME`)

They are package data, found through importlib.resources, so an installed wheel has them as well
as a checkout. Every command that takes one of them takes a built-in name or a path to a .toml file.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from tracker.errors import InputError

KINDS = ("scenes", "suites", "gates")
_WHAT = {"scenes": "scene", "suites": "suite", "gates": "gates file"}


def data_dir(kind: str) -> Path:
    """The folder of the built-in `kind` files (one of KINDS). pip installs packages unpacked, so
    the resource folder is a real path."""
    if kind not in KINDS:
        raise KeyError(f"unknown data kind {kind!r}; choose from {', '.join(KINDS)}")
    return Path(str(files(__name__).joinpath(kind)))


def builtin_names(kind: str) -> tuple[str, ...]:
    """Names (file stems) of the built-in `kind` files, sorted."""
    return tuple(sorted(p.stem for p in data_dir(kind).glob("*.toml")))


def builtin_path(kind: str, name: str) -> Path:
    return data_dir(kind) / f"{name}.toml"


def resolve(kind: str, name_or_path: str | Path, field: str) -> Path:
    """The file a command's argument names: a built-in `kind` name, else an existing path or a
    .toml path (whose reader reports it if missing). InputError naming `field` otherwise."""
    text = str(name_or_path)
    if text in builtin_names(kind):
        return builtin_path(kind, text)
    path = Path(text)
    if path.suffix == ".toml" or path.exists():
        return path
    raise InputError(text, field, f"a built-in {_WHAT[kind]} ({', '.join(builtin_names(kind))}) "
                                  "or a path to a .toml file")
