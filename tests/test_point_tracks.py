"""PointTracks: Lucas-Kanade tracks between a frame pair, each point measured once, independent of
which points share a call."""

import cv2
import numpy as np
import pytest
import skimage.data

import tracker.point_tracks as pt
from tracker.point_tracks import PointTracks

SIZE = (160, 120)


@pytest.fixture(scope="module")
def pair():
    grey = cv2.cvtColor(cv2.resize(skimage.data.astronaut(), SIZE), cv2.COLOR_RGB2GRAY)
    moved = cv2.warpAffine(grey, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    return grey, moved


def _points(rng, n):
    return rng.uniform([20, 20], [SIZE[0] - 20, SIZE[1] - 20], (n, 2))


def test_tracks_follow_a_known_translation(pair):
    uv = _points(np.random.default_rng(0), 200)
    moved, error, ok = PointTracks(*pair).track(uv, 7)
    assert moved.shape == (200, 2) and error.shape == (200,) and ok.dtype == bool
    good = ok & (error < 0.5)
    assert good.mean() > 0.6                                   # not on the photograph's flat patches
    assert np.median(np.linalg.norm(moved[good] - uv[good] - [2.0, 1.0], axis=1)) < 0.05


def test_a_track_depends_on_the_point_alone_not_on_its_company_or_the_order(pair):
    rng = np.random.default_rng(1)
    a, b = _points(rng, 50), _points(rng, 80)
    alone = PointTracks(*pair).track(a, 7)
    later = PointTracks(*pair)
    later.track(b, 7)
    together = later.track(np.concatenate([b[:10], a]), 7)
    for x, y in zip(alone, together):
        np.testing.assert_array_equal(x, y[10:])


def test_each_point_is_tracked_once_per_window(pair, monkeypatch):
    asked = []
    real = cv2.calcOpticalFlowPyrLK

    def counting(prev, cur, pts, nxt, **kw):
        asked.append((len(pts), kw["winSize"]))
        return real(prev, cur, pts, nxt, **kw)

    monkeypatch.setattr(pt.cv2, "calcOpticalFlowPyrLK", counting)
    uv = _points(np.random.default_rng(2), 30)
    tracks = PointTracks(*pair)
    first = tracks.track(np.concatenate([uv, uv[:5]]), 7)      # a repeat within the call: tracked once
    assert asked == [(30, (7, 7))] * 2                          # forward, then back
    again = tracks.track(uv[::-1], 7)
    assert len(asked) == 2                                      # all known: no new call
    for x, y in zip(first, again):
        np.testing.assert_array_equal(x[:30][::-1], y)
    tracks.track(uv[:4], 9)                                     # another window is another measurement
    assert asked[2:] == [(4, (9, 9))] * 2


def test_a_guided_track_is_its_own_measurement_once_per_point_and_guess(pair, monkeypatch):
    asked = []
    real = cv2.calcOpticalFlowPyrLK

    def counting(prev, cur, pts, nxt, **kw):
        asked.append((len(pts), kw["maxLevel"], nxt is not None))
        return real(prev, cur, pts, nxt, **kw)

    monkeypatch.setattr(pt.cv2, "calcOpticalFlowPyrLK", counting)
    uv = _points(np.random.default_rng(4), 20)
    tracks = PointTracks(*pair)
    plain = tracks.track(uv, 7)
    guided = tracks.track(uv, 7, guess=uv + [2.0, 1.0], levels=0)
    assert asked == [(20, pt.LK_LEVELS, False)] * 2 + [(20, 0, True)] * 2
    tracks.track(uv, 7, guess=uv + [2.0, 1.0], levels=0)        # known: no new call
    tracks.track(uv[:3], 7, guess=uv[:3] + [1.0, 1.0], levels=0)  # another guess: measured again
    assert asked[4:] == [(3, 0, True)] * 2
    good = guided[2] & (guided[1] < 0.5)
    assert good.mean() > 0.6
    # Started at the answer, the forward run stays there and the backward one comes home.
    np.testing.assert_allclose(guided[0][good], uv[good] + [2.0, 1.0], atol=0.05)
    assert not np.array_equal(plain[0], guided[0])


def test_images_must_be_one_shape_of_8_bit_levels(pair):
    grey, moved = pair
    with pytest.raises(ValueError, match="uint8"):
        PointTracks(grey.astype(np.float32), moved)
    for other in (moved[:-1], np.dstack([moved] * 3)):
        with pytest.raises(ValueError, match="one shape"):
            PointTracks(grey, other)


def test_colour_images_are_tracked_on_all_their_channels(pair):
    """Three channels carrying the pair's grey levels track as the grey pair does (up to where
    OpenCV's iterations stop: its eigenvalue and step tests scale with the channels)."""
    grey, moved = pair
    uv = _points(np.random.default_rng(4), 100)
    as_grey = PointTracks(grey, moved).track(uv, 7)
    as_colour = PointTracks(np.dstack([grey] * 3), np.dstack([moved] * 3)).track(uv, 7)
    ok = as_grey[2] & as_colour[2]
    assert ok.mean() > 0.6
    gap = np.abs(as_colour[0][ok] - as_grey[0][ok]).max(axis=1)
    assert np.mean(gap < 0.01) > 0.9 and gap.max() < 0.1


def test_structure_tensor_of_stripes_constrains_only_the_motion_across_them():
    """Horizontal stripes, grey level 128 + 60 sin(2 pi y / 8), on three channels: gx = 0 and gy
    about 60 sin(2 pi / 8) cos(.) per channel (Sobel's slope, a central difference), so over a
    7 px window the channels' summed mean of gy^2 is near 3 x half its peak squared and gx^2,
    gx gy are 0."""
    y = np.arange(SIZE[1], dtype=float)[:, None]
    grey = np.repeat(np.clip(128 + 60 * np.sin(2 * np.pi * y / 8), 0, 255).astype(np.uint8), SIZE[0], axis=1)
    img = np.repeat(grey[..., None], 3, axis=2)
    tensor = PointTracks(img, img).structure(7)
    assert tensor.shape == (SIZE[1], SIZE[0], 3) and tensor.dtype == np.float32
    inner = tensor[10:-10, 10:-10]
    np.testing.assert_allclose(inner[..., :2], 0.0, atol=1e-3)
    peak = 60 * np.sin(2 * np.pi / 8)          # the central difference's slope at the sine's steepest
    assert 3 * 0.3 * peak**2 < inner[..., 2].mean() < 3 * 0.7 * peak**2
    np.testing.assert_allclose(PointTracks(grey, grey).structure(7) * 3, tensor, rtol=1e-5, atol=1e-3)  # one channel
    photo = PointTracks(*(np.asarray(p) for p in _photo_pair()))
    assert photo.structure(7) is photo.structure(7)     # computed once per window side


def test_structure_tensor_equals_the_channel_summed_gradient_products_box_filtered():
    """The fused product kernel against numpy's products summed over the channels (exact in
    float32 for 8-bit images, so equal bit for bit), on a photograph's four-channel texture-like
    image and on its grey image, at two window sides."""
    rgb = cv2.resize(skimage.data.astronaut(), SIZE)
    four = np.dstack([rgb, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)])
    for img in (four, four[..., 3].copy()):
        gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=0.125).reshape(SIZE[1], SIZE[0], -1)
        gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=0.125).reshape(SIZE[1], SIZE[0], -1)
        products = np.stack([(gx * gx).sum(-1), (gx * gy).sum(-1), (gy * gy).sum(-1)], -1)
        for window in (5, 7):
            expected = cv2.boxFilter(products, -1, (window, window), normalize=True)
            np.testing.assert_array_equal(PointTracks(img, img).structure(window), expected)


def _photo_pair():
    grey = cv2.cvtColor(cv2.resize(skimage.data.astronaut(), SIZE), cv2.COLOR_RGB2GRAY)
    return grey, grey
