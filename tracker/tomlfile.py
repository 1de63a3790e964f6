"""Reading TOML input files (scenes, suites, gates, variant configs): the one place that turns a
missing file or a syntax error into a one-line InputError naming the file and the line."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from tracker.errors import InputError


def parse_toml(text: str, source: str | Path) -> dict:
    """The TOML document `text`; a syntax error is one InputError naming `source` and the line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {m.group(1)}" if m else "end of file"
        reason = re.sub(r"\s*\(at [^)]*\)", "", msg)
        raise InputError(source, where, f"valid TOML ({reason})") from None


def read_toml(path: str | Path, what: str = "TOML file") -> dict:
    """The TOML file `path` as a dict; `what` names the expected file in the error line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (FileNotFoundError, IsADirectoryError):
        raise InputError(path, "file", f"an existing {what}") from None
    except UnicodeDecodeError:
        raise InputError(path, "file", "UTF-8 text") from None
    return parse_toml(text, path)
