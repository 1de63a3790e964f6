"""FeatureStream: prefetching changes when features are computed, never what they are."""

import numpy as np
import pytest

from tracker.errors import InputError
from tracker.feature_stream import FeatureStream
from tracker.features import FeatureExtractor


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    # A textured image shifting one pixel per frame: real flow for DIS to find. (Not smaller: on
    # images of a few dozen pixels DIS reads buffers its previous calls left.)
    return [np.ascontiguousarray(np.roll(base, t, axis=1)) for t in range(n)]


def _assert_same(a, b):
    for name in ("edge", "edge_dir", "flow", "flow_outlier", "motion_potential"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("order", [(0, 1, 2, 3, 4), (0, 2, 4, 1), (3, 3, 4, 0)])
def test_prefetched_features_equal_direct_extraction(order):
    frames = _frames(5)
    stream = FeatureStream(frames.__getitem__, len(frames), FeatureExtractor(image_size=(320, 240)), prefetch=True)
    direct = FeatureExtractor(image_size=(320, 240))
    for t in order:
        got = stream.get(t)
        _assert_same(got, direct.extract(frames[t - 1] if t else None, frames[t]))
        assert got.has_flow == (t > 0)


def test_a_bad_frame_fails_when_asked_for_not_when_prefetched():
    frames = _frames(4)
    frames[2] = frames[2][:, :160]  # wrong size

    stream = FeatureStream(frames.__getitem__, len(frames), FeatureExtractor(image_size=(320, 240)))
    assert stream.get(1).has_flow  # frame 2's failing prefetch starts here and must not surface
    with pytest.raises(InputError, match="frame 2"):
        stream.get(2)
    with pytest.raises(InputError, match="frame 3"):
        stream.get(3)  # its flow needs frame 2
    # The stream stays usable after an error.
    _assert_same(stream.get(1), FeatureExtractor(image_size=(320, 240)).extract(frames[0], frames[1]))


def test_features_do_not_depend_on_threads():
    # A prefetching stream sets OpenCV to one thread and may extract without the extractor's
    # worker thread; tracks must not change with either.
    import cv2

    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 1.5)
    frames = [np.ascontiguousarray(np.roll(base, (t, 2 * t), axis=(0, 1))) for t in range(3)]
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        many = [FeatureExtractor().extract(frames[t - 1] if t else None, frames[t]) for t in range(3)]
        FeatureStream(frames.__getitem__, len(frames), FeatureExtractor(), prefetch=True)
        assert cv2.getNumThreads() == 1
        serial = FeatureExtractor()
        one = [serial.extract(frames[t - 1] if t else None, frames[t], concurrent=False) for t in range(3)]
    finally:
        cv2.setNumThreads(before)
    for a, b in zip(many, one):
        _assert_same(a, b)
