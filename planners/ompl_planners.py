"""Sampling-based planners from OMPL 2.x: ``rrtstar``, ``prmstar`` and ``prm``.

They solve the same :class:`cellgrip.planning.PlanningProblem` as the lattice A* and return a
:class:`cellgrip.planning.Plan` that passes :func:`cellgrip.planning.validate_plan`.

State spaces and cost
---------------------
* G2/G3 plan in SE(2). An edge ``s0 → s1`` means the executable move *rotate in place to
  face s1, translate along the heading, rotate to θ1* (:mod:`planners._motion`), and the
  optimisation objective is Eq. 6 of that move, ``L/v + (|Δθ_a| + |Δθ_b|)/ω``. OMPL's
  ``PathLengthOptimizationObjective`` would instead weigh yaw by 0.5 and straight-line SE(2)
  interpolation, which is neither Eq. 6 nor executable. The move is not symmetric (the reverse
  move faces the other way), so the objective says so and RRT* accounts for it; PRM's roadmap
  is undirected, so its motion validator accepts an edge only if both directions are valid and
  the query is a directed shortest-path search with the directed costs.
* G4/G6 gripping an oriented (non-round) cell (``problem.free_rotation``) plan in SE(2) too:
  an edge ``s0 → s1`` is *translate at θ0, then rotate in place to θ1*, with the symmetric
  Eq. 6 cost ``L/v + |Δθ|/ω``; its validity is not symmetric (PRM checks both directions).
* G4/G6 with a round cell plan in R² at the start heading; the objective is ``L/v``.

Every state and motion is checked with :class:`planners._motion.MotionChecker`: exact footprint
sweeps from :mod:`cellgrip.motion` (behind a sound bounding-disc pre-test), the same footprint
model A* uses, so the tree or roadmap contains executable edges only.

After solving, the path is simplified: for RRT* OMPL's ``PathSimplifier`` (vertex reduction,
partial shortcuts) with the same objective, then for every planner a shortcut search over points along the path in the
executable model (:func:`planners._motion.improve_path`); each step is kept only if its Eq. 6
cost is lower. G2/G3 paths are finally written as rotate-in-place and translate-along-heading
waypoints, and the Plan's cost is Eq. 6 recomputed on them.

Options (``problem.options``, declared in :class:`OMPLSettings`; ``cellgrip options planner rrtstar``)
-----------------------------------------------------------------------------------------------------
``time_limit_s`` (float, (0, 3600], default 1.0)
    Wall-clock budget of the OMPL solve, s (simplification comes on top).
``max_iterations`` (int ≥ 1, default none)
    Budget in planner iterations (termination-condition checks, about one per sample). A run
    ends when either budget is spent. With a ``seed``, a run ended by ``max_iterations`` is
    reproducible; a run ended by the clock is not (how many samples fit depends on the CPU).
``seed`` (int in [0, 2**32 − 2], default none)
    Seeds OMPL's random number generator (as ``seed + 1``; OMPL refuses 0) before the planner,
    its samplers and the path simplifier are created.
``simplify`` (bool, default True)
    Run the simplification above.
``range_um`` (float > 0, default OMPL's choice)
    RRT* maximum extension per step, in the SE(2)/R² metric of OMPL.
``goal_bias`` (float in [0, 1], default 0.05)
    RRT* probability of sampling the goal.
``rewire_factor`` (float in (0, 10], default 1.1, OMPL's)
    RRT* rewiring radius factor (how many neighbours each new state is connected to).
``verbose`` (bool, default False)
    Let OMPL print its Info lines (warnings and errors always show).

Failures raise :class:`cellgrip.errors.NoPathError`: ``start_in_collision`` /
``goal_in_collision`` from :meth:`PlanningProblem.check_endpoints`; ``timeout`` when the time
limit ran out without a path, ``exhausted`` when the iteration budget did (sampling-based
planners cannot prove that no path exists, so both mean "none found within the budget").

No OMPL object lives at module scope: every plan builds and drops its own, and only plain
numbers leave :meth:`plan`, so nanobind reports no leaks at interpreter exit.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from cellgrip.errors import NoPathError
from cellgrip.options import Settings, option
from cellgrip.planning import Plan, PlanningProblem, PlanStats, path_gap_for

from ._motion import CostModel, MotionChecker, executable_waypoints, improve_path, wrap

@dataclass(frozen=True)
class OMPLSettings(Settings):
    """Declared options of the OMPL planners (see the module docstring).

    ``range_um``, ``goal_bias`` and ``rewire_factor`` tune RRT* only; PRM and PRM* accept and
    ignore them, so that one options table serves the three planners.
    """

    component = "planner ompl"
    time_limit_s: float = option(1.0, "wall-clock budget of the OMPL solve, s", gt=0, le=3600)
    max_iterations: int | None = option(None, "budget in planner iterations (about one per sample); none: no limit",
                                        kind=int, ge=1, none_ok=True)
    seed: int | None = option(None, "seed of OMPL's random number generator; none: OMPL's own",
                              kind=int, ge=0, le=2**32 - 2, none_ok=True)
    simplify: bool = option(True, "shortcut the path in the executable model after solving")
    range_um: float | None = option(None, "RRT* maximum extension per step, µm; none: OMPL's choice",
                                    kind=float, gt=0, none_ok=True)
    goal_bias: float = option(0.05, "RRT* probability of sampling the goal", ge=0, le=1)
    rewire_factor: float = option(1.1, "RRT* rewiring radius factor", gt=0, le=10)
    verbose: bool = option(False, "let OMPL print its Info lines")


def _settings_for(name: str) -> type[OMPLSettings]:
    """A subclass of :class:`OMPLSettings` whose messages name ``planner <name>``."""
    return dataclass(frozen=True)(type(f"{name.upper()}Settings", (OMPLSettings,), {"component": f"planner {name}"}))


class _Budget:
    """A termination test counting its calls and watching the clock."""

    def __init__(self, time_limit_s: float, max_iterations: int | None):
        self.deadline = time.perf_counter() + time_limit_s
        self.max_iterations = max_iterations
        self.calls = 0
        self.reason: str | None = None

    def __call__(self) -> bool:
        """Count one iteration; ``True`` once a budget is spent."""
        if self.reason is not None:
            return True
        self.calls += 1
        return self.expired()

    def expired(self) -> bool:
        """``True`` once a budget is spent (does not count an iteration)."""
        if self.reason is None:
            if self.max_iterations is not None and self.calls >= self.max_iterations + 1:
                self.reason = "exhausted"
            elif time.perf_counter() >= self.deadline:
                self.reason = "timeout"
        return self.reason is not None


def _ompl():
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    return ob, og, ou


def _state_tuple(state, se2: bool, theta: float) -> tuple[float, float, float]:
    if se2:
        return (state.getX(), state.getY(), state.getYaw())
    return (state[0], state[1], theta)


class _OMPLPlanner:
    """Common driver of the OMPL planners (see the module docstring)."""

    name = "ompl"
    algorithm = ""
    Settings: type[OMPLSettings] = OMPLSettings

    def plan(self, problem: PlanningProblem) -> Plan:
        """Plan a path; see the module docstring for options and failures.

        Raises
        ------
        OptionError
            For an unknown option or one out of range.
        NoPathError
            When the start or goal collides, or no path was found within the budget.
        """
        opts = self.Settings.from_mapping(problem.options).to_dict()
        problem.check_endpoints()
        t0 = time.perf_counter()
        ob, og, ou = _ompl()
        ou.setLogLevel(ou.LogLevel.LOG_INFO if opts["verbose"] else ou.LogLevel.LOG_WARN)
        if opts["seed"] is not None:
            level = ou.getLogLevel()
            ou.setLogLevel(ou.LogLevel.LOG_NONE)  # reseeding between plans is intended here
            ou.RNG.setSeed(int(opts["seed"]) + 1)
            ou.setLogLevel(level)
        raw, info = self._solve(problem, opts, ob, og)
        solve_s = time.perf_counter() - t0
        cost = CostModel.of(problem)
        checker = info["checker"]
        sc = problem.scenario
        raw_cost = info.get("tree_cost_s", cost.path_s(raw))  # the path as the planner returned it
        states, states_cost = raw, cost.path_s(raw)
        if opts["simplify"] and len(raw) > 2:
            states, states_cost = improve_path(raw, checker, cost, sc.start, sc.goal)
        waypoints = executable_waypoints(states, problem.heading_motion, sc.start, sc.goal, problem.free_rotation)
        gap = path_gap_for(problem, waypoints)
        if gap < problem.clearance_um - 1e-9:  # pragma: no cover - a bug, not a planning outcome
            raise RuntimeError(f"{self.name}: internal error, output path gap {gap:.6f} µm < clearance {problem.clearance_um} µm")
        stats = PlanStats(
            wall_time_s=time.perf_counter() - t0,
            expansions=0,
            samples=info["samples"],
            iterations=info["iterations"],
            status="exact",
            extra={
                "ompl_status": info["status"],
                "solve_time_s": solve_s,
                "raw_cost_s": raw_cost,
                "ompl_simplified_cost_s": info.get("ompl_simplified_cost_s", raw_cost),
                "shortcut_cost_s": states_cost,
                "raw_states": len(raw),
                "state_space": "SE2" if problem.turns else "R2",
                "exact_checks": checker.n_exact,
                "pretest_checks": checker.n_quick,
                "seed": opts["seed"],
                "min_gap_um": gap,
            },
        )
        return Plan.from_waypoints(problem, waypoints, self.name, stats)

    # -- OMPL set-up ----------------------------------------------------------------------------
    def _setup(self, problem: PlanningProblem, ob, symmetric_edges: bool):
        """Space information and problem definition of ``problem`` with the Eq. 6 objective.

        ``symmetric_edges``: accept an SE(2) motion only if both directions are valid (PRM's
        undirected roadmap). Returns ``(si, pdef, objective, checker, keep, se2, theta0)``;
        ``keep`` holds the OMPL objects that must stay alive while OMPL uses them.

        Raises
        ------
        NoPathError
            ``goal_in_collision`` when a G4/G6 formation collides at the goal with the start
            heading it keeps.
        """
        se2 = problem.turns
        sc = problem.scenario
        checker = MotionChecker(problem)
        cost = CostModel.of(problem)
        theta0 = float(sc.start[2])
        space, bounds = _state_space(ob, se2, sc.workspace)
        si = ob.SpaceInformation(space)

        def state_valid(s) -> bool:
            x, y, th = _state_tuple(s, se2, theta0)
            return checker.state_ok(x, y, th)

        Validator = _validator_class(ob, checker, se2, problem.heading_motion, theta0, symmetric_edges)
        Eq6Objective = _objective_class(ob, cost, se2, theta0)
        si.setStateValidityChecker(state_valid)
        validator = Validator(si)
        si.setMotionValidator(validator)
        si.setup()
        objective = Eq6Objective(si)
        objective.setCostThreshold(ob.Cost(0.0))  # never "good enough": use the whole budget
        pdef = ob.ProblemDefinition(si)
        start, goal = _ompl_state(space, sc.start, se2), _ompl_state(space, sc.goal, se2)
        if not se2 and not checker.state_ok(sc.goal[0], sc.goal[1], theta0):
            raise NoPathError("goal_in_collision", f"{problem.formation.kind} at the goal position with the start heading {theta0:g} rad it keeps")
        pdef.setStartAndGoalStates(start, goal, 1e-9)
        pdef.setOptimizationObjective(objective)
        keep = (space, bounds, validator, objective, start, goal)  # alive while OMPL uses them
        return si, pdef, objective, checker, keep, se2, theta0

    def _solve(self, problem, opts, ob, og):  # pragma: no cover - overridden
        raise NotImplementedError


def _state_space(ob, se2: bool, workspace) -> tuple:
    """SE(2) (G2/G3) or R² (G4/G6) state space bounded by ``workspace`` ``(x0, y0, x1, y1)``
    (µm); returns the space and its bounds object."""
    xmin, ymin, xmax, ymax = workspace
    if se2:
        space = ob.SE2StateSpace()
    else:
        space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, xmin)
    bounds.setLow(1, ymin)
    bounds.setHigh(0, xmax)
    bounds.setHigh(1, ymax)
    space.setBounds(bounds)
    return space, bounds


def _ompl_state(space, state, se2: bool):
    """An OMPL state of ``space`` at ``state`` ``(x, y, θ)`` (µm, rad; θ ignored in R²)."""
    s = space.allocState()
    if se2:
        s.setX(float(state[0]))
        s.setY(float(state[1]))
        s.setYaw(float(wrap(float(state[2]))))  # OMPL's SO(2) bounds are [-π, π)
    else:
        s[0] = float(state[0])
        s[1] = float(state[1])
    return s


def _validator_class(ob, checker: MotionChecker, se2: bool, heading_motion: bool, theta0: float, symmetric_edges: bool):
    """An ``ob.MotionValidator`` subclass accepting the executable moves :class:`MotionChecker`
    passes (both directions when ``symmetric_edges`` in SE(2)); ``theta0`` (rad) is the R² heading.
    In SE(2) without ``heading_motion`` the moves are those of free rotation."""
    free = se2 and not heading_motion

    class Validator(ob.MotionValidator):
        def checkMotion(self, a, b):  # noqa: N802 (OMPL's name)
            sa = _state_tuple(a, se2, theta0)
            sb = _state_tuple(b, se2, theta0)
            ok = checker.edge_ok(sa, sb, heading_motion, free)
            if ok and symmetric_edges and se2:
                ok = checker.edge_ok(sb, sa, heading_motion, free)
            return ok

    return Validator


def _motion_cost_function(ob, cost: CostModel, se2: bool):
    """Eq. 6 cost (s) of the executable move between two OMPL states, as an ``ob.Cost``."""
    Cost = ob.Cost
    inv_v = 1.0 / cost.speed_um_s
    inv_w = 1.0 / cost.omega_rad_s
    two_pi, pi, atan2, hypot = 2.0 * math.pi, math.pi, math.atan2, math.hypot
    if se2 and cost.rotation_counts and not cost.heading_motion:
        def motion_cost(a, b):  # free rotation: translate, then rotate in place
            dth = abs((b.getYaw() - a.getYaw() + pi) % two_pi - pi)
            return Cost(hypot(b.getX() - a.getX(), b.getY() - a.getY()) * inv_v + dth * inv_w)
    elif se2 and cost.rotation_counts:
        def motion_cost(a, b):  # CostModel.edge_s, flattened: RRT* calls it ~100 times per sample
            ax, ay, at = a.getX(), a.getY(), a.getYaw()
            bx, by, bt = b.getX(), b.getY(), b.getYaw()
            dx, dy = bx - ax, by - ay
            if dx == 0.0 and dy == 0.0:
                return Cost(abs((bt - at + pi) % two_pi - pi) * inv_w)
            phi = atan2(dy, dx)
            turn = abs((phi - at + pi) % two_pi - pi) + abs((bt - phi + pi) % two_pi - pi)
            return Cost(hypot(dx, dy) * inv_v + turn * inv_w)
    elif se2:
        def motion_cost(a, b):
            return Cost(hypot(b.getX() - a.getX(), b.getY() - a.getY()) * inv_v)
    else:
        def motion_cost(a, b):
            return Cost(hypot(b[0] - a[0], b[1] - a[1]) * inv_v)
    return motion_cost


def _objective_class(ob, cost: CostModel, se2: bool, theta0: float):
    """An ``ob.OptimizationObjective`` subclass for Eq. 6 (:func:`_motion_cost_function`),
    asymmetric when rotations count, with :meth:`CostModel.edge_lower_bound_s` as heuristic."""
    motion_cost = _motion_cost_function(ob, cost, se2)

    class Eq6Objective(ob.OptimizationObjective):
        def motionCost(self, a, b):  # noqa: N802
            return motion_cost(a, b)

        def stateCost(self, s):  # noqa: N802
            return ob.Cost(0.0)

        def isSymmetric(self):  # noqa: N802
            return not (se2 and cost.rotation_counts and cost.heading_motion)

        def motionCostHeuristic(self, a, b):  # noqa: N802
            return ob.Cost(cost.edge_lower_bound_s(_state_tuple(a, se2, theta0), _state_tuple(b, se2, theta0)))

    return Eq6Objective


class RRTStarPlanner(_OMPLPlanner):
    """OMPL's RRT* with the Eq. 6 objective (registry name ``rrtstar``)."""

    name = "rrtstar"
    Settings = _settings_for("rrtstar")

    def _solve(self, problem, opts, ob, og):
        si, pdef, objective, checker, keep, se2, theta0 = self._setup(problem, ob, symmetric_edges=False)
        planner = og.RRTstar(si)
        planner.setGoalBias(float(opts["goal_bias"]))
        planner.setRewireFactor(float(opts["rewire_factor"]))
        if opts["range_um"] is not None:
            planner.setRange(float(opts["range_um"]))
        planner.setProblemDefinition(pdef)
        planner.setup()
        budget = _Budget(float(opts["time_limit_s"]), opts["max_iterations"])
        status = planner.solve(ob.PlannerTerminationCondition(budget))
        status_s = status.asString()
        if not pdef.hasExactSolution():
            reason = budget.reason or "timeout"
            raise NoPathError(reason, f"rrtstar found no path in {budget.calls} iterations within the {opts['time_limit_s']:g} s budget (OMPL: {status_s})", status=status_s)
        path = pdef.getSolutionPath()
        raw = np.array([_state_tuple(s, se2, theta0) for s in path.getStates()])
        info = {"checker": checker, "status": status_s, "iterations": int(planner.numIterations()),
                "samples": int(planner.numIterations()), "tree_cost_s": CostModel.of(problem).path_s(raw)}
        if opts["simplify"] and path.getStateCount() > 2:
            raw, info["ompl_simplified_cost_s"] = self._ompl_simplify(si, pdef, objective, path, raw, se2, theta0, problem, og)
        del keep
        return raw, info

    @staticmethod
    def _ompl_simplify(si, pdef, objective, path, raw, se2, theta0, problem, og):
        """OMPL's vertex reduction and partial shortcuts; kept only if Eq. 6 drops."""
        cost = CostModel.of(problem)
        before = cost.path_s(raw)
        simplifier = og.PathSimplifier(si, pdef.getGoal(), objective)
        work = og.PathGeometric(path)
        simplifier.reduceVertices(work)
        simplifier.collapseCloseVertices(work)
        simplifier.partialShortcutPath(work)
        simplifier.reduceVertices(work)
        cand = np.array([_state_tuple(s, se2, theta0) for s in work.getStates()])
        after = cost.path_s(cand)
        if after < before and np.allclose(cand[0], raw[0]) and np.allclose(cand[-1, :2], raw[-1, :2]):
            return cand, after
        return raw, before


class _PRMBase(_OMPLPlanner):
    """PRM/PRM*: OMPL builds the roadmap; the query is a directed Dijkstra with Eq. 6 costs.

    OMPL's own PRM query runs in a helper thread that calls the Python objective, which would
    need the interpreter lock the solving thread holds; so the roadmap is grown here in the
    calling thread (two thirds growing, one third expanding, as OMPL's PRM does) and queried
    afterwards.
    """

    star = False

    def _solve(self, problem, opts, ob, og):
        si, pdef, objective, checker, keep, se2, theta0 = self._setup(problem, ob, symmetric_edges=True)
        planner = og.PRMstar(si) if self.star else og.PRM(si)
        planner.setProblemDefinition(pdef)
        planner.setup()
        # adds the start and goal milestones (and connects them), builds nothing else
        planner.solve(ob.plannerAlwaysTerminatingCondition())
        budget = _Budget(float(opts["time_limit_s"]), opts["max_iterations"])
        chunk = 0
        while not budget.expired():
            limit = budget.calls + (64 if chunk % 3 != 2 else 32)

            def part(limit=limit):
                return budget() or budget.calls >= limit

            if chunk % 3 != 2:
                planner.growRoadmapPtc(ob.PlannerTerminationCondition(part))
            else:
                planner.expandRoadmapPtc(ob.PlannerTerminationCondition(part))
            chunk += 1
        data = ob.PlannerData(si)
        planner.getPlannerData(data)
        n = data.numVertices()
        states = [_state_tuple(data.getVertex(i).getState(), se2, theta0) for i in range(n)]
        adjacency = [list(data.getEdges(i)) for i in range(n)]
        start_i = data.getStartIndex(0) if data.numStartVertices() else -1
        goal_i = data.getGoalIndex(0) if data.numGoalVertices() else -1
        info = {"checker": checker, "status": "", "iterations": budget.calls, "samples": int(planner.milestoneCount())}
        del data, planner, keep
        chain = _dijkstra(states, adjacency, start_i, goal_i, CostModel.of(problem)) if start_i >= 0 and goal_i >= 0 else None
        if chain is None:
            reason = budget.reason or "timeout"
            info["status"] = "No solution"
            raise NoPathError(reason, f"{self.name} roadmap of {n} milestones joins no path from start to goal ({budget.calls} iterations, {opts['time_limit_s']:g} s budget)", status="no solution")
        info["status"] = "Exact solution"
        return np.array([states[i] for i in chain]), info


def _dijkstra(states, adjacency, start: int, goal: int, cost: CostModel):
    """Vertex indices of the cheapest directed path ``start → goal`` (Eq. 6 edge costs), or None."""
    dist = {start: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u == goal:
            chain = [goal]
            while chain[-1] != start:
                chain.append(prev[chain[-1]])
            return chain[::-1]
        for w in adjacency[u]:
            if w in done:
                continue
            nd = d + cost.edge_s(states[u], states[w])
            if nd < dist.get(w, math.inf):
                dist[w] = nd
                prev[w] = u
                heapq.heappush(heap, (nd, w))
    return None


class PRMStarPlanner(_PRMBase):
    """OMPL's PRM* roadmap with a directed Eq. 6 query (registry name ``prmstar``)."""

    name = "prmstar"
    star = True
    Settings = _settings_for("prmstar")


class PRMPlanner(_PRMBase):
    """OMPL's PRM (k = 10 nearest neighbours) with a directed Eq. 6 query (registry name ``prm``)."""

    name = "prm"
    star = False
    Settings = _settings_for("prm")


__all__ = ["OMPLSettings", "PRMPlanner", "PRMStarPlanner", "RRTStarPlanner"]
