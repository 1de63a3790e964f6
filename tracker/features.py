"""Per-frame image features, computed once per frame so the likelihood's inner loop only does lookups.

Paper section 3.1.2: the image is smoothed with a Gaussian and passed through a Sobel operator;
the gradient magnitude is contrast normalised by the local RMS gradient and saturated into an edge
energy in [0, 1) (with the gradient direction beside it); a robust dense optical flow (OpenCV's DIS
with forward-backward consistency and brightness-constancy checks) gives a flow field and an
outlier map; the outlier map is smoothed into the motion-boundary potential S_p that weights
edges, W = 1 - k S_p. The forward flow is full resolution (it is the flow term's measurement); the
backward flow and both consistency checks run at half resolution, where they cost a quarter, since
the outlier maps are only looked up at nodes and blurred into motion boundaries.

S_p is a *potential*: 0 on motion boundaries, rising to 1 away from them. With that reading the
paper's formula and its text agree: k = 0 weights all edges alike, k = 1 excludes every edge
response that is not on a motion boundary, and 0 < k < 1 focuses attention on motion boundaries.
Without a previous frame there is no motion evidence: S_p = 1 everywhere (uniform W = 1 - k).

Image frame: pixel (0, 0) is the centre of the top-left pixel, x right, y down (tracker.camera).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from tracker.errors import InputError
from tracker.point_tracks import PointTracks
from tracker.sequence_input import validate_frame

MATCHED = "matched"
"""FeatureConfig.backward_preset: the backward flow configured as the forward one."""

_DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
# The texture image (FeatureConfig.lk_texture_sigma_px): the log grey image, scaled so that 0..255
# maps to 0..255 (a look-up table: np.log on the image costs ten times as much), its detail amplified
# 3 times about mid-grey, so that a clothing pattern's few levels of contrast fill more of the 8 bits
# OpenCV's Lucas-Kanade tracks on (it takes 8-bit images only).
# Not kept: the log into 16-bit levels (1/256 of a level) and OpenCV's blur of those, 3.8 ms
# against 9.3 on a 640x480 colour frame (one run under load). It moves the texture by one level on
# 0.4 % of the pixels, and css from the truth (sequence seeds 0-5, paired, mm ± SE) by
# arm-clutter +11.7 ± 8.2, body-complex-dark +11.7 ± 7.9 (higher on 5 of 6), ci-body -1.9 ± 1.3,
# ci-arm -0.7 ± 3.0, body-pivot-clutter +0.1 ± 1.6: a measure of how far a perturbation that
# should change nothing moves this chaotic tracker's six-seed means.
# Not kept (no code): the log with an offset of c grey levels, 255 log((x + c) / c) / log((255 + c) / c)
# (c = 1 is this table), whose slope at black, 46 levels a level here, is 3.6 with c = 32, so that
# the specular-free channels of a desaturated pixel, near 0, do not swing with the pixel noise. On the
# moving nodes (bench flow's protocol, the default features, seeds 0 / 1) the end-point error falls
# on arm-clutter (frames 3-31) from 0.88 / 0.66 to 0.67 / 0.49 px and on body-complex-dark's turn
# (frames 20-59) from 0.44 / 0.43 to 0.40 / 0.37, on ci-arm 0.75 / 0.56 -> 0.66 / 0.61; but css
# paired to c = 1 (sequence seeds 0-5, mm ± SE), from the truth / from the clicks: ci-arm
# +7.3 ± 2.9 / +6.9 ± 2.5 (higher on 5 and 6 of 6), arm-clutter +6.9 ± 12.6 / +29.5 ± 14.5 (5 of
# 6; tracked 0.69 -> 0.52), body-complex-dark +6.5 ± 10.0 / -0.4 ± 1.1, body-pivot-clutter
# +2.0 ± 3.9 / -1.1 ± 2.2, ci-body -3.2 ± 1.9 / -4.4 ± 1.3 (lower on 6 of 6 from the clicks).
_LOG_GREY = (255.0 / np.log(256.0) * np.log1p(np.arange(256))).astype(np.float32)
_TEXTURE_GAIN = 3.0


@dataclass(frozen=True)
class FeatureConfig:
    """Feature-extraction settings (pixels and grey levels of the 8-bit image).

    smooth_sigma_px: Gaussian smoothing before the Sobel operator.
    intensity: compute those grey images (FrameFeatures.intensity, prev_intensity); a tracker
        without the photometric term skips the two blurs.
    grey: keep both frames' grey images smoothed by smooth_sigma_px (FrameFeatures.grey,
        prev_grey), which the part-matching motion measurement compares (tracker.part_motion); a
        tracker without it skips the previous frame's blur.
    point_tracks: keep both frames' 8-bit images for Lucas-Kanade at the nodes (FrameFeatures.
        point_tracks; the default motion measurement, ObjectiveConfig.flow_source 'lk+dense',
        tracker.likelihood.lk_flow_targets), unsmoothed: on the moving nodes of ci-arm, ci-body and
        arm-clutter its end-point error is 0.05-0.4 px lower on the grey images as they are than on
        the smoothed ones rounded back to 8 bits.
    structure_window_px: with point_tracks, the window side (pixels) whose structure tensor
        (PointTracks.structure, which likelihood.with_aperture reads) the extraction computes
        beside the tracks, in the feature thread, so that the search does not wait for it; 0: none
        (computed when first asked for). tracker.image_problem.feature_stream sets it from the
        objective's aperture weighting. The results are the same either way.
    lk_texture_sigma_px: what Lucas-Kanade tracks (point_tracks): with 0, the images as they
        are (the colour or the grey ones, lk_colour); with sigma > 0, their texture, the log image
        less its Gaussian blur at sigma pixels (each channel's). The measurements below are on the
        grey images (lk_colour off). Under a key light the shading of a limb stays with the light
        while the limb turns, and shading multiplies the clothing's albedo; in the log image it adds, and varies slowly
        over a limb, so the blur takes most of it away and leaves the clothing's pattern, which
        moves with the surface. With the key light on (ci-body, seed 0), warping frame t to t-1 by
        s times the true motion matches best at s = 0.8, with it off at s = 1.0. On the moving
        nodes (bench flow's protocol, seed 0) Lucas-Kanade finds measured / true (its valid nodes)
        0.73 against 0.61 on ci-body, 0.90 / 0.79 on body-pivot-clutter, 0.81 / 0.76 on ci-arm and
        0.87 / 0.85 on arm-clutter (the log's detail a little above the grey image's own). css
        paired to 0 (mm ± SE; ci-arm sequence seeds 0-35, ci-body-skinned 6-11, the others 0-5),
        from the truth / from the clicks: ci-body -10 ± 3 / -9 ± 7, body-pivot-clutter -15 ± 6 /
        -5 ± 4, arm-clutter -9 ± 29 / -40 ± 28 (tracked 0.38 -> 0.42 / 0.33 -> 0.48),
        ci-body-skinned +3 ± 3 / -7 ± 7, body-complex-dark (no key light) -0 ± 8 / +5 ± 6, ci-arm
        +9 ± 6 / -1 ± 6 (lower on 8 and 10 of 36; fewer of its nodes pass the round trip, 0.57 ->
        0.50 of the moving ones on seed 0). 4 px: ci-body -4 ± 4 / -9 ± 7, body-pivot-clutter
        -10 ± 4 / +1 ± 6, arm-clutter -22 ± 26 / -20 ± 17. A pyramid on the grey images refined at
        full resolution on the texture measured in between. The grey images smoothed by 1 px
        before the texture is taken: on the turning torso of body-complex-dark (frames 40-80,
        seed 0) Lucas-Kanade's error falls from 0.45 to 0.39 px, on the fast arms it rises
        (arm-clutter 0.70 -> 0.72, ci-arm 0.72 -> 0.89), and css from the truth (paired, seeds
        0-5) is no better: body-complex-dark +3 ± 4, ci-arm -6 ± 4, arm-clutter +29 ± 36, the
        others within 2. The texture costs about 1.5 ms per 640x480 frame, and Lucas-Kanade's
        iterations on it about a third more.
    lk_colour: what Lucas-Kanade tracks on (point_tracks): the three colour channels (their texture,
        each channel's as lk_texture_sigma_px says; OpenCV's Lucas-Kanade sums its normal equations
        over the channels), or the grey image alone. The clothing patterns of the built-in scenes are
        near isoluminant: body-complex-dark's purple and green stripes differ by 3-6 grey levels
        and by 40-120 levels in each channel, so the grey image keeps little of the pattern that
        moves with the surface, against the shading that does not. On the moving nodes (bench
        flow's protocol, the true model at the true pose of t-1, seeds 0-1; Lucas-Kanade alone /
        with DIS's fill), measured / true motion and end-point error, grey -> colour: arm-clutter
        0.63-0.70 -> 0.92-0.93 and 1.0 -> 0.25-0.32 px / 0.73-0.78 -> 0.92-0.94 and 0.83 -> 0.24-0.32 px;
        ci-arm 0.00-0.26 -> 0.60-0.76 and 1.5-2.3 -> 0.54-1.55 px / 0.50-0.57 -> 0.70-0.77 and
        1.4-1.9 -> 0.52-1.13 px; body-complex-dark (its turn and reach) 0.45-0.59 -> 0.63-0.78 and
        0.53-0.57 -> 0.39-0.47 px. css, paired to the grey texture (sequence seeds 0-5, mm ± SE),
        from the truth at the flow's old inlier scale (ObjectiveConfig.flow_sigma 1 px):
        arm-clutter -44 ± 22 (lower on 5 of 6; tracked 0.45 -> 0.58), ci-arm -6.6 ± 2.5 (5 of 6),
        ci-body -3.1 ± 2.2, body-complex-dark -3.2 ± 5.4, body-pivot-clutter +5.3 ± 4.7; with
        flow_sigma 0.5 px, which the measurement's lower error allows: arm-clutter -55.5 ± 19.2
        (6 of 6; tracked 0.64), body-pivot-clutter -8.1 ± 2.1 (6 of 6), ci-body -8.3 ± 2.9 (5 of 6),
        body-complex-dark -10.5 ± 10.2, ci-arm -5.9 ± 3.5; from the clicks arm-clutter -52 ± 44
        (4 of 6; tracked 0.45 -> 0.57), body-complex-dark -5.8 ± 4.0 (0.37 -> 0.48),
        body-pivot-clutter -4.3 ± 1.0 (6 of 6), ci-body -4.7 ± 1.6 (5 of 6), ci-arm -5.4 ± 5.5.
        Lucas-Kanade alone on the colour texture (flow_source 'lk', at 1 px), paired to 'lk+dense'
        on it, from the truth: arm-clutter +24 ± 10 (higher on 5 of 6), ci-arm -4.9 ± 4.9, the others
        -2.9 to +2.7: DIS's fill stays.
    lk_specular_free: with lk_colour and a texture (lk_texture_sigma_px > 0), Lucas-Kanade tracks
        on four channels: the three less each pixel's smallest one, and the grey image. Under a
        white light a highlight adds about the same to every channel, so the first three drop it
        (it stays with the light while the surface moves); they also drop the difference between a
        light and a dark shade of one hue, which the grey channel keeps. The three alone, on the
        moving nodes (bench flow's protocol, 'lk+dense', seed 0), measured / true and end-point
        error against the colour texture: ci-arm (frames 3-31) 0.70 -> 0.85 and 1.11 -> 0.79 px,
        body-complex-dark's turn (frames 20-59, seeds 0 / 1) 0.47 -> 0.53 / 0.55 -> 0.60, its
        reach (76-99) 0.30 -> 0.25 px, but arm-clutter (3-31) 0.54 -> 0.92 px; css, paired to the
        colour texture (sequence seeds 0-5, mm ± SE), from the truth: ci-arm -13.1 ± 3.0 (lower on
        5 of 6), arm-clutter -1.0 ± 3.6, body-pivot-clutter -0.4 ± 2.0, body-complex-dark
        -0.2 ± 1.3, ci-body +0.2 ± 2.4; from the clicks: ci-arm -12.4 ± 4.2 (5 of 6; tracked 0.74
        -> 0.81), arm-clutter -9.6 ± 8.0, body-complex-dark -2.1 ± 1.4, ci-body +1.1 ± 4.2,
        body-pivot-clutter +1.4 ± 1.8. With the grey channel as well (this option), paired to the
        colour texture, from the truth: ci-arm -14.0 ± 2.7 (lower on 6 of 6), body-complex-dark
        -7.6 ± 3.2 (6 of 6), arm-clutter +2.6 ± 5.0, body-pivot-clutter +1.0 ± 1.9, ci-body
        +0.2 ± 2.1; from the clicks: ci-arm -12.6 ± 5.0 (5 of 6; tracked 0.74 -> 0.80), arm-clutter
        -18 ± 15 (0.57 -> 0.69), body-complex-dark -6.0 ± 1.6 (6 of 6), ci-body +0.9 ± 3.0,
        body-pivot-clutter +4.2 ± 2.5 (higher on 4 of 6). It costs a fourth channel in every
        track. The default: lower on ci-arm and body-complex-dark both ways, within the spread
        elsewhere (bench flow has the colour texture's rows beside it).
    intensity_sigma_px: Gaussian smoothing of the grey images the photometric motion term compares
        (its reach: a brightness residual linearises over about this many pixels). 3 px against 1,
        with motion_term flow+photometric: one-frame fits from perturbed true poses (ci-body /
        ci-arm, seed 1, 16 draws) end 26 / 6.5 mm from the truth against 23 / 31, and single
        trackers started on the truth drift less (ObjectiveConfig.motion_term). 6 px, wider than
        the stripes, with flow+photometric (css from the truth, sequence seeds 0-5, paired to
        motion_term 'flow', mm ± SE): ci-arm -3.2 ± 3.4, arm-clutter +22 ± 32, body-complex-dark
        +2.8 ± 5.0, ci-body +3.4 ± 3.0, body-pivot-clutter +1.1 ± 1.9: no better.
    contrast_window_px: side of the box window of the local RMS gradient (odd).
    contrast_floor: grey levels per pixel added to the local RMS gradient, so flat noisy regions
        are not amplified into edges.
    edge_scale: contrast-normalised gradient n = |grad| / (local RMS + floor) at which the edge
        energy n / sqrt(n^2 + edge_scale^2) reaches 1/sqrt(2).
    flow_preset: DIS preset of the forward flow, 'ultrafast' | 'fast' | 'medium'.
    backward_preset: DIS preset of the half-resolution backward flow (the consistency check), or
        'matched': the forward flow's preset and settings (finest level one below the forward's, on
        the half-resolution images, as the forward runs there). The coarse default sees little of a
        thin limb's motion, so |f + b| grows with the speed itself and the check flags the fastest
        nodes: on the moving nodes of ci-body and body-pivot-clutter (seeds 0-1, 12 frame pairs) it
        flags 42 / 56 % of them, whose flow is about as good as the rest's (median end-point error
        0.75 / 1.08 px against 0.66 / 0.81) and longer (measured / true 0.69 / 0.73 against 0.33 /
        0.51); 'matched' flags 22 / 24 %, the worse ones (0.77 / 1.33 px against 0.68 / 0.85). On
        ci-arm's fast arm (7-8 px a frame) the fast vectors are wrong (3.6 px), and 'matched', whose
        backward flow errs as the forward one does, lets more of them through. End to end, css over
        six seeds, paired to 'ultrafast', in mm (bench flow-checks at 23ec539, then again after the
        fused contour fit of the initialization, results/flow_checks.md): from the clicks ci-body
        -11 ± 6 and -5 ± 4, ci-body-skinned -15 ± 5 and -7 ± 6, body-pivot-clutter -15 ± 3 and
        -15 ± 5 (tracked 0.83 -> 0.97), body-complex-dark +7 ± 6, arm-clutter -28 ± 24 and +16 ± 34,
        ci-arm +2 ± 24 and -0 ± 19; from the truth ci-body -5 ± 6 and -6 ± 6, ci-body-skinned
        -21 ± 6 and -32 ± 7, body-pivot-clutter -16 ± 5 and -20 ± 3, body-complex-dark +1 ± 9,
        arm-clutter +34 ± 24 and -23 ± 17, ci-arm +0 ± 20 and +27 ± 27.
        Lower on the full-body scenes, within the spread on the arm scenes and body-complex-dark:
        the default, for about 20 % more extraction time (bench flow).
    flow_finest_scale: finest pyramid level of the forward flow (0: full resolution; -1: the
        preset's, level 2 for 'fast', where patches of a quarter-resolution image miss most of a
        pixel-sized motion; bench drift: level 1 lowers the flow error on moving nodes by a quarter
        to a third and the drift of a tracker started on the truth). Level 0 with flow_patch_stride
        4 measures more of the fastest motion (bench flow's speed table: on arm-clutter's nodes
        moving 16-32 px a frame 0.76 of it against 0.46, where the default Lucas-Kanade measurement
        finds 0.15) for about twice the extraction time, but
        css did not follow (sequence seeds 0-5, paired, mm ± SE): from the truth arm-clutter
        -37 ± 22 (lower on 5 of 6), ci-arm -4 ± 6, ci-body, body-pivot-clutter and
        body-complex-dark -0 ± 2, -1 ± 2, +4 ± 6; from the clicks arm-clutter -4 ± 8,
        body-complex-dark -4 ± 4, body-pivot-clutter +6 ± 4. Stride 4 alone, from the truth:
        arm-clutter +4, body-complex-dark +8, the others -5 to -1. There Lucas-Kanade, which the
        default motion measurement prefers, still converges, round trip included, on about no
        motion: the finer flow only fills the nodes it gives up on; and the finer flow alone
        (flow_source 'dense'), from the truth: ci-arm +11 ± 7, arm-clutter +24 ± 26,
        body-complex-dark +0 ± 4. Level 0 with stride 4 under the colour Lucas-Kanade (lk_colour,
        flow_sigma 0.5), from the truth: body-complex-dark +14.7 ± 5.7 (higher on 5 of 6),
        arm-clutter +6 ± 15, ci-arm +1.8 ± 5.7, body-pivot-clutter -1.8 ± 1.2, ci-body +0.0 ± 0.9.
    flow_descent_iterations, flow_refinement_iterations: the forward flow's gradient-descent
        iterations per patch and variational-refinement iterations per level. The 'fast' preset
        has 16 and 5; 12 and 4 measured the same end-point error on the moving nodes of arm-clutter,
        body-pivot-clutter, ci-body and ci-arm (medians 0.40 / 0.34 / 0.78 / 0.67 px against 0.41 /
        0.34 / 0.78 / 0.66) and css the same error over 6 seeds of ci-body and ci-arm (145 / 144 mm
        against 138 / 171), for about 2 ms less per 640x480 frame.
    flow_patch_stride: pixels between the forward flow's patches (the 'fast' preset's 4). 6 measured
        about the same end-point error on the moving nodes (medians 0.38 / 0.33 / 0.75 / 0.75 px on
        arm-clutter, body-pivot-clutter, ci-body and ci-arm against 0.40 / 0.34 / 0.78 / 0.67) and
        css the same error over 6 seeds of ci-body and ci-arm (143 / 148 mm against 145 / 144), for
        30 % less flow time (12.5 against 17.9 ms of one core per 640x480 frame).
    fb_threshold_px, fb_relative: a flow vector f is an outlier where the forward-backward error
        |f(x) + b(x + f(x))|^2 > fb_threshold_px^2 + fb_relative * (|f|^2 + |b|^2).
    brightness_threshold: grey levels (of the smoothed images) by which a flow correspondence may
        violate brightness constancy before it is an outlier.
    boundary_sigma_px: Gaussian smoothing of the outlier map into motion boundaries.
    boundary_saturation: smoothed outlier density at which the boundary strength reaches 1.
    """

    smooth_sigma_px: float = 1.0
    grey: bool = False
    point_tracks: bool = True
    structure_window_px: int = 0
    lk_texture_sigma_px: float = 2.0
    lk_colour: bool = True
    lk_specular_free: bool = True
    intensity: bool = True
    intensity_sigma_px: float = 3.0
    contrast_window_px: int = 15
    contrast_floor: float = 2.0
    edge_scale: float = 1.0
    flow_preset: str = "fast"
    backward_preset: str = MATCHED
    flow_finest_scale: int = 1
    flow_descent_iterations: int = 12
    flow_refinement_iterations: int = 4
    flow_patch_stride: int = 6
    fb_threshold_px: float = 1.0
    fb_relative: float = 0.05
    brightness_threshold: float = 10.0
    boundary_sigma_px: float = 3.0
    boundary_saturation: float = 0.3

    def __post_init__(self):
        src = "feature config"
        positive = ("smooth_sigma_px", "intensity_sigma_px", "contrast_floor", "edge_scale", "fb_threshold_px", "brightness_threshold",
                    "boundary_sigma_px", "boundary_saturation")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(src, name, f"a positive number, got {v!r}")
        v = self.lk_texture_sigma_px
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise InputError(src, "lk_texture_sigma_px", f"a number >= 0 (0: the grey images as they are), got {v!r}")
        if not (isinstance(self.fb_relative, (int, float)) and 0 <= self.fb_relative < 1):
            raise InputError(src, "fb_relative", f"a number in [0, 1), got {self.fb_relative!r}")
        w = self.contrast_window_px
        if not (isinstance(w, int) and w >= 3 and w % 2 == 1):
            raise InputError(src, "contrast_window_px", f"an odd integer >= 3, got {w!r}")
        w = self.structure_window_px
        if not (isinstance(w, int) and (w == 0 or w >= 3)):
            raise InputError(src, "structure_window_px", f"0 (none) or an integer >= 3, got {w!r}")
        # A stride above the patch size (the presets' 8 pixels) would leave pixels in no patch.
        for name, lowest, highest in (("flow_descent_iterations", 1, 100), ("flow_refinement_iterations", 0, 100),
                                      ("flow_patch_stride", 1, 8)):
            v = getattr(self, name)
            if not (isinstance(v, int) and lowest <= v <= highest):
                raise InputError(src, name, f"an integer in [{lowest}, {highest}], got {v!r}")
        fs = self.flow_finest_scale
        if not (isinstance(fs, int) and -1 <= fs <= 4):
            raise InputError(src, "flow_finest_scale", f"an integer in [-1, 4], got {fs!r}")
        if self.flow_preset not in _DIS_PRESETS:
            raise InputError(src, "flow_preset", f"one of {', '.join(_DIS_PRESETS)}, got {self.flow_preset!r}")
        if self.backward_preset not in (*_DIS_PRESETS, MATCHED):
            raise InputError(src, "backward_preset",
                             f"one of {', '.join((*_DIS_PRESETS, MATCHED))}, got {self.backward_preset!r}")


@dataclass(frozen=True)
class FrameFeatures:
    """Feature maps of one frame, all float32 on this frame's pixel grid unless stated.

    edge: (H, W) edge energy in [0, 1), the normalised Sobel magnitude.
    edge_dir: (H, W) direction of the intensity gradient, radians in [0, 2 pi), image axes.
    flow: (H, W, 2) pixels, forward flow from the previous frame to this one, on the *previous*
        frame's grid: a point at x in frame t-1 is at x + flow[x] in frame t (NaN where an oracle's
        flow is undefined; a measured flow is finite everywhere). None for a first frame.
    flow_outlier: (H, W) bool on the previous frame's grid, True where the flow failed the
        forward-backward or the brightness-constancy check or leaves the image (checked at half
        resolution, each value covering a 2x2 block). None for a first frame.
    flow_fb_error: (H, W) pixels on the previous frame's grid, the forward-backward error
        |f(x) + b(x + f(x))| of that check (at half resolution, in full-resolution pixels, each value
        covering a 2x2 block); 0 where the flow is exact (an oracle's). None for a first frame.
    motion_potential: (H, W) S_p in [0, 1]: 0 on motion boundaries, 1 far from them.
    intensity: (H, W) grey levels of this frame, Gaussian-smoothed (FeatureConfig.intensity_sigma_px);
        prev_intensity: (H, W) the previous frame smoothed alike (None for a first frame). The
        photometric motion term (tracker.likelihood) compares them at the model's nodes; both None
        when FeatureConfig.intensity is off.
    grey: (H, W) grey levels of this frame smoothed by FeatureConfig.smooth_sigma_px (what the edges
        are computed from); prev_grey: the previous frame smoothed alike (None for a first frame).
        Part matching (tracker.part_motion) compares them; both None when FeatureConfig.grey is off.
    point_tracks: tracker.point_tracks.PointTracks between the previous frame's and this frame's
        8-bit images for Lucas-Kanade at the nodes ((H, W, 4) specular-free colour and grey, (H, W,
        3) colour or (H, W) grey, FeatureConfig.lk_colour and lk_specular_free: their texture, or
        the images as they are,
        FeatureConfig.lk_texture_sigma_px); it keeps every point's track, so the frame's objectives
        measure each point once. None for a first frame, or when FeatureConfig.point_tracks is off.
    """

    edge: np.ndarray
    edge_dir: np.ndarray
    flow: np.ndarray | None
    flow_outlier: np.ndarray | None
    motion_potential: np.ndarray
    intensity: np.ndarray | None = None
    prev_intensity: np.ndarray | None = None
    flow_fb_error: np.ndarray | None = None
    grey: np.ndarray | None = None
    prev_grey: np.ndarray | None = None
    point_tracks: PointTracks | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) pixels."""
        return self.edge.shape[1], self.edge.shape[0]

    @property
    def has_flow(self) -> bool:
        return self.flow is not None

    def edge_weight(self, k_motion: float) -> np.ndarray:
        """(H, W) float32 edge weights W = 1 - k S_p (eq. 8's W_ie at a matched pixel)."""
        return (1.0 - np.float32(k_motion) * self.motion_potential).astype(np.float32)


def check_rgb(img, source: str, image_size: tuple[int, int] | None) -> np.ndarray:
    """`img` as a contiguous (H, W, 3) uint8 RGB array, or an InputError naming `source` and the field."""
    if not isinstance(img, np.ndarray):
        raise InputError(source, "image", f"a numpy array of shape (H, W, 3), got {type(img).__name__}")
    if np.issubdtype(img.dtype, np.floating) and np.isnan(img).any():
        raise InputError(source, "pixels", "finite values (no NaN); frames are 8-bit RGB")
    if img.ndim < 2:
        raise InputError(source, "channels", f"RGB images of shape (H, W, 3), got {img.shape}")
    return validate_frame(img, image_size or (img.shape[1], img.shape[0]), source)


class FeatureExtractor:
    """Computes FrameFeatures for consecutive frames; holds one DIS instance (not thread-safe).

    `image_size` (W, H), when given, is enforced on every frame.
    """

    def __init__(self, config: FeatureConfig | None = None, image_size: tuple[int, int] | None = None):
        self.config = config or FeatureConfig()
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        # A finest level k >= 1 runs DIS on the half-resolution images (which the backward flow
        # needs anyway) with finest level k - 1, then upsamples as DIS itself does: for k = 1 this
        # equals DIS on the full images to the bit (tests/test_features.py) and skips DIS's own
        # full-resolution pyramid level.
        fs = self.config.flow_finest_scale
        self._forward_on_half = fs >= 1
        self._dis = self._configured_dis(fs - 1 if self._forward_on_half else fs)
        if self.config.backward_preset == MATCHED:
            self._dis_back = self._configured_dis(max(fs - 1, 0) if fs >= 0 else fs)
        else:
            self._dis_back = cv2.DISOpticalFlow_create(_DIS_PRESETS[self.config.backward_preset])
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="forward-flow")
        # (frame, its Lucas-Kanade image) of the last frame: in a sequence that frame is the next one's
        # predecessor.
        self._last_lk: tuple[np.ndarray, np.ndarray] | None = None

    def _configured_dis(self, finest: int):
        """A DIS instance with the forward flow's preset, iterations and stride, at finest level
        `finest` (-1: the preset's)."""
        c = self.config
        dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[c.flow_preset])
        if finest >= 0:
            dis.setFinestScale(finest)
        dis.setGradientDescentIterations(c.flow_descent_iterations)
        dis.setVariationalRefinementIterations(c.flow_refinement_iterations)
        dis.setPatchStride(c.flow_patch_stride)
        return dis

    def extract(self, prev_rgb: np.ndarray | None, rgb: np.ndarray, source: str = "frame", *,
                concurrent: bool = True) -> FrameFeatures:
        """Features of `rgb` (H, W, 3) uint8; flow from `prev_rgb` (same size) when it is given.

        concurrent: run the forward flow (and one of the two outlier checks) in a worker thread
        beside the rest, for a shorter wait; without, the extraction keeps to the calling thread.
        The features are the same either way.
        """
        rgb = check_rgb(rgb, source, self.image_size)
        grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if prev_rgb is None:
            smooth = self._smooth(grey)
            edge, edge_dir = self._edges(smooth)
            return FrameFeatures(edge, edge_dir, None, None, np.ones_like(edge), self._intensity(grey),
                                 grey=smooth if self.config.grey else None)
        prev = check_rgb(prev_rgb, f"{source} (previous frame)", (rgb.shape[1], rgb.shape[0]))
        prev_grey = cv2.cvtColor(prev, cv2.COLOR_RGB2GRAY)
        h, w = grey.shape
        prev_h, cur_h = _half(prev_grey), _half(grey)
        # The forward flow is most of the work and parts of DIS run on one core: when concurrent, it
        # runs beside the edges and the backward flow (OpenCV and the kernels here release the GIL).
        spawn = self._pool.submit if concurrent else _now
        forward = spawn(self._forward_flow, prev_grey, grey, prev_h, cur_h)
        smooth = self._smooth(grey)
        edge, edge_dir = self._edges(smooth)
        flow, outlier_prev, fb_error, outlier_cur = self._flow(prev_h, cur_h, smooth, forward, spawn)
        keep = self.config.grey
        tracks = (PointTracks(self._lk_image(prev, prev_grey), self._lk_image(rgb, grey))
                  if self.config.point_tracks else None)
        if tracks is not None and self.config.structure_window_px:
            tracks.structure(self.config.structure_window_px)
        return FrameFeatures(edge, edge_dir, flow, outlier_prev, self._motion_potential(outlier_cur, (w, h)),
                             self._intensity(grey), self._intensity(prev_grey), fb_error,
                             smooth if keep else None, self._smooth(prev_grey) if keep else None,
                             tracks)

    def _forward_flow(self, prev_grey, grey, prev_h, cur_h) -> np.ndarray:
        """(H, W, 2) float32 forward flow at full resolution."""
        if not self._forward_on_half:
            return self._dis.calc(prev_grey, grey, None)
        flow_h = self._dis.calc(prev_h, cur_h, None)
        return cv2.resize(flow_h * np.float32(2.0), (grey.shape[1], grey.shape[0]), interpolation=cv2.INTER_LINEAR)

    def _lk_image(self, rgb: np.ndarray, grey: np.ndarray) -> np.ndarray:
        """The 8-bit image Lucas-Kanade tracks on, from a frame (H, W, 3) and its grey image (H, W):
        the colour or the grey one (FeatureConfig.lk_colour), as it is or its texture, channel by
        channel (lk_texture_sigma_px; with lk_specular_free, of the frame less its smallest channel
        and of its grey image)."""
        c = self.config
        image = rgb if c.lk_colour else grey
        if c.lk_texture_sigma_px == 0:
            return image
        if self._last_lk is not None and np.array_equal(self._last_lk[0], image):
            return self._last_lk[1]
        source = image
        if c.lk_colour and c.lk_specular_free:
            # (numpy's min over a 3-long last axis is four times slower than the pairwise minimum)
            least = cv2.min(cv2.min(rgb[..., 0], rgb[..., 1]), rgb[..., 2])
            source = cv2.merge([rgb[..., 0] - least, rgb[..., 1] - least, rgb[..., 2] - least, grey])
        log = cv2.LUT(source, _LOG_GREY)
        # In place, the same float32 operations as 128 + gain (log - blur), rounded and clipped.
        detail = cv2.GaussianBlur(log, (0, 0), c.lk_texture_sigma_px)
        np.subtract(log, detail, out=detail)
        np.multiply(detail, np.float32(_TEXTURE_GAIN), out=detail)
        np.add(detail, np.float32(128.0), out=detail)
        np.rint(detail, out=detail)
        np.clip(detail, 0, 255, out=detail)
        texture = detail.astype(np.uint8)
        self._last_lk = (image, texture)
        return texture

    def _smooth(self, grey: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(grey.astype(np.float32), (0, 0), self.config.smooth_sigma_px)

    def _intensity(self, grey: np.ndarray) -> np.ndarray | None:
        """The grey image the photometric term compares, smoothed by intensity_sigma_px (None when
        the config does not ask for it)."""
        if not self.config.intensity:
            return None
        return cv2.GaussianBlur(grey.astype(np.float32), (0, 0), self.config.intensity_sigma_px)

    def _edges(self, smooth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        # Sobel scaled by 1/8: a derivative estimate in grey levels per pixel.
        gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        # Not cv2.magnitude: its SIMD path rounds differently on differently aligned buffers.
        edge, edge_sq = np.empty_like(gx), np.empty_like(gx)
        _magnitude(gx, gy, edge, edge_sq)
        # A separable box filter sums each window directly; cv2.blur's running sums restart per
        # thread stripe, so its result would change in the last bit from run to run.
        box = np.full(c.contrast_window_px, 1.0 / c.contrast_window_px, np.float32)
        local = cv2.sepFilter2D(edge_sq, cv2.CV_32F, box, box, borderType=cv2.BORDER_REFLECT_101)
        _normalise_energy(edge, local, np.float32(c.contrast_floor),
                          np.float32(c.edge_scale**2))
        return edge, cv2.phase(gx, gy)

    def _flow(self, prev_h, cur_h, smooth, forward: Future, spawn) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                            np.ndarray]:
        """Forward flow (full resolution, `forward`'s result), its outliers and forward-backward
        errors on the previous grid (full resolution, from a half-resolution check), and this
        frame's outliers at half resolution."""
        c = self.config
        h, w = smooth.shape
        bwd_h = self._dis_back.calc(cur_h, prev_h, None)
        sigma_h = 0.5 * c.smooth_sigma_px
        prev_sm = cv2.GaussianBlur(prev_h.astype(np.float32), (0, 0), sigma_h)
        cur_sm = _half(smooth)
        fwd = forward.result()
        fwd_h = _half(fwd) * np.float32(0.5)
        thr2 = 0.25 * c.fb_threshold_px**2
        outlier_prev_h, error_prev_h = np.empty(prev_h.shape, np.bool_), np.empty(prev_h.shape, np.float32)
        # The two checks are independent: when concurrent, one runs in the worker thread (nogil kernel).
        other = spawn(_flow_outliers, fwd_h, bwd_h, prev_sm, cur_sm, thr2, c.fb_relative,
                      c.brightness_threshold, outlier_prev_h, error_prev_h)
        outlier_cur, error_cur = np.empty(prev_h.shape, np.bool_), np.empty(prev_h.shape, np.float32)
        _flow_outliers(bwd_h, fwd_h, cur_sm, prev_sm, thr2, c.fb_relative, c.brightness_threshold, outlier_cur,
                       error_cur)
        other.result()
        outlier_prev = cv2.resize(outlier_prev_h.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).view(np.bool_)
        error_prev = cv2.resize(error_prev_h * np.float32(2.0), (w, h), interpolation=cv2.INTER_NEAREST)
        return fwd, outlier_prev, error_prev, outlier_cur

    def _motion_potential(self, outlier_half: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        c = self.config
        density = cv2.GaussianBlur(outlier_half.view(np.uint8).astype(np.float32), (0, 0), 0.5 * c.boundary_sigma_px)
        # S_p = 1 - min(density / saturation, 1) at half resolution, then upsampled (linear maps commute).
        potential = 1.0 - np.minimum(density, np.float32(c.boundary_saturation)) * np.float32(1.0 / c.boundary_saturation)
        return cv2.resize(potential, size, interpolation=cv2.INTER_LINEAR)


def _now(fn, *args) -> Future:
    """fn(*args) run here, as a finished Future (an extraction without its worker thread)."""
    done: Future = Future()
    done.set_result(fn(*args))
    return done


def _half(a: np.ndarray) -> np.ndarray:
    """`a` at half resolution (W // 2, H // 2), area-averaged (DIS builds its pyramid the same way)."""
    return cv2.resize(a, (a.shape[1] // 2, a.shape[0] // 2), interpolation=cv2.INTER_AREA)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _flow_outliers(f, b, img_a, img_b, thr2, rel, brightness, out, error) -> None:
    """out[y, x] = True where the flow f (H, W, 2) from image a to image b is unreliable; error[y, x]
    the forward-backward error |f + b| there (pixels of these images).

    Unreliable: x + f leaves the image; or b (the flow back) sampled at x + f does not undo f
    (|f + b|^2 > thr2 + rel (|f|^2 + |b|^2)); or brightness constancy fails,
    |img_b(x + f) - img_a(x)| > brightness. The last catches occlusions that a smooth flow field
    (DIS interpolates across boundaries) keeps consistent.
    """
    h, w = f.shape[:2]
    # float32 throughout: mixing in float64 costs a fifth of the time here.
    wm, hm, zero = np.float32(w - 1), np.float32(h - 1), np.float32(0.0)
    t2, r, br = np.float32(thr2), np.float32(rel), np.float32(brightness)
    for y in range(h):
        for x in range(w):
            fx, fy = f[y, x, 0], f[y, x, 1]
            tx, ty = np.float32(x) + fx, np.float32(y) + fy
            inside = (tx >= zero) & (ty >= zero) & (tx <= wm) & (ty <= hm)
            tx, ty = min(max(tx, zero), wm), min(max(ty, zero), hm)
            x0, y0 = min(np.int32(tx), w - 2), min(np.int32(ty), h - 2)
            ax, ay = tx - np.float32(x0), ty - np.float32(y0)
            bx0 = b[y0, x0, 0] + ax * (b[y0, x0 + 1, 0] - b[y0, x0, 0])
            bx1 = b[y0 + 1, x0, 0] + ax * (b[y0 + 1, x0 + 1, 0] - b[y0 + 1, x0, 0])
            by0 = b[y0, x0, 1] + ax * (b[y0, x0 + 1, 1] - b[y0, x0, 1])
            by1 = b[y0 + 1, x0, 1] + ax * (b[y0 + 1, x0 + 1, 1] - b[y0 + 1, x0, 1])
            i0 = img_b[y0, x0] + ax * (img_b[y0, x0 + 1] - img_b[y0, x0])
            i1 = img_b[y0 + 1, x0] + ax * (img_b[y0 + 1, x0 + 1] - img_b[y0 + 1, x0])
            bx, by = bx0 + ay * (bx1 - bx0), by0 + ay * (by1 - by0)
            ex, ey = fx + bx, fy + by
            e2 = ex * ex + ey * ey
            error[y, x] = np.sqrt(e2)
            inconsistent = e2 > t2 + r * (fx * fx + fy * fy + bx * bx + by * by)
            mismatch = abs(i0 + ay * (i1 - i0) - img_a[y, x]) > br
            out[y, x] = inconsistent or mismatch or not inside


@numba.njit(cache=True, nogil=True)
def _magnitude(gx, gy, mag, mag_sq) -> None:
    """mag <- sqrt(gx^2 + gy^2) and mag_sq <- mag^2, float32 (H, W), in one pass instead of five
    array operations; each value rounds as numpy's float32 operations would (no fastmath)."""
    x, y, m, q = gx.ravel(), gy.ravel(), mag.ravel(), mag_sq.ravel()
    for i in range(x.size):
        v = np.sqrt(x[i] * x[i] + y[i] * y[i])
        m[i] = v
        q[i] = v * v


# No fastmath: its vectorised reciprocal square roots round differently from the scalar peel
# loop, whose length depends on the buffer's alignment, so features would differ run to run.
@numba.njit(cache=True, nogil=True, error_model="numpy")
def _normalise_energy(mag, local_sq, floor, scale2) -> None:
    """mag <- n / sqrt(n^2 + scale2) in place, n = mag / (local RMS gradient + floor).

    Normalising the gradient (not the image) by the local contrast leaves no side lobes beside an
    edge, and the final map is strictly increasing in n, so maxima along a search line survive.
    """
    a, q = mag.ravel(), local_sq.ravel()
    for i in range(a.size):
        n = a[i] / (np.sqrt(max(q[i], np.float32(0.0))) + floor)  # a running-sum blur can dip below 0
        a[i] = n / np.sqrt(n * n + scale2)
