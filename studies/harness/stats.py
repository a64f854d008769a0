"""The statistics of a study report: Wilson intervals, bootstrap medians, paired Wilcoxon tests."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

CONFIDENCE = 0.95


def wilson(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """Success rate and its Wilson score interval: ``(p, lo, hi)`` (NaN for ``n = 0``).

    ``lo, hi = (p + z²/2n ± z·sqrt(p(1−p)/n + z²/4n²)) / (1 + z²/n)`` with ``z`` the normal
    quantile of ``(1 + confidence)/2`` (1.96 at 95 %).
    """
    if n == 0:
        return (math.nan, math.nan, math.nan)
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return p, max(0.0, centre - half), min(1.0, centre + half)


def median_ci(values: Sequence[float], confidence: float = CONFIDENCE, seed: int = 0,
              resamples: int = 2000) -> tuple[float, float, float]:
    """Median and its percentile-bootstrap interval (seeded): ``(median, lo, hi)``.

    NaNs are dropped; fewer than two values give NaN bounds; equal values a zero-width interval.
    """
    x = np.asarray([v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))], float)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    med = float(np.median(x))
    if len(x) < 2:
        return (med, math.nan, math.nan)
    if np.all(x == x[0]):
        return (med, med, med)
    from scipy.stats import bootstrap

    res = bootstrap((x,), np.median, confidence_level=confidence, n_resamples=resamples, method="percentile",
                    random_state=np.random.default_rng(seed), vectorized=True, axis=-1)
    return med, float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass(frozen=True)
class Paired:
    """A paired comparison of two alternatives on the same seeds (lower is better).

    Attributes
    ----------
    a, b
        The two alternatives; ``n`` pairs.
    median_a, median_b
        Medians of the metric.
    median_diff
        Median of ``b − a`` over the pairs.
    ratio
        ``median_b / median_a``.
    p_value
        Two-sided Wilcoxon signed-rank test (scipy); 1 when every difference is zero.
    better
        ``a``, ``b`` or ``None`` (no difference at the 5 % level).
    """

    metric: str
    a: str
    b: str
    n: int
    median_a: float
    median_b: float
    median_diff: float
    ratio: float
    p_value: float
    better: str | None

    def verdict(self, unit: str = "") -> str:
        """One sentence: which is better and by how much."""
        if self.n == 0:
            return f"{self.metric}: no pairs to compare"
        if self.better is None:
            return (f"{self.metric}: no significant difference between {self.a} and {self.b} "
                    f"(n = {self.n} pairs, p = {self.p_value:.3g})")
        worse = self.b if self.better == self.a else self.a
        m_best, m_worse = (self.median_a, self.median_b) if self.better == self.a else (self.median_b, self.median_a)
        pct = f"{100 * (m_worse / m_best - 1):.0f} %" if m_best else "n/a"
        return (f"{self.metric}: {self.better} is better than {worse} by {abs(self.median_diff):.3g}{unit} per run "
                f"(median paired difference; {worse}'s median is {pct} higher), n = {self.n} pairs, "
                f"Wilcoxon p = {self.p_value:.3g}")


def paired(metric: str, a: str, b: str, values_a: Sequence[float], values_b: Sequence[float],
           alpha: float = 0.05) -> Paired:
    """Compare paired samples (same seeds) of ``a`` and ``b`` where lower is better."""
    xa, xb = np.asarray(values_a, float), np.asarray(values_b, float)
    keep = np.isfinite(xa) & np.isfinite(xb)
    xa, xb = xa[keep], xb[keep]
    n = len(xa)
    if n == 0:
        return Paired(metric, a, b, 0, math.nan, math.nan, math.nan, math.nan, math.nan, None)
    d = xb - xa
    ma, mb = float(np.median(xa)), float(np.median(xb))
    if np.all(d == 0):
        p = 1.0
    else:
        from scipy.stats import wilcoxon

        p = float(wilcoxon(xa, xb).pvalue)
    md = float(np.median(d))
    better = None
    if p < alpha:
        better = a if (md > 0 or (md == 0 and np.mean(d) > 0)) else b
    return Paired(metric, a, b, n, ma, mb, md, mb / ma if ma else math.nan, p, better)


__all__ = ["CONFIDENCE", "Paired", "median_ci", "paired", "wilson"]
