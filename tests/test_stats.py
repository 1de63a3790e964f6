"""simbench.stats: the one summary of a quantity over seeds, worked out by hand."""

import numpy as np
import pytest

from simbench.stats import Stat, clearly_lower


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
