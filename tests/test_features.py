"""Image features: edge energy and direction, DIS flow with its forward-backward outlier map,
motion boundaries, and input validation."""

import cv2
import numpy as np
import pytest
import skimage.data

from tracker.errors import InputError
from tracker.features import FeatureConfig, FeatureExtractor

SIZE = (640, 480)


def photo(name="astronaut"):
    img = getattr(skimage.data, name)()
    if img.ndim == 2:
        img = np.dstack([img] * 3)
    return cv2.resize(img[..., :3], SIZE)


def shifted(img, dx, dy):
    return cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), SIZE, borderMode=cv2.BORDER_REFLECT)


def test_edge_energy_peaks_on_a_step_edge():
    img = np.full((SIZE[1], SIZE[0], 3), 30, np.uint8)
    img[:, 400:] = 200  # dark -> bright along +x, edge between columns 399 and 400
    f = FeatureExtractor(image_size=SIZE).extract(None, img)
    assert f.edge.dtype == np.float32 and f.edge.shape == (SIZE[1], SIZE[0])
    row = f.edge[240]
    assert set(np.argsort(row)[-2:]) == {399, 400}
    assert row[399] > 0.8 and row.max() < 1.0
    assert np.abs(row[:390]).max() < 1e-3 and np.abs(row[410:]).max() < 1e-3, "no side lobes"
    # intensity gradient points along +x (direction 0 mod 2 pi); the reversed step points along -x
    d = f.edge_dir[240, 400]
    assert min(d, 2 * np.pi - d) < 1e-3
    f2 = FeatureExtractor(image_size=SIZE).extract(None, 255 - img)
    assert abs(f2.edge_dir[240, 400] - np.pi) < 1e-3
    np.testing.assert_allclose(f2.edge, f.edge, atol=1e-6)


def test_edge_energy_is_contrast_normalised():
    img = np.full((SIZE[1], SIZE[0], 3), 100, np.uint8)
    img[:, 200:] = 110   # faint edge
    img[:, 450:] = 250   # strong edge (far from the faint one)
    f = FeatureExtractor(image_size=SIZE).extract(None, img)
    faint, strong = f.edge[240, 195:205].max(), f.edge[240, 445:455].max()
    assert faint > 0.5 and strong > faint  # a 10-grey-level edge still counts, but less


def test_first_frame_has_no_flow_and_uniform_potential():
    f = FeatureExtractor(image_size=SIZE).extract(None, photo())
    assert not f.has_flow and f.flow is None and f.flow_outlier is None
    np.testing.assert_array_equal(f.motion_potential, 1.0)
    np.testing.assert_allclose(f.edge_weight(0.3), 0.7)


def test_flow_recovers_a_known_translation():
    a = photo()
    f = FeatureExtractor(image_size=SIZE).extract(a, shifted(a, 3.0, -2.0))
    assert f.flow.shape == (SIZE[1], SIZE[0], 2) and f.flow.dtype == np.float32
    inner = (slice(40, -40), slice(40, -40))
    ok = ~f.flow_outlier[inner]
    assert ok.mean() > 0.9
    err = np.linalg.norm(f.flow[inner][ok] - [3.0, -2.0], axis=1)
    assert np.median(err) < 0.2
    assert np.mean(err < 0.5) > 0.9


def slid(background, patch, y0, x0, dx):
    """(previous, current) frames: `patch` pasted on `background` at (y0, x0), then dx px right."""
    h, w = patch.shape[:2]
    prev, cur = background.copy(), background.copy()
    prev[y0:y0 + h, x0:x0 + w] = patch
    cur[y0:y0 + h, x0 + dx:x0 + dx + w] = patch
    return prev, cur


def test_outliers_and_motion_boundaries_at_an_occlusion():
    """A textured square slides 8 px right over a static photograph: the covered and uncovered
    strips fail the forward-backward check, and the motion potential dips along the square's sides."""
    bg = photo("astronaut")
    patch = cv2.resize(photo("chelsea"), (160, 160))
    y0, x0, dx = 160, 240, 8
    prev, cur = slid(bg, patch, y0, x0, dx)
    f = FeatureExtractor(image_size=SIZE).extract(prev, cur)
    rows = slice(y0 + 20, y0 + 140)
    covered = f.flow_outlier[rows, x0 + 160:x0 + 160 + dx]      # background hidden in the new frame
    far = f.flow_outlier[rows, 40:200]                           # static background, far away
    inside = f.flow_outlier[rows, x0 + 30:x0 + 130]
    assert covered.mean() > 0.3
    assert far.mean() < 0.1 and inside.mean() < 0.1
    # The forward-backward error behind the check: the covered strip's is large, far away it is small.
    e = f.flow_fb_error
    assert e.shape == f.flow_outlier.shape and e.dtype == np.float32 and np.all(e >= 0)
    assert e[rows, x0 + 160:x0 + 160 + dx].mean() > 2.0
    assert np.median(e[rows, 40:200]) < 0.2 and np.median(e[rows, x0 + 30:x0 + 130]) < 0.2
    moving = f.flow[rows, x0 + 30:x0 + 130][~inside]
    assert np.median(np.abs(moving[:, 0] - dx)) < 0.5
    sp = f.motion_potential
    assert sp.dtype == np.float32 and 0.0 <= sp.min() and sp.max() <= 1.0
    uncovered = (rows, slice(x0, x0 + dx))              # the strip revealed in the new frame
    leading = (rows, slice(x0 + 160, x0 + 180))         # the side where the square covers background
    assert sp[uncovered].mean() < 0.2 and sp[leading].mean() < 0.7 and sp[rows, 40:200].mean() > 0.95
    w = f.edge_weight(0.3)
    assert w[rows, 40:200].mean() < w[uncovered].mean()  # edges on motion boundaries weigh more


def test_matched_backward_flow_does_not_flag_a_thin_limb_for_its_speed():
    """A textured bar 10 px wide (a limb at the CI scenes' size) slides 2 px over a static
    photograph. The forward flow follows most of its motion, but a coarse backward flow ('ultrafast',
    the default before 'matched') sees the background's zero motion there, so |f + b| is about the speed itself
    and the check flags the moving bar; the backward flow configured as the forward one agrees with
    it, so only the covered and uncovered strips at the bar's ends remain."""
    bg = photo("astronaut")
    bar = cv2.resize(photo("chelsea"), (10, 200))
    y0, x0, dx = 140, 300, 2
    prev, cur = slid(bg, bar, y0, x0, dx)
    interior = (slice(y0 + 20, y0 + 180), slice(x0 + 3, x0 + 7))
    flagged = {}
    for preset in ("ultrafast", "matched"):
        f = FeatureExtractor(FeatureConfig(backward_preset=preset), image_size=SIZE).extract(prev, cur)
        flagged[preset] = f.flow_outlier[interior].mean()
        assert np.median(f.flow[interior][..., 0]) > 0.5 * dx      # the forward flow is the same
    assert flagged["ultrafast"] > 0.5
    assert flagged["matched"] < 0.5 * flagged["ultrafast"]


@pytest.mark.parametrize("bad,field", [
    (np.zeros((240, 320, 3), np.uint8), "image_size"),
    (np.zeros((480, 640, 3), np.uint16), "dtype"),
    (np.zeros((480, 640), np.uint8), "channels"),
    (np.zeros((480, 640, 4), np.uint8), "channels"),
    (np.full((480, 640, 3), np.nan, np.float32), "pixels"),
    (np.zeros((480, 640, 3), np.float64), "dtype"),
    ([[1, 2, 3]], "image"),
])
def test_bad_frames_raise_input_error(bad, field):
    ex = FeatureExtractor(image_size=SIZE)
    with pytest.raises(InputError, match=field) as info:
        ex.extract(None, bad, source="frames/000003.png")
    assert "frames/000003.png" in str(info.value)
    with pytest.raises(InputError, match=field):
        ex.extract(bad, photo())


def test_previous_frame_must_match_size_without_a_fixed_size():
    ex = FeatureExtractor()
    with pytest.raises(InputError, match="image_size"):
        ex.extract(np.zeros((100, 100, 3), np.uint8), photo())


@pytest.mark.parametrize("kwargs,field", [
    (dict(flow_preset="slow"), "flow_preset"),
    (dict(contrast_window_px=4), "contrast_window_px"),
    (dict(smooth_sigma_px=0.0), "smooth_sigma_px"),
    (dict(fb_relative=1.5), "fb_relative"),
    (dict(flow_finest_scale=7), "flow_finest_scale"),
    (dict(flow_patch_stride=9), "flow_patch_stride"),
    (dict(flow_descent_iterations=0), "flow_descent_iterations"),
    (dict(backward_preset="exact"), "backward_preset"),
    (dict(structure_window_px=2), "structure_window_px"),
])
def test_bad_config_raises_input_error(kwargs, field):
    with pytest.raises(InputError, match=field):
        FeatureConfig(**kwargs)


def test_finer_flow_pyramid_recovers_a_subpixel_shift_better():
    """Level 1 (the default) against the 'fast' preset's level 2, on a photograph shifted 1.5 px."""
    size = (320, 240)
    photo = cv2.resize(skimage.data.astronaut(), size)
    moved = cv2.warpAffine(photo, np.float32([[1, 0, 1.5], [0, 1, 0.0]]), size, borderMode=cv2.BORDER_REFLECT)
    errors = []
    for level in (-1, 1):
        f = FeatureExtractor(FeatureConfig(flow_finest_scale=level), size).extract(photo, moved).flow
        errors.append(np.median(np.hypot(f[20:-20, 20:-20, 0] - 1.5, f[20:-20, 20:-20, 1])))
    assert errors[1] < errors[0]
    assert errors[1] < 0.3


@pytest.mark.parametrize("size", [(640, 480), (320, 240), (322, 241)])
def test_forward_flow_on_half_resolution_equals_dis_on_the_full_frames(size):
    """The extractor's level-1 forward flow (DIS at level 0 on the half-resolution images, then
    upsampled) is bit-identical to OpenCV's DIS at finest level 1 on the full frames."""
    a = cv2.resize(skimage.data.astronaut(), size)
    b = cv2.warpAffine(a, np.float32([[1, 0, 2.3], [0, 1, -1.1]]), size, borderMode=cv2.BORDER_REFLECT)
    config = FeatureConfig()
    assert config.flow_finest_scale == 1
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
    dis.setFinestScale(1)
    dis.setGradientDescentIterations(config.flow_descent_iterations)
    dis.setVariationalRefinementIterations(config.flow_refinement_iterations)
    dis.setPatchStride(config.flow_patch_stride)
    expected = dis.calc(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), None)
    got = FeatureExtractor(config, size).extract(a, b).flow
    np.testing.assert_array_equal(got, expected)


def test_fused_gradient_magnitude_rounds_as_numpy_does():
    """The one-pass magnitude kernel gives numpy's float32 sqrt(gx^2 + gy^2) and its square to the
    bit (fastmath or a fused multiply-add would change the edge maps run to run or against earlier runs)."""
    from tracker.features import _magnitude

    rng = np.random.default_rng(4)
    gx, gy = (rng.normal(0.0, 30.0, (2, 241, 322)) * rng.uniform(0.0, 2.0, (2, 241, 322))).astype(np.float32)
    mag, mag_sq = np.empty_like(gx), np.empty_like(gx)
    _magnitude(gx, gy, mag, mag_sq)
    ref = np.sqrt(gx * gx + gy * gy)
    np.testing.assert_array_equal(mag, ref)
    np.testing.assert_array_equal(mag_sq, ref * ref)


def test_intensity_images_are_optional_and_change_nothing_else():
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = np.roll(photo, 2, axis=1)
    on = FeatureExtractor(image_size=SIZE).extract(photo, moved)
    off = FeatureExtractor(FeatureConfig(intensity=False), SIZE).extract(photo, moved)
    assert on.intensity.shape == (SIZE[1], SIZE[0]) and on.prev_intensity is not None
    assert off.intensity is None and off.prev_intensity is None
    for name in ("edge", "edge_dir", "flow", "flow_outlier", "motion_potential"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
    # The smoothed previous frame is the one compared: blurring the previous image reproduces it.
    grey = cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY).astype(np.float32)
    np.testing.assert_allclose(on.prev_intensity, cv2.GaussianBlur(grey, (0, 0), 3.0), atol=1e-4)


def test_grey_images_are_the_edge_smoothed_frames_and_optional():
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = np.roll(photo, 2, axis=1)
    on = FeatureExtractor(FeatureConfig(grey=True), SIZE).extract(photo, moved)
    off = FeatureExtractor(image_size=SIZE).extract(photo, moved)
    assert off.grey is None and off.prev_grey is None
    for name in ("edge", "edge_dir", "flow", "flow_outlier", "motion_potential", "intensity"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
    for img, got in ((photo, on.prev_grey), (moved, on.grey)):
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
        np.testing.assert_allclose(got, cv2.GaussianBlur(grey, (0, 0), FeatureConfig().smooth_sigma_px), atol=1e-4)
    first = FeatureExtractor(FeatureConfig(grey=True), SIZE).extract(None, photo)
    assert first.grey is not None and first.prev_grey is None


def test_texture_is_each_channels_log_detail_and_the_structure_can_come_with_it():
    """The four-channel texture (colour less its smallest channel, and grey) equals the log image
    less its blur at lk_texture_sigma_px, times the gain, about 128, as numpy computes it from the
    definition; and an extraction asked for the structure tensor (structure_window_px) holds the
    same tensor PointTracks computes when first asked."""
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = np.roll(photo, 2, axis=1)
    feats = FeatureExtractor(FeatureConfig(structure_window_px=7), SIZE).extract(photo, moved)
    grey = cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY)
    source = np.concatenate([photo - photo.min(axis=2, keepdims=True), grey[..., None]], axis=2)
    log = (255.0 / np.log(256.0) * np.log1p(np.arange(256))).astype(np.float32)[source]
    detail = log - cv2.GaussianBlur(log, (0, 0), FeatureConfig().lk_texture_sigma_px)
    np.testing.assert_array_equal(feats.point_tracks.prev, np.clip(np.rint(128.0 + 3.0 * detail), 0, 255).astype(np.uint8))
    assert ("structure", 7) in feats.point_tracks.derived
    later = FeatureExtractor(image_size=SIZE).extract(photo, moved).point_tracks
    assert ("structure", 7) not in later.derived
    np.testing.assert_array_equal(feats.point_tracks.structure(7), later.structure(7))


def test_point_tracks_hold_8_bit_frames_and_are_optional():
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = np.roll(photo, 2, axis=1)
    on = FeatureExtractor(image_size=SIZE).extract(photo, moved)      # on by default: the default tracker reads them
    off = FeatureExtractor(FeatureConfig(point_tracks=False), SIZE).extract(photo, moved)
    as_is = FeatureExtractor(FeatureConfig(lk_texture_sigma_px=0.0), SIZE).extract(photo, moved)
    grey_as_is = FeatureExtractor(FeatureConfig(lk_texture_sigma_px=0.0, lk_colour=False), SIZE).extract(photo, moved)
    grey = FeatureExtractor(FeatureConfig(lk_colour=False), SIZE).extract(photo, moved)
    assert off.point_tracks is None and on.grey is None
    for name in ("edge", "edge_dir", "flow", "flow_outlier", "motion_potential", "intensity"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
        np.testing.assert_array_equal(getattr(on, name), getattr(grey, name), err_msg=name)
    for img, got, got_grey in ((photo, as_is.point_tracks.prev, grey_as_is.point_tracks.prev),
                               (moved, as_is.point_tracks.cur, grey_as_is.point_tracks.cur)):
        assert got.dtype == np.uint8 and got_grey.dtype == np.uint8
        np.testing.assert_array_equal(got, img)
        np.testing.assert_array_equal(got_grey, cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    assert on.point_tracks.cur.dtype == np.uint8 and on.point_tracks.cur.shape == (SIZE[1], SIZE[0], 4)
    assert grey.point_tracks.cur.shape == (SIZE[1], SIZE[0])
    assert FeatureExtractor(image_size=SIZE).extract(None, photo).point_tracks is None
    with pytest.raises(InputError, match="lk_texture_sigma_px"):
        FeatureConfig(lk_texture_sigma_px=-1.0)


def test_colour_lucas_kanade_follows_an_isoluminant_pattern_that_grey_loses():
    """A gravel photograph painted in purple and green of one grey level (as the built-in scenes'
    clothing nearly is), moved by (1.5, -1.0) px: on the grey images there is nothing to track; on
    the colour texture the motion is found."""
    mix = cv2.resize(skimage.data.gravel(), SIZE).astype(float)[..., None] / 255.0
    purple, green = np.array([165.0, 109.0, 217.0]), np.array([126.0, 160.0, 98.0])
    luminance = np.array([0.299, 0.587, 0.114])
    green *= (purple @ luminance) / (green @ luminance)
    image = (mix * purple + (1 - mix) * green).astype(np.float32)
    frames = [np.clip(np.rint(img), 0, 255).astype(np.uint8) for img in (image, shifted(image, 1.5, -1.0))]
    assert np.ptp(cv2.cvtColor(frames[0], cv2.COLOR_RGB2GRAY)) <= 1
    uv = np.random.default_rng(3).uniform([40, 40], [SIZE[0] - 40, SIZE[1] - 40], (100, 2))
    found = {}
    for colour in (False, True):
        tracks = FeatureExtractor(FeatureConfig(lk_colour=colour), SIZE).extract(*frames).point_tracks
        moved, error, ok = tracks.track(uv, 7)
        good = ok & (error < 0.5)
        found[colour] = (good.mean(), np.linalg.norm(moved[good] - uv[good] - [1.5, -1.0], axis=1))
    assert found[True][0] > 0.9 and np.median(found[True][1]) < 0.1
    assert found[False][0] < 0.1


def test_the_specular_free_texture_ignores_a_white_highlight():
    """A highlight that adds the same to every channel (a white light's, unsaturated) leaves the
    specular-free channels' texture as it was, away from the highlight's rim; the colour texture
    and the grey channel beside the specular-free ones change."""
    image = (0.6 * photo("coffee")).astype(np.uint8)
    lit = image.copy()
    lit[150:330, 200:440] += 60
    inner = np.s_[162:318, 212:428]      # 12 px inside the highlight: beyond the 2 px blur's reach
    for free in (False, True):
        a, b = (FeatureExtractor(FeatureConfig(lk_specular_free=free), SIZE).extract(img, img).point_tracks.cur
                for img in (image, lit))
        assert a.shape == (SIZE[1], SIZE[0], 4 if free else 3)
        gap = np.abs(a.astype(int) - b.astype(int))[inner]
        if free:
            assert gap[..., :3].max() <= 1 and np.mean(gap[..., 3] > 1) > 0.1
            grey = FeatureExtractor(FeatureConfig(lk_colour=False), SIZE).extract(image, image).point_tracks.cur
            np.testing.assert_array_equal(a[..., 3], grey)
        else:
            assert np.mean(gap > 1) > 0.1


def test_the_texture_lucas_kanade_tracks_on_discounts_a_smooth_shading():
    """The same pattern under a light that falls off across the image by a factor 3: the grey images
    differ by up to half their range, their texture images (log detail) by a few levels."""
    grey = cv2.cvtColor(cv2.resize(skimage.data.astronaut(), SIZE), cv2.COLOR_RGB2GRAY).astype(float)
    albedo = 0.4 + 0.6 * grey / 255.0
    shading = np.linspace(1.0, 1.0 / 3.0, SIZE[0])[None, :] * np.ones((SIZE[1], 1))
    lit = np.repeat(np.clip(np.rint(255 * albedo), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    shaded = np.repeat(np.clip(np.rint(255 * albedo * shading), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    images = {}
    for sigma in (0.0, 2.0):
        ex = FeatureExtractor(FeatureConfig(lk_texture_sigma_px=sigma), SIZE)
        a, b = ex.extract(lit, lit).point_tracks.cur, ex.extract(shaded, shaded).point_tracks.cur
        inner = np.s_[8:-8, 8:-8]    # away from the blur's border
        images[sigma] = np.abs(a[inner].astype(int) - b[inner].astype(int))
    assert np.median(images[0.0]) > 40
    assert np.median(images[2.0]) <= 1 and np.quantile(images[2.0], 0.9) <= 3
