"""Template of a real rig backend: copy this file, fill in the four hooks and the reports it can give.

:class:`~cellgrip.hardware.TweezersRig` already validates and quantises every command
(field of view, power cap, safe step, number of traps), schedules it on the SLM tick and keeps
the laser-energy books. A backend only talks to the hardware. Nothing here is imported by
cellgrip; the class below raises until it is filled in.

Two more hooks matter for failing safe (docs/safety.md): ``_emergency_stop_hw()`` (laser to
zero and traps off now; the default only shows an empty hologram) and
``_read_within_hw(timeout_s)`` (a frame, or ``None`` when none comes in time; the default blocks,
so the watchdog cannot see a stalled camera). A backend with a fast position detector (a QPD)
overrides ``fast_track(duration_s, rate_hz)`` for the stiffness calibration (docs/calibration.md).

Beyond the hooks, a backend tells what else it knows of its sample by overriding the report
methods of :class:`~cellgrip.hardware.TweezersRig` (each returns ``None`` unless overridden):
``physics()`` (a :class:`~cellgrip.physics.PhysicalParams`: the estimator then models the beads
as held by their traps), ``flow_um_s()`` (a known uniform flow), ``measurement_noise_um()`` (the
tracker's noise per axis), ``ground_truth()`` (true positions, only a simulator has them) and
``cell_dose_j_um2`` (an exposure-dose measurement). The episode asks them and uses what it gets.

A backend can live in a package of its own: register it under the entry-point group
``cellgrip.rigs`` (in that package's ``pyproject.toml``)::

    [project.entry-points."cellgrip.rigs"]
    bioryx = "my_rig_package:MyRig"

and ``cellgrip.hardware.make_rig("bioryx", ...)`` builds it. Keep ``serial_only = True``: a study
then runs its trials on the rig one at a time.

Example of use once filled in::

    rig = MyRig(limits=RigLimits(field_of_view_um=(0, 0, 137, 110)))
    with rig:
        m = rig.read()                              # Measurement of the next frame
        t = rig.set_traps(traps_um, powers_w)       # laser power per trap, W
"""

from __future__ import annotations

import time

import numpy as np

from ..measurement import Measurement
from .base import RigLimits, TweezersRig


class TemplateRig(TweezersRig):
    """Skeleton of a vendor backend (e.g. a BioRyx 200 driven over its SDK).

    Parameters
    ----------
    limits
        The rig's limits; measure them on your rig (field of view, laser cap).
    slm, camera, tracker
        Whatever driver objects the vendor SDK gives you (placeholders here).
    """

    serial_only = True  # one physical rig: a study runs its trials on it one at a time

    def __init__(self, limits: RigLimits | None = None, slm=None, camera=None, tracker=None):
        super().__init__(limits)
        self._slm, self._camera, self._tracker = slm, camera, tracker
        self._t0 = time.monotonic()

    def _now_hw(self) -> float:
        # one clock for SLM ticks and camera timestamps; here the host's monotonic clock
        return time.monotonic() - self._t0

    def _set_traps_hw(self, positions_um: np.ndarray, powers_w: np.ndarray, apply_at_s: float) -> None:
        # positions are already in the field of view, on the min-step grid, and safe to jump to;
        # powers sum to at most limits.max_total_power_w. Compute the hologram (vendor phase-mask
        # software, or e.g. slmsuite's weighted Gerchberg–Saxton) and queue it for the next tick.
        raise NotImplementedError("compute a phase mask for positions_um/powers_w and queue it on the SLM")

    def _read_hw(self) -> Measurement:
        # block on the next frame, run the tracker (e.g. trackpy.locate), convert px → µm in the
        # workspace frame, and stamp the exposure time on the rig clock
        raise NotImplementedError("grab a frame, locate particles, return Measurement(t_s, positions, radii, ids)")

    def _close_hw(self) -> None:
        # turn the traps off and release the SLM and camera
        pass

    def _emergency_stop_hw(self) -> None:
        # the watchdog's last resort (TweezersRig.emergency_stop calls it, never raising past it):
        # laser power to zero through the laser's own driver first, then a blank hologram; do not
        # wait for an SLM tick. The default only shows an empty hologram through _set_traps_hw.
        raise NotImplementedError("set the laser to 0 W now, then blank the SLM")

    def _read_within_hw(self, timeout_s: float) -> Measurement | None:
        # like _read_hw, but return None when no frame comes within timeout_s: the watchdog sees
        # a stalled camera (the default blocks in _read_hw)
        raise NotImplementedError("grab a frame with a timeout (e.g. the SDK's wait-for-frame timeout)")

    # -- reports: override those the rig can give (the base class returns None) ----------------
    def measurement_noise_um(self) -> float | None:
        # the tracker's standard deviation of a detected centre per axis, µm, measured on beads
        # stuck to the coverslip; None lets the estimator use its own default
        return None
