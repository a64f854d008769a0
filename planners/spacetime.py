"""Planning in space–time around other formations' reserved trajectories.

* :class:`Reservations`: the reserved :class:`~cellgrip.multicell.TimedPath` of other formations
  as piecewise-linear motions of discs, each with the distance our centre must keep from it so
  that the footprints keep the separation: their footprint's discs while they stand still or
  translate, their bounding disc (:meth:`~cellgrip.multicell.MultiProblem.reach_um`) while they
  turn, against our footprint's discs when our heading is fixed (G4/G6), else against our
  bounding disc. A reserved formation is at its first waypoint before its path starts and parked
  at its last after it ends.
* :func:`plan_on_lattice`: Safe Interval Path Planning (SIPP, Phillips & Likhachev 2011) on the
  single A* lattice (:class:`planners.timed_lattice.TimedLattice`): each lattice position has the
  safe intervals in which no reserved disc comes too close (computed exactly from the reserved
  motions); a search state is a lattice state in one of them; waits are allowed anywhere; the
  heuristic is the exact static cost-to-go on the lattice; the goal is reached in its last safe
  interval, which never ends (the formation parks there).
* :func:`schedule_along`: the same search along one fixed path (path–velocity decomposition):
  the path sampled every ``sample_um`` µm and every rotation step, advancing at full speed or
  waiting at a sample.

The motion along a translation is checked conservatively: the centre stays within half the
motion's length of its midpoint, so the disc of that much larger radius about the midpoint must
be free of reserved discs for the whole motion. Rotations in place do not move the centre.
Durations are Eq. 6's physical times ``L/v + |Δθ|/ω``. The compiled search is
:mod:`planners.spacetime_kernels`.

Units: µm, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from cellgrip.errors import NoPathError
from cellgrip.multicell import MultiProblem, TimedPath, motion_durations_s
from cellgrip.planning import PlanningProblem
from cellgrip.units import wrap_angle

from . import spacetime_kernels as SK
from .timed_lattice import TimedLattice

MARGIN_UM = 1e-4
"""Added to every conflict distance, µm: rounding never brings two footprints below the separation."""

GRID_CELL_UM = 4.0
"""Cell of the grid that finds the reserved segments near a point, µm."""

_SAME = 1e-12


# -- reservations ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Reservations:
    """Reserved disc motions ``seg (m, 7)``, rows ``[t_a, t_b, x_a, y_a, u_x, u_y, r]`` (see
    :mod:`planners.spacetime_kernels`): where our centre must not come within ``r``."""

    seg: np.ndarray

    @classmethod
    def of(cls, problem: MultiProblem, i: int, reserved: Sequence[TimedPath | None],
           heading: float | None = None) -> "Reservations":
        """What formation ``i`` must keep clear of: every ``reserved[j]`` that is not ``None``.

        Each disc of theirs (radius ``r``) keeps ``separation_um`` from each disc of ours (offset
        ``o_k`` from our centre, radius ``r_k``) when our centre keeps ``r + r_k +
        separation_um`` from their disc's centre less ``o_k``. Their discs are their footprint's
        while they stand still or translate (the footprint moves rigidly), their bounding disc
        (``reach_um(j)``) while they turn; ours are our footprint's when our ``heading`` (rad) is
        fixed (G4/G6), else our bounding disc (``reach_um(i)``, at our centre).
        """
        sep = problem.separation_um + MARGIN_UM
        ours = problem.formations[i].footprint()
        if heading is not None:
            our_off, our_r = ours.at(np.array([0.0, 0.0, heading]))[0], ours.discs[:, 2]
        else:
            our_off, our_r = np.zeros((1, 2)), np.array([problem.reach_um(i)])
        rows = [np.zeros((0, 7))]
        for j, path in enumerate(reserved):
            if path is None or j == i:
                continue
            fp = problem.formations[j].footprint()
            rigid, turning = _pieces(path)
            c, sn = np.cos(rigid[:, 4]), np.sin(rigid[:, 4])
            loc = fp.discs[:, :2]
            their = np.stack([c[:, None] * loc[None, :, 0] - sn[:, None] * loc[None, :, 1],
                              sn[:, None] * loc[None, :, 0] + c[:, None] * loc[None, :, 1]], axis=-1)
            rows.append(_pair_rows(rigid, their, fp.discs[:, 2], our_off, our_r, sep))
            rows.append(_pair_rows(turning, np.zeros((len(turning), 1, 2)), np.array([problem.reach_um(j)]), our_off,
                                   our_r, sep))
        return cls(np.ascontiguousarray(np.vstack(rows), float))


def _pair_rows(pieces: np.ndarray, their_off: np.ndarray, their_r: np.ndarray, our_off: np.ndarray,
               our_r: np.ndarray, sep: float) -> np.ndarray:
    """Rows for every piece ``[t_a, t_b, x, y, θ, u_x, u_y]`` ``(m, 7)``, their disc (offsets
    ``(m, d, 2)`` at the piece's heading, radii ``(d,)``) and our disc (``(k, 2)``, ``(k,)``)."""
    m, d, k = len(pieces), len(their_r), len(our_r)
    if m == 0:
        return np.zeros((0, 7))
    centre = pieces[:, None, None, 2:4] + their_off[:, :, None, :] - our_off[None, None, :, :]
    r = np.broadcast_to(their_r[None, :, None] + our_r[None, None, :] + sep, (m, d, k))
    t = np.broadcast_to(pieces[:, None, None, :2], (m, d, k, 2))
    u = np.broadcast_to(pieces[:, None, None, 5:7], (m, d, k, 2))
    return np.concatenate([t, centre, u, r[..., None]], axis=-1).reshape(-1, 7)


def _pieces(path: TimedPath) -> tuple[np.ndarray, np.ndarray]:
    """One reserved path as the pieces in which its footprint moves rigidly (standing still:
    before it starts, at every wait, parked at its end for ever; or translating at a fixed
    heading) and those in which it turns, rows ``[t_a, t_b, x_a, y_a, θ, u_x, u_y]``."""
    w, t = path.waypoints, path.times
    rigid: list[list[float]] = [[-np.inf, t[0], *w[0], 0.0, 0.0]]
    turning: list[list[float]] = []
    for k in range(len(w) - 1):
        span = t[k + 1] - t[k]
        if span <= 0:
            continue
        d = w[k + 1] - w[k]
        if np.all(np.abs(d) <= _SAME):
            last = rigid[-1]
            if last[1] == t[k] and last[5] == last[6] == 0.0 and np.all(np.abs(np.array(last[2:5]) - w[k]) <= _SAME):
                last[1] = t[k + 1]  # one still piece
            else:
                rigid.append([t[k], t[k + 1], *w[k], 0.0, 0.0])
            continue
        row = [t[k], t[k + 1], *w[k], d[0] / span, d[1] / span]
        (rigid if abs(float(wrap_angle(d[2]))) <= _SAME else turning).append(row)
    last = rigid[-1]
    if last[1] == t[-1] and last[5] == last[6] == 0.0 and np.all(np.abs(np.array(last[2:5]) - w[-1]) <= _SAME):
        last[1] = np.inf
    else:
        rigid.append([t[-1], np.inf, *w[-1], 0.0, 0.0])
    return np.array(rigid, float).reshape(-1, 7), np.array(turning, float).reshape(-1, 7)


# -- the search -------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SearchGraph:
    """A graph of timed motions for :func:`sipp` (the arrays of :func:`planners.spacetime_kernels.sipp`).

    ``states`` are the states ``(S, 3)`` (µm, rad), ``goal`` the exact goal state, reached from
    the states with a finite ``join_s`` (s) along the waypoints ``tail(state)``.
    """

    px: np.ndarray
    py: np.ndarray
    state_pos: np.ndarray
    states: np.ndarray
    indptr: np.ndarray
    tgt: np.ndarray
    dur: np.ndarray
    cost_to_go_s: np.ndarray
    join_s: np.ndarray
    goal: tuple[float, float, float]
    half_step_um: float
    tail: Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SearchResult:
    """A timed path and what the search did."""

    path: TimedPath
    expansions: int
    waits_s: float


def sipp(graph: SearchGraph, start, seeds: tuple[np.ndarray, np.ndarray], reserved: Reservations, t0_s: float,
         speed_um_s: float, omega_rad_s: float, max_expansions: int) -> SearchResult:
    """The earliest arrival at ``graph.goal`` from the exact ``start`` state at ``t0_s``.

    Raises
    ------
    NoPathError
        ``start_in_collision`` (a reserved formation is too close at ``t0_s``),
        ``goal_in_collision`` (one never leaves the goal), ``timeout`` (``max_expansions``) or
        ``exhausted``.
    """
    seg = reserved.seg
    grid, cells, rows = segment_grid(seg, graph.px, graph.py, 2.0 * graph.half_step_um, t0_s)
    ptr, lo, hi, clear = SK.point_intervals(graph.px, graph.py, seg, t0_s, 2.0 * graph.half_step_um, *grid, cells, rows)
    gx, gy = graph.goal[0], graph.goal[1]
    one = (gx - 0.5, gy - 0.5, 1.0, 1, 1, np.array([0, len(seg)]), np.arange(len(seg)))  # a cell with every segment
    gptr, glo, ghi, _ = SK.point_intervals(np.array([gx]), np.array([gy]), seg, t0_s, 0.0, *one)
    if gptr[1] == 0 or ghi[-1] < np.inf:
        raise NoPathError("goal_in_collision", "another formation's reserved path ends within the separation of the goal")
    counts = np.diff(ptr)[graph.state_pos]
    sbase = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    sstate = np.repeat(np.arange(len(counts)), counts)
    status, expansions, goal_t, goal_parent, goal_dep, g, parent, dep = SK.sipp(
        graph.indptr, graph.tgt, graph.dur, graph.state_pos, graph.px, graph.py, graph.cost_to_go_s, ptr, lo, hi,
        clear, sbase, sstate, seg, np.array(grid, float), cells, rows, seeds[0], seeds[1], float(t0_s), graph.join_s,
        gx, gy, float(glo[-1]), int(max_expansions))
    if status == SK.START_BLOCKED:
        raise NoPathError("start_in_collision", f"another formation's reserved path is within the separation of the start "
                                                f"at t = {t0_s:.3f} s")
    if status == SK.LIMIT:
        raise NoPathError("timeout", f"max_expansions={max_expansions} space-time states expanded before the goal")
    if status != SK.FOUND:
        raise NoPathError("exhausted", f"no timed path around the reserved formations ({expansions:,} space-time states "
                                       "expanded)")
    chain = SK.walk_back(goal_parent, parent)
    states = graph.states[sstate[chain]]
    tail = graph.tail(states[-1]) if len(chain) else np.zeros((0, 3))
    path = assemble(start, t0_s, states, g[chain], dep[chain], tail, goal_dep, speed_um_s, omega_rad_s)
    return SearchResult(path, int(expansions), path.waits_s())


def segment_grid(seg: np.ndarray, px: np.ndarray, py: np.ndarray, extra_um: float, t_min: float):
    """The :func:`planners.spacetime_kernels.segment_grid` over the points ``(px, py)``: its
    ``(x0, y0, cell, nx, ny)`` and the cells' segment lists."""
    cell = GRID_CELL_UM
    x0, y0 = float(px.min()) - cell, float(py.min()) - cell
    nx = int((px.max() - x0) // cell) + 2
    ny = int((py.max() - y0) // cell) + 2
    cells, rows = SK.segment_grid(seg, extra_um, t_min, x0, y0, cell, nx, ny)
    return (x0, y0, cell, nx, ny), cells, rows


# -- timed paths --------------------------------------------------------------------------------------
def assemble(start, t0_s: float, states, arrive_s, leave_s, tail, tail_leave_s: float, speed_um_s: float,
             omega_rad_s: float) -> TimedPath:
    """The timed path from ``start`` at ``t0_s`` through ``states`` (arriving at ``arrive_s``,
    having left the one before at ``leave_s``), then along ``tail`` from ``tail_leave_s`` at
    full speed: a wait is a repeated waypoint, headings are unwrapped along the path,
    collinear motions without a wait between are merged, and no motion is faster than Eq. 6."""
    tail = np.asarray(tail, float).reshape(-1, 3)
    pts = np.vstack([np.reshape(start, (1, 3)), np.reshape(states, (-1, 3)), tail]).astype(float)
    pts[:, 2] = pts[0, 2] + np.concatenate([[0.0], np.cumsum(wrap_angle(np.diff(pts[:, 2])))])
    k, m = len(arrive_s), len(tail)
    # motion j into pts[j + 1]: a wait at pts[j] until it leaves, then the move (the tail's at full speed)
    leave = np.concatenate([np.asarray(leave_s, float), [tail_leave_s] * min(m, 1), np.full(max(m - 1, 0), -np.inf)])
    arrive = np.concatenate([np.asarray(arrive_s, float), np.full(m, -np.inf)])
    idx = np.concatenate([[0], np.column_stack([np.arange(k + m), np.arange(1, k + m + 1)]).ravel()])
    w = pts[idx]
    times = np.concatenate([[float(t0_s)], np.column_stack([leave, arrive]).ravel()])
    done = np.concatenate([[0.0], np.cumsum(motion_durations_s(w, speed_um_s, omega_rad_s))])
    times = np.maximum.accumulate(times - done) + done  # never faster than Eq. 6 (and the tail at full speed)
    same = np.all(np.abs(np.diff(w, axis=0)) <= _SAME, axis=1) & (np.diff(times) <= _SAME)
    keep = np.concatenate([[True], ~same])
    return merge_collinear(TimedPath(w[keep], times[keep]), speed_um_s, omega_rad_s)


def merge_collinear(path: TimedPath, speed_um_s: float, omega_rad_s: float) -> TimedPath:
    """``path`` without the waypoints inside a straight translation at full speed (none at a wait,
    and none where a motion is slower than full speed, so every instant keeps its state)."""
    w, t = path.waypoints, path.times
    if len(w) < 3:
        return path
    d = np.diff(w, axis=0)
    full = np.abs(np.diff(t) - motion_durations_s(w, speed_um_s, omega_rad_s)) <= 1e-9
    length = np.hypot(d[:, 0], d[:, 1])
    pure = (length > _SAME) & (np.abs(d[:, 2]) <= _SAME) & full
    a, b = d[:-1], d[1:]
    cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    ahead = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] > 0
    straight = pure[:-1] & pure[1:] & (cross <= 1e-9 * length[:-1] * length[1:]) & ahead
    if not straight.any():
        return path
    keep = np.ones(len(w), bool)
    keep[1:-1] = ~straight
    return TimedPath(w[keep], t[keep])


# -- on the lattice -------------------------------------------------------------------------------
def lattice_graph(single: PlanningProblem, resolution_um: float = 1.0,
                  headings: int = 8) -> tuple[SearchGraph, TimedLattice]:
    """The :class:`SearchGraph` of ``single``'s lattice, joined to its goal."""
    lat = TimedLattice.of(single, resolution_um, headings)
    conn = lat.goal(single)
    graph = SearchGraph(lat.px, lat.py, lat.state_pos, lat.states_xyth(np.arange(lat.n_states)), lat.indptr, lat.tgt,
                        lat.dur, conn.cost_to_go_s, conn.join_s, conn.goal, lat.half_step_um,
                        lambda s: lat.goal_tail(s, conn.goal))
    return graph, lat


def plan_on_lattice(problem: MultiProblem, i: int, single: PlanningProblem, t0_s: float,
                    reserved: Sequence[TimedPath | None], resolution_um: float = 1.0, headings: int = 8,
                    max_expansions: int = 2_000_000) -> SearchResult:
    """Formation ``i``'s earliest timed path from ``single``'s start at ``t0_s`` to its goal on the
    lattice, around ``single``'s obstacles and ``reserved`` (see :func:`sipp`)."""
    graph, lat = lattice_graph(single, resolution_um, headings)
    seeds = lat.seeds(single)
    if not len(seeds[0]):
        raise NoPathError("exhausted", "no in-place rotation from the start heading to a lattice heading is "
                                       "collision-free")
    if not np.isfinite(graph.cost_to_go_s[seeds[0]]).any():
        raise NoPathError("exhausted", "the goal cannot be reached on the lattice even without the other formations")
    sc = single.scenario
    heading = None if single.turns else float(sc.start[2])
    return sipp(graph, sc.start, seeds, Reservations.of(problem, i, reserved, heading), t0_s, sc.speed_um_s,
                sc.omega_rad_s, max_expansions)


# -- along a fixed path ----------------------------------------------------------------------------
def sample_path(waypoints, sample_um: float, turn_step_rad: float) -> np.ndarray:
    """States along ``waypoints`` ``(m, 3)``: every motion cut into equal pieces of at most
    ``sample_um`` µm of translation and ``turn_step_rad`` of rotation (the waypoints kept)."""
    w = np.asarray(waypoints, float).reshape(-1, 3)
    d = np.diff(w, axis=0)
    d[:, 2] = wrap_angle(d[:, 2])
    n = np.maximum(np.ceil(np.hypot(d[:, 0], d[:, 1]) / sample_um - 1e-9),
                   np.ceil(np.abs(d[:, 2]) / turn_step_rad - 1e-9)).clip(min=1).astype(np.int64)
    motion = np.repeat(np.arange(len(d)), n)
    step = np.arange(len(motion)) - np.repeat(np.cumsum(n) - n, n) + 1  # 1 .. n within each motion
    f = (step / n[motion])[:, None]
    return np.vstack([w[:1], w[motion] + f * d[motion]])


def schedule_along(problem: MultiProblem, i: int, waypoints, t0_s: float, reserved: Sequence[TimedPath | None],
                   sample_um: float = 0.5, turn_step_rad: float = math.pi / 4,
                   max_expansions: int = 2_000_000) -> SearchResult:
    """The earliest timing of formation ``i`` along the fixed ``waypoints`` from ``t0_s``: full
    speed or a wait at a sample, around ``reserved`` (a 1-D :func:`sipp`)."""
    base = problem.scenario.base
    v, w = base.speed_um_s, base.omega_rad_s
    s = sample_path(waypoints, sample_um, turn_step_rad)
    m = len(s)
    dur = motion_durations_s(s, v, w)
    indptr = np.concatenate([np.arange(m), [m - 1]]).astype(np.int64)
    to_go = np.concatenate([np.cumsum(dur[::-1])[::-1], [0.0]])
    join = np.full(m, np.inf)
    join[-1] = 0.0
    steps = np.hypot(*np.diff(s[:, :2], axis=0).T)
    graph = SearchGraph(np.ascontiguousarray(s[:, 0]), np.ascontiguousarray(s[:, 1]), np.arange(m), s, indptr,
                        np.arange(1, m, dtype=np.int64), np.ascontiguousarray(dur), to_go, join, tuple(s[-1]),
                        0.5 * float(steps.max()) if len(steps) else 0.0, lambda st: np.zeros((0, 3)))
    heading = float(s[0, 2]) if np.all(np.abs(s[:, 2] - s[0, 2]) <= _SAME) else None
    return sipp(graph, s[0], (np.array([0], np.int64), np.array([0.0])), Reservations.of(problem, i, reserved, heading),
                t0_s, v, w, max_expansions)


__all__ = ["MARGIN_UM", "Reservations", "SearchGraph", "SearchResult", "assemble", "lattice_graph", "merge_collinear",
           "plan_on_lattice", "sample_path", "schedule_along", "sipp"]
