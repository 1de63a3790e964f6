"""`simbench list`: the built-in scenes, one line each."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", help="list the built-in scenes", description="List the built-in scenes (simbench/data/scenes/*.toml).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.scenes import load_scene, scene_names

    names = scene_names()
    width = max(len(n) for n in names)
    for name in names:
        s = load_scene(name)
        w, h = s.sequence.image_size
        print(f"{name:{width}s}  {s.subject.model:6s} {s.sequence.num_frames:4d} frames {w}x{h} "
              f"@{s.sequence.fps:g} fps  {s.description}")
    return 0
