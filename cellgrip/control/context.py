"""What every controller is handed: :class:`ControllerContext`.

The episode builds one context from the formation, the rig's limits, the scenario's Eq. 6
speeds and the laser-power budget, and gives it to whichever controller it runs. A controller's
own settings object then holds only that controller's options (thresholds, horizons, weights),
never the rig's rate or the episode's power.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ..formations import Formation
from ..hardware.base import RigLimits
from ..physics import PhysicalParams
from ..options import Settings, option


@dataclass(frozen=True, eq=False)
class ControllerContext(Settings):
    """The world a controller acts in.

    Attributes
    ----------
    formation
        The gripper formation.
    limits
        The rig's limits (update rate, grid, safe jump, field of view, power cap).
    speed_um_s
        Linear speed v of Eq. 6 (the scenario's transport speed), µm/s.
    omega_rad_s
        Angular speed ω of Eq. 6, rad/s.
    power_w
        Total laser power budget for the formation's traps, W (split equally by default).
    workspace
        ``(xmin, ymin, xmax, ymax)`` of the scenario, µm.
    params
        Physical parameters (escape speed, stiffness), :class:`~cellgrip.physics.PhysicalParams`.
    """

    component: ClassVar[str] = "controller context"

    formation: Formation
    limits: RigLimits
    speed_um_s: float = option(1.0, "linear speed v of Eq. 6, µm/s", gt=0)
    omega_rad_s: float = option(0.25, "angular speed ω of Eq. 6, rad/s", gt=0)
    power_w: float = option(0.2, "total laser power budget of the formation's traps, W", gt=0)
    workspace: tuple[float, float, float, float] = option((0.0, 0.0, 150.0, 120.0),
                                                          "(xmin, ymin, xmax, ymax) of the scenario, µm", length=4)
    params: PhysicalParams | None = None

    def check(self) -> None:
        if self.params is None:
            object.__setattr__(self, "params", PhysicalParams())

    @property
    def update_rate_hz(self) -> float:
        """SLM ticks per second, Hz."""
        return self.limits.update_rate_hz

    @property
    def tick_s(self) -> float:
        """Time between SLM ticks, s."""
        return self.limits.tick_period_s

    @property
    def step_um(self) -> float:
        """Translation of the formation per SLM tick at Eq. 6's speed, ``v/f``, µm."""
        return self.speed_um_s / self.update_rate_hz

    @property
    def step_rad(self) -> float:
        """Rotation of the formation per SLM tick at Eq. 6's angular speed, ``ω/f``, rad."""
        return self.omega_rad_s / self.update_rate_hz

    @property
    def safe_step_um(self) -> float:
        """Largest commanded move of one trap per tick, µm.

        The rig quantises both the old and the new position to its ``min_step_um`` grid, so
        ``√2·min_step_um`` of the rig's ``max_step_um`` is kept in reserve.
        """
        lim = self.limits
        return max(lim.max_step_um - math.sqrt(2.0) * lim.min_step_um, lim.min_step_um)

    @property
    def power_per_trap_w(self) -> float:
        """Laser power of each trap under an equal split, W."""
        return self.power_w / self.formation.n

    def escape_speed_um_s(self, power_w: float | None = None) -> float:
        """Speed above which a lone bead leaves its trap at total laser power ``power_w``, µm/s.

        ``F_max/γ`` of the bead (:meth:`PhysicalParams.escape_speed_um_s`) with the sample power
        of one trap under an equal split of ``power_w`` (default: the budget).
        """
        p = self.params
        total = self.power_w if power_w is None else power_w
        per_trap_sample = p.per_trap_power_w(total, self.formation.n)
        return p.escape_speed_um_s(per_trap_sample, "bead")


__all__ = ["ControllerContext"]
