"""Tracker runs over generated sequences: the frame shared by the benchmarks that score over seeds.

Each (scene, seed) of a built-in scene is generated once into a temporary folder; the caller's job
function then runs over the jobs the caller builds for each sequence, in spawned worker processes
(each imports the tracker afresh and shares nothing with the others), and the results come back in
job order. The folder is gone when the call returns: jobs write what they need to keep into it and
return plain values. `score_track` is the step every such job ends with: the run written as
track.npz and scored against the truth.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Mapping, Sequence

if TYPE_CHECKING:
    from simbench.generation.scene import SceneSpec


def map_over_sequences(prefix: str, scenes: Sequence[str], seeds: Sequence[int],
                       jobs_of: Callable[[str, int, Path, str], Iterable[tuple]], job: Callable[[tuple], object],
                       *, workers: int = 2, parts: bool = False,
                       edit: Callable[[SceneSpec], SceneSpec] | None = None) -> list:
    """[job(j) for every j in jobs_of(scene, seed, sequence folder, temporary folder)], over the
    scenes and then the seeds, in `workers` processes. `job` must be a module-level function.
    parts: also write the part maps (parts/, which the edges oracle reads) whatever the scene says.
    edit: None, or a change made to each scene before it is generated (in this process)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        jobs: list[tuple] = []
        for scene in scenes:
            spec = load_scene(scene)
            if edit is not None:
                spec = edit(spec)
            if parts:
                spec = dataclasses.replace(spec, outputs=dataclasses.replace(spec.outputs, parts=True))
            for seed in seeds:
                seq = generate(spec, Path(tmp) / f"{scene}-{seed}", seed, force=True, progress=False)
                jobs += list(jobs_of(scene, seed, seq, tmp))
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            return list(pool.map(job, jobs))


def score_track(seq_dir: str | Path, result, config, path: str | Path, oracle: tuple[str, ...] = ()) -> Mapping:
    """Write a run's track.npz to `path` (atomically; `oracle`: the ground-truth features it was fed,
    recorded and labelled) and return its metrics against the sequence's gt.npz (simbench.evaluation)."""
    from simbench.atomic import write_npz
    from simbench.evaluation.evaluation import evaluate
    from simbench.track_output import track_arrays

    write_npz(path, **track_arrays(result, config, oracle))
    return evaluate(seq_dir, path).metrics
