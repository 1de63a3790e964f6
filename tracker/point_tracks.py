"""Lucas-Kanade tracks of image points from a frame's predecessor into it, each point measured once.

A frame's objectives (css builds one per mixture mode, each anchored on its mode's previous mean:
CSSConfig.motion_anchor 'mode') each ask for the tracks of the nodes their mode saw, and the modes
place many nodes alike: every node of a body no DOF moves, and the parts the modes agree on. On
arm-clutter a third to a half of the points a frame's objectives ask for are exact repeats.
PointTracks runs OpenCV's pyramidal Lucas-Kanade, forward then back, on the points it has not
tracked yet and keeps every result, so each point is measured once per frame pair; css has all its
modes' points tracked in one run before it builds the first objective (TrackingProblem.prepare),
since each run pays for both images' pyramids (about 0.45 ms a call at 640x480 against 4 µs a
point, measured here). It tracks on the whole images, never a crop around the points asked for,
so a point's track depends only on the point, the two images and the window: not on which other
points shared its call, nor on the order in which the objectives ask.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

# Pyramid levels above the image: Lucas-Kanade's reach is about (window / 2) 2^levels pixels.
# 3 and 5 measured the same on the moving nodes of ci-arm, ci-body and arm-clutter (bench flow's protocol);
# again on the specular-free texture (FeatureConfig.lk_specular_free, frames 3-31, seeds 0-1, 7 px,
# the 1 px round trip): 3 to 5 levels pass the same share of ci-arm's and arm-clutter's nodes at
# 8-32 px a frame (within 0.02), 2 levels 0.06-0.09 fewer on arm-clutter; at 3-8 px on ci-arm
# seed 1, 4 or 5 levels find 0.42 of the motion against 0.88 with 3.
# Through the pyramid a fast thin limb is lost: at the coarse levels the window sees mostly the
# still background. Started from a prediction at full resolution (track's guess, levels 0) it is
# found. Node level (flow_source 'lk+dense', the true model at the true pose of t-1, frames 3-39 of
# seed 0, the guess each node's true motion one frame earlier), measured / true motion, median:
# arm-clutter 0.41 -> 0.80 at 8-16 px a frame (at 640 px wide), 0.00 -> 0.86 at 16 or more (end-
# point error 22 -> 3.8 px); ci-arm 0.41 -> 0.61 and 0.00 -> 0.06 (0.41 where only the nodes
# without a first target are guided). An earlier node check (commit 0ab4b22), also started from
# the true velocity, found no gain; how it differed from this one is not recorded.
# Nor does hiding the background help (not kept, no code): the previous frame's texture image set
# flat outside the subject (its rendered part map at t-1, dilated by 0 / 3 / 6 px: an upper bound on
# a mask from the model), on the moving nodes, frames 3-31 of seed 0, the colour texture: measured
# / true 0.70 -> 0.24 / 0.46 / 0.46 on ci-arm, 0.90 -> 0.64 / 0.74 / 0.81 on arm-clutter, and no
# better at speed (ci-arm at 8-16 px a frame 0.00 either way, arm-clutter at 16-32 px 0.18 ->
# 0.00 / 0.00 / 0.08).
LK_LEVELS = 3
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


class PointTracks:
    """Tracks between two uint8 images of one shape, (H, W) grey or (H, W, C) with C channels whose
    brightness constancy Lucas-Kanade imposes together: `prev` (the earlier frame) and `cur`."""

    def __init__(self, prev: np.ndarray, cur: np.ndarray):
        if prev.dtype != np.uint8 or cur.dtype != np.uint8 or prev.ndim not in (2, 3) or prev.shape != cur.shape:
            raise ValueError(f"PointTracks needs two (H, W) or (H, W, C) uint8 images of one shape, got {prev.dtype} "
                             f"{prev.shape} and {cur.dtype} {cur.shape}")
        self.prev, self.cur = prev, cur
        # (window side, levels, guided) -> (a key per point tracked -> its row, the rows: (n, 4)
        # (x', y', round-trip error, converged)). A point's key: its float32 (x, y) bits as an
        # integer, paired with its guess's when guided.
        self._known: dict[tuple, tuple[dict, np.ndarray]] = {}
        self.derived: dict = {}
        """Per-pixel results derived from this pair and memoised here (the structure tensor,
        likelihood.with_aperture's weights), so a frame's objectives compute each pixel's once."""

    def structure(self, window_px: int) -> np.ndarray:
        """(H, W, 3) float32: the structure tensor of `prev` averaged over each pixel's window_px
        square window, (gx^2, gx gy, gy^2) in (grey levels / pixel)^2, summed over the channels as
        Lucas-Kanade's normal equations sum them. Its eigenvalues are how strongly the window
        constrains a motion along each eigenvector: a window on a stripe constrains only the motion
        across it (the aperture problem). Computed once per window side."""
        window = int(window_px)
        key = ("structure", window)
        if key not in self.derived:
            # Sobel's 3x3 kernels sum to 8 times the central difference's slope.
            gx = cv2.Sobel(self.prev, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
            gy = cv2.Sobel(self.prev, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
            h, w = self.prev.shape[:2]
            tensor = np.empty((h, w, 3), np.float32)
            _gradient_products(gx.reshape(h * w, -1), gy.reshape(h * w, -1), tensor.reshape(h * w, 3))
            self.derived[key] = cv2.boxFilter(tensor, -1, (window, window), normalize=True)
        return self.derived[key]

    def track(self, uv: np.ndarray, window_px: int, guess: np.ndarray | None = None,
              levels: int = LK_LEVELS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the points uv (n, 2) pixels of `prev` are in `cur`: (moved (n, 2) pixels, error (n,)
        pixels: the distance from uv at which tracking moved back into `prev` ends, converged (n,)
        bool: both runs converged). window_px: side of the square windows (odd). guess: None, or
        (n, 2) pixels of `cur` where each point is expected, the start of the forward run (the
        backward run starts at the forward result less the guessed motion); levels: pyramid levels
        above the image. The points are tracked at float32 precision, as OpenCV takes them."""
        pts = np.ascontiguousarray(np.asarray(uv, dtype=np.float32).reshape(-1, 2))
        start_at = None if guess is None else np.ascontiguousarray(np.asarray(guess, dtype=np.float32).reshape(-1, 2))
        kind = (int(window_px), int(levels), start_at is not None)
        row_of, data = self._known.get(kind, ({}, np.empty((0, 4))))
        bits = pts.view(np.uint64).ravel().tolist()
        keys = bits if start_at is None else list(zip(bits, start_at.view(np.uint64).ravel().tolist()))
        first: dict = {}                    # each point not tracked yet -> its first index in uv
        for i, k in enumerate(keys):
            if k not in row_of and k not in first:
                first[k] = i
        if first:
            new = np.fromiter(first.values(), dtype=np.int64, count=len(first))
            start = pts[new].reshape(-1, 1, 2)
            lk = dict(winSize=(int(window_px), int(window_px)), maxLevel=int(levels), criteria=_CRITERIA)
            if start_at is None:
                fwd, ok_fwd, _ = cv2.calcOpticalFlowPyrLK(self.prev, self.cur, start, None, **lk)
                back, ok_back, _ = cv2.calcOpticalFlowPyrLK(self.cur, self.prev, fwd, None, **lk)
            else:
                g = start_at[new].reshape(-1, 1, 2)
                fwd, ok_fwd, _ = cv2.calcOpticalFlowPyrLK(self.prev, self.cur, start, g.copy(),
                                                          flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
                back, ok_back, _ = cv2.calcOpticalFlowPyrLK(self.cur, self.prev, fwd, (fwd - (g - start)).copy(),
                                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            block = np.empty((len(new), 4))
            block[:, :2] = fwd.reshape(-1, 2)
            block[:, 2] = np.linalg.norm((back - start).reshape(-1, 2).astype(float), axis=1)
            block[:, 3] = (ok_fwd.ravel() == 1) & (ok_back.ravel() == 1)
            row_of.update(zip(first, range(len(data), len(data) + len(new))))
            data = np.concatenate([data, block])
            self._known[kind] = (row_of, data)
        out = data[np.fromiter((row_of[k] for k in keys), dtype=np.int64, count=len(keys))]
        return out[:, :2].copy(), out[:, 2].copy(), out[:, 3] > 0.5


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _gradient_products(gx, gy, out) -> None:
    """out[i] <- (sum_c gx[i, c]^2, sum_c gx[i, c] gy[i, c], sum_c gy[i, c]^2), float32 (n, C) in,
    (n, 3) out, in one pass. Every value is exact in float32 (the Sobel slopes of 8-bit images are
    multiples of 1/8 below 128 in magnitude, so their products and a few channels' sums need at most
    23 significant bits): the same numbers as numpy's products summed in any order."""
    for i in range(gx.shape[0]):
        xx = xy = yy = np.float32(0.0)
        for c in range(gx.shape[1]):
            a, b = gx[i, c], gy[i, c]
            xx += a * a
            xy += a * b
            yy += b * b
        out[i, 0], out[i, 1], out[i, 2] = xx, xy, yy
