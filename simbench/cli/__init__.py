"""The `simbench` command: a thin, non-interactive front door over the library.

Each subcommand lives in its own module here and exposes `register(subparsers)`, which adds its
parser and sets `func(args) -> int`. Bad input raises tracker.errors.InputError: printed as one line
on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from tracker.errors import InputError

# Subcommand modules, in the order `simbench --help` lists them.
COMMANDS = ("list_scenes", "generate", "import_footage", "preview", "eval", "export", "run", "report", "gate",
            "minima", "track", "variants", "bench", "claims")


def check_output_file(path: str | Path, flag: str) -> Path:
    """An output file path a command may write: not an existing folder, and every existing
    ancestor a folder (missing ones are created). InputError naming `flag` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise InputError(flag, str(path), "a file path, not an existing folder")
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(flag, str(path), f"a path whose parent is a folder; {parent} is a file")
            break
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="simbench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"simbench.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"simbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("simbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
