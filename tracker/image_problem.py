"""The TrackingProblem of a sequence folder: frames, camera and an initial state in, frame objectives out.

`ImageTrackingProblem` is the image pipeline behind the search algorithms' protocol
(tracker.problem): frame t's objective is tracker.objective.FrameObjective over the subject's fitted
body model with frame t's features (edges, and the flow from frame t-1) and the variant's
ObjectiveConfig, its motion term anchored on the `reference` state. It reads only what
tracker.sequence_input exposes (never gt.npz). It does not initialize: whoever runs a variant
extracts frame 0's features from `feature_stream`, runs tracker.initialization.initialize on them
and the clicks, and hands the fitted model and `initial_state(result)` over; a diagnostic start
(a benchmark's true pose, a trial's flipped limb) is `with_initial_state`, and one at a later frame
k (a flip injected mid-sequence) is `from_frame(k, ...)`: the problem over frames k..T-1 alone.

Local optimization is tracker.irls.fit_frame, the IRLS fit (frozen labels and edge
assignments, re-associated between rounds): the full cost is only piecewise smooth, and
Levenberg-Marquardt on it creeps along in tiny steps until its iteration cap, spending several times
the evaluations and often ending farther from the true pose.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tracker.body_model import BodyModel
from tracker.feature_stream import FeatureOracle, FeatureStream
from tracker.features import FeatureConfig, FeatureExtractor
from tracker.initialization import InitResult
from tracker.model_view import ModelView
from tracker.irls import FitSettings, fit_frame
from tracker.objective import FrameObjective, ObjectiveConfig, interpenetration_term, measure_motion
from tracker.optimizer import Objective
from tracker.problem import InitialState, LocalOptimum
from tracker.sequence_input import SequenceInput


def feature_stream(sequence: SequenceInput, config: ObjectiveConfig, *, prefetch: bool = True,
                   oracle: FeatureOracle | None = None, features: FeatureConfig | None = None) -> FeatureStream:
    """The features of `sequence`'s frames, computed once each, in order, the next frame's ahead when
    `prefetch` (the results are the same either way). oracle: ground-truth stand-ins for diagnostic
    runs (None: every feature measured). features: the extraction settings (None: FeatureConfig's
    defaults; benchmarks compare others); `intensity`, `grey`, `point_tracks` and
    `structure_window_px` always follow `config`."""
    # The brightness images are only read by the photometric motion term, both frames' smoothed grey
    # images only by part matching, the 8-bit ones (or their texture) only by Lucas-Kanade at the nodes.
    intensity = "photometric" in config.motion_terms
    flow = "flow" in config.motion_terms
    tracks = flow and "lk" in config.flow_source
    features = dataclasses.replace(features if features is not None else FeatureConfig(), intensity=intensity,
                                   grey=flow and config.flow_source.startswith("parts"), point_tracks=tracks,
                                   structure_window_px=config.lk_window_px
                                   if tracks and config.flow_aperture_noise > 0 else 0)
    extractor = FeatureExtractor(features, sequence.camera.image_size)
    return FeatureStream(sequence.frame, sequence.num_frames, extractor, prefetch=prefetch, oracle=oracle)


def initial_state(result: InitResult) -> InitialState:
    """The first mixture of an initialization: its best hypothesis, then the alternatives."""
    best, *rest = result.hypotheses
    return InitialState(np.asarray(best.q, float), np.asarray(best.covariance, float),
                        tuple((h.q, h.covariance, h.weight) for h in rest), best.weight)


class ImageTrackingProblem:
    """The TrackingProblem of `sequence` for the variant's ObjectiveConfig `config`.

    features: the sequence's FeatureStream (`feature_stream`); model: the subject's fitted BodyModel
    (kept for the whole run); initial: the starting distribution; fit: the IRLS schedule of each local
    optimization; first_frame: the sequence frame that is this problem's frame 0 (0 but for
    `from_frame`).
    """

    def __init__(self, sequence: SequenceInput, config: ObjectiveConfig, features: FeatureStream,
                 model: BodyModel, initial: InitialState, *, fit: FitSettings | None = None, first_frame: int = 0):
        if not 0 <= first_frame < sequence.num_frames:
            raise ValueError(f"first_frame {first_frame} outside the sequence's frames 0..{sequence.num_frames - 1}")
        self.sequence, self.config = sequence, config
        self.first_frame = int(first_frame)
        self.fit = fit if fit is not None else FitSettings()
        self.camera = sequence.camera
        self.model = model
        self._features = features
        self._initial = initial
        self._view = ModelView(model, self.camera)
        self._interpenetration = None  # built on first use, shared by every frame's objective
        spec = model.spec
        self.dim, self.num_frames, self.fps = model.ndof, sequence.num_frames - self.first_frame, sequence.fps
        self.linear_dofs = np.array([j.kind == "slide" for j in spec.joints])
        self.joint_names = tuple(sequence.joint_names)
        self.limbs = tuple((self.joint_names.index(p), self.joint_names.index(c)) for p, c in sequence.limbs)
        if config.use_limits:
            self._bounds = (model.lower.copy(), model.upper.copy())
        else:
            self._bounds = (np.full(self.dim, -np.inf), np.full(self.dim, np.inf))

    def with_initial_state(self, initial: InitialState) -> "ImageTrackingProblem":
        """The same problem (sequence, features, model, fit) started from `initial` instead."""
        return ImageTrackingProblem(self.sequence, self.config, self._features, self.model, initial, fit=self.fit,
                                    first_frame=self.first_frame)

    def from_frame(self, k: int, initial: InitialState) -> "ImageTrackingProblem":
        """The problem over this problem's frames k..num_frames-1, started from `initial` at frame k:
        its frame t is this problem's frame k + t (the same features, flow from frame k + t - 1
        included, read from the same stream)."""
        if not 0 <= k < self.num_frames:
            raise ValueError(f"frame {k} outside the problem's frames 0..{self.num_frames - 1}")
        return ImageTrackingProblem(self.sequence, self.config, self._features, self.model, initial, fit=self.fit,
                                    first_frame=self.first_frame + k)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds

    def features(self, t: int):
        """FrameFeatures of the sequence's frame first_frame + t (with the flow from the frame before it
        unless that is frame 0)."""
        return self._features.get(self.first_frame + t)

    def initial_state(self) -> InitialState:
        return self._initial

    def objective(self, t: int, reference: np.ndarray | None, predicted: np.ndarray | None = None) -> Objective:
        if self._interpenetration is None and self.config.use_interpenetration:
            self._interpenetration = interpenetration_term(self.model, self.config)
        return FrameObjective(self.model, self.camera, self.features(t), reference, self.config,
                              interpenetration=self._interpenetration, x_pred=predicted)

    def prepare(self, t: int, references: np.ndarray) -> None:
        """Tracks, in one Lucas-Kanade run, the nodes every reference saw (objective.measure_motion)."""
        measure_motion(self.model, self.camera, self.features(t), references, self.config)

    def optimize(self, objective: Objective, x0: np.ndarray, max_cost_evals: int) -> LocalOptimum:
        return fit_frame(objective, x0, settings=self.fit, max_cost_evals=max_cost_evals)

    def joints_cam(self, x: np.ndarray) -> np.ndarray:
        return self._view.joints_cam(x)

    def joints_cam_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self._view.joints_cam_jacobian(x)
