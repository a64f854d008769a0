"""The ``mpc`` controller: model-predictive translation inside the Section V maneuver logic.

:class:`MPCController` keeps the rules controller's maneuver logic (waypoint test, retain,
G2/G3 rotations in place — rotation is a maneuver, so the QP's heading is fixed and its sparsity
too — hold) and replaces its translation by a receding-horizon QP (:mod:`cellgrip.control.mpc_qp`)
over the identified model of :mod:`cellgrip.control.mpc_model`: the formation tracks a reference
that moves along the remaining waypoints at the scenario speed, keeps the cell at its place in
the formation, moves smoothly, stays within the rig's safe jump, the escape-limited speed, the
field of view and clear of the obstacle estimates. Such ticks are labelled ``track``.

``mode="min_dose"`` makes the total laser power a decision variable with the laser energy
``Σ P·Δt`` in the cost and ``|u| ≤ (a + b·P)·Δt`` as the speed bound (the identified hold speed,
:func:`~cellgrip.control.mpc_model.hold_speed_line`), between a floor and the budget; non-QP
ticks use the lowest power whose bound covers their largest trap jump. The floor is
``min_power_fraction`` of the budget, or the power the bound needs at the scenario speed if
that is more: the QP settles at its floor, and creeping below the scenario speed saves no
energy per distance (docs/mpc.md §3).

A solve that fails, is infeasible or exceeds ``solve_budget_ms`` falls back to the rules step for
that tick (counted in :attr:`MPCController.fallbacks`); a solver failure never ends an episode.
The last solution's predicted cell path and formation states are :attr:`MPCController.prediction`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from ..options import option
from .context import ControllerContext
from .mpc_model import FITTED_LAG_PHI, gains_for, hold_speed_line
from .mpc_qp import N_HALF_PLANES, RELAXED_UM, ClarabelMPC, CvxpyMPC, QPData, QPSpec, QPWeights, half_plane_normals
from .rules import RulesController, RulesSettings

TRACK = "track"
"""Maneuver label of a tick whose move the QP chose."""

RETAIN_THRESHOLD_UM = 1.25
"""Default bead-deviation threshold (the rules' ``l_th_um``) above which the mpc controller retains, µm."""


@dataclass(frozen=True)
class MPCSettings(RulesSettings):
    """Options of the ``mpc`` controller: the rules controller's (its maneuver logic) and the QP's."""

    component = "controller mpc"
    l_th_um: float = option(RETAIN_THRESHOLD_UM, "bead deviation above which the formation retains (the QP keeps "
                            "the cell at its place; retain is a backstop), µm", gt=0)
    mode: str = option("track", "track: fixed power; min_dose: power is a variable, laser energy in the cost",
                       choices=("track", "min_dose"))
    horizon: int = option(10, "prediction horizon N, SLM ticks", kind=int, ge=2, le=40)
    solver: str = option("clarabel", "clarabel: matrices built once (fast path); cvxpy: the cvxpy specification",
                         choices=("clarabel", "cvxpy"))
    solve_budget_ms: float = option(30.0, "a solve taking more CPU time than this falls back to the rules step, ms", gt=0)
    speed_factor: float = option(1.0, "reference speed along the path, in units of the scenario speed", gt=0, le=5)
    w_track: float = option(1.0, "weight of the cell's distance from the reference, per µm²", ge=0)
    w_dev: float = option(2.0, "weight of the cell's offset from its place in the formation, per µm²", ge=0)
    w_smooth: float = option(4.0, "weight of the change of displacement between ticks, per µm²", ge=0)
    w_slack: float = option(20.0, "L1 weight of the Table I shape slack, per µm", ge=0)
    w_energy: float = option(0.1, "min_dose: weight of the laser energy, per (budget W · tick)", ge=0)
    shape_tol_um: float = option(0.75, "soft bound on the cell's offset from its place in the formation, µm", gt=0)
    clearance_um: float = option(0.1, "gap the obstacle half-planes keep (never more than the present gap), µm", ge=0)
    min_power_fraction: float = option(0.3, "min_dose: lowest total power, as a fraction of the budget (never below "
                                "the power the escape bound needs at the scenario speed)", gt=0, le=1)
    max_lead_um: float = option(1.0, "largest lead of the reference over the cell that progress lost builds up, µm", ge=0)
    drift_gain: float = option(0.1, "gain of the per-tick drift estimate from the one-tick prediction error", ge=0, le=1)


class MPCController(RulesController):
    """Model-predictive formation controller (see the module docstring).

    Parameters
    ----------
    context
        The :class:`~cellgrip.control.context.ControllerContext`.
    options
        :class:`MPCSettings` fields, and the rules controller's own options.
    """

    name = "mpc"
    Settings = MPCSettings

    def __init__(self, context: ControllerContext, settings: MPCSettings | None = None, **options):
        if settings is not None and options:
            raise OptionError("MPCController takes its options either as settings or as keywords, not both")
        settings = settings if settings is not None else MPCSettings.from_mapping(options)
        f = context.formation
        if f.oriented or f.heading_deg:
            # its push-response gains (cellgrip/data/mpc_model.json) were identified for Table I's
            # patterns around a round cell; a non-round cell or a turned pattern has none
            what = f"a {f.cell.describe()}" if f.oriented else f"a pattern turned {f.heading_deg:g}°"
            raise OptionError(f"controller mpc: no push-response model identified for {f.kind} with {what}; "
                              "use the rules controller")
        super().__init__(context, settings=settings)  # an MPCSettings is a RulesSettings: the maneuver logic reads its fields
        st = self.settings
        self._min_dose = st.mode == "min_dose"
        self._level = "low" if self._min_dose else "table2"
        self._phi = FITTED_LAG_PHI.get(f.kind, {}).get(self._level, 0.5)
        budget = min(context.power_w, context.limits.max_total_power_w)
        self._budget_w = budget
        line = hold_speed_line(f.kind)  # identified escape bound v ≤ a + b·P, µm/s
        self._hold = line if line is not None else (0.0, context.escape_speed_um_s() / context.power_w)
        self._p_min_w = st.min_power_fraction * budget if self._min_dose else budget
        if self._min_dose:  # never below the power the escape bound needs at the scenario speed
            self._p_min_w = self._power_for_speed(context.speed_um_s * st.speed_factor)
        weights = QPWeights(track=st.w_track, dev=st.w_dev, smooth=st.w_smooth, slack=st.w_slack,
                            energy=st.w_energy / (budget * context.tick_s) if self._min_dose else 0.0)
        a_dt, b_dt = self._hold[0] * context.tick_s, self._hold[1] * context.tick_s
        spec = QPSpec(horizon=st.horizon, min_dose=self._min_dose, alpha_dt_um_w=b_dt, escape0_um=a_dt, tick_s=context.tick_s,
                      weights=weights, step_rows=not (self._min_dose and a_dt + b_dt * budget <= context.safe_step_um))
        # the budget is checked on the solve's CPU time (on a shared machine the wall clock also
        # counts waiting); the solver's own wall-clock limit is a hard stop at 5x the budget
        self._qp = (ClarabelMPC(spec, time_limit_s=5e-3 * st.solve_budget_ms) if st.solver == "clarabel"
                    else CvxpyMPC(spec))
        self._normals = half_plane_normals()
        self._footprint = f.footprint()
        self.fallbacks = 0
        self.fallback_status: dict[str, int] = {}
        self.solves = 0
        self.solve_ms: list[float] = []
        self.solve_cpu_ms: list[float] = []
        self.prediction: dict | None = None
        self._u_prev = np.zeros(2)
        self._drift = np.zeros(2)
        self._expect: np.ndarray | None = None  # the model's one-tick cell prediction
        self._power_total = budget
        self._lead = 0.0
        self._last_track_cell: np.ndarray | None = None
        self.last_solution = None
        self.last_data: QPData | None = None
        self.recorded: list[QPData] | None = None  # set to [] to keep every solved tick's QPData

    # -- the verb ---------------------------------------------------------------------------------
    def reset(self, waypoints, state) -> None:
        super().reset(waypoints, state)
        self._u_prev = np.zeros(2)
        self._drift = np.zeros(2)
        self._expect = None
        self.prediction = None
        self._lead, self._last_track_cell = 0.0, None

    def hold_at(self, state) -> None:
        super().hold_at(state)
        self._u_prev = np.zeros(2)  # the formation did not move this tick
        self._expect = None

    def step(self, estimate, t_s: float):
        """One tick: the rules' maneuver logic with the QP's translation (see the module docstring)."""
        cell = np.asarray(estimate.cell, float)
        if self._expect is not None:  # offset-free tracking: learn the model's one-tick error
            self._drift = np.clip(self._drift + self.settings.drift_gain * (cell - self._expect), -0.2, 0.2)
        self._expect = None
        self._estimate = estimate
        before = self._x.copy()
        self._tracked = False
        cmd = super().step(estimate, t_s)
        if not self._tracked:
            self._u_prev = np.zeros(2)
            self._lead, self._last_track_cell = 0.0, None
            self.prediction = None
            if self._min_dose:
                self._power_total = self._power_for_jump(cmd.positions_um, before)
        powers = np.full(self.formation.n, self._power_total / self.formation.n)
        pred = self.prediction["cell_um"].copy() if self.prediction is not None else None
        return dataclasses.replace(cmd, powers_w=powers, maneuver=TRACK if self._tracked else cmd.maneuver,
                                   prediction_um=pred)

    def _power_for_jump(self, traps: np.ndarray, before: np.ndarray) -> float:
        """Lowest total power whose speed bound covers the largest trap jump of this tick, W."""
        old = self.formation.beads(*before)
        jump = float(np.hypot(*(traps - old).T).max()) if len(traps) else 0.0
        return self._power_for_speed(jump / self.context.tick_s)

    def _power_for_speed(self, speed_um_s: float) -> float:
        """Lowest total power whose identified escape bound ``a + b·P`` covers ``speed_um_s``,
        within the floor and the budget, W."""
        a, b = self._hold
        need = (speed_um_s - a) / b if b > 0 else (self._p_min_w if speed_um_s <= a else self._budget_w)
        return float(min(max(need, self._p_min_w), self._budget_w))

    # -- translation by the QP ------------------------------------------------------------------------
    def _translate_towards(self, cell: np.ndarray, wp: np.ndarray) -> str:
        data, psi = self._qp_data(cell)
        sol = self._qp.solve(data)
        self.solves += 1
        self.solve_ms.append(sol.solve_ms)
        self.solve_cpu_ms.append(sol.solve_cpu_ms)
        if not sol.ok or sol.solve_cpu_ms > self.settings.solve_budget_ms:
            self.fallbacks += 1
            self.fallback_status[sol.status] = self.fallback_status.get(sol.status, 0) + 1
            self.prediction = None
            return super()._translate_towards(cell, wp)
        u0 = sol.u[0]
        n = float(math.hypot(u0[0], u0[1]))
        cap = self.context.safe_step_um
        if n > cap:  # solver tolerance only
            u0 = u0 * (cap / n)
        self._x[:2] += u0
        self._u_prev = u0.copy()
        if self._min_dose:
            self._power_total = float(np.clip(sol.p[0], self._p_min_w, self._budget_w))
        g = gains_for(self.formation, psi, float(self._x[2]), self._level)
        self._expect = sol.x[1] + sol.d[1]  # the model's next cell
        self.prediction = {"cell_um": sol.cell.copy(), "state_um": sol.x.copy(), "u_um": sol.u.copy(),
                           "power_w": None if sol.p is None else sol.p.copy(), "gains": g}
        self.last_solution, self.last_data = sol, data
        if self.recorded is not None:
            self.recorded.append(data)
        self._tracked = True
        self._last_track_cell = cell.copy()
        return "translate"

    def _reference(self, cell: np.ndarray) -> tuple[np.ndarray, float]:
        """Reference cell positions for ticks 1…N and the push direction (world angle, rad)."""
        n = self.settings.horizon
        w = self._waypoints
        pts = [cell]
        for p in range(self._p, len(w)):
            if p > self._p and self._turns and abs(w[p, 2] - w[p - 1, 2]) > 1e-9:
                break  # a G2/G3 rotates there: the reference stops at its position
            if p > self._p and math.hypot(*(w[p, :2] - w[p - 1, :2])) <= 1e-9:
                break
            pts.append(w[p, :2])
        pts = np.asarray(pts)
        seg = np.diff(pts, axis=0)
        lens = np.hypot(seg[:, 0], seg[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(lens)])
        step = self.context.speed_um_s * self.settings.speed_factor * self.context.tick_s
        # integral action on progress: the reference leads the cell by what it fell behind
        if self._last_track_cell is not None and len(lens) and lens[0] > 1e-9:
            progress = float((cell - self._last_track_cell) @ (seg[0] / lens[0]))
            self._lead = float(np.clip(self._lead + step - progress, 0.0, self.settings.max_lead_um))
        s = np.minimum(self._lead + step * np.arange(1, n + 1), cum[-1])
        ref = np.column_stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])])
        if self._turns:
            psi = float(self._x[2])
        else:
            first = np.flatnonzero(lens > 1e-6)
            psi = float(math.atan2(seg[first[0], 1], seg[first[0], 0])) if len(first) else getattr(self, "_psi", 0.0)
        self._psi = psi
        return ref, psi

    def _qp_data(self, cell: np.ndarray) -> tuple[QPData, float]:
        est, f, ctx = self._estimate, self.formation, self.context
        ref, psi = self._reference(cell)
        theta = float(self._x[2])
        g = gains_for(f, psi, theta, self._level)
        G, H, w = g.matrices(psi)
        x0 = self._x[:2].copy()
        nominal = f.beads(x0[0], x0[1], theta)
        beads = np.asarray(est.beads, float)
        e0 = (beads.mean(axis=0) - nominal.mean(axis=0)) if len(beads) == len(nominal) else np.zeros(2)
        d0 = cell - x0
        lo, hi = self._box(x0, theta)
        lb = self._half_planes(x0, theta, np.asarray(getattr(est, "obstacles", np.zeros((0, 3))), float),
                               x0 + (ref - cell))
        speed = None if self._min_dose else (self._hold[0] + self._hold[1] * self._budget_w) * ctx.tick_s
        data = QPData(x0=x0, e0=e0, d0=d0, u_prev=self._u_prev.copy(), ref=ref, G=G, H=H, w=w + self._drift, phi=self._phi,
                      step_um=ctx.safe_step_um, speed_um=speed, lo=lo, hi=hi, lb=lb, shape_tol_um=self.settings.shape_tol_um,
                      p_min_w=self._p_min_w, p_max_w=self._budget_w)
        return data, psi

    def _box(self, x0: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Box on the formation state from the field of view (trap centres) and the walls (discs)."""
        f, ctx = self.formation, self.context
        off = f.beads(0.0, 0.0, theta)
        fx0, fy0, fx1, fy1 = ctx.limits.field_of_view_um
        lo = np.array([fx0, fy0]) - off.min(axis=0)
        hi = np.array([fx1, fy1]) - off.max(axis=0)
        wx0, wy0, wx1, wy1 = ctx.workspace
        r = f.bead_radius
        lo = np.maximum(lo, np.array([wx0, wy0]) + np.maximum((r - off).max(axis=0), f.cell_radius))
        hi = np.minimum(hi, np.array([wx1, wy1]) - np.maximum((off + r).max(axis=0), f.cell_radius))
        return np.minimum(lo, x0), np.maximum(hi, x0)

    def _half_planes(self, x0: np.ndarray, theta: float, obstacles: np.ndarray,
                     path_um: np.ndarray | None = None) -> np.ndarray:
        """Bounds ``lb_j`` of the half-planes ``n_j·X ≥ lb_j`` keeping the footprint off the obstacles.

        ``path_um`` ``(N, 2)``: the formation states the reference asks for (the reference cell
        positions shifted by the present cell offset). A row never asks for more than the present
        gap, nor for more than the reference itself keeps: the episode's plan decides how close
        the path passes an obstacle (it pushes free obstacles aside when diffusion closed the
        way, docs/mpc.md), and the rows keep the QP's own deviations from it off the obstacles.
        """
        lb = np.full(N_HALF_PLANES, -RELAXED_UM)
        if len(obstacles) == 0:
            return lb
        discs = self._footprint.discs
        c, s = math.cos(theta), math.sin(theta)
        cen = discs[:, :2] @ np.array([[c, s], [-s, c]])
        reach = 3.0 + self.settings.horizon * self.context.safe_step_um
        for ox, oy, r in obstacles:
            rel = x0 - np.array([ox, oy])
            dist = float(math.hypot(rel[0], rel[1]))
            if dist - r - self._reach - self.formation.bead_radius > reach or dist <= 1e-9:
                continue
            j = int(round(math.atan2(rel[1], rel[0]) / (2 * math.pi / N_HALF_PLANES))) % N_HALF_PLANES
            n = self._normals[j]
            support = float(np.max(-cen @ n + discs[:, 2]))  # footprint's extent towards the obstacle
            need = float(n @ np.array([ox, oy])) + r + self.settings.clearance_um + support
            now = float(n @ x0)
            if path_um is not None and len(path_um):
                now = min(now, float(np.min(path_um @ n)))
            lb[j] = max(lb[j], min(need, now))  # never more than today's gap: always feasible
        return lb


__all__ = ["MPCController", "MPCSettings", "RETAIN_THRESHOLD_UM", "TRACK"]
