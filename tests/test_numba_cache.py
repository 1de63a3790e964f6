"""The source-keyed numba cache (tracker.numba_cache): an edit of a called kernel alone is never
served from a stale cache entry of its caller."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numba

import tracker
from tracker.numba_cache import PACKAGES, configure, prune, source_digest

_CALLEE = "import numba\n\n@numba.njit(cache=True)\ndef f():\n    return {value}\n"
_CALLER = "import numba\nfrom pkg.a import f\n\n@numba.njit(cache=True)\ndef g():\n    return f()\n"


def _write_package(root: Path, value: int) -> None:
    pkg = root / "pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(_CALLEE.format(value=value))
    (pkg / "b.py").write_text(_CALLER)


def _caller_result(root: Path, base: Path, keyed: bool) -> int:
    """g() of root/pkg in a fresh process, numba's cache in base (a digest folder with `keyed`)."""
    folder = f"sources-{source_digest(root, ('pkg',))}" if keyed else "flat"
    code = textwrap.dedent(f"""
        import numba
        numba.config.CACHE_DIR = {str(base / folder)!r}
        from pkg.b import g
        print(g())
    """)
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    return int(out.stdout.strip())


def test_keyed_folder_serves_an_edited_callee_where_a_flat_cache_goes_stale(tmp_path):
    results = {}
    for keyed in (False, True):
        root, base = tmp_path / f"src-{keyed}", tmp_path / f"cache-{keyed}"
        root.mkdir()
        _write_package(root, 1)
        first = _caller_result(root, base, keyed)
        _write_package(root, 2)
        results[keyed] = (first, _caller_result(root, base, keyed))
    # The flat cache shows the fault this module exists for; the keyed one recompiles.
    assert results[False] == (1, 1)
    assert results[True] == (1, 2)


def test_digest_follows_every_source_file(tmp_path):
    for name in PACKAGES:
        (tmp_path / name / "sub").mkdir(parents=True)
        (tmp_path / name / "sub" / "m.py").write_text("x = 1\n")
    d0 = source_digest(tmp_path)
    assert source_digest(tmp_path) == d0 and len(d0) == 16
    (tmp_path / "simbench" / "sub" / "m.py").write_text("x = 2\n")
    d1 = source_digest(tmp_path)
    (tmp_path / "tracker" / "new.py").write_text("")
    d2 = source_digest(tmp_path)
    (tmp_path / "tracker" / "notes.txt").write_text("not a source")
    assert len({d0, d1, d2}) == 3 and source_digest(tmp_path) == d2


def test_prune_keeps_the_current_folder_and_the_most_recent_others(tmp_path):
    now = time.time()
    folders = [tmp_path / f"sources-{i}" for i in range(6)]
    for i, f in enumerate(folders):
        f.mkdir()
        os.utime(f, (now - 100 * i, now - 100 * i))   # sources-0 the most recent
    (tmp_path / "other").mkdir()
    current = folders[5]                               # the oldest, yet in use
    prune(tmp_path, current, keep=3)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["other", "sources-0", "sources-1", "sources-5"]


def test_importing_tracker_points_numba_and_child_processes_at_this_sources_folder():
    folder = configure()
    assert folder is not None and numba.config.CACHE_DIR == str(folder) == os.environ["NUMBA_CACHE_DIR"]
    root = Path(tracker.__file__).resolve().parent.parent
    assert folder.name == f"sources-{source_digest(root)}" and folder.is_dir()
    # A worker process inherits the variable and lands in the same folder, not one nested in it.
    code = "import numba, tracker; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=root)
    assert out.stdout.strip() == str(folder)
