"""Oracle runs: a tracker variant fed ground-truth features or body model instead of measured ones
(diagnostics).

How much of a variant's error is the features, how much the body model and how much the search?
Run it once as it is and once with the true image motion (`flow`: the generator's flow/ replaces
the measured dense flow, and the flow term is switched on), with edges drawn from the true part maps
(`edges`: the boundaries between the subject's parts and the background, in parts/), or with the
subject's true body model (`model`: the standard-shape model of gt.npz's proportions, segment
lengths and flesh, in place of the one the initialization fits to the clicks; the initial
hypotheses stay as fitted). An oracle run is only ever
requested explicitly (`simbench track --oracle flow`, or a suite variant named
`css+oracle-flow`), is recorded in track.npz (its `variant` carries the `+oracle-...` tag and its
config an "oracle" list), is labelled by that name in every report row, and is refused by
`simbench gate` unless a gate's variant pattern names the oracle. The normal variants never read
anything but frames/, meta.json and init.json; the ground truth reaches an oracle run only through
the tracker.feature_stream.FeatureOracle and the proportions built here. (The image stack is
imported where it is used: the CLI's parser reads ORACLE_KINDS at start-up, before it knows whether
anything will run.)
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping

from tracker.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from tracker.feature_stream import FeatureOracle
    from tracker.skeleton import Proportions

ORACLE_KINDS = ("flow", "edges", "model")
TAG = "+oracle-"


def oracle_name(variant: str, kinds: tuple[str, ...]) -> str:
    """The name an oracle run of `variant` goes by: 'css+oracle-flow', 'css+oracle-edges-flow'."""
    return variant if not kinds else f"{variant}{TAG}{'-'.join(sorted(kinds))}"


def split_oracle(name: str) -> tuple[str, tuple[str, ...]]:
    """(variant, oracle kinds) of a run name made by oracle_name; InputError for an unknown kind."""
    if TAG not in name:
        return name, ()
    variant, _, tail = name.partition(TAG)
    kinds = tuple(tail.split("-"))
    bad = [k for k in kinds if k not in ORACLE_KINDS] or ([] if len(set(kinds)) == len(kinds) else ["a repeat"])
    if bad or not variant:
        raise InputError("variant", name, f"VARIANT{TAG}KIND[-KIND] with KIND one of {', '.join(ORACLE_KINDS)}")
    return variant, tuple(sorted(kinds))


def is_oracle(name: str) -> bool:
    return TAG in name


def with_oracle_overrides(overrides: Mapping | None, kinds: tuple[str, ...]) -> dict:
    """Variant overrides plus what the oracle needs, which wins: the true motion is read only by the
    dense flow term, so a flow oracle's motion term is the dense flow alone (not summed with the
    measured brightness term, nor replaced by part matching)."""
    out = {table: dict(v) if isinstance(v, Mapping) else v for table, v in (overrides or {}).items()}
    if "flow" in kinds and isinstance(out.setdefault("objective", {}), dict):
        out.setdefault("objective", {}).update(use_flow=True, motion_term="flow", flow_source="dense")
    return out


def part_edges(parts: np.ndarray, sigma_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Edge energy (H, W) float32 in [0, 1) and gradient direction (H, W) float32 radians of the
    boundaries in a part map (H, W) int (0 background, b + 1 body b): 1 on a pixel that differs from
    a 4-neighbour, blurred by sigma_px and scaled to peak at 0.9, so edge maxima lie on the true
    boundaries; the direction is that of the blurred label image's gradient (perpendicular to the
    boundary between two labels)."""
    import cv2
    import numpy as np

    p = np.asarray(parts)
    boundary = np.zeros(p.shape, bool)
    rows, cols = p[1:, :] != p[:-1, :], p[:, 1:] != p[:, :-1]
    boundary[1:, :] |= rows
    boundary[:-1, :] |= rows
    boundary[:, 1:] |= cols
    boundary[:, :-1] |= cols
    boundary = boundary.astype(np.float32)
    energy = cv2.GaussianBlur(boundary, (0, 0), sigma_px)
    peak = float(energy.max())
    energy = (0.9 / peak * energy).astype(np.float32) if peak > 0 else energy
    smooth = cv2.GaussianBlur(p.astype(np.float32), (0, 0), sigma_px)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    return energy, cv2.phase(gx, gy)


def feature_oracle(seq_dir: str | Path, kinds: tuple[str, ...]) -> "FeatureOracle | None":
    """The FeatureOracle of `kinds` for the sequence folder `seq_dir` (None without flow or edges). Reads
    flow/ or parts/ of the sequence; InputError when the scene did not write them."""
    from simbench.sequence import load_flow, load_parts
    from tracker.feature_stream import FeatureOracle

    if not {"flow", "edges"} & set(kinds):
        return None
    root = Path(seq_dir)
    flow = (lambda t: load_flow(root, t)) if "flow" in kinds else None
    edges = (lambda t: part_edges(load_parts(root, t))) if "edges" in kinds else None
    if edges is not None:
        load_parts(root, 0)  # a missing parts/ is found before tracking, not at frame 0's features
    return FeatureOracle(flow=flow, edges=edges)


def true_proportions(seq_dir: str | Path, kinds: tuple[str, ...]) -> "Proportions | None":
    """The subject's true proportions (gt.npz) for a run whose `kinds` include 'model', else None."""
    from simbench.sequence import load_ground_truth

    return load_ground_truth(seq_dir).proportions() if "model" in kinds else None
