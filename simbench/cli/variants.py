"""`simbench variants`: the tracker variants, one line each (name, algorithm, description)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("variants", help="list the tracker variants",
                       description="List the built-in tracker variants (tracker/variants/*.toml).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tracker.variants import load_variant, variant_names

    names = variant_names()
    width = max(map(len, names))
    for name in names:
        v = load_variant(name)
        print(f"{name:{width}s}  {v.algorithm:12s}  {v.description}")
    return 0
