"""Golden tests of the benchmark metrics on hand-built arrays (values worked out by hand)."""

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from simbench.evaluation import metrics as M


def _cloud(rng, T=4, J=6):
    return rng.normal(size=(T, J, 3)) * 0.3 + np.array([0.0, 0.0, 3.0])


def test_mpjpe_offset_mask_and_missing():
    gt = np.zeros((2, 3, 3))
    pred = gt.copy()
    pred[..., 0] += 0.010          # 10 mm everywhere
    pred[1, 2] = [0.0, 0.030, 0.040]  # 50 mm on one joint
    e = M.mpjpe_mm(pred, gt)
    assert e.mean == pytest.approx((5 * 10 + 50) / 6)
    np.testing.assert_allclose(e.per_frame, [10.0, 70.0 / 3])
    np.testing.assert_allclose(e.per_joint, [10.0, 10.0, 30.0])
    mask = np.array([[True, True, True], [True, True, False]])
    assert M.mpjpe_mm(pred, gt, mask).mean == pytest.approx(10.0)
    pred[1, 2] = np.nan            # a missing prediction is masked out, not an error of 0
    e = M.mpjpe_mm(pred, gt)
    assert e.mean == pytest.approx(10.0)
    assert np.isnan(e.per_joint_frame[1, 2])


def test_root_alignment_removes_translation_only():
    rng = np.random.default_rng(0)
    gt = _cloud(rng)
    pred = gt + np.array([0.2, -0.1, 0.5])
    assert M.mpjpe_mm(pred, gt).mean == pytest.approx(np.linalg.norm([200.0, 100.0, 500.0]))
    assert M.mpjpe_root_mm(pred, gt, root=0).mean == pytest.approx(0.0, abs=1e-9)
    pred[:, 1] += [0.0, 0.0, 0.06]  # 60 mm on joint 1 only
    e = M.mpjpe_root_mm(pred, gt, root=0)
    np.testing.assert_allclose(e.per_joint[1], 60.0)
    assert e.mean == pytest.approx(60.0 / gt.shape[1])


def test_along_ray_splits_the_root_aligned_error_by_the_viewing_ray():
    # One frame: the root on the optical axis 3 m away, joint 1 at (0, 0.4, 3) seen along
    # (0, 0.4, 3) / 3.0265, joint 2 at (0.3, 0, 4) seen along (0.3, 0, 4) / 4.0112.
    gt = np.array([[[0.0, 0.0, 3.0], [0.0, 0.4, 3.0], [0.3, 0.0, 4.0]]])
    pred = gt + np.array([0.5, -0.2, 0.1])            # a root offset: aligned away
    pred[0, 1] += [0.0, 0.0, 0.050]                   # 50 mm in depth on joint 1
    pred[0, 2] += [0.040, 0.0, 0.0]                   # 40 mm across the optical axis on joint 2
    e = M.along_ray_mm(pred, gt, root=0)
    np.testing.assert_allclose(e.per_joint_frame[0], [0.0, 50.0 * 3.0 / np.hypot(0.4, 3.0),
                                                      40.0 * 0.3 / np.hypot(0.3, 4.0)])
    assert e.mean < M.mpjpe_root_mm(pred, gt, root=0).mean
    pred[0, 0] = np.nan                               # a missing root counts no joints
    assert np.isnan(M.along_ray_mm(pred, gt, root=0).mean)


def test_root_joint_index():
    assert M.root_joint_index(("pelvis", "spine")) == 0
    assert M.root_joint_index(("spine", "neck", "pelvis")) == 2
    assert M.root_joint_index(("spine", "neck", "r_shoulder")) == 0


def test_pa_mpjpe_removes_similarity():
    rng = np.random.default_rng(1)
    gt = _cloud(rng)
    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    pred = 1.7 * gt @ R.T + np.array([1.0, 2.0, -0.5])
    assert M.mpjpe_mm(pred, gt).mean > 100
    assert M.pa_mpjpe_mm(pred, gt).mean == pytest.approx(0.0, abs=1e-6)


def test_pa_mpjpe_refuses_reflections_and_matches_brute_force():
    rng = np.random.default_rng(2)
    gt = _cloud(rng, T=1, J=7)
    pred = gt * np.array([1.0, 1.0, -1.0])  # the mirror image in depth: no rotation maps it back
    ours = M.pa_mpjpe_mm(pred, gt).mean
    assert ours > 10.0

    def cost(v):
        s, R, t = np.exp(v[0]), Rotation.from_rotvec(v[1:4]).as_matrix(), v[4:]
        return np.sum((s * pred[0] @ R.T + t - gt[0]) ** 2)

    best = min((minimize(cost, np.r_[0.0, rv, 0.0, 0.0, 0.0], method="BFGS") for rv in
                Rotation.random(12, random_state=3).as_rotvec()), key=lambda r: r.fun)
    s, R, t = np.exp(best.x[0]), Rotation.from_rotvec(best.x[1:4]).as_matrix(), best.x[4:]
    brute = np.mean(np.linalg.norm(s * pred[0] @ R.T + t - gt[0], axis=-1)) * 1000
    # Least squares vs mean distance differ slightly; the least-squares costs must agree exactly.
    aligned = M.similarity_align(pred, gt)[0]
    assert np.sum((aligned - gt[0]) ** 2) == pytest.approx(best.fun, rel=1e-5)
    assert ours == pytest.approx(brute, rel=0.05)


def test_pck_and_auc_golden():
    e = np.array([0.0, 75.0, 150.0, 300.0, np.nan])
    assert M.pck(e) == pytest.approx(3 / 4)
    # thresholds 0,5,..,150: e=0 passes 31, e=75 passes 16, e=150 passes 1, e=300 none.
    assert M.pck_auc(e) == pytest.approx(48 / 124)


def test_reprojection_error_px():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pred = np.array([[[0.1, 0.2, 2.0], [0.0, 0.0, -1.0]]])  # second is behind the camera
    gt2d = np.array([[[345.0 + 3, 290.0 + 4], [0.0, 0.0]]])
    err = M.reprojection_error_px(pred, gt2d, K)
    assert err[0, 0] == pytest.approx(5.0)
    assert np.isnan(err[0, 1])
    assert np.isnan(M.reprojection_error_px(pred, gt2d, K, np.array([[False, True]]))[0, 0])


def _limb_seq(gt_dz, pred_dz):
    """A single limb (joint 0 -> joint 1) of unit length with the given child-minus-parent depths."""
    T = len(gt_dz)
    def make(dz):
        j = np.zeros((T, 2, 3))
        j[:, :, 2] = 3.0
        j[:, 1, 2] += dz
        j[:, 1, 0] = np.sqrt(1.0 - np.asarray(dz) ** 2)
        return j
    return make(np.asarray(gt_dz, float)), make(np.asarray(pred_dz, float))


def test_depth_flips_rate_episodes_and_recovery():
    gt_dz = [0.5] * 12
    gt_dz[6] = 0.01                 # near the image plane: not scored (0.01 < 0.05 x 1 m)
    pred_dz = [0.5, 0.5, -0.5, -0.5, -0.5, -0.5, -0.5, 0.5, 0.5, 0.5, -0.5, 0.5]
    gt, pred = _limb_seq(gt_dz, pred_dz)
    f = M.depth_flips(pred, gt, np.array([[0, 1]]))
    np.testing.assert_array_equal(f.state[:, 0], [0, 0, 1, 1, 1, 1, -1, 0, 0, 0, 1, 0])
    assert f.flip_rate[0] == pytest.approx(5 / 11)
    # frames 2..6 flipped (6 unscored carries the flip), right again at 7; frame 10 is a 1-frame blip.
    assert f.episodes == (M.FlipEpisode(0, 2, 5),)
    assert M.recovered_fraction(f.episodes, window=5) == 1.0
    assert M.recovered_fraction(f.episodes, window=4) == 0.0
    assert np.isnan(M.recovered_fraction((), window=4))


def test_flip_lasting_to_the_end_is_unrecovered():
    eps = M.flip_episodes(np.array([0, 0, 1, 1, 1], bool), np.ones(5, bool))
    assert eps == [(2, None)]
    assert M.flip_episodes(np.array([0, 0, 0, 1, 1], bool), np.ones(5, bool)) == []


def test_hypothesis_coverage():
    gt, right = _limb_seq([0.5, 0.5, 0.5, 0.02], [0.5] * 4)
    _, wrong = _limb_seq([0.5] * 4, [-0.5] * 4)
    modes = np.stack([wrong, right], axis=1)           # (T, K=2, J, 3)
    w = np.array([[0.9, 0.1], [0.9, 0.005], [0.9, np.nan], [0.9, np.nan]])
    cov = M.hypothesis_coverage(modes, w, gt, np.array([[0, 1]]), w_min=0.01)
    # frame 0: the right mode is live; 1: too light; 2: padded; 3: limb not scored -> any live mode.
    np.testing.assert_array_equal(cov, [True, False, False, True])


def test_limb_coverage_takes_each_limb_from_any_mode():
    """Two limbs (0 -> 1 and 0 -> 2), two modes each right on one limb only: no single mode covers a
    frame (hypothesis_coverage 0), but every scored (frame, limb) pair is covered by some mode."""
    gt = np.zeros((3, 3, 3))
    gt[..., 2] = 3.0
    gt[:, 1] += [0.8, 0.0, 0.6]       # child 1 behind its parent
    gt[:, 2] += [-0.8, 0.0, 0.6]      # child 2 behind too
    a, b = gt.copy(), gt.copy()
    a[:, 2, 2] = 2.4                  # mode a: limb 2 in front (wrong)
    b[:, 1, 2] = 2.4                  # mode b: limb 1 in front (wrong)
    limbs = np.array([[0, 1], [0, 2]])
    modes = np.stack([a, b], axis=1)
    w = np.array([[0.6, 0.4], [0.6, 0.4], [1.0, np.nan]])
    assert not M.hypothesis_coverage(modes, w, gt, limbs).any()
    # frames 0-1: both limbs covered; frame 2: only mode a is live: limb 1 right, limb 2 wrong -> 5 / 6.
    assert M.limb_coverage(modes, w, gt, limbs) == pytest.approx(5 / 6)
    flat = gt.copy()
    flat[..., 2] = 3.0                # no limb out of the image plane: nothing scored
    assert np.isnan(M.limb_coverage(modes, w, flat, limbs))


def test_best_mode_mpjpe_is_the_closest_live_mode_per_frame():
    gt = np.zeros((2, 2, 3))
    gt[:, 1, 0] = 1.0
    near, far = gt.copy(), gt.copy()
    near[:, 1, 1] += 0.010            # 10 mm off at one of two joints: 5 mm mean
    far[:, 1, 1] += 0.100             # 50 mm mean
    far[:, :, 0] += 5.0               # a translation is removed by the root alignment
    modes = np.stack([far, near], axis=1)
    w = np.array([[0.9, 0.1], [0.995, 0.005]])   # frame 1: the near mode is below w_min
    assert M.best_mode_mpjpe_mm(modes, w, gt, root=0, w_min=0.01) == pytest.approx((5.0 + 50.0) / 2)
    assert np.isnan(M.best_mode_mpjpe_mm(modes, np.full((2, 2), np.nan), gt, root=0))


def test_survival():
    s = M.survival(np.array([10.0, 149.9, 150.0, 20.0, np.nan]))
    np.testing.assert_array_equal(s.tracked, [True, True, False, True, False])
    assert s.fraction == pytest.approx(0.6)
    assert s.first_lost == 2
    assert M.survival(np.array([1.0, 2.0])).first_lost is None
