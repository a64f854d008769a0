"""The one door to a holographic tweezers: :class:`TweezersRig` and its :class:`RigLimits`.

Template pattern (as slmsuite's hardware classes): the public methods of :class:`TweezersRig`
validate every command against the rig's limits, quantise it and keep the books; a backend
(a real rig, or :class:`~cellgrip.hardware.SimulatedRig`) only fills in the private hooks

* ``_now_hw() -> float`` — the rig clock, s;
* ``_set_traps_hw(positions_um, powers_w, apply_at_s)`` — load a hologram to be shown at the
  SLM tick ``apply_at_s``;
* ``_read_hw() -> Measurement`` — block until the next camera frame is delivered;
* ``_close_hw()`` — release the hardware (optional);
* ``_emergency_stop_hw()`` — laser to zero and traps off at once (optional: the default shows an
  empty hologram now; a backend with a laser driver sets its power to zero);
* ``_read_within_hw(timeout_s) -> Measurement | None`` — the next frame, or ``None`` when none
  comes within ``timeout_s`` (optional: the default blocks in ``_read_hw``, so a backend whose
  camera can stall overrides it for the loop's watchdog to see the stall).

and declares what else it can report by overriding the report methods, each ``None`` by
default ("this rig cannot tell"): :meth:`TweezersRig.physics` (the sample's physics),
:meth:`TweezersRig.flow_um_s` (a known uniform flow), :meth:`TweezersRig.measurement_noise_um`
(the camera's noise), :meth:`TweezersRig.ground_truth` (the true positions of the particles, a
:class:`SampleTruth`) and :attr:`TweezersRig.cell_dose_j_um2` (the exposure dose of the cell).
The episode asks these, and uses what a rig reports (the estimator's models, the true error and
gap, the dose in the record).

Powers given to :meth:`TweezersRig.set_traps` are *laser* powers assigned to each trap, W; their
sum is the total laser power drawn (what Table II reports), capped by
``RigLimits.max_total_power_w``. What reaches the sample is smaller by the hologram and sample
efficiencies (:meth:`cellgrip.physics.PhysicalParams.sample_power_w`).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from ..errors import OptionError, RigLimitError
from ..measurement import Measurement
from ..options import Settings, option
from ..physics import PhysicalParams
from ..slm import SLM_RATE_HZ, SLM_STEP_UM
from ..validation import trap_arrays


@dataclass(frozen=True)
class RigLimits(Settings):
    """Limits of a holographic tweezers rig (defaults: the BioRyx 200 of the paper).

    Attributes
    ----------
    update_rate_hz
        SLM hologram update rate, Hz. 15 (the paper). Commands take effect at the next tick
        ``k / update_rate_hz``.
    min_step_um
        Smallest trap displacement the SLM resolves, µm. 0.15 (the paper); trap positions are
        quantised to this grid.
    max_step_um
        Largest safe jump of one trap between two SLM ticks, µm. 1.0 (an assumption: 0.4 bead
        radii, well inside the range where the trap force still rises, so a bead is recaptured;
        it caps open-loop speed at 15 µm/s).
    field_of_view_um
        ``(xmin, ymin, xmax, ymax)`` region the SLM can steer traps into and the camera sees,
        µm. (0, 0, 150, 120): about 1400 × 1120 px at 0.107 µm/px with the 60x objective; the
        paper does not state it.
    max_total_power_w
        Cap on the total laser power, W. 2.0 (the largest power of Table II; a 2 W class
        532 nm laser).
    max_traps
        Most traps one hologram may hold. 200 (the BioRyx 200's name).
    """

    component: ClassVar[str] = "limits"

    update_rate_hz: float = option(SLM_RATE_HZ, "SLM hologram update rate, Hz", gt=0)
    min_step_um: float = option(SLM_STEP_UM, "smallest trap displacement the SLM resolves, µm", gt=0)
    max_step_um: float = option(1.0, "largest safe jump of one trap between two ticks, µm (>= min_step_um)", gt=0)
    field_of_view_um: tuple[float, float, float, float] = option(
        (0.0, 0.0, 150.0, 120.0), "(xmin, ymin, xmax, ymax) the traps and the camera reach, µm", length=4)
    max_total_power_w: float = option(2.0, "cap on the total laser power, W", gt=0)
    max_traps: int = option(200, "most traps one hologram may hold", ge=1)

    def check(self) -> None:
        if self.max_step_um < self.min_step_um:
            raise OptionError(
                f"limits: option max_step_um must be >= min_step_um={self.min_step_um:g} µm; got {self.max_step_um!r}"
            )
        x0, y0, x1, y1 = self.field_of_view_um
        if x1 <= x0 or y1 <= y0:
            raise OptionError(
                f"limits: option field_of_view_um must be (xmin, ymin, xmax, ymax) µm with xmax > xmin and "
                f"ymax > ymin; got {self.field_of_view_um!r}"
            )

    @property
    def tick_period_s(self) -> float:
        """Time between SLM updates, s."""
        return 1.0 / self.update_rate_hz

    @property
    def max_speed_um_s(self) -> float:
        """Fastest open-loop trap speed the step limit allows, µm/s."""
        return self.max_step_um * self.update_rate_hz

    def quantise(self, positions_um) -> np.ndarray:
        """Round positions to the SLM's ``min_step_um`` grid (origin at 0), µm."""
        # np.rint is np.round's decimals=0 case without its Python wrapper (halves to even)
        return np.rint(np.asarray(positions_um, float) / self.min_step_um) * self.min_step_um

    def next_tick_s(self, t_s: float) -> float:
        """The first SLM tick strictly after ``t_s``, s."""
        k = math.floor(t_s * self.update_rate_hz + 1e-9) + 1
        return k / self.update_rate_hz


@dataclass(frozen=True, eq=False)
class SampleTruth:
    """The true state of a rig's sample, from a rig that knows it (a simulator).

    Attributes
    ----------
    particles
        The particles now: an object with ``positions`` ``(N, 2)`` µm, ``radii`` ``(N,)`` µm and
        ``n_particles`` (a :class:`~cellgrip.sim.Simulator`), read as the episode runs.
    index
        Particle name → row of ``particles``: ``"cell"`` (the gripped cell), ``"bead:<i>"``
        (gripper bead ``i``, formation order), ``"obstacle:<j>"`` (scenario obstacle ``j``).
    """

    particles: Any
    index: Mapping[str, int]


class TweezersRig(ABC):
    """Abstract holographic tweezers: validated commands in, timestamped detections out.

    Subclasses fill in ``_now_hw``, ``_set_traps_hw`` and ``_read_hw`` (and optionally
    ``_close_hw``); they never re-check limits. A subclass that knows more of its sample says so
    by overriding the report methods (:meth:`physics`, :meth:`flow_um_s`,
    :meth:`measurement_noise_um`, :meth:`ground_truth`, :attr:`cell_dose_j_um2`,
    :attr:`cell_peak_intensity_w_um2`; ``None`` by default). See :mod:`cellgrip.hardware.template`.

    Parameters
    ----------
    limits
        The rig's :class:`RigLimits`.

    Attributes
    ----------
    serial_only
        Class attribute: True (the default) for a backend that drives one piece of hardware, so
        that a study runs its trials on it one at a time; False for a backend of which many
        independent instances can run at once (:class:`~cellgrip.hardware.SimulatedRig`).
    """

    serial_only: ClassVar[bool] = True

    command_lead_s: float = 0.0
    """How long before its SLM tick a command must arrive to be shown at it (the backend's
    hologram computation), s: a command lands on the first tick at least this far ahead. 0 for a
    backend that shows a command at the very next tick."""

    stopped: bool = False
    """True after :meth:`emergency_stop`."""

    stop_error: str | None = None
    """What the backend raised during :meth:`emergency_stop`, if it did."""

    def __init__(self, limits: RigLimits | None = None):
        self._limits = limits if limits is not None else RigLimits()
        if not isinstance(self._limits, RigLimits):
            raise TypeError(f"limits must be a RigLimits; got {type(self._limits).__name__}")
        self._applied = (np.zeros((0, 2)), np.zeros(0))  # shown by the SLM now
        self._applied_since_s = 0.0
        self._pending: tuple[float, np.ndarray, np.ndarray] | None = None
        self._energy_j = 0.0
        self._last_read_t_s = -math.inf
        self._closed = False
        self._sent: np.ndarray | None = None  # the last positions handed to the backend
        self.trap_map = None
        """The calibrated :class:`~cellgrip.calibration.TrapMap` (commanded → landed), or ``None``:
        commands go to the backend pre-distorted by its inverse so that traps land where asked."""
        self.camera_map = None
        """The calibrated camera map ``(M (2, 2), b (2,))`` (detected = M · true + b), or ``None``:
        every frame's detections are mapped back through its inverse."""
        self.power_map = None
        """The calibrated :class:`~cellgrip.calibration.PowerMap`, or ``None``: each trap's power
        is divided by its relative power there (the total kept) so that traps of equal
        command hold equally."""
        self.backend_max_jump_um = 0.0
        """Largest jump of one trap between two commands handed to the backend, µm."""
        self.backend_max_power_w = 0.0
        """Largest total laser power handed to the backend, W."""

    # -- public API ----------------------------------------------------------------------------
    @property
    def limits(self) -> RigLimits:
        """The rig's limits."""
        return self._limits

    @property
    def time_s(self) -> float:
        """The rig clock, s."""
        return float(self._now_hw())

    def set_traps(self, positions_um, powers_w) -> float:
        """Command every trap; returns the time the command takes effect (next SLM tick), s.

        A later command before that tick replaces this one. Positions are quantised to
        ``limits.min_step_um``.

        Parameters
        ----------
        positions_um
            ``(k, 2)`` trap positions in the workspace frame, µm (``k = 0`` turns every trap off).
        powers_w
            ``(k,)`` laser power assigned to each trap, W (≥ 0; their sum is the total laser
            power).

        Returns
        -------
        float
            ``applied_at_s``, the SLM tick at which the traps move: the first at least
            :attr:`command_lead_s` ahead.

        Raises
        ------
        RigLimitError
            With the limit's name: ``max_traps``, ``field_of_view_um``, ``max_total_power_w`` or
            ``max_step_um`` (a trap would jump further than the safe step in one tick; with an
            unchanged number of traps, trap i is compared with trap i as shown now).
        ValueError
            For malformed input (shapes, non-finite values, negative powers).
        """
        self._check_open()
        pos, pw = trap_arrays(positions_um, powers_w)
        lim = self._limits
        if len(pos) > lim.max_traps:
            raise RigLimitError(f"max_traps: {len(pos)} traps requested; the rig holds at most {lim.max_traps}")
        self._check_field_of_view(pos)
        total = float(pw.sum())
        if total > lim.max_total_power_w * (1 + 1e-12):
            raise RigLimitError(
                f"max_total_power_w: total laser power {total:.4g} W exceeds the cap of {lim.max_total_power_w:g} W"
            )
        q = lim.quantise(pos)
        now = self.time_s
        self._settle(now)
        self._check_step(q)
        apply_at = lim.next_tick_s(now + self.command_lead_s)
        self._book_sent(q, pw)
        self._set_traps_hw(*self._device_command(q, pw), apply_at)
        self._pending = (apply_at, q, pw)
        return apply_at

    def use_calibration(self, document) -> None:
        """Load a calibration document (:func:`cellgrip.calibration.load_calibration`): a
        ``traps`` one sets :attr:`trap_map`, a ``pixels`` one :attr:`camera_map`, a
        ``stiffness`` one :attr:`power_map`."""
        from ..calibration import PowerMap, TrapMap

        kind = document["calibration"]["kind"]
        if kind == "traps":
            self.trap_map = TrapMap.from_dict(document["fit"])
        elif kind == "stiffness":
            self.power_map = PowerMap.from_dict(document["fit"]["power_map"])
        elif kind == "pixels":
            fit = document["fit"]
            self.camera_map = (np.asarray(fit["matrix"], float), np.asarray(fit["offset_um"], float))
        else:
            raise ValueError(f"unknown calibration kind {kind!r}; valid: traps, pixels, stiffness")

    def _device_command(self, q: np.ndarray, pw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the backend is handed for the validated traps ``q`` and powers ``pw``: with a
        calibration, positions pre-distorted and powers evened out across the field."""
        if not len(q):
            return q.copy(), pw.copy()
        if self.power_map is not None and pw.sum() > 0:
            even = pw / self.power_map.factor(q)
            pw = even * (pw.sum() / even.sum())  # (the total, checked against the cap, kept)
        if self.trap_map is not None:
            q = self.trap_map.inverse(q)
        return q.copy(), pw.copy()

    def _book_sent(self, q: np.ndarray, pw: np.ndarray) -> None:
        """Keep the largest jump and total power of the commands handed to the backend."""
        prev = self._sent
        if prev is not None and len(prev) == len(q) and len(q):
            d = q - prev
            self.backend_max_jump_um = max(self.backend_max_jump_um, float(np.hypot(d[:, 0], d[:, 1]).max()))
        self.backend_max_power_w = max(self.backend_max_power_w, float(pw.sum()))
        self._sent = q

    def read(self, timeout_s: float | None = None) -> Measurement | None:
        """Block until the next camera frame is delivered; return its detections.

        With ``timeout_s`` (s of the rig clock), return ``None`` when no frame comes within it
        (a backend that cannot time out blocks; see :meth:`_read_within_hw`).
        """
        self._check_open()
        m = self._read_hw() if timeout_s is None else self._read_within_hw(float(timeout_s))
        if m is None and timeout_s is not None:
            self._settle(self.time_s)
            return None
        if not isinstance(m, Measurement):
            raise TypeError(f"{type(self).__name__}._read_hw must return a Measurement; got {type(m).__name__}")
        if m.t_s < self._last_read_t_s:
            raise RuntimeError(f"rig frames went back in time: {m.t_s} s after {self._last_read_t_s} s")
        self._last_read_t_s = m.t_s
        self._settle(self.time_s)
        if self.camera_map is not None and len(m.positions):
            mat, off = self.camera_map
            m = dataclasses.replace(m, positions=np.linalg.solve(mat, (np.asarray(m.positions) - off).T).T)
        return m

    @property
    def traps(self) -> tuple[np.ndarray, np.ndarray]:
        """Traps the SLM shows now: positions ``(k, 2)`` µm (quantised), laser powers ``(k,)`` W."""
        self._settle(self.time_s)
        return self._applied[0].copy(), self._applied[1].copy()

    @property
    def commanded_traps(self) -> tuple[np.ndarray, np.ndarray]:
        """The latest accepted command (pending or shown): positions ``(k, 2)`` µm, powers ``(k,)`` W."""
        if self._pending is not None:
            return self._pending[1].copy(), self._pending[2].copy()
        return self.traps

    @property
    def total_power_w(self) -> float:
        """Total laser power drawn now, W."""
        return float(self.traps[1].sum())

    @property
    def laser_energy_j(self) -> float:
        """Laser energy drawn since the start, J (∫ total laser power dt, from the commands)."""
        now = self.time_s
        self._settle(now)
        return self._energy_j + float(self._applied[1].sum()) * (now - self._applied_since_s)

    # -- what the rig can report (None: it cannot) -----------------------------------------------
    def physics(self) -> PhysicalParams | None:
        """The physics of the sample (temperature, viscosity, trap model), when known; ``None``.

        With it the controller context and the estimator model the traps (stiffness, relaxation).
        """
        return None

    def flow_um_s(self) -> tuple[float, float] | None:
        """A known uniform flow ``(vx, vy)`` advecting the sample, µm/s; ``None``: none known."""
        return None

    def measurement_noise_um(self) -> float | None:
        """Standard deviation of a detected centre per axis, µm (the camera's noise); ``None``: unknown."""
        return None

    def ground_truth(self) -> SampleTruth | None:
        """The true positions of the sample's particles (:class:`SampleTruth`); ``None``: unknown
        (a real rig sees only its camera). With it, an episode records its true final error and
        its true smallest gap to the obstacles."""
        return None

    @property
    def cell_dose_j_um2(self) -> float | None:
        """Largest exposure dose of a cell in the sample, J/µm²; ``None``: not measured."""
        return None

    @property
    def cell_peak_intensity_w_um2(self) -> float | None:
        """Largest light intensity reached inside a cell of the sample so far, W/µm²; ``None``:
        not measured."""
        return None

    def fast_track(self, duration_s: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions from a fast detector (a QPD, a camera region of interest) for the stiffness
        calibration: ``(t_s (T,), positions_um (T, N, 2))`` over ``duration_s`` at ``rate_hz``.

        Raises
        ------
        NotImplementedError
            For a rig without one (the default).
        """
        raise NotImplementedError(f"{type(self).__name__} has no fast position detector")

    def emergency_stop(self) -> None:
        """Laser power to zero and every trap off, now (not at the next tick); never raises.

        For a fault the loop cannot recover from. A backend implements :meth:`_emergency_stop_hw`
        (the default turns the traps off through :meth:`_set_traps_hw` at once).
        """
        try:
            self._emergency_stop_hw()
        except Exception as exc:  # a stop that fails must not hide the fault that caused it
            self.stop_error = f"{type(exc).__name__}: {exc}"
        now = self.time_s if not self._closed else self._applied_since_s
        self._energy_j += float(self._applied[1].sum()) * max(0.0, now - self._applied_since_s)
        self._applied = (np.zeros((0, 2)), np.zeros(0))
        self._applied_since_s = now
        self._pending = None
        self.stopped = True

    def close(self) -> None:
        """Release the rig (turns no trap off by itself; a backend may)."""
        if not self._closed:
            self._close_hw()
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- bookkeeping ---------------------------------------------------------------------------
    def _settle(self, now: float) -> None:
        """Move a pending command whose tick has passed into the shown state."""
        if self._pending is not None and self._pending[0] <= now + 1e-12:
            t_apply, q, pw = self._pending
            self._energy_j += float(self._applied[1].sum()) * (t_apply - self._applied_since_s)
            self._applied = (q, pw)
            self._applied_since_s = t_apply
            self._pending = None

    def _check_field_of_view(self, pos: np.ndarray) -> None:
        """Raise ``RigLimitError("field_of_view_um: ...")`` naming the first trap outside the field."""
        x0, y0, x1, y1 = self._limits.field_of_view_um
        # plain floats: a command holds a few traps (and they are finite: checked before)
        for i, (x, y) in enumerate(pos.tolist()):
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                break
        else:
            return
        raise RigLimitError(
            f"field_of_view_um: trap {i} at ({pos[i, 0]:.3f}, {pos[i, 1]:.3f}) µm is outside the field of view "
            f"x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}] µm"
        )

    def _check_step(self, q: np.ndarray) -> None:
        """Raise ``RigLimitError("max_step_um: ...")`` if a trap of the quantised pattern ``q`` would
        jump further than the safe step from the same trap shown now (same number of traps only)."""
        ref = self._applied[0]
        if len(ref) != len(q) or not len(q):
            return
        d = q - ref
        jump = np.hypot(d[:, 0], d[:, 1])
        lim = self._limits
        if max(jump.tolist()) > lim.max_step_um + 1e-9:  # (finite: the positions were checked)
            i = int(np.argmax(jump))
            raise RigLimitError(
                f"max_step_um: trap {i} would jump {jump[i]:.3f} µm in one SLM tick; the safe step is at most "
                f"{lim.max_step_um:g} µm per tick ({lim.max_speed_um_s:g} µm/s at {lim.update_rate_hz:g} Hz)"
            )

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")

    # -- hooks for a backend -------------------------------------------------------------------
    @abstractmethod
    def _now_hw(self) -> float:
        """The rig clock, s."""

    @abstractmethod
    def _set_traps_hw(self, positions_um: np.ndarray, powers_w: np.ndarray, apply_at_s: float) -> None:
        """Show these (validated, quantised) traps from the SLM tick ``apply_at_s`` on."""

    @abstractmethod
    def _read_hw(self) -> Measurement:
        """Block until the next camera frame is delivered and return its detections."""

    def _close_hw(self) -> None:
        """Release the hardware (default: nothing to do)."""

    def _read_within_hw(self, timeout_s: float) -> Measurement | None:
        """The next frame, or ``None`` when none comes within ``timeout_s`` s (default: blocks in
        :meth:`_read_hw`: override it where the camera can stall)."""
        return self._read_hw()

    def _emergency_stop_hw(self) -> None:
        """Laser to zero and traps off at once (default: an empty hologram shown now)."""
        self._set_traps_hw(np.zeros((0, 2)), np.zeros(0), self.time_s)
