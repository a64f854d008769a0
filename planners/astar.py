"""Lattice A* with the Eq. 6 cost of the paper (Section IV): :class:`AStarPlanner`.

The search runs over a lattice of states ``(x, y, θ)``: positions ``start + res·(i, j)``
inside the workspace and a fixed set of lattice headings (the directions of the lattice
steps). The motion model follows the formation:

* **G2/G3** (``problem.heading_motion``) translate one lattice step along their heading, or
  rotate in place to the neighbouring heading. Cost ``L/v + |Δθ|/ω`` (Eq. 6).
* **G4/G6** with a round cell translate along every lattice direction and keep the start
  heading. Cost ``L/v``.
* **G4/G6 gripping an oriented cell** (``problem.free_rotation``) translate along every
  lattice direction at their current lattice heading, or rotate in place to the neighbouring
  heading (the rotations of G2/G3, with the same arc checks). Cost ``L/v + |Δθ|/ω``; the goal
  heading is the scenario's. When the footprint maps onto itself under a turn by
  ``P = 2π/m`` (:attr:`cellgrip.planning.PlanningProblem.heading_symmetry` ``m > 1``: an ellipse
  in G4 or G6, ``m = 2``) and the lattice headings repeat every ``P`` (``headings`` divisible by
  ``m``, each heading step below ``P/2``; else the full lattice, as without symmetry), the
  search identifies θ with θ + P: its heading states are the ``headings/m`` lattice headings in
  ``[0, P)``, a rotation from the last of them reaches the first (turning by the small angle),
  the goal is any heading ``θ_goal + k·P``, reached by the shortest turn, and the waypoints'
  headings are unwrapped (``headings/m`` times fewer states to expand; the same optimum, as
  every path of the full lattice has an equally costly image, and back).

With ``rotation_cost=False`` rotations of G2/G3 cost nothing in Eq. 6 (path 1 of Fig. 5);
the search then breaks ties between equally short paths by rotation with a weight of
``1e-9·res/v`` s/rad, far below any length difference on the lattice, so that path 1 does
not turn without need. The reported cost is Eq. 6 without that weight.

Start and goal may be anywhere (off the lattice). The lattice is anchored at the start
position; an off-lattice start heading is joined to the two lattice headings that bracket it
by in-place rotations. The goal is joined from the (up to four) lattice positions around it:
G2/G3 turn to face it, translate, then turn to the goal heading; G4/G6 translate straight
(with free rotation at their lattice heading, then turn to the goal heading).
Every motion, including these connections, is collision-checked along its whole sweep
(capsule for a translation, arcs for a rotation) with ``problem.clearance_um``. The heuristic
is Euclidean distance / v plus an admissible lower bound of the remaining rotation / ω (see
:func:`planners.astar_kernels.heading_lower_bound`); because that bound is not consistent,
nodes are re-opened when a cheaper way to them is found, which keeps the result optimal on
the lattice. With free rotation the rotation bound is the circular distance to the goal
heading, modulo ``P`` with a symmetric footprint (consistent).

Nothing is cached between calls: obstacles may move between replans. Within a call,
collision checks are lazy (only for motions the search relaxes) and skipped when the point
clearance of the cell centre already exceeds the footprint's reach plus the step. The hot
path (search, sweeps, heuristic, open list) is compiled with numba in
:mod:`planners.astar_kernels` (``cache=True``: the first call in a fresh checkout compiles for
a few seconds, later processes load the cache).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from cellgrip import motion_kernels as MK
from cellgrip.errors import NoPathError, OptionError
from cellgrip.geometry import colliding_discs
from cellgrip.options import Settings, option
from cellgrip.planning import Plan, PlanningProblem, PlanStats

from . import astar_kernels as K

HEADINGS = (4, 8, 16)
"""Valid heading counts of the lattice."""

MAX_STATES = 20_000_000
"""Largest lattice (positions × heading states) a plan may use."""

_ANGLE_TOL = 1e-9
_POS_TOL = 1e-9


def lattice_directions(headings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer lattice steps ``(dx, dy)`` and their angles (rad, in [0, 2π)), counter-clockwise.

    4: the axes; 8: axes and diagonals; 16: every primitive step with ``max(|dx|, |dy|) ≤ 2``
    (angles are then not uniform: 26.6° and 18.4° apart). These are both the translation
    directions of G4/G6 and the lattice headings of G2/G3.
    """
    if headings not in HEADINGS:
        raise OptionError(f"headings must be one of {', '.join(map(str, HEADINGS))}; got {headings!r}")
    return tuple(a.copy() for a in _lattice_directions(headings)[:3])


@functools.lru_cache(maxsize=None)
def _lattice_directions(headings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    span = 1 if headings in (4, 8) else 2
    steps = {
        (dx, dy)
        for dx in range(-span, span + 1)
        for dy in range(-span, span + 1)
        if (dx, dy) != (0, 0) and math.gcd(dx, dy) == 1 and (headings != 4 or dx * dy == 0)
    }
    steps = sorted(steps, key=lambda s: math.atan2(s[1], s[0]) % (2 * math.pi))
    dx = np.array([s[0] for s in steps], dtype=np.int64)
    dy = np.array([s[1] for s in steps], dtype=np.int64)
    theta = np.mod(np.arctan2(dy, dx), 2 * math.pi)
    return dx, dy, theta, np.hypot(dx, dy), np.mod(np.roll(theta, -1) - theta, 2 * math.pi)


@dataclass(frozen=True)
class AStarSettings(Settings):
    """Declared options of :class:`AStarPlanner` (``cellgrip options planner astar``)."""

    component = "planner astar"
    resolution_um: float = option(1.0, "lattice spacing, µm", gt=0)
    headings: int = option(8, "lattice headings (= translation directions)", choices=HEADINGS)
    max_iterations: int | None = option(
        None, "give up with NoPathError('timeout') after this many node expansions; none: no limit",
        kind=int, ge=1, none_ok=True)


@dataclass(frozen=True, eq=False)
class Lattice:
    """The search lattice of one problem (built per call; see the module docstring).

    Attributes
    ----------
    nx, ny
        Number of columns and rows.
    x0, y0
        Position of node ``(0, 0)``, µm.
    res
        Spacing, µm.
    istart, jstart
        Indices of the start position.
    ddx, ddy, theta
        Lattice steps and their angles (rad).
    dlen, rot_ccw
        Step lengths in lattice units and the counter-clockwise angle from each heading to the
        next (rad).
    hs
        Heading states per position (the heading count for G2/G3 and free rotation, divided by
        the symmetry order ``m`` for free rotation with a symmetric footprint; 1 for G4/G6
        with a round cell).
    period
        Heading period (rad): ``2π/m`` when the lattice identifies headings that far apart
        (its states are the headings ``theta[:hs]`` in ``[0, period)``), else ``2π``.
    """

    nx: int
    ny: int
    x0: float
    y0: float
    res: float
    istart: int
    jstart: int
    ddx: np.ndarray
    ddy: np.ndarray
    theta: np.ndarray
    dlen: np.ndarray
    rot_ccw: np.ndarray
    hs: int
    period: float = 2 * math.pi

    @property
    def symmetry(self) -> int:
        """The symmetry order the lattice uses (1: none)."""
        return int(round(2 * math.pi / self.period))

    @classmethod
    def build(cls, problem: PlanningProblem, opts: AStarSettings) -> "Lattice":
        sc = problem.scenario
        xmin, ymin, xmax, ymax = sc.workspace
        sx, sy = sc.start[0], sc.start[1]
        res = opts.resolution_um
        i_lo = math.ceil((xmin - sx) / res - _POS_TOL)
        i_hi = math.floor((xmax - sx) / res + _POS_TOL)
        j_lo = math.ceil((ymin - sy) / res - _POS_TOL)
        j_hi = math.floor((ymax - sy) / res + _POS_TOL)
        nx, ny = i_hi - i_lo + 1, j_hi - j_lo + 1
        ddx, ddy, theta, dlen, rot_ccw = (a.copy() for a in _lattice_directions(opts.headings))
        hs = opts.headings if problem.turns else 1
        period = 2 * math.pi
        if problem.free_rotation:
            m = heading_reduction(problem.heading_symmetry, opts.headings)
            if m > 1:
                hs, period = opts.headings // m, 2 * math.pi / m
        if nx * ny * hs > MAX_STATES:
            raise OptionError(
                f"resolution_um={res:g} gives {nx * ny * hs:,} lattice states (max {MAX_STATES:,}); "
                f"use resolution_um >= {res * math.sqrt(nx * ny * hs / MAX_STATES):.3g}"
            )
        return cls(nx, ny, sx + i_lo * res, sy + j_lo * res, res, -i_lo, -j_lo, ddx, ddy, theta, dlen, rot_ccw, hs,
                   period)

    def xy(self, pos: int) -> tuple[float, float]:
        """Position (µm) of lattice position index ``iy * nx + ix``."""
        iy, ix = divmod(int(pos), self.nx)
        return self.x0 + ix * self.res, self.y0 + iy * self.res

    def near(self, x: float, y: float) -> list[int]:
        """Position indices of the lattice points around ``(x, y)`` (1, 2 or 4 of them)."""
        def around(v, v0, n):
            f = (v - v0) / self.res
            r = round(f)
            cand = [r] if abs(f - r) < _POS_TOL else [math.floor(f), math.floor(f) + 1]
            return [c for c in cand if 0 <= c < n]

        return [j * self.nx + i for j in around(y, self.y0, self.ny) for i in around(x, self.x0, self.nx)]


def heading_reduction(symmetry: int, headings: int) -> int:
    """The symmetry order the lattice of ``headings`` directions uses for a footprint of
    ``symmetry`` order (free rotation): ``symmetry`` when the lattice headings repeat every
    ``2π/symmetry`` (``headings`` divisible by it) and every heading step is below half that
    period (so that a turn between neighbouring states is unambiguous, with at least three
    states); else 1 (the full lattice)."""
    if symmetry <= 1 or headings % symmetry:
        return 1
    hs = headings // symmetry
    period = 2 * math.pi / symmetry
    _, _, theta, _, rot_ccw = _lattice_directions(headings)
    if hs < 3 or rot_ccw[:hs].max() >= 0.5 * period - _ANGLE_TOL:
        return 1
    if not np.allclose(theta[hs:], theta[:-hs] + period, rtol=0.0, atol=1e-12):
        return 1
    return symmetry


class _Geometry:
    """Footprint, obstacle and workspace arrays for the kernels."""

    def __init__(self, problem: PlanningProblem):
        sc = problem.scenario
        discs = problem.footprint.discs
        self.local = np.ascontiguousarray(discs[:, :2], dtype=np.float64)
        self.radii = np.ascontiguousarray(discs[:, 2], dtype=np.float64)
        self.rho = np.hypot(self.local[:, 0], self.local[:, 1])
        self.reach = float((self.rho + self.radii).max())
        self.obs = np.array(sc.obstacles, dtype=np.float64).reshape(-1, 3)
        self.ws = np.array(sc.workspace, dtype=np.float64)
        self.clearance = float(problem.clearance_um)

    def offsets(self, thetas) -> np.ndarray:
        """Disc offsets ``(n, k, 2)`` in the workspace frame at headings ``thetas`` ``(n,)``."""
        return MK.offsets_many(self.local, np.asarray(thetas, dtype=np.float64).reshape(-1))

    def state_gap(self, x: float, y: float, theta: float, obstacles: bool = True) -> float:
        """Exact gap (µm) at one state; walls only when ``obstacles`` is False."""
        obs = self.obs if obstacles else self.obs[:0]
        return MK.state_gap(x, y, theta, self.local, self.radii, self.reach, obs, self.ws)

    def rotation_free(self, x: float, y: float, th0: float, dth: float) -> bool:
        """Whether turning in place from ``th0`` by ``dth`` (``|dth| ≤ π`` rad) keeps the clearance."""
        if dth == 0.0:
            return True
        g = MK.rotation_gap(x, y, th0, dth, self.local, self.rho, self.radii, self.reach, self.obs, self.ws, self.clearance)
        return g >= self.clearance


class _Scratch(threading.local):
    """Per-thread scratch arrays for the search, reused between calls.

    Fresh multi-megabyte arrays cost page faults on every call (a third of a millisecond per
    MB here); the search re-initialises whatever it reads, so nothing carries over between
    plans. Lattices above :data:`SCRATCH_KEEP_STATES` states get fresh arrays that are not kept.
    """

    def __init__(self) -> None:
        self.n = -1
        self.npos = -1
        self.arrays: tuple[np.ndarray, ...] = ()

    def get(self, n: int, npos: int) -> tuple[np.ndarray, ...]:
        if n <= self.n and npos <= self.npos:
            return self.arrays
        arrays = (
            np.empty(n), np.empty(n, np.int64), np.empty(n, np.int8),
            np.empty(npos), np.empty(npos), np.empty(npos),
        )
        if n <= SCRATCH_KEEP_STATES:
            self.n, self.npos, self.arrays = n, npos, arrays
        return arrays


SCRATCH_KEEP_STATES = 4_000_000
"""Largest lattice whose scratch arrays are kept between calls (about 17 bytes per state)."""

_SCRATCH = _Scratch()


def _mode(problem: PlanningProblem) -> int:
    """The kernels' motion mode of ``problem``: ``K.HEADING``, ``K.FREE`` or ``K.FIXED``."""
    if problem.heading_motion:
        return K.HEADING
    return K.FREE if problem.free_rotation else K.FIXED


def _weights(problem: PlanningProblem, res: float) -> tuple[float, float]:
    """(s per µm, s per rad) used by the search."""
    inv_v = 1.0 / problem.scenario.speed_um_s
    if not problem.turns:
        return inv_v, 0.0
    if problem.counts_rotation:
        return inv_v, 1.0 / problem.scenario.omega_rad_s
    return inv_v, 1e-9 * res * inv_v  # tie-break only; see the module docstring


def heuristic_s(problem: PlanningProblem, states, resolution_um: float = 1.0, headings: int = 8) -> np.ndarray:
    """The search heuristic (s) at states ``(m, 3)`` for ``problem`` (for tests and plots).

    ``resolution_um`` matters only for the tie-break weight when ``rotation_cost=False``;
    ``headings`` only for free rotation with a symmetric footprint (whether the lattice of that
    many headings identifies θ with θ + 2π/m, :func:`heading_reduction`).
    """
    inv_v, rot_w = _weights(problem, resolution_um)
    gx, gy, gth = problem.scenario.goal
    s = np.atleast_2d(np.asarray(states, float))
    free = problem.free_rotation
    m = heading_reduction(problem.heading_symmetry, headings) if free else 1
    period = 2 * math.pi / m
    return np.array([K.heuristic(x, y, th, gx, gy, gth, inv_v, rot_w, free, period) for x, y, th in s])


def _check_endpoint(problem: PlanningProblem, geo: _Geometry, which: str, state) -> None:
    sc = problem.scenario
    x, y, th = state
    xmin, ymin, xmax, ymax = sc.workspace
    where = f"{problem.formation.kind} at {which} ({x:.3f}, {y:.3f}, {th:.3f})"
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        raise NoPathError(f"{which}_outside_workspace", f"{where}: centre outside the workspace {sc.workspace}")
    if geo.state_gap(x, y, th, obstacles=False) < 0.0:
        raise NoPathError(f"{which}_outside_workspace", f"{where}: the footprint does not fit inside the workspace {sc.workspace}")
    if geo.state_gap(x, y, th) < geo.clearance:
        hits = colliding_discs(problem.footprint, (x, y, th), sc.obstacles, sc.workspace, geo.clearance)
        raise NoPathError(f"{which}_in_collision", f"{where}: " + "; ".join(hits[:3]))


class AStarPlanner:
    """A* over the ``(x, y, θ)`` lattice with the Eq. 6 cost (see the module docstring).

    Options (``problem.options``): see :class:`AStarSettings`.
    """

    name = "astar"
    Settings = AStarSettings

    def plan(self, problem: PlanningProblem) -> Plan:
        """Plan a path for ``problem``.

        Returns
        -------
        Plan
            Waypoints at the corners of the lattice path (collinear steps and consecutive
            rotations merged), Eq. 6 cost, and stats (wall time, expansions).

        Raises
        ------
        OptionError
            For an unknown or invalid option.
        NoPathError
            ``start_outside_workspace``/``goal_outside_workspace`` (centre outside, or the
            footprint does not fit between the walls), ``start_in_collision``/
            ``goal_in_collision``, ``exhausted`` (no lattice path) or ``timeout``
            (``max_iterations`` expansions reached).
        """
        t0 = time.perf_counter()
        opts = self.Settings.from_mapping(problem.options)
        sc = problem.scenario
        geo = _Geometry(problem)
        start = tuple(float(v) for v in sc.start)
        mode = _mode(problem)
        # G4/G6 with a round cell keep the start heading all the way, so the goal is reached at that heading
        goal = tuple(float(v) for v in sc.goal) if problem.turns else (sc.goal[0], sc.goal[1], start[2])
        _check_endpoint(problem, geo, "start", start)
        _check_endpoint(problem, geo, "goal", goal)

        lat = Lattice.build(problem, opts)
        parent, goal_parent, goal_g, expansions = self._search(problem, lat, geo, opts, start, goal)
        states = K.trace(
            parent, goal_parent, lat.hs, lat.nx, lat.x0, lat.y0, lat.res, lat.theta, mode,
            np.array(start), np.array(goal), _POS_TOL * lat.res, lat.period,
        )
        plan = Plan.from_waypoints(problem, K.corners(states, mode != K.FIXED), self.name, PlanStats(0.0))
        extra = {
            "lattice_states": int(lat.nx * lat.ny * lat.hs),
            "search_cost_s": float(goal_g),
            "resolution_um": lat.res,
            "headings": opts.headings,
        }
        if lat.symmetry > 1:
            extra["heading_symmetry"] = lat.symmetry  # θ and θ + 2π/m identified
        stats = PlanStats(wall_time_s=time.perf_counter() - t0, expansions=int(expansions), extra=extra)
        return dataclasses.replace(plan, stats=stats)

    def _search(self, problem: PlanningProblem, lat: Lattice, geo: _Geometry, opts: AStarSettings, start, goal):
        """Run the A* kernel from the exact ``start`` to the exact ``goal`` ``(x, y, θ)`` (µm, rad).

        Returns the kernel's parent array, the goal's parent node, the goal's cost-to-come
        (s; Eq. 6 with the weights of :func:`_weights`) and the number of expansions.

        Raises
        ------
        NoPathError
            ``timeout`` (``max_iterations`` expansions reached) or ``exhausted`` (no free
            rotation from the start heading, the goal unreachable from its neighbours, or the
            whole reachable lattice searched).
        """
        mode = _mode(problem)
        inv_v, rot_w = _weights(problem, lat.res)
        hs = lat.hs
        if mode == K.FIXED:
            off = geo.offsets(start[2])
        elif lat.symmetry > 1:  # the states' headings and head_th[hs], where the last state turns to state 0
            off = geo.offsets(lat.theta[: hs + 1])
        else:
            off = geo.offsets(lat.theta)
        seeds = self._seeds(lat, geo, start, rot_w, mode != K.FIXED)
        goal_pos, goal_cost = self._goal_edges(lat, geo, off, goal, inv_v, rot_w, mode)
        max_exp = opts.max_iterations if opts.max_iterations is not None else np.iinfo(np.int64).max
        seed_nodes = np.array([s[0] for s in seeds], dtype=np.int64)
        seed_g = np.array([s[1] for s in seeds], dtype=np.float64)
        status, goal_parent, goal_g, parent, expansions = K.search(
            lat.nx, lat.ny, hs, mode, lat.ddx, lat.ddy, lat.dlen, lat.theta, lat.rot_ccw,
            lat.res, lat.x0, lat.y0, off, geo.rho, geo.radii, geo.reach, geo.obs, geo.ws,
            geo.clearance, inv_v, rot_w, lat.period, goal[0], goal[1], goal[2],
            seed_nodes, seed_g, goal_pos, goal_cost, max_exp,
            *_SCRATCH.get(lat.nx * lat.ny * hs, lat.nx * lat.ny),
        )
        if status == K.LIMIT:
            raise NoPathError("timeout", f"max_iterations={opts.max_iterations} expansions reached before the goal ({lat.nx * lat.ny * hs:,} lattice states)")
        if status != K.FOUND:
            detail = (
                f"searched every reachable state of the {lat.nx}×{lat.ny}×{hs} lattice "
                f"(resolution {lat.res:g} µm, {opts.headings} headings, clearance {geo.clearance:g} µm) "
                f"in {expansions:,} expansions without reaching the goal"
            )
            if not seeds:
                detail = "no in-place rotation from the start heading to a lattice heading is collision-free"
            elif not np.isfinite(goal_cost).any():
                detail = "no lattice node next to the goal can reach it without collision"
            raise NoPathError("exhausted", detail)
        return parent, goal_parent, goal_g, expansions

    # -- start and goal connections ------------------------------------------------------------
    @staticmethod
    def _seeds(lat: Lattice, geo: _Geometry, start, rot_w: float, turns: bool) -> list[tuple[int, float]]:
        """Lattice nodes joined to the exact start and their cost-to-come: ``[(node, g_s)]``.

        The start position is a lattice position. G2/G3 (and free rotation, ``turns``) whose
        start heading is not a lattice heading turn in place to either of the two lattice
        headings around it (modulo the lattice's heading period).
        """
        pos = lat.jstart * lat.nx + lat.istart
        if not turns:
            return [(pos, 0.0)]
        th = start[2]
        period = lat.period
        rel = np.mod(lat.theta[: lat.hs] - th, period)  # counter-clockwise angle to each heading state
        rel = np.where(rel > period - _ANGLE_TOL, rel - period, rel)
        on = np.flatnonzero(np.abs(rel) < _ANGLE_TOL)
        if len(on):
            return [(pos * lat.hs + int(on[0]), 0.0)]
        k_hi = int(np.argmin(rel))  # first heading counter-clockwise
        k_lo = (k_hi - 1) % lat.hs
        d_hi = float(rel[k_hi])
        d_lo = float(rel[k_lo]) - period
        return [
            (pos * lat.hs + k, abs(d) * rot_w)
            for k, d in ((k_hi, d_hi), (k_lo, d_lo))
            if geo.rotation_free(start[0], start[1], th, d)
        ]

    @staticmethod
    def _goal_edges(lat: Lattice, geo: _Geometry, off, goal, inv_v: float, rot_w: float, mode: int):
        """Lattice positions next to the goal and the cost ``(npos, hs)`` of joining it (inf if blocked)."""
        cand = lat.near(goal[0], goal[1])
        xy = np.array([lat.xy(p) for p in cand], dtype=np.float64).reshape(-1, 2)
        head_th = np.ascontiguousarray(lat.theta[: lat.hs]) if lat.symmetry > 1 else lat.theta
        cost = K.goal_costs(
            np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]), mode, head_th, off, geo.local,
            geo.rho, geo.radii, geo.reach, geo.obs, geo.ws, geo.clearance, goal[0], goal[1], goal[2], inv_v, rot_w,
            _POS_TOL * lat.res, lat.period,
        )
        return np.array(cand, dtype=np.int64), cost
