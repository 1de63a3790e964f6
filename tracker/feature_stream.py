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

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable

import cv2
import numpy as np

from tracker.features import FeatureExtractor, FrameFeatures


class FeatureStream:
    """FrameFeatures of frames 0..num_frames-1; `get(t)` is cheapest when t follows the last one.

    read_frame(t) -> (H, W, 3) uint8 RGB; extractor: used only by the worker thread from here on.
    """

    def __init__(self, read_frame: Callable[[int], np.ndarray], num_frames: int, extractor: FeatureExtractor,
                 *, prefetch: bool = True):
        self._read, self._n, self._extractor, self._prefetch = read_frame, int(num_frames), extractor, prefetch
        if prefetch:
            cv2.setNumThreads(1)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="features")
        self._jobs: dict[int, Future] = {}
        self._last: tuple[int, np.ndarray, FrameFeatures] | None = None

    def _compute(self, t: int, prev_rgb: np.ndarray | None, concurrent: bool) -> tuple[np.ndarray, FrameFeatures]:
        rgb = self._read(t)
        if t > 0 and prev_rgb is None:
            prev_rgb = self._read(t - 1)
        return rgb, self._extractor.extract(prev_rgb, rgb, source=f"frame {t}", concurrent=concurrent)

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
