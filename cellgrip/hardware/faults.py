"""Injected faults: :class:`Fault` (what fails, from when), :func:`parse_fault` (``FAULT@T_S``)
and :class:`FaultyRig`, a wrapper that makes any :class:`~cellgrip.hardware.TweezersRig` fail.

Every fault takes effect at ``t_s`` seconds after the episode's first frame and persists:

``camera_stall``
    no frame is delivered any more (the wrapped rig keeps running; its frames are dropped);
``detector_error``
    the measurement step raises (with an image detector or the position model);
``driver_error``
    the backend raises :class:`~cellgrip.errors.RigFault` on the next trap command;
``controller_error``, ``controller_nan``
    the controller raises, or returns non-finite trap positions
    (:class:`cellgrip.episode.safety.FaultyController`);
``planner_hang``
    a replan is forced at ``t_s`` and the planner never returns
    (:class:`cellgrip.episode.safety.HangingPlanner`).

The first three act on the rig and are :class:`FaultyRig`'s; the episode runner wraps its
controller and planner for the others. See docs/safety.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError, RigFault
from ..measurement import Measurement
from .base import TweezersRig

FAULTS = ("camera_stall", "detector_error", "controller_error", "controller_nan", "planner_hang", "driver_error")
"""The faults that can be injected."""

RIG_FAULTS = ("camera_stall", "detector_error", "driver_error")
"""The faults :class:`FaultyRig` injects (the others act on the controller and the planner)."""


class InjectedFault(RuntimeError):
    """The exception an injected ``detector_error`` or ``controller_error`` raises."""


@dataclass(frozen=True)
class Fault:
    """One injected fault: ``kind`` (one of :data:`FAULTS`) from ``t_s`` s after the first frame on."""

    kind: str
    t_s: float

    def __post_init__(self) -> None:
        if self.kind not in FAULTS:
            raise OptionError(f"fault must be one of {', '.join(FAULTS)}; got {self.kind!r}")
        if not (isinstance(self.t_s, (int, float)) and math.isfinite(self.t_s) and self.t_s >= 0):
            raise OptionError(f"fault time of {self.kind} must be a finite number of s >= 0; got {self.t_s!r}")

    def __str__(self) -> str:
        return f"{self.kind}@{self.t_s:g}"


def parse_fault(text: str) -> Fault:
    """``"FAULT@T_S"`` (e.g. ``"camera_stall@12.5"``) as a :class:`Fault`; OptionError naming what is wrong."""
    kind, at, t = str(text).partition("@")
    if not at:
        raise OptionError(f"--inject: give FAULT@T_S (e.g. camera_stall@10), FAULT one of {', '.join(FAULTS)}; "
                          f"got {text!r}")
    try:
        t_s = float(t)
    except ValueError:
        raise OptionError(f"--inject: the time after @ must be a number of s; got {t!r}") from None
    return Fault(kind.strip(), t_s)


def first_time(faults, kind: str) -> float:
    """The earliest time of a fault of ``kind`` in ``faults``, s (``inf``: none)."""
    return min((f.t_s for f in faults if f.kind == kind), default=math.inf)


class FaultyRig(TweezersRig):
    """Any rig, with :data:`RIG_FAULTS` injected (times from its first frame).

    Commands go through this rig's own checks and then the wrapped rig's; frames come from the
    wrapped rig. Reports (physics, dose, ground truth, ...) are the wrapped rig's.

    Parameters
    ----------
    rig
        The rig to wrap.
    faults
        :class:`Fault` objects; those not of :data:`RIG_FAULTS` are ignored here.
    """

    def __init__(self, rig: TweezersRig, faults=()):
        super().__init__(rig.limits)
        self.rig = rig
        self.command_lead_s = rig.command_lead_s
        self.serial_only = rig.serial_only
        self._at = {k: first_time(faults, k) for k in RIG_FAULTS}
        self._t0: float | None = None  # rig time of the first frame
        self._last_frame_s = -math.inf

    def _elapsed(self) -> float:
        return -math.inf if self._t0 is None else self.rig.time_s - self._t0

    def _active(self, kind: str) -> bool:
        return self._elapsed() >= self._at[kind]

    # -- hooks ---------------------------------------------------------------------------------
    def _now_hw(self) -> float:
        return self.rig.time_s

    def _set_traps_hw(self, positions_um: np.ndarray, powers_w: np.ndarray, apply_at_s: float) -> None:
        if self._active("driver_error"):
            raise RigFault(f"injected driver_error (from t={self._at['driver_error']:g} s)")
        self.rig.set_traps(positions_um, powers_w)

    def _read_hw(self) -> Measurement:
        m = self._read_within_hw(math.inf)
        assert m is not None
        return m

    def _read_within_hw(self, timeout_s: float) -> Measurement | None:
        while True:
            m = self.rig.read()
            if self._t0 is None:
                self._t0 = m.t_s
            if not self._active("camera_stall"):
                break
            if m.t_s - self._last_frame_s >= timeout_s:
                return None  # (the stalled frames are dropped)
        if self._active("detector_error"):
            raise InjectedFault(f"injected detector_error (from t={self._at['detector_error']:g} s)")
        self._last_frame_s = m.t_s
        return m

    def _emergency_stop_hw(self) -> None:
        self.rig.emergency_stop()
        if self.rig.stop_error is not None:
            raise RigFault(self.rig.stop_error)

    def _close_hw(self) -> None:
        self.rig.close()

    # -- reports: the wrapped rig's ------------------------------------------------------------
    def physics(self):
        return self.rig.physics()

    def flow_um_s(self):
        return self.rig.flow_um_s()

    def measurement_noise_um(self):
        return self.rig.measurement_noise_um()

    def ground_truth(self):
        return self.rig.ground_truth()

    @property
    def cell_dose_j_um2(self):
        return self.rig.cell_dose_j_um2

    @property
    def cell_peak_intensity_w_um2(self):
        return self.rig.cell_peak_intensity_w_um2

    @property
    def laser_energy_j(self) -> float:
        return self.rig.laser_energy_j


__all__ = ["FAULTS", "RIG_FAULTS", "Fault", "FaultyRig", "InjectedFault", "first_time", "parse_fault"]
