"""The per-frame objective the optimizer and the search algorithms minimise (paper eqs. 3-4).

f(x) = f_o(x) + f_p(x): the robust observation term of tracker.likelihood at the pose x, plus the
model priors of tracker.priors and tracker.interpenetration (sticky stabilisers on the
hard-to-observe DOFs, non-interpenetration when enabled), plus any extra prior terms the caller
passes (e.g. a temporal prior; added after the compiled terms). Joint limits are hard box constraints: `lower`/`upper`, enforced
by the optimizer, all infinite when the config disables them.

A full evaluation runs forward kinematics, node placement and visibility, the edge association,
then the fused likelihood kernel and the priors; a frozen one (below) is one compiled call
(tracker.evaluator). The motion term (`motion_term`: photometric, or eq. 9's flow) needs where each node was in
the previous frame: `x_prev`, the previous frame's pose estimate (the previous frame's image and
the flow from it to this one are in `features`).

The full cost re-labels the nodes and re-associates edges at every pose, so it is only piecewise
smooth: a node changing label or a match appearing moves it in steps that a Gauss-Newton model
cannot predict. `FrameObjective.freeze(x)` is the same cost with the labels and edge assignments of
x held fixed, a smooth function of the pose with exact gradient and Gauss-Newton Hessian, which
the paper's IRLS local fit minimises between re-associations (tracker.irls).

Pixel scales (`sigma`, `search_window_px`) are given for an image `reference_width_px` wide and
scale with the frame's width, so one configuration behaves alike at 320x240 and 640x480.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera
from tracker.evaluator import FrameEvaluator, PartFrames, place_pose, state_buffers
from tracker.features import FrameFeatures
from tracker.interpenetration import InterpenetrationTerm
from tracker.likelihood import (FLOW_OUTLIER_RULES, FLOW_SOURCES, Associations, CostBreakdown, FlowTargets,
                                NodeState, ObservationLikelihood, ObservationParams, flow_targets, lk_flow_targets,
                                part_flow_targets, photometric_templates, track_seen_nodes, with_aperture)
from tracker.priors import PriorTerm, stabiliser_prior
from tracker.robust import POTENTIALS, make_potential
from tracker.settings import Settings, setting
from tracker.visibility import visibility


@dataclass(frozen=True)
class ObjectiveConfig(Settings):
    """Everything that defines a frame objective (a variant's [objective] table)."""

    potential: str = setting("lorentzian", "robust potential of the observation term", choices=tuple(POTENTIALS))
    # Stiffer edges do not hold the arm either: css from the truth (sequence seeds 0-5, paired to 4,
    # mm ± SE), sigma 2: arm-clutter -26 ± 22, but ci-body +5.5 ± 2.6 and body-pivot-clutter
    # +6.3 ± 1.5 (higher on 6 of 6), ci-arm +3.2 ± 2.4, body-complex-dark +2.3 ± 6.8; sigma 3: every
    # scene within its spread (ci-arm -3.8 ± 2.7, arm-clutter -7 ± 20, the others -0 to +4).
    sigma: float = setting(4.0, "inlier scale of the potential, pixels at reference_width_px", min=1e-3)
    nu: float = setting(1.0, "outlier weight nu (back-facing cost; rho'(0) = nu / sigma^2)", min=1e-9)
    # The paper's rule (section 3) sets k_occ a little above a good fit's error per node, which here
    # is 0.07-0.30 nu (median 0.14; the true pose refitted on five scenes). Measured with 0.5 and an
    # interior node without motion at 0.5 too (sequence seeds 0-5, from the clicks, paired to 1.2,
    # mean difference ± SE, mm): css arm-clutter -19 ± 12, body-complex-dark -4 ± 3,
    # body-pivot-clutter -3 ± 1, ci-arm and ci-body from the truth within 2; css-fig6 within 3 on all
    # five; condensation worse on all five (ci-arm +127 ± 48, ci-body +20 ± 15, body-complex-dark
    # +22 ± 24, arm-clutter +55 ± 38, body-pivot-clutter +65 ± 22): its particles are not refitted,
    # so hiding undercuts their fits. 1.2 stays the default, the same for every variant; below 1,
    # hidden nodes out of view cost nu (tracker.likelihood), or the whole body behind the camera
    # becomes a minimum (css-fig6 did that on body-complex-dark at 0.5 before that rule).
    # body-complex-dark's error is a body turn css does not follow: started at the truth (seeds
    # 0-1), the hip line turns +73 degrees in the camera's x-z plane over the sequence, css's -36
    # and -31, and its best of 7 modes errs about as much as its estimate. On seed 0 the
    # estimate costs less than the true pose's basin (each anchored on its own previous pose) in
    # most frames 30-86 (by 25-47 temperature units), mostly through the hidden nodes: at frame
    # 80 it saves 0.049 in occluded and 0.0095 in back-facing nodes (each costing nu), while the
    # truth is cheaper in edges (0.022) and flow (0.036). Back-facing nodes at 0.3 nu with k_occ
    # 0.36 (the paper's rule: both near a good fit's error per node) make the truth's basin the
    # cheaper at frames 40, 60 and 80, yet css from the truth (paired to the defaults, seeds 0-5)
    # is no better: body-complex-dark +2 ± 3, arm-clutter +27 ± 27, body-pivot-clutter -3 ± 2,
    # ci-arm -3 ± 5, ci-body +1 ± 2; k_occ 0.3 alone +2 ± 2, +40 ± 28, -1 ± 1, +0 ± 3, +2 ± 4.
    # The turning torso's nodes move a median 0.64 px a frame there (frames 40-80), and
    # Lucas-Kanade errs by 0.45 px on them, measuring 0.81 of the motion where it has a target.
    # Fed the true image motion (css+oracle-flow, from the truth, seeds 0-5, paired to 1.2), k_occ
    # 0.3 helps: ci-arm -10 ± 9 (lower on 5 of 6; its lost seed 107 -> 52 mm), body-complex-dark
    # -7.2 ± 4.2 (5 of 6), arm-clutter +6.1 ± 4.5. That seed (4) is lost to the hidden nodes: at
    # frame 15 a mode 192 mm off costs 21 temperature units less than one 22 mm off, which is
    # cheaper in flow by 21 units and in unmatched contour nodes by 10 but hides 34 more of its
    # nodes (42 units at 1.2 nu). With the measured motion 0.3 does not help (above), nor with the
    # colour Lucas-Kanade at flow_sigma 0.5 (from the truth, seeds 0-5, paired): arm-clutter
    # +5.5 ± 14.0, body-complex-dark +1.7 ± 11.7, ci-arm -0.3 ± 1.5, ci-body +0.2 ± 0.9,
    # body-pivot-clutter -0.4 ± 2.3.
    k_occ: float = setting(1.2, "occluded-node cost in view, in units of nu (out of view: at least nu)", min=0.0)
    # Why a lost arm is not re-found (ci-arm, sequence seed 0, css from the truth): over frames
    # 7-13 the hand moves 17-32 px a frame in the 320 px image, the estimate's hand ends 145 px off
    # by frame 15 and stays off until frame 30, though the hand moves 2-6 px a frame over 15-24.
    # Frame 15's objective, anchored on the estimate's previous pose: the truth's basin (a
    # 60-evaluation fit from the true pose) costs 0.057 more than the estimate. Node by node: 33
    # nodes that are visible at the estimate with a motion target fitted there turn back-facing
    # in the truth's basin (+0.034), the 211 interior nodes visible in both fit their targets worse
    # there (+0.017: the targets start from the estimate's nodes), and 36 forearm and hand nodes
    # that the anchor did not see come into view without a target (at nu, as they cost hidden),
    # while the edges prefer the truth (17 back-facing nodes become matched contour nodes, -0.014).
    # The truth turns the forearm's measured side away: a pose that shows other nodes than the
    # anchor's loses their fitted motion targets and gains only unmeasured ones. Cheaper unmeasured
    # nodes alone do not change that end to end: k_unmeasured 0.5, css from the truth (sequence
    # seeds 0-5, paired, mm ± SE): ci-arm -4 ± 6, arm-clutter -8 ± 23, ci-body -0.2 ± 2.5,
    # body-pivot-clutter +2.1 ± 2.1, body-complex-dark +3.7 ± 4.4 (tracked 0.49 -> 0.38).
    k_unmeasured: float = setting(1.0, "cost of a visible node without a measurement (no edge in its window, "
                                   "no valid flow), in units of nu", min=0.0)
    # Whether the flagged flow vectors are dropped: measured end to end by bench flow-checks (css,
    # 6 seeds of five scenes, from the truth and from the clicks). Using them too helps where the
    # check flags right vectors (full-body scenes: it flags the fastest, tracker.features
    # FeatureConfig.backward_preset) and hurts where they are wrong (fast arms), so the paper's
    # rejection stays the default. 'weighted' treats the forward-backward error e as the vector's
    # own uncertainty: on the moving nodes of ci-arm's fast arm it is about the true error (median
    # 2.9 against 3.7 px), on the full-body scenes it overstates it (1.5-2.0 against 0.75-1.1 px).
    # Rerun after the initialization's rest prior (paired to 'reject', mm ± SE): from the clicks
    # 'robust' -17 to -26 on the full-body scenes, ci-arm +22 ± 32, arm-clutter -2 ± 29;
    # 'weighted' -12 to -17, ci-arm +30 ± 38, arm-clutter -1 ± 25; from the truth 'robust' -19 to
    # -21 on the full-body scenes, ci-arm +34 ± 36, arm-clutter +7 ± 16. A fast limb's vectors err
    # alike (all short), which no per-vector scale can tell from noise. (Measured with the coarse
    # backward flow, the default until FeatureConfig.backward_preset = 'matched'.) Against the
    # matched check (bench flow-checks rerun): 'robust' from the clicks -4 to -9 on the full-body
    # scenes, arm-clutter -18 ± 19, ci-arm +5 ± 44; from the truth ci-body -9 ± 1, body-pivot-
    # clutter -6 ± 4, but ci-body-skinned +7 ± 5, arm-clutter +21 ± 12, ci-arm +43 ± 35. (All
    # of these with the DIS flow alone, flow_source 'dense'.) Under 'lk+dense', where 'reject' also
    # drops the Lucas-Kanade tracks whose round trip errs by more than lk_fb_threshold_px and lets
    # DIS fill those nodes in, the pattern turns round (bench flow-checks rerun, sequence seeds
    # 0-5, paired, from the truth / from the clicks): 'robust' ci-arm -12.6 ± 5.1 / -9.3 ± 2.6,
    # arm-clutter -45.6 ± 16.6 / -4.5 ± 8.4, but ci-body +3.0 ± 1.4 / +3.6 ± 1.6,
    # body-pivot-clutter +1.7 ± 1.8 / +4.5 ± 1.2, ci-body-skinned +1.7 ± 2.2 / +1.2 ± 3.9;
    # 'weighted' ci-arm -5.7 ± 3.1 / -6.8 ± 2.0, arm-clutter -18.9 ± 20.9 / -44.5 ± 22.9, ci-body
    # +2.1 ± 2.7 / +2.1 ± 3.0, body-pivot-clutter +1.7 ± 1.9 / +2.2 ± 0.6, ci-body-skinned
    # +2.5 ± 2.4 / +2.3 ± 1.9; 'robust' on body-complex-dark (diagnostic runs, the same protocols)
    # +10.8 ± 4.8 (higher on 6 of 6) / -0.6 ± 4.4, and from the truth on seeds 6-11 arm-clutter
    # +5.1 ± 22.0 (its gain on 0-5 does not repeat), ci-arm -29 ± 26, body-complex-dark +9.1 ± 6.6,
    # ci-body +0.6 ± 1.1. Every full-body scene pays, so 'reject' stays. 'weighted' under the
    # aperture-weighted residual (flow_aperture_noise 12), from the truth (seeds 0-5): arm-clutter
    # +10.2 ± 6.8, body-complex-dark +11.5 ± 8.3 (tracked 1.00 -> 0.92), body-pivot-clutter
    # -3.6 ± 3.0, ci-arm +0.6 ± 4.9, ci-body -0.9 ± 0.9. lk_fb_threshold_px 3
    # instead of 1 (from the truth, seeds 0-5): every scene within its spread (arm-clutter -8 ± 19,
    # body-complex-dark +5 ± 7, ci-arm -3.8 ± 3.0, ci-body +1.8 ± 2.0, body-pivot-clutter -1 ± 3).
    # Not kept (no code): a node's motion target dropped where its colour at the anchor in the
    # previous frame (RGB, 5x5 mean) differs by more than 30 grey levels from its colour at the start
    # pose in the first frame. It tells anchor nodes off their own limb (true part maps of seed 0)
    # from those on it (area under the ROC curve 0.93 on ci-arm, 0.96 arm-clutter, 0.73
    # body-complex-dark; at 30 it drops 74-91 % of the off-limb and 3-8 % of the on-limb nodes on
    # the arm scenes). css from the truth, sequence seeds 0-5, paired (mm ± SE): body-pivot-clutter
    # +8.5 ± 2.5 (higher on 6 of 6), ci-body +4.8 ± 2.6, arm-clutter -22 ± 26, ci-arm -0 ± 6,
    # body-complex-dark -0 ± 5: shading and plaid change the on-limb colours too (at 30 the gate
    # drops 33-36 % of ci-body's and body-pivot-clutter's on-limb nodes). On chromaticity (255 r /
    # (r + g + b) and the same for g, gate 20; it drops 4-11 % of those): body-pivot-clutter +4.7 ±
    # 2.6 (higher on 6 of 6), body-complex-dark +3.7 ± 4.9, ci-body +0.3 ± 1.3, arm-clutter -17 ± 20,
    # ci-arm -4.2 ± 4.2.
    flow_outliers: str = setting("reject", "which flow vectors the motion term uses: 'reject', only those passing "
                                 "the flow's forward-backward and brightness checks; 'robust', every one that is "
                                 "defined and lands in the image (the robust potential bounds a wrong one's cost); "
                                 "'weighted', every such one, its residual's scale grown by its own forward-backward "
                                 "error e to sqrt(flow_sigma^2 + e^2)", choices=FLOW_OUTLIER_RULES)
    # Part matching (tracker.part_motion) against DIS: it measures a fast arm's motion (bench flow) and
    # helps on the arm scenes, not on the full-body ones. css, sequence seeds 0-5, paired difference
    # of the root-aligned MPJPE to 'dense' (mm, ± standard error). From the truth, 'parts': ci-arm -30 ± 19 (tracked
    # 0.51 -> 0.85), arm-clutter -33 ± 15, ci-body +18 ± 11, body-pivot-clutter +18 ± 11 (a pivoting
    # body's parts turn in depth, which no 2D rigid motion follows); 'parts+dense', each part keeping
    # DIS where DIS explains its pixels as well: ci-arm -33 ± 15, arm-clutter +5 ± 10, ci-body
    # +10 ± 8, body-pivot-clutter -5 ± 4. From the clicks, after the initialization's rest prior
    # ('parts' / 'parts+dense'): ci-arm -18 ± 12 / -30 ± 7 (seeds 0-35; tracked 0.49 -> 0.62 / 0.67),
    # arm-clutter -42 ± 24 / -39 ± 24, body-complex-dark -14 ± 11 / +6 ± 8, body-pivot-clutter
    # +19 ± 9 / -3 ± 4, ci-body +22 ± 6 / +18 ± 8; 'parts+dense' with DIS kept on the torso, pelvis,
    # head and clavicles: ci-body +10 ± 8, body-pivot-clutter -3 ± 4 (the upper arms and thighs too:
    # +5 ± 7 / -1 ± 3). It helps where a thin limb moves fast and hurts on the slow full-body
    # scenes, at 2-3 times the tracker's time (ci-arm 3 -> 7 s, body-pivot-clutter 11 -> 35 s per
    # 40 frames), so it is an option. 'parts+lk' (the same beside the default 'lk+dense'), from the
    # truth, paired to 'lk+dense' (sequence seeds 0-5): ci-arm -10 ± 5 (lower on 4 of 6),
    # arm-clutter -28 ± 24 (4 of 6), body-complex-dark -3 ± 8, body-pivot-clutter +16 ± 3 and
    # ci-body +41 ± 5 (0 of 6), at 2-3 times css's time per frame; from the clicks arm-clutter
    # -36 ± 26 (4 of 6; tracked 0.45 -> 0.54), body-complex-dark -6 ± 6 (0.37 -> 0.56),
    # body-pivot-clutter +30 ± 5 (0 of 6). Gated, not kept (from the truth): a part's match used
    # only where it moves the part's nodes 8 px or more (median, at 640 px wide; Lucas-Kanade's
    # tracks there find about none of the motion, bench flow) ci-arm -10 ± 5, arm-clutter -5 ± 8,
    # the full-body scenes within 3; only where it lies more than 3 px from Lucas-Kanade's, ci-arm
    # -12 ± 5, arm-clutter -14 ± 13, ci-body +13 ± 4, body-pivot-clutter +8 ± 2.
    # Lucas-Kanade at the nodes (tracker.likelihood.lk_flow_targets, 7 px windows, under 'reject')
    # measures more of the motion than DIS on the moving nodes (bench flow), since its window does
    # not reach into the still background beside a thin limb; where it has no target (a flat or
    # ambiguous window, a failed round trip: 13-46 % of the moving nodes) 'lk+dense' takes DIS's.
    # css, paired to 'dense' (mm ± SE; ci-arm sequence seeds 0-35, the others 0-5, ci-body-skinned
    # 6-11), from the truth / from the clicks: 'lk+dense' ci-arm -59 ± 10 / -33 ± 10 (lower on 34
    # and 32 of 36; tracked 0.53 -> 0.73 / 0.55 -> 0.70), ci-body -7 ± 5 / -1 ± 3, ci-body-skinned
    # -7 ± 8 / -4 ± 6, body-pivot-clutter -3 ± 4 / -11 ± 2 (lower on 6 of 6), body-complex-dark
    # +1 ± 7 / -6 ± 4, arm-clutter +17 ± 30 / +11 ± 11 (within its spread, tracked 0.46 -> 0.38 /
    # 0.39 -> 0.33). 'lk' alone: ci-arm -54 ± 15 / -45 ± 10, but the full-body scenes +0 to +6
    # (ci-body +5 ± 6 / +6 ± 7) and arm-clutter +36 ± 24 / +15 ± 36. 'lk+dense' taking DIS also
    # where Lucas-Kanade moves a node by less than 2 px (at reference_width_px): ci-arm -38 ± 13 /
    # -41 ± 8, the full-body scenes -7 to +0, arm-clutter +12 ± 29 / +9 ± 14. 5 and 9 px windows
    # measured as 7 on ci-arm and ci-body ('lk', seeds 0-5), 11 px worse on ci-arm; 15 px, whose
    # window spans more than one stripe, css from the truth (seeds 0-5, paired): body-complex-dark
    # +5.0 ± 4.7, arm-clutter +28 ± 20 (higher on 4 of 6 each). Lucas-Kanade
    # takes 19-23 ms of a css step on arm-clutter, 47-49 on body-pivot-clutter (each point tracked
    # once per frame, tracker.point_tracks; bench track: css 0.103 / 0.127 s/frame on an AMD EPYC);
    # with all modes' points in one run a frame (TrackingProblem.prepare), 10 ms of a css frame on
    # arm-clutter (seed 0, frames 3-22, under the profiler: 2 OpenCV calls a frame instead of 14).
    flow_source: str = setting("lk+dense", "where the flow term's targets come from: 'dense', the DIS flow (eq. 9, "
                               "its vectors chosen by flow_outliers); 'parts', each body part's own rigid image "
                               "motion matched on the pixels the model covers (tracker.part_motion); "
                               "'parts+dense', a part's match where it explains the part's pixels better than "
                               "the DIS flow does, else the DIS flow under flow_outliers; 'parts+lk', the same beside "
                               "'lk+dense''s targets instead of the DIS flow's; 'lk', pyramidal "
                               "Lucas-Kanade from each node's previous projection (its round trip's error "
                               "in place of the dense checks under flow_outliers); 'lk+dense', Lucas-Kanade's "
                               "target where it has one, else the DIS flow's", choices=FLOW_SOURCES)
    # Not kept (no code): the nodes Lucas-Kanade gives no target filled, before DIS, by their part's
    # motion: the 2D affine map fitted by least squares to the part's Lucas-Kanade targets (a
    # translation where those span less than 2 px across), on parts with 4 targets or more. Why
    # tried: at speed a valid track is about right but few pass, and DIS's fill is short (bench
    # flow). css, paired (mm ± SE), from the truth, sequence seeds 0-5 / 6-11: ci-arm -5.5 ± 4.5 /
    # -29 ± 25, arm-clutter -24 ± 18 / +20 ± 32, body-pivot-clutter +1 ± 2 / +4 ± 3,
    # body-complex-dark -4 ± 7 / +4 ± 8, ci-body +3.5 ± 1.4 / +0.3 ± 0.7. Only on parts whose
    # median track moves 4 px or more (at 640 px wide): ci-arm -13 ± 6 / -32 ± 28 (lower on 9 of
    # 12), arm-clutter -2 ± 7 / +7 ± 16, ci-body -3 ± 1 / -0 ± 1, body-pivot-clutter +2.7 ± 1.2 /
    # +2.6 ± 1.5 (lower on 2 of 12), body-complex-dark +1 ± 1 / +1.5 ± 0.6; but from the clicks
    # (seeds 0-5) ci-arm +9 ± 13, ci-body +4.4 ± 2.7, body-pivot-clutter +2.4 ± 1.0 (lower on 0 of
    # 6), arm-clutter +0 ± 7, body-complex-dark +1 ± 1.
    # On the colour texture (FeatureConfig.lk_colour) at flow_sigma 0.5, from the truth (sequence
    # seeds 0-5, paired, mm ± SE): 9 px windows arm-clutter +21 ± 14, body-complex-dark +11 ± 9,
    # ci-arm +3.5 ± 2.3, body-pivot-clutter -4.2 ± 2.0, ci-body -1.1 ± 1.9; a round trip of 0.5 px
    # arm-clutter +12 ± 5 (higher on 5 of 6), the others -0.7 to +4.3; of 2 px arm-clutter
    # +7.7 ± 12.7, body-complex-dark +8.5 ± 9.4, the others -1.6 to +1.9. Both stay.
    # 5 px windows on the specular-free texture (FeatureConfig.lk_specular_free), from the truth /
    # from the clicks: ci-arm +8.6 ± 2.9 / +7.8 ± 2.9 (higher on 6 and 5 of 6), body-complex-dark
    # +11.4 ± 9.2 / +2.7 ± 1.9, arm-clutter +3.1 ± 9.5 / +10.5 ± 8.9 (tracked 0.69 -> 0.61),
    # body-pivot-clutter +2.1 ± 1.9 / -1.1 ± 2.5, ci-body +0.4 ± 1.1 / -0.6 ± 2.8.
    lk_window_px: int = setting(7, "side of flow_source 'lk''s square windows, pixels", min=3, max=31)
    # A window fixes the motion across its strongest gradient and barely the motion along a stripe
    # (the aperture problem), so each flow residual is weighted by its window's structure tensor G
    # on the images Lucas-Kanade tracks: covariance flow_sigma^2 I + noise^2 G^-1 (tracker.likelihood.
    # with_aperture; G summed over the channels as Lucas-Kanade sums them). Measured on the moving
    # nodes (the true model at the true pose of t-1, frames 3-31 of seed 0, tracks passing the 1 px
    # round trip): the error along G's weak eigenvector is 3-10 times that along the strong one
    # (median 0.25-0.60 px against 0.06-0.15 below 8 px a frame on ci-arm and arm-clutter), and
    # grows as that eigenvalue falls, as noise / sqrt(lambda) with noise 15-35 grey levels across
    # the bins; end to end 12 did better than 6 or 25 (below). css, paired to the isotropic residual (mm ± SE), 12 grey levels, from the truth:
    # body-complex-dark -48 ± 7 (sequence seeds 0-11, lower on 12 of 12; tracked 0.57 -> 0.95),
    # ci-body +3.7 ± 0.7 (seeds 0-11, higher on 10 of 12), arm-clutter -2.6 ± 7.7 (seeds 0-11),
    # ci-arm -1.2 ± 2.6, body-pivot-clutter +1.6 ± 2.9 (seeds 0-5); from the clicks (seeds 0-5)
    # body-complex-dark -13.5 ± 13.2 (tracked 0.51 -> 0.62), arm-clutter +3.3 ± 14.5, ci-arm
    # -1.4 ± 2.4, ci-body +0.7 ± 1.7, body-pivot-clutter +1.0 ± 2.0. 6 grey levels, from the truth
    # (seeds 0-5): body-complex-dark -31 ± 12, ci-body +3.5 ± 2.6, the others -2.5 to +0; 25:
    # body-complex-dark -31 ± 17 (seeds 0-3), ci-body +6.7 ± 1.8, arm-clutter +10 ± 13. Weights
    # relative to each window's strongest direction instead (the anisotropy alone, the flow's overall
    # weight kept), at 12: body-complex-dark -6.5 ± 8.4, ci-body -2.2 ± 2.4: most of the gain is the
    # lower weight of faint windows, which the dark scene's torso has.
    flow_aperture_noise: float = setting(12.0, "brightness noise (grey levels) behind the aperture weighting of each "
                                         "flow residual (tracker.likelihood.with_aperture: along a direction "
                                         "its lk_window_px window barely constrains, the residual counts "
                                         "little); 0: eq. 9's isotropic residual", min=0.0)
    lk_fb_threshold_px: float = setting(1.0, "largest forward-backward error of an 'lk' vector under "
                                        "flow_outliers 'reject', pixels", min=1e-3)
    # The flow residual's inlier scale is the motion measurement's own error. With Lucas-Kanade on
    # the texture images (flow_source 'lk+dense') the median end-point error on the moving nodes
    # (bench flow, at 640 px wide) is 0.55-1.3 px on four of the five scenes and 3.1 on ci-arm's
    # fast arm, median 0.9; 4 px dated from the DIS flow alone. css, sequence seeds 0-5, paired to
    # 4 px (mm ± SE), 1 px from the clicks / from the truth: ci-body -21 ± 6 / -24 ± 4 (lower on
    # 5 and 6 of 6), ci-body-skinned -17 ± 9 / -27 ± 6 (tracked 0.94 -> 1.00), body-pivot-clutter
    # -28 ± 5 from the clicks (6 of 6), body-complex-dark +1 ± 7 (tracked 0.51 -> 0.37), ci-arm
    # +1 ± 4 / +4 ± 3, arm-clutter +17 ± 32 (one seed 230 -> 382 mm, the others -87 to +28). 2 px
    # lies between (ci-body -16 / -14, body-pivot-clutter -23, body-complex-dark -8 with tracked
    # 0.59, arm-clutter +40 ± 31); 8 px is worse (ci-body +29 from the truth, ci-arm +38).
    # On the arm scenes css is far more sensitive to a short flow than to a noisy one (bench
    # flow-oracle, arm-clutter: the true motion 45 mm, times 0.9 121 mm, with 0.5 px of smooth noise
    # 58 mm; on the full-body scenes 0.5 px of noise costs about what 20 % short does: ci-body 39 /
    # 38 mm, body-complex-dark 62 / 71), and the measured motion is short in proportion to its length. Each residual's scale grown with its vector's
    # length m, sqrt(flow_sigma^2 + (0.2 m)^2), so that the edges outweigh a long short vector, did
    # worse (from the truth, sequence seeds 0-5, paired, mm ± SE): arm-clutter +23 ± 32,
    # body-complex-dark +7 ± 5, ci-body +4 ± 2, ci-arm +2 ± 3, body-pivot-clutter +0 ± 1; 0.1 m was
    # worse on 3 of the 4 arm-clutter seeds it ran. The edges alone do not hold a fast arm in clutter.
    # Nor does bounding a wrong vector's pull: a node's flow cost capped at the unmeasured cost (the
    # Lorentzian's 0.5 nu log(1 + s / flow_sigma^2) passes it at 2.5 flow_sigma) or at twice it, no
    # force beyond, did worse (from the truth, sequence seeds 0-5, paired, mm ± SE): cap 1 ci-arm
    # +40 ± 8 (higher on 6 of 6); cap 2 ci-arm +11 ± 3 (6 of 6), arm-clutter +55 ± 15 (6 of 6).
    # A quadratic flow potential (no robustness at all) did too: ci-arm +44 ± 40, arm-clutter
    # +43 ± 42. The Lorentzian's unbounded, slowly growing cost is what holds the arm.
    # What shortens the measured motion on arm-clutter is its striped clothing's aperture, not the
    # tracker's measurement: on the moving nodes (bench flow's protocol, seeds 0-1, frames 2-15)
    # Lucas-Kanade measures 0.81 of the true motion (end-point error 0.70 px); the same scene
    # rendered with loose-plaid clothing 0.94 (0.30 px), with flat lighting 0.85, with tight
    # clothing 0.78; frame t-1 warped by the true motion, with fresh pixel noise of sigma 2 or
    # without, 0.93-0.98. A window on a stripe sees no motion along it. Not kept (no code): each
    # Lucas-Kanade target's component along its window's weak direction (7 px structure tensor of
    # the texture image) moved towards the mode's predicted motion (its last displacement carried
    # on) by 1 - lambda_min / lambda_max. On the true model at the true poses, with the truth's
    # own last motion as the prediction, it lowers the end-point error on arm-clutter from 0.76
    # to 0.32 px (ci-arm 0.80 -> 0.45, ci-body 0.54 -> 0.41). Tracking, where the prediction is
    # the tracker's own last motion, it feeds back (from the truth, seeds 0-5, paired): ci-arm
    # +68 ± 28, body-pivot-clutter +29 ± 5, ci-body +17 ± 3 (higher on 6 of 6 each),
    # arm-clutter +17 ± 18.
    # Lucas-Kanade started where the tracker's last motion carries each node (tracker.point_tracks:
    # through the pyramid a fast thin limb is lost to the still background around it), at full
    # resolution, for the nodes predicted to move 2 px or more whose track from the previous
    # projection has no target ('velocity-fill'). css, paired to 'none' (mm ± SE, sequence seeds
    # 0-5 / 6-11), from the truth: arm-clutter -40 ± 22 / -30 ± 20 (lower on 8 of 12; tracked
    # 0.45 -> 0.58 / 0.31 -> 0.40), ci-arm -8 ± 4 / +2 ± 10, body-pivot-clutter +0 ± 1 / -0 ± 2,
    # ci-body +0 ± 1 / -0 ± 1, body-complex-dark +3 ± 3 / +6 ± 4 (higher on 10 of 12); from the
    # clicks: arm-clutter -9 ± 4 (lower on 5 of 6), ci-arm -3 ± 2 / -6 ± 4, ci-body +7 ± 3 /
    # -1 ± 1, body-complex-dark -1 ± 1, body-pivot-clutter +2 ± 2; 4-5 % more time per frame
    # (arm-clutter, body-pivot-clutter). Not kept: 'velocity' (every node predicted to move 2 px
    # or more re-tracked), from the truth (seeds 0-5) arm-clutter -32 ± 18, ci-arm -17 ± 5 (lower
    # on 5 of 6), but body-complex-dark +8 ± 3 and body-pivot-clutter +5 ± 4; at 4 px ci-arm
    # -8 ± 3, arm-clutter +6 ± 31. 'velocity-fill' at 0.5 px: ci-arm +26 ± 33, ci-body +3 ± 2;
    # at 4 px: from the clicks ci-body -0 ± 1, arm-clutter -7 ± 7, from the truth arm-clutter
    # +7 ± 26 (seeds 0-8). A particle filter predicts nothing and tracks as with 'none'.
    # 'velocity' again under the aperture-weighted flow (flow_aperture_noise 12; sequence seeds
    # 0-5, paired, from the truth / from the clicks): ci-arm -8.9 ± 8.1 / -8.1 ± 6.2, arm-clutter
    # +13.5 ± 9.9 / +11.7 ± 9.1 (tracked 0.64 -> 0.57 / 0.65 -> 0.63), body-complex-dark
    # -3.6 ± 2.2 / -0.3 ± 1.7, body-pivot-clutter -1.4 ± 2.7 / -2.1 ± 3.4, ci-body -0.2 ± 1.2 /
    # -0.4 ± 1.5: still not kept.
    # Not the default: the CI suite's ci-body css (from the clicks, seeds 0-5) goes 51.5 -> 58.8 mm
    # (pa_mpjpe 40.1 -> 46.6) and varies by 6.4 mm (5.8) across OpenCV's dispatch (bench ci-spread,
    # cv-unoptimized: 52.4 / 40.8), so its gates (63 / 49 mm) would no longer hold with the margin
    # of the gate formula; the gates are not loosened. With the colour Lucas-Kanade at flow_sigma
    # 0.5 (from the truth, seeds 0-5, paired): ci-arm -6.7 ± 2.5, body-pivot-clutter +3.8 ± 3.4
    # (higher on 5 of 6), arm-clutter +2.0 ± 8.6, ci-body -1.1 ± 1.5, body-complex-dark +0.4 ± 0.8.
    # With the specular-free colour and grey texture (FeatureConfig.lk_specular_free), from the
    # truth / from the clicks: ci-arm -2.5 ± 2.5 / -3.1 ± 3.3, arm-clutter -8.7 ± 11.0 / -0.6 ± 5.8,
    # body-pivot-clutter -1.1 ± 2.0 / -2.1 ± 2.0, ci-body +1.3 ± 1.6 / -1.2 ± 1.5,
    # body-complex-dark +1.4 ± 0.5 (higher on 5 of 6) / +0.4 ± 1.3: still within the spread.
    lk_guess: str = setting("none", "where Lucas-Kanade starts: 'none', at each node's previous projection; "
                            "'velocity', at its projection in the predicted pose (the tracker's last "
                            "motion carried on); 'velocity-fill', there only where the track from the previous "
                            "projection has no target", choices=("none", "velocity", "velocity-fill"))
    lk_guess_min_px: float = setting(2.0, "predicted motion below which a node starts as with lk_guess 'none', "
                                     "pixels at reference_width_px", min=0.0)
    lk_guess_levels: int = setting(0, "pyramid levels above the image of a guided track", min=0, max=5)
    # Not kept (no code): motion targets only for nodes interior at the previous pose, since a
    # window on a node that was on the contour straddles the background. css, paired (mm ± SE),
    # from the truth, seeds 0-5 / 6-11: arm-clutter -23 ± 18 / -4 ± 4, body-pivot-clutter
    # +1.6 ± 0.9 / +4.3 ± 2.3, body-complex-dark +3 ± 7 / +3.0 ± 1.6, ci-arm -0.4 ± 2.8 /
    # -1.2 ± 4.7, ci-body +0.8 ± 2.1 / +1.1 ± 0.8; from the clicks (seeds 0-5) arm-clutter
    # +4 ± 18, the others -2 to +3 (standard errors 1.6-3.4). Also dropping interior nodes within 3.5 px (at 640 px wide) of a
    # contour node's projection, so that no window reaches outside the model: arm-clutter
    # -30 ± 18 (lower on 5 of 6) but ci-body +19 ± 3 and body-pivot-clutter +27 ± 7 (seeds 0-5,
    # from the truth): too few nodes keep a target on the full-body scenes.
    # Not kept either (no code): guided from the DIS flow instead, each node Lucas-Kanade gives no
    # target tracked again from its DIS target (every defined vector) with one pyramid level, where
    # that moves it 2 px or more. css from the truth (seeds 0-5, paired): ci-arm -3.9 ± 2.7,
    # ci-body -1.2 ± 1.2, body-pivot-clutter -0.6 ± 1.8, body-complex-dark +1.2 ± 1.9,
    # arm-clutter +11 ± 32: nothing beyond the spread.
    # Not kept (no code): each Lucas-Kanade residual weighed by its window's structure tensor G (7 px,
    # Scharr gradients of the texture image at the node's previous projection): A r with A the
    # symmetric root of G / lambda_max, so that a window on a stripe constrains the motion across it
    # only. The aperture is real: on the valid moving nodes (true model at the true pose, seed 0)
    # the median eigenvalue ratio is 0.06-0.10, and the error along the weak direction is 2-5
    # times that along the strong one (body-complex-dark 0.33-0.38 / 0.09-0.18 px, arm-clutter
    # 0.47-0.98 / 0.16-0.23, ci-arm 0.59-1.03 / 0.20-0.24). Yet css from the truth (sequence seeds
    # 0-5, paired, mm ± SE) tracks worse: ci-arm +43 ± 32 (higher on 5 of 6), body-complex-dark
    # +9 ± 6, ci-body +4 ± 2.5, arm-clutter +11 ± 32, body-pivot-clutter -1 ± 2.
    # Nor is the aperture itself what the true motion needs: fed the true motion (css+oracle-flow)
    # with only its component along the gradient on the windows a stripe limits (7 px structure
    # tensor of the previous grey frame, lambda_min < 0.1 lambda_max: 50-65 % of the nodes seen on
    # ci-arm, arm-clutter and body-complex-dark, seed 0, frames 1-11) and none on the flat ones
    # (lambda_max below 1 % of the frame's 99th percentile: 12-30 %), css from the truth (seeds
    # 0-5, paired to the whole true motion, mm ± SE) ci-arm +3 ± 16, body-complex-dark +2 ± 6,
    # arm-clutter +40 ± 19. The same rule on the measured targets did worse (paired to them):
    # body-complex-dark +13.5 ± 5.7 (higher on 5 of 6), ci-arm +16 ± 17, body-pivot-clutter
    # +7.8 ± 3.9, ci-body +4.3 ± 2.6, arm-clutter +9 ± 29; with the flat windows' targets kept,
    # ci-body +5.8 ± 2.1, ci-arm +14 ± 17, the others within 4; on Lucas-Kanade's targets alone
    # (no DIS fill), body-complex-dark +3.8 ± 2.4, ci-body +9.0 ± 3.6, ci-arm +16 ± 19,
    # arm-clutter -11 ± 24, body-pivot-clutter -1.0 ± 1.5. The component a window can see is
    # measured short too: on the moving nodes (true model at the true pose of t-1, seeds 0-1, bench
    # flow's protocol), the median measured / true component along the gradient is 0.58-0.63 on
    # body-complex-dark's stripe-limited windows in its turn (frames 43-53) and 0.68-0.77 on its
    # textured ones, 0.70-0.80 on ci-arm's and 0.86-0.97 on arm-clutter's (frames 3-13); along
    # the stripes 0.07-0.20 on body-complex-dark, 0.42-0.89 on ci-arm, 0.38-0.49 on arm-clutter.
    # Part of body-complex-dark's shortfall is its glossy clothing (highlights stay with the light):
    # rendered with specular off, the same medians are 0.65-0.68 on the stripe-limited windows,
    # 0.84-0.87 on the textured ones and 0.44-0.52 along the stripes, yet css from the truth
    # (seeds 0-5, paired to the scene as it is) is within its spread: -7.7 ± 10.0 mm.
    # 0.5 px since Lucas-Kanade tracks on the colour texture (FeatureConfig.lk_colour), whose
    # end-point error on the moving nodes fell to 0.24-0.47 px on arm-clutter and body-complex-dark
    # (seeds 0-1, bench flow's protocol). css from the truth (sequence seeds 0-5, paired, mm ± SE),
    # colour at 0.5 px against colour at 1 px: arm-clutter -11 ± 9, body-complex-dark -7 ± 10,
    # body-pivot-clutter -13.5 ± 5.0 (lower on 5 of 6), ci-body -5.2 ± 2.2 (5 of 6), ci-arm
    # +0.7 ± 2.8; 0.35 px against 0.5: arm-clutter +10 ± 12, the others -1.5 to -0.6. On the
    # specular-free texture (FeatureConfig.lk_specular_free), 0.4 px against 0.5, from the truth /
    # from the clicks: ci-arm +3.6 ± 2.2 / +1.1 ± 2.0, body-complex-dark -4.4 ± 15.7 / +4.4 ± 1.1
    # (higher on 6 of 6), arm-clutter +1.1 ± 7.0 / +13.9 ± 12.7, ci-body -1.9 ± 2.8 / +0.8 ± 1.7,
    # body-pivot-clutter +0.9 ± 3.4 / -1.6 ± 2.7.
    # Not kept (no code): edges from the colour structure tensor (Di Zenzo's largest eigenvalue over
    # the three channels, its eigenvector's direction) instead of the grey gradient, at 0.5 px:
    # arm-clutter +22 ± 16, body-complex-dark +8.6 ± 7.0, body-pivot-clutter +2.3 ± 1.4, ci-arm
    # -2.6 ± 3.9, ci-body -0.2 ± 2.5.
    # 0.35 px since the aperture weighting (flow_aperture_noise 12), whose weights depend on
    # flow_sigma (kappa = (noise / flow_sigma)^2: at a smaller scale a faint window counts for less
    # beside a textured one). css paired to 0.5 (mm ± SE), from the clicks: body-complex-dark
    # -21.6 ± 6.9 over sequence seeds 0-11 (lower on 12 of 12; tracked 0.77 -> 0.89; seeds 0-5
    # -26.9 ± 12.8, 6-11 -16.3 ± 5.9), arm-clutter -7.2 ± 9.2 over 0-11 (+8.9 ± 5.7 on 0-5,
    # -23.3 ± 15.4 on 6-11), body-pivot-clutter -4.8 ± 3.0 (seeds 0-5, lower on 5 of 6), ci-arm
    # -0.8 ± 0.7, ci-body -1.0 ± 1.7; from the truth: arm-clutter +3.4 ± 4.9, body-complex-dark
    # -2.4 ± 2.6, ci-body -1.3 ± 1.1 (seeds 0-11), body-pivot-clutter -1.9 ± 2.3, ci-arm
    # +0.5 ± 2.1 (seeds 0-5). 0.75 px: body-complex-dark from the truth +44.8 ± 9.2 (higher on 6
    # of 6; tracked 1.00 -> 0.76), from the clicks +3.7 ± 1.8, arm-clutter from the clicks
    # +9.1 ± 7.5, the others within 2.5.
    flow_sigma: float = setting(0.35, "inlier scale of the flow residuals, pixels at reference_width_px", min=1e-3)
    # Wider searches do not follow a fast arm: css from the truth, sequence seeds 0-5, paired to 15
    # (mm ± SE), 25 / 40 px: ci-arm -1 ± 2 / -5 ± 2, arm-clutter +22 ± 23 / +6 ± 7,
    # body-pivot-clutter +7 ± 4 / +7 ± 4, body-complex-dark and ci-body within 3.
    search_window_px: int = setting(15, "half-length of the edge search along contour normals, pixels at "
                                     "reference_width_px", min=1, max=100)
    reference_width_px: int = setting(640, "image width at which sigma and search_window_px are given; they "
                                       "scale with the frame's width (0: use them as they are)", min=0)
    k_motion: float = setting(0.3, "edge weight W = 1 - k S_p (motion-boundary emphasis)", min=0.0, max=1.0)
    edge_threshold: float = setting(0.3, "minimum edge energy of a match", min=0.0, max=1.0)
    orientation_tol_deg: float = setting(45.0, "largest angle between a match's gradient and the contour normal",
                                          min=0.0, max=90.0)
    contour_cos: float = setting(0.2, "|cos(normal, ray)| below which a visible node is on the contour",
                                  min=0.0, max=1.0)
    second_order_hessian: bool = setting(False, "clamped rho' + 2 s rho'' weights instead of IRLS rho'")
    use_flow: bool = setting(True, "a motion term for visible interior nodes (motion_term says which)")
    # Which motion term is the default was decided end to end. Started on the truth (bench drift's
    # protocol: robust-single-limits, true subject, 16 frames, sequence seeds 0-5; mean MPJPE
    # ci-arm / ci-body) the brightness term helps: flow 146 / 75 mm, photometric 154 / 82,
    # flow+photometric 75 / 71. From the clicks (css, 40 frames, seeds 0-5, root-aligned MPJPE) it
    # does not: flow 163 / 95 mm, flow+photometric 244 / 109 (photometric_sigma 16) and 180 / 98
    # (32). After the initialization's rest prior (sigma 16, paired difference to 'flow' ± SE):
    # ci-arm -22 ± 10 (seeds 8-35, lower on 26 of 28), arm-clutter +3 ± 24, ci-body +10 ± 6,
    # body-pivot-clutter -8 ± 4, body-complex-dark +5 ± 5 (seeds 0-5). The striped and plaid clothes
    # give brightness periodic minima a stripe apart, which a model started a few pixels off (the
    # fitted proportions are not the subject's) locks onto; the dense flow is biased short (bench
    # flow: 0.46-0.98 of the true motion) but has one basin. Neither term helps on every scene.
    # Beside Lucas-Kanade (flow_source 'lk+dense'), flow+photometric from the truth (sequence seeds
    # 0-5, paired): arm-clutter -14 ± 11, body-complex-dark -1 ± 8, body-pivot-clutter +0 ± 3,
    # ci-body -1 ± 2, ci-arm +28 ± 27 (lower on 2 of 6), at 1.7-2 times the time per frame.
    motion_term: str = setting("flow", "how the motion from the previous pose is measured: 'flow' "
                                "(eq. 9's dense flow residuals), 'photometric' (brightness constancy of the model's "
                                "nodes) or both, summed per node", choices=("flow", "photometric", "flow+photometric"))
    photometric_sigma: float = setting(16.0, "inlier scale of the brightness residuals, grey levels", min=1e-3)
    use_limits: bool = setting(True, "joint limits as hard box constraints")
    use_interpenetration: bool = setting(True, "non-interpenetration prior between body parts")
    interpenetration_weight: float = setting(1.0, "weight of the interpenetration prior", min=0.0)
    # The stabiliser is the largest single term that pulls a fit started at the true pose off it
    # (ci-body, ci-arm: 10 and 4 of the 18 and 9 temperature units a 60-evaluation fit from q_t,
    # anchored at q_{t-1}, gains; the generated motions twist the spine by up to 0.5 rad and push
    # the clavicle forward by up to 0.4). Yet css tracks worse without it or with a wider core
    # (0.3 rad): from the clicks, paired over six seeds, arm-clutter +26 +- 9 / +40 +- 10 mm, ci-body
    # +4 +- 4 / +8 +- 4, body-pivot-clutter +2 +- 5 / -2 +- 3, body-complex-dark -4 +- 8 / -1 +- 11;
    # from the truth ci-arm +24 +- 14 / +29 +- 19 (measured with the coarse backward flow).
    use_stabiliser: bool = setting(True, "sticky prior on the hard-to-observe DOFs (spine, clavicles)")
    stabiliser_weight: float = setting(0.01, "weight of each stabilised DOF's Lorentzian", min=0.0)
    stabiliser_sigma: float = setting(0.1, "width of the stabiliser's sticky core, radians", min=1e-6)

    @property
    def motion_terms(self) -> tuple[str, ...]:
        """The motion terms this config evaluates: () without use_flow, else motion_term's parts."""
        return tuple(self.motion_term.split("+")) if self.use_flow else ()

    def pixel_scale(self, image_width: int | None) -> float:
        """The factor on the pixel settings for frames `image_width` pixels wide (None: 1, unscaled)."""
        if image_width is None or self.reference_width_px <= 0:
            return 1.0
        return image_width / self.reference_width_px

    def observation_params(self, image_width: int | None = None) -> ObservationParams:
        """The observation settings for frames `image_width` pixels wide (None: unscaled)."""
        scale = self.pixel_scale(image_width)
        window = max(2, int(round(self.search_window_px * scale)))
        return ObservationParams(make_potential(self.potential, self.sigma * scale, self.nu), self.k_occ,
                                 window, self.k_motion, self.edge_threshold,
                                 self.orientation_tol_deg, self.second_order_hessian, self.k_unmeasured,
                                 self.flow_sigma * scale, self.photometric_sigma)


def _model_frames(state: NodeState, parts: PartFrames) -> tuple:
    """The camera-frame model as InterpenetrationTerm's *_frames methods take it."""
    return state.positions, parts.rotations, parts.centres, state.axes, state.anchors


@dataclass(frozen=True)
class ObjectiveBreakdown:
    """A frame objective's value split into its terms (all in the objective's units).

    observation: the likelihood's CostBreakdown; priors: the prior terms (stabiliser and any
    extra ones); interpenetration: the non-interpenetration prior (0 when disabled).
    """

    observation: CostBreakdown
    priors: float
    interpenetration: float

    @property
    def total(self) -> float:
        return self.observation.total + self.priors + self.interpenetration

    def as_dict(self) -> dict[str, float]:
        """Every term by name, the observation's terms first."""
        return {**self.observation.as_dict(), "priors": self.priors, "interpenetration": self.interpenetration}


def motion_targets(config: ObjectiveConfig, camera: Camera, features: FrameFeatures, prev_positions_cam: np.ndarray,
                   prev_labels: np.ndarray, node_body: np.ndarray, guess_positions_cam: np.ndarray | None = None
                   ) -> FlowTargets:
    """Eq. 9's targets of the nodes seen at the previous pose (prev_positions_cam (N, 3), prev_labels
    (N,), node_body (N,)), measured as config.flow_source says, under config.flow_outliers, each
    residual weighted by its window's aperture where config.flow_aperture_noise > 0."""
    def dense(outliers: str) -> FlowTargets:
        return flow_targets(camera, features, prev_positions_cam, prev_labels, outliers=outliers)

    def lk(outliers: str, fill: bool) -> FlowTargets:
        scale = config.pixel_scale(features.image_size[0])
        return lk_flow_targets(camera, features, prev_positions_cam, prev_labels, outliers=outliers,
                               window_px=config.lk_window_px, fb_threshold_px=config.lk_fb_threshold_px, dense=fill,
                               guess_positions_cam=guess_positions_cam, guess_min_px=config.lk_guess_min_px * scale,
                               guess_levels=config.lk_guess_levels, guess_fill_only=config.lk_guess == "velocity-fill")

    def measured() -> FlowTargets:
        source = config.flow_source
        if source in ("lk", "lk+dense"):
            return lk(config.flow_outliers, source == "lk+dense")
        if source == "parts":
            return part_flow_targets(camera, features, prev_positions_cam, prev_labels, node_body)
        if source == "parts+dense":
            fallback = (dense("robust"), dense(config.flow_outliers))
        elif source == "parts+lk":
            fallback = (lk("robust", True), lk(config.flow_outliers, True))
        else:
            return dense(config.flow_outliers)
        return part_flow_targets(camera, features, prev_positions_cam, prev_labels, node_body, fallback=fallback)

    targets = measured()
    if config.flow_aperture_noise > 0.0 and features.point_tracks is not None:
        targets = with_aperture(targets, camera, features, prev_positions_cam, prev_labels,
                                window_px=config.lk_window_px, noise=config.flow_aperture_noise,
                                sigma_px=config.flow_sigma * config.pixel_scale(features.image_size[0]))
    return targets


def _node_labels(model: BodyModel, state: NodeState, parts: PartFrames, semi_axes: np.ndarray,
                 contour_cos: float) -> np.ndarray:
    """(N,) visibility labels of the camera-frame model (state, parts); semi_axes: (P, 3) contiguous."""
    return visibility(state.positions, state.normals, model.node_body, model.node_neighbours, parts.centres,
                      parts.rotations, semi_axes, contour_cos)


def _nodes_at(model: BodyModel, camera: Camera, x: np.ndarray, semi_axes: np.ndarray,
              contour_cos: float) -> tuple[np.ndarray, np.ndarray]:
    """((N, 3) camera-frame nodes, (N,) their visibility labels) of the model at pose x (D,)."""
    state, parts = state_buffers(model, None)
    place_pose(model, camera, np.asarray(x, dtype=float), state, parts)
    return state.positions, _node_labels(model, state, parts, semi_axes, contour_cos)


# The flow sources whose targets come from features.point_tracks (without a guess).
_TRACKED_SOURCES = ("lk", "lk+dense", "parts+lk")


def measure_motion(model: BodyModel, camera: Camera, features: FrameFeatures, anchors: np.ndarray,
                   config: ObjectiveConfig) -> None:
    """Measure now, at once, what FrameObjectives of this frame anchored on each of `anchors` (K, D)
    (their x_prev) will ask of features.point_tracks (likelihood.track_seen_nodes). It changes none
    of their values; they then find their tracks already made. A no-op unless config's flow term
    uses Lucas-Kanade and the frame has a predecessor."""
    if not ("flow" in config.motion_terms and features.has_flow and config.flow_source in _TRACKED_SOURCES):
        return
    semi_axes = np.ascontiguousarray(model.shape.values[:, :3])
    track_seen_nodes(camera, features, [_nodes_at(model, camera, x, semi_axes, config.contour_cos)
                                        for x in np.asarray(anchors, dtype=float).reshape(-1, model.ndof)],
                     config.lk_window_px)


def interpenetration_term(model: BodyModel, config: ObjectiveConfig) -> InterpenetrationTerm:
    """The non-interpenetration prior a FrameObjective of `model` under `config` uses."""
    return InterpenetrationTerm(model, weight=config.interpenetration_weight)


class FrameObjective:
    """The objective of one frame over the joint vector x (model.ndof,), objective protocol.

    model: the subject's BodyModel; camera: the sequence camera; features: this frame's
    FrameFeatures; x_prev: (D,) previous frame's pose estimate (flow anchors), or None (first frame,
    or no flow); config: ObjectiveConfig; priors: extra PriorTerms (each with dim == model.ndof).
    Attributes: dim, lower, upper ((D,), +-inf where unbounded), n_evals (cost evaluations so far,
    including those of frozen views).
    """

    def __init__(self, model: BodyModel, camera: Camera, features: FrameFeatures, x_prev: np.ndarray | None = None,
                 config: ObjectiveConfig | None = None, priors: Sequence[PriorTerm] = (), *,
                 interpenetration: InterpenetrationTerm | None = None, x_pred: np.ndarray | None = None):
        self.model, self.camera, self.features = model, camera, features
        self.config = config = config or ObjectiveConfig()
        self.dim = model.ndof
        if config.use_limits:
            self.lower, self.upper = model.lower.copy(), model.upper.copy()
        else:
            self.lower, self.upper = np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
        for p in priors:
            if p.dim != self.dim:
                raise ValueError(f"prior term has dim {p.dim}, the objective {self.dim}")
        self.priors: tuple[PriorTerm, ...] = tuple(priors)
        if config.use_stabiliser:
            self.priors += (stabiliser_prior(model.spec, sigma=config.stabiliser_sigma, weight=config.stabiliser_weight),)
        self.interpenetration = None
        if config.use_interpenetration:
            # Its set-up samples every part's surface (~10 ms), so a tracker passes one term built
            # for the model once and reuses it on every frame.
            if interpenetration is None:
                interpenetration = interpenetration_term(model, config)
            elif interpenetration.model is not model or interpenetration.weight != config.interpenetration_weight:
                raise ValueError("interpenetration term was built for another model or weight")
            self.interpenetration = interpenetration
        self._semi_axes = np.ascontiguousarray(model.shape.values[:, :3])
        flow = photometric = None
        if config.motion_terms and features.has_flow and x_prev is not None:
            prev_positions, prev_labels = _nodes_at(model, camera, x_prev, self._semi_axes, config.contour_cos)
            if "flow" in config.motion_terms:
                guess = None
                if x_pred is not None and config.lk_guess != "none":
                    pred, pred_parts = state_buffers(model, None)
                    place_pose(model, camera, np.asarray(x_pred, dtype=float), pred, pred_parts)
                    guess = pred.positions
                flow = motion_targets(config, camera, features, prev_positions, prev_labels, model.node_body, guess)
            if "photometric" in config.motion_terms:
                photometric = photometric_templates(camera, features, prev_positions, prev_labels)
        self.likelihood = ObservationLikelihood(camera, features, model.tree.ancestor,
                                                config.observation_params(features.image_size[0]), flow, photometric)
        # The evaluator compiles the stabiliser and the interpenetration prior in; other terms are
        # added after its call.
        stabiliser = self.priors[-1] if config.use_stabiliser else None
        self._extra_priors = self.priors[:-1] if config.use_stabiliser else self.priors
        self.evaluator = FrameEvaluator(model, camera, self.likelihood, stabiliser, self.interpenetration)
        self.n_evals = 0

    def _labels(self, state: NodeState, parts: PartFrames) -> np.ndarray:
        return _node_labels(self.model, state, parts, self._semi_axes, self.config.contour_cos)

    def _state(self, x: np.ndarray) -> tuple[NodeState, PartFrames]:
        """(NodeState, part frames), both in the camera frame, at joint vector x (D,) contiguous
        float64, with the visibility labels of that pose; fresh arrays."""
        state, parts = state_buffers(self.model, None)
        self.evaluator.place(x, state, parts)
        return dataclasses.replace(state, labels=self._labels(state, parts)), parts

    def _check(self, x) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {x.shape}")
        return x

    def _priors_cost(self, x: np.ndarray, state: NodeState, parts: PartFrames) -> float:
        f = sum(p.cost(x) for p in self.priors)
        if self.interpenetration is not None:
            f += self.interpenetration.cost_frames(*_model_frames(state, parts))
        return float(f)

    def _add_priors(self, x, state: NodeState, parts: PartFrames, f, g, H):
        """The priors added to the observation term's (f, g, H); g and H are updated in place."""
        for p in self.priors:
            f = f + p.add_to(x, g, H)
        if self.interpenetration is not None:
            f = f + self.interpenetration.add_frames_to(*_model_frames(state, parts), g, H)
        return float(f), g, H

    def cost(self, x: np.ndarray) -> float:
        x = self._check(x)
        self.n_evals += 1
        state, parts = self._state(x)
        return float(self.likelihood.cost(state)) + self._priors_cost(x, state, parts)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        x = self._check(x)
        self.n_evals += 1
        state, parts = self._state(x)
        f, g, H = self.likelihood.cost_grad_hess(state)
        return self._add_priors(x, state, parts, f, g, H)

    def breakdown(self, x: np.ndarray) -> "ObjectiveBreakdown":
        """The full cost at x (labels and edges re-associated there) split into its terms."""
        x = self._check(x)
        state, parts = self._state(x)
        obs = self.likelihood.breakdown(state, self.likelihood.associate(state))
        inter = 0.0 if self.interpenetration is None else self.interpenetration.cost_frames(
            *_model_frames(state, parts))
        return ObjectiveBreakdown(obs, float(sum(p.cost(x) for p in self.priors)), float(inter))

    def freeze(self, x: np.ndarray) -> "FrozenFrameObjective":
        """This objective with the node labels and edge assignments of pose x held fixed."""
        x = self._check(x)
        state, parts = self._state(x)
        return FrozenFrameObjective(self, x, state.labels, self.likelihood.associate(state), (state, parts))


class FrozenFrameObjective:
    """A FrameObjective with labels (N,) and Associations fixed at the anchor pose `x_anchor` (D,).

    Objective protocol (dim, lower, upper, cost, cost_grad_hess), smooth in x: visibility and the
    edge search are not re-run, so an evaluation is forward kinematics, node placement, the
    likelihood kernel and the priors, in one compiled call (tracker.evaluator). At x_anchor it
    equals the full objective.
    """

    def __init__(self, parent: FrameObjective, x_anchor: np.ndarray, labels: np.ndarray, assoc: Associations,
                 anchor_state: tuple[NodeState, PartFrames]):
        self.parent, self.x_anchor, self.labels, self.assoc = parent, x_anchor.copy(), labels, assoc
        self._anchor_bytes = self.x_anchor.tobytes()
        self.dim, self.lower, self.upper = parent.dim, parent.lower, parent.upper
        self._at_anchor: tuple[float, np.ndarray, np.ndarray] | None = None
        # The labels, associations and the anchor's state (so that the first evaluation, at the
        # anchor, needs no forward kinematics) in the evaluator's record, with a scratch state
        # that every other evaluation places the model into.
        self.record = parent.evaluator.frozen(labels, assoc, anchor_state)
        """The evaluator's FrozenData of this view."""

    @property
    def unmoved_prefix(self) -> tuple[int, float] | None:
        """(P, their cost): the P leading nodes on bodies no DOF moves, which evaluations after the
        first skip (their cost cannot change); None before the first evaluation."""
        return self.record.prefix

    def _run(self, x: np.ndarray, derivs: bool, at_anchor: bool = False):
        p = self.parent
        x = p._check(x)
        p.n_evals += 1
        ev = p.evaluator
        if not derivs:
            f = ev.frozen_cost(self.record, x, at_anchor)
            return f + sum(q.cost(x) for q in p._extra_priors) if p._extra_priors else f
        f, g, H = ev.frozen_cost_grad_hess(self.record, x, at_anchor)
        for q in p._extra_priors:
            f = f + q.add_to(x, g, H)
        return f, g, H

    def _is_anchor(self, x) -> bool:
        # The same bytes, so the same evaluation to the bit; a fifth of the cost of an array
        # comparison, which ran once per evaluation.
        a = self.x_anchor
        return (isinstance(x, np.ndarray) and x.dtype == a.dtype and x.shape == a.shape
                and x.tobytes() == self._anchor_bytes)

    def cost(self, x: np.ndarray) -> float:
        at_anchor = self._is_anchor(x)
        if at_anchor and self._at_anchor is not None:
            return self._at_anchor[0]
        return self._run(x, False, at_anchor)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        # The anchor's evaluation is kept: every IRLS round starts its optimizer run there.
        at_anchor = self._is_anchor(x)
        if at_anchor and self._at_anchor is not None:
            f, g, H = self._at_anchor
            return f, g.copy(), H.copy()
        out = self._run(x, True, at_anchor)
        if at_anchor:
            self._at_anchor = (out[0], out[1].copy(), out[2].copy())
        return out
