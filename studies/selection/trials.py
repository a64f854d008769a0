"""The trials a selection runs, in the study harness's parameter names, and the power grid.

Two kinds of trial decide a request (see :mod:`studies.selection.plan_trials`):

* ``transport`` — the open-loop straight 100 µm push of Table II at the request's speed and
  cell radius, at one level of the power grid, one seed;
* ``episode`` — one closed-loop transport on the request's scenario at its speed, at one level
  of the power grid, one seed.

Power levels lie on a fixed logarithmic grid of the *total* laser power,
``P_k = 2^(k/24)`` W (steps of 2.9 %, Table II's bisection tolerance), so that every request
at the same speed and cell radius reuses the same trials, whatever its budget. A transport
trial takes the per-trap power at the sample; :func:`per_trap_sample_w` converts with the
power split of :meth:`cellgrip.physics.PhysicalParams.per_trap_power_w`.
"""

from __future__ import annotations

import functools
import math
from typing import Any

from cellgrip.formations import Formation
from cellgrip.physics import PhysicalParams

LEVELS_PER_OCTAVE = 24
"""Power-grid levels per doubling of the laser power."""

MIN_LEVEL = -8 * LEVELS_PER_OCTAVE
"""Lowest level of the grid (2⁻⁸ W ≈ 3.9 mW)."""


def level_power_w(level: int) -> float:
    """Total laser power of grid level ``level``, W: ``2^(level/24)``."""
    return float(2.0 ** (int(level) / LEVELS_PER_OCTAVE))


def level_at_most(power_w: float) -> int:
    """Highest grid level whose power does not exceed ``power_w`` (W)."""
    k = math.floor(LEVELS_PER_OCTAVE * math.log2(power_w) + 1e-9)
    return int(k)


def level_at_least(power_w: float) -> int:
    """Lowest grid level whose power is at least ``power_w`` (W)."""
    return int(math.ceil(LEVELS_PER_OCTAVE * math.log2(power_w) - 1e-9))


@functools.lru_cache(maxsize=32)
def physics(cell_radius_um: float) -> PhysicalParams:
    """Physical parameters with the request's cell radius (beads keep theirs)."""
    return PhysicalParams(cell_radius_um=float(cell_radius_um))


@functools.lru_cache(maxsize=4096)
def per_trap_sample_w(kind: str, total_w: float, cell_radius_um: float) -> float:
    """Per-trap power at the sample of an equal split of ``total_w`` over the formation's traps, W."""
    return physics(cell_radius_um).per_trap_power_w(total_w, Formation(kind).n)


def transport_params(kind: str, speed_um_s: float, level: int, seed: int, cell_radius_um: float,
                     spacing_um: float | None = None) -> dict[str, Any]:
    """Parameters of one ``transport`` trial (the harness's names): the gripped object is the cell
    (named, not left to :class:`~cellgrip.sim.transport.TransportSpec`'s default, Table II's bead);
    ``spacing_um`` only when it is not Table I's default."""
    out = {
        "formation": kind,
        "speed_um_s": float(speed_um_s),
        "per_trap_sample_w": per_trap_sample_w(kind, level_power_w(level), cell_radius_um),
        "seed": int(seed),
        "physics.cell_radius_um": float(cell_radius_um),
        "object_kind": "cell",
    }
    if spacing_um is not None:
        out["spacing_um"] = float(spacing_um)
    return out


def episode_params(kind: str, scenario: str, speed_um_s: float, level: int, seed: int, cell_radius_um: float,
                   planner: str = "astar", controller: str = "rules", spacing_um: float | None = None) -> dict[str, Any]:
    """Parameters of one closed-loop ``episode`` trial (the harness's names; ``spacing_um`` only
    when it is not Table I's default)."""
    out = {
        "formation": kind,
        "planner": planner,
        "controller": controller,
        "scenario": scenario,
        "seed": int(seed),
        "speed_um_s": float(speed_um_s),
        "laser_power_w": level_power_w(level),
        "physics.cell_radius_um": float(cell_radius_um),
    }
    if spacing_um is not None:
        out["spacing_um"] = float(spacing_um)
    return out


@functools.lru_cache(maxsize=1024)
def quasi_static_level(kind: str, speed_um_s: float, cell_radius_um: float) -> int:
    """Grid level just above the noise-free escape bound of the transport at Table I's default
    spacing (the bisection's start; the bisection brackets from there for any spacing)."""
    from cellgrip.physics import min_power_w

    return level_at_least(min_power_w(speed_um_s, kind, physics(cell_radius_um)))


def trial(kind: str, params: dict[str, Any]):
    """The harness :class:`~studies.harness.keys.Trial` of ``kind`` with ``params``."""
    from studies.harness.keys import Trial

    return Trial(kind, params)


@functools.lru_cache(maxsize=65536)
def transport_trial(kind: str, speed_um_s: float, level: int, seed: int, cell_radius_um: float,
                    spacing_um: float | None = None):
    """The ``transport`` trial of :func:`transport_params` (cached: walks rebuild it every round)."""
    return trial("transport", transport_params(kind, speed_um_s, level, seed, cell_radius_um, spacing_um))


@functools.lru_cache(maxsize=65536)
def episode_trial(kind: str, scenario: str, speed_um_s: float, level: int, seed: int, cell_radius_um: float,
                  planner: str = "astar", controller: str = "rules", spacing_um: float | None = None):
    """The ``episode`` trial of :func:`episode_params` (cached)."""
    return trial("episode", episode_params(kind, scenario, speed_um_s, level, seed, cell_radius_um, planner, controller,
                                           spacing_um))
