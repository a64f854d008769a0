"""A holographic tweezers on slmsuite's hardware interface: :class:`SlmsuiteRig`.

The rig drives any SLM and camera slmsuite drives (its ``SLM`` and ``Camera`` classes: Holoeye,
Meadowlark, Hamamatsu, Santec, Thorlabs SLMs; Allied Vision, Basler, FLIR, Thorlabs,
Micro-Manager cameras, and the simulated ones), through the hooks of
:class:`~cellgrip.hardware.TweezersRig`:

* ``_set_traps_hw`` hands the traps to a worker thread, which computes the hologram
  (:class:`~cellgrip.holography.HologramEngine`, warm-started), waits for the SLM tick and writes
  it with ``slm.set_phase``; the loop never waits for it. A hologram not ready by its tick is
  counted in :attr:`SlmsuiteRig.missed_ticks` and shown at the next tick (the previous one stays
  until then); of the commands that came while one was computed, the newest is computed next;
* ``_read_hw`` takes a frame with ``camera.get_image()`` and runs the image detector
  (:mod:`cellgrip.vision`) on it;
* one clock (:class:`WallClock`, or the simulated world's) times ticks and frames;
* the laser's total power goes to a :class:`Laser` (slmsuite drives no lasers; a lab passes its
  own driver, a ``set_power_w(total_w)`` method).

A driver exception (in ``set_phase``, ``get_image`` or the laser) becomes a
:class:`~cellgrip.errors.RigFault` raised to the loop, which ends the episode with the outcome
``rig_fault`` after :meth:`~cellgrip.hardware.TweezersRig.emergency_stop` (laser to zero, a
blank SLM). Traps the SLM cannot address (beyond its Nyquist frequency, too near the zero order)
are refused before anything is written to the device. See docs/hardware.md ("slmsuite").
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from ..errors import OptionError, RigFault, RigLimitError
from ..measurement import Measurement
from ..options import NoOptions
from .base import RigLimits, TweezersRig


class Clock(Protocol):
    """The rig's time: ``now()`` in s, and ``sleep_until(t_s)``."""

    def now(self) -> float: ...

    def sleep_until(self, t_s: float) -> None: ...


class WallClock:
    """Seconds since the clock was made (``time.monotonic``)."""

    def __init__(self):
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t_s: float) -> None:
        dt = t_s - self.now()
        if dt > 0:
            time.sleep(dt)


class Laser(Protocol):
    """A laser whose output the rig sets: ``set_power_w(total_w)``."""

    def set_power_w(self, total_w: float) -> None: ...


@dataclass
class RecordedLaser:
    """A laser without a driver: keeps the power it was set to and when (:attr:`log`)."""

    clock: Any = None
    power_w: float = 0.0
    log: list[tuple[float, float]] = field(default_factory=list)

    def set_power_w(self, total_w: float) -> None:
        self.power_w = float(total_w)
        self.log.append((self.clock.now() if self.clock is not None else math.nan, self.power_w))


class SlmsuiteRig(TweezersRig):
    """Traps by holograms on an slmsuite SLM, detections from an slmsuite camera's frames.

    Parameters
    ----------
    slm
        An slmsuite SLM (``slmsuite.hardware.slms.slm.SLM``: a real one or ``SimulatedSLM``).
    camera
        The sample camera, an slmsuite ``Camera`` (its ``get_image()`` frames go to the detector).
    detector
        A frame detector (:mod:`cellgrip.vision`) built for the camera's pixel grid.
    engine
        The hologram engine (:class:`~cellgrip.holography.HologramEngine`) for the SLM's shape;
        default: one on ``optics`` with ``fourier`` as its map.
    optics
        The SLM's optics (:class:`~cellgrip.holography.SlmOptics`); default: the SLM's pixels,
        pitch and wavelength with the default objective and telescope.
    fourier
        The sample-µm → SLM-frequency map (a calibration, :class:`~cellgrip.holography.FourierMap`);
        used to build the default engine.
    limits
        Rig limits; default :class:`RigLimits` with the field of view where the camera sees and
        the SLM reaches. A field of view the SLM cannot address is refused.
    clock
        The clock of ticks and frames (default :class:`WallClock`).
    laser
        The laser (default :class:`RecordedLaser`).
    threaded
        True (default): holograms are computed and written by a worker thread at their tick.
        False: computed at once and written at its tick during the next :meth:`read` (a stepped
        simulation, whose clock moves only when asked and whose ``clock.call_at(t_s, fn)`` runs
        the write at the tick; a clock without it is waited on).
    noise_um
        The detector's rms error per axis reported to the estimator, µm (0.03).
    command_lead_s
        How long before its tick a command must come for its hologram to be ready, s. 0.05 (the
        hologram's 99th percentile on a 512 × 512 SLM beside the loop on 2 cores, docs/hardware.md):
        the loop then commands on the first frame after a tick, for the next one.
    """

    Settings = NoOptions  # built from its devices
    serial_only: ClassVar[bool] = True

    def __init__(self, slm, camera, detector, *, engine=None, optics=None, fourier=None,
                 limits: RigLimits | None = None, clock: Clock | None = None, laser: Laser | None = None,
                 threaded: bool = True, noise_um: float = 0.03, command_lead_s: float = 0.05):
        from ..holography import HologramEngine, SlmOptics

        if engine is None:
            if optics is None:
                h, w = (int(v) for v in slm.shape)
                optics = SlmOptics(width_px=w, height_px=h, pitch_um=float(np.atleast_1d(slm.pitch_um)[0]),
                                   wavelength_um=float(slm.wav_um))
            engine = HologramEngine(optics, fourier=fourier)
        if tuple(engine.optics.shape) != tuple(int(v) for v in slm.shape):
            raise OptionError(f"the hologram engine is for an SLM of {engine.optics.shape} pixels; "
                              f"this SLM has {tuple(slm.shape)}")
        self.slm, self.camera, self.detector, self.engine = slm, camera, detector, engine
        self.clock = clock if clock is not None else WallClock()
        self.laser = laser if laser is not None else RecordedLaser(self.clock)
        grid = detector.grid
        if limits is None:
            limits = RigLimits(field_of_view_um=_intersection(grid.field_of_view_um, engine.optics.addressable_um()))
        self._check_reach(limits, engine)
        super().__init__(limits)
        self.noise_um = float(noise_um)
        if not (math.isfinite(command_lead_s) and 0 <= command_lead_s < limits.tick_period_s):
            raise OptionError(f"command_lead_s must be in [0, {limits.tick_period_s:.4g}) s (one SLM tick); "
                              f"got {command_lead_s!r}")
        self.command_lead_s = float(command_lead_s)
        self.threaded = bool(threaded)
        self.missed_ticks = 0
        """Holograms not ready by their SLM tick (each was shown one or more ticks late)."""
        self.ticks = 0
        """Holograms written to the SLM."""
        self.stage_ms: dict[str, list[float]] = {"frame": [], "detect": [], "hologram": [], "write": [], "cycle": []}
        """Wall time of each stage, ms: ``frame`` (``camera.get_image``), ``detect``, ``hologram``
        (computing it), ``write`` (``slm.set_phase`` and the laser) and ``cycle`` (from a frame's
        delivery to the hologram of the command computed from it written, the wait for the SLM
        tick left out)."""
        self._frame_wall = time.perf_counter()
        self._fault: BaseException | None = None
        self._job: tuple | None = None
        self._ready: tuple | None = None  # (apply_at, phase, total power) for the stepped mode
        self._cv = threading.Condition()
        self._stop = False
        self._worker = None
        if self.threaded:
            self._worker = threading.Thread(target=self._work, name="slm-writer", daemon=True)
            self._worker.start()

    # -- what the rig reports -------------------------------------------------------------------
    def measurement_noise_um(self) -> float:
        """The detector's rms error per axis, µm."""
        return self.noise_um

    # -- hooks ----------------------------------------------------------------------------------
    def _now_hw(self) -> float:
        return float(self.clock.now())

    def _set_traps_hw(self, positions_um, powers_w, apply_at_s) -> None:
        self._raise_fault()
        # refused before the device sees anything
        if len(positions_um) > self.engine.settings.max_traps:
            raise RigLimitError(f"max_traps: {len(positions_um)} traps requested; the hologram engine holds at most "
                                f"{self.engine.settings.max_traps}")
        self.engine.fourier.check(positions_um)
        if self.threaded:
            with self._cv:
                self._job = (float(apply_at_s), np.asarray(positions_um, float), np.asarray(powers_w, float),
                             self._frame_wall)
                self._cv.notify()
        else:
            phase, total = self._compute(positions_um, powers_w)
            self._ready = (float(apply_at_s), phase, total, time.perf_counter() - self._frame_wall)

    def _read_hw(self) -> Measurement:
        self._raise_fault()
        if self._ready is not None:
            apply_at, phase, total, before_s = self._ready
            self._ready = None

            def write(phase=phase, total=total, before_s=before_s):
                try:
                    self.stage_ms["cycle"].append(1e3 * before_s + self._write(phase, total))
                except RigFault as exc:  # raised to the loop after the frame (not into the camera's retries)
                    self._fault = exc

            if hasattr(self.clock, "call_at"):  # a stepped world writes at the tick, between frames
                self.clock.call_at(apply_at, write)
            else:
                self.clock.sleep_until(apply_at)
                write()
        t0 = time.perf_counter()
        try:
            frame = self.camera.get_image()
        except Exception as exc:
            raise RigFault(f"camera: {type(exc).__name__}: {exc}") from exc
        self._raise_fault()
        t = self.clock.now()
        t1 = time.perf_counter()
        self.stage_ms["frame"].append(1e3 * (t1 - t0))
        self._frame_wall = t1
        try:
            m = self.detector.detect(np.asarray(frame), t)
        except Exception:  # a detector failure is a missed frame, not a fault of the rig
            m = Measurement(t, np.zeros((0, 2)), np.zeros(0))
        self.stage_ms["detect"].append(1e3 * (time.perf_counter() - t1))
        return m

    def _emergency_stop_hw(self) -> None:
        with self._cv:
            self._job = None
            self._stop = True
            self._cv.notify()
        errors = []
        for step in (lambda: self.laser.set_power_w(0.0),
                     lambda: self.slm.set_phase(np.zeros(tuple(self.slm.shape), np.float32), settle=False)):
            try:
                step()
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def _close_hw(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._worker is not None:
            self._worker.join(timeout=2.0)

    # -- the worker ---------------------------------------------------------------------------
    def _compute(self, positions_um, powers_w):
        pw = np.asarray(powers_w, float)
        frame = self.engine.compute(positions_um, pw if pw.sum() > 0 else None)
        self.stage_ms["hologram"].append(1e3 * frame.compute_s)
        return frame.phase_rad, float(pw.sum())

    def _write(self, phase, total_w) -> float:
        """Write a hologram and the laser power; the time it took, ms."""
        t0 = time.perf_counter()
        try:
            self.slm.set_phase(phase, settle=False)
            self.laser.set_power_w(total_w)
        except Exception as exc:
            raise RigFault(f"SLM: {type(exc).__name__}: {exc}") from exc
        self.ticks += 1
        ms = 1e3 * (time.perf_counter() - t0)
        self.stage_ms["write"].append(ms)
        return ms

    def _work(self) -> None:
        period = self.limits.tick_period_s
        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job, self._job = self._job, None
            apply_at, pos, pw, frame_wall = job
            try:
                phase, total = self._compute(pos, pw)
                before_s = time.perf_counter() - frame_wall
                now = self.clock.now()
                if now > apply_at + 1e-3:
                    self.missed_ticks += 1
                    apply_at = (math.floor(now / period + 1e-9) + 1) * period
                if self._stop:
                    return
                self.clock.sleep_until(apply_at)
                self.stage_ms["cycle"].append(1e3 * before_s + self._write(phase, total))
            except BaseException as exc:  # kept for the loop's next call
                self._fault = exc
                return

    def _raise_fault(self) -> None:
        if self._fault is not None:
            exc = self._fault
            raise exc if isinstance(exc, RigFault) else RigFault(f"hologram: {type(exc).__name__}: {exc}")

    @staticmethod
    def _check_reach(limits: RigLimits, engine) -> None:
        x0, y0, x1, y1 = limits.field_of_view_um
        corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
        f = engine.fourier.frequencies(corners)
        if np.abs(f).max() > 0.5:
            ax0, ay0, ax1, ay1 = engine.optics.addressable_um()
            raise OptionError(f"limits: field_of_view_um {limits.field_of_view_um} reaches {np.abs(f).max():.3f} "
                              f"cycles/pixel; the SLM addresses at most 0.5 (e.g. x in [{ax0:.1f}, {ax1:.1f}], "
                              f"y in [{ay0:.1f}, {ay1:.1f}] µm)")


def _intersection(a, b) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    if x1 <= x0 or y1 <= y0:
        raise OptionError(f"the camera's field of view {tuple(a)} and the SLM's addressable field {tuple(b)} do not overlap")
    return (float(x0), float(y0), float(x1), float(y1))
