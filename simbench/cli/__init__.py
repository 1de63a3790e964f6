"""The `simbench` command: a thin, non-interactive front door over the library.

Each subcommand lives in its own module here and exposes `register(subparsers)`, which adds its
parser and sets `func(args) -> int`. Bad input raises tracker.errors.InputError: printed as one line
on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tracker.errors import InputError

# Subcommand modules, in the order `simbench --help` lists them.
COMMANDS = ("list_scenes", "generate", "preview", "eval", "run", "report", "gate", "minima", "track", "variants", "bench", "claims")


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
