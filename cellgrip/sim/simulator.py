"""Overdamped Brownian dynamics of beads and cells in the focal plane.

:class:`Simulator` holds the state (particles, traps, clock, random stream) and advances it with
the compiled Euler–Maruyama kernel of :mod:`cellgrip.sim._kernel`:
``x ← x + (F/γ + u_flow)·dt + √(2kT·dt/γ)·ξ`` with the wall-corrected drag γ of each particle,
trap forces from every trap on every particle under it, harmonic soft contact between all discs
and with the workspace walls. It knows nothing of rig limits, cameras or controllers.

Non-round cells are rigid bodies of overlapping discs (:class:`~cellgrip.sim.bodies.RigidBody`,
:meth:`Simulator.add_body`): their members are ordinary particles to traps, contacts and walls,
and a scene with bodies is stepped by :func:`cellgrip.sim._rigid.advance_rigid`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics import PhysicalParams
from ..validation import trap_arrays
from . import _kernel, _rigid
from .bodies import RigidBody

PARTICLE_KINDS = ("bead", "cell")
"""Particle kinds; a trap pulls a cell more weakly (smaller index contrast). (Formation kinds
are :data:`cellgrip.formations.KINDS`.)"""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Recorded positions of a :meth:`Simulator.run`.

    Attributes
    ----------
    t
        ``(T,)`` times, s. Row 0 is the state at the start of the run.
    positions
        ``(T, N, 2)`` particle centres, µm.
    radii
        ``(N,)`` radii, µm.
    kinds
        Kind of each particle (``"bead"`` or ``"cell"``).
    orientations
        ``(T, B)`` angle θ of each rigid body's frame, rad (not wrapped to (−π, π]; row order of
        :meth:`Simulator.body_poses`), or ``None`` in a scene without bodies. A body's members
        are among ``positions``.
    """

    t: np.ndarray
    positions: np.ndarray
    radii: np.ndarray
    kinds: tuple[str, ...]
    orientations: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    def to_dict(self) -> dict:
        """Plain lists (JSON-ready)."""
        d = {"t": self.t.tolist(), "positions": self.positions.tolist(), "radii": self.radii.tolist(),
             "kinds": list(self.kinds)}
        if self.orientations is not None:
            d["orientations"] = self.orientations.tolist()
        return d


RIGID_FIT_TOL_UM = 1e-6
"""How far from a rigid placement of a body :meth:`Simulator.set_positions` accepts its members, µm."""

MAX_RECORD_FLOATS = 50_000_000
"""Largest trajectory :meth:`Simulator.run` records (400 MB of float64)."""

FORCE_TABLE_POINTS = 2001
"""Points of the kernel's force table, uniform in (offset/radius)²."""

FORCE_TAIL_CUT = 0.02
"""The kernel drops the far tail of the profile where Q < FORCE_TAIL_CUT · the bead's peak Q.

With the ray-optics defaults the cut falls at u = 1.86 (4.65 µm from a trap for a 2.5 µm bead):
what is dropped is < 2 % of the peak force, from marginal rays at the edge of the cone (which the
neighbouring trapped bead would shadow anyway); it keeps the trap–particle lists short.
"""


def _force_tables(params: PhysicalParams) -> tuple[np.ndarray, float, float]:
    """Kernel tables ``Q(u)/u`` on a grid uniform in ``s = u²`` (no square root in the hot loop).

    Returns the (2, M) table, its spacing in ``s`` and the cut-off ``u_max``: the first offset
    past the peak where the force of both kinds has fallen below :data:`FORCE_TAIL_CUT` of the
    bead's peak.
    """
    ub, qb = params.trap_profile_table("bead")
    peak = qb.max()
    u_max = 0.0
    for kind in PARTICLE_KINDS:
        ut, qt = params.trap_profile_table(kind)
        beyond = np.flatnonzero((ut > ut[np.argmax(qt)]) & (qt < FORCE_TAIL_CUT * peak))
        u_max = max(u_max, float(ut[beyond[0]]) if len(beyond) else float(ut[-1]))
    s = np.linspace(0.0, u_max**2, FORCE_TABLE_POINTS)
    u = np.sqrt(s)
    rows = []
    for kind in PARTICLE_KINDS:
        ut, qt = params.trap_profile_table(kind)
        q = np.interp(u, ut, qt, right=0.0)
        slope0 = qt[1] / ut[1]
        g = np.where(u > 0, q / np.where(u > 0, u, 1.0), slope0)
        g[-1] = 0.0
        rows.append(g)
    return np.ascontiguousarray(np.vstack(rows)), float(s[1] - s[0]), u_max


class Simulator:
    """Brownian dynamics of gripper beads, cells and obstacles under holographic traps.

    Parameters
    ----------
    params
        Physical parameters (:class:`~cellgrip.physics.PhysicalParams`).
    seed
        Seed of the random stream (same seed and same calls → identical trajectory).
    dt_s
        Time step, s; default ``params.default_dt_s()`` (the rules of docs/physics.md).
    workspace_um
        ``(xmin, ymin, xmax, ymax)`` µm of hard-ish walls (soft contact on each disc's rim), or
        ``None`` for an unbounded plane.
    flow_um_s
        Uniform flow velocity ``(vx, vy)``, µm/s, drifting every particle.
    noise
        ``"gaussian"`` (default) or ``"uniform"`` (unit-variance uniform increments; the same
        weak-order accuracy, Dünweg & Paul 1991).

    Examples
    --------
    >>> sim = Simulator(PhysicalParams(), seed=0)
    >>> i = sim.add_particle(0.0, 0.0, kind="bead")
    >>> sim.set_traps([[0.0, 0.0]], [0.01])
    >>> traj = sim.run(0.1, record_every_s=0.01)
    """

    def __init__(self, params: PhysicalParams | None = None, seed: int = 0, *, dt_s: float | None = None,
                 workspace_um=None, flow_um_s=(0.0, 0.0), noise: str = "gaussian"):
        self.params = params if params is not None else PhysicalParams()
        if not isinstance(self.params, PhysicalParams):
            raise TypeError(f"params must be a PhysicalParams; got {type(self.params).__name__}")
        self.dt_s = float(dt_s) if dt_s is not None else self.params.default_dt_s()
        if not (0 < self.dt_s <= 1e-2):
            raise ValueError(f"dt_s must be in (0, 0.01] s; got {dt_s!r}")
        if noise not in _kernel.NOISE_KINDS:
            raise ValueError(f"noise must be one of {tuple(_kernel.NOISE_KINDS)}; got {noise!r}")
        self.noise = noise
        self.seed = int(seed)
        words = np.random.SeedSequence(self.seed).generate_state(4, dtype=np.uint64)
        self._rng = _kernel.seed_state(words)
        if workspace_um is None:
            self._walls = np.zeros(4)
            self._has_walls = False
            self.workspace_um = None
        else:
            w = np.asarray(workspace_um, float).reshape(-1)
            if w.shape != (4,) or not np.all(np.isfinite(w)) or w[2] <= w[0] or w[3] <= w[1]:
                raise ValueError(f"workspace_um must be (xmin, ymin, xmax, ymax) with xmax > xmin, ymax > ymin; got {workspace_um!r}")
            self._walls = w
            self._has_walls = True
            self.workspace_um = tuple(float(v) for v in w)
        flow = np.asarray(flow_um_s, float).reshape(-1)
        if flow.shape != (2,) or not np.all(np.isfinite(flow)):
            raise ValueError(f"flow_um_s must be a finite (vx, vy) in µm/s; got {flow_um_s!r}")
        self._flow = flow
        self._pos = np.zeros((0, 2))
        self._radii = np.zeros(0)
        self._kind_codes = np.zeros(0, dtype=np.int64)
        self._kinds: list[str] = []
        self._gaps = np.zeros(0)
        self._drag = np.zeros(0)
        self._traps = np.zeros((0, 2))
        self._trap_powers = np.zeros(0)
        self._trap_scale = np.zeros(0)
        self._steps = 0
        self._mobility: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._kernel_args: tuple[tuple, tuple] | None = None
        self._stiffness_at = (math.nan, math.nan)  # (largest trap power W, its stiffness pN/µm)
        self._no_record = np.zeros((1, 1, 2))
        self.skin_um = 0.5
        self._nl_valid = np.zeros(1, dtype=np.int64)
        self._nl_counts = np.zeros(6, dtype=np.int64)
        self.free_block_steps = 64
        self._body_of = np.zeros(0, dtype=np.int64)  # body of each particle, −1 for a free disc
        self._offsets = np.zeros((0, 2))  # body-frame offset of each member, µm
        self._bodies: list[RigidBody] = []
        self._body_start = np.zeros(0, dtype=np.int64)
        self._body_len = np.zeros(0, dtype=np.int64)
        self._body_pose = np.zeros((0, 3))  # [x µm, y µm, θ rad] of each body's reference point
        self._body_mob = np.zeros((0, 3, 3))
        self._body_chol = np.zeros((0, 3, 3))
        self._body_drift = np.zeros((0, 2))
        self._no_record_theta = np.zeros((1, 1))
        self._nl_alloc(0, 0)
        self._tables, self._ds, self._u_max = _force_tables(self.params)
        self._force_per_w_pn = self.params.force_per_w_pn()
        self._max_stiffness_pn_um = min(self.params.drag_pn_s_um(self.params.bead_radius_um, self.params.bead_gap_um),
                                        self.params.drag_pn_s_um(self.params.cell_radius_um, self.params.resting_gap_um("cell"))) / (20.0 * self.dt_s)

    def _nl_alloc(self, n: int, k: int) -> None:
        self._pairs = np.zeros((max(n * (n - 1) // 2, 1), 2), dtype=np.int64)
        self._tpairs = np.zeros((max(n * k, 1), 3), dtype=np.int64)
        self._tconst = np.zeros((max(n * k, 1), 2))
        self._near_wall = np.zeros(max(n, 1), dtype=np.int64)
        self._ref = np.zeros((max(n, 1), 2))
        self._active = np.zeros(max(n, 1), dtype=np.int64)
        self._isolated = np.zeros(max(n, 1), dtype=np.int64)
        self._nl_valid[0] = 0
        self._kernel_args = None

    # -- particles -----------------------------------------------------------------------------
    def add_particle(self, x: float, y: float, radius: float | None = None, kind: str = "bead",
                     gap_um: float | None = None) -> int:
        """Add a bead or cell at ``(x, y)`` µm; returns its index.

        Parameters
        ----------
        x, y
            Centre, µm.
        radius
            Radius, µm; default ``params.bead_radius_um`` or ``params.cell_radius_um``.
        kind
            ``"bead"`` or ``"cell"``.
        gap_um
            Surface gap to the coverslip (sets the wall-corrected drag), µm; default
            ``params.bead_gap_um`` or ``params.resting_gap_um("cell")``.
        """
        if kind not in PARTICLE_KINDS:
            raise ValueError(f"kind must be one of {PARTICLE_KINDS}; got {kind!r}")
        p = self.params
        r = (p.cell_radius_um if kind == "cell" else p.bead_radius_um) if radius is None else float(radius)
        g = (p.resting_gap_um("cell") if kind == "cell" else p.bead_gap_um) if gap_um is None else float(gap_um)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"radius must be a positive number of µm; got {radius!r}")
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"gap_um must be a positive number of µm; got {gap_um!r}")
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"particle position must be finite; got ({x!r}, {y!r})")
        gamma = p.drag_pn_s_um(r, g)
        if self.dt_s > 0.5 * gamma / p.contact_stiffness_pn_um:
            raise ValueError(
                f"a particle of radius {r:g} µm at gap {g:g} µm has drag {gamma:.3g} pN·s/µm, too small for "
                f"dt_s={self.dt_s:g} s with contact_stiffness_pn_um={p.contact_stiffness_pn_um:g} "
                f"(needs dt_s ≤ {0.5 * gamma / p.contact_stiffness_pn_um:.3g} s); lower dt_s"
            )
        self._pos = np.vstack([self._pos, [[float(x), float(y)]]])
        self._radii = np.append(self._radii, r)
        self._kind_codes = np.append(self._kind_codes, PARTICLE_KINDS.index(kind)).astype(np.int64)
        self._kinds.append(kind)
        self._gaps = np.append(self._gaps, g)
        self._drag = np.append(self._drag, gamma)
        self._body_of = np.append(self._body_of, -1).astype(np.int64)
        self._offsets = np.vstack([self._offsets, np.zeros((1, 2))])
        self._nl_alloc(len(self._radii), len(self._traps))
        self._mobility = None
        self._kernel_args = None
        return len(self._radii) - 1

    # -- rigid bodies --------------------------------------------------------------------------
    def add_body(self, body: RigidBody, x: float, y: float, theta: float = 0.0) -> int:
        """Add a rigid body with its reference point at ``(x, y)`` µm and its frame turned by
        ``theta`` rad (counter-clockwise); returns its body index.

        Its member discs become particles ``n_particles … n_particles + k − 1`` of the body's
        kind (in :attr:`positions`, :attr:`radii`, :attr:`kinds`; traps, contacts with other
        particles and walls act on them as on any disc; members of one body do not push each
        other). From then on the scene is stepped by :func:`cellgrip.sim._rigid.advance_rigid`.

        Parameters
        ----------
        body
            The body (:class:`~cellgrip.sim.bodies.RigidBody`: member discs in µm, friction
            matrix, kind, gap).
        x, y
            Position of its reference point (the body-frame origin), µm.
        theta
            Angle of its body frame from the x axis, rad.

        Raises
        ------
        TypeError
            If ``body`` is not a :class:`~cellgrip.sim.bodies.RigidBody`.
        ValueError
            For a non-finite pose, or a body whose friction is too small for the time step with
            the contact stiffness (:meth:`RigidBody.max_dt_s`; lower ``dt_s``).
        """
        if not isinstance(body, RigidBody):
            raise TypeError(f"body must be a RigidBody; got {type(body).__name__}")
        x, y, theta = float(x), float(y), float(theta)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            raise ValueError(f"body pose must be finite; got ({x!r}, {y!r}, {theta!r})")
        p = self.params
        body.check_time_step(self.dt_s, p.contact_stiffness_pn_um)
        k = body.n_discs
        start = self.n_particles
        b = len(self._bodies)
        d = body.discs
        self._pos = np.vstack([self._pos, np.zeros((k, 2))])
        self._radii = np.append(self._radii, d[:, 2])
        self._kind_codes = np.append(self._kind_codes, np.full(k, PARTICLE_KINDS.index(body.kind))).astype(np.int64)
        self._kinds.extend([body.kind] * k)
        self._gaps = np.append(self._gaps, np.full(k, body.gap_um))
        self._drag = np.append(self._drag, [p.drag_pn_s_um(r, body.gap_um) for r in d[:, 2]])
        self._body_of = np.append(self._body_of, np.full(k, b)).astype(np.int64)
        self._offsets = np.vstack([self._offsets, d[:, :2]])
        self._bodies.append(body)
        self._body_start = np.append(self._body_start, start).astype(np.int64)
        self._body_len = np.append(self._body_len, k).astype(np.int64)
        self._body_pose = np.vstack([self._body_pose, [[x, y, theta]]])
        mob = body.mobility
        self._body_mob = np.concatenate([self._body_mob, mob[None]])
        self._body_chol = np.concatenate([self._body_chol, body.mobility_cholesky[None]])
        # Itô drift kT·J·M_tθ of the reference point (zero at the centre of mobility)
        spur = p.kt_pn_um * np.array([-mob[1, 2], mob[0, 2]])
        self._body_drift = np.vstack([self._body_drift, spur[None]])
        self._place_body(b)
        self._nl_alloc(len(self._radii), len(self._traps))
        self._mobility = None
        self._kernel_args = None
        return b

    def _place_body(self, b: int) -> None:
        """Put body ``b``'s members at its pose."""
        x, y, th = self._body_pose[b]
        c, s = math.cos(th), math.sin(th)
        lo, k = int(self._body_start[b]), int(self._body_len[b])
        o = self._offsets[lo:lo + k]
        self._pos[lo:lo + k, 0] = x + c * o[:, 0] - s * o[:, 1]
        self._pos[lo:lo + k, 1] = y + s * o[:, 0] + c * o[:, 1]

    @property
    def n_bodies(self) -> int:
        """Number of rigid bodies."""
        return len(self._bodies)

    @property
    def bodies(self) -> tuple[RigidBody, ...]:
        """The rigid bodies, in body-index order."""
        return tuple(self._bodies)

    def body_members(self, i: int) -> np.ndarray:
        """Particle indices of body ``i``'s member discs ``(k,)`` (contiguous, in the order of
        the body's ``discs``)."""
        if not 0 <= i < self.n_bodies:
            raise IndexError(f"no body {i!r} (there are {self.n_bodies})")
        return np.arange(self._body_start[i], self._body_start[i] + self._body_len[i])

    def body_poses(self) -> np.ndarray:
        """Poses ``(B, 3)`` ``[x, y, θ]`` of the bodies' reference points: µm, µm, rad (θ not
        wrapped; a copy)."""
        return self._body_pose.copy()

    def set_body_pose(self, i: int, x: float, y: float, theta: float) -> None:
        """Move body ``i``'s reference point to ``(x, y)`` µm with its frame at ``theta`` rad
        (members follow), e.g. to place a scene."""
        if not 0 <= i < self.n_bodies:
            raise IndexError(f"no body {i!r} (there are {self.n_bodies})")
        pose = (float(x), float(y), float(theta))
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f"body pose must be finite; got {pose!r}")
        self._body_pose[i] = pose  # in place: the kernel's arguments hold this array
        self._place_body(i)
        self._nl_valid[0] = 0

    @property
    def positions(self) -> np.ndarray:
        """Current centres ``(N, 2)``, µm (a copy)."""
        return self._pos.copy()

    def set_positions(self, positions_um) -> None:
        """Overwrite every particle centre (``(N, 2)`` µm), e.g. to place a scene.

        A rigid body's members must be given in a rigid placement of the body (within
        :data:`RIGID_FIT_TOL_UM`): the body takes the pose that fits them best (its θ the
        nearest to the current one), and its members are put exactly there.
        """
        p = np.asarray(positions_um, float)
        if p.shape != self._pos.shape or not np.all(np.isfinite(p)):
            raise ValueError(f"positions_um must be finite with shape {self._pos.shape}; got {p.shape}")
        poses = [self._fit_pose(b, p) for b in range(self.n_bodies)]
        self._pos = p.copy()
        for b, pose in enumerate(poses):
            self._body_pose[b] = pose
            self._place_body(b)
        self._nl_valid[0] = 0

    def _fit_pose(self, b: int, p: np.ndarray) -> np.ndarray:
        """Least-squares rigid pose ``[x, y, θ]`` of body ``b`` from member positions in ``p``."""
        idx = self.body_members(b)
        o, q = self._offsets[idx], p[idx]
        theta = self._body_pose[b, 2]
        if len(idx) > 1:
            oc, qc = o - o.mean(axis=0), q - q.mean(axis=0)
            phi = math.atan2(float(np.sum(oc[:, 0] * qc[:, 1] - oc[:, 1] * qc[:, 0])), float(np.sum(oc * qc)))
            theta = phi + 2.0 * math.pi * round((theta - phi) / (2.0 * math.pi))
        c, s = math.cos(theta), math.sin(theta)
        rotated = np.column_stack([c * o[:, 0] - s * o[:, 1], s * o[:, 0] + c * o[:, 1]])
        xy = (q - rotated).mean(axis=0)
        err = float(np.max(np.hypot(*(xy + rotated - q).T)))
        if err > RIGID_FIT_TOL_UM:
            raise ValueError(f"positions_um moves the members of body {b} apart: the best rigid placement misses one "
                             f"by {err:.3g} µm (> {RIGID_FIT_TOL_UM:g} µm); place bodies with set_body_pose")
        return np.array([xy[0], xy[1], theta])

    @property
    def radii(self) -> np.ndarray:
        """Radii ``(N,)``, µm."""
        return self._radii.copy()

    @property
    def kinds(self) -> tuple[str, ...]:
        """Kind of each particle."""
        return tuple(self._kinds)

    @property
    def drag_pn_s_um(self) -> np.ndarray:
        """Wall-corrected drag of each particle ``(N,)``, pN·s/µm (for a body's member, that of
        the member alone at the body's gap; the body moves with its friction matrix)."""
        return self._drag.copy()

    @property
    def n_particles(self) -> int:
        """Number of particles."""
        return len(self._radii)

    # -- clock ---------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time, s (an integer number of steps)."""
        return self._steps * self.dt_s

    @property
    def steps(self) -> int:
        """Steps taken so far."""
        return self._steps

    # -- traps ---------------------------------------------------------------------------------
    def set_traps(self, positions_um, powers_w) -> None:
        """Set every trap: ``(k, 2)`` positions (µm) and ``(k,)`` powers at the sample (W).

        Raises
        ------
        ValueError
            For wrong shapes, non-finite values, negative powers, or a trap too stiff for the
            time step (``dt ≤ τ/20``; the message gives the largest power allowed).
        """
        self.set_checked_traps(*trap_arrays(positions_um, powers_w))

    def set_checked_traps(self, pos: np.ndarray, pw: np.ndarray) -> None:
        """:meth:`set_traps` of arrays already checked by :func:`~cellgrip.validation.trap_arrays`
        (float ``(k, 2)`` and ``(k,)``, finite, powers ≥ 0); the time-step check still applies.
        For trusted callers (the simulated rig, which checked the command)."""
        if len(pw):
            p_max = max(pw.tolist())  # (finite: checked by trap_arrays)
            if self._stiffness_at[0] != p_max:  # the same powers tick after tick: one look-up
                self._stiffness_at = (p_max, self.params.trap_stiffness_pn_um(p_max))
            k_max = self._stiffness_at[1]
            if k_max > self._max_stiffness_pn_um * (1 + 1e-9):
                allowed = float(pw.max()) * self._max_stiffness_pn_um / k_max
                raise ValueError(
                    f"trap power {pw.max():g} W at the sample gives k = {k_max:.3g} pN/µm, too stiff for "
                    f"dt_s={self.dt_s:g} s (dt ≤ τ/20); powers_w must be ≤ {allowed:.3g} W or lower dt_s"
                )
        self._traps = np.ascontiguousarray(pos)
        self._trap_powers = pw.copy()
        self._trap_scale = pw * self._force_per_w_pn
        if len(self._tpairs) < max(self.n_particles * len(pw), 1):
            self._nl_alloc(self.n_particles, len(pw))
        self._nl_valid[0] = 0
        self._kernel_args = None

    @property
    def traps(self) -> tuple[np.ndarray, np.ndarray]:
        """Current trap positions ``(k, 2)`` µm and powers at the sample ``(k,)`` W (copies)."""
        return self._traps.copy(), self._trap_powers.copy()

    @property
    def force_table(self) -> tuple[np.ndarray, float, float]:
        """What the kernel uses for trap forces: the ``(2, M)`` table of ``Q(u)/u`` (rows in
        :data:`PARTICLE_KINDS` order) on a grid uniform in ``s = u²``, its spacing in ``s``, and
        the cut-off offset ``u_max`` (trap radii). Read-only copies; for reference models."""
        return self._tables.copy(), self._ds, self._u_max

    @property
    def flow_um_s(self) -> np.ndarray:
        """Uniform flow drifting every particle ``(2,)``, µm/s (a copy)."""
        return np.array(self._flow, dtype=float)

    # -- dynamics ------------------------------------------------------------------------------
    def _advance(self, n_steps: int, record_every: int, out: np.ndarray | None, out_start: int = 0,
                 out_theta: np.ndarray | None = None) -> int:
        if n_steps <= 0:
            return 0
        if out is None:
            if self._no_record.shape[1] != max(self.n_particles, 1):
                self._no_record = np.zeros((1, max(self.n_particles, 1), 2))
            out = self._no_record  # the kernel writes nothing with record_every = 0
            record_every = 0
        world, lists = self._kernel_args if self._kernel_args is not None else self._make_kernel_args()
        if not self._bodies:
            n_rec = _kernel.advance(self._pos, int(n_steps), self.dt_s, *world, _kernel.NOISE_KINDS[self.noise],
                                    int(record_every), out, int(out_start), self.skin_um, *lists,
                                    int(self.free_block_steps), self._tconst)
        else:
            if out_theta is None:
                if self._no_record_theta.shape[1] != self.n_bodies:
                    self._no_record_theta = np.zeros((1, self.n_bodies))
                out_theta = self._no_record_theta
            n_rec = _rigid.advance_rigid(
                self._pos, int(n_steps), self.dt_s, *world, _kernel.NOISE_KINDS[self.noise], int(record_every), out,
                int(out_start), self.skin_um, *lists, self._tconst, self._body_of, self._offsets, self._body_start,
                self._body_len, self._body_pose, self._body_mob, self._body_chol,
                math.sqrt(2.0 * self.params.kt_pn_um * self.dt_s), self._body_drift, out_theta)
        self._steps += int(n_steps)
        return n_rec

    def _make_kernel_args(self) -> tuple[tuple, tuple]:
        """The kernel's arguments that stay while no particle or trap is added and no trap changes:
        ``(mobility … rng)`` and the neighbour-list storage ``(pairs … isolated)`` (cached until then)."""
        if self._mobility is None:
            self._mobility = self._particle_constants()
        mob, amp, inv_r = self._mobility
        world = (mob, amp, self._radii, inv_r, self._kind_codes, self._traps, self._trap_scale, self._tables,
                 self._ds, self._u_max, self.params.contact_stiffness_pn_um, self._walls, self._has_walls,
                 self._flow, self._rng)
        lists = (self._pairs, self._tpairs, self._near_wall, self._ref, self._nl_counts, self._nl_valid,
                 self._active, self._isolated)
        self._kernel_args = (world, lists)
        return self._kernel_args

    def _particle_constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mobility 1/γ (µm/(pN·s)), noise amplitude √(2kT·dt/γ) (µm) and 1/radius (1/µm) of
        every particle (cached until a particle is added)."""
        if not len(self._drag):
            return np.zeros(0), np.zeros(0), np.zeros(0)
        mob = 1.0 / self._drag
        return mob, np.sqrt(2.0 * self.params.kt_pn_um * self.dt_s * mob), 1.0 / self._radii

    def steps_for(self, duration_s: float) -> int:
        """Number of steps closest to ``duration_s``."""
        return int(round(duration_s / self.dt_s))

    def advance_to(self, t_s: float, record_at_s: float | None = None) -> np.ndarray | None:
        """Advance without recording to the first step at or after ``t_s`` (s).

        With ``record_at_s`` (s, not after ``t_s``), return the positions ``(N, 2)`` µm at the
        first step at or after it: bit for bit what ``advance_to(record_at_s)``, ``positions``,
        ``advance_to(t_s)`` give, in one kernel call (the call boundary and the record are both
        points where the kernel settles its free-diffusion blocks).
        """
        n = int(math.ceil(t_s / self.dt_s - 1e-9)) - self._steps
        if record_at_s is None:
            self._advance(n, 0, None)
            return None
        n_first = int(math.ceil(record_at_s / self.dt_s - 1e-9)) - self._steps
        if n_first > max(n, 0):
            raise ValueError(f"record_at_s must not be after t_s={t_s!r} s; got {record_at_s!r}")
        if n_first <= 0:
            snapshot = self.positions
            self._advance(n, 0, None)
            return snapshot
        out = np.empty((1, self.n_particles, 2))
        self._advance(n, n_first, out)
        return out[0]

    def run(self, duration_s: float, record_every_s: float | None = None) -> Trajectory:
        """Advance by ``duration_s`` seconds and return the recorded trajectory.

        Parameters
        ----------
        duration_s
            Simulated time to advance, s (rounded to whole steps).
        record_every_s
            Recording interval, s (rounded to whole steps, at least one); ``None`` records every
            step. Row 0 of the result is the state at the start.

        Notes
        -----
        Same seed and the same sequence of calls give an identical trajectory. Splitting one run
        into several calls gives a statistically identical but not bit-identical one (isolated
        particles take their exact free-diffusion block at the end of each call).
        """
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s must be a finite number ≥ 0 s; got {duration_s!r}")
        n = self.steps_for(duration_s)
        every = 1 if record_every_s is None else max(1, int(round(record_every_s / self.dt_s)))
        n_rec = n // every
        if (n_rec + 1) * self.n_particles * 2 > MAX_RECORD_FLOATS:
            raise ValueError(
                f"run({duration_s:g} s) would record {n_rec + 1} frames of {self.n_particles} particles "
                f"(> {MAX_RECORD_FLOATS:.0e} numbers); pass a larger record_every_s"
            )
        out = np.zeros((n_rec + 1, self.n_particles, 2))
        out[0] = self._pos
        theta = None
        if self._bodies:
            theta = np.zeros((n_rec + 1, self.n_bodies))
            theta[0] = self._body_pose[:, 2]
        t0 = self._steps
        self._advance(n, every, out, 1, theta)
        t = (t0 + every * np.arange(n_rec + 1)) * self.dt_s
        return Trajectory(t=t, positions=out, radii=self._radii.copy(), kinds=tuple(self._kinds), orientations=theta)

    # -- diagnostics ---------------------------------------------------------------------------
    def max_overlap_um(self) -> float:
        """Largest overlap between any two discs now, µm (0 if none); members of one rigid body
        (which overlap by design) are not compared with each other."""
        p, r = self._pos, self._radii
        if len(r) < 2:
            return 0.0
        d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        ov = r[:, None] + r[None, :] - d
        np.fill_diagonal(ov, -np.inf)
        if self._bodies:
            b = self._body_of
            ov[(b[:, None] == b[None, :]) & (b[:, None] >= 0)] = -np.inf
        return float(max(ov.max(), 0.0))
