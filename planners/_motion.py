"""Collision checks of executable motions for the sampling planners and trajopt, and shortcutting.

Shared by the sampling-based planners (:mod:`planners.ompl_planners`) and the trajectory
optimiser (:mod:`planners.trajopt`). Holds no OMPL or CasADi objects. The motion model itself
(the executable moves, their Eq. 6 cost :class:`CostModel`, :func:`executable_waypoints`) and
the exact sweeps live in :mod:`cellgrip.motion`; this module re-exports the former.

:class:`MotionChecker` decides whether executable moves keep the clearance. A sound
bounding-disc pre-test settles motions that are clearly free (the disc of radius
``footprint.radius`` about the cell stays clear along the whole segment) or clearly blocked
(a disc centred on the formation origin collides, which is exact because it does not move when
the formation rotates; a non-round cell's cover has none, so this test is then skipped); every other motion goes to the compiled exact
sweeps of :mod:`cellgrip.motion_kernels`, the checker every plan is finally held to by
:func:`cellgrip.planning.validate_plan`.

Units: µm, rad, s.
"""

from __future__ import annotations

import math

import numpy as np

from cellgrip import motion_kernels as MK
from cellgrip.motion import CostModel, KernelFootprint, executable_waypoints, obstacle_array, workspace_array
from cellgrip.planning import PlanningProblem
from cellgrip.units import wrap_angle_scalar as wrap


_EPS_ACCEPT_UM = 1e-9
"""Extra margin the bounding-disc pre-test needs before it accepts without the exact check."""


class MotionChecker:
    """Clearance checks of states and executable motions for one planning problem.

    Parameters
    ----------
    problem
        The planning problem (footprint, obstacles, workspace, clearance).

    Notes
    -----
    ``state_ok``, ``translation_ok`` and ``rotation_ok`` return ``True`` when the footprint
    keeps at least ``problem.clearance_um`` from every obstacle and wall; ``edge_ok`` checks
    a whole executable move (see :mod:`cellgrip.motion`). Counters ``n_exact`` and
    ``n_quick`` record how many checks needed the exact sweep.
    """

    def __init__(self, problem: PlanningProblem):
        sc = problem.scenario
        fp = problem.footprint
        self.footprint = fp
        self.obstacles = obstacle_array(sc.obstacles)
        self.workspace = tuple(float(v) for v in sc.workspace)
        self.clearance = float(problem.clearance_um)
        kf = KernelFootprint.of(fp)
        self.reach = kf.reach
        centred = fp.discs[kf.rho < 1e-12]
        self.core = float(centred[:, 2].max()) if len(centred) else 0.0
        self.rotation_invariant = fp.rotation_invariant
        self.n_exact = 0
        self.n_quick = 0
        self._local, self._radii, self._rho = kf.local, kf.radii, kf.rho
        self._obs = self.obstacles
        self._ws = workspace_array(self.workspace)
        # compile (or load from numba's cache) now, not inside a planner's budget
        one = np.zeros((1, 2))
        self._translation_gap(0.0, 0.0, 1.0, 0.0, 0.0)
        self._turn_gap(0.0, 0.0, 0.0, 0.1)
        self.translations_ok(one, one + 1.0, np.zeros(1))
        self.rotations_ok(one, np.zeros(1), np.ones(1))
        self._segment_clearance(0.0, 0.0, 1.0, 0.0)

    # -- kernels --------------------------------------------------------------------------------
    def _translation_gap(self, x: float, y: float, dx: float, dy: float, theta: float) -> float:
        """Gap (µm) of the translation by ``(dx, dy)`` at heading ``theta``, exact below the clearance."""
        return MK.translation_gap_at(x, y, dx, dy, theta, self._local, self._radii, self.reach, self._obs, self._ws,
                                     self.clearance)

    def _turn_gap(self, x: float, y: float, theta0: float, dth: float) -> float:
        """Gap (µm) of the turn from ``theta0`` by the signed ``dth`` (rad), exact below the clearance."""
        return MK.turn_gap(x, y, theta0, dth, self._local, self._rho, self._radii, self.reach, self._obs, self._ws,
                           self.clearance)

    # -- bounding-disc pre-test -------------------------------------------------------------
    def _segment_clearance(self, x0: float, y0: float, x1: float, y1: float) -> float:
        """Distance (µm) from the segment of the cell centre to the nearest obstacle surface or wall."""
        return MK.segment_clearance(float(x0), float(y0), float(x1), float(y1), self._obs, self._ws)

    def _pretest(self, x0: float, y0: float, x1: float, y1: float) -> bool | None:
        """``True``/``False`` when the bounding discs decide the motion, else ``None``."""
        c = self._segment_clearance(x0, y0, x1, y1)
        if c - self.reach >= self.clearance + _EPS_ACCEPT_UM:
            self.n_quick += 1
            return True
        if self.core > 0.0 and c - self.core < self.clearance:
            self.n_quick += 1
            return False
        return None

    # -- checks -------------------------------------------------------------------------------
    def state_ok(self, x: float, y: float, theta: float) -> bool:
        """Whether the footprint at ``(x, y, θ)`` keeps the clearance."""
        quick = self._pretest(x, y, x, y)
        if quick is not None:
            return quick
        self.n_exact += 1
        return bool(self._translation_gap(x, y, 0.0, 0.0, theta) >= self.clearance)

    def translation_ok(self, x0: float, y0: float, x1: float, y1: float, theta: float) -> bool:
        """Whether translating from ``(x0, y0)`` to ``(x1, y1)`` at heading ``θ`` keeps the clearance."""
        quick = self._pretest(x0, y0, x1, y1)
        if quick is not None:
            return quick
        self.n_exact += 1
        return bool(self._translation_gap(x0, y0, x1 - x0, y1 - y0, theta) >= self.clearance)

    def rotation_ok(self, x: float, y: float, theta0: float, theta1: float) -> bool:
        """Whether rotating in place at ``(x, y)`` from ``θ0`` to ``θ1`` (shortest way) keeps the clearance."""
        if theta0 == theta1 or self.rotation_invariant:
            return self.state_ok(x, y, theta0)
        quick = self._pretest(x, y, x, y)
        if quick is not None:
            return quick
        self.n_exact += 1
        return bool(self._turn_gap(x, y, theta0, wrap(theta1 - theta0)) >= self.clearance)

    def edge_ok(self, s0, s1, heading_motion: bool, free_rotation: bool = False) -> bool:
        """Whether the executable move ``s0 → s1`` keeps the clearance (see :mod:`cellgrip.motion`).

        ``free_rotation`` (G4/G6 with an oriented cell, ignored when ``heading_motion``): translate
        at ``θ0``, then rotate in place to ``θ1``, in that order, as
        :func:`cellgrip.motion.executable_waypoints` writes it.
        """
        x0, y0, t0 = s0
        x1, y1, t1 = s1
        if not heading_motion and free_rotation:
            return self.translation_ok(x0, y0, x1, y1, t0) and self.rotation_ok(x1, y1, t0, t1)
        if not heading_motion:
            return self.translation_ok(x0, y0, x1, y1, t0)
        dx, dy = x1 - x0, y1 - y0
        if dx == 0.0 and dy == 0.0:
            return self.rotation_ok(x0, y0, t0, t1)
        phi = math.atan2(dy, dx)
        # the translation is the most selective test; the two turns reuse the pre-test
        return (
            self.translation_ok(x0, y0, x1, y1, phi)
            and self.rotation_ok(x0, y0, t0, phi)
            and self.rotation_ok(x1, y1, phi, t1)
        )

    # -- vectorised exact checks (for shortcutting) -------------------------------------------
    def translations_ok(self, p0: np.ndarray, p1: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Exact check of many translations ``p0[i] → p1[i]`` at headings ``theta[i]``."""
        if len(p0) == 0:
            return np.zeros(0, bool)
        theta = np.ascontiguousarray(np.broadcast_to(np.asarray(theta, dtype=np.float64), (len(p0),)))
        g = MK.translation_gaps(np.ascontiguousarray(p0, dtype=np.float64), np.ascontiguousarray(p1, dtype=np.float64),
                                theta, self._local, self._radii, self.reach, self._obs, self._ws, self.clearance)
        return g >= self.clearance

    def rotations_ok(self, centre: np.ndarray, theta0: np.ndarray, theta1: np.ndarray) -> np.ndarray:
        """Exact check of many in-place rotations (shortest way)."""
        if len(centre) == 0:
            return np.zeros(0, bool)
        n = len(centre)
        theta0 = np.ascontiguousarray(np.broadcast_to(np.asarray(theta0, dtype=np.float64), (n,)))
        theta1 = np.ascontiguousarray(np.broadcast_to(np.asarray(theta1, dtype=np.float64), (n,)))
        g = MK.rotation_gaps(np.ascontiguousarray(centre, dtype=np.float64), theta0, theta1, self._local, self._rho,
                             self._radii, self.reach, self._obs, self._ws, self.clearance)
        return g >= self.clearance


# -- shortcutting ----------------------------------------------------------------------------------
def densify(points: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Points along a polyline: its vertices plus evenly spread interior points.

    Returns the points ``(k, 2)`` and, for each, the index of the original vertex it is or
    follows. At most ``max_points`` points (never fewer than the vertices).
    """
    p = np.asarray(points, float)
    seg = np.hypot(*np.diff(p, axis=0).T)
    total = float(seg.sum())
    extra = max(0, max_points - len(p))
    if total <= 0 or extra == 0:
        return p.copy(), np.arange(len(p))
    counts = np.floor(seg / total * extra).astype(int)
    out, owner = [p[0]], [0]
    for i, n in enumerate(counts):
        for t in np.arange(1, n + 1) / (n + 1):
            out.append(p[i] + t * (p[i + 1] - p[i]))
            owner.append(i)
        out.append(p[i + 1])
        owner.append(i + 1)
    return np.array(out), np.array(owner)


def shortcut_positions(points: np.ndarray, checker: MotionChecker, cost: CostModel, start_theta: float, goal_theta: float):
    """Cheapest executable path through a subsequence of ``points`` (Eq. 6), or ``None``.

    ``points`` ``(k, 2)`` (µm) runs from the start to the goal position. The path visits an
    increasing subsequence, moving straight between chosen points (G2/G3: turning in place at
    each to face the next one, the shortest way). Every translation and every turn is checked
    exactly with :class:`MotionChecker`'s vectorised sweeps. Dynamic programming over the
    pairs (previous point, point) is exact for this candidate set.

    Returns
    -------
    (states, cost_s) or None
        States ``(m, 3)`` (µm, rad) whose headings are the travel directions (the start and
        goal headings at the ends), and their Eq. 6 cost (s); ``None`` when no chain of valid
        motions joins the ends.
    """
    p = np.asarray(points, float)
    k = len(p)
    ii, jj = np.triu_indices(k, 1)
    d = p[jj] - p[ii]
    length = np.hypot(d[:, 0], d[:, 1])
    phi = np.arctan2(d[:, 1], d[:, 0])
    if cost.heading_motion:
        theta = phi
    else:
        theta = np.full(len(ii), start_theta)
    ok = checker.translations_ok(p[ii], p[jj], theta)
    ok &= length > 0
    if not cost.heading_motion:
        return _shortcut_fixed_heading(p, ii, jj, length, ok, cost.speed_um_s, start_theta)
    return _shortcut_heading(p, length, phi, [(int(a), int(b)) for a, b, o in zip(ii, jj, ok) if o],
                             checker, cost, start_theta, goal_theta)


def _chain(prev: np.ndarray, k: int) -> list[int]:
    """Points 0 … k−1 of the cheapest chain found by a shortest-path pass, from its predecessors."""
    chain = [k - 1]
    while chain[-1] != 0:
        chain.append(int(prev[chain[-1]]))
    chain.reverse()
    return chain


def _shortcut_fixed_heading(p: np.ndarray, ii, jj, length, ok, v: float, theta: float):
    """G4/G6 part of :func:`shortcut_positions`: shortest path in the DAG of valid moves.

    ``ii, jj`` index the point pairs ``i < j``, ``length`` their distances (µm), ``ok`` their
    validity; ``v`` is the speed (µm/s) and ``theta`` the fixed heading (rad).
    """
    k = len(p)
    best = np.full(k, np.inf)
    prev = np.full(k, -1)
    best[0] = 0.0
    lut = {(int(a), int(b)): float(L) for a, b, L, o in zip(ii, jj, length, ok) if o}
    for j in range(1, k):
        for i in range(j):
            L = lut.get((i, j))
            if L is not None and best[i] + L / v < best[j]:
                best[j] = best[i] + L / v
                prev[j] = i
    if not np.isfinite(best[-1]):
        return None
    chain = _chain(prev, k)
    states = np.column_stack([p[chain], np.full(len(chain), theta)])
    return states, float(best[-1])


def _shortcut_heading(p: np.ndarray, length, phi, edges: list[tuple[int, int]], checker: MotionChecker,
                      cost: CostModel, start_theta: float, goal_theta: float):
    """G2/G3 part of :func:`shortcut_positions`: DP over the valid directed edges ``(i, j)``,
    turning in place at ``j`` from ``phi_ij`` to ``phi_jl`` (``length`` µm and ``phi`` rad per
    pair ``i < j`` in :func:`numpy.triu_indices` order)."""
    k = len(p)
    ephi = np.array([phi[(a * (2 * k - a - 1)) // 2 + (b - a - 1)] for a, b in edges]) if edges else np.zeros(0)
    elen = np.array([length[(a * (2 * k - a - 1)) // 2 + (b - a - 1)] for a, b in edges]) if edges else np.zeros(0)
    starts, start_ok, succ, ends, end_ok = _turn_graph(p, edges, ephi, checker, start_theta, goal_theta)
    v = cost.speed_um_s
    best = np.full(len(edges), np.inf)
    prev = np.full(len(edges), -1)
    for e, o in zip(starts, start_ok):
        if o:
            best[e] = cost.turn_s(start_theta, ephi[e]) + elen[e] / v
    # edges sorted by their end point form a topological order (points only increase)
    order = sorted(range(len(edges)), key=lambda n: (edges[n][1], edges[n][0]))
    for e1 in order:
        if not np.isfinite(best[e1]):
            continue
        for e2 in succ[e1]:
            c = best[e1] + cost.turn_s(ephi[e1], ephi[e2]) + elen[e2] / v
            if c < best[e2]:
                best[e2] = c
                prev[e2] = e1
    final, final_cost = -1, np.inf
    for e, o in zip(ends, end_ok):
        if o:
            c = best[e] + cost.turn_s(ephi[e], goal_theta)
            if c < final_cost:
                final, final_cost = int(e), c
    if final < 0:
        return None
    chain = [final]
    while prev[chain[-1]] >= 0:
        chain.append(int(prev[chain[-1]]))
    chain.reverse()
    states = [(p[0, 0], p[0, 1], start_theta)]
    for e in chain:
        b = edges[e][1]
        states.append((p[b, 0], p[b, 1], float(ephi[e])))
    states[-1] = (p[-1, 0], p[-1, 1], goal_theta)
    # the arrival heading at each interior point is the incoming direction, so the move
    # model's first turn is the whole turn between the two directions
    return np.array(states, float), float(final_cost)


def _turn_graph(p: np.ndarray, edges: list[tuple[int, int]], ephi: np.ndarray, checker: MotionChecker,
                start_theta: float, goal_theta: float):
    """The turns of :func:`_shortcut_heading`, checked exactly in three vectorised batches.

    Returns the edges out of the start point and whether the start turn (from ``start_theta``,
    rad) onto each is free; per edge the edges that may follow it (turn at the shared point
    free); the edges into the goal point and whether the goal turn (to ``goal_theta``) is free.
    """
    k = len(p)
    out_of = [[] for _ in range(k)]
    into = [[] for _ in range(k)]
    for n, (a, b) in enumerate(edges):
        out_of[a].append(n)
        into[b].append(n)
    starts = np.array(out_of[0], int)
    pairs = [(e1, e2) for j in range(1, k - 1) for e1 in into[j] for e2 in out_of[j]]
    ends = np.array(into[k - 1], int)
    start_ok = checker.rotations_ok(np.repeat(p[:1], len(starts), 0), np.full(len(starts), start_theta), ephi[starts]) if len(starts) else np.zeros(0, bool)
    if pairs:
        pe = np.array(pairs, int)
        centres = p[[edges[e][1] for e in pe[:, 0]]]
        pair_ok = checker.rotations_ok(centres, ephi[pe[:, 0]], ephi[pe[:, 1]])
    else:
        pe = np.zeros((0, 2), int)
        pair_ok = np.zeros(0, bool)
    end_ok = checker.rotations_ok(np.repeat(p[-1:], len(ends), 0), ephi[ends], np.full(len(ends), goal_theta)) if len(ends) else np.zeros(0, bool)
    succ = [[] for _ in edges]
    for (e1, e2), o in zip(pe, pair_ok):
        if o:
            succ[e1].append(e2)
    return starts, start_ok, succ, ends, end_ok


def shortcut_free_rotation(states, checker: MotionChecker, cost: CostModel, max_points: int = 36):
    """Cheapest free-rotation path through a subsequence of points along ``states`` (Eq. 6), or ``None``.

    ``states`` ``(m, 3)`` is a valid free-rotation path (each move: translate at its heading,
    then rotate in place). Its positions are densified (:func:`densify`); a point carries the
    heading of the state it is or follows, so the input path is one of the candidate chains.
    A move from candidate ``i`` to ``j > i`` translates at ``θ_i`` and then rotates to ``θ_j``,
    both checked exactly with :class:`MotionChecker`'s vectorised sweeps; dynamic programming
    over the DAG of valid moves is exact for this candidate set.

    Returns
    -------
    (states, cost_s) or None
        The chosen candidates ``(k, 3)`` (first and last those of ``states``) and their Eq. 6
        cost (s).
    """
    s = np.asarray(states, float)
    p, owner = densify(s[:, :2], max_points)
    th = s[owner, 2]
    k = len(p)
    ii, jj = np.triu_indices(k, 1)
    d = p[jj] - p[ii]
    length = np.hypot(d[:, 0], d[:, 1])
    ok = checker.translations_ok(p[ii], p[jj], th[ii])
    turn = np.abs((th[jj] - th[ii] + math.pi) % (2 * math.pi) - math.pi)
    turning = turn > 0.0
    if turning.any():
        sel = np.flatnonzero(ok & turning)
        ok[sel] = checker.rotations_ok(p[jj[sel]], th[ii[sel]], th[jj[sel]])
    w = length / cost.speed_um_s + (turn / cost.omega_rad_s if cost.rotation_counts else 0.0)
    best = np.full(k, np.inf)
    prev = np.full(k, -1)
    best[0] = 0.0
    for e in np.flatnonzero(ok):  # triu order: all edges into j come after best[i < j] is final
        a, b = ii[e], jj[e]
        c = best[a] + w[e]
        if c < best[b]:
            best[b] = c
            prev[b] = a
    if not np.isfinite(best[-1]):
        return None
    chain = _chain(prev, k)
    out = np.column_stack([p[chain], th[chain]])
    return out, cost.path_s(out)


def improve_path(states, checker: MotionChecker, cost: CostModel, start, goal, rounds: int = 3, max_points: int = 36):
    """Shortcut a valid state path (see :func:`shortcut_positions`, and
    :func:`shortcut_free_rotation` for free rotation) while it gets cheaper.

    Returns the better of the input and the shortcut path, with its Eq. 6 cost. The input's
    moves must be valid under the executable motion model.
    """
    best = np.asarray(states, float)
    best_cost = cost.path_s(best)
    straight = np.array([[start[0], start[1], start[2]], [goal[0], goal[1], goal[2]]], float)
    if best_cost <= cost.path_s(straight) + 1e-12:
        # already as cheap as the direct move from start to goal: the cheapest path for G4/G6,
        # and for G2/G3 the cheapest single rotate-translate-rotate move
        return best, best_cost
    for _ in range(rounds):
        if cost.free_rotation and not cost.heading_motion:
            found = shortcut_free_rotation(best, checker, cost, max_points)
        else:
            pts, _ = densify(best[:, :2], max_points)
            found = shortcut_positions(pts, checker, cost, float(start[2]), float(goal[2]))
        if found is None or found[1] >= best_cost - 1e-12:
            break
        best, best_cost = found
    return best, best_cost


__all__ = [
    "CostModel",
    "MotionChecker",
    "densify",
    "executable_waypoints",
    "improve_path",
    "shortcut_free_rotation",
    "shortcut_positions",
    "wrap",
]
