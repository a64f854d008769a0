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
from typing import Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np
from numba import njit

from .errors import OptionError
from .measurement import Measurement
from .options import Settings, option
from .physics import PhysicalParams
from .registry import Registry
from .validation import check_positive as _check_positive

_BIG = 1e12
_MAX_PLANS = 1024  # id patterns whose correction plans are kept (dropped all at once beyond)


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

    Notes
    -----
    An estimator that makes one per camera frame can build it with :meth:`isotropic`: the
    covariance matrices are then made from the variances when first read.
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

    @classmethod
    def isotropic(cls, *, t_s: float, received_s: float, cell: np.ndarray, cell_var_um2: float, cell_missed: int,
                  beads: np.ndarray, bead_vars_um2: np.ndarray, bead_missed: np.ndarray, obstacles: np.ndarray,
                  obstacle_vars: np.ndarray, obstacle_ids: np.ndarray, births: int = 0,
                  deaths: int = 0) -> "Estimate":
        """An estimate of isotropic covariances: ``cell_cov = cell_var_um2·I`` and
        ``bead_covs[i] = bead_vars_um2[i]·I`` (µm², ``bead_vars_um2`` ``(n,)``), built when first read.

        For a trusted caller (an estimator, once per frame): the fields are taken as given, with
        the documented types and shapes, and the matrices most readers never look at cost
        nothing. The other parameters are the constructor's.
        """
        e = object.__new__(cls)
        e.__dict__.update(t_s=t_s, received_s=received_s, cell=cell, cell_missed=cell_missed, beads=beads,
                          bead_missed=bead_missed, obstacles=obstacles, obstacle_vars=obstacle_vars,
                          obstacle_ids=obstacle_ids, births=births, deaths=deaths,
                          _isotropic_vars=(cell_var_um2, bead_vars_um2))
        return e

    def __getattr__(self, name: str):
        # only called for attributes not set: the covariances of an estimate made by isotropic()
        variances = self.__dict__.get("_isotropic_vars")
        if variances is None or name not in ("cell_cov", "bead_covs"):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        cell_var, bead_vars = variances
        if name == "cell_cov":
            value = np.array([[cell_var, 0.0], [0.0, cell_var]])
        else:
            value = bead_vars[:, None, None] * np.eye(2)
        self.__dict__[name] = value
        return value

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
    x0, x1
        State, µm (plain floats: the per-frame arithmetic is a handful of scalar operations;
        :attr:`x` is the ``(2,)`` array).
    p
        Per-axis variance, µm².
    """

    __slots__ = ("x0", "x1", "p", "r2")

    def __init__(self, xy, var: float, r2: float):
        self.x0, self.x1 = np.array(xy, dtype=float).reshape(2).tolist()
        self.p = float(var)
        self.r2 = float(r2)

    @property
    def x(self) -> np.ndarray:
        """``(2,)`` state, µm (a new array)."""
        return np.array((self.x0, self.x1))

    @property
    def P(self) -> np.ndarray:
        """``(2, 2)`` covariance, µm²."""
        return np.array([[self.p, 0.0], [0.0, self.p]])

    def predict(self, q: float, u=None) -> None:
        """``x ← x + u`` (``u`` a pair, µm, optional), ``p ← p + q`` (µm²)."""
        if u is not None:
            self.x0 = self.x0 + u[0]
            self.x1 = self.x1 + u[1]
        self.p = self.p + q

    def update(self, z) -> None:
        """Correct with a detection ``z`` (a pair, µm) of variance ``r2`` per axis."""
        p, r2 = self.p, self.r2
        s = p + r2
        k = p * (s / (s * s))
        self.x0 = self.x0 + k * (z[0] - self.x0)
        self.x1 = self.x1 + k * (z[1] - self.x1)
        i_k = 1.0 - k
        self.p = i_k * p * i_k + k * r2 * k


class _Command:
    """A trap command as the estimator keeps it: when it lands (s), the traps ``(n, 2)`` µm and the
    commanded cell centre ``[x, y]`` µm (floats) or ``None``."""

    __slots__ = ("applied_at_s", "traps", "centre")

    def __init__(self, applied_at_s: float, traps: np.ndarray, centre: list[float] | None):
        self.applied_at_s = applied_at_s
        self.traps = traps
        self.centre = centre


class _Plan(NamedTuple):
    """The index arrays of one correction step (see :meth:`KalmanEstimator._make_plan`)."""

    j_cell: int  # the cell's detection, -1: missed
    rows: np.ndarray  # bank rows corrected ...
    dets: np.ndarray  # ... by these detections
    new: np.ndarray  # unassigned detections: obstacle births


# -- the bank's per-frame loops, compiled (the numpy expressions they replace, element by element, in
# the same order: the same numbers; a frame costs a few dispatches instead of dozens of small array ops).
# ``disc`` is the bank's ``(N, 3)`` [x, y, radius] array.
@njit(cache=True)
def _relax_rows(disc, var, n, a, c, traps, aa, qv, q_rest):
    """Rows ``0..n-1`` relax towards ``traps``: ``x ← x·a + c·T``, ``var ← var·aa + qv``
    (``c = 1 − a``, ``aa = a²``, ``qv = (kT/k)(1 − a²)``); the other rows diffuse,
    ``var ← var + q_rest``."""
    for i in range(n):
        disc[i, 0] = disc[i, 0] * a + c * traps[i, 0]
        disc[i, 1] = disc[i, 1] * a + c * traps[i, 1]
        var[i] = var[i] * aa + qv
    for i in range(n, len(var)):
        var[i] = var[i] + q_rest


@njit(cache=True, inline="always")
def _ends(disc, missed, i, max_missed, box):
    """Row ``i`` has missed ``max_missed`` frames or left the box ``(xmin, ymin, xmax, ymax)``."""
    x, y = disc[i, 0], disc[i, 1]
    return missed[i] >= max_missed or x < box[0] or y < box[1] or x > box[2] or y > box[3]


@njit(cache=True, boundscheck=True)  # rows and dets index arrays: an IndexError, never a stray write
def _correct_rows(disc, var, hits, missed, rows, dets, z, zr, r2, first_obstacle, max_missed, box):
    """Every row misses a frame; ``rows`` are corrected by detections ``dets`` of ``z`` (variance
    ``r2``): ``k = v/(v + r2)``, ``x ← x + k·(z − x)``, ``v ← v·(1 − k)``, a hit; obstacle rows
    (``≥ first_obstacle``) also move their radius a fifth of the way to the detection's.
    Returns how many obstacle rows now end (:func:`_ends`)."""
    for i in range(len(missed)):
        missed[i] += 1
    for j in range(len(rows)):
        r, d = rows[j], dets[j]
        v = var[r]
        k = v / (v + r2)
        disc[r, 0] = disc[r, 0] + k * (z[d, 0] - disc[r, 0])
        disc[r, 1] = disc[r, 1] + k * (z[d, 1] - disc[r, 1])
        var[r] = v * (1.0 - k)
        hits[r] += 1
        missed[r] = 0
        if r >= first_obstacle:
            disc[r, 2] = disc[r, 2] + 0.2 * (zr[d] - disc[r, 2])
    n_end = 0
    for i in range(first_obstacle, len(missed)):
        n_end += _ends(disc, missed, i, max_missed, box)
    return n_end


@njit(cache=True)
def _alive_rows(disc, missed, first_obstacle, max_missed, box):
    """The rows that live on: those before ``first_obstacle`` and the others that do not end."""
    alive = np.ones(len(missed), np.bool_)
    for i in range(first_obstacle, len(missed)):
        alive[i] = not _ends(disc, missed, i, max_missed, box)
    return alive


class _Bank:
    """A bank of independent 2-D Kalman filters with isotropic covariances, as arrays.

    Row ``i`` holds the state ``x[i]`` (µm) and per-axis variance ``var[i]`` (µm²) of one
    track. With isotropic process and measurement noise the covariance stays ``var·I``, so the
    Kalman equations reduce to elementwise operations on rows (identical to a filterpy
    ``KalmanFilter`` with ``F = a·I``, ``B = b·I``, ``H = I``: see ``tests/test_estimation.py``),
    run by compiled loops (:func:`_relax_rows`, :func:`_correct_rows`).

    Attributes
    ----------
    disc
        ``(N, 3)`` ``[x, y, radius]`` µm per row (what an estimate reports of an obstacle);
        :attr:`x` and :attr:`radius` are views of it.
    var, ids, hits, missed, ext
        ``(N,)`` variance µm², track id, detections so far, consecutive misses, external
        (detection) id or -1.
    """

    _FIELDS = ("ids", "disc", "var", "hits", "missed", "ext")

    def __init__(self) -> None:
        self.ids = np.zeros(0, int)
        self.disc = np.zeros((0, 3))
        self.var = np.zeros(0)
        self.hits = np.zeros(0, int)
        self.missed = np.zeros(0, int)
        self.ext = np.zeros(0, int)

    @property
    def x(self) -> np.ndarray:
        """``(N, 2)`` positions, µm (a view of :attr:`disc`)."""
        return self.disc[:, :2]

    @property
    def radius(self) -> np.ndarray:
        """``(N,)`` radii, µm (a view of :attr:`disc`)."""
        return self.disc[:, 2]

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, mask: np.ndarray) -> None:
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[mask])

    def add(self, ids, x, var, radius, ext) -> None:
        k = len(ids)
        disc = np.empty((k, 3))
        disc[:, :2] = np.asarray(x, float).reshape(-1, 2)
        disc[:, 2] = radius
        self.ids = np.concatenate([self.ids, ids])
        self.disc = np.vstack([self.disc, disc])
        self.var = np.concatenate([self.var, np.broadcast_to(np.asarray(var, float), (k,))])
        self.hits = np.concatenate([self.hits, np.ones(k, int)])
        self.missed = np.concatenate([self.missed, np.zeros(k, int)])
        self.ext = np.concatenate([self.ext, np.broadcast_to(np.asarray(ext, int), (k,))])

    def relax(self, n: int, a: float, traps: np.ndarray, qv: float, q_rest: float = 0.0) -> None:
        """Rows ``0..n-1`` take an Ornstein–Uhlenbeck step towards ``traps`` ``(n, 2)`` µm:
        ``x ← a·x + (1 − a)·T``, ``var ← a²·var + qv`` (µm²); the others ``var ← var + q_rest``."""
        _relax_rows(self.disc, self.var, n, a, 1.0 - a, traps, a * a, qv, q_rest)

    def correct(self, rows: np.ndarray, z: np.ndarray, dets: np.ndarray, zr: np.ndarray, r2: float,
                first_obstacle: int, max_missed: int, box: np.ndarray) -> int:
        """A frame: every row misses it except ``rows``, corrected by the detections ``z[dets]``
        µm (variance ``r2`` µm², radii ``zr[dets]``); returns how many rows from
        ``first_obstacle`` on now end (``max_missed`` misses, or out of ``box``
        ``(xmin, ymin, xmax, ymax)`` µm). See :func:`_correct_rows`."""
        return _correct_rows(self.disc, self.var, self.hits, self.missed, rows, dets, z, zr, r2, first_obstacle,
                             max_missed, box)

    def alive(self, first_obstacle: int, max_missed: int, box: np.ndarray) -> np.ndarray:
        """``(N,)`` mask of the rows that do not end (the criterion of :meth:`correct`)."""
        return _alive_rows(self.disc, self.missed, first_obstacle, max_missed, box)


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
        self._drive2 = cfg.drive_noise**2
        self._cell = _CellFilter(cell_xy, var, self._r2)
        self._cell_missed = 0
        self._cell_ext = -1
        self._bank = _Bank()
        self._bank.add(np.arange(-self.n_beads, 0), bead_xy, var, self.bead_radius, -1)
        self._next_id = 0
        self._t = float(t_s)
        self._commands.clear()
        self._plans: dict[bytes, _Plan] = {}
        self._flow = np.asarray(cfg.flow_um_s, float)
        fov = cfg.field_of_view_um
        self._fov_box = np.array((-np.inf, -np.inf, np.inf, np.inf) if fov is None else fov, float)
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
        centre = None if centre_um is None else np.asarray(centre_um, float).reshape(2).tolist()
        applied_at_s = float(applied_at_s)
        commands = self._commands
        while commands and commands[-1].applied_at_s >= applied_at_s:
            commands.pop()  # a later command for the same tick replaces the earlier one
        commands.append(_Command(applied_at_s, traps, centre))

    def _command_at(self, t_s: float) -> _Command | None:
        """The latest command that has landed by ``t_s`` (within 1e-12 s), else ``None``."""
        t_s = t_s + 1e-12
        for c in reversed(self._commands):
            if c.applied_at_s <= t_s:
                return c
        return None

    # -- the verb -------------------------------------------------------------------------------
    def update(self, measurement: Measurement) -> Estimate:
        """Predict every track to the frame time, associate the detections, correct, manage tracks."""
        if not self._ready:
            raise OptionError("KalmanEstimator.update called before reset(cell_xy, bead_xy): the gripper's identity is unknown")
        t = float(measurement.t_s)
        dt = t - self._t
        if dt > 0:
            self._predict(t, dt)
        self._t = t
        z, zr, ids = measurement.positions, measurement.radii, measurement.ids
        plan, by_id = self._plan(z, zr, ids)
        deaths = self._correct(plan, z, zr, None if by_id else ids)
        births = self._start_tracks(plan.new, z, zr, ids)
        return self._estimate(measurement, births=births, deaths=deaths)

    # -- internals ------------------------------------------------------------------------------
    def _plan(self, z: np.ndarray, zr: np.ndarray, ids: np.ndarray | None) -> tuple[_Plan, bool]:
        """The correction plan of a frame and whether it follows from the ids alone.

        With every track labelled, association by id depends on the ids only (not on the
        estimates), so its plan is kept per id pattern until a track starts or ends; a frame
        whose detections were seen in that order before costs a dictionary look-up.
        """
        if ids is None:
            return self._make_plan(*self._associate(z, zr), len(z)), False
        key = ids.tobytes()
        plan = self._plans.get(key)
        if plan is not None:
            return plan, True
        by_id = self._cell_ext >= 0 and bool((self._bank.ext >= 0).all())
        plan = self._make_plan(*self._associate_ids(ids, z, zr), len(z))
        if by_id:
            if len(self._plans) >= _MAX_PLANS:
                self._plans.clear()
            self._plans[key] = plan
        return plan, by_id

    def _make_plan(self, tracks: np.ndarray, dets: np.ndarray, n_det: int) -> _Plan:
        """Index arrays of one correction step: cell detection, bank rows and their detections, and
        the unassigned detections (births)."""
        cell_hit = tracks == 0
        j_cell = int(dets[cell_hit][0]) if cell_hit.any() else -1
        assigned = np.zeros(n_det, bool)
        assigned[dets] = True
        return _Plan(j_cell, tracks[~cell_hit] - 1, dets[~cell_hit], np.flatnonzero(~assigned))

    def _correct(self, plan: _Plan, z: np.ndarray, zr: np.ndarray, learn_ids: np.ndarray | None) -> int:
        """Correct the cell and the bank rows of ``plan``, end the obstacle tracks missed too long or
        out of the field of view, and return how many ended. Tracks learn the ids ``learn_ids``
        of their detections (``None``: nothing to learn)."""
        j = plan.j_cell
        if j >= 0:
            self._cell.update(z[j].tolist())
            self._cell_missed = 0
            if learn_ids is not None:
                self._cell_ext = int(learn_ids[j])
        else:
            self._cell_missed += 1
        bank, nb, max_missed = self._bank, self.n_beads, self.config.max_missed_frames
        deaths = bank.correct(plan.rows, z, plan.dets, zr, self._r2, nb, max_missed, self._fov_box)
        if learn_ids is not None and len(plan.rows):
            bank.ext[plan.rows] = learn_ids[plan.dets]
        if deaths:
            bank.keep(bank.alive(nb, max_missed, self._fov_box))
            self._plans.clear()
        return deaths

    def _start_tracks(self, new: np.ndarray, z: np.ndarray, zr: np.ndarray, ids: np.ndarray | None) -> int:
        """Start obstacle tracks at the detections ``new``; how many started."""
        if not len(new):
            return 0
        new_ids = np.arange(self._next_id, self._next_id + len(new))
        self._next_id += len(new)
        ext = ids[new] if ids is not None else -1
        self._bank.add(new_ids, z[new], self._r2, zr[new], ext)
        self._plans.clear()
        return len(new)

    def _predict(self, t: float, dt: float) -> None:
        """Every track from the previous frame time to ``t`` (``dt`` > 0 s later)."""
        cfg = self.config
        cmd_now = self._command_at(t)
        cmd_then = self._command_at(self._t)
        # cell: random walk driven by the commanded centre's displacement
        q = 2.0 * cfg.cell_diffusion_um2_s * dt
        if cmd_now is not None and cmd_now.centre is not None and cmd_then is not None and cmd_then.centre is not None \
                and cmd_now is not cmd_then:
            (x1, y1), (x0, y0) = cmd_now.centre, cmd_then.centre
            ux, uy = x1 - x0, y1 - y0
            q += self._drive2 * (ux * ux + uy * uy)
            self._cell.predict(q, (ux, uy))
        else:
            self._cell.predict(q)
        # gripper beads: OU towards the trap in force (the obstacles diffuse in the same pass), or a
        # random walk driven by the trap displacement; obstacles: random walks with a known flow
        nb, bank = self.n_beads, self._bank
        q_obstacle = 2.0 * cfg.obstacle_diffusion_um2_s * dt
        if cfg.flow_um_s != (0.0, 0.0) and len(bank) > nb:
            xo = bank.x[nb:]
            xo += self._flow * dt
        traps = cmd_now.traps if cmd_now is not None and len(cmd_now.traps) == nb else None
        if traps is not None and cfg.trap_relaxation_s is not None:
            a = math.exp(-dt / cfg.trap_relaxation_s)
            bank.relax(nb, a, traps, cfg.trap_variance_um2 * (1.0 - a * a), q_obstacle)
        else:
            self._walk_beads(dt, traps, cmd_then)
            vo = bank.var[nb:]
            vo += q_obstacle

    def _walk_beads(self, dt: float, traps: np.ndarray | None, cmd_then: _Command | None) -> None:
        """The gripper beads as random walks, moved by the trap displacement since the previous
        frame when both commands are known (in place on views of the bank)."""
        cfg, nb, bank = self.config, self.n_beads, self._bank
        xb, vb = bank.x[:nb], bank.var[:nb]
        if traps is not None and cmd_then is not None and len(cmd_then.traps) == nb:
            du = traps - cmd_then.traps
            xb += du
            vb += 2.0 * cfg.bead_diffusion_um2_s * dt + (cfg.drive_noise**2) * (du**2).sum(axis=1)
        else:
            vb += 2.0 * cfg.bead_diffusion_um2_s * dt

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
        # imported here: scipy.optimize takes ≈ 1.2 s to import, and labelled detections (the
        # simulated rig's default) never need it — every fresh worker process would pay it
        from scipy.optimize import linear_sum_assignment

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
        """The :class:`Estimate` of the tracks now (copies: the bank changes in place)."""
        bank = self._bank
        nb = self.n_beads
        obstacles, ovar, oid = bank.disc[nb:], bank.var[nb:], bank.ids[nb:]
        if self.config.confirm_hits > 1:
            confirmed = bank.hits[nb:] >= self.config.confirm_hits
            if not confirmed.all():
                obstacles, ovar, oid = obstacles[confirmed], ovar[confirmed], oid[confirmed]
        cell = self._cell
        return Estimate.isotropic(
            t_s=float(measurement.t_s),
            received_s=float(measurement.received_s),
            cell=cell.x,
            cell_var_um2=cell.p,
            cell_missed=int(self._cell_missed),
            beads=bank.disc[:nb, :2].copy(),
            bead_vars_um2=bank.var[:nb].copy(),
            bead_missed=bank.missed[:nb].copy(),
            obstacles=obstacles.copy(),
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
