"""`simbench list`: the built-in scenes, one line each."""

from __future__ import annotations

import argparse

# Summaries, not load_scene: a scene's full check needs the motion and camera code (numpy, MuJoCo,
# SciPy), seconds of start-up for a listing.
from simbench.generation.scenes import scene_names, scene_summary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", help="list the built-in scenes", description="List the built-in scenes (scenes/*.toml).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    names = scene_names()
    width = max(len(n) for n in names)
    for name in names:
        s = scene_summary(name)
        w, h = s.sequence.image_size
        print(f"{name:{width}s}  {s.model:6s} {s.sequence.num_frames:4d} frames {w}x{h} "
              f"@{s.sequence.fps:g} fps  {s.description}")
    return 0
