"""Where the benchmark's folders lie: every `<scene>/seed-<n>/<variant>` path is built and parsed here.

    results/<suite>/<scene key>/seed-<n>/<variant>/             a job (simbench.runner)
    <sequences>/<scene key>/seed-<n>/                           a cached sequence (simbench.runner)
    results/<suite>/claims/flip-injection/<scene>/seed-<n>/<variant>/frame-<k>/
                                                                a flip-injection trial, the flip injected at
                                                                frame k (simbench.studies.claims_study)
    results/<suite>/claims/interpenetration/<scene>/seed-<n>/<variant>.json
                                                                a cached interpenetration measurement

A scene key is a built-in scene's name, or <name>@<first 12 hex digits of its spec hash> for a
scene file, so an edited file never resumes the results of its old spec. Hidden names (a staging
folder `.NAME.*.partial`, copies of one) are never results.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from tracker.sequence_input import GT_FILE, META_FILE

CLAIMS_DIR = "claims"                 # results/<suite>/claims/: what the claims add to the suite's jobs
FLIP_DIR = "flip-injection"
PENETRATION_DIR = "interpenetration"
_SEED = "seed-"
_FRAME = "frame-"
_SCENE_HASH_DIGITS = 12
# The levels of a job path: scene, seed, variant (glob patterns).
_LEVELS = ("*", f"{_SEED}*", "*")


@dataclass(frozen=True)
class FlipPlace:
    """What a flip-trial path names: the job's scene key, seed and variant, and the injection frame."""

    job: "JobPlace"
    frame: int


@dataclass(frozen=True)
class JobPlace:
    """What a job path names: the scene key (the folder name), the seed and the variant."""

    scene: str
    seed: int
    variant: str


def scene_key(name: str, spec_hash: str = "") -> str:
    """The folder name of a scene: `name`, or name@<hash12> for a scene file's `spec_hash`."""
    return f"{name}@{spec_hash[:_SCENE_HASH_DIGITS]}" if spec_hash else name


def job_key(scene: str, seed: int, variant: str) -> str:
    """<scene key>/seed-<n>/<variant>: a job's folder relative to its suite's results folder."""
    return f"{scene}/{_SEED}{seed}/{variant}"


def seed_dir(base: str | Path, scene: str, seed: int) -> Path:
    """base/<scene key>/seed-<n>: a cached sequence under the sequences folder, or the folder of a
    (scene, seed)'s variants."""
    return Path(base) / scene / f"{_SEED}{seed}"


def sequence_dir(sequences: str | Path, scene: str, seed: int) -> Path:
    """The cached sequence folder of (scene key, seed)."""
    return seed_dir(sequences, scene, seed)


def sequence_ready(seq_dir: Path) -> bool:
    """The sequence folder is complete (its generation wrote meta.json and gt.npz last)."""
    return (Path(seq_dir) / META_FILE).is_file() and (Path(seq_dir) / GT_FILE).is_file()


def flip_dir(suite_root: str | Path, scene: str, seed: int, variant: str, frame: int) -> Path:
    """The folder of one flip-injection trial, the flip injected at `frame`."""
    return Path(suite_root) / CLAIMS_DIR / FLIP_DIR / job_key(scene, seed, variant) / f"{_FRAME}{int(frame)}"


def flip_files(suite_root: str | Path, name: str) -> Iterator[tuple[FlipPlace, Path]]:
    """Every file `name` of a flip-trial folder of the suite (hidden folders skipped), sorted, with
    what its folder names. Folders that are not <scene>/seed-<n>/<variant>/frame-<k> are skipped."""
    base = Path(suite_root) / CLAIMS_DIR / FLIP_DIR
    for path in sorted(base.glob("/".join(_LEVELS + (f"{_FRAME}*", name)))):
        rel = path.relative_to(base).parts
        frame = rel[-2].removeprefix(_FRAME)
        if any(part.startswith(".") for part in rel) or not frame.isdigit():
            continue
        try:
            job = parse_job_dir(base, path.parent.parent)
        except ValueError:
            continue
        yield FlipPlace(job, int(frame)), path


def penetration_path(suite_root: str | Path, scene: str, seed: int, variant: str) -> Path:
    """The cached interpenetration measurement of one job."""
    return seed_dir(Path(suite_root) / CLAIMS_DIR / PENETRATION_DIR, scene, seed) / f"{variant}.json"


def parse_job_dir(base: Path, job_dir: Path) -> JobPlace:
    """The (scene key, seed, variant) that job_dir, a folder of the tree under `base`, names;
    ValueError if it is not <scene>/seed-<n>/<variant> below base."""
    parts = Path(job_dir).relative_to(base).parts
    if len(parts) != len(_LEVELS) or not parts[1].startswith(_SEED):
        raise ValueError(f"{job_dir} is not <scene>/{_SEED}<n>/<variant> under {base}")
    return JobPlace(parts[0], int(parts[1].removeprefix(_SEED)), parts[2])


def job_files(base: Path, name: str) -> Iterator[Path]:
    """Every file `name` of a job folder <scene>/seed-<n>/<variant>/ under `base` (hidden folders
    skipped), in sorted order."""
    for path in sorted(Path(base).glob("/".join(_LEVELS + (name,)))):
        if not any(part.startswith(".") for part in path.relative_to(base).parts):
            yield path


def staging_levels() -> tuple[str, ...]:
    """Glob prefixes of the folders that hold job folders (where a killed run leaves staging
    folders): the results root, each scene folder, each seed folder."""
    return tuple("".join(f"{p}/" for p in _LEVELS[:i]) for i in range(len(_LEVELS)))
