"""Where numba keeps the compiled kernels: one folder per version of the sources.

numba's on-disk cache (njit(cache=True)) checks only the file that defines a function, yet a
kernel that calls another module's kernel compiles the callee into its own machine code
(tracker.evaluator's frozen evaluation holds tracker.likelihood_kernel.accumulate). After an edit
of the callee alone, the caller's cache entry still matches its own file and runs the old callee,
silently. So every kernel of both packages is cached in a folder named by a digest of all their
source files: any edit, a checkout or a pull starts a fresh folder. `configure` runs when either
package is imported, before any kernel is defined (numba reads its cache folder at definition).
It sets $NUMBA_CACHE_DIR, which numba reads when imported and child processes inherit, and does
not import numba itself (the CLI's front door stays light).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

PACKAGES = ("tracker", "simbench")
"""The packages whose sources name the cache folder (both define numba kernels)."""
KEEP_FOLDERS = 4
"""Cache folders a base keeps: the one in use and the most recently used others; the rest are removed."""
_ROOT = Path(__file__).resolve().parent.parent
_configured: Path | None = None


def source_digest(root: Path, packages: tuple[str, ...] = PACKAGES) -> str:
    """16 hex digits of SHA-256 over every .py file under root/<package> (paths and contents)."""
    h = hashlib.sha256()
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode() + b"\0")
            h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def prune(base: Path, current: Path, keep: int = KEEP_FOLDERS) -> None:
    """Remove the cache folders in `base` other than `current` and the `keep` - 1 most recently
    used ones (a folder's modification time: `configure` touches the one it uses)."""
    others = [p for p in base.glob("sources-*") if p.is_dir() and p != current]
    others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for stale in others[max(keep - 1, 0):]:
        shutil.rmtree(stale, ignore_errors=True)


def _default_base() -> Path:
    if (_ROOT / "pyproject.toml").is_file():
        return _ROOT / ".numba_cache"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "simbench-numba"


def configure() -> Path | None:
    """Point numba's cache at <base>/sources-<digest> and return that folder; base is
    $NUMBA_CACHE_DIR, else .numba_cache at the root of a checkout (beside pyproject.toml), else
    simbench-numba in the user's cache folder ($XDG_CACHE_HOME or ~/.cache) for an installed copy.
    None (numba's own default kept) where the folder cannot be written. Once per process."""
    global _configured
    if _configured is not None:
        return _configured
    name = f"sources-{source_digest(_ROOT)}"
    given = os.environ.get("NUMBA_CACHE_DIR")
    # A parent process that ran this already set the variable to its own folder.
    base = Path(given).parent if given and Path(given).name.startswith("sources-") else Path(given or _default_base())
    folder = base / name
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)
    except OSError:
        return None
    prune(base, folder)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:          # imported before the project: its config is already read
        numba.config.CACHE_DIR = str(folder)
    _configured = folder
    return folder
