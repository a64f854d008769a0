"""The Kalman estimator (registry name ``kalman``): :class:`KalmanEstimator` and its declared
options :class:`EstimatorConfig`.

Models (position-only states, µm; every covariance here is isotropic because every noise is)

* **Gripped cell** — a random walk driven by the formation: between frames the cell moves by the
  displacement of the commanded formation centre (control input) plus free diffusion,
  ``Q = 2·D_cell·Δt + (drive_noise·|Δ|)²``. :class:`filterpy.kalman.KalmanFilter`'s equations,
  computed in scalars (:class:`~.filters.CellFilter`: the same numbers, a tenth of the cost).
* **Gripper beads** — with a trap model (``trap_relaxation_s`` τ = γ/k and
  ``trap_variance_um2`` kT/k given) an Ornstein–Uhlenbeck process towards the trap in force:
  ``x ← a·x + (1 − a)·T``, ``a = exp(−Δt/τ)``, ``Q = (kT/k)(1 − a²)``; without one a random
  walk with ``2·D_bead·Δt``. Rows of the array bank :class:`~.filters.FilterBank` (filterpy's
  equations, vectorised).
* **Obstacles** — free random walks (``2·D_obstacle·Δt``, optionally advected by a known flow),
  batched in arrays: a scalar variance per track makes the filter exact and fully vectorised, so
  hundreds of obstacles cost one numpy pass.
* **Measurement** — ``z = x + ν``, ``ν ~ N(0, σ²·I)`` with σ = ``measurement_noise_um`` (the
  rig's camera noise).

Unlabelled detections are associated to tracks (:mod:`.association`) by a global nearest-neighbour assignment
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
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..errors import OptionError
from ..measurement import Measurement
from ..options import Settings, option
from .association import by_id, gated_assignment
from .context import EstimatorContext
from .estimate import Estimate
from .filters import CellFilter, FilterBank, OrientationFilter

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
    cell_axis_rad
        Long axis of a non-round gripped cell in its own frame, rad: the estimator then tracks
        the cell's orientation (:class:`OrientationFilter`); ``None``: a round cell.
    orientation_noise_rad
        Standard deviation of a measured long-axis direction, rad.
    cell_rotational_diffusion_rad2_s
        Rotational diffusion coefficient of the gripped cell, rad²/s.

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
    cell_axis_rad: float | None = option(None, "long axis of a non-round cell in its frame, rad (none: round, no "
                                         "orientation)", kind=float, none_ok=True, omit_default=True)
    orientation_noise_rad: float = option(0.05, "standard deviation of a measured long-axis direction, rad", gt=0,
                                          omit_default=True)
    cell_rotational_diffusion_rad2_s: float = option(0.003, "rotational diffusion coefficient of the gripped cell, "
                                                     "rad²/s", ge=0, omit_default=True)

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


class _Command:
    """A trap command as the estimator keeps it: when it lands (s), the traps ``(n, 2)`` µm, the
    commanded cell centre ``[x, y]`` µm (floats) or ``None``, and the commanded heading (rad) or
    ``None``."""

    __slots__ = ("applied_at_s", "traps", "centre", "heading")

    def __init__(self, applied_at_s: float, traps: np.ndarray, centre: list[float] | None, heading: float | None = None):
        self.applied_at_s = applied_at_s
        self.traps = traps
        self.centre = centre
        self.heading = heading


class _Plan(NamedTuple):
    """The index arrays of one correction step (see :meth:`KalmanEstimator._make_plan`)."""

    j_cell: int  # the cell's detection, -1: missed
    rows: np.ndarray  # bank rows corrected ...
    dets: np.ndarray  # ... by these detections
    new: np.ndarray  # unassigned detections: obstacle births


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

    The cell has a filter of its own (``CellFilter``: filterpy's equations in scalars). The gripper beads and the
    obstacles share one array bank (:class:`FilterBank`; beads in rows ``0..n-1``, which never end):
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
        if context.cell_axis_rad is not None:
            kw["cell_axis_rad"] = float(context.cell_axis_rad)
            if context.orientation_noise_rad is not None:
                kw["orientation_noise_rad"] = max(float(context.orientation_noise_rad), 1e-3)
        if context.field_of_view_um is not None:
            kw["field_of_view_um"] = context.field_of_view_um
        if context.measurement_noise_um is not None:
            kw["measurement_noise_um"] = max(float(context.measurement_noise_um), 1e-3)
        p = context.physics
        if p is None:
            return kw
        kw["cell_diffusion_um2_s"] = p.diffusion_um2_s(context.cell_radius_um, p.resting_gap_um("cell"))
        kw["bead_diffusion_um2_s"] = p.diffusion_um2_s(context.bead_radius_um, p.bead_gap_um)
        kw["obstacle_diffusion_um2_s"] = max(p.diffusion_um2_s(p.bead_radius_um, p.bead_gap_um),
                                             p.diffusion_um2_s(p.cell_radius_um, p.resting_gap_um("cell")))
        if context.flow_um_s is not None:
            kw["flow_um_s"] = tuple(float(v) for v in context.flow_um_s)
        if context.cell_axis_rad is not None and context.cell_rotational_diffusion_rad2_s is not None:
            kw["cell_rotational_diffusion_rad2_s"] = float(context.cell_rotational_diffusion_rad2_s)
        if context.trap_model and context.power_per_trap_w is not None:
            sample_w = float(p.sample_power_w(np.full(context.n_beads, context.power_per_trap_w))[0])
            k = p.trap_stiffness_pn_um(sample_w)
            kw["trap_relaxation_s"] = p.drag_pn_s_um(context.bead_radius_um, p.bead_gap_um) / k
            kw["trap_variance_um2"] = p.kt_pn_um / k
        return kw

    # -- set-up ------------------------------------------------------------------------------
    def reset(self, cell_xy, bead_xy, t_s: float = 0.0, sigma_um: float | None = None,
              cell_theta: float | None = None) -> None:
        """Start tracking: the cell at ``cell_xy`` and beads at ``bead_xy`` ``(n, 2)`` µm.

        ``sigma_um`` (default ``config.initial_sigma_um``) is the prior standard deviation.
        Obstacle tracks are born from the first measurement's unassigned detections.
        ``cell_theta`` (rad) is a non-round cell's orientation (the formation's heading); its
        prior standard deviation is ``orientation_noise_rad``.
        """
        bead_xy = np.asarray(bead_xy, float).reshape(-1, 2)
        if len(bead_xy) != self.n_beads:
            raise OptionError(f"bead_xy must have {self.n_beads} rows (n_beads); got {len(bead_xy)}")
        cfg = self.config
        var = (cfg.initial_sigma_um if sigma_um is None else sigma_um) ** 2
        self._r2 = cfg.measurement_variance_um2
        self._drive2 = cfg.drive_noise**2
        self._cell = CellFilter(cell_xy, var, self._r2)
        self._cell_missed = 0
        self._cell_ext = -1
        self._orient = None
        if cfg.cell_axis_rad is not None and cell_theta is not None:
            r2 = cfg.orientation_noise_rad ** 2
            self._orient = OrientationFilter(float(cell_theta), r2, r2, cfg.cell_axis_rad)
        self._bank = FilterBank()
        self._bank.add(np.arange(-self.n_beads, 0), bead_xy, var, self.bead_radius, -1)
        self._next_id = 0
        self._t = float(t_s)
        self._commands.clear()
        self._plans: dict[bytes, _Plan] = {}
        self._flow = np.asarray(cfg.flow_um_s, float)
        fov = cfg.field_of_view_um
        self._fov_box = np.array((-np.inf, -np.inf, np.inf, np.inf) if fov is None else fov, float)
        self._ready = True

    def apply(self, traps_um, applied_at_s: float, centre_um=None, heading_rad: float | None = None) -> None:
        """Tell the estimator a trap command takes effect at ``applied_at_s``.

        Parameters
        ----------
        traps_um
            ``(n, 2)`` trap positions in formation order, µm.
        applied_at_s
            Rig time at which the traps move, s.
        centre_um
            Commanded cell position (the formation state's centre), µm; drives the cell model.
        heading_rad
            Commanded heading of the formation, rad; drives a non-round cell's orientation.
        """
        traps = np.asarray(traps_um, float).reshape(-1, 2)
        centre = None if centre_um is None else np.asarray(centre_um, float).reshape(2).tolist()
        applied_at_s = float(applied_at_s)
        commands = self._commands
        while commands and commands[-1].applied_at_s >= applied_at_s:
            commands.pop()  # a later command for the same tick replaces the earlier one
        commands.append(_Command(applied_at_s, traps, centre, None if heading_rad is None else float(heading_rad)))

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
        orient = self._orient
        if orient is not None and plan.j_cell >= 0 and measurement.orientations_rad is not None:
            a = float(measurement.orientations_rad[plan.j_cell])
            if a == a:  # not NaN: measured
                orient.update(a)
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
        orient = self._orient
        if orient is not None:
            dth = 0.0
            if cmd_now is not None and cmd_then is not None and cmd_now is not cmd_then \
                    and cmd_now.heading is not None and cmd_then.heading is not None:
                dth = cmd_now.heading - cmd_then.heading
            orient.predict(2.0 * cfg.cell_rotational_diffusion_rad2_s * dt + (cfg.drive_noise * dth) ** 2, dth)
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
        """Gated global nearest-neighbour assignment (:func:`.association.gated_assignment`);
        ``(tracks, detections)`` index arrays.

        Track 0 is the cell, tracks ``1..n`` the beads, then the obstacles. ``rows_allowed`` and
        ``cols_allowed`` (boolean masks) restrict the tracks and detections considered.
        """
        if len(z) == 0:
            empty = np.zeros(0, int)
            return empty, empty
        cfg, bank = self.config, self._bank
        pos = np.vstack([self._cell.x[None, :], bank.x])
        var = np.concatenate([[0.5 * (self._cell.p + self._cell.p)], bank.var])
        rad = np.concatenate([[self.cell_radius], bank.radius])
        return gated_assignment(pos, var, rad, z, zr, self._r2, cfg.gate_sigmas, cfg.gate_min_um, cfg.radius_gate_um,
                                rows_allowed, cols_allowed)

    def _associate_ids(self, ids: np.ndarray, z: np.ndarray, zr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Association by detection id (:func:`.association.by_id`).

        A track learns its detection id when it is first associated; tracks without one yet (the
        gripper at the first labelled frame, or a bead missed then) are associated geometrically
        with the detections no track claims by id.
        """
        track_ext = np.concatenate([[self._cell_ext], self._bank.ext])
        return by_id(track_ext, ids, len(z), lambda rows, cols: self._associate(z, zr, rows_allowed=rows, cols_allowed=cols))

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
        orient = self._orient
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
            cell_orientation_rad=None if orient is None else orient.theta,
            cell_orientation_var=None if orient is None else orient.p,
        )


__all__ = ["EstimatorConfig", "KalmanEstimator"]
