"""Multi-formation planners: several cells moved at once on one rig, each by its own formation,
built on the single-formation planners (registry :data:`planners.MULTI`).

Every planner assigns the goals first (:func:`planners.assignment.assign_goals`, when the
scenario has sites) and returns a :class:`~cellgrip.multicell.MultiPlan` that passes
:func:`~cellgrip.multicell.validate_multi_plan`; ``replan_one`` replans one formation in the
closed loop around the others' reserved trajectories.

* :class:`SequentialPlanner` (the baseline): the cells move one after another; each plans
  statically with the single planner around the others' footprints where they are parked
  (enlarged so that the plan keeps the separation), waits until the one before arrived, then
  drives at full speed. Of up to ``compare_orders`` orders (all of them for up to 4 cells) the
  one with the smallest makespan is kept. When a cell finds no such plan, other orders are tried.
* :class:`PrioritisedPlanner`: the formations plan one after another in space–time (SIPP on the
  A* lattice, :func:`planners.spacetime.plan_on_lattice`) around the trajectories of those
  before them; those not yet planned are parked at their starts.
* :class:`PVDPlanner` (path–velocity decomposition): the static paths of the assignment, each
  timed along its path (:func:`planners.spacetime.schedule_along`: full speed or waits) around
  the formations timed before it; a path that cannot be timed (it runs through where another
  formation stays for ever in that order) is replaced by one round those places.

Priority orders (prioritised, pvd): the longest static plan first, within the precedences the
static paths suggest (:func:`first_order`); when a formation fails, it goes first in the next
order tried (:func:`in_orders`; a bounded number, ``max_orders``).

Units: µm, rad, s.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from cellgrip.errors import NoPathError
from cellgrip.multicell import MultiPlan, MultiProblem, TimedPath
from cellgrip.options import Settings, option
from cellgrip.planning import Plan, PlanningProblem, PlanStats

from .assignment import Assignment, assign_goals
from .astar import HEADINGS
from .spacetime import MARGIN_UM, SearchResult, plan_on_lattice, sample_path, schedule_along


# -- options ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _OrderSettings(Settings):
    max_orders: int = option(8, "orders to try before giving up", ge=1)
    seed: int = option(0, "seed of the shuffled orders tried once moving the failed formation first repeats one",
                       ge=0)


@dataclass(frozen=True)
class SequentialSettings(_OrderSettings):
    """Declared options of :class:`SequentialPlanner`."""

    component: ClassVar[str] = "multi planner sequential"
    compare_orders: int = option(24, "orders whose makespans are compared (every order when there are no more)", ge=1)


@dataclass(frozen=True)
class _SearchSettings(_OrderSettings):
    max_expansions: int = option(2_000_000, "space-time states one formation's search may expand", ge=1)


@dataclass(frozen=True)
class PrioritisedSettings(_SearchSettings):
    """Declared options of :class:`PrioritisedPlanner`."""

    component: ClassVar[str] = "multi planner prioritised"
    resolution_um: float = option(1.0, "lattice spacing, µm (the A* planner's default)", gt=0)
    headings: int = option(8, "lattice headings (= translation directions)", choices=HEADINGS)


@dataclass(frozen=True)
class PVDSettings(_SearchSettings):
    """Declared options of :class:`PVDPlanner`."""

    component: ClassVar[str] = "multi planner pvd"
    sample_um: float = option(0.5, "largest translation between two samples of a path, µm", gt=0)
    turn_step_rad: float = option(math.pi / 4, "largest rotation between two samples of a path, rad", gt=0,
                                  le=math.pi)


# -- shared parts -------------------------------------------------------------------------------------
class _Failed(Exception):
    """Formation ``i`` found no timed path in this order."""

    def __init__(self, i: int, error: NoPathError):
        super().__init__(str(error))
        self.i, self.error = i, error


def _next_order(order: list[int], failed: int, tried: set, rng: np.random.Generator) -> list[int] | None:
    """The failed formation first (last if it already was first), else an untried shuffle."""
    rest = [j for j in order if j != failed]
    nxt = [failed] + rest if order[0] != failed else rest + [failed]
    if tuple(nxt) not in tried:
        return nxt
    if len(tried) >= math.factorial(len(order)):
        return None
    while True:
        nxt = [int(j) for j in rng.permutation(order)]
        if tuple(nxt) not in tried:
            return nxt


def in_orders(first: Sequence[int], settings: _OrderSettings, attempt: Callable[[list[int]], Any]) -> tuple[Any, list]:
    """``attempt(order)`` for orders from ``first`` on until one does not raise :class:`_Failed`;
    returns its result and the orders tried.

    Raises
    ------
    NoPathError
        The last formation's error, when ``settings.max_orders`` orders failed.
    """
    order, tried, failures = list(first), [], []
    rng = np.random.default_rng(settings.seed)
    while order is not None and len(tried) < settings.max_orders:
        tried.append(tuple(order))
        try:
            return attempt(order), tried
        except _Failed as f:
            failures.append(f)
            order = _next_order(order, f.i, set(tried), rng)
    last = failures[-1]
    raise NoPathError(last.error.reason, f"{len(tried)} priority orders tried ({', '.join(map(str, tried))}); "
                                         f"in the last formation {last.i} failed: {last.error.detail}")


def first_order(problem: MultiProblem, asg: Assignment) -> list[int]:
    """The first priority order: longest static plan first, within the precedences the static
    paths suggest. A formation whose path comes too close to another's start should go after it
    (it has left by then), one whose path comes too close to another's goal before it (it is not
    there yet); where these precedences form a cycle the longest plan goes first."""
    n = problem.n
    cost = asg.static_costs_s
    after = np.zeros((n, n), bool)  # after[i, j]: i should be planned after j
    for i, plan in enumerate(asg.plans):
        w = sample_path(plan.waypoints, 1.0, math.pi)[:, :2]
        for j in range(n):
            if j == i:
                continue
            near = problem.reach_um(i) + problem.reach_um(j) + problem.separation_um
            if np.hypot(*(w - problem.scenario.starts[j, :2]).T).min() < near:
                after[i, j] = True
            if np.hypot(*(w - asg.goals[j, :2]).T).min() < near:
                after[j, i] = True
    order: list[int] = []
    left = set(range(n))
    while left:
        free = [i for i in left if not any(after[i, j] for j in left)]
        pick = max(free or left, key=lambda i: (cost[i], -i))
        order.append(pick)
        left.remove(pick)
    return order


def candidate_orders(problem: MultiProblem, asg: Assignment, settings: SequentialSettings) -> list[list[int]]:
    """The orders the sequential baseline compares: every order when there are at most
    ``compare_orders``, else :func:`first_order`, the cells' own order, their reverses and seeded
    shuffles up to ``compare_orders``."""
    n = problem.n
    if math.factorial(n) <= settings.compare_orders:
        return [list(p) for p in itertools.permutations(range(n))]
    first = first_order(problem, asg)
    seen = {}
    for order in (first, list(range(n)), first[::-1], list(range(n))[::-1]):
        seen.setdefault(tuple(order), None)
    rng = np.random.default_rng(settings.seed)
    while len(seen) < settings.compare_orders:
        seen.setdefault(tuple(int(j) for j in rng.permutation(n)), None)
    return [list(o) for o in list(seen)[:settings.compare_orders]]


def finish(problem: MultiProblem, method: str, asg: Assignment, paths: Sequence[TimedPath], t_start: float,
           expansions: int = 0, extra: dict | None = None, sequential: bool = False) -> MultiPlan:
    """The :class:`MultiPlan` of ``paths``: a geometric plan per cell (its path without waits),
    the stats over the whole call since ``t_start`` (``perf_counter``)."""
    plans = tuple(Plan.from_waypoints(problem.single(i, asg.goals[i]), p.geometric(), method, PlanStats(0.0))
                  for i, p in enumerate(paths))
    info = {**asg.to_extra(), "static_cost_s": asg.static_costs_s.tolist(), "waits_s": [p.waits_s() for p in paths],
            **(extra or {})}
    stats = PlanStats(time.perf_counter() - t_start, expansions=int(expansions), extra=info)
    plan = MultiPlan(method, np.asarray(asg.goals, float), asg.sites, tuple(paths), plans, stats)
    if sequential:
        plan = dataclasses.replace(plan, sequential_makespan_s=plan.makespan_s)
    return plan


def parked_at_starts(problem: MultiProblem) -> list[TimedPath]:
    """Every formation parked at its start."""
    return [TimedPath.parked(s) for s in problem.scenario.starts]


def others(reserved: Sequence[TimedPath | None], i: int) -> list[TimedPath | None]:
    """``reserved`` with formation ``i``'s own entry left out."""
    return [None if j == i else r for j, r in enumerate(reserved)]


def plan_in_orders(problem: MultiProblem, asg: Assignment, settings: _OrderSettings,
                   one: Callable[[int, list[TimedPath]], SearchResult]) -> tuple[list[TimedPath], dict]:
    """Formations in priority orders (:func:`first_order` first, then :func:`in_orders`), each
    ``one(i, reserved)`` around the paths of those before it, the others parked at their starts;
    returns the paths and the counters for the stats."""

    def attempt(order: list[int]) -> dict[int, SearchResult]:
        reserved = parked_at_starts(problem)
        found: dict[int, SearchResult] = {}
        for i in order:
            try:
                found[i] = one(i, reserved)
            except NoPathError as exc:
                raise _Failed(i, exc) from None
            reserved[i] = found[i].path
        return found

    found, tried = in_orders(first_order(problem, asg), settings, attempt)
    expansions = [found[i].expansions for i in range(problem.n)]
    return [found[i].path for i in range(problem.n)], {"order": list(tried[-1]), "orders_tried": len(tried),
                                                       "expansions": expansions}


class _MultiPlanner:
    """Options handling shared by the multi planners."""

    name: ClassVar[str]
    Settings: ClassVar[type[Settings]]

    def __init__(self, settings: Settings | None = None, **options: Any):
        self.settings = settings if settings is not None else self.Settings.from_mapping(options)


# -- sequential ---------------------------------------------------------------------------------------
def footprint_obstacles(problem: MultiProblem, i: int, single: PlanningProblem, states: Sequence,
                        extra_um: float = 0.0) -> np.ndarray:
    """``single``'s obstacles and the footprint discs of every other formation ``j`` at
    ``states[j]`` (``None``: left out), enlarged so that a plan keeping ``single``'s clearance
    from them keeps the separation (and ``extra_um`` more), ``(m, 3)``."""
    grow = max(problem.separation_um - single.clearance_um, 0.0) + MARGIN_UM + extra_um
    rows = [np.asarray(single.scenario.obstacles, float).reshape(-1, 3)]
    for j, state in enumerate(states):
        if j == i or state is None:
            continue
        fp = problem.formations[j].footprint()
        rows.append(np.column_stack([fp.at(np.asarray(state, float))[0], fp.discs[:, 2] + grow]))
    return np.vstack(rows)


class SequentialPlanner(_MultiPlanner):
    """The cells one after another, in the best of several orders (see the module docstring)."""

    name = "sequential"
    Settings = SequentialSettings
    one_at_a_time = True
    """Moves one cell at a time: in closed loop a formation that will arrive late delays those
    waiting to follow it (:class:`cellgrip.episode.multi.MultiEpisodeRunner`)."""

    def plan(self, problem: MultiProblem) -> MultiPlan:
        """Every cell in turn: a static plan around the others parked, at full speed once the one
        before arrived; of the orders :func:`candidate_orders` gives, the one with the smallest
        makespan (a fair baseline: which cell goes first changes the detours around the others).
        Raises :class:`NoPathError` when no order tried works."""
        t_start = time.perf_counter()
        asg = assign_goals(problem)
        best, tried, failed = None, 0, None
        for order in candidate_orders(problem, asg, self.settings):
            tried += 1
            try:
                paths = self._in_order(problem, asg, order)
            except _Failed as f:
                failed = f
                continue
            makespan = max(p.end_s for p in paths)
            if best is None or makespan < best[0] - 1e-9:
                best = (makespan, paths, order)
        if best is None:
            raise NoPathError(failed.error.reason, f"{tried} orders tried; in the last formation {failed.i} failed: "
                                                   f"{failed.error.detail}")
        return finish(problem, self.name, asg, best[1], t_start, extra={"order": list(best[2]), "orders_tried": tried},
                      sequential=True)

    @staticmethod
    def _in_order(problem: MultiProblem, asg: Assignment, order: Sequence[int]) -> list[TimedPath]:
        import planners

        base = problem.scenario.base
        parked = list(problem.scenario.starts)
        paths: list[TimedPath | None] = [None] * problem.n
        t = 0.0
        for i in order:
            single = problem.single(i, asg.goals[i])
            obs = footprint_obstacles(problem, i, single, parked)
            try:
                plan = planners.solve(dataclasses.replace(single, scenario=single.scenario.replace(obstacles=obs)),
                                      problem.planner)
            except NoPathError as exc:
                raise _Failed(i, NoPathError(exc.reason, f"around the other formations parked: {exc.detail}")) from None
            moving = TimedPath.at_full_speed(plan.waypoints, base.speed_um_s, base.omega_rad_s, t)
            paths[i] = TimedPath(np.vstack([plan.waypoints[:1], moving.waypoints]),
                                 np.concatenate([[0.0], moving.times])) if t > 0 else moving
            parked[i] = plan.waypoints[-1]
            t = moving.end_s
        return paths

    def replan_one(self, problem: MultiProblem, i: int, single: PlanningProblem, t0_s: float,
                   reserved: Sequence[TimedPath | None]) -> TimedPath:
        """A static plan from ``single`` around the others where they are at ``t0_s`` (or, when
        they block every way, around ``single``'s obstacles only), driven at full speed from
        ``t0_s`` with waits where a reserved path would come too close."""
        import planners

        states = [None if r is None else r.state_at(t0_s) for r in others(reserved, i)]
        obs = footprint_obstacles(problem, i, single, states)
        try:
            plan = planners.solve(dataclasses.replace(single, scenario=single.scenario.replace(obstacles=obs)),
                                  problem.planner)
        except NoPathError:
            plan = planners.solve(single, problem.planner)
        return schedule_along(problem, i, plan.waypoints, t0_s, others(reserved, i)).path


# -- prioritised, in space-time -----------------------------------------------------------------------
class PrioritisedPlanner(_MultiPlanner):
    """Prioritised planning in space–time by SIPP on the A* lattice (see the module docstring)."""

    name = "prioritised"
    Settings = PrioritisedSettings

    def _search(self, problem: MultiProblem, i: int, single: PlanningProblem, t0_s: float,
                reserved: Sequence[TimedPath | None]) -> SearchResult:
        o = self.settings
        return plan_on_lattice(problem, i, single, t0_s, others(reserved, i), o.resolution_um, o.headings,
                               o.max_expansions)

    def plan(self, problem: MultiProblem) -> MultiPlan:
        """Formations in priority order, each the earliest timed path around those before it."""
        t_start = time.perf_counter()
        asg = assign_goals(problem)
        singles = [problem.single(i, asg.goals[i]) for i in range(problem.n)]
        paths, extra = plan_in_orders(problem, asg, self.settings,
                                      lambda i, reserved: self._search(problem, i, singles[i], 0.0, reserved))
        return finish(problem, self.name, asg, paths, t_start, sum(extra["expansions"]), extra)

    def replan_one(self, problem: MultiProblem, i: int, single: PlanningProblem, t0_s: float,
                   reserved: Sequence[TimedPath | None]) -> TimedPath:
        """Formation ``i``'s earliest timed path from ``single``'s start at ``t0_s`` around
        ``single``'s obstacles and the ``reserved`` paths."""
        return self._search(problem, i, single, t0_s, reserved).path


# -- path-velocity decomposition ----------------------------------------------------------------------
class PVDPlanner(_MultiPlanner):
    """Static paths, then a schedule along each (see the module docstring)."""

    name = "pvd"
    Settings = PVDSettings

    def _schedule(self, problem: MultiProblem, i: int, waypoints, t0_s: float,
                  reserved: Sequence[TimedPath | None]) -> SearchResult:
        o = self.settings
        return schedule_along(problem, i, waypoints, t0_s, others(reserved, i), o.sample_um, o.turn_step_rad,
                              o.max_expansions)

    def plan(self, problem: MultiProblem) -> MultiPlan:
        """The assignment's static paths, each timed around those timed before it; a formation
        whose path cannot be timed (it runs through where another waits for ever in this order:
        at its start, not yet timed, or parked at its goal) takes a static path round those
        places instead."""
        t_start = time.perf_counter()
        asg = assign_goals(problem)
        rerouted: dict[int, bool] = {}

        def one(i: int, reserved: list[TimedPath]) -> SearchResult:
            try:
                rerouted[i] = False
                return self._schedule(problem, i, asg.plans[i].waypoints, 0.0, reserved)
            except NoPathError:
                path = self._round_the_parked(problem, i, asg.goals[i], reserved, self.settings.sample_um)
                rerouted[i] = True
                return self._schedule(problem, i, path, 0.0, reserved)

        timed, extra = plan_in_orders(problem, asg, self.settings, one)
        extra["rerouted"] = sorted(i for i, r in rerouted.items() if r)
        return finish(problem, self.name, asg, timed, t_start, sum(extra["expansions"]), extra)

    @staticmethod
    def _round_the_parked(problem: MultiProblem, i: int, goal, reserved: Sequence[TimedPath],
                          sample_um: float) -> np.ndarray:
        """Formation ``i``'s static path round the other formations where their reserved paths
        end (they stay there for ever), with the margin the schedule's check of a motion between
        samples ``sample_um`` apart needs."""
        import planners

        single = problem.single(i, goal)
        ends = [None if j == i else r.waypoints[-1] for j, r in enumerate(reserved)]
        obs = footprint_obstacles(problem, i, single, ends, 0.5 * sample_um + 1e-3)
        return planners.solve(dataclasses.replace(single, scenario=single.scenario.replace(obstacles=obs)),
                              problem.planner).waypoints

    def replan_one(self, problem: MultiProblem, i: int, single: PlanningProblem, t0_s: float,
                   reserved: Sequence[TimedPath | None]) -> TimedPath:
        """A static plan from ``single``, timed from ``t0_s`` around the ``reserved`` paths; when it
        cannot be timed (it runs through where another formation stays for ever), a static plan
        round the places where the reserved paths end, timed so."""
        import planners

        plan = planners.solve(single, problem.planner)
        try:
            return self._schedule(problem, i, plan.waypoints, t0_s, reserved).path
        except NoPathError:
            ends = [None if j == i or r is None else r.waypoints[-1] for j, r in enumerate(reserved)]
            obs = footprint_obstacles(problem, i, single, ends, 0.5 * self.settings.sample_um + 1e-3)
            path = planners.solve(dataclasses.replace(single, scenario=single.scenario.replace(obstacles=obs)),
                                  problem.planner).waypoints
            return self._schedule(problem, i, path, t0_s, reserved).path


__all__ = ["PVDPlanner", "PVDSettings", "PrioritisedPlanner", "PrioritisedSettings", "SequentialPlanner",
           "SequentialSettings", "finish", "footprint_obstacles", "first_order", "in_orders", "plan_in_orders"]
