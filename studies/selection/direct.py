"""The dose of trapping the cell directly (Fig. 1's comparison), from the simulated rig's books.

The alternative to a bead gripper is to hold the cell itself in one trap and move the trap. Its
exposure for the same transport is measured here the way :class:`~cellgrip.hardware.
SimulatedRig` books every exposure: a cell alone in the simulator, one trap on it stepping along
+x at the SLM rate at the request's speed, the rig integrating the volume-mean intensity of the
trap's ray cone inside the cell (the exposure dose, the quantity ``cellgrip select``'s
lowest-dose rule compares; :meth:`cellgrip.physics.PhysicalParams.mean_intensity_per_w`) and
keeping its peak intensity (:meth:`~cellgrip.physics.PhysicalParams.peak_intensity_per_w`).
A gripper's touching bead trap gives the cell about 1.1 % of the dose rate of a direct trap of
the same power at the sample (NA 1.25), so the comparison turns on the powers and the number of
traps. The trap's power is the
first of :data:`DIRECT_MARGINS` times the least power whose escape speed on a cell equals the
transport speed (a trap at that noise-free bound loses the cell to Brownian kicks and the lag)
with which the cell stays within one radius of the trap over the window. The dose rate is measured over
:data:`WINDOW_S` of steady transport and multiplied by the transport time of the formation it is
compared with.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

DIRECT_MARGINS = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
"""Direct trap powers tried, as multiples of the noise-free escape bound."""

WINDOW_S = 3.0
"""Simulated time of steady direct transport over which the dose rate is measured, s."""

SETTLE_S = 0.5
"""Rest before the trap moves, s (not counted in the rate)."""


@dataclass(frozen=True)
class DirectTrapping:
    """Direct trapping of the cell at one speed.

    Attributes
    ----------
    margin
        Direct trap power / noise-free escape bound.
    laser_power_w
        Total laser power of the one trap, W.
    sample_power_w
        Its power at the sample, W.
    dose_rate_j_um2_s
        Exposure dose rate at the cell booked by the simulated rig, J/(µm²·s).
    held
        Whether the cell stayed within one radius of the trap over the window.
    peak_intensity_w_um2
        Largest intensity of the trap's light in the cell over the run, W/µm² (the focal peak
        at the trap's power: the focus stays in the cell).
    """

    margin: float
    laser_power_w: float
    sample_power_w: float
    dose_rate_j_um2_s: float
    held: bool
    peak_intensity_w_um2: float = 0.0

    def dose_j_um2(self, time_s: float) -> float:
        """Dose over a transport of ``time_s`` seconds, J/µm²."""
        return self.dose_rate_j_um2_s * float(time_s)


@functools.lru_cache(maxsize=64)
def direct_trapping(speed_um_s: float, cell_radius_um: float, seed: int = 0) -> DirectTrapping:
    """Direct trapping of a cell of ``cell_radius_um`` carried at ``speed_um_s``: the first margin
    of :data:`DIRECT_MARGINS` that holds the cell (the last one if none does; ``held`` says)."""
    for margin in DIRECT_MARGINS:
        result = _carry(speed_um_s, cell_radius_um, margin, seed)
        if result.held:
            break
    return result


def _carry(speed_um_s: float, cell_radius_um: float, margin: float, seed: int) -> DirectTrapping:
    """One direct transport over :data:`WINDOW_S` at ``margin`` × the escape bound."""
    from cellgrip.hardware.base import RigLimits
    from cellgrip.hardware.simulated import SimulatedRig
    from cellgrip.sim import Simulator

    from .trials import physics

    p = physics(cell_radius_um)
    sample_w = margin * speed_um_s / p.escape_speed_um_s(1.0, "cell")
    laser_w = sample_w / (p.sample_efficiency * p.hologram_efficiency(1))
    limits = RigLimits(max_total_power_w=max(RigLimits().max_total_power_w, 2.0 * laser_w))
    sim = Simulator(p, seed=seed)
    x0, y0 = 20.0, 60.0
    cell = sim.add_particle(x0, y0, radius=cell_radius_um, kind="cell")
    rig = SimulatedRig(sim, limits=limits, seed=seed, dose_interval_s=1.0 / limits.update_rate_hz)
    tick = limits.tick_period_s
    rig.set_traps([[x0, y0]], [laser_w])
    rig.advance_to(SETTLE_S)
    dose0, t0 = rig.exposure_dose_j_um2(cell), rig.time_s
    held = True
    for k in range(1, int(math.ceil(WINDOW_S / tick)) + 1):
        x = x0 + speed_um_s * k * tick
        rig.set_traps([[x, y0]], [laser_w])
        rig.advance_to(t0 + k * tick)
        held &= bool(np.hypot(*(sim.positions[cell] - (x, y0))) < cell_radius_um)
    rate = (rig.exposure_dose_j_um2(cell) - dose0) / (rig.time_s - t0)
    peak = rig.peak_intensity_w_um2(cell)
    rig.close()
    return DirectTrapping(float(margin), float(laser_w), float(sample_w), float(rate), held, float(peak))
