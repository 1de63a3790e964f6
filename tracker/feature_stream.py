"""Per-frame image features of a sequence, in frame order, with the next frame's computed ahead.

A tracker asks for frame t's features and then spends tens of milliseconds searching frame t. With
`prefetch` on, frame t+1 is decoded and its features (edges, and the flow from frame t) extracted
meanwhile in a background thread, on the other core: that work is mostly OpenCV, which releases the
GIL, and nogil kernels. Features are a pure function of the two frames, so prefetching changes no
result, only when it is computed. One worker thread owns the FeatureExtractor (its DIS instances are
not thread-safe) and runs every extraction, prefetched or not, one at a time.

With prefetch on, OpenCV's own thread pool is set to one thread, process-wide (cv2.setNumThreads):
the search already keeps one core busy, and the pool's workers only took time from it (css on
arm-clutter 3-4 ms a frame slower with the default pool, measured against one thread in the same
spell). For the same reason an extraction uses the extractor's second thread only when the
consumer had to wait for the one before: then the features, not the search, set the pace (a
single-hypothesis tracker), and the second thread shortens the wait. Results depend on neither.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from tracker.features import FeatureExtractor, FrameFeatures


@dataclass(frozen=True)
class FeatureOracle:
    """Stand-ins for measured features, for diagnostic (oracle) runs only: the normal pipeline never
    builds one, and the tracker does not know where they come from (simbench.oracle builds them from
    a sequence's ground truth). flow(t): (H, W, 2) float32 forward flow t-1 -> t on frame t-1's grid
    (NaN where undefined: kept NaN, so no motion term reads it, and marked as flow outliers);
    edges(t): (edge energy (H, W) in [0, 1), gradient direction (H, W) radians). None keeps the
    measured feature."""

    flow: Callable[[int], np.ndarray] | None = None
    edges: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None

    def apply(self, t: int, features: FrameFeatures) -> FrameFeatures:
        """`features` of frame t with the oracle's fields in place of the measured ones."""
        out = features
        if self.flow is not None and features.has_flow:
            flow = np.asarray(self.flow(t), np.float32)
            bad = ~np.isfinite(flow).all(axis=2)
            # The true motion is exact: no forward-backward error where it is defined.
            out = dataclasses.replace(out, flow=np.where(bad[..., None], np.float32(np.nan), flow), flow_outlier=bad,
                                      flow_fb_error=np.zeros(bad.shape, np.float32))
        if self.edges is not None:
            edge, edge_dir = self.edges(t)
            out = dataclasses.replace(out, edge=np.asarray(edge, np.float32), edge_dir=np.asarray(edge_dir, np.float32))
        return out


class FeatureStream:
    """FrameFeatures of frames 0..num_frames-1; `get(t)` is cheapest when t follows the last one.

    read_frame(t) -> (H, W, 3) uint8 RGB; extractor: used only by the worker thread from here on;
    oracle: ground-truth stand-ins for some features (diagnostic runs only), or None.
    """

    def __init__(self, read_frame: Callable[[int], np.ndarray], num_frames: int, extractor: FeatureExtractor,
                 *, prefetch: bool = True, oracle: FeatureOracle | None = None):
        self._read, self._n, self._extractor, self._prefetch = read_frame, int(num_frames), extractor, prefetch
        self._oracle = oracle
        if prefetch:
            cv2.setNumThreads(1)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="features")
        self._jobs: dict[int, Future] = {}
        self._last: tuple[int, np.ndarray, FrameFeatures] | None = None

    def _compute(self, t: int, prev_rgb: np.ndarray | None, concurrent: bool) -> tuple[np.ndarray, FrameFeatures]:
        rgb = self._read(t)
        if t > 0 and prev_rgb is None:
            prev_rgb = self._read(t - 1)
        feats = self._extractor.extract(prev_rgb, rgb, source=f"frame {t}", concurrent=concurrent)
        return rgb, feats if self._oracle is None else self._oracle.apply(t, feats)

    def _submit(self, t: int, concurrent: bool) -> Future:
        prev = self._last[1] if self._last is not None and self._last[0] == t - 1 else None
        return self._pool.submit(self._compute, t, prev, concurrent)

    def get(self, t: int) -> FrameFeatures:
        """Features of frame t (with the flow from frame t-1 when t > 0)."""
        if self._last is not None and self._last[0] == t:
            return self._last[2]
        job = self._jobs.pop(t, None) or self._submit(t, concurrent=True)  # waited for from the start
        for stale in self._jobs.values():
            stale.cancel()
        self._jobs.clear()
        waited = not job.done()
        rgb, feats = job.result()
        self._last = (t, rgb, feats)
        if self._prefetch and t + 1 < self._n:
            self._jobs[t + 1] = self._submit(t + 1, concurrent=waited)
        return feats
