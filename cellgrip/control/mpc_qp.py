"""The MPC's quadratic program, twice: in cvxpy (the readable specification and test oracle) and
as matrices built once for ``clarabel`` (the fast path the controller runs).

Decision variables over a horizon of N SLM ticks (µm, W): states ``X_k, E_k, D_k`` for
k = 0…N (formation state, bead lag, cell offset of :mod:`cellgrip.control.mpc_model`, with
``k = 0`` pinned to the estimate), displacements ``U_k`` and shape slacks ``S_k ≥ 0`` for
k = 0…N−1 / 1…N, and in the minimum-dose mode the total laser power ``P_k``.

Constraints (every tick of the horizon; the numbers of rows are fixed):

* the model: ``X⁺ = X + U``, ``E⁺ = φ(E − U)``,
  ``D⁺ = D + G(U + E⁺ − E) + H(E − D) + w − U``;
* the rig's safe jump, as an inscribed octagon: ``|m_j·U_k| ≤ cos(π/8)·step`` for 4 directions
  (left out in the min-dose mode when the escape bound at the largest power is tighter);
* the escape-limited speed, ``|m_j·U_k| ≤ (a + b·P_k)·Δt`` (min-dose; the identified hold
  speed, affine in the power, as a circumscribed octagon; with a fixed power it folds into the
  step rows);
* the field of view and the walls as a box on ``X_k``; obstacle clearance as half-planes
  ``n_j·X_k ≥ lb_j`` along :data:`N_HALF_PLANES` fixed directions (unused rows relaxed);
* the Table I shape, soft: ``|D_k − E_k| ≤ tol + S_k`` per axis (L1 cost on ``S``);
* power ``P_min ≤ P_k ≤ P_max``.

Cost: ``q_track·Σ‖X_k + D_k − r_k‖²`` (progress along the reference) ``+ q_dev·Σ‖D_k − E_k‖²``
(cell off its place) ``+ q_smooth·Σ‖U_k − U_{k−1}‖²`` ``+ q_slack·ΣS`` ``+ q_energy·ΣP_k·Δt``.

The G and H blocks depend on the push direction (a formation's heading for G2/G3), which only
rotation maneuvers or a new path segment change; the fast path keeps the sparsity fixed and
overwrites matrix values only then, the vectors every tick.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

N_HALF_PLANES = 8
"""Fixed obstacle half-plane directions (every 45°)."""

RELAXED_UM = 1.0e4
"""Right-hand side of an unused (relaxed) inequality row, µm."""

_OCT = np.array([[1.0, 0.0], [math.sqrt(0.5), math.sqrt(0.5)], [0.0, 1.0], [-math.sqrt(0.5), math.sqrt(0.5)]])
_COS8 = math.cos(math.pi / 8.0)


def half_plane_normals(count: int | None = None) -> np.ndarray:
    """Unit normals ``(count, 2)`` of the fixed half-plane directions (default :data:`N_HALF_PLANES`)."""
    count = N_HALF_PLANES if count is None else count
    a = np.arange(count) * 2.0 * math.pi / count
    return np.column_stack([np.cos(a), np.sin(a)])


@dataclass(frozen=True)
class QPWeights:
    """Cost weights of the MPC (see the module docstring); dimensionless per µm², µm or W·s."""

    track: float = 1.0
    dev: float = 2.0
    smooth: float = 4.0
    slack: float = 20.0
    energy: float = 0.0


@dataclass
class QPData:
    """Everything that changes from tick to tick (vectors), plus the direction-dependent blocks.

    Attributes
    ----------
    x0, e0, d0
        ``(2,)`` estimated formation state, bead lag and cell offset, µm.
    u_prev
        ``(2,)`` the previous tick's displacement, µm.
    ref
        ``(N, 2)`` reference cell positions for ticks 1…N, µm.
    G, H
        ``(2, 2)`` contact-coupling and relaxation matrices (world frame).
    w
        ``(2,)`` drift per tick, µm.
    phi
        Bead lag factor per tick.
    step_um
        The rig's safe jump per tick, µm (kept by the octagon inscribed in its disc).
    speed_um
        Escape bound per tick at a fixed power, µm (an octagon circumscribing its disc: the
        identified hold speeds are conservative, see docs/mpc.md); ``None``: no bound.
    lo, hi
        ``(2,)`` box on ``X_k`` (field of view and walls), µm.
    lb
        ``(N_HALF_PLANES,)`` half-plane bounds ``n_j·X_k ≥ lb_j``, µm (``-RELAXED_UM``: unused).
    shape_tol_um
        Tolerance of the soft shape constraint, µm.
    p_min_w, p_max_w
        Power bounds (minimum-dose mode), W.
    """

    x0: np.ndarray
    e0: np.ndarray
    d0: np.ndarray
    u_prev: np.ndarray
    ref: np.ndarray
    G: np.ndarray = field(default_factory=lambda: np.eye(2))
    H: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    w: np.ndarray = field(default_factory=lambda: np.zeros(2))
    phi: float = 0.5
    step_um: float = 0.8
    speed_um: float | None = None
    lo: np.ndarray = field(default_factory=lambda: np.full(2, -RELAXED_UM))
    hi: np.ndarray = field(default_factory=lambda: np.full(2, RELAXED_UM))
    lb: np.ndarray = field(default_factory=lambda: np.full(N_HALF_PLANES, -RELAXED_UM))
    shape_tol_um: float = 0.75
    p_min_w: float = 0.0
    p_max_w: float = 1.0


def _row_step(data: QPData) -> float:
    """Right-hand side of the step rows ``|m_j·U| ≤ ·``: the safe jump's inscribed octagon and,
    at a fixed power, the escape bound's circumscribed one, µm."""
    b = _COS8 * data.step_um
    return b if data.speed_um is None else min(b, data.speed_um)


def _shifted(data: QPData) -> QPData:
    """``data`` in coordinates centred on the formation state ``x0`` (µm-sized numbers).

    Both solvers solve in these coordinates: world positions of ~100 µm would make the linear
    cost terms ~10⁵ and the solver's relative gap tolerance too loose for the 1e-5 µm agreement.
    """
    x0 = np.asarray(data.x0, float)
    relaxed = np.asarray(data.lb) <= -RELAXED_UM + 1e-9
    lb = np.where(relaxed, -RELAXED_UM, np.asarray(data.lb, float) - half_plane_normals(len(data.lb)) @ x0)
    return dataclasses.replace(data, x0=np.zeros(2), ref=np.asarray(data.ref, float) - x0,
                               lo=np.maximum(np.asarray(data.lo, float) - x0, -RELAXED_UM),
                               hi=np.minimum(np.asarray(data.hi, float) - x0, RELAXED_UM), lb=lb)


@dataclass
class QPSolution:
    """A solved MPC problem: ``u`` ``(N, 2)``, ``x``, ``e``, ``d`` ``(N + 1, 2)``, ``p`` ``(N,)`` (or ``None``);
    ``solve_ms`` wall time, ``solve_cpu_ms`` CPU time of the calling thread (set-up and solve), ms."""

    ok: bool
    status: str
    u: np.ndarray
    x: np.ndarray
    e: np.ndarray
    d: np.ndarray
    p: np.ndarray | None
    solve_ms: float
    solve_cpu_ms: float = float("nan")

    @property
    def cell(self) -> np.ndarray:
        """Predicted cell positions ``(N + 1, 2)``, µm."""
        return self.x + self.d


@dataclass(frozen=True)
class QPSpec:
    """The fixed shape of the problem.

    Attributes
    ----------
    horizon
        N, ticks.
    min_dose
        Power is a decision variable with an energy cost.
    alpha_dt_um_w, escape0_um
        Escape bound per tick ``|u| ≤ escape0_um + alpha_dt_um_w·P`` (µm/W and µm; the identified
        hold speed ``a + b·P`` times Δt), min-dose mode.
    tick_s
        Δt, s.
    weights
        :class:`QPWeights`.
    step_rows
        Keep the safe-jump rows; a min-dose problem whose escape bound at the largest power is
        within the safe jump does not need them (80 rows fewer at N = 10).
    """

    horizon: int = 10
    min_dose: bool = False
    alpha_dt_um_w: float = 1.0
    escape0_um: float = 0.0
    tick_s: float = 1.0 / 15.0
    weights: QPWeights = field(default_factory=QPWeights)
    step_rows: bool = True


# -- cvxpy: the specification ----------------------------------------------------------------------
class CvxpyMPC:
    """The MPC problem written once in cvxpy with DPP parameters, solved with CLARABEL."""

    def __init__(self, spec: QPSpec):
        import cvxpy as cp

        self.spec = spec
        n, wt = spec.horizon, spec.weights
        self.X, self.E, self.D = (cp.Variable((n + 1, 2), name=nm) for nm in ("X", "E", "D"))
        self.U = cp.Variable((n, 2), name="U")
        self.S = cp.Variable((n, 2), name="S", nonneg=True)
        self.P = cp.Variable(n, name="P") if spec.min_dose else None
        par = {nm: cp.Parameter(2, name=nm) for nm in ("x0", "e0", "d0", "u_prev", "w", "lo", "hi")}
        par["ref"] = cp.Parameter((n, 2), name="ref")
        par["G"] = cp.Parameter((2, 2), name="G")
        par["H"] = cp.Parameter((2, 2), name="H")
        par["phi"] = cp.Parameter(name="phi")
        par["step"] = cp.Parameter(nonneg=True, name="step")
        par["lb"] = cp.Parameter(N_HALF_PLANES, name="lb")
        par["tol"] = cp.Parameter(nonneg=True, name="tol")
        par["pmin"] = cp.Parameter(name="pmin")
        par["pmax"] = cp.Parameter(name="pmax")
        self.par = par
        X, E, D, U, S = self.X, self.E, self.D, self.U, self.S
        cons = [X[0] == par["x0"], E[0] == par["e0"], D[0] == par["d0"]]
        nrm = half_plane_normals()
        cost = 0
        for k in range(n):
            cons += [X[k + 1] == X[k] + U[k],
                     E[k + 1] == par["phi"] * (E[k] - U[k]),
                     D[k + 1] == D[k] + par["G"] @ (U[k] + E[k + 1] - E[k]) + par["H"] @ (E[k] - D[k]) + par["w"] - U[k]]
            mu = _OCT @ U[k]
            if spec.step_rows:
                cons += [mu <= par["step"], -mu <= par["step"]]
            if self.P is not None:
                bound = spec.escape0_um + spec.alpha_dt_um_w * self.P[k]
                cons += [mu <= bound, -mu <= bound, self.P[k] >= par["pmin"], self.P[k] <= par["pmax"]]
                cost = cost + wt.energy * spec.tick_s * self.P[k]
            cons += [X[k + 1] >= par["lo"], X[k + 1] <= par["hi"], nrm @ X[k + 1] >= par["lb"]]
            cons += [D[k + 1] - E[k + 1] <= par["tol"] + S[k], E[k + 1] - D[k + 1] <= par["tol"] + S[k]]
            prev = par["u_prev"] if k == 0 else U[k - 1]
            cost = cost + wt.track * cp.sum_squares(X[k + 1] + D[k + 1] - par["ref"][k]) \
                + wt.dev * cp.sum_squares(D[k + 1] - E[k + 1]) + wt.smooth * cp.sum_squares(U[k] - prev) \
                + wt.slack * cp.sum(S[k])
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()

    def solve(self, data: QPData) -> QPSolution:
        """Solve for ``data``; a solver failure gives ``ok=False`` (never raises)."""
        import cvxpy as cp

        world_x0 = np.asarray(data.x0, float)
        data = _shifted(data)
        p = self.par
        vals = {"x0": data.x0, "e0": data.e0, "d0": data.d0, "u_prev": data.u_prev, "w": data.w, "lo": data.lo,
                "hi": data.hi, "ref": data.ref, "G": data.G, "H": data.H, "phi": data.phi, "step": _row_step(data),
                "lb": data.lb, "tol": data.shape_tol_um, "pmin": data.p_min_w, "pmax": data.p_max_w}
        for k, v in vals.items():
            p[k].value = np.asarray(v, float) if np.ndim(v) else float(v)
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            self.problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9)
            status = self.problem.status
        except cp.error.SolverError as exc:
            status = f"solver_error: {exc}"
        ms, cpu = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        ok = status in (cp.OPTIMAL,)
        n = self.spec.horizon
        if not ok:
            z = np.zeros((n + 1, 2))
            return QPSolution(False, str(status), np.zeros((n, 2)), z, z, z, None, ms, cpu)
        return QPSolution(True, str(status), self.U.value.copy(), self.X.value + world_x0, self.E.value.copy(),
                          self.D.value.copy(), None if self.P is None else self.P.value.copy(), ms, cpu)


# -- clarabel: the fast path ---------------------------------------------------------------------------
class _Rows:
    """Triplet builder of a sparse matrix with a fixed pattern; values can be refilled in place."""

    def __init__(self):
        self.r: list[int] = []
        self.c: list[int] = []
        self.tags: list[tuple] = []  # (kind, payload): ("const", v) or ("G"|"H"|..., (i, j), sign)
        self.n = 0

    def add(self, row: int, col: int, tag: tuple) -> None:
        self.r.append(row)
        self.c.append(col)
        self.tags.append(tag)


class ClarabelMPC:
    """The same problem as :class:`CvxpyMPC`, assembled once as clarabel matrices.

    Variable vector ``z = [X (2N+2), E (2N+2), D (2N+2), U (2N), S (2N), P (N, min-dose)]``.
    :meth:`solve` refills the direction-dependent values of ``A`` (G, H, φ) when they changed
    and the vectors ``q``, ``b`` every call; the sparsity pattern never changes.
    """

    def __init__(self, spec: QPSpec, time_limit_s: float | None = None):
        import scipy.sparse as sp

        self.spec = spec
        n = spec.horizon
        self.n = n
        s2 = 2 * (n + 1)
        self.ix, self.ie, self.id = 0, s2, 2 * s2
        self.iu = 3 * s2
        self.is_ = self.iu + 2 * n
        self.ip = self.is_ + 2 * n
        self.nz = self.ip + (n if spec.min_dose else 0)
        self._build_cost(sp)
        self._build_constraints(sp)
        self._time_limit_s = time_limit_s
        self._solver = None
        self._key = None

    # -- indices
    def _x(self, k, a):
        return self.ix + 2 * k + a

    def _e(self, k, a):
        return self.ie + 2 * k + a

    def _d(self, k, a):
        return self.id + 2 * k + a

    def _u(self, k, a):
        return self.iu + 2 * k + a

    def _s(self, k, a):
        return self.is_ + 2 * k + a

    def _build_cost(self, sp) -> None:
        n, wt = self.n, self.spec.weights
        P = np.zeros((self.nz, self.nz))
        self._q_lin = np.zeros(self.nz)
        for k in range(n):
            for a in range(2):
                xi, di, ei, ui = self._x(k + 1, a), self._d(k + 1, a), self._e(k + 1, a), self._u(k, a)
                for i, j in ((xi, xi), (di, di), (xi, di), (di, xi)):
                    P[i, j] += 2.0 * wt.track
                for i, j, s in ((di, di, 1), (ei, ei, 1), (di, ei, -1), (ei, di, -1)):
                    P[i, j] += 2.0 * wt.dev * s
                P[ui, ui] += 2.0 * wt.smooth
                if k > 0:
                    up = self._u(k - 1, a)
                    P[up, up] += 2.0 * wt.smooth
                    P[ui, up] -= 2.0 * wt.smooth
                    P[up, ui] -= 2.0 * wt.smooth
                self._q_lin[self._s(k, a)] = wt.slack
            if self.spec.min_dose:
                self._q_lin[self.ip + k] = wt.energy * self.spec.tick_s
        self.P = sp.triu(sp.csc_matrix(P)).tocsc()

    def _build_constraints(self, sp) -> None:
        """The constraint pattern (equalities, then inequalities ``b − A z ≥ 0``) and its cones."""
        import clarabel

        rows = _Rows()
        self.n_eq = self._equality_rows(rows)
        self.m = self._inequality_rows(rows, self.n_eq)
        self._rows = rows
        coo = sp.coo_matrix((np.arange(1, len(rows.r) + 1, dtype=float), (rows.r, rows.c)), shape=(self.m, self.nz))
        csc = coo.tocsc()
        csc.sort_indices()
        self._perm = csc.data.astype(int) - 1
        if len(set(zip(rows.r, rows.c))) != len(rows.r):
            raise AssertionError("duplicate entries in the MPC constraint pattern")
        self.A = csc
        self.cones = [clarabel.ZeroConeT(self.n_eq), clarabel.NonnegativeConeT(self.m - self.n_eq)]

    def _equality_rows(self, rows: "_Rows") -> int:
        """Initial state and model dynamics rows; returns the number of rows."""
        n = self.n
        row = 0
        for blk in (self._x, self._e, self._d):
            for a in range(2):
                rows.add(row, blk(0, a), ("c", 1.0))
                row += 1
        self._eq_x0 = 0
        for k in range(n):
            for a in range(2):  # X⁺ − X − U = 0
                rows.add(row, self._x(k + 1, a), ("c", 1.0))
                rows.add(row, self._x(k, a), ("c", -1.0))
                rows.add(row, self._u(k, a), ("c", -1.0))
                row += 1
            for a in range(2):  # E⁺ − φE + φU = 0
                rows.add(row, self._e(k + 1, a), ("c", 1.0))
                rows.add(row, self._e(k, a), ("phi", -1.0))
                rows.add(row, self._u(k, a), ("phi", 1.0))
                row += 1
            self._row_d = getattr(self, "_row_d", []) + [row]
            for a in range(2):  # D⁺ + (H − I)D + (G − H)E − G E⁺ + (I − G)U = w
                rows.add(row, self._d(k + 1, a), ("c", 1.0))
                for b in range(2):
                    eye = 1.0 if a == b else 0.0
                    rows.add(row, self._d(k, b), ("lin", (a, b), 0.0, 1.0, -eye))  # H − I
                    rows.add(row, self._e(k, b), ("lin", (a, b), 1.0, -1.0, 0.0))  # G − H
                    rows.add(row, self._e(k + 1, b), ("lin", (a, b), -1.0, 0.0, 0.0))  # −G
                    rows.add(row, self._u(k, b), ("lin", (a, b), -1.0, 0.0, eye))  # I − G
                row += 1
        return row

    def _inequality_rows(self, rows: "_Rows", row: int) -> int:
        """Step, escape, field-of-view, obstacle half-plane, shape-slack and power rows from ``row``;
        returns the row count after them."""
        n, spec = self.n, self.spec
        nrm = half_plane_normals()
        self._rows_step, self._rows_box, self._rows_hp, self._rows_shape, self._rows_escape = [], [], [], [], []
        for k in range(n):
            for sgn in (1.0, -1.0) if spec.step_rows else ():
                for m in _OCT:
                    for a in range(2):
                        if m[a] != 0.0:
                            rows.add(row, self._u(k, a), ("c", sgn * m[a]))
                    self._rows_step.append(row)
                    row += 1
            if spec.min_dose:
                for sgn in (1.0, -1.0):
                    for m in _OCT:
                        for a in range(2):
                            if m[a] != 0.0:
                                rows.add(row, self._u(k, a), ("c", sgn * m[a]))
                        rows.add(row, self.ip + k, ("c", -spec.alpha_dt_um_w))
                        self._rows_escape.append(row)
                        row += 1
            for sgn in (1.0, -1.0):  # X ≤ hi, −X ≤ −lo
                for a in range(2):
                    rows.add(row, self._x(k + 1, a), ("c", sgn))
                    self._rows_box.append((row, sgn, a))
                    row += 1
            for j in range(len(nrm)):  # −n·X ≤ −lb
                for a in range(2):
                    if abs(nrm[j, a]) > 1e-15:
                        rows.add(row, self._x(k + 1, a), ("c", -nrm[j, a]))
                self._rows_hp.append((row, j))
                row += 1
            for sgn in (1.0, -1.0):  # ±(D − E) − S ≤ tol
                for a in range(2):
                    rows.add(row, self._d(k + 1, a), ("c", sgn))
                    rows.add(row, self._e(k + 1, a), ("c", -sgn))
                    rows.add(row, self._s(k, a), ("c", -1.0))
                    self._rows_shape.append(row)
                    row += 1
            for a in range(2):  # −S ≤ 0
                rows.add(row, self._s(k, a), ("c", -1.0))
                row += 1
            if spec.min_dose:  # P ≤ pmax, −P ≤ −pmin
                self._rows_p = getattr(self, "_rows_p", []) + [row, row + 1]
                rows.add(row, self.ip + k, ("c", 1.0))
                rows.add(row + 1, self.ip + k, ("c", -1.0))
                row += 2
        return row

    def _a_values(self, G: np.ndarray, H: np.ndarray, phi: float) -> np.ndarray:
        vals = np.empty(len(self._rows.tags))
        for i, tag in enumerate(self._rows.tags):
            if tag[0] == "c":
                vals[i] = tag[1]
            elif tag[0] == "phi":
                vals[i] = tag[1] * phi
            else:
                (a, b), cg, ch, c1 = tag[1], tag[2], tag[3], tag[4]
                vals[i] = cg * G[a, b] + ch * H[a, b] + c1
        return vals[self._perm]

    def _vectors(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        n, wt = self.n, self.spec.weights
        q = self._q_lin.copy()
        for k in range(n):
            for a in range(2):
                r = data.ref[k, a]
                q[self._x(k + 1, a)] -= 2.0 * wt.track * r
                q[self._d(k + 1, a)] -= 2.0 * wt.track * r
        for a in range(2):
            q[self._u(0, a)] -= 2.0 * wt.smooth * data.u_prev[a]
        b = np.zeros(self.m)
        b[0:2], b[2:4], b[4:6] = data.x0, data.e0, data.d0
        for k, r0 in enumerate(self._row_d):
            b[r0:r0 + 2] = data.w
        b[self._rows_step] = _row_step(data)
        b[self._rows_escape] = self.spec.escape0_um
        for r, sgn, a in self._rows_box:
            b[r] = data.hi[a] if sgn > 0 else -data.lo[a]
        for r, j in self._rows_hp:
            b[r] = -data.lb[j]
        b[self._rows_shape] = data.shape_tol_um
        if self.spec.min_dose:
            rp = np.asarray(self._rows_p)
            b[rp[0::2]] = data.p_max_w
            b[rp[1::2]] = -data.p_min_w
        return q, b

    def _settings(self):
        import clarabel

        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.chordal_decomposition_enable = False
        s.max_threads = 1  # a 100-variable problem: threads only contend with the simulator
        s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-9
        if self._time_limit_s is not None:
            s.time_limit = float(self._time_limit_s)
        return s

    def solve(self, data: QPData) -> QPSolution:
        """Solve for ``data``; a solver failure gives ``ok=False`` (never raises)."""
        import clarabel

        t0, c0 = time.perf_counter(), time.thread_time()
        world_x0 = np.asarray(data.x0, float)
        data = _shifted(data)
        q, b = self._vectors(data)
        key = (tuple(np.round(np.asarray(data.G, float).ravel(), 12)), tuple(np.round(np.asarray(data.H, float).ravel(), 12)),
               round(float(data.phi), 12))
        try:
            if self._solver is None:
                self.A.data = self._a_values(data.G, data.H, data.phi)
                self._solver = clarabel.DefaultSolver(self.P, q, self.A, b, self.cones, self._settings())
            elif key != self._key:
                self.A.data = self._a_values(data.G, data.H, data.phi)
                self._solver.update(q=q, b=b, A=self.A)
            else:
                self._solver.update(q=q, b=b)
            self._key = key
            res = self._solver.solve()
            status = str(res.status)
        except Exception as exc:  # a solver failure never ends an episode  # noqa: BLE001
            self._solver = None
            status = f"solver_error: {exc}"
            res = None
        ms, cpu = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        n = self.n
        if res is None or status not in ("Solved", "AlmostSolved"):
            z = np.zeros((n + 1, 2))
            return QPSolution(False, status, np.zeros((n, 2)), z, z, z, None, ms, cpu)
        x = np.asarray(res.x)
        grab = lambda i0, rows: x[i0:i0 + 2 * rows].reshape(rows, 2).copy()  # noqa: E731
        p = x[self.ip:self.ip + n].copy() if self.spec.min_dose else None
        return QPSolution(True, status, grab(self.iu, n), grab(self.ix, n + 1) + world_x0, grab(self.ie, n + 1),
                          grab(self.id, n + 1), p, ms, cpu)

    @property
    def size(self) -> dict[str, int]:
        """Variables, equality rows, inequality rows and nonzeros of ``A``."""
        return {"variables": self.nz, "equalities": self.n_eq, "inequalities": self.m - self.n_eq, "nnz_A": int(self.A.nnz),
                "nnz_P": int(self.P.nnz)}


__all__ = ["ClarabelMPC", "CvxpyMPC", "N_HALF_PLANES", "QPData", "QPSolution", "QPSpec", "QPWeights", "RELAXED_UM",
           "half_plane_normals"]
