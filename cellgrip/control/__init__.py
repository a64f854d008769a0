"""Formation controllers: from an :class:`~cellgrip.estimation.Estimate` to trap positions.

Holds the :class:`Controller` protocol (everything the episode loop uses of a controller: the
verb ``step(estimate, t_s) -> TrapCommand``, ``reset``/``set_waypoints`` and the path it is on),
the :class:`TrapCommand` it returns, and :data:`REGISTRY`, which finds controllers by name
(``"rules"``: the paper's Section V algorithm, :mod:`cellgrip.control.rules`; plug-ins through
the ``cellgrip.controllers`` entry-point group). Every controller is built as
``Controller(context, **options)``: the :class:`~cellgrip.control.context.ControllerContext`
says what the world is (formation, rig limits and safe step, Eq. 6 speeds, power budget), the
options are the controller's own, declared as its ``Settings`` class (:mod:`cellgrip.options`).
Controllers do not talk to the rig: the episode sends their commands through a
:class:`~cellgrip.hardware.TweezersRig`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import OptionError
from ..formations import Formation
from ..options import Settings
from ..registry import Registry
from .context import ControllerContext

MANEUVERS = ("retain", "rotate", "translate", "hold")
"""Maneuver names of the ``rules`` controller: the paper's three atomic maneuvers, plus ``hold``
(goal reached, keep still). Records always count these; other controllers may report labels of
their own (see :func:`is_maneuver_label`)."""

_LABEL = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_PAPER_LABELS = frozenset(MANEUVERS)


def is_maneuver_label(label: object) -> bool:
    """True for a valid maneuver label: a non-empty identifier-like string (``track``, ``mpc_1``).

    A controller that does not think in the paper's maneuvers (an MPC) reports its own label;
    records count it, plots give it a colour of its own.
    """
    if type(label) is str and label in _PAPER_LABELS:  # (every tick of the rules controller)
        return True
    return isinstance(label, str) and _LABEL.fullmatch(label) is not None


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
        What the controller is doing this tick: one of :data:`MANEUVERS` for the ``rules``
        controller, any identifier-like label (:func:`is_maneuver_label`) for others.
    state
        ``(3,)`` formation state ``(x, y, θ)`` the traps realise (µm, rad).
    waypoint_index
        Index of the waypoint being approached (``len(waypoints)`` once all are reached).
    finished
        True once the last waypoint has been reached.
    bead_deviation_um
        ``(n,)`` deviation of each bead from where the generator puts it around the cell, µm.
    prediction_um
        ``(N + 1, 2)`` the cell path a predictive controller expects over its horizon (row 0
        now), µm; ``None`` when it made no prediction this tick.
    """

    positions_um: np.ndarray
    powers_w: np.ndarray
    maneuver: str
    state: np.ndarray
    waypoint_index: int = 0
    finished: bool = False
    bead_deviation_um: np.ndarray | None = None
    prediction_um: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not is_maneuver_label(self.maneuver):
            raise OptionError("TrapCommand.maneuver must be a label of letters, digits and _ starting with a letter "
                              f"(e.g. {', '.join(MANEUVERS)}); got {self.maneuver!r}")


@runtime_checkable
class Controller(Protocol):
    """A formation controller: what the episode loop uses of one.

    Every controller declares its options as the class attribute ``Settings`` (a
    :class:`cellgrip.options.Settings`; :class:`~cellgrip.options.NoOptions` for none). It is
    built as ``cls(context, settings=SETTINGS)`` with those options already validated (by
    :class:`~cellgrip.episode.EpisodeConfig`), or as ``cls(context, **options)``
    (:func:`make_controller`).

    Attributes
    ----------
    name
        Registry name.
    context
        The :class:`~cellgrip.control.context.ControllerContext` it acts in.
    formation
        The gripper formation (``context.formation``).
    waypoints
        ``(m, 3)`` the path being followed (the controller may have simplified the one given).
    waypoint_index
        Index of the waypoint being approached (``len(waypoints)`` once all are reached); the
        loop checks ``waypoints[waypoint_index:]`` against the obstacles.
    finished
        True once the last waypoint has been reached.
    state
        ``(3,)`` the commanded formation state ``(x, y, θ)`` (µm, rad); replans start there.

    Methods
    -------
    reset(waypoints, state)
        Start a path with the formation at ``state``.
    set_waypoints(waypoints)
        Swap in a replanned path from the current state.
    step(estimate, t_s)
        Called once per SLM tick; returns the next :class:`TrapCommand`.
    hold_at(state)
        Optional: take ``state`` as the commanded state, because the loop sent that instead of
        the last command (the contact guard held the formation or stepped it aside). A
        controller without it is never guarded.
    """

    name: str
    context: ControllerContext

    @property
    def formation(self) -> Formation: ...

    @property
    def waypoints(self) -> np.ndarray: ...

    @property
    def waypoint_index(self) -> int: ...

    @property
    def finished(self) -> bool: ...

    @property
    def state(self) -> np.ndarray: ...

    def reset(self, waypoints: np.ndarray, state) -> None: ...

    def set_waypoints(self, waypoints: np.ndarray) -> None: ...

    def step(self, estimate, t_s: float) -> TrapCommand: ...


REGISTRY = Registry("controller", "cellgrip.controllers")
REGISTRY.register("rules", "cellgrip.control.rules:RulesController")
REGISTRY.register("mpc", "cellgrip.control.mpc:MPCController")


def available() -> list[str]:
    """Names of the registered controllers."""
    return REGISTRY.names()


def make_controller(name: str, context: ControllerContext, settings: Settings | None = None, **options: Any) -> Controller:
    """The controller registered as ``name``, acting in ``context``, with its own options.

    Parameters
    ----------
    name
        Registry name (:func:`available`).
    context
        Formation, rig limits, Eq. 6 speeds and power budget.
    settings
        The controller's options as its validated ``Settings`` object (what
        :class:`~cellgrip.episode.EpisodeConfig` keeps as ``controller_settings``); or
    options
        the same as keywords (``cellgrip options controller NAME`` lists them).

    Raises
    ------
    OptionError
        For an unknown name or an unknown or invalid option.
    """
    if not isinstance(context, ControllerContext):
        raise OptionError(f"controller {name!r} needs a ControllerContext; got {type(context).__name__}")
    if settings is not None:
        return REGISTRY.create(name, context, settings=settings, **options)
    return REGISTRY.create(name, context, **options)


__all__ = ["Controller", "ControllerContext", "MANEUVERS", "REGISTRY", "TrapCommand", "available",
           "is_maneuver_label", "make_controller"]
