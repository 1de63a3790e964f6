"""Atomic writes: every artefact is written to a temporary name beside its target, then renamed.

An interrupted run therefore leaves either a complete file (or folder) or none. No pickle: arrays
go to NPZ, metadata to JSON.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish_mode(path: str | Path, *, directory: bool = False) -> None:
    # mkstemp/mkdtemp create private (0600/0700) entries; artefacts get the usual umask modes.
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


@contextlib.contextmanager
def _replacing(path: str | Path) -> Iterator[object]:
    """An open binary file that becomes `path` when the block succeeds and vanishes if it fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _publish_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path: str | Path, data: bytes) -> None:
    with _replacing(path) as f:
        f.write(data)


def write_json(path: str | Path, obj) -> None:
    write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode("utf-8"))


def write_npz(path: str | Path, **arrays) -> None:
    """Save `arrays` to a compressed NPZ atomically (object arrays are refused: no pickle)."""
    for k, v in arrays.items():
        if np.asarray(v).dtype == object:
            raise TypeError(f"write_npz: {k} is an object array; pickle is not allowed")
    with _replacing(path) as f:
        np.savez_compressed(f, **arrays)


@contextlib.contextmanager
def staging_dir(final: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside `final`; on success it replaces `final`, on failure it vanishes.

    Without `force`, an existing `final` is an error (FileExistsError) and is never touched.
    """
    final = Path(final)
    if final.exists() and not force:
        raise FileExistsError(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".partial"))
    try:
        yield tmp
        _publish_mode(tmp, directory=True)
        if final.exists():
            old = final.with_name(f".{final.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
