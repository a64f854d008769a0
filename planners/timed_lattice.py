"""The single A* lattice (:mod:`planners.astar`) as a graph of timed motions: :class:`TimedLattice`.

The space–time planners (:mod:`planners.spacetime`) search the lattice of the single A* planner
with its motion model and defaults (spacing 1 µm, 8 headings):

* **G2/G3** (``problem.heading_motion``): a state is a position and a lattice heading; a motion
  translates one lattice step along the heading or turns in place to the neighbouring heading.
* **G4/G6** with a round cell: a state is a position (the start heading is kept); a motion
  translates one lattice step in any lattice direction.

G4/G6 gripping an oriented cell (free rotation) are not supported: the cells of a multi-cell
scenario are round. Every motion lasts its physical Eq. 6 time ``L/v + |Δθ|/ω`` (also with
``rotation_cost=False``: that setting changes what a plan costs, not how long it takes).

Every motion of the lattice is checked once, vectorised: the cell centre's clearance bounds the
footprint's gap from below (minus the footprint's reach) and above (minus the centred disc), so
most states are settled without the exact gap; the exact state gaps of the others then settle
every motion whose discs move less than the gap's margin over the clearance; the rest go to the
exact sweeps of :class:`planners._motion.MotionChecker` in batches. The lattice is anchored at
the start (as A*'s), so formations of one kind whose starts lie on one lattice share one graph
(kept in a small cache keyed by everything the checks read). The static cost-to-go to a goal
(the search heuristic, exact on the lattice) is a backward Dijkstra over the graph
(:func:`scipy.sparse.csgraph.dijkstra`), the goal joined from the lattice positions around it
as A* joins it.

Units: µm, rad, s.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from cellgrip import motion_kernels as MK
from cellgrip.errors import OptionError
from cellgrip.planning import PlanningProblem

from . import astar_kernels as AK
from . import spacetime_kernels as SK
from ._motion import MotionChecker
from .astar import _POS_TOL, AStarPlanner, AStarSettings, Lattice, _check_endpoint, _Geometry

CACHE_SIZE = 8
"""Lattice graphs kept between calls (each a few MB)."""


@dataclass(frozen=True, eq=False)
class GoalConnection:
    """The goal of a :class:`TimedLattice` search: the exact goal state, the time (s) each lattice
    state takes to join it (``inf``: it cannot), and the static cost-to-go (s) of every state."""

    goal: tuple[float, float, float]
    join_s: np.ndarray
    cost_to_go_s: np.ndarray


@dataclass(eq=False)
class TimedLattice:
    """The lattice of one formation among static obstacles as a graph of timed motions.

    Attributes
    ----------
    lat
        The A* lattice (its start indices those of the problem it was first built for).
    heading_motion
        G2/G3 (states are position × heading) or G4/G6 (states are positions).
    theta
        Heading of each heading state, rad (G4/G6: the start heading).
    px, py
        Position coordinates ``(npos,)``, µm, numbered ``iy * nx + ix``.
    indptr, tgt, dur
        The motions in CSR form: from state ``s`` to ``tgt[indptr[s]:indptr[s+1]]`` taking
        ``dur`` s. States are numbered ``pos * hs + h``.
    half_step_um
        Half the longest translation, µm.
    """

    lat: Lattice
    heading_motion: bool
    theta: np.ndarray
    px: np.ndarray
    py: np.ndarray
    indptr: np.ndarray
    tgt: np.ndarray
    dur: np.ndarray
    half_step_um: float
    speed_um_s: float
    omega_rad_s: float
    _goals: dict = field(default_factory=dict, repr=False)

    @property
    def hs(self) -> int:
        return len(self.theta)

    @property
    def n_states(self) -> int:
        return len(self.px) * self.hs

    @property
    def state_pos(self) -> np.ndarray:
        return np.arange(self.n_states) // self.hs

    def states_xyth(self, states) -> np.ndarray:
        """``(k, 3)`` states ``(x, y, θ)`` of lattice states ``states``."""
        s = np.asarray(states, np.int64)
        p = s // self.hs
        return np.column_stack([self.px[p], self.py[p], self.theta[s - p * self.hs]])

    # -- building ---------------------------------------------------------------------------------
    @classmethod
    def of(cls, problem: PlanningProblem, resolution_um: float = 1.0, headings: int = 8) -> "TimedLattice":
        """The graph of ``problem``'s lattice (from the cache when an equal one was built).

        Raises
        ------
        OptionError
            For free rotation (an oriented cell), or a lattice too large.
        NoPathError
            When the start or the goal is outside the workspace or in collision.
        """
        if problem.free_rotation:
            raise OptionError("the space-time planners move round cells only (G2/G3 along their heading, G4/G6 "
                              "at a fixed heading); this formation grips an oriented cell")
        opts = AStarSettings(resolution_um=resolution_um, headings=headings)
        geo = _Geometry(problem)
        sc = problem.scenario
        goal = _goal_state(problem)
        _check_endpoint(problem, geo, "start", tuple(float(v) for v in sc.start))
        _check_endpoint(problem, geo, "goal", goal)
        lat = Lattice.build(problem, opts)
        key = _cache_key(problem, lat)
        with _LOCK:
            hit = _CACHE.get(key)
            if hit is not None:
                _CACHE.move_to_end(key)
                return hit
        graph = cls._build(problem, lat)
        with _LOCK:
            _CACHE[key] = graph
            while len(_CACHE) > CACHE_SIZE:
                _CACHE.popitem(last=False)
        return graph

    @classmethod
    def _build(cls, problem: PlanningProblem, lat: Lattice) -> "TimedLattice":
        sc = problem.scenario
        heading = problem.heading_motion
        theta = np.array(lat.theta[: lat.hs], float) if heading else np.array([float(sc.start[2])])
        xs = lat.x0 + lat.res * np.arange(lat.nx)
        ys = lat.y0 + lat.res * np.arange(lat.ny)
        px, py = np.tile(xs, lat.ny), np.repeat(ys, lat.nx)
        checker = MotionChecker(problem)
        v, w = sc.speed_um_s, sc.omega_rad_s
        step = lat.res * float(lat.dlen.max())
        rho = float(np.hypot(*problem.footprint.discs[:, :2].T).max())
        gap, lower = _state_gaps(problem, checker, px, py, theta, step)
        tgt, size, status = SK.lattice_motions(lat.nx, lat.ny, len(theta), heading, lat.ddx, lat.ddy, lat.dlen,
                                               lat.rot_ccw, lat.res, gap, lower, checker.clearance, rho)
        ok = _settle(checker, px, py, theta, tgt, status, heading)
        if heading:
            dur = np.column_stack([size[:, 0] / v, size[:, 1:] / w])
        else:
            dur = size / v
        indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))]).astype(np.int64)
        return cls(lat, heading, theta, px, py, indptr, np.ascontiguousarray(tgt[ok], np.int64),
                   np.ascontiguousarray(dur[ok], float), 0.5 * step, v, w)

    # -- start and goal ---------------------------------------------------------------------------
    def seeds(self, problem: PlanningProblem) -> tuple[np.ndarray, np.ndarray]:
        """Lattice states joined to ``problem``'s exact start and the time (s) the turn there takes."""
        lat = Lattice.build(problem, AStarSettings(resolution_um=self.lat.res, headings=len(self.lat.theta)))
        got = AStarPlanner._seeds(lat, _Geometry(problem), tuple(float(v) for v in problem.scenario.start),
                                  1.0 / self.omega_rad_s, self.heading_motion)
        return np.array([s for s, _ in got], np.int64), np.array([d for _, d in got], float)

    def goal(self, problem: PlanningProblem) -> GoalConnection:
        """The connection to ``problem``'s goal and the static cost-to-go of every state (cached)."""
        goal = _goal_state(problem)
        hit = self._goals.get(goal)
        if hit is not None:
            return hit
        geo = _Geometry(problem)
        off = geo.offsets(self.theta)
        mode = AK.HEADING if self.heading_motion else AK.FIXED
        cand, cost = AStarPlanner._goal_edges(self.lat, geo, off, goal, 1.0 / self.speed_um_s, 1.0 / self.omega_rad_s,
                                              mode)
        join = np.full(self.n_states, np.inf)
        for q, pos in enumerate(cand):
            join[pos * self.hs:(pos + 1) * self.hs] = cost[q]
        found = GoalConnection(goal, join, self._cost_to_go(join))
        if len(self._goals) >= 16:
            self._goals.clear()
        self._goals[goal] = found
        return found

    def _cost_to_go(self, join: np.ndarray) -> np.ndarray:
        """Backward Dijkstra from the goal (a virtual node joined from the states of ``join``)."""
        n = self.n_states
        src = np.repeat(np.arange(n), np.diff(self.indptr))
        ends = np.flatnonzero(np.isfinite(join))
        rows = np.concatenate([self.tgt, np.full(len(ends), n)])
        cols = np.concatenate([src, ends])
        data = np.concatenate([self.dur, join[ends]])
        back = csr_matrix((data, (rows, cols)), shape=(n + 1, n + 1))
        return dijkstra(back, directed=True, indices=n)[:n]

    def goal_tail(self, state: np.ndarray, goal) -> np.ndarray:
        """Waypoints ``(k, 3)`` after lattice state ``state`` ``(x, y, θ)`` that join the exact
        goal, as :func:`planners.astar_kernels.goal_costs` checked them: G2/G3 turn to face the
        goal, translate, turn to its heading; G4/G6 translate."""
        x, y, th = (float(v) for v in state)
        gx, gy, gth = goal
        at_goal = math.hypot(gx - x, gy - y) <= _POS_TOL * self.lat.res
        if not self.heading_motion:
            return np.zeros((0, 3)) if at_goal else np.array([[gx, gy, th]])
        if at_goal:
            return np.array([[x, y, gth]])
        face = math.atan2(gy - y, gx - x)
        return np.array([[x, y, face], [gx, gy, face], [gx, gy, gth]])


def _goal_state(problem: PlanningProblem) -> tuple[float, float, float]:
    """The exact goal: G4/G6 with a round cell reach it at the start heading (as A* does)."""
    sc = problem.scenario
    if problem.turns:
        return tuple(float(v) for v in sc.goal)
    return float(sc.goal[0]), float(sc.goal[1]), float(sc.start[2])


# -- the cache --------------------------------------------------------------------------------------
_CACHE: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def _cache_key(problem: PlanningProblem, lat: Lattice) -> tuple:
    """Everything the graph of ``problem`` on ``lat`` depends on (not its start or goal position)."""
    sc = problem.scenario
    heading = problem.heading_motion
    return (problem.footprint.discs.tobytes(), heading, None if heading else float(sc.start[2]),
            lat.nx, lat.ny, lat.x0, lat.y0, lat.res, len(lat.theta), np.asarray(sc.obstacles, float).tobytes(),
            tuple(sc.workspace), float(problem.clearance_um), float(sc.speed_um_s), float(sc.omega_rad_s))


def clear_cache() -> None:
    """Forget every cached lattice graph."""
    with _LOCK:
        _CACHE.clear()


# -- static checks ----------------------------------------------------------------------------------
def _state_gaps(problem: PlanningProblem, checker: MotionChecker, px, py, theta,
                step_um: float) -> tuple[np.ndarray, np.ndarray]:
    """Footprint gap (µm) of every lattice state ``(npos, hs)``: exact where it decides a
    translation, else a bound that does (at least ``clearance + step_um`` where every
    translation from the state is free, below the clearance where the state collides); and the
    lower bound of every position's gap at any heading (its centre's clearance less the
    footprint's reach), which alone frees the turns in place there when it exceeds the clearance."""
    cl = checker.clearance
    c = SK.centre_clearances(px, py, checker.obstacles, np.array(checker.workspace, float))
    lower = c - checker.reach
    upper = c - checker.core if checker.core > 0 else np.full_like(c, np.inf)
    gap = np.repeat(np.where(upper < cl, upper, lower)[:, None], len(theta), axis=1)
    near = np.flatnonzero((lower < cl + step_um) & (upper >= cl))
    if len(near):
        kf = problem.footprint.kernel
        off = MK.offsets_many(kf.local, np.asarray(theta, float))
        gap[near] = SK.state_gaps_at(px[near], py[near], off, kf.radii, kf.reach, checker.obstacles,
                                     np.array(checker.workspace, float))
    return gap, lower


def _settle(checker: MotionChecker, px, py, theta, tgt, status, heading: bool) -> np.ndarray:
    """Which motions keep the clearance: the free ones, and the unsettled ones checked by the
    exact sweeps in two batches (a clockwise turn is the counter-clockwise one from the heading
    before it, swept the other way)."""
    hs = len(theta)
    ok = status == SK.FREE
    s, e = np.nonzero(status == SK.UNKNOWN)
    if heading:
        s, e = s[e != 2], e[e != 2]
    pos, h = np.divmod(s, hs)
    move = e == 0 if heading else np.ones(len(e), bool)
    a, b = pos[move], tgt[s[move], e[move]] // hs
    th = theta[h[move]] if heading else np.full(len(a), theta[0])
    ok[s[move], e[move]] = checker.translations_ok(np.column_stack([px[a], py[a]]), np.column_stack([px[b], py[b]]),
                                                   th)
    if heading:
        c, hc = pos[~move], h[~move]
        ok[s[~move], 1] = checker.rotations_ok(np.column_stack([px[c], py[c]]), theta[hc], theta[(hc + 1) % hs])
        ns = len(ok)
        states = np.arange(ns)
        before = (states // hs) * hs + (states % hs - 1) % hs  # the state one heading clockwise
        ok[:, 2] = ok[before, 1] & (status[:, 2] != SK.BLOCKED)
    return ok


__all__ = ["CACHE_SIZE", "GoalConnection", "TimedLattice", "clear_cache"]
