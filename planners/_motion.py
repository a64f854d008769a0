"""Executable motions of a formation, their Eq. 6 cost, their collision check, and shortcutting.

Shared by the sampling-based planners (:mod:`planners.ompl_planners`) and the trajectory
optimiser (:mod:`planners.trajopt`). Holds no OMPL or CasADi objects.

The motion model (Section IV of the paper):

* G2/G3 (``heading_motion``) push along their heading, so a move from state
  ``(x0, y0, θ0)`` to ``(x1, y1, θ1)`` is executed as *rotate in place* from ``θ0`` to the
  direction of travel ``φ = atan2(y1 − y0, x1 − x0)`` (the shortest way), *translate* along
  ``φ``, and *rotate in place* from ``φ`` to ``θ1``. Its Eq. 6 cost is
  ``L/v + (|wrap(φ − θ0)| + |wrap(θ1 − φ)|)/ω`` (the rotation term only when it counts).
  The cost is not symmetric: the reverse move faces ``φ + π``.
* G4/G6 translate in any direction at a fixed heading; the cost is ``L/v``.

:class:`MotionChecker` decides whether such motions keep the clearance. A sound bounding-disc
pre-test settles motions that are clearly free (the disc of radius ``footprint.radius`` about
the cell stays clear along the whole segment) or clearly blocked (the cell disc itself
collides, which is exact because the cell sits at the formation origin and does not move
when the formation rotates); every other motion goes to the exact sweeps of
:mod:`cellgrip.geometry`, the checker every plan is finally held to by
:func:`cellgrip.planning.validate_plan`.

Units: µm, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from cellgrip.geometry import rotation_gap, state_gap, translation_gap
from cellgrip.planning import PlanningProblem
from cellgrip.units import wrap_angle_scalar as wrap
from planners import astar_kernels as K


@njit(cache=True)
def _segment_clearance_nb(x0, y0, x1, y1, obs, ws):
    """Distance (µm) from the segment ``(x0, y0)–(x1, y1)`` to the nearest obstacle surface or wall."""
    c = min(min(x0, x1) - ws[0], ws[2] - max(x0, x1), min(y0, y1) - ws[1], ws[3] - max(y0, y1))
    dx = x1 - x0
    dy = y1 - y0
    l2 = dx * dx + dy * dy
    for j in range(obs.shape[0]):
        t = 0.0
        if l2 > 0.0:
            t = ((obs[j, 0] - x0) * dx + (obs[j, 1] - y0) * dy) / l2
            t = min(max(t, 0.0), 1.0)
        d = math.hypot(x0 + t * dx - obs[j, 0], y0 + t * dy - obs[j, 1]) - obs[j, 2]
        if d < c:
            c = d
    return c


@njit(cache=True)
def _translation_gap_nb(px, py, dx, dy, off, radii, obs, ws):
    """Exact gap (µm) of a translation by ``(dx, dy)``; ``off`` the rotated disc offsets ``(k, 2)``.

    The capsule sweep of A*'s compiled kernel (:func:`planners.astar_kernels.translation_gap`),
    one motion at a time, exact minimum.
    """
    reach = 0.0
    for i in range(off.shape[0]):
        reach = max(reach, math.hypot(off[i, 0], off[i, 1]) + radii[i])
    return K.translation_gap(px, py, dx, dy, off.reshape(1, off.shape[0], 2), 0, radii, reach, obs, ws, -np.inf)


@njit(cache=True)
def _rotation_gap_nb(px, py, th0, dth, rho, phi, radii, obs, ws):
    """Exact gap (µm) of an in-place rotation from ``th0`` by the signed ``dth`` (rad, |dth| ≤ π).

    The arc sweep of A*'s compiled kernel (:func:`planners.astar_kernels.rotation_gap`); a zero
    rotation is the gap at the state.
    """
    k = rho.shape[0]
    local = np.empty((k, 2))
    reach = 0.0
    for i in range(k):
        local[i, 0] = rho[i] * math.cos(phi[i])
        local[i, 1] = rho[i] * math.sin(phi[i])
        reach = max(reach, rho[i] + radii[i])
    if dth == 0.0:
        return K.translation_gap(px, py, 0.0, 0.0, K.offsets_at(local, th0), 0, radii, reach, obs, ws, -np.inf)
    return K.rotation_gap(px, py, th0, dth, local, rho, radii, reach, obs, ws, -np.inf)


@njit(cache=True)
def _translations_ok_nb(p0, p1, theta, local, radii, obs, ws, clearance):
    """Exact check of many translations ``p0[i] → p1[i]`` at headings ``theta[i]`` (bool array)."""
    out = np.empty(p0.shape[0], np.bool_)
    off = np.empty_like(local)
    for i in range(p0.shape[0]):
        c = math.cos(theta[i])
        s = math.sin(theta[i])
        for k in range(local.shape[0]):
            off[k, 0] = c * local[k, 0] - s * local[k, 1]
            off[k, 1] = s * local[k, 0] + c * local[k, 1]
        g = _translation_gap_nb(p0[i, 0], p0[i, 1], p1[i, 0] - p0[i, 0], p1[i, 1] - p0[i, 1], off, radii, obs, ws)
        out[i] = g >= clearance
    return out


@njit(cache=True)
def _rotations_ok_nb(centre, theta0, theta1, rho, phi, radii, obs, ws, clearance):
    """Exact check of many in-place rotations, each the shortest way (bool array)."""
    out = np.empty(centre.shape[0], np.bool_)
    two_pi = 2.0 * math.pi
    for i in range(centre.shape[0]):
        d = (theta1[i] - theta0[i] + math.pi) % two_pi - math.pi
        g = _rotation_gap_nb(centre[i, 0], centre[i, 1], theta0[i], d, rho, phi, radii, obs, ws)
        out[i] = g >= clearance
    return out


_EPS_ACCEPT_UM = 1e-9
"""Extra margin the bounding-disc pre-test needs before it accepts without the exact check."""


class MotionChecker:
    """Clearance checks of states and executable motions for one planning problem.

    Parameters
    ----------
    problem
        The planning problem (footprint, obstacles, workspace, clearance).

    backend
        ``"compiled"`` (default): A*'s compiled exact sweeps (:mod:`planners.astar_kernels`,
        one motion in microseconds; tests compare them with :mod:`cellgrip.geometry`); ``"geometry"``: the
        numpy sweeps of :mod:`cellgrip.geometry` themselves. Both sit behind the bounding-disc
        pre-test and agree up to rounding.

    Notes
    -----
    ``state_ok``, ``translation_ok`` and ``rotation_ok`` return ``True`` when the footprint
    keeps at least ``problem.clearance_um`` from every obstacle and wall; ``edge_ok`` checks
    a whole executable move (see the module docstring). Counters ``n_exact`` and
    ``n_quick`` record how many checks needed the exact sweep.
    """

    def __init__(self, problem: PlanningProblem, backend: str = "compiled"):
        sc = problem.scenario
        fp = problem.footprint
        self.footprint = fp
        self.obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
        self.workspace = tuple(float(v) for v in sc.workspace)
        self.clearance = float(problem.clearance_um)
        rho = np.hypot(fp.discs[:, 0], fp.discs[:, 1])
        self.reach = float((rho + fp.discs[:, 2]).max())
        centred = fp.discs[rho < 1e-12]
        self.core = float(centred[:, 2].max()) if len(centred) else 0.0
        self.rotation_invariant = fp.rotation_invariant
        self._ox = self.obstacles[:, 0].copy()
        self._oy = self.obstacles[:, 1].copy()
        self._or = self.obstacles[:, 2].copy()
        self.n_exact = 0
        self.n_quick = 0
        if backend not in ("compiled", "geometry"):
            raise ValueError(f"backend must be 'compiled' or 'geometry'; got {backend!r}")
        self.backend = backend
        self._local = np.ascontiguousarray(fp.discs[:, :2], dtype=np.float64)
        self._radii = np.ascontiguousarray(fp.discs[:, 2], dtype=np.float64)
        self._rho = np.ascontiguousarray(rho, dtype=np.float64)
        self._phi = np.ascontiguousarray(np.arctan2(fp.discs[:, 1], fp.discs[:, 0]), dtype=np.float64)
        self._obs = np.ascontiguousarray(self.obstacles, dtype=np.float64)
        self._ws = np.array(self.workspace, dtype=np.float64)
        if backend == "compiled":  # compile (or load from numba's cache) now, not inside a planner's budget
            _segment_clearance_nb(0.0, 0.0, 1.0, 0.0, self._obs, self._ws)
            _translation_gap_nb(0.0, 0.0, 1.0, 0.0, self._local, self._radii, self._obs, self._ws)
            _rotation_gap_nb(0.0, 0.0, 0.0, 0.1, self._rho, self._phi, self._radii, self._obs, self._ws)
            one = np.zeros((1, 2))
            _translations_ok_nb(one, one + 1.0, np.zeros(1), self._local, self._radii, self._obs, self._ws, self.clearance)
            _rotations_ok_nb(one, np.zeros(1), np.ones(1), self._rho, self._phi, self._radii, self._obs, self._ws, self.clearance)

    def _offsets(self, theta: float) -> np.ndarray:
        c, s = math.cos(theta), math.sin(theta)
        x, y = self._local[:, 0], self._local[:, 1]
        return np.ascontiguousarray(np.column_stack([c * x - s * y, s * x + c * y]))

    # -- bounding-disc pre-test -------------------------------------------------------------
    def _segment_clearance(self, x0: float, y0: float, x1: float, y1: float) -> float:
        """Distance (µm) from the segment of the cell centre to the nearest obstacle surface or wall."""
        return _segment_clearance_nb(float(x0), float(y0), float(x1), float(y1), self._obs, self._ws)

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
        if self.backend == "compiled":
            return bool(_translation_gap_nb(x, y, 0.0, 0.0, self._offsets(theta), self._radii, self._obs, self._ws) >= self.clearance)
        g = state_gap(self.footprint, np.array([[x, y, theta]]), self.obstacles, self.workspace)[0]
        return bool(g >= self.clearance)

    def translation_ok(self, x0: float, y0: float, x1: float, y1: float, theta: float) -> bool:
        """Whether translating from ``(x0, y0)`` to ``(x1, y1)`` at heading ``θ`` keeps the clearance."""
        quick = self._pretest(x0, y0, x1, y1)
        if quick is not None:
            return quick
        self.n_exact += 1
        if self.backend == "compiled":
            g = _translation_gap_nb(x0, y0, x1 - x0, y1 - y0, self._offsets(theta), self._radii, self._obs, self._ws)
            return bool(g >= self.clearance)
        g = translation_gap(self.footprint, theta, np.array([[x0, y0]]), np.array([[x1, y1]]), self.obstacles, self.workspace)[0]
        return bool(g >= self.clearance)

    def rotation_ok(self, x: float, y: float, theta0: float, theta1: float) -> bool:
        """Whether rotating in place at ``(x, y)`` from ``θ0`` to ``θ1`` (shortest way) keeps the clearance."""
        if theta0 == theta1 or self.rotation_invariant:
            return self.state_ok(x, y, theta0)
        quick = self._pretest(x, y, x, y)
        if quick is not None:
            return quick
        self.n_exact += 1
        if self.backend == "compiled":
            g = _rotation_gap_nb(x, y, theta0, wrap(theta1 - theta0), self._rho, self._phi, self._radii, self._obs, self._ws)
            return bool(g >= self.clearance)
        g = rotation_gap(self.footprint, np.array([[x, y]]), theta0, theta1, self.obstacles, self.workspace)[0]
        return bool(g >= self.clearance)

    def edge_ok(self, s0, s1, heading_motion: bool) -> bool:
        """Whether the executable move ``s0 → s1`` keeps the clearance (see the module docstring)."""
        x0, y0, t0 = s0
        x1, y1, t1 = s1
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
        theta = np.broadcast_to(np.asarray(theta, float), (len(p0),))
        if self.backend == "compiled":
            return _translations_ok_nb(np.ascontiguousarray(p0, dtype=np.float64), np.ascontiguousarray(p1, dtype=np.float64),
                                       np.ascontiguousarray(theta), self._local, self._radii, self._obs, self._ws, self.clearance)
        g = translation_gap(self.footprint, theta, p0, p1, self.obstacles, self.workspace)
        return g >= self.clearance

    def rotations_ok(self, centre: np.ndarray, theta0: np.ndarray, theta1: np.ndarray) -> np.ndarray:
        """Exact check of many in-place rotations (shortest way)."""
        if len(centre) == 0:
            return np.zeros(0, bool)
        n = len(centre)
        theta0 = np.broadcast_to(np.asarray(theta0, float), (n,))
        theta1 = np.broadcast_to(np.asarray(theta1, float), (n,))
        if self.backend == "compiled":
            return _rotations_ok_nb(np.ascontiguousarray(centre, dtype=np.float64), np.ascontiguousarray(theta0),
                                    np.ascontiguousarray(theta1), self._rho, self._phi, self._radii, self._obs, self._ws, self.clearance)
        g = rotation_gap(self.footprint, centre, theta0, theta1, self.obstacles, self.workspace)
        return g >= self.clearance


# -- cost ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CostModel:
    """Eq. 6 of one problem: speeds and which motion model applies.

    Attributes
    ----------
    speed_um_s, omega_rad_s
        v and ω of Eq. 6.
    heading_motion
        G2/G3 motion model (rotate, then translate along the heading).
    rotation_counts
        Whether ``|Δθ|/ω`` enters the cost.
    """

    speed_um_s: float
    omega_rad_s: float
    heading_motion: bool
    rotation_counts: bool

    @classmethod
    def of(cls, problem: PlanningProblem) -> "CostModel":
        sc = problem.scenario
        return cls(sc.speed_um_s, sc.omega_rad_s, problem.heading_motion, problem.counts_rotation)

    def turn_s(self, theta0: float, theta1: float) -> float:
        """Cost of an in-place rotation (shortest way), s."""
        return abs(wrap(theta1 - theta0)) / self.omega_rad_s if self.rotation_counts else 0.0

    def edge_s(self, s0, s1) -> float:
        """Eq. 6 cost of the executable move ``s0 → s1``, s."""
        dx, dy = s1[0] - s0[0], s1[1] - s0[1]
        length = math.hypot(dx, dy)
        cost = length / self.speed_um_s
        if self.heading_motion and self.rotation_counts:
            if length == 0.0:
                cost += self.turn_s(s0[2], s1[2])
            else:
                phi = math.atan2(dy, dx)
                cost += self.turn_s(s0[2], phi) + self.turn_s(phi, s1[2])
        return cost

    def edge_lower_bound_s(self, s0, s1) -> float:
        """A lower bound of :meth:`edge_s` (straight-line time plus the net heading change)."""
        cost = math.hypot(s1[0] - s0[0], s1[1] - s0[1]) / self.speed_um_s
        if self.heading_motion and self.rotation_counts:
            cost += self.turn_s(s0[2], s1[2])
        return cost

    def path_s(self, states) -> float:
        """Eq. 6 cost of a sequence of executable moves through ``states`` ``(m, 3)``, s."""
        s = np.asarray(states, float)
        return float(sum(self.edge_s(a, b) for a, b in zip(s[:-1], s[1:])))


# -- waypoints ------------------------------------------------------------------------------------
def executable_waypoints(states, heading_motion: bool, start, goal) -> np.ndarray:
    """Turn a state sequence into waypoints a controller executes, ``(m, 3)``.

    For G2/G3 each move ``s_i → s_{i+1}`` becomes rotate-in-place to the travel direction,
    translate along it, and rotate to ``θ_{i+1}``; consecutive duplicates are dropped and no
    waypoint both rotates and translates. The first and last waypoints are the scenario's
    start and goal (for G4/G6 at the start heading, which they keep throughout).

    Parameters
    ----------
    states
        ``(n, 3)`` states, ``states[0]`` at the start position and ``states[-1]`` at the goal
        position (µm, rad).
    heading_motion
        G2/G3 motion model.
    start, goal
        Scenario start and goal ``(x, y, θ)``.
    """
    s = np.array(states, float).reshape(-1, 3)
    s[0, :2] = start[:2]
    s[-1, :2] = goal[:2]
    if not heading_motion:
        out = s.copy()
        out[:, 2] = start[2]
        keep = np.ones(len(out), bool)
        keep[1:] = np.any(out[1:, :2] != out[:-1, :2], axis=1)
        keep[-1] = True
        out = out[keep]
        if len(out) == 1:
            out = np.vstack([out, out])
        return out
    s[0, 2] = start[2]
    s[-1, 2] = goal[2]
    out = [tuple(s[0])]

    def push(x, y, th):
        if (x, y, th) != out[-1]:
            out.append((x, y, th))

    for a, b in zip(s[:-1], s[1:]):
        x, y, th = out[-1]
        if a[2] != th:
            push(x, y, float(a[2]))
        if b[0] != a[0] or b[1] != a[1]:
            phi = math.atan2(b[1] - a[1], b[0] - a[0])
            push(float(a[0]), float(a[1]), phi)
            push(float(b[0]), float(b[1]), phi)
        push(float(b[0]), float(b[1]), float(b[2]))
    if len(out) == 1:
        out.append(out[0])
    return np.array(out, float)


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

    ``points`` ``(k, 2)`` runs from the start to the goal position. The path visits an
    increasing subsequence, moving straight between chosen points (G2/G3: turning in place at
    each to face the next one, the shortest way). Every translation and every turn is checked
    exactly with :class:`MotionChecker`'s vectorised sweeps. Dynamic programming over the
    pairs (previous point, point) is exact for this candidate set.

    Returns
    -------
    (states, cost_s) or None
        States ``(m, 3)`` whose headings are the travel directions (the start and goal
        headings at the ends), and their Eq. 6 cost; ``None`` when no chain of valid motions
        joins the ends.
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
    v = cost.speed_um_s
    if not cost.heading_motion:
        # shortest path in a DAG over the points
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
        chain = [k - 1]
        while chain[-1] != 0:
            chain.append(int(prev[chain[-1]]))
        chain.reverse()
        states = np.column_stack([p[chain], np.full(len(chain), start_theta)])
        return states, float(best[-1])

    # G2/G3: DP over directed edges (i -> j); turning at j from phi_ij to phi_jl
    edges = [(int(a), int(b)) for a, b, o in zip(ii, jj, ok) if o]
    ephi = np.array([phi[(a * (2 * k - a - 1)) // 2 + (b - a - 1)] for a, b in edges]) if edges else np.zeros(0)
    elen = np.array([length[(a * (2 * k - a - 1)) // 2 + (b - a - 1)] for a, b in edges]) if edges else np.zeros(0)
    out_of = [[] for _ in range(k)]
    into = [[] for _ in range(k)]
    for n, (a, b) in enumerate(edges):
        out_of[a].append(n)
        into[b].append(n)
    # turn checks: start turn (edges out of 0), interior turns (edge into j, edge out of j), goal turn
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


def improve_path(states, checker: MotionChecker, cost: CostModel, start, goal, rounds: int = 3, max_points: int = 36):
    """Shortcut a valid state path (see :func:`shortcut_positions`) while it gets cheaper.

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
    "shortcut_positions",
    "wrap",
]
