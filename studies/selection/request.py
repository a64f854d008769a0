"""What a formation-selection request asks: :class:`SelectionRequest`.

A request names the path (a scenario), the transport speed, the laser budget (total power and/or
the exposure dose at the cell), the cell size and the success probability wanted. It holds no
results; :mod:`studies.selection.plan_trials` says which trials decide it and
:mod:`studies.selection.decide` answers it from their evidence.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from cellgrip.errors import OptionError
from cellgrip.formations import KINDS
from cellgrip.hardware.base import RigLimits

SPEED_RANGE_UM_S = (0.1, 15.0)
"""Valid transport speeds, µm/s: up to the rig's safe jump per SLM tick (1 µm × 15 Hz)."""

CELL_RADIUS_RANGE_UM = (1.5, 5.0)
"""Valid cell radii, µm (yeast ≈ 2 µm to small mammalian cells ≈ 4–5 µm; beads stay 2.5 µm)."""


def _number(name: str, value: Any, lo: float, hi: float, *, open_lo: bool = False, none_ok: bool = False):
    """``value`` as a float in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``), else an :class:`OptionError`."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if open_lo else value >= lo) and value <= hi
    if not ok:
        left = "(" if open_lo else "["
        raise OptionError(f"{name} must be a number in {left}{lo:g}, {hi:g}]{' or none' if none_ok else ''}; got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SelectionRequest:
    """Which gripper for this path, this speed, this laser budget.

    Parameters
    ----------
    scenario
        Shipped scenario name (``straight``, ``fig5``, ``cluttered``, ...) or TOML file: the path
        shape of the closed-loop episodes.
    speed_um_s
        Transport speed v (Eq. 6), µm/s, in :data:`SPEED_RANGE_UM_S`.
    max_power_w
        Total laser power budget, W; ``None``: the rig's limit (2 W on the BioRyx 200).
    max_dose_j_um2
        Exposure-dose budget at the cell over the transport, J/µm²; ``None``: no budget. With a
        budget the rule is "fastest under the dose budget", without it "lowest dose".
    max_time_s
        Longest acceptable mean transport time, s; ``None``: no limit.
    cell_radius_um
        Radius of the transported cell, µm, in :data:`CELL_RADIUS_RANGE_UM` (beads stay 2.5 µm).
    min_success
        Success probability required, in (0, 1].
    formations
        Candidate formations (default spacing: every bead touching the cell).
    planner, controller
        Registry names of the closed-loop episodes.
    half_width
        Target half-width of the 95 % Wilson interval of the deciding success rates.
    transport_seeds
        Seeds of each power level of the straight-line bisection (Table II: 10).
    max_episode_seeds
        Most closed-loop episodes per formation and power level.
    """

    scenario: str
    speed_um_s: float
    max_power_w: float | None = None
    max_dose_j_um2: float | None = None
    max_time_s: float | None = None
    cell_radius_um: float = 2.5
    min_success: float = 0.9
    formations: tuple[str, ...] = KINDS
    planner: str = "astar"
    controller: str = "rules"
    half_width: float = 0.1
    transport_seeds: int = 10
    max_episode_seeds: int = 48
    _rig_max_w: float = field(default=RigLimits().max_total_power_w, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, str) or not self.scenario:
            raise OptionError(f"scenario must be a shipped scenario name or a TOML file; got {self.scenario!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("speed_um_s", _number("speed_um_s", self.speed_um_s, *SPEED_RANGE_UM_S))
        set_("max_power_w", _number("max_power_w", self.max_power_w, 0.0, self._rig_max_w, open_lo=True, none_ok=True))
        set_("max_dose_j_um2", _number("max_dose_j_um2", self.max_dose_j_um2, 0.0, math.inf, open_lo=True, none_ok=True))
        set_("max_time_s", _number("max_time_s", self.max_time_s, 0.0, math.inf, open_lo=True, none_ok=True))
        set_("cell_radius_um", _number("cell_radius_um", self.cell_radius_um, *CELL_RADIUS_RANGE_UM))
        set_("min_success", _number("min_success", self.min_success, 0.0, 1.0, open_lo=True))
        set_("half_width", _number("half_width", self.half_width, 0.0, 0.5, open_lo=True))
        kinds = tuple(self.formations) if not isinstance(self.formations, str) else tuple(self.formations.split(","))
        bad = [k for k in kinds if k not in KINDS]
        if not kinds or bad or len(set(kinds)) != len(kinds):
            raise OptionError(f"formations must be distinct kinds of {', '.join(KINDS)}; got {self.formations!r}")
        set_("formations", kinds)
        for name, lo in (("transport_seeds", 1), ("max_episode_seeds", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not (lo <= v <= 1000):
                raise OptionError(f"{name} must be an integer in [{lo}, 1000]; got {v!r}")

    @property
    def power_budget_w(self) -> float:
        """Total laser power allowed, W: ``max_power_w`` or the rig's limit."""
        return self._rig_max_w if self.max_power_w is None else self.max_power_w

    @property
    def rule(self) -> str:
        """``"fastest_under_dose"`` with a dose budget, else ``"lowest_dose"``."""
        return "fastest_under_dose" if self.max_dose_j_um2 is not None else "lowest_dose"

    @property
    def transport_required(self) -> int:
        """Successful seeds a power level of the bisection needs: ⌈min_success · seeds⌉."""
        return max(1, math.ceil(self.min_success * self.transport_seeds - 1e-9))

    def replace(self, **changes) -> "SelectionRequest":
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (for the JSON answer)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if not f.name.startswith("_")}
        d["formations"] = list(self.formations)
        d["power_budget_w"] = self.power_budget_w
        d["rule"] = self.rule
        return d
