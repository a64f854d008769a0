"""Trajectory optimisation with CasADi and IPOPT: the ``trajopt`` planner.

A time-optimal transport trajectory, warm-started from the lattice A* path (or any waypoint
path), solved as one nonlinear programme by IPOPT.

Transcription
-------------
State ``(x, y, θ)`` at knots ``k = 0 … N``; controls ``(v_x, v_y, ω)`` piecewise constant.
Each step ``k`` has a *translate* phase of duration ``τ_k`` with velocity ``v_k`` and, for
G2/G3, a *rotate* phase of duration ``σ_k`` with rate ``ω_k``. The dynamics ``ẋ = v``,
``θ̇ = ω`` are integrated exactly over each phase (direct multiple shooting whose integrator
is exact), so the NLP carries the phase displacements ``v_k·τ_k`` and ``ω_k·σ_k``:

* G2/G3 push along their heading: ``p_{k+1} = p_k + v_max·τ_k·[cos θ_k, sin θ_k]`` (the
  heading constraint, built in; moving slower than ``v_max`` is never cheaper) and
  ``θ_{k+1} = θ_k + ω_max·(σ⁺_k − σ⁻_k)`` with ``σ_k = σ⁺_k + σ⁻_k`` (so ``|ω| ≤ ω_max``);
* G4/G6 keep their heading: ``p_{k+1} = p_k + Δp_k`` with ``|Δp_k| ≤ v_max·τ_k``.

Free final time ``T = Σ τ_k + Σ σ_k``. Cost ``T + w_E·E``: ``Σ τ_k`` is the transport time,
``Σ σ_k`` the rotation time (at the optimum ``σ_k = |Δθ_k|/ω_max``, i.e. ∫|ω|dt/ω_max, G2/G3
only), and ``E = Σ τ_k·P(|Δp_k|/τ_k, n)`` the laser energy with the power model ``P(v, n)`` of
:func:`cellgrip.physics.min_power_w` (see :func:`laser_power_w`). With the default
``energy_weight = 0`` the objective is exactly Eq. 6 of the executed path, so the result is
comparable with every other planner.

Speed: ``v_max`` is the scenario's v (Eq. 6; the paper's measured safe operating speed),
capped by the escape-limited speed ``P_laser / c(n)`` of the power model when
``laser_power_w`` is given.

Clearance
---------
Every footprint disc (cell and beads) keeps ``clearance_um`` from every obstacle disc and wall
along the whole motion, not only at knots. A translation is constrained exactly: the squared
distance from each obstacle centre to the segment a disc sweeps (closest point clipped to the
segment). A G2/G3 rotation is sampled at ``samples + 1`` headings; each chord between
neighbouring samples is constrained exactly like a translation, inflated by the sagitta of its
arc (``ρ_i·(1 − cos(|Δθ_k|/(2·samples)))`` for a bead at ``ρ_i``), which bounds the whole arc. Walls: a translated disc stays inside the box iff its ends do;
rotations are sampled the same way. Knots may move at most ``trust_um`` (per axis) and turn
at most ``trust_rad`` from the warm start; only constraints that can become active within
that trust region are kept (the rest are provably slack there). The result is checked again
with the exact sweeps of :mod:`cellgrip.motion`; if that check fails (it should not), the
NLP is rebuilt with every obstacle, every wall and twice the samples once.

Output
------
The knots become waypoints the controller executes: for G2/G3 each step is rotate (to the
step's direction, numerically equal to θ_k), translate, rotate to θ_{k+1}; zero-length steps
(|Δp| < 1e-5 µm) become pure rotations. The Plan's cost is Eq. 6 recomputed on these
waypoints (``stats.extra`` has the optimiser's objective, its ``T`` and the laser energy).

Options (``problem.options``, declared in :class:`TrajOptSettings`; ``cellgrip options planner trajopt``)
--------------------------------------------------------------------------------------------------------
``warm_start`` ("astar" or waypoints ``[[x, y, θ], ...]``, default "astar")
    The initial path; "astar" runs :class:`planners.astar.AStarPlanner` with ``astar_options``.
``astar_options`` (dict, default {})
    Options for the warm-start A*.
``shortcut`` (bool, default True), ``shortcut_points`` (int in [2, 200], default 28)
    Shortcut the warm start first (:func:`planners._motion.improve_path`, the routine the
    OMPL planners simplify with) over that many points along it; the NLP then only polishes.
``max_step_um`` (float > 0, default 1000)
    Longest translation of one step (sets the number of knots; by default the knots are the
    warm start's corners, since translations are constrained exactly, not sampled).
``trust_um`` (float in (0, 50], default 2), ``trust_rad`` (float in (0, 3.15], default 0.4)
    How far a knot may move from its warm-start position (per axis, µm) and turn (rad).
``samples`` (int in [1, 32], default 2)
    Sub-intervals per rotation for the clearance constraints.
``hessian`` ("limited-memory" or "exact", default "limited-memory")
    IPOPT's Hessian: L-BFGS builds much faster; the exact one needs fewer iterations.
``energy_weight`` (float ≥ 0, default 0) in s/J
    Weight of the laser energy in the cost.
``laser_power_w`` (float > 0 or none, default none)
    Total laser power available; caps the speed at the escape-limited one.
``power_margin`` (float ≥ 1, default 1)
    Safety margin of the power model.
``max_iterations`` (int ≥ 1, default 300), ``tol_rel`` (float in (0, 1e-2], default 1e-6)
    IPOPT iteration limit (its ``max_iter``) and convergence tolerance (its ``tol``, a
    dimensionless scaled NLP error).
``time_limit_s`` (float in (0, 3600], default 30)
    IPOPT wall-time limit.
``verbose`` (bool, default False)
    Print IPOPT's iteration log.

Failures raise :class:`cellgrip.errors.NoPathError`: the warm start's own reason (blocked
scenario → A*'s ``exhausted``), the endpoints' (``start_in_collision`` ...), or
``infeasible`` with IPOPT's ``return_status`` in ``status`` when IPOPT does not converge to a
feasible point or the result fails the exact check.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from cellgrip.errors import NoPathError, OptionError
from cellgrip.options import Settings, option
from cellgrip.planning import Plan, PlanningProblem, PlanStats, path_gap_for, plan_cost_s

from ._motion import CostModel, MotionChecker, executable_waypoints, improve_path

_MARGIN_UM = 1e-3
"""Extra clearance the NLP keeps so that solver tolerance never eats into ``clearance_um``."""

_SNAP_UM = 1e-5
"""Steps shorter than this become pure rotations in the output."""

_MAX_TURN = 0.5 * math.pi
"""Largest rotation of one step, rad (keeps each turn the shortest way round)."""

_SYM = "SX"
"""CasADi symbol type of the NLP: SX evaluates fastest; MX builds faster (slower iterations)."""

_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _is_waypoints(v) -> bool:
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        return False
    return a.ndim == 2 and a.shape[1] == 3 and len(a) >= 2 and bool(np.all(np.isfinite(a)))


def _is_warm_start(v) -> bool:
    return (isinstance(v, str) and v == "astar") or (not isinstance(v, str) and _is_waypoints(v))


@dataclass(frozen=True)
class TrajOptSettings(Settings):
    """Declared options of :class:`TrajOptPlanner` (see the module docstring)."""

    component = "planner trajopt"
    warm_start: Any = option("astar", 'initial path: "astar" or waypoints [[x, y, θ], ...] (µm, rad)', kind=object,
                             test=_is_warm_start, valid='"astar" or a list of at least two waypoints [x, y, θ]')
    astar_options: dict = option({}, "options of the warm-start A* (cellgrip options planner astar)")
    shortcut: bool = option(True, "shortcut the warm start before the NLP")
    max_step_um: float = option(1000.0, "longest translation of one step, µm (sets the knots)", gt=0)
    shortcut_points: int = option(28, "points along the warm start tried by the shortcut", ge=2, le=200)
    trust_um: float = option(2.0, "how far a knot may move from the warm start, per axis, µm", gt=0, le=50)
    trust_rad: float = option(0.4, "how far a knot may turn from the warm start, rad", gt=0, le=3.15)
    samples: int = option(2, "sub-intervals per rotation for the clearance constraints", ge=1, le=32)
    hessian: str = option("limited-memory", "IPOPT's Hessian", choices=("exact", "limited-memory"))
    energy_weight: float = option(0.0, "weight of the laser energy in the cost, s/J", ge=0)
    laser_power_w: float | None = option(None, "laser power available, W; caps the speed; none: no cap",
                                         kind=float, gt=0, none_ok=True)
    power_margin: float = option(1.0, "safety margin of the power model (dimensionless)", ge=1)
    max_iterations: int = option(300, "IPOPT iteration limit", ge=1)
    tol_rel: float = option(1e-6, "IPOPT convergence tolerance (its scaled NLP error, dimensionless)", gt=0, le=1e-2)
    time_limit_s: float = option(30.0, "IPOPT wall-time limit, s", gt=0, le=3600)
    verbose: bool = option(False, "print IPOPT's iteration log")


# -- power model ------------------------------------------------------------------------------------
def laser_power_w(speed_um_s, n_beads: int, margin: float = 1.0):
    """Laser power ``P(v, n)`` (W) needed to carry the cell at ``speed_um_s`` with ``n_beads``.

    The simulator's quasi-static power law :func:`cellgrip.physics.min_power_w` (linear in v;
    works on numbers, numpy arrays and CasADi symbols). Swap this function to change the
    energy model of the optimiser.
    """
    from cellgrip.physics import min_power_w

    return min_power_w(speed_um_s, n_beads, margin=margin)


def escape_limited_speed_um_s(power_w: float, n_beads: int, margin: float = 1.0) -> float:
    """Largest speed (µm/s) the power model allows with ``power_w`` W of laser power."""
    per_speed = float(laser_power_w(1.0, n_beads, margin))
    return power_w / per_speed


# -- warm start ---------------------------------------------------------------------------------------
def knots_from_waypoints(waypoints, heading_motion: bool, start, goal, max_step_um: float):
    """Knots ``(N + 1, 3)`` (µm, rad) of the transcription from an executable waypoint path.

    Keeps every corner of the path (where it changes direction) and splits straight runs into
    steps of at most ``max_step_um`` (µm). For G2/G3 the heading of knot ``k`` is the direction
    of step ``k`` (continuous, unwrapped); knot 0 carries the start heading, so a zero-length
    first step turns it to the first direction; the last knot carries the goal heading.
    """
    pos = _step_positions(waypoints, start, goal, max_step_um)
    if not heading_motion:
        return np.column_stack([pos, np.full(len(pos), float(start[2]))])
    if len(pos) == 1:  # start and goal at the same place: a pure rotation
        pos = np.vstack([pos, pos])
    knots, th = _heading_knots(pos, start, goal)
    # split turns larger than the per-step limit: the turn at p becomes several in-place steps
    out_k, out_t = [knots[0]], [th[0]]
    for p, t in zip(knots[1:], th[1:]):
        turn = t - out_t[-1]
        parts = max(1, int(math.ceil(abs(turn) / _MAX_TURN - 1e-9)))
        base = out_t[-1]
        for j in range(1, parts + 1):
            out_k.append(p)
            out_t.append(base + turn * j / parts)
    return np.column_stack([np.array(out_k), np.array(out_t)])


def _step_positions(waypoints, start, goal, max_step_um: float) -> np.ndarray:
    """Knot positions ``(m, 2)`` (µm): the path's corners, from the start to the goal position,
    with straight runs split into steps of at most ``max_step_um``."""
    w = np.asarray(waypoints, float)
    pts = [w[0, :2]]
    for q in w[1:, :2]:
        if np.hypot(*(q - pts[-1])) > 1e-9:
            pts.append(q)
    pts = np.array(pts)
    pts[0] = start[:2]
    pts[-1] = goal[:2]
    # drop interior points on a straight run (same direction in and out)
    if len(pts) > 2:
        keep = [0]
        for i in range(1, len(pts) - 1):
            a, b = pts[i] - pts[keep[-1]], pts[i + 1] - pts[i]
            if abs(a[0] * b[1] - a[1] * b[0]) > 1e-9 * np.hypot(*a) * np.hypot(*b) or a @ b < 0:
                keep.append(i)
        keep.append(len(pts) - 1)
        pts = pts[keep]
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / max_step_um - 1e-9)))
        for t in np.arange(1, n + 1) / n:
            out.append(a + t * (b - a))
    return np.array(out)


def _heading_knots(pos: np.ndarray, start, goal) -> tuple[np.ndarray, np.ndarray]:
    """G2/G3 knots at positions ``pos`` (µm) and their unwrapped headings (rad): knot 0 has the
    start heading, a zero step turns it to the first direction, each knot then faces its
    step's direction, and the last knot the goal heading."""
    d = np.diff(pos, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > 1e-12
    phi = np.arctan2(d[:, 1], d[:, 0])
    th = [float(start[2])]
    knots = [pos[0]]
    first = True
    for k in range(len(d)):
        if not moving[k]:
            continue
        target = th[-1] + float(np.angle(np.exp(1j * (phi[k] - th[-1]))))
        if first:
            knots.append(pos[0])
            th.append(target)
            first = False
        elif abs(target - th[-1]) > 0:
            th[-1] = target
        knots.append(pos[k + 1])
        th.append(target)
    th[-1] = th[-1] + float(np.angle(np.exp(1j * (goal[2] - th[-1]))))
    return np.array(knots), np.array(th)


class TrajOptPlanner:
    """CasADi/IPOPT trajectory optimiser (registry name ``trajopt``); see the module docstring."""

    name = "trajopt"
    Settings = TrajOptSettings

    def plan(self, problem: PlanningProblem) -> Plan:
        """Optimise a trajectory and return it as an executable waypoint plan.

        Raises
        ------
        OptionError
            Unknown or out-of-range option, or a problem with free rotation (G4/G6 gripping an
            oriented cell), which the transcription does not model.
        NoPathError
            See the module docstring.
        """
        t0 = time.perf_counter()
        opts = self.Settings.from_mapping(problem.options).to_dict()
        if problem.free_rotation:
            raise OptionError(f"planner trajopt does not support free rotation ({problem.formation.kind} gripping the "
                              f"{problem.formation.cell.describe()} turns it in place); use astar, rrtstar, prmstar or prm")
        problem.check_endpoints()
        sc = problem.scenario
        warm, warm_cost, shortcut_cost = _warm_start(problem, opts)
        warm_s = time.perf_counter() - t0
        knots = knots_from_waypoints(warm, problem.heading_motion, sc.start, sc.goal, float(opts["max_step_um"]))
        v_max = _speed_limit_um_s(problem, opts)
        res, waypoints, attempts = _solve_checked(problem, knots, v_max, opts)
        status = "exact"
        cost = plan_cost_s(problem, waypoints)
        if cost > shortcut_cost + 1e-9:
            # the conservative turn sampling made the warm start's grazing passages tighter
            status = "warm_start"
            waypoints = np.asarray(warm, float)
        stats = PlanStats(
            wall_time_s=time.perf_counter() - t0,
            iterations=int(sum(a["iterations"] for a in attempts)),
            samples=int(len(knots)),
            status=status,
            extra={
                "ipopt_status": res["status"],
                "objective": res["objective"],
                "duration_s": res["duration_s"],
                "laser_energy_j": res["energy_j"],
                "v_max_um_s": v_max,
                "knots": int(len(knots)),
                "constraints": res["n_constraints"],
                "warm_start_cost_s": warm_cost,
                "shortcut_cost_s": shortcut_cost,
                "warm_start_time_s": warm_s,
                "build_time_s": sum(a["build_s"] for a in attempts),
                "solve_time_s": sum(a["solve_s"] for a in attempts),
                "attempts": len(attempts),
                "min_gap_um": res["gap"],
            },
        )
        return Plan.from_waypoints(problem, waypoints, self.name, stats)


def _warm_start(problem: PlanningProblem, opts: dict) -> tuple[np.ndarray, float, float]:
    """The warm-start waypoints (µm, rad), shortcut when ``opts["shortcut"]``.

    Returns the waypoints and the Eq. 6 costs (s) of the path before and after the shortcut.
    """
    sc = problem.scenario
    if isinstance(opts["warm_start"], str):
        from .astar import AStarPlanner

        warm_plan = AStarPlanner().plan(problem.__class__(
            sc, problem.formation, options=dict(opts["astar_options"]), clearance_um=problem.clearance_um,
            rotation_cost=problem.rotation_cost, footprint_override=problem.footprint_override))
        warm = warm_plan.waypoints
    else:
        warm = np.asarray(opts["warm_start"], float)
    warm_cost = plan_cost_s(problem, warm)
    if opts["shortcut"]:
        checker, cost = MotionChecker(problem), CostModel.of(problem)
        states, _ = improve_path(warm, checker, cost, sc.start, sc.goal, max_points=int(opts["shortcut_points"]))
        warm = executable_waypoints(states, problem.heading_motion, sc.start, sc.goal)
    return warm, warm_cost, plan_cost_s(problem, warm)


def _speed_limit_um_s(problem: PlanningProblem, opts: dict) -> float:
    """``v_max`` (µm/s): the scenario's speed, capped by the escape-limited one when
    ``laser_power_w`` is given."""
    v_max = float(problem.scenario.speed_um_s)
    if opts["laser_power_w"] is not None:
        v_max = min(v_max, escape_limited_speed_um_s(float(opts["laser_power_w"]), problem.formation.n, float(opts["power_margin"])))
    return v_max


def _solve_checked(problem: PlanningProblem, knots: np.ndarray, v_max: float, opts: dict) -> tuple[dict, np.ndarray, list[dict]]:
    """Solve the NLP and check the result with the exact sweeps; on failure rebuild once with
    every obstacle and twice the samples.

    Returns the accepted attempt (with its exact ``gap``, µm), its waypoints and all attempts.

    Raises
    ------
    NoPathError
        ``infeasible``: IPOPT did not converge, or the result fails the exact check twice.
    """
    attempts = []
    for all_obstacles, samples in [(False, int(opts["samples"])), (True, 2 * int(opts["samples"]))]:
        res = _solve_nlp(problem, knots, v_max, opts, samples, all_obstacles)
        attempts.append(res)
        if res["status"] not in _OK_STATUS:
            raise NoPathError("infeasible", f"IPOPT ended with {res['status']} after {res['iterations']} iterations", status=res["status"])
        waypoints = _to_waypoints(res["knots"], problem)
        gap = path_gap_for(problem, waypoints)
        res["gap"] = gap
        if gap >= problem.clearance_um - 1e-9:
            return res, waypoints, attempts
    last = attempts[-1]
    raise NoPathError("infeasible", f"optimised path keeps only {last['gap']:.4f} µm of the {problem.clearance_um} µm clearance after the exact check", status=last["status"])


def _to_waypoints(knots: np.ndarray, problem: PlanningProblem) -> np.ndarray:
    """Executable waypoints from optimised knots (see the module docstring).

    Runs of knots closer than ``_SNAP_UM`` to their neighbour are merged into one position
    (the start or goal if the run touches it), so that no solver-tolerance-sized translation
    with an arbitrary direction survives; their heading changes become in-place rotations.
    """
    k = np.array(knots, float)
    sc = problem.scenario
    k[0, :2] = sc.start[:2]
    k[-1, :2] = sc.goal[:2]
    n = len(k)
    i = 0
    while i < n:
        j = i
        while j + 1 < n and np.hypot(*(k[j + 1, :2] - k[j, :2])) < _SNAP_UM:
            j += 1
        if j > i:
            rep = k[-1, :2] if j == n - 1 else k[i, :2]
            k[i:j + 1, :2] = rep
        i = j + 1
    return executable_waypoints(k, problem.heading_motion, sc.start, sc.goal)


@lru_cache(maxsize=64)
def _pair_function(discs_key: tuple, samples: int, heading: bool, clear: float):
    """Clearance constraints (``≥ 0``) of one step against one obstacle disc, every footprint disc.

    Inputs ``pa, pb`` (knot positions, µm), ``ta, tb`` (knot headings, rad), ``turn`` (an upper
    bound of ``|tb − ta|``, rad) and ``o = [x, y, r]``. Outputs, per disc: the exact squared
    distance of the translated segment (at heading ``ta``) to the obstacle minus the squared
    contact distance; for G2/G3 beads also the ``samples`` chords of the turn at ``pb``, each
    inflated by its arc's sagitta. Second output: the same as distance slacks (µm).
    """
    import casadi as ca

    pa, pb = ca.SX.sym("pa", 2), ca.SX.sym("pb", 2)
    ta, tb, turn = ca.SX.sym("ta"), ca.SX.sym("tb"), ca.SX.sym("turn")
    o = ca.SX.sym("o", 3)
    out, slack = [], []
    ca_, sa = ca.cos(ta), ca.sin(ta)
    ab = pb - pa
    l2 = ca.dot(ab, ab) + 1e-12
    for dx, dy, r in discs_key:
        need = r + o[2] + clear
        a = pa + ca.vertcat(ca_ * dx - sa * dy, sa * dx + ca_ * dy)
        t = ca.fmin(ca.fmax(ca.dot(o[:2] - a, ab) / l2, 0.0), 1.0)
        q = a + t * ab - o[:2]
        out.append(ca.dot(q, q) - need**2)
        slack.append(ca.sqrt(ca.dot(q, q)) - need)
        rho = math.hypot(dx, dy)
        if heading and rho > 1e-12:
            # the arc between neighbouring samples stays within its sagitta of their chord
            sag = rho * (1.0 - ca.cos(turn / (2 * samples)))
            pts = []
            for j in range(samples + 1):
                th = ta + (j / samples) * (tb - ta)
                pts.append(pb + ca.vertcat(ca.cos(th) * dx - ca.sin(th) * dy, ca.sin(th) * dx + ca.cos(th) * dy))
            for c0, c1 in zip(pts[:-1], pts[1:]):
                ch = c1 - c0
                t = ca.fmin(ca.fmax(ca.dot(o[:2] - c0, ch) / (ca.dot(ch, ch) + 1e-12), 0.0), 1.0)
                q = c0 + t * ch - o[:2]
                out.append(ca.dot(q, q) - (need + sag) ** 2)
                slack.append(ca.sqrt(ca.dot(q, q)) - need - sag)
    return ca.Function("pair", [pa, pb, ta, tb, turn, o], [ca.vertcat(*out), ca.vertcat(*slack)])


def _row_reach(discs_key: tuple, samples: int, heading: bool, wall: bool) -> np.ndarray:
    """Per output row of :func:`_pair_function` / :func:`_wall_function`: the disc's distance ρ
    from the cell centre and whether the row is a turn sample (its inflation can grow)."""
    rows = []
    for dx, dy, _r in discs_key:
        rho = math.hypot(dx, dy)
        rows += [(rho, 0.0)] * (8 if wall else 1)
        if heading and rho > 1e-12:
            rows += [(rho, 1.0)] * (4 * (samples + 1) if wall else samples)
    return np.array(rows, float).reshape(-1, 2)


@lru_cache(maxsize=64)
def _wall_function(discs_key: tuple, samples: int, heading: bool, clear: float, workspace: tuple):
    """Wall constraints (``≥ 0``) of one step for every footprint disc (inputs as :func:`_pair_function`).

    A translated disc stays inside the (convex) box iff both ends do; a turning bead is
    sampled like in :func:`_pair_function`.
    """
    import casadi as ca

    x0, y0, x1, y1 = workspace
    pa, pb = ca.SX.sym("pa", 2), ca.SX.sym("pb", 2)
    ta, tb, turn = ca.SX.sym("ta"), ca.SX.sym("tb"), ca.SX.sym("turn")
    out = []
    ca_, sa = ca.cos(ta), ca.sin(ta)

    def box(c, m):
        out.extend([c[0] - x0 - m, x1 - c[0] - m, c[1] - y0 - m, y1 - c[1] - m])

    for dx, dy, r in discs_key:
        off = ca.vertcat(ca_ * dx - sa * dy, sa * dx + ca_ * dy)
        box(pa + off, r + clear)
        box(pb + off, r + clear)
        rho = math.hypot(dx, dy)
        if heading and rho > 1e-12:
            # chords between samples lie inside the box iff their ends do; the arc bulges out
            # by at most the sagitta
            sag = rho * (1.0 - ca.cos(turn / (2 * samples)))
            for j in range(samples + 1):
                th = ta + (j / samples) * (tb - ta)
                box(pb + ca.vertcat(ca.cos(th) * dx - ca.sin(th) * dy, ca.sin(th) * dx + ca.cos(th) * dy), r + clear + sag)
    w = ca.vertcat(*out)
    return ca.Function("walls", [pa, pb, ta, tb, turn], [w, w])


class _Transcription:
    """The NLP of the module docstring, built in named steps (variables, rows, cost, bounds).

    Parameters
    ----------
    problem : PlanningProblem
        The planning problem (scenario, footprint, clearance in µm).
    knots : ndarray, shape (N + 1, 3)
        Warm-start knots ``(x, y, θ)`` in µm and rad (:func:`knots_from_waypoints`).
    v_max : float
        Translation speed, µm/s.
    opts : dict
        Validated :class:`TrajOptSettings` as a mapping.
    samples : int
        Sub-intervals per rotation for the clearance rows.
    all_obstacles : bool
        Keep every obstacle, every wall and every row (the fallback attempt), not only those
        that can become active inside the trust region.

    Build the NLP with :meth:`build` (the steps in their fixed order: the order of variables
    and constraint rows is what IPOPT sees), then :meth:`solve`.
    """

    def __init__(self, problem: PlanningProblem, knots: np.ndarray, v_max: float, opts: dict, samples: int,
                 all_obstacles: bool):
        sc = problem.scenario
        fp = problem.footprint
        self.problem, self.v_max, self.opts = problem, v_max, opts
        self.samples, self.all_obstacles = samples, all_obstacles
        self.heading = problem.heading_motion
        self.omega = float(sc.omega_rad_s)  # rad/s
        self.n = len(knots) - 1
        self.clear = float(problem.clearance_um) + _MARGIN_UM  # µm
        self.trust = float(opts["trust_um"])  # µm
        self.trust_rad = float(opts["trust_rad"])  # rad
        self.discs_key = tuple(tuple(float(v) for v in row) for row in fp.discs)
        self.rho = np.hypot(fp.discs[:, 0], fp.discs[:, 1])  # µm, disc centres from the cell centre
        self.reach = float((self.rho + fp.discs[:, 2]).max())  # µm
        self.obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
        self.theta0 = float(sc.start[2])
        self.warm_p = knots[:, :2]
        self.th_w = knots[:, 2]
        self.turn_w = np.abs(np.diff(self.th_w))
        self.g, self.lbg, self.ubg = [], [], []

    def build(self) -> None:
        """Variables, dynamics rows, clearance rows, objective and bounds, in this order."""
        self.variables()
        self.dynamics()
        self.clearance()
        self.objective()
        self.bounds()

    def add(self, expr, lo: float, hi: float) -> None:
        """Append the constraint rows ``lo ≤ vec(expr) ≤ hi`` (no-op when ``expr`` is empty)."""
        import casadi as ca

        expr = ca.vec(expr)
        size = int(expr.numel())
        if size:
            self.g.append(expr)
            self.lbg.append(np.full(size, lo, float))
            self.ubg.append(np.full(size, hi, float))

    def variables(self) -> None:
        """Decision variables ``z``: knot positions (µm), phase durations (s), and for G2/G3 the
        heading chain (rad) with the rotate-phase durations of positive and negative turns (s)."""
        import casadi as ca

        n = self.n
        S = getattr(ca, _SYM)
        self.P = S.sym("p", 2, n + 1)
        self.tau = S.sym("tau", n)
        if self.heading:
            self.TH = S.sym("th", n + 1)
            self.sp = S.sym("sp", n)
            self.sm = S.sym("sm", n)
            self.turn = self.omega * (self.sp + self.sm)
            self.z = ca.vertcat(ca.vec(self.P), self.TH, self.tau, self.sp, self.sm)
        else:
            self.D = S.sym("d", 2, n)
            self.z = ca.vertcat(ca.vec(self.P), ca.vec(self.D), self.tau)

    def dynamics(self) -> None:
        """Rows of the exact integration of the piecewise-constant controls over each phase;
        sets ``seg_len`` (µm), the length of each step's translation."""
        import casadi as ca

        P, tau, n, v_max = self.P, self.tau, self.n, self.v_max
        if self.heading:
            TH = self.TH
            self.add(P[:, 1:] - P[:, :n] - ca.vertcat(v_max * tau.T * ca.cos(TH[:n].T), v_max * tau.T * ca.sin(TH[:n].T)), 0.0, 0.0)
            self.add(TH[1:] - TH[:n] - self.omega * (self.sp - self.sm), 0.0, 0.0)
            self.seg_len = v_max * tau
        else:
            self.add(P[:, 1:] - P[:, :n] - self.D, 0.0, 0.0)
            sq = (self.D[0, :] ** 2 + self.D[1, :] ** 2).T
            self.add(sq - (v_max * tau) ** 2, -np.inf, 0.0)
            self.seg_len = ca.sqrt(sq + 1e-12)

    def candidates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which (step, obstacle) pairs and which steps near walls can matter inside the trust
        region: returns step and obstacle indices of the pairs, and the wall steps. Also sets
        the warm-start step lengths ``lens`` and the longest step ``max_len`` (µm)."""
        n, trust, obstacles = self.n, self.trust, self.obstacles
        a, b = self.warm_p[:-1], self.warm_p[1:]
        self.lens = np.hypot(*(b - a).T)
        self.max_len = float(self.lens.max()) + 2.0 * math.sqrt(2.0) * trust
        band = (self.reach + math.sqrt(2.0) * trust + self.clear
                + float(self.rho.max()) * (1.0 - math.cos(_MAX_TURN / (2 * self.samples))) + 0.5)
        if len(obstacles) and n:
            ab = b - a
            l2 = np.maximum((ab**2).sum(1), 1e-300)
            t = np.clip(((obstacles[None, :, :2] - a[:, None]) * ab[:, None]).sum(-1) / l2[:, None], 0, 1)
            close = a[:, None] + t[..., None] * ab[:, None]
            dist = np.hypot(close[..., 0] - obstacles[None, :, 0], close[..., 1] - obstacles[None, :, 1]) - obstacles[None, :, 2]
            ks, ls = np.nonzero(np.ones_like(dist, bool) if self.all_obstacles else dist < band)
        else:
            ks = ls = np.zeros(0, int)
        wx0, wy0, wx1, wy1 = self.problem.scenario.workspace
        if n:
            near_wall = np.minimum.reduce([np.minimum(a[:, 0], b[:, 0]) - wx0, wx1 - np.maximum(a[:, 0], b[:, 0]),
                                           np.minimum(a[:, 1], b[:, 1]) - wy0, wy1 - np.maximum(a[:, 1], b[:, 1])])
            wall_steps = np.arange(n) if self.all_obstacles else np.nonzero(near_wall < band)[0]
        else:
            wall_steps = np.zeros(0, int)
        return ks, ls, wall_steps

    def step_args(self, idx, warm: bool) -> tuple:
        """Inputs ``pa, pb, ta, tb, turn`` of :func:`_pair_function` for steps ``idx``: the
        warm-start numbers (µm, rad) when ``warm``, else the decision variables."""
        import casadi as ca

        kk = [int(k) for k in idx]
        kn = [k + 1 for k in kk]
        if warm:
            return (ca.DM(self.warm_p[kk].T), ca.DM(self.warm_p[kn].T), ca.DM(self.th_w[kk]).T, ca.DM(self.th_w[kn]).T,
                    ca.DM(self.turn_w[kk] if self.heading else np.zeros(len(kk))).T)
        if self.heading:
            return self.P[:, kk], self.P[:, kn], self.TH[kk].T, self.TH[kn].T, self.turn[kk].T
        m = len(kk)
        return self.P[:, kk], self.P[:, kn], ca.DM.ones(1, m) * self.theta0, ca.DM.ones(1, m) * self.theta0, ca.DM.zeros(1, m)

    def keep_rows(self, fun, idx, extra: tuple, wall: bool) -> np.ndarray:
        """Rows whose warm-start slack (µm) is within what the trust region lets them move."""
        slack = np.asarray(fun(*self.step_args(idx, True), *extra)[1], float).reshape(-1, order="F")
        info = _row_reach(self.discs_key, self.samples, self.heading, wall)
        rho_r = np.tile(info[:, 0], len(idx))
        grow = np.tile(info[:, 1], len(idx)) * rho_r * (1.0 - math.cos(_MAX_TURN / (2 * self.samples)))
        reach_r = math.sqrt(2.0) * self.trust + rho_r * self.trust_rad + grow + 0.5
        if self.all_obstacles:
            return np.arange(len(slack))
        return np.nonzero(slack < reach_r)[0]

    def clearance(self) -> None:
        """Clearance rows (``≥ 0``): obstacle pairs, then walls, only the rows :meth:`keep_rows` keeps."""
        import casadi as ca

        ks, ls, wall_steps = self.candidates()
        if len(ks):
            obs_dm = ca.DM(self.obstacles[ls].T)
            F = _pair_function(self.discs_key, self.samples, self.heading, self.clear).map(len(ks))
            rows = self.keep_rows(F, ks, (obs_dm,), False)
            if len(rows):
                self.add(ca.vec(F(*self.step_args(ks, False), obs_dm)[0])[[int(r) for r in rows]], 0.0, np.inf)
        if len(wall_steps):
            W = _wall_function(self.discs_key, self.samples, self.heading, self.clear,
                               tuple(self.problem.scenario.workspace)).map(len(wall_steps))
            rows = self.keep_rows(W, wall_steps, (), True)
            if len(rows):
                self.add(ca.vec(W(*self.step_args(wall_steps, False))[0])[[int(r) for r in rows]], 0.0, np.inf)

    def objective(self) -> None:
        """Cost (s): transport time + rotation time + ``energy_weight`` (s/J) · laser energy (J)."""
        import casadi as ca

        tau = self.tau
        transport = ca.sum1(tau)
        rotation = ca.sum1(self.sp + self.sm) if self.heading else 0.0
        eps_t = 1e-6
        energy = ca.sum1((tau + eps_t) * laser_power_w(self.seg_len / (tau + eps_t), self.problem.formation.n,
                                                       float(self.opts["power_margin"])))
        w_e = float(self.opts["energy_weight"])
        if self.heading and not self.problem.counts_rotation:
            # rotations cost nothing in Eq. 6 then; a tiny weight keeps the turns from wandering
            self.f = transport + 1e-6 * rotation + w_e * energy
        else:
            self.f = transport + rotation + w_e * energy

    def bounds(self) -> None:
        """Variable bounds ``lbz, ubz`` and the warm start ``z0``, in the order of ``z``: knots
        within ``trust_um`` per axis (ends fixed), headings within ``trust_rad``, durations ≥ 0."""
        n, v_max, omega, warm_p, th_w = self.n, self.v_max, self.omega, self.warm_p, self.th_w
        lo_p, hi_p = warm_p - self.trust, warm_p + self.trust
        lo_p[0] = hi_p[0] = warm_p[0]
        lo_p[-1] = hi_p[-1] = warm_p[-1]
        lbz, ubz, z0 = [lo_p.reshape(-1)], [hi_p.reshape(-1)], [warm_p.reshape(-1)]  # vec(): x0, y0, x1, ...
        if self.heading:
            lo_t, hi_t = th_w - self.trust_rad, th_w + self.trust_rad
            lo_t[0] = hi_t[0] = th_w[0]
            lo_t[-1] = hi_t[-1] = th_w[-1]
            dth = np.diff(th_w)
            lbz += [lo_t, np.zeros(n), np.zeros(n), np.zeros(n)]
            ubz += [hi_t, np.full(n, self.max_len / v_max), np.full(n, _MAX_TURN / omega), np.full(n, _MAX_TURN / omega)]
            z0 += [th_w, self.lens / v_max, np.maximum(dth, 0.0) / omega, np.maximum(-dth, 0.0) / omega]
        else:
            a, b = warm_p[:-1], warm_p[1:]
            lbz += [np.full(2 * n, -self.max_len), np.zeros(n)]
            ubz += [np.full(2 * n, self.max_len), np.full(n, self.max_len / v_max)]
            z0 += [(b - a).reshape(-1), self.lens / v_max]
        self.lbz, self.ubz, self.z0 = np.concatenate(lbz), np.concatenate(ubz), np.concatenate(z0)

    def solver(self):
        """The CasADi ``nlpsol`` with IPOPT's options from ``opts``; sets ``G``, all constraint rows."""
        import casadi as ca

        opts = self.opts
        self.G = ca.vertcat(*self.g)
        ipopt = {
            "print_level": 5 if opts["verbose"] else 0,
            "sb": "yes",
            "tol": float(opts["tol_rel"]),
            "acceptable_tol": 1e-6,
            "max_iter": int(opts["max_iterations"]),
            "max_wall_time": float(opts["time_limit_s"]),
            "mu_strategy": "adaptive",
            "hessian_approximation": str(opts["hessian"]),
            "bound_push": 1e-8,
            "bound_frac": 1e-8,
        }
        return ca.nlpsol("trajopt", "ipopt", {"x": self.z, "f": self.f, "g": self.G},
                         {"ipopt": ipopt, "print_time": False, "error_on_fail": False})

    def unpack(self, zopt: np.ndarray) -> dict:
        """Knots ``(N + 1, 3)`` (µm, rad), duration ``T`` (s) and laser energy (J) of a solution."""
        n, heading = self.n, self.heading
        pos = zopt[: 2 * (n + 1)].reshape(n + 1, 2)
        if heading:
            th = zopt[2 * (n + 1): 3 * (n + 1)]
            off = 3 * (n + 1)
            tau_v = zopt[off: off + n]
            duration = float(zopt[off: off + 3 * n].sum())
        else:
            th = np.full(n + 1, self.theta0)
            tau_v = zopt[2 * (n + 1) + 2 * n:]
            duration = float(tau_v.sum())
        seg = np.hypot(*np.diff(pos, axis=0).T)
        speeds = np.minimum(seg / np.maximum(tau_v, 1e-12), self.v_max)
        power = laser_power_w(speeds, self.problem.formation.n, float(self.opts["power_margin"]))
        energy_j = float(np.sum(tau_v * np.asarray(power, float)))
        return {"knots": np.column_stack([pos, th]), "duration_s": duration, "energy_j": energy_j}


def _solve_nlp(problem: PlanningProblem, knots: np.ndarray, v_max: float, opts: dict, samples: int, all_obstacles: bool) -> dict:
    """Build and solve the NLP of the module docstring (:class:`_Transcription`).

    Returns the optimised knots (µm, rad) and the solver's facts: IPOPT ``status``,
    ``iterations``, ``objective`` (s), ``duration_s``, ``energy_j``, ``n_constraints`` and the
    build and solve wall times (s).
    """
    tb = time.perf_counter()
    nlp = _Transcription(problem, knots, v_max, opts, samples, all_obstacles)
    nlp.build()
    solver = nlp.solver()
    build_s = time.perf_counter() - tb
    t_solve = time.perf_counter()
    sol = solver(x0=nlp.z0, lbx=nlp.lbz, ubx=nlp.ubz, lbg=np.concatenate(nlp.lbg), ubg=np.concatenate(nlp.ubg))
    solve_s = time.perf_counter() - t_solve
    st = solver.stats()
    out = nlp.unpack(np.asarray(sol["x"], float).reshape(-1))
    return {
        "knots": out["knots"],
        "status": st.get("return_status", "unknown"),
        "iterations": int(st.get("iter_count", 0)),
        "objective": float(sol["f"]),
        "duration_s": out["duration_s"],
        "energy_j": out["energy_j"],
        "n_constraints": int(nlp.G.numel()),
        "build_s": build_s,
        "solve_s": solve_s,
    }


__all__ = ["TrajOptPlanner", "TrajOptSettings", "escape_limited_speed_um_s", "knots_from_waypoints", "laser_power_w"]
