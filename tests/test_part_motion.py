"""tracker.part_motion: each part's rigid image motion, recovered on synthetic frames with known motion."""

import numpy as np
import pytest

from tracker import part_motion as pm


def _texture(h=120, w=160, seed=0):
    """A smooth random texture (grey levels 0-255), so bilinear sampling is accurate to a fraction of a level."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(0, 255, (h // 4 + 2, w // 4 + 2))
    ys, xs = np.linspace(0, coarse.shape[0] - 1.001, h), np.linspace(0, coarse.shape[1] - 1.001, w)
    uv = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    return pm._bilinear(coarse, uv).reshape(h, w)


def _moved(img, angle, shift, centre):
    """img seen after a rotation by `angle` about `centre` and a translation `shift`: the pixel at
    p in the result shows img at the inverse motion of p."""
    h, w = img.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    x, y = xs - centre[0] - shift[0], ys - centre[1] - shift[1]
    c, s = np.cos(angle), np.sin(angle)
    # part_motion's rotation maps (x, y) -> (c x + s y, -s x + c y); its inverse is the transpose.
    src = np.stack([c * x - s * y + centre[0], s * x + c * y + centre[1]], axis=-1).reshape(-1, 2)
    src = np.clip(src, 0, [w - 1.001, h - 1.001])
    return pm._bilinear(img, src).reshape(h, w)


def _grid_nodes(x0, x1, y0, y1, step=3.0):
    ys, xs = np.mgrid[y0:y1:step, x0:x1:step]
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)


def _apply(angle, shift, centre, uv):
    c, s = np.cos(angle), np.sin(angle)
    x, y = uv[:, 0] - centre[0], uv[:, 1] - centre[1]
    return np.stack([c * x + s * y + centre[0] + shift[0], -s * x + c * y + centre[1] + shift[1]], axis=1)


@pytest.mark.parametrize("angle_deg,shift", [(0.0, (6.4, -3.3)), (10.0, (-4.2, 2.7)), (-17.5, (8.0, 5.5))])
def test_a_textured_part_recovers_its_rigid_motion(angle_deg, shift):
    prev = _texture()
    uv = _grid_nodes(60, 100, 40, 80)
    # part_motion's template is at most MAX_TEMPLATE evenly chosen nodes, whose centroid it rotates about.
    idx = np.linspace(0, len(uv) - 1, pm.MAX_TEMPLATE).astype(np.int64)
    centre = uv[idx].mean(axis=0)
    cur = _moved(prev, np.deg2rad(angle_deg), shift, centre)
    body = np.zeros(len(uv), np.int64)
    ones = np.ones(len(uv), bool)
    motion, matched = pm.part_motion(prev, cur, uv, body, ones, ones)
    assert matched.all()
    truth = _apply(np.deg2rad(angle_deg), shift, centre, uv) - uv
    err = np.linalg.norm(motion - truth, axis=1)
    assert np.median(err) < 0.3 and err.max() < 1.0


def test_two_parts_move_independently_and_an_unseen_node_gets_nothing():
    prev = _texture(seed=1)
    a, b = _grid_nodes(20, 60, 30, 70), _grid_nodes(100, 140, 40, 80)
    uv = np.concatenate([a, b, [[80.0, 100.0]]])
    body = np.r_[np.zeros(len(a)), np.ones(len(b)), [2]].astype(np.int64)
    # Frame t: the left half of the image moved right by 5 px, the right half up by 4 px.
    cur = prev.copy()
    cur[:, 5:80] = prev[:, 0:75]
    cur[:-4, 80:] = prev[4:, 80:]
    seen = np.ones(len(uv), bool)
    seen[-1] = False
    motion, matched = pm.part_motion(prev, cur, uv, body, seen, seen)
    np.testing.assert_array_equal(matched, seen)
    assert np.allclose(motion[body == 0], [5.0, 0.0], atol=0.3)
    assert np.allclose(motion[body == 1], [0.0, -4.0], atol=0.3)
    assert np.isnan(motion[-1]).all()


def test_a_part_with_too_few_visible_nodes_or_on_a_flat_image_gets_no_measurement():
    prev = _texture(seed=2)
    uv = _grid_nodes(60, 100, 40, 80)
    body = np.zeros(len(uv), np.int64)
    seen = np.ones(len(uv), bool)
    few = np.zeros(len(uv), bool)
    few[: pm.MIN_TEMPLATE - 1] = True
    motion, matched = pm.part_motion(prev, prev, uv, body, seen, few)
    assert np.isnan(motion).all() and not matched.any()
    # A flat image matches every motion alike: no unique match.
    flat = np.full_like(prev, 128.0)
    motion, matched = pm.part_motion(flat, flat, uv, body, seen, seen)
    assert np.isnan(motion).all() and not matched.any()
    # The same part on the texture, unmoved: found where it is.
    assert np.allclose(pm.part_motion(prev, prev, uv, body, seen, seen)[0], 0.0, atol=0.05)


def test_a_dense_motion_is_kept_where_it_explains_the_part_as_well_and_replaced_where_not():
    prev = _texture(seed=3)
    a, b, c = _grid_nodes(20, 60, 30, 70), _grid_nodes(100, 140, 40, 80), _grid_nodes(70, 76, 90, 96)
    uv = np.concatenate([a, b, c])
    body = np.r_[np.zeros(len(a)), np.ones(len(b)), np.full(len(c), 2)].astype(np.int64)
    cur = np.roll(prev, (3, 6), axis=(0, 1))              # everything moved by (6, 3) px
    seen = np.ones(len(uv), bool)
    dense = np.zeros((len(uv), 2))
    dense[body == 0] = [6.0, 3.0]                          # right on part 0, short (zero) on part 1
    dense[body == 2] = [1.0, 1.0]                          # part 2 has too few nodes to be matched
    motion, matched = pm.part_motion(prev, cur, uv, body, seen, seen, dense)
    assert not matched[body == 0].any() and matched[body == 1].all() and not matched[body == 2].any()
    np.testing.assert_array_equal(motion[body == 0], dense[body == 0])
    np.testing.assert_array_equal(motion[body == 2], dense[body == 2])
    assert np.allclose(motion[body == 1], [6.0, 3.0], atol=0.3)
