"""State estimation for closed-loop transport: Kalman filters over camera detections.

Holds :class:`EstimatorConfig` (the declared options of the Kalman estimator: noise models,
gates, track management), :class:`EstimatorContext` (what an estimator is told about the rig and
the formation), :class:`Estimate` (what the controller and the replanning check read: positions
and covariances of the gripped cell, the gripper beads and every obstacle), the
:class:`Estimator` protocol (``reset``, ``apply``, ``update(measurement) -> Estimate``), its
implementation :class:`KalmanEstimator`, and :data:`REGISTRY`, which finds estimators by name
(``"kalman"``; plug-ins through the ``cellgrip.estimators`` entry-point group; every estimator
is built as ``cls(context, **options)``, see :func:`make_estimator`). It does not know the
simulator: it reads :class:`cellgrip.measurement.Measurement` and, optionally, the trap commands
(:meth:`KalmanEstimator.apply`) that drive the gripper.

Models (position-only states, µm; every covariance here is isotropic because every noise is)

* **Gripped cell** — a random walk driven by the formation: between frames the cell moves by the
  displacement of the commanded formation centre (control input) plus free diffusion,
  ``Q = 2·D_cell·Δt + (drive_noise·|Δ|)²``. :class:`filterpy.kalman.KalmanFilter`'s equations,
  computed in scalars (``_CellFilter``: the same numbers, a tenth of the cost).
* **Gripper beads** — with a trap model (``trap_relaxation_s`` τ = γ/k and
  ``trap_variance_um2`` kT/k given) an Ornstein–Uhlenbeck process towards the trap in force:
  ``x ← a·x + (1 − a)·T``, ``a = exp(−Δt/τ)``, ``Q = (kT/k)(1 − a²)``; without one a random
  walk with ``2·D_bead·Δt``. Rows of the array bank below (filterpy's equations, vectorised).
* **Obstacles** — free random walks (``2·D_obstacle·Δt``, optionally advected by a known flow),
  batched in arrays: a scalar variance per track makes the filter exact and fully vectorised, so
  hundreds of obstacles cost one numpy pass.
* **Measurement** — ``z = x + ν``, ``ν ~ N(0, σ²·I)`` with σ = ``measurement_noise_um`` (the
  rig's camera noise).

Unlabelled detections are associated to tracks by a global nearest-neighbour assignment
(:func:`scipy.optimize.linear_sum_assignment`) on the cost ``d²/S + ln S`` inside a gate
(distance ≤ max(``gate_sigmas``·√S, ``gate_min_um``) and apparent radius within
``radius_gate_um``). Labelled detections (``Measurement.ids``) are associated by id. Unassigned
detections start obstacle tracks; a track that has missed ``max_missed_frames`` frames in a row,
or whose estimate has left ``field_of_view_um``, ends. The cell and the gripper beads never end
(the episode decides when they are lost, from ``cell_missed``/``bead_missed``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from scipy.optimize import linear_sum_assignment

from .errors import OptionError
from .measurement import Measurement
from .options import Settings, option
from .physics import PhysicalParams
from .registry import Registry
from .validation import check_positive as _check_positive

_BIG = 1e12


@dataclass(frozen=True)
class EstimatorConfig(Settings):
    """Noise models, gates and track management of :class:`KalmanEstimator` (its ``Settings``).

    Parameters
    ----------
    measurement_noise_um
        Standard deviation of a detected centre per axis, µm (the rig's camera noise).
    cell_diffusion_um2_s, bead_diffusion_um2_s, obstacle_diffusion_um2_s
        Diffusion coefficients D (µm²/s) of the gripped cell, the gripper beads (used only
        without a trap model) and the obstacles; ``kT/γ`` with the wall-corrected drag.
    trap_relaxation_s
        Trap relaxation time τ = γ/k of a gripper bead, s; ``None`` models beads as random walks.
    trap_variance_um2
        Equilibrium variance kT/k of a bead in its trap per axis, µm²; needed with
        ``trap_relaxation_s``.
    drive_noise
        Relative uncertainty (dimensionless, ≥ 0) of how far the cell follows the commanded
        displacement of the formation between two frames.
    flow_um_s
        Known uniform flow ``(vx, vy)`` advecting the obstacles, µm/s.
    gate_sigmas
        Gate half-width in innovation standard deviations.
    gate_min_um
        Smallest gate radius, µm (objects are discs microns apart, so a micron is unambiguous).
    radius_gate_um
        Largest difference between a detection's apparent radius and a track's radius, µm.
    max_missed_frames
        An obstacle track ends after this many consecutive frames without a detection.
    confirm_hits
        Detections a new obstacle track needs before it is reported.
    field_of_view_um
        ``(xmin, ymin, xmax, ymax)`` of the camera; obstacle tracks whose estimate leaves it end
        at once. ``None``: no field-of-view test.
    initial_sigma_um
        Standard deviation of a new track (and of :meth:`KalmanEstimator.reset` priors), µm.

    Raises
    ------
    OptionError
        Naming the field and its valid range.
    """

    component: ClassVar[str] = "estimator kalman"

    measurement_noise_um: float = option(0.03, "standard deviation of a detected centre per axis, µm", gt=0)
    cell_diffusion_um2_s: float = option(0.08, "diffusion coefficient of the gripped cell, µm²/s", ge=0)
    bead_diffusion_um2_s: float = option(0.08, "diffusion coefficient of a gripper bead without a trap model, µm²/s",
                                         ge=0)
    obstacle_diffusion_um2_s: float = option(0.08, "diffusion coefficient of an obstacle, µm²/s", ge=0)
    trap_relaxation_s: float | None = option(None, "trap relaxation time γ/k of a gripper bead, s (none: random walk)",
                                             kind=float, gt=0, none_ok=True)
    trap_variance_um2: float | None = option(None, "equilibrium variance kT/k of a bead in its trap per axis, µm²",
                                             kind=float, gt=0, none_ok=True)
    drive_noise: float = option(0.5, "relative uncertainty of how far the cell follows the formation (1)", ge=0)
    flow_um_s: tuple[float, float] = option((0.0, 0.0), "known uniform flow (vx, vy) advecting the obstacles, µm/s",
                                            length=2)
    gate_sigmas: float = option(5.0, "gate half-width in innovation standard deviations (1)", gt=0)
    gate_min_um: float = option(1.0, "smallest gate radius, µm", gt=0)
    radius_gate_um: float = option(1.0, "largest detection-to-track radius difference, µm", gt=0)
    max_missed_frames: int = option(5, "an obstacle track ends after this many missed frames in a row", ge=1)
    confirm_hits: int = option(1, "detections a new obstacle track needs before it is reported", ge=1)
    field_of_view_um: tuple[float, float, float, float] | None = option(
        None, "camera field of view (xmin, ymin, xmax, ymax), µm; tracks leaving it end (none: no test)",
        kind=tuple, length=4, none_ok=True)
    initial_sigma_um: float = option(0.5, "standard deviation of a new track and of reset priors, µm", gt=0)

    def check(self) -> None:
        if (self.trap_relaxation_s is None) != (self.trap_variance_um2 is None):
            raise OptionError(f"{self.component}: options trap_relaxation_s and trap_variance_um2 must be given "
                              "together (or both none)")
        fov = self.field_of_view_um
        if fov is not None and not (fov[0] < fov[2] and fov[1] < fov[3]):
            raise OptionError(f"{self.component}: option field_of_view_um must be (xmin, ymin, xmax, ymax) with "
                              f"xmin < xmax, ymin < ymax; got {fov!r}")

    @property
    def measurement_variance_um2(self) -> float:
        """σ² of one detected coordinate, µm²."""
        return self.measurement_noise_um**2


@dataclass(frozen=True, eq=False)
class EstimatorContext:
    """What an estimator is told about the gripper and the rig (facts, not tuning).

    An estimator turns these into its own model (:meth:`KalmanEstimator.defaults_for`); its
    options then override what it derived.

    Attributes
    ----------
    n_beads
        Number of gripper beads (formation order).
    cell_radius_um, bead_radius_um
        Radii of the gripped cell and of the beads, µm.
    field_of_view_um
        ``(xmin, ymin, xmax, ymax)`` the camera sees, µm; ``None``: unknown.
    measurement_noise_um
        The camera's noise per axis of a detected centre, µm; ``None``: unknown.
    physics
        The physics of the sample when known (a simulated rig), else ``None``.
    flow_um_s
        Known uniform flow ``(vx, vy)``, µm/s; ``None``: none known.
    power_per_trap_w
        Laser power of each gripper trap, W (with ``physics``, the trap stiffness).
    trap_model
        Model the gripper beads as held by their traps when the physics allows it.
    """

    n_beads: int = 3
    cell_radius_um: float = 2.5
    bead_radius_um: float = 2.5
    field_of_view_um: tuple[float, float, float, float] | None = None
    measurement_noise_um: float | None = None
    physics: PhysicalParams | None = None
    flow_um_s: tuple[float, float] | None = None
    power_per_trap_w: float | None = None
    trap_model: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.n_beads, bool) or not isinstance(self.n_beads, int) or self.n_beads < 0:
            raise OptionError(f"EstimatorContext.n_beads must be an integer >= 0; got {self.n_beads!r}")
        _check_positive("EstimatorContext.cell_radius_um", self.cell_radius_um)
        _check_positive("EstimatorContext.bead_radius_um", self.bead_radius_um)
        _check_positive("EstimatorContext.measurement_noise_um", self.measurement_noise_um, allow_none=True,
                        allow_zero=True)
        _check_positive("EstimatorContext.power_per_trap_w", self.power_per_trap_w, allow_none=True)

    @classmethod
    def for_formation(cls, formation, **facts: Any) -> "EstimatorContext":
        """The context of a :class:`~cellgrip.formations.Formation` (beads and radii) plus ``facts``."""
        return cls(n_beads=formation.n, cell_radius_um=formation.cell_radius, bead_radius_um=formation.bead_radius,
                   **facts)


@dataclass(frozen=True, eq=False)
class Estimate:
    """The estimated state of the workspace at one camera frame.

    Attributes
    ----------
    t_s
        Time of the frame the estimate is for, s (rig clock).
    received_s
        When that frame was delivered, s.
    cell, cell_cov
        Gripped cell centre ``(2,)`` µm and its covariance ``(2, 2)`` µm².
    cell_missed
        Consecutive frames without a detection of the cell (0: seen in this frame).
    beads, bead_covs
        Gripper bead centres ``(n, 2)`` µm and covariances ``(n, 2, 2)`` µm², in formation order.
    bead_missed
        ``(n,)`` consecutive missed frames per bead.
    obstacles
        ``(m, 3)`` ``[x, y, radius]`` µm of the confirmed obstacle tracks.
    obstacle_vars
        ``(m,)`` per-axis position variance of each obstacle, µm².
    obstacle_ids
        ``(m,)`` track ids (stable while a track lives).
    births, deaths
        Number of obstacle tracks started and ended by this update.
    """

    t_s: float
    received_s: float
    cell: np.ndarray
    cell_cov: np.ndarray
    cell_missed: int
    beads: np.ndarray
    bead_covs: np.ndarray
    bead_missed: np.ndarray
    obstacles: np.ndarray
    obstacle_vars: np.ndarray
    obstacle_ids: np.ndarray
    births: int = 0
    deaths: int = 0

    @property
    def obstacle_covs(self) -> np.ndarray:
        """``(m, 2, 2)`` obstacle covariances, µm²."""
        return self.obstacle_vars[:, None, None] * np.eye(2)

    @property
    def cell_sigma_um(self) -> float:
        """RMS per-axis standard deviation of the cell estimate, µm."""
        return float(math.sqrt(0.5 * np.trace(self.cell_cov)))


@runtime_checkable
class Estimator(Protocol):
    """An estimator: what the episode loop uses of one.

    Built as ``cls(context, **options)`` (:func:`make_estimator`) with ``options`` validated by
    the class attribute ``Settings``. Per episode: ``reset`` once with the gripper where it was
    built, then per frame ``update`` with the measurement and, after each trap command,
    ``apply``.

    Attributes
    ----------
    name
        Registry name.
    context
        The :class:`EstimatorContext` it was built for.
    """

    name: str
    context: EstimatorContext

    def reset(self, cell_xy, bead_xy, t_s: float = 0.0) -> None:
        """Start tracking with the cell at ``cell_xy`` ``(2,)`` and beads at ``bead_xy`` ``(n, 2)``, µm."""

    def apply(self, traps_um, applied_at_s: float, centre_um=None) -> None:
        """A trap command ``(n, 2)`` µm that takes effect at rig time ``applied_at_s``, s."""

    def update(self, measurement: Measurement) -> Estimate:
        """The estimate at the measurement's frame."""


class _CellFilter:
    """The gripped cell's Kalman filter: :class:`filterpy.kalman.KalmanFilter` with ``F = B = H = I``
    and isotropic ``P``, ``Q``, ``R``, in scalars.

    With every matrix a multiple of the identity, filterpy's equations (predict
    ``x ← Fx + Bu``, ``P ← FPFᵀ + Q``; update with the gain ``K = PHᵀ·S⁻¹`` and Joseph's form
    ``P ← (I − KH)P(I − KH)ᵀ + KRKᵀ``) keep ``P = p·I``. This computes the diagonal with the same
    floating-point operations in the same order (``S⁻¹ = s/(s·s)``, the 2×2 adjugate over the
    determinant), so it gives filterpy's numbers without its per-call matrix products
    (tests/test_estimation.py compares the two on random sequences).

    Attributes
    ----------
    x
        ``(2,)`` state, µm.
    p
        Per-axis variance, µm².
    """

    __slots__ = ("x", "p", "r2")

    def __init__(self, xy, var: float, r2: float):
        self.x = np.array(xy, dtype=float).reshape(2)
        self.p = float(var)
        self.r2 = float(r2)

    @property
    def P(self) -> np.ndarray:
        """``(2, 2)`` covariance, µm²."""
        return np.array([[self.p, 0.0], [0.0, self.p]])

    def predict(self, q: float, u=None) -> None:
        """``x ← x + u`` (``u`` µm, optional), ``p ← p + q`` (µm²)."""
        if u is not None:
            self.x = self.x + u
        self.p = self.p + q

    def update(self, z) -> None:
        """Correct with a detection ``z`` ``(2,)`` µm of variance ``r2`` per axis."""
        p, r2 = self.p, self.r2
        s = p + r2
        k = p * (s / (s * s))
        self.x = self.x + k * (z - self.x)
        i_k = 1.0 - k
        self.p = i_k * p * i_k + k * r2 * k


@dataclass
class _Command:
    applied_at_s: float
    traps: np.ndarray
    centre: np.ndarray | None


class _Bank:
    """A bank of independent 2-D Kalman filters with isotropic covariances, as arrays.

    Row ``i`` holds the state ``x[i]`` (µm) and per-axis variance ``var[i]`` (µm²) of one
    track. With isotropic process and measurement noise the covariance stays ``var·I``, so the
    Kalman equations reduce to elementwise array operations (identical to a filterpy
    ``KalmanFilter`` with ``F = a·I``, ``B = b·I``, ``H = I``: see ``tests/test_estimation.py``).
    """

    _FIELDS = ("ids", "x", "var", "radius", "hits", "missed", "ext")

    def __init__(self) -> None:
        self.ids = np.zeros(0, int)
        self.x = np.zeros((0, 2))
        self.var = np.zeros(0)
        self.radius = np.zeros(0)
        self.hits = np.zeros(0, int)
        self.missed = np.zeros(0, int)
        self.ext = np.zeros(0, int)  # external ids (-1: none)

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, mask: np.ndarray) -> None:
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[mask])

    def add(self, ids, x, var, radius, ext) -> None:
        k = len(ids)
        self.ids = np.concatenate([self.ids, ids])
        self.x = np.vstack([self.x, np.asarray(x, float).reshape(-1, 2)])
        self.var = np.concatenate([self.var, np.broadcast_to(np.asarray(var, float), (k,))])
        self.radius = np.concatenate([self.radius, np.broadcast_to(np.asarray(radius, float), (k,))])
        self.hits = np.concatenate([self.hits, np.ones(k, int)])
        self.missed = np.concatenate([self.missed, np.zeros(k, int)])
        self.ext = np.concatenate([self.ext, np.broadcast_to(np.asarray(ext, int), (k,))])

    def predict(self, rows, a, bu, q) -> None:
        """``x ← a·x + bu``, ``var ← a²·var + q`` on ``rows`` (a slice or index array)."""
        self.x[rows] = np.asarray(a)[..., None] * self.x[rows] + bu if np.ndim(a) else a * self.x[rows] + bu
        self.var[rows] = np.square(a) * self.var[rows] + q

    def correct(self, rows: np.ndarray, z: np.ndarray, r2: float) -> None:
        """Kalman update of ``rows`` with detections ``z`` ``(k, 2)`` of variance ``r2``."""
        v, x = self.var[rows], self.x[rows]
        k = v / (v + r2)
        self.x[rows] = x + k[:, None] * (z - x)
        self.var[rows] = v * (1.0 - k)
        self.hits[rows] += 1
        self.missed[rows] = 0


class KalmanEstimator:
    """Kalman tracking of the gripped cell, the gripper beads and the obstacles.

    Parameters
    ----------
    context
        :class:`EstimatorContext`: number of gripper beads (2, 3, 4 or 6 for the paper's
        formations), radii (for the radius gate) and what is known of the rig, from which
        :meth:`defaults_for` derives the noise models.
    options
        :class:`EstimatorConfig` options; they override the derived defaults.

    Notes
    -----
    Call :meth:`reset` with the known initial cell and bead positions (the formation was built
    there), then per frame :meth:`apply` after each trap command and :meth:`update` with each
    measurement. :meth:`update` before :meth:`reset` raises: which detection is the gripped
    cell cannot be guessed.

    The cell has a filter of its own (``_CellFilter``: filterpy's equations in scalars). The gripper beads and the
    obstacles share one array bank (:class:`_Bank`; beads in rows ``0..n-1``, which never end):
    a filterpy object costs about 0.1 ms per predict/update, which for a G6 and 40 obstacles
    would exceed the 66 ms SLM period budget of a study by far.
    """

    name = "kalman"
    Settings = EstimatorConfig

    def __init__(self, context: EstimatorContext | None = None, **options: Any):
        context = EstimatorContext() if context is None else context
        if not isinstance(context, EstimatorContext):
            raise OptionError(f"KalmanEstimator needs an EstimatorContext; got {type(context).__name__}")
        self.context = context
        self.config = EstimatorConfig.from_mapping({**self.defaults_for(context), **options})
        self.n_beads = context.n_beads
        self.cell_radius = float(context.cell_radius_um)
        self.bead_radius = float(context.bead_radius_um)
        self._commands: deque[_Command] = deque(maxlen=64)
        self._ready = False

    @property
    def settings(self) -> EstimatorConfig:
        """The options in force (derived defaults with the given options on top)."""
        return self.config

    @staticmethod
    def defaults_for(context: EstimatorContext) -> dict[str, Any]:
        """Noise models from what is known of the rig: camera noise, field of view and the physics.

        With ``context.physics``: the diffusion coefficients of cell, beads and obstacles
        (wall-corrected drag at the physics' gaps) and, with ``trap_model`` and the trap power,
        the beads' trap relaxation time γ/k and variance kT/k at the sample power of one trap.
        """
        kw: dict[str, Any] = {}
        if context.field_of_view_um is not None:
            kw["field_of_view_um"] = context.field_of_view_um
        if context.measurement_noise_um is not None:
            kw["measurement_noise_um"] = max(float(context.measurement_noise_um), 1e-3)
        p = context.physics
        if p is None:
            return kw
        kw["cell_diffusion_um2_s"] = p.diffusion_um2_s(context.cell_radius_um, p.cell_gap_um)
        kw["bead_diffusion_um2_s"] = p.diffusion_um2_s(context.bead_radius_um, p.bead_gap_um)
        kw["obstacle_diffusion_um2_s"] = max(p.diffusion_um2_s(p.bead_radius_um, p.bead_gap_um),
                                             p.diffusion_um2_s(p.cell_radius_um, p.cell_gap_um))
        if context.flow_um_s is not None:
            kw["flow_um_s"] = tuple(float(v) for v in context.flow_um_s)
        if context.trap_model and context.power_per_trap_w is not None:
            sample_w = float(p.sample_power_w(np.full(context.n_beads, context.power_per_trap_w))[0])
            k = p.trap_stiffness_pn_um(sample_w)
            kw["trap_relaxation_s"] = p.drag_pn_s_um(context.bead_radius_um, p.bead_gap_um) / k
            kw["trap_variance_um2"] = p.kt_pn_um / k
        return kw

    # -- set-up ------------------------------------------------------------------------------
    def reset(self, cell_xy, bead_xy, t_s: float = 0.0, sigma_um: float | None = None) -> None:
        """Start tracking: the cell at ``cell_xy`` and beads at ``bead_xy`` ``(n, 2)`` µm.

        ``sigma_um`` (default ``config.initial_sigma_um``) is the prior standard deviation.
        Obstacle tracks are born from the first measurement's unassigned detections.
        """
        bead_xy = np.asarray(bead_xy, float).reshape(-1, 2)
        if len(bead_xy) != self.n_beads:
            raise OptionError(f"bead_xy must have {self.n_beads} rows (n_beads); got {len(bead_xy)}")
        cfg = self.config
        var = (cfg.initial_sigma_um if sigma_um is None else sigma_um) ** 2
        self._r2 = cfg.measurement_variance_um2
        self._cell = _CellFilter(cell_xy, var, self._r2)
        self._cell_missed = 0
        self._cell_ext = -1
        self._bank = _Bank()
        self._bank.add(np.arange(-self.n_beads, 0), bead_xy, var, self.bead_radius, -1)
        self._next_id = 0
        self._t = float(t_s)
        self._commands.clear()
        self._eye2 = np.eye(2)
        self._id_cache = None
        self._flow = np.asarray(cfg.flow_um_s, float)
        if cfg.field_of_view_um is not None:
            self._fov_lo = np.array(cfg.field_of_view_um[:2])
            self._fov_hi = np.array(cfg.field_of_view_um[2:])
        self._ready = True

    def apply(self, traps_um, applied_at_s: float, centre_um=None) -> None:
        """Tell the estimator a trap command takes effect at ``applied_at_s``.

        Parameters
        ----------
        traps_um
            ``(n, 2)`` trap positions in formation order, µm.
        applied_at_s
            Rig time at which the traps move, s.
        centre_um
            Commanded cell position (the formation state's centre), µm; drives the cell model.
        """
        traps = np.asarray(traps_um, float).reshape(-1, 2)
        centre = None if centre_um is None else np.asarray(centre_um, float).reshape(2)
        if self._commands and self._commands[-1].applied_at_s >= applied_at_s:
            # a later command for the same tick replaces the earlier one
            while self._commands and self._commands[-1].applied_at_s >= applied_at_s:
                self._commands.pop()
        self._commands.append(_Command(float(applied_at_s), traps, centre))

    def _command_at(self, t_s: float) -> _Command | None:
        found = None
        for c in reversed(self._commands):
            if c.applied_at_s <= t_s + 1e-12:
                found = c
                break
        return found

    # -- the verb -------------------------------------------------------------------------------
    def update(self, measurement: Measurement) -> Estimate:
        """Predict every track to the frame time, associate the detections, correct, manage tracks."""
        if not self._ready:
            raise OptionError("KalmanEstimator.update called before reset(cell_xy, bead_xy): the gripper's identity is unknown")
        cfg = self.config
        t = float(measurement.t_s)
        dt = max(t - self._t, 0.0)
        self._predict(t, dt)
        self._t = t

        z, zr = measurement.positions, measurement.radii
        ids = measurement.ids
        nb = self.n_beads
        bank = self._bank
        plan = None
        cached = False
        if ids is not None:
            key = (ids.tobytes(), self._cell_ext, bank.ext.tobytes())
            if self._id_cache is not None and self._id_cache[0] == key:
                plan, cached = self._id_cache[1], True
            else:
                tracks, dets = self._associate_ids(ids, z, zr)
                plan = self._update_plan(tracks, dets, len(z))
                if (np.concatenate([[self._cell_ext], bank.ext]) >= 0).all():
                    self._id_cache = (key, plan)
        else:
            plan = self._update_plan(*self._associate(z, zr), len(z))
        j_cell, rows, d, obs_rows, obs_dets, new = plan

        if j_cell >= 0:
            self._cell.update(z[j_cell])
            self._cell_missed = 0
            if ids is not None:
                self._cell_ext = int(ids[j_cell])
        else:
            self._cell_missed += 1
        bank.missed += 1
        if len(rows):
            bank.correct(rows, z[d], self._r2)
            if len(obs_rows):
                bank.radius[obs_rows] += 0.2 * (zr[obs_dets] - bank.radius[obs_rows])
            if ids is not None and not cached:  # a cached plan was made with these ids: ext[rows] == ids[d]
                bank.ext[rows] = ids[d]

        # track management (obstacle rows only)
        before = len(bank)
        deaths = 0
        if before > nb:
            alive = bank.missed < cfg.max_missed_frames
            if cfg.field_of_view_um is not None:
                alive &= ~((bank.x < self._fov_lo) | (bank.x > self._fov_hi)).any(axis=1)
            alive[:nb] = True
            deaths = int(before - np.count_nonzero(alive))
            if deaths:
                bank.keep(alive)
                self._id_cache = None
        if len(new):
            new_ids = np.arange(self._next_id, self._next_id + len(new))
            self._next_id += len(new)
            ext = ids[new] if ids is not None else -1
            bank.add(new_ids, z[new], self._r2, zr[new], ext)
            self._id_cache = None
        return self._estimate(measurement, births=len(new), deaths=deaths)

    # -- internals ------------------------------------------------------------------------------
    def _update_plan(self, tracks: np.ndarray, dets: np.ndarray, n_det: int):
        """Index arrays of one correction step: cell detection, bank rows and their detections,
        the obstacle rows among them, and the unassigned detections (births)."""
        nb = self.n_beads
        cell_hit = tracks == 0
        j_cell = int(dets[cell_hit][0]) if cell_hit.any() else -1
        rows = tracks[~cell_hit] - 1
        d = dets[~cell_hit]
        is_obs = rows >= nb
        assigned = np.zeros(n_det, bool)
        assigned[dets] = True
        return j_cell, rows, d, rows[is_obs], d[is_obs], np.flatnonzero(~assigned)

    def _predict(self, t: float, dt: float) -> None:
        cfg = self.config
        if dt <= 0:
            return
        nb = self.n_beads
        bank = self._bank
        cmd_now = self._command_at(t)
        cmd_then = self._command_at(self._t)
        # cell: random walk driven by the commanded centre's displacement
        q = 2.0 * cfg.cell_diffusion_um2_s * dt
        if cmd_now is not None and cmd_now.centre is not None and cmd_then is not None and cmd_then.centre is not None \
                and cmd_now is not cmd_then:
            u = cmd_now.centre - cmd_then.centre
            q += cfg.drive_noise**2 * float(u[0] * u[0] + u[1] * u[1])
            self._cell.predict(q, u)
        else:
            self._cell.predict(q)
        # beads: OU towards the trap in force, or a random walk driven by the trap displacement
        # (in place on views of the bank: the same equations as _Bank.predict, fewer temporaries)
        if nb:
            traps = cmd_now.traps if cmd_now is not None and len(cmd_now.traps) == nb else None
            xb, vb = bank.x[:nb], bank.var[:nb]
            if traps is not None and cfg.trap_relaxation_s is not None:
                a = math.exp(-dt / cfg.trap_relaxation_s)
                xb *= a
                xb += (1.0 - a) * traps
                vb *= a * a
                vb += cfg.trap_variance_um2 * (1.0 - a * a)
            else:
                if traps is not None and cmd_then is not None and len(cmd_then.traps) == nb:
                    du = traps - cmd_then.traps
                    xb += du
                    vb += 2.0 * cfg.bead_diffusion_um2_s * dt + (cfg.drive_noise**2) * (du**2).sum(axis=1)
                else:
                    vb += 2.0 * cfg.bead_diffusion_um2_s * dt
        # obstacles: vectorised random walk with a known flow
        if len(bank) > nb:
            if cfg.flow_um_s != (0.0, 0.0):
                bank.x[nb:] += self._flow * dt
            bank.var[nb:] += 2.0 * cfg.obstacle_diffusion_um2_s * dt

    def _associate(self, z: np.ndarray, zr: np.ndarray, rows_allowed=None, cols_allowed=None) -> tuple[np.ndarray, np.ndarray]:
        """Gated global nearest-neighbour assignment; ``(tracks, detections)`` index arrays.

        Track 0 is the cell, tracks ``1..n`` the beads, then the obstacles. ``rows_allowed`` and
        ``cols_allowed`` (boolean masks) restrict the tracks and detections considered.
        """
        cfg = self.config
        empty = np.zeros(0, int)
        if len(z) == 0:
            return empty, empty
        bank = self._bank
        pos = np.vstack([self._cell.x[None, :], bank.x])
        var = np.concatenate([[0.5 * (self._cell.p + self._cell.p)], bank.var])
        rad = np.concatenate([[self.cell_radius], bank.radius])
        s = var + self._r2
        d2 = (pos[:, None, 0] - z[None, :, 0]) ** 2 + (pos[:, None, 1] - z[None, :, 1]) ** 2
        gate = np.maximum(cfg.gate_sigmas**2 * s, cfg.gate_min_um**2)
        ok = (d2 <= gate[:, None]) & (np.abs(rad[:, None] - zr[None, :]) <= cfg.radius_gate_um)
        if rows_allowed is not None:
            ok &= rows_allowed[:, None]
        if cols_allowed is not None:
            ok &= cols_allowed[None, :]
        rows = np.flatnonzero(ok.any(axis=1))
        if len(rows) == 0:
            return empty, empty
        cols = np.flatnonzero(ok.any(axis=0))
        sub_ok = ok[rows][:, cols]
        # one candidate per row and column: no assignment problem to solve
        if sub_ok.sum() == len(rows) == len(cols):
            r, c = np.nonzero(sub_ok)
            return rows[r], cols[c]
        cost = np.where(sub_ok, d2[rows][:, cols] / s[rows, None] + np.log(s[rows, None]), _BIG)
        r, c = linear_sum_assignment(cost)
        good = sub_ok[r, c]
        return rows[r[good]], cols[c[good]]

    def _associate_ids(self, ids: np.ndarray, z: np.ndarray, zr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Association by detection id.

        A track learns its detection id when it is first associated; tracks without one yet (the
        gripper at the first labelled frame, or a bead missed then) are associated geometrically
        with the detections no track claims by id.
        """
        track_ext = np.concatenate([[self._cell_ext], self._bank.ext])
        order = np.argsort(ids, kind="stable")
        sorted_ids = ids[order]
        pos = np.minimum(np.searchsorted(sorted_ids, track_ext), max(len(ids) - 1, 0))
        hit = (track_ext >= 0) & (sorted_ids[pos] == track_ext) if len(ids) else np.zeros(len(track_ext), bool)
        tracks = np.flatnonzero(hit)
        dets = order[pos[hit]]
        unlabelled = track_ext < 0
        if unlabelled.any() and len(z) > len(dets):
            free = np.ones(len(z), bool)
            free[dets] = False
            t_geo, d_geo = self._associate(z, zr, rows_allowed=unlabelled, cols_allowed=free)
            tracks = np.concatenate([tracks, t_geo])
            dets = np.concatenate([dets, d_geo])
        return tracks, dets

    def _estimate(self, measurement: Measurement, births: int, deaths: int) -> Estimate:
        bank = self._bank
        nb = self.n_beads
        eye = self._eye2
        obs_rows = slice(nb, None)
        ox, orad, ovar, oid = bank.x[obs_rows], bank.radius[obs_rows], bank.var[obs_rows], bank.ids[obs_rows]
        confirmed = bank.hits[obs_rows] >= self.config.confirm_hits if self.config.confirm_hits > 1 else None
        if confirmed is not None and not confirmed.all():
            ox, orad, ovar, oid = ox[confirmed], orad[confirmed], ovar[confirmed], oid[confirmed]
        return Estimate(
            t_s=float(measurement.t_s),
            received_s=float(measurement.received_s),
            cell=self._cell.x.copy(),
            cell_cov=self._cell.P,
            cell_missed=int(self._cell_missed),
            beads=bank.x[:nb].copy(),
            bead_covs=bank.var[:nb, None, None] * eye,
            bead_missed=bank.missed[:nb].copy(),
            obstacles=np.column_stack([ox, orad]),
            obstacle_vars=ovar.copy(),
            obstacle_ids=oid.copy(),
            births=births,
            deaths=deaths,
        )


REGISTRY = Registry("estimator", "cellgrip.estimators")
REGISTRY.register("kalman", KalmanEstimator)


def available() -> list[str]:
    """Names of the registered estimators."""
    return REGISTRY.names()


def make_estimator(name: str, context: EstimatorContext, **options: Any) -> Estimator:
    """The estimator registered as ``name`` for ``context``, with its own ``options``.

    Raises
    ------
    OptionError
        For an unknown name or an unknown or invalid option.
    """
    if not isinstance(context, EstimatorContext):
        raise OptionError(f"estimator {name!r} needs an EstimatorContext; got {type(context).__name__}")
    return REGISTRY.create(name, context, **options)


__all__ = ["Estimate", "Estimator", "EstimatorConfig", "EstimatorContext", "KalmanEstimator", "REGISTRY",
           "available", "make_estimator"]
