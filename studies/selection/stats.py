"""Wilson score interval of a success rate (the interval every selection table carries)."""

from __future__ import annotations

import math

Z95 = 1.959963984540054
"""Two-sided 95 % normal quantile."""


def wilson(successes: int, runs: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval ``(low, high)`` of ``successes`` out of ``runs``; ``(0, 1)`` for no runs."""
    if runs <= 0:
        return 0.0, 1.0
    p = successes / runs
    z2 = z * z
    centre = (p + z2 / (2 * runs)) / (1 + z2 / runs)
    half = z * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs)) / (1 + z2 / runs)
    return max(0.0, centre - half), min(1.0, centre + half)


def half_width(successes: int, runs: int) -> float:
    """Half the width of :func:`wilson`'s interval."""
    lo, hi = wilson(successes, runs)
    return 0.5 * (hi - lo)
