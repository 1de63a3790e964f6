"""The built wheel works without the checkout: a fresh virtual environment with only the wheel of
simbench + tracker installed runs the README's commands from an empty working directory.

To avoid minutes of network installs, the fresh environment sees the project environment's
third-party packages through a .pth line (a plain path: the project environment's own .pth files,
its editable-install finder among them, are not run), while simbench and tracker come only from the
wheel; the test checks that they do.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from numba.core.caching import _CacheLocator

from tracker.numba_cache import PACKAGES, configure, source_digest

REPO = Path(__file__).resolve().parents[1]
# Four frames of the built-in ci-arm scene, and a small tracker budget: the commands, not accuracy.
TINY_SCENE_EDIT = ("duration_s = 1.6", "duration_s = 0.16")
SMALL = "[budget]\nevals_per_frame = 40\nevals_per_optimization = 10\n[search]\nsamples = 2\n"


def _run(cmd: list[str], cwd: Path, env: dict) -> str:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{cmd} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def _share_numba_cache(fresh_site: Path) -> None:
    """Let the installed copy reuse the checkout's compiled kernels (half a minute of compiling
    otherwise). Both keep them in a folder named by their sources' digest (tracker.numba_cache),
    under the base that the inherited NUMBA_CACHE_DIR gives; inside it numba files a module's
    kernels under a name made from the module's folder, so each installed module that is
    byte-identical to the checkout's gets the checkout's cache files under its own folder's name,
    and the checkout's mtime. The code that runs is still the wheel's; a module that differs
    compiles afresh."""
    ours = configure()
    if ours is None:
        return
    theirs = ours.parent / f"sources-{source_digest(fresh_site)}"
    for package in PACKAGES:
        for src in (REPO / package).rglob("*.py"):
            installed = fresh_site / src.relative_to(REPO)
            cache = ours / _CacheLocator.get_suitable_cache_subpath(str(src))
            if not (installed.is_file() and cache.is_dir()) or installed.read_bytes() != src.read_bytes():
                continue
            stat = src.stat()
            os.utime(installed, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            dest = theirs / _CacheLocator.get_suitable_cache_subpath(str(installed))
            for f in cache.glob(f"{src.stem}.*.nb[ic]"):
                dest.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, dest / f.name)


@pytest.fixture(scope="module")
def fresh_env(tmp_path_factory):
    """(bin folder, environment variables, working directory) of a fresh venv with the wheel installed."""
    root = tmp_path_factory.mktemp("wheel")
    build = root / "src"
    # Build from a copy: the checkout's own build/ and egg-info are left alone.
    shutil.copytree(REPO, build, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "results", "build",
                                                                "*.egg-info", "__pycache__", ".pytest_cache"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(root / "dist"),
          str(build)], root, dict(os.environ))
    wheel = next((root / "dist").glob("simbench-*.whl"))
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], root, dict(os.environ))
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-deps",
          "--no-index", str(wheel)], root, dict(os.environ))
    fresh_site = Path(_run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                           root, {"PATH": os.environ.get("PATH", "")}).strip())
    (fresh_site / "_project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _share_numba_cache(fresh_site)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYOPENGL_PLATFORM"] = "egl"
    work = root / "work"
    work.mkdir()
    return venv / "bin", env, work, fresh_site


@pytest.mark.slow
@pytest.mark.render
def test_the_wheel_alone_lists_generates_tracks_and_scores(fresh_env):
    bin_dir, env, work, fresh_site = fresh_env
    where = json.loads(_run([str(bin_dir / "python"), "-c",
                             "import json, simbench, tracker, simbench.data as d; "
                             "print(json.dumps([simbench.__file__, tracker.__file__, str(d.data_dir('scenes'))]))"],
                            work, env))
    for path in where:
        assert Path(path).is_relative_to(fresh_site), path   # the wheel's copy, not the checkout
    simbench = str(bin_dir / "simbench")
    listed = _run([simbench, "list"], work, env)
    assert all(name in listed for name in ("ci-arm", "ci-body", "arm-clutter", "bvh-pivot"))  # bvh: its clip ships
    # A built-in scene by name (package data), shortened to four frames through a copy.
    scene_text = (Path(where[2]) / "ci-arm.toml").read_text()
    (work / "tiny.toml").write_text(scene_text.replace(*TINY_SCENE_EDIT))
    _run([simbench, "generate", "tiny.toml", "--out", "seq", "--seed", "0", "--quiet"], work, env)
    (work / "small.toml").write_text(SMALL)
    _run([simbench, "track", "seq", "--variant", "css", "--config", "small.toml", "--out", "css.npz",
          "--no-progress"], work, env)
    _run([simbench, "eval", "seq", "css.npz", "--json", "css.json"], work, env)
    metrics = json.loads((work / "css.json").read_text())["metrics"]
    assert metrics["mpjpe_root_mm"] is not None and metrics["mpjpe_root_mm"] > 0
    # The own-footage path: import (a PNG folder plus COCO keypoints), track, preview --track, export.
    _run([simbench, "export", "seq", "--format", "coco", "--out", "seq.coco.json"], work, env)
    _run([simbench, "import", "seq/frames", "--keypoints", "seq.coco.json", "--out", "own", "--model", "arm8",
          "--fovy-deg", "45"], work, env)
    _run([simbench, "track", "own", "--config", "small.toml", "--out", "own/css.npz", "--no-progress"], work, env)
    _run([simbench, "preview", "own", "--track", "own/css.npz", "--tiles", "2"], work, env)
    _run([simbench, "export", "own", "--track", "own/css.npz", "--format", "bvh", "--out", "own/css.bvh"], work, env)
    assert (work / "own" / "preview" / "css_contact_sheet.png").is_file()
    assert (work / "own" / "css.bvh").read_text().startswith("HIERARCHY")
    # simbench run on a suite that lists the scene file (relative to the suite file).
    (work / "own.toml").write_text('schema_version = 1\nscenes = ["tiny.toml"]\nseeds = [0]\nvariants = ["css"]\n'
                                   '[overrides.css.budget]\nevals_per_frame = 40\nevals_per_optimization = 10\n')
    _run([simbench, "run", "own.toml", "--results", "results", "--sequences", "seqs", "--workers", "1"], work, env)
    assert len(list((work / "results" / "own").glob("tiny@*/seed-0/css/metrics.json"))) == 1
    # The built-in suites and gates resolve by name from the installed package.
    jobs = _run([str(bin_dir / "python"), "-c",
                 "from simbench.data import resolve; from simbench.studies.gate import load_gates; "
                 "from simbench.suite import load_suite; "
                 "print(len(load_suite(resolve('suites', 'ci', 'suite')).jobs()), "
                 "len(load_gates(resolve('gates', 'ci', '--gates'))))"], work, env).split()
    assert int(jobs[0]) > 0 and int(jobs[1]) > 0
