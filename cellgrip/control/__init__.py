"""Formation controllers: from an :class:`~cellgrip.estimation.Estimate` to trap positions.

Holds the :class:`Controller` protocol (one verb, ``step(estimate, t_s) -> TrapCommand``), the
:class:`TrapCommand` it returns, and :data:`REGISTRY`, which finds controllers by name
(``"rules"``: the paper's Section V algorithm, :mod:`cellgrip.control.rules`; plug-ins through
the ``cellgrip.controllers`` entry-point group). Controllers do not talk to the rig: the episode
sends their commands through a :class:`~cellgrip.hardware.TweezersRig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import OptionError
from ..formations import Formation
from ..registry import Registry

MANEUVERS = ("retain", "rotate", "translate", "hold")
"""Maneuver names: the paper's three atomic maneuvers, plus ``hold`` (goal reached, keep still)."""


@dataclass(frozen=True, eq=False)
class TrapCommand:
    """What a controller asks of the traps for the next SLM tick.

    Attributes
    ----------
    positions_um
        ``(n, 2)`` trap positions in formation order, µm.
    powers_w
        ``(n,)`` power of each trap, W (the rig's meaning of power; see
        :meth:`cellgrip.hardware.TweezersRig.set_traps`).
    maneuver
        One of :data:`MANEUVERS`.
    state
        ``(3,)`` formation state ``(x, y, θ)`` the traps realise (µm, rad).
    waypoint_index
        Index of the waypoint being approached (``len(waypoints)`` once all are reached).
    finished
        True once the last waypoint has been reached.
    bead_deviation_um
        ``(n,)`` deviation of each bead from where the generator puts it around the cell, µm.
    """

    positions_um: np.ndarray
    powers_w: np.ndarray
    maneuver: str
    state: np.ndarray
    waypoint_index: int = 0
    finished: bool = False
    bead_deviation_um: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.maneuver not in MANEUVERS:
            raise OptionError(f"maneuver must be one of {', '.join(MANEUVERS)}; got {self.maneuver!r}")


@runtime_checkable
class Controller(Protocol):
    """A formation controller.

    ``reset(waypoints, state)`` starts a path from formation state ``state``;
    ``set_waypoints(waypoints)`` swaps in a replanned path from the current state;
    ``step(estimate, t_s)`` is called once per SLM tick and returns the next :class:`TrapCommand`.
    """

    name: str
    formation: Formation

    def reset(self, waypoints: np.ndarray, state) -> None: ...

    def set_waypoints(self, waypoints: np.ndarray) -> None: ...

    def step(self, estimate, t_s: float) -> TrapCommand: ...


REGISTRY = Registry("controller", "cellgrip.controllers")
REGISTRY.register("rules", "cellgrip.control.rules:RulesController")


def available() -> list[str]:
    """Names of the registered controllers."""
    return REGISTRY.names()


def make_controller(name: str, formation: Formation, **options: Any) -> Controller:
    """A controller by registry name for ``formation``; ``options`` go to its configuration.

    Raises
    ------
    OptionError
        For an unknown name or an unknown or invalid option.
    """
    return REGISTRY.create(name, formation, **options)


__all__ = ["Controller", "MANEUVERS", "REGISTRY", "TrapCommand", "available", "make_controller"]
