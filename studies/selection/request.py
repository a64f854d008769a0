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
from cellgrip.formations import KINDS, default_spacing, spacing_range
from cellgrip.hardware.base import RigLimits
from cellgrip.physics import PhysicalParams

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


BEAD_RADIUS_UM = PhysicalParams().bead_radius_um
"""Radius of the gripper beads, µm (fixed: 5 µm silica beads)."""


@dataclass(frozen=True)
class Candidate:
    """One gripper a request considers: a formation kind at one Table I spacing.

    Attributes
    ----------
    kind
        Formation kind (``"G2"`` … ``"G6"``).
    spacing_um
        Table I spacing ``d``, µm; ``None``: the default (every bead touches the cell).
    """

    kind: str
    spacing_um: float | None = None

    @property
    def label(self) -> str:
        """``"G4"`` at the default spacing, ``"G4@6.2"`` at 6.2 µm: the name in tables and maps."""
        return self.kind if self.spacing_um is None else f"{self.kind}@{self.spacing_um:g}"


def kind_of(label: str) -> str:
    """The formation kind of a candidate label (``"G4@6.2"`` → ``"G4"``)."""
    return label.split("@", 1)[0]


def spread_spacings(kinds, steps: int, cell_radius_um: float) -> tuple[tuple[str, float], ...]:
    """``steps − 1`` further spacings per formation, evenly from the default towards the top of
    Table I's valid range (the top itself no longer grips), rounded to 0.01 µm.

    ``steps = 1`` gives none (every formation at its default spacing only).
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or not (1 <= steps <= 6):
        raise OptionError(f"spacings must be an integer in [1, 6] (spacings per formation); got {steps!r}")
    out = []
    for kind in kinds:
        d0 = default_spacing(kind, BEAD_RADIUS_UM, cell_radius_um)
        hi = spacing_range(kind, BEAD_RADIUS_UM, cell_radius_um)[1]
        out += [(kind, round(d0 + i * (hi - d0) / steps, 2)) for i in range(1, steps)]
    return tuple(out)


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
    spacings: tuple[tuple[str, float], ...] = ()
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
        set_("spacings", self._checked_spacings(kinds))
        for name, lo in (("transport_seeds", 1), ("max_episode_seeds", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not (lo <= v <= 1000):
                raise OptionError(f"{name} must be an integer in [{lo}, 1000]; got {v!r}")

    def _checked_spacings(self, kinds: tuple[str, ...]) -> tuple[tuple[str, float], ...]:
        out = set()
        for item in self.spacings:
            if not (isinstance(item, (tuple, list)) and len(item) == 2 and item[0] in kinds):
                raise OptionError(f"spacings must be (kind, µm) pairs of the candidate formations "
                                  f"{', '.join(kinds)}; got {item!r}")
            kind, d = item
            lo, hi = spacing_range(kind, BEAD_RADIUS_UM, self.cell_radius_um)
            ok = isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d) and lo <= d < hi
            if not ok:
                raise OptionError(f"spacings: the spacing of {kind} must be in [{lo:.4g}, {hi:.4g}) µm (Table I, "
                                  f"cell radius {self.cell_radius_um:g} µm); got {d!r}")
            d = float(d)
            if abs(d - default_spacing(kind, BEAD_RADIUS_UM, self.cell_radius_um)) > 1e-9:
                out.add((kind, d))  # the default spacing is always a candidate
        return tuple(sorted(out))

    @property
    def candidates(self) -> tuple[Candidate, ...]:
        """Every gripper considered: each formation at its default spacing, then its further spacings."""
        out = []
        for kind in self.formations:
            out.append(Candidate(kind))
            out += [Candidate(kind, d) for k, d in self.spacings if k == kind]
        return tuple(out)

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
        d["spacings"] = [list(p) for p in self.spacings]
        d["power_budget_w"] = self.power_budget_w
        d["rule"] = self.rule
        return d
