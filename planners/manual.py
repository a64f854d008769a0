"""Hand-picked waypoints as a plan (Section VI, Figs. 6–7): :class:`ManualWaypoints`.

The paper demonstrates the formation controller "by inputting manually selected waypoints";
this planner (registry name ``manual``) turns positions ``W_1 … W_k`` into a path from the
problem's start: for G2/G3 an in-place rotation to face each next waypoint, then the translation
to it (so the path is executable and its Eq. 6 cost is the time of exactly these motions); for
G4/G6 straight translations at the start heading. It ignores obstacles: use it in open
workspaces.

The waypoints are given to the constructor or as options (``problem.options``, declared in
:class:`ManualSettings`; ``cellgrip options planner manual``); an option overrides the
constructor's value.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cellgrip.errors import OptionError
from cellgrip.options import Settings, option
from cellgrip.planning import Plan, PlanningProblem, PlanStats
from cellgrip.units import wrap_angle


def _positions(value) -> np.ndarray:
    """``value`` as a non-empty ``(k, 2)`` array of finite µm; :class:`OptionError` otherwise."""
    try:
        p = np.asarray(value, float).reshape(-1, 2)
    except (TypeError, ValueError):
        p = np.zeros((0, 2))
    if len(p) == 0 or not np.all(np.isfinite(p)):
        raise OptionError(f"positions_um must be a non-empty (k, 2) array of finite µm; got {value!r}")
    return p


def _is_positions(value) -> bool:
    try:
        _positions(value)
    except OptionError:
        return False
    return True


@dataclass(frozen=True)
class ManualSettings(Settings):
    """Declared options of :class:`ManualWaypoints` (see the module docstring)."""

    component = "planner manual"
    positions_um: object = option(None, "waypoints W_1 … W_k [[x, y], ...], µm; none: the constructor's", kind=object,
                                  test=_is_positions, valid="a non-empty list of [x, y] pairs of finite µm",
                                  none_ok=True)
    final_heading_rad: float | None = option(None, "G2/G3 (or free-rotation G4/G6) heading at the last waypoint, rad; "
                                             "none: the constructor's (or the heading of the last translation)",
                                             kind=float, none_ok=True)


class ManualWaypoints:
    """A :class:`~cellgrip.planning.Planner` serving hand-picked waypoints (see the module docstring).

    Parameters
    ----------
    positions_um
        ``(k, 2)`` waypoint positions, µm; ``None``: given as the option ``positions_um``.
    final_heading_rad
        G2/G3 (or free-rotation G4/G6) heading at the last waypoint, rad; ``None`` keeps the
        heading of the last translation.
    """

    name = "manual"
    Settings = ManualSettings

    def __init__(self, positions_um=None, final_heading_rad: float | None = None):
        self.positions_um = None if positions_um is None else _positions(positions_um)
        self.final_heading_rad = final_heading_rad

    def plan(self, problem: PlanningProblem) -> Plan:
        """The path through the waypoints from the problem's start.

        Raises
        ------
        OptionError
            Unknown option, or no waypoints (neither the constructor's nor ``positions_um``).
        """
        t0 = time.perf_counter()
        opts = self.Settings.from_mapping(problem.options)
        positions = _positions(opts.positions_um) if opts.positions_um is not None else self.positions_um
        if positions is None:
            raise OptionError("planner manual: option positions_um must be given (no waypoints)")
        final = opts.final_heading_rad if opts.final_heading_rad is not None else self.final_heading_rad
        x, y, th = problem.scenario.start
        w = [(x, y, th)]
        for px, py in positions:
            if problem.heading_motion:
                if math.hypot(px - x, py - y) > 1e-9:
                    bearing = math.atan2(py - y, px - x)
                    if abs(float(wrap_angle(bearing - th))) > 1e-12:
                        th = bearing
                        w.append((x, y, th))
            x, y = float(px), float(py)
            w.append((x, y, th))
        if problem.turns and final is not None and abs(float(wrap_angle(final - th))) > 1e-12:
            w.append((x, y, float(final)))
        return Plan.from_waypoints(problem, w, self.name, PlanStats(wall_time_s=time.perf_counter() - t0))


__all__ = ["ManualSettings", "ManualWaypoints"]
