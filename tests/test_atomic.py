"""Atomic writes: complete artefacts or none, usual file modes, no pickle."""

import os

import numpy as np
import pytest

from simbench.atomic import staging_dir, write_json, write_npz


def test_staging_dir_vanishes_on_failure_and_keeps_existing(tmp_path):
    final = tmp_path / "seq"
    with pytest.raises(RuntimeError):
        with staging_dir(final) as d:
            write_json(d / "meta.json", {"a": 1})
            raise RuntimeError("interrupted")
    assert not final.exists() and list(tmp_path.iterdir()) == []
    with staging_dir(final) as d:
        write_json(d / "meta.json", {"a": 1})
    with pytest.raises(FileExistsError):
        with staging_dir(final):
            pass
    assert (final / "meta.json").exists()


def test_modes_follow_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_json(tmp_path / "x.json", {})
        with staging_dir(tmp_path / "d") as d:
            write_npz(d / "a.npz", a=np.zeros(3))
    finally:
        os.umask(old)
    assert (tmp_path / "x.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "d" / "a.npz").stat().st_mode & 0o777 == 0o644


def test_npz_refuses_object_arrays(tmp_path):
    with pytest.raises(TypeError):
        write_npz(tmp_path / "x.npz", a=np.array([{"x": 1}], dtype=object))
    assert list(tmp_path.iterdir()) == []
