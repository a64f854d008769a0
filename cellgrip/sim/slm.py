"""The liquid-crystal SLM's switch between two holograms: dimmed traps at intermediate positions.

A nematic liquid-crystal SLM does not change its pattern at once: each pixel's phase relaxes
from the old value to the new one in a response time of ≈ 10 ms (Thalhammer et al., Opt.
Express 21, 1779 (2013); ≈ 1 ms with overdrive), 8–31 ms for small to full 2π changes (Otón et
al., Appl. Opt. 2009). While it does, the traps dim and intermediate patterns appear (Persson et
al., Opt. Express 18, 11250 (2010)). :class:`SlmSwitching` turns one hologram change into a few
stages ``(start offset, positions, intensity factor)`` from the switch profile computed by
:func:`cellgrip.holography.switch_profile` (stored in :data:`cellgrip.holography.TABLE`: the mean over
the formations' one-tick translations at the Table II speeds). The simulated rig
(:class:`cellgrip.hardware.SimulatedRig`) and the open-loop transport
(:mod:`cellgrip.sim.transport`) both use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

SETTLED_FRACTION = 0.95
"""The switch counts as over once the LC has made this fraction of its phase change."""


@lru_cache(maxsize=1)
def mean_switch_profile() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(s, intensity, progress)``: the computed switch profile, mean over formations and speeds."""
    from ..holography import TABLE

    profiles = [p for by_speed in TABLE["switch"].values() for p in by_speed.values()]
    s = np.asarray(profiles[0]["s"], float)
    inten = np.mean([p["intensity"] for p in profiles], axis=0)
    prog = np.mean([p["progress"] for p in profiles], axis=0)
    # the ends are the two holograms themselves
    inten[0] = inten[-1] = 1.0
    prog[0], prog[-1] = 0.0, 1.0
    return s, inten, prog


@dataclass(frozen=True)
class SlmSwitching:
    """The LC response of the SLM to a new hologram.

    Attributes
    ----------
    response_time_s
        10–90 % rise time of the LC phase, s. 0.010 (Thalhammer et al. 2013; Otón et al. 2009
        give 8–31 ms). The phase follows ``s(t) = 1 − exp(−t/τ)`` with ``τ = t_r / ln 9``.
    stages
        Number of stages the switch is cut into (each at the profile's value mid-stage). 6.
    """

    response_time_s: float = 0.010
    stages: int = 6

    def __post_init__(self) -> None:
        if not (math.isfinite(self.response_time_s) and 0 < self.response_time_s <= 0.05):
            raise ValueError(f"SlmSwitching.response_time_s must be in (0, 0.05] s; got {self.response_time_s!r}")
        # (a switch takes 1.36 response times: ≤ 68 ms, one 15 Hz tick)
        if not (isinstance(self.stages, int) and 1 <= self.stages <= 100):
            raise ValueError(f"SlmSwitching.stages must be an integer in [1, 100]; got {self.stages!r}")

    @property
    def tau_s(self) -> float:
        """Exponential time constant of the LC, s."""
        return self.response_time_s / math.log(9.0)

    @property
    def duration_s(self) -> float:
        """Time until the switch counts as over (:data:`SETTLED_FRACTION` of the change), s."""
        return -self.tau_s * math.log(1.0 - SETTLED_FRACTION)

    def schedule(self) -> list[tuple[float, float, float]]:
        """Stages ``(start offset s, progress 0…1, intensity factor)``; the last is ``(duration, 1, 1)``."""
        s_grid, inten, prog = mean_switch_profile()
        out = []
        width = self.duration_s / self.stages
        for k in range(self.stages):
            s = 1.0 - math.exp(-(k + 0.5) * width / self.tau_s)
            out.append((k * width, float(np.interp(s, s_grid, prog)), float(np.interp(s, s_grid, inten))))
        out.append((self.duration_s, 1.0, 1.0))
        return out

    def stages_between(self, old_um, new_um) -> list[tuple[float, np.ndarray, float]]:
        """``(start offset s, positions (k, 2) µm, intensity factor)`` of a switch from ``old`` to ``new``.

        Traps of the two holograms are paired in order (the same trap moved); if their numbers
        differ the new pattern is shown at once, dimmed by the profile.
        """
        new = np.asarray(new_um, float)
        old = np.asarray(old_um, float) if old_um is not None else None
        same = old is not None and old.shape == new.shape
        return [(t, old + p * (new - old) if same else new, f) for t, p, f in self.schedule()]
