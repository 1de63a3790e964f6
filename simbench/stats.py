"""A quantity over seeds (or limbs, or trials): its defined values and their summary, one helper
for every table and claim (simbench.studies.report, simbench.studies.claims, simbench.studies.claims_report)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Stat:
    """Mean, sample SD (NaN for n < 2), min, max and count of the values it was made from (None
    and NaN dropped: an undefined metric is no value, not a zero)."""

    values: tuple[float, ...]

    @staticmethod
    def of(values: Sequence[float | None]) -> "Stat":
        return Stat(tuple(float(v) for v in values if v is not None and math.isfinite(v)))

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return float(np.mean(self.values)) if self.values else float("nan")

    @property
    def sd(self) -> float:
        return float(np.std(self.values, ddof=1)) if self.n > 1 else float("nan")

    @property
    def lo(self) -> float:
        return min(self.values) if self.values else float("nan")

    @property
    def hi(self) -> float:
        return max(self.values) if self.values else float("nan")

    def text(self, digits: int = 3) -> str:
        """'mean ± sd [min, max] (n=..)', or 'n/a'."""
        if not self.values:
            return "n/a"
        f = lambda x: f"{0.0 if abs(x) < 1e-12 else x:.{digits}g}"
        if self.n == 1:
            return f"{f(self.mean)} (n=1)"
        return f"{f(self.mean)} ± {f(self.sd)} [{f(self.lo)}, {f(self.hi)}] (n={self.n})"


def clearly_lower(a: Stat, b: Stat) -> bool:
    """a's mean below b's by more than one standard error of the difference (plain '<' when
    either has a single value, where no spread is known). False when either is empty."""
    if not a.values or not b.values:
        return False
    gap = b.mean - a.mean
    if a.n < 2 or b.n < 2:
        return gap > 0
    return gap > math.sqrt(a.sd**2 / a.n + b.sd**2 / b.n)


def mean_sd_cell(values: Sequence[float | None]) -> str:
    """'mean ± SD' of `values` for a benchmark table (None counts as missing; SD 'nan' for one value):
    no decimals above 10 in magnitude, two below."""
    v = np.array([np.nan if x is None else x for x in values], float)
    digits = 0 if np.nanmax(np.abs(v)) > 10 else 2
    sd = np.nanstd(v, ddof=1) if len(v) > 1 else float("nan")
    return f"{np.nanmean(v):.{digits}f} ± {sd:.{digits}f}"


def paired_difference_cell(values: dict, reference: dict) -> str:
    """'mean ± standard error' of values[k] - reference[k] over the keys (seeds) both hold, for a
    benchmark table ('-' when they share none; 'nan' SE for one)."""
    diff = Stat.of([values[k] - reference[k] for k in values if k in reference])
    if not diff.values:
        return "-"
    return f"{diff.mean:+.1f} ± {diff.sd / math.sqrt(diff.n):.1f}"


Z_95 = 1.959963984540054  # the two-sided 95 % quantile of the standard normal


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval (lo, hi) of a binomial proportion `successes` / `trials` at normal
    quantile z (default: 95 %); (NaN, NaN) for no trials. Unlike p ± z·SE it stays inside [0, 1]
    and is not empty at 0 or `trials` successes, which small flip-trial counts hit."""
    if not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return float("nan"), float("nan")
    n, p, z2 = float(trials), successes / trials, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def missing_as_nan(values: Sequence[float | None]) -> np.ndarray:
    """(n,) float array of `values` with None (a frame or run without a value) as NaN."""
    return np.array([np.nan if v is None else v for v in values], float)
