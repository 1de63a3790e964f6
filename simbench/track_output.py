"""Running a tracker variant on a sequence folder and writing its track.npz (docs/design.md, 'track.npz',
lists the arrays).

The tracker returns typed results (tracker.search.base.TrackResult); this module owns the file: each
frame's point estimate and modes, NaN-padded past each frame's live modes to the most modes any
frame had, the per-frame statistics and the resolved variant. The file is written atomically.
Randomness: the 'tracker' stream of the run's seed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np

from simbench.atomic import write_npz
from simbench.oracle import feature_oracle, oracle_name, split_oracle, true_proportions, with_oracle_overrides
from simbench.seeding import rng as seeded_rng
from tracker.body_model import BodyModel
from tracker.features import FeatureConfig
from tracker.image_problem import ImageTrackingProblem, feature_stream, initial_state
from tracker.initialization import initialize
from tracker.objective import ObjectiveConfig
from tracker.problem import InitialState
from tracker.search.base import Tracker, TrackResult
from tracker.sequence_input import SequenceInput, load_sequence_input
from tracker.skeleton import Proportions, skeleton
from tracker.variants import VariantConfig, build_tracker, load_variant

TRACK_SCHEMA_VERSION = 1


def track_arrays(result: TrackResult, config: VariantConfig, oracle: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The track.npz arrays of `result` (pure); `oracle`: the ground-truth features the run was fed
    (simbench.oracle), recorded in the variant's name and in its config."""
    frames = result.frames
    t_count = len(frames)
    k = max(f.modes.size for f in frames)
    d = frames[0].modes.dim
    j = frames[0].estimate_joints_cam.shape[0]
    modes_x = np.full((t_count, k, d), np.nan)
    modes_cov = np.full((t_count, k, d, d), np.nan)
    modes_w = np.full((t_count, k), np.nan)
    modes_joints = np.full((t_count, k, j, 3), np.nan)
    cost = np.full((t_count, k), np.nan)
    for t, f in enumerate(frames):
        n = f.modes.size
        modes_x[t, :n], modes_cov[t, :n], modes_w[t, :n] = f.modes.means, f.modes.covs, f.modes.weights
        modes_joints[t, :n], cost[t, :n] = f.joints_cam, f.costs
    return {
        "schema_version": np.array(TRACK_SCHEMA_VERSION),
        "joints_cam": np.stack([f.estimate_joints_cam for f in frames]),
        "modes_x": modes_x,
        "modes_cov": modes_cov,
        "modes_w": modes_w,
        "modes_joints_cam": modes_joints,
        "cost": cost,
        "frame_time_s": np.array([s.time_s for s in result.stats]),
        "cost_evals": np.array([s.cost_evals for s in result.stats], dtype=np.int64),
        "variant": np.array(oracle_name(config.name, oracle)),
        "config": np.array(json.dumps({**config.to_dict(), "oracle": list(oracle)}, sort_keys=True)),
    }


def image_problem(sequence: SequenceInput, config: ObjectiveConfig, *, seed: int, oracle=None,
                  prefetch: bool = True, features: FeatureConfig | None = None,
                  body_props: Proportions | None = None) -> ImageTrackingProblem:
    """The tracking problem of `sequence` as a normal run starts it: frame 0's features and the
    clicks initialize the subject's body model and the first mixture (section 5; the 'tracker',
    'initialization' stream of `seed`). Diagnostic runs only: oracle, a
    tracker.feature_stream.FeatureOracle (None: every feature measured); body_props, proportions
    whose standard-shape model replaces the fitted one (None: the fitted model; the first mixture
    is the initialization's either way). features: the feature extraction's settings (None: the
    defaults, as every normal run; benchmarks compare others)."""
    features = feature_stream(sequence, config, prefetch=prefetch, oracle=oracle, features=features)
    base = BodyModel(skeleton(sequence.body_model))
    init = initialize(base, sequence.camera, sequence.init, features.get(0),
                      rng=seeded_rng(seed, "tracker", "initialization"))
    model = init.model if body_props is None else base.with_params(body_props)
    return ImageTrackingProblem(sequence, config, features, model, initial_state(init))


def variant_tracker(sequence: SequenceInput, config: VariantConfig, *, seed: int, oracle=None,
                    prefetch: bool = True, start_at: np.ndarray | None = None,
                    features: FeatureConfig | None = None, body_props: Proportions | None = None) -> Tracker:
    """The variant's image problem and tracker, built together from one resolved config, as a normal
    run builds them: the problem from config.objective (image_problem, the 'tracker', 'initialization'
    stream of `seed`), the tracker from the rest of the config on the 'tracker' stream of `seed`; the
    problem is `tracker.problem`. Diagnostics only: `oracle` and `body_props` (see image_problem);
    `start_at`, a state (D,) to start from instead of the initialization's hypotheses (with the
    initialization's covariance; the body model is still the one fitted to the clicks unless
    body_props); `features`, other feature extraction settings (see image_problem)."""
    problem = image_problem(sequence, config.objective, seed=seed, oracle=oracle, prefetch=prefetch,
                            features=features, body_props=body_props)
    if start_at is not None:
        problem = problem.with_initial_state(InitialState(np.asarray(start_at, float), problem.initial_state().cov))
    return build_tracker(config, problem, seeded_rng(seed, "tracker"))


def run_variant(seq_dir: str | Path, config: VariantConfig, *, seed: int, progress: bool = False,
                oracle: tuple[str, ...] = (), start_at: np.ndarray | None = None) -> TrackResult:
    """Track the sequence in `seq_dir` with the resolved variant `config` (variant_tracker; `oracle`:
    ground-truth features or body model to feed it instead of the measured ones, simbench.oracle)."""
    tracker = variant_tracker(load_sequence_input(seq_dir), config, seed=seed,
                              oracle=feature_oracle(seq_dir, oracle), start_at=start_at,
                              body_props=true_proportions(seq_dir, oracle))
    if not progress:
        return tracker.run()
    from tqdm import tqdm
    with tqdm(total=tracker.problem.num_frames, unit="frame", desc=f"track {config.name}") as bar:
        return tracker.run(progress=lambda stats: bar.update(1))


def track_to_file(seq_dir: str | Path, variant: str, out_path: str | Path, *, seed: int,
                  overrides: Mapping | None = None, progress: bool = False,
                  overrides_source: str | Path = "overrides") -> Path:
    """Run `variant` (plus `overrides`) on `seq_dir` and write track.npz to `out_path` atomically.

    `variant` may name an oracle run (simbench.oracle: 'css+oracle-flow'): the variant fed the
    sequence's ground-truth features, with the objective settings that oracle needs."""
    name, oracle = split_oracle(variant)
    config = load_variant(name, with_oracle_overrides(overrides, oracle),
                          overrides_source=overrides_source)
    result = run_variant(seq_dir, config, seed=seed, progress=progress, oracle=oracle)
    out_path = Path(out_path)
    write_npz(out_path, **track_arrays(result, config, oracle))
    return out_path
