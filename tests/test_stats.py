"""simbench.stats: the one summary of a quantity over seeds, worked out by hand."""

import math

import numpy as np
import pytest

from simbench.stats import Stat, clearly_lower, missing_as_nan, paired_difference_cell, wilson_interval


def test_stat_drops_undefined_values():
    s = Stat.of([1.0, None, float("nan"), 3.0])
    assert (s.n, s.mean, s.lo, s.hi) == (2, 2.0, 1.0, 3.0)
    assert s.sd == pytest.approx(np.sqrt(2.0))
    assert s.text() == "2 ± 1.41 [1, 3] (n=2)"
    empty = Stat.of([None])
    assert empty.n == 0 and np.isnan(empty.mean) and empty.text() == "n/a"
    one = Stat.of([4.0])
    assert np.isnan(one.sd) and one.text() == "4 (n=1)"


def test_clearly_lower_needs_a_gap_beyond_the_standard_error():
    assert clearly_lower(Stat.of([1.0, 1.2, 0.8]), Stat.of([5.0, 5.5, 4.5]))
    assert not clearly_lower(Stat.of([1.0, 3.0, 5.0]), Stat.of([2.0, 4.0, 6.0]))  # gap 1 < SE 1.63
    assert not clearly_lower(Stat.of([5.0, 5.5]), Stat.of([1.0, 1.2]))
    assert clearly_lower(Stat.of([1.0]), Stat.of([1.5]))  # one seed: no spread, plain comparison
    assert not clearly_lower(Stat.of([None]), Stat.of([1.0]))


def test_mean_sd_cell_rounds_by_magnitude_and_skips_missing_values():
    from simbench.stats import mean_sd_cell

    assert mean_sd_cell([1.0, 2.0]) == "1.50 ± 0.71"          # sd of (1, 2) = sqrt(0.5)
    assert mean_sd_cell([100.0, None, 120.0]) == "110 ± 14"   # sd of (100, 120) = 14.1
    assert mean_sd_cell([5.0]) == "5.00 ± nan"


def test_wilson_interval_matches_hand_worked_values():
    # z = 1.96, n = 10: z^2 = 3.8416, 1 + z^2/n = 1.38416.
    # 5/10: centre 0.5, half = 1.96/1.38416 * sqrt(0.025 + 3.8416/400) = 1.416021 * 0.186021 = 0.263410.
    lo, hi = wilson_interval(5, 10, z=1.96)
    assert lo == pytest.approx(0.236590, abs=1e-6) and hi == pytest.approx(0.763410, abs=1e-6)
    # 0/10: centre = (3.8416/20) / 1.38416 = 0.138770 = half: the interval starts at 0, not below it.
    lo, hi = wilson_interval(0, 10, z=1.96)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.277540, abs=1e-6)
    # 10/10 mirrors 0/10.
    assert wilson_interval(10, 10, z=1.96) == pytest.approx((1 - 0.277540, 1.0), abs=1e-6)
    # 1/4 at the default 95 % (z = 1.959964, z^2 = 3.841459): centre (0.25 + 0.480182) / 1.960365 = 0.372473,
    # half = 1.959964/1.960365 * sqrt(0.046875 + 0.060023) = 0.999795 * 0.326952 = 0.326885.
    assert wilson_interval(1, 4) == pytest.approx((0.045588, 0.699358), abs=2e-6)


def test_wilson_interval_of_no_trials_is_undefined_and_bad_counts_are_refused():
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_missing_as_nan_keeps_values_and_order():
    out = missing_as_nan([1.5, None, 0.0, None])
    assert out.dtype == np.float64 and out.shape == (4,)
    np.testing.assert_array_equal(np.isnan(out), [False, True, False, True])
    assert out[0] == 1.5 and out[2] == 0.0
    assert missing_as_nan([]).shape == (0,)


def test_paired_difference_cell_is_the_mean_difference_with_its_standard_error():
    # differences 2, 4, 6 (seed 3 has no reference): mean 4, SD 2, SE 2 / sqrt 3.
    cell = paired_difference_cell({0: 12.0, 1: 14.0, 2: 16.0, 3: 99.0}, {0: 10.0, 1: 10.0, 2: 10.0})
    assert cell == f"+4.0 ± {2 / math.sqrt(3):.1f}"
    assert paired_difference_cell({0: 1.0}, {1: 1.0}) == "-"
