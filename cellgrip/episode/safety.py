"""Failing safe: the loop's :class:`Watchdog` and its :class:`SafetyEvent` books, the planner's
deadline (:func:`call_with_deadline`), and the controller and planner wrappers that inject
faults (:class:`FaultyController`, :class:`HangingPlanner`).

What the watchdog does (docs/safety.md): a fault it sees (no frame for ``frame_timeout_periods``
frame periods, the cell unseen for ``cell_lost_frames`` frames, an exception in a step of the
loop, a non-finite or out-of-limit command, a replan past ``planner_timeout_s``) *freezes* the
traps — no command is sent any more, so they stay where the last accepted command put them —
and, unless the fault clears within ``laser_off_after_s``, the laser is switched off through
:meth:`~cellgrip.hardware.TweezersRig.emergency_stop` and the episode ends with the cause as
its outcome. A driver error, the dose budget and a stop request switch the laser off at once.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..hardware.faults import InjectedFault, first_time

CLEARABLE = frozenset({"camera_stall", "cell_lost", "detector_error", "estimator_error"})
"""Causes that clear by themselves when the fault goes away (a frame comes, the cell is seen
again, a step succeeds again); the others end the episode once the laser-off time has passed."""


class PlannerTimeout(RuntimeError):
    """A plan did not return within the planner's deadline."""


@dataclass
class SafetyEvent:
    """One safety action of an episode (times in s from the first frame; ``None``: did not happen).

    Attributes
    ----------
    cause
        ``camera_stall``, ``cell_lost``, ``detector_error``, ``estimator_error``, ``planner_error``,
        ``planner_timeout``, ``controller_error``, ``bad_command``, ``driver_error``,
        ``dose_limit`` or ``user_stop``.
    detail
        In words.
    t_fault_s
        When the fault began, as far as the loop can tell (for a stall: when the first missing
        frame was due; with an injected fault: the injection time).
    t_seen_s
        When the loop saw it.
    t_frozen_s
        From when no trap moved any more (the tick the last accepted command lands on).
    t_laser_off_s
        When the laser was commanded to zero.
    t_cleared_s
        When the fault cleared and control resumed.
    """

    cause: str
    detail: str
    t_fault_s: float
    t_seen_s: float
    t_frozen_s: float
    t_laser_off_s: float | None = None
    t_cleared_s: float | None = None

    def to_dict(self) -> dict:
        def r(v):
            return None if v is None else round(float(v), 6)

        return {"cause": self.cause, "detail": self.detail, "t_fault_s": r(self.t_fault_s), "t_seen_s": r(self.t_seen_s),
                "t_frozen_s": r(self.t_frozen_s), "t_laser_off_s": r(self.t_laser_off_s),
                "t_cleared_s": r(self.t_cleared_s)}


class Watchdog:
    """The safety books of one episode: the open event (if any) and every event so far.

    Parameters
    ----------
    laser_off_after_s
        A frozen formation whose fault has not cleared this long after it froze gets the laser
        switched off, s.
    injected
        The episode's injected faults (their times become the events' ``t_fault_s``).
    """

    def __init__(self, laser_off_after_s: float, injected=()):
        self.laser_off_after_s = float(laser_off_after_s)
        self.injected = tuple(injected)
        self.events: list[SafetyEvent] = []
        self.open: SafetyEvent | None = None

    @property
    def frozen(self) -> bool:
        """True while a fault holds the traps frozen."""
        return self.open is not None

    def fault_time(self, cause: str, seen_s: float, default_s: float) -> float:
        """``t_fault_s`` of ``cause``: the injection time of the fault behind it, else ``default_s``."""
        kinds = {"camera_stall": ("camera_stall",), "detector_error": ("detector_error",),
                 "controller_error": ("controller_error",), "bad_command": ("controller_nan",),
                 "planner_timeout": ("planner_hang",), "driver_error": ("driver_error",)}.get(cause, ())
        t = min((first_time(self.injected, k) for k in kinds), default=math.inf)
        return t if t <= seen_s + 1e-9 else default_s

    def trip(self, cause: str, detail: str, seen_s: float, frozen_s: float, fault_s: float | None = None) -> SafetyEvent:
        """Open an event (the traps are frozen from ``frozen_s``)."""
        ev = SafetyEvent(cause, detail, self.fault_time(cause, seen_s, seen_s if fault_s is None else fault_s),
                         seen_s, frozen_s)
        self.events.append(ev)
        self.open = ev
        return ev

    def laser_due(self, now_s: float) -> bool:
        """True once the open event has been frozen for ``laser_off_after_s``."""
        return self.open is not None and now_s >= self.open.t_frozen_s + self.laser_off_after_s - 1e-9

    def clear(self, now_s: float) -> None:
        """The open event's fault went away: control resumes."""
        self.open.t_cleared_s = now_s
        self.open = None


def call_with_deadline(fn, timeout_s: float, stop: threading.Event | None = None):
    """``fn()`` in a daemon thread; its result, its exception, or :class:`PlannerTimeout` after
    ``timeout_s`` s of wall time or as soon as ``stop`` is set (the thread is then abandoned: it
    cannot be killed)."""
    out: dict = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as exc:  # handed to the caller
            out["error"] = exc

    t = threading.Thread(target=target, name="cellgrip-plan", daemon=True)
    t.start()
    deadline = time.monotonic() + timeout_s
    while t.is_alive() and time.monotonic() < deadline and not (stop is not None and stop.is_set()):
        t.join(min(0.05, max(0.0, deadline - time.monotonic())))
    if t.is_alive():
        if stop is not None and stop.is_set():
            raise PlannerTimeout("a stop was requested while planning")
        raise PlannerTimeout(f"the planner did not return within {timeout_s:g} s")
    if "error" in out:
        raise out["error"]
    return out["value"]


class FaultyController:
    """A controller that raises (``controller_error``) or returns non-finite traps
    (``controller_nan``) from a time on; everything else is the wrapped controller's.

    ``elapsed`` gives the episode's time from its first frame, s.
    """

    def __init__(self, controller, faults, elapsed):
        self._inner = controller
        self._error_s = first_time(faults, "controller_error")
        self._nan_s = first_time(faults, "controller_nan")
        self._elapsed = elapsed

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def step(self, estimate, t_s: float):
        t = self._elapsed()
        if t >= self._error_s:
            raise InjectedFault(f"injected controller_error (from t={self._error_s:g} s)")
        cmd = self._inner.step(estimate, t_s)
        if t >= self._nan_s:
            cmd.positions_um[...] = np.nan
        return cmd


class HangingPlanner:
    """A planner that never returns once :attr:`armed` (until :meth:`release`); the wrapped
    planner's otherwise."""

    def __init__(self, planner):
        self._inner = planner
        self.name = getattr(planner, "name", type(planner).__name__)
        self.armed = False
        self._release = threading.Event()

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def plan(self, *args, **kwargs):
        if self.armed:
            self._release.wait()
            raise PlannerTimeout("released after an injected planner_hang")
        return self._inner.plan(*args, **kwargs)

    def release(self) -> None:
        """Let a hung call return (the episode has ended)."""
        self._release.set()


__all__ = ["CLEARABLE", "FaultyController", "HangingPlanner", "PlannerTimeout", "SafetyEvent", "Watchdog",
           "call_with_deadline"]
