"""The multi-formation planners (planners.MULTI): goal assignment against brute force, every
method's plans held to the independent checker validate_multi_plan, a crossing that independent
paths get wrong, replanning one formation around the others' reservations, the checker itself,
and the impossible cases."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

import planners
from cellgrip.errors import NoPathError, OptionError, PlanValidationError
from cellgrip.multicell import (MultiProblem, MultiScenario, TimedPath, choose_formations,
                                load_multi_scenario, min_separation_um, motion_durations_s,
                                validate_multi_plan)
from cellgrip.planning import Plan, PlanStats, validate_plan
from planners.assignment import assign, bottleneck_threshold, min_total
from planners.spacetime import Reservations, sample_path

METHODS = ("sequential", "prioritised", "pvd")

def _problem(ms: MultiScenario, **kw) -> MultiProblem:
    return MultiProblem.of(ms, choose_formations(ms, 200, 2.0), **kw)


def _crossing(kind: str = "G4") -> MultiProblem:
    """Two cells whose straight paths cross in the middle at the same instant."""
    ms = MultiScenario.from_dict({
        "name": "crossing", "workspace": [0.0, 0.0, 100.0, 100.0], "speed_um_s": 1.0, "omega_rad_s": 0.25,
        "cells": [{"start": [10.0, 50.0, 0.0], "goal": [90.0, 50.0, 0.0], "formation": kind},
                  {"start": [50.0, 10.0, math.pi / 2], "goal": [50.0, 90.0, math.pi / 2], "formation": kind}],
    })
    return _problem(ms)


# -- goal assignment ----------------------------------------------------------------------------------
def _brute(cost: np.ndarray, objective: str) -> tuple[float, float]:
    """(makespan, total) of the best assignment over every permutation."""
    n, k = cost.shape
    best = (math.inf, math.inf)
    for cols in itertools.permutations(range(k), n):
        c = cost[np.arange(n), list(cols)]
        if not np.all(np.isfinite(c)):
            continue
        key = (c.max(), c.sum()) if objective == "makespan" else (c.sum(), c.max())
        best = min(best, key)
    return best


@pytest.mark.parametrize("objective", ["makespan", "total"])
def test_assignment_matches_brute_force(objective):
    rng = np.random.default_rng(7)
    for trial in range(60):
        n = int(rng.integers(1, 5))
        k = n + int(rng.integers(0, 3))
        cost = np.round(rng.uniform(1, 20, (n, k)), 0 if trial % 2 else 3)  # rounded: many ties
        cost[rng.random((n, k)) < 0.2] = np.inf
        want = _brute(cost, objective)
        if not np.isfinite(want[0]):
            with pytest.raises(NoPathError):
                assign(cost, objective)
            continue
        cols = assign(cost, objective)
        assert len(set(cols)) == n
        c = cost[np.arange(n), list(cols)]
        got = (c.max(), c.sum()) if objective == "makespan" else (c.sum(), c.max())
        assert got[0] == pytest.approx(want[0]), (cost, cols)
        if objective == "makespan":  # the smallest total among the bottleneck-optimal ones
            assert got[1] == pytest.approx(want[1]), (cost, cols)


def test_bottleneck_threshold_and_forbidden_entries():
    cost = np.array([[1.0, 9.0, np.inf], [2.0, 3.0, 8.0], [np.inf, 4.0, 7.0]])
    assert bottleneck_threshold(cost) == 7.0
    assert min_total(cost, 7.0) == (0, 1, 2)
    with pytest.raises(NoPathError):
        min_total(cost, 3.0)


def test_plan_reports_assignment_and_costs():
    problem = _problem(load_multi_scenario("multi3"), objective="total")
    plan = planners.plan_multi(problem, "pvd")
    extra = plan.stats.extra
    assert extra["assignment_objective"] == "total"
    cost = np.array([[np.inf if v is None else v for v in row] for row in extra["assignment_cost_s"]])
    assert cost.shape == (3, 3)
    assert cost[np.arange(3), list(plan.assignment)].sum() == pytest.approx(_brute(cost, "total")[0])


# -- every method, shipped scenarios ------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("which", ["multi3", "multi6-4"])
def test_plans_pass_the_checker(method, which):
    ms = load_multi_scenario("multi3") if which == "multi3" else load_multi_scenario("multi6").first(4)
    problem = _problem(ms)
    plan = planners.plan_multi(problem, method)
    validate_multi_plan(problem, plan)
    assert plan.method == method and len(plan.paths) == problem.n
    assert plan.stats.wall_time_s > 0 and "order" in plan.stats.extra
    for p in plan.paths:
        assert p.start_s == 0.0


@pytest.mark.parametrize("clearance", [0.5, 2.0])
def test_multi3_targets(clearance):
    problem = _problem(load_multi_scenario("multi3"), clearance_um=clearance)
    seq = planners.plan_multi(problem, "sequential")
    assert seq.sequential_makespan_s == seq.makespan_s
    for method in ("prioritised", "pvd"):
        plan = planners.plan_multi(problem, method)
        assert plan.makespan_s <= 0.6 * seq.makespan_s
        assert plan.assignment == seq.assignment
        if clearance == 2.0:  # the independent static paths meet near the sites: someone waits
            validate_multi_plan(problem, plan)
            base = problem.scenario.base
            naive = [TimedPath.at_full_speed(p.waypoints, base.speed_um_s, base.omega_rad_s) for p in plan.plans]
            assert method == "prioritised" or min_separation_um(problem, naive)[0] < problem.separation_um
            assert sum(plan.stats.extra["waits_s"]) > 0


@pytest.mark.parametrize("method", ["prioritised", "pvd"])
def test_multi6_all_cells(method):
    problem = _problem(load_multi_scenario("multi6"))
    plan = planners.plan_multi(problem, method)
    validate_multi_plan(problem, plan)


# -- the crossing -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["G4", "G3"])
def test_crossing_needs_coordination(kind):
    problem = _crossing(kind)
    base = problem.scenario.base
    naive = [TimedPath.at_full_speed(planners.solve(problem.single(i), problem.planner).waypoints, base.speed_um_s,
                                     base.omega_rad_s) for i in range(2)]
    assert min_separation_um(problem, naive)[0] < 0  # independent paths at full speed collide
    seq = planners.plan_multi(problem, "sequential")
    validate_multi_plan(problem, seq)
    for method in ("prioritised", "pvd"):
        plan = planners.plan_multi(problem, method)
        validate_multi_plan(problem, plan)
        assert min_separation_um(problem, plan.paths)[0] >= problem.separation_um - 1e-6
        assert plan.makespan_s < 0.75 * seq.makespan_s, method
    pvd = planners.plan_multi(problem, "pvd")
    assert sum(pvd.stats.extra["waits_s"]) > 0  # the same paths, one of them paused


# -- replanning one formation -------------------------------------------------------------------------
def _gap_after(problem: MultiProblem, i: int, timed: TimedPath, reserved, t0: float) -> float:
    """Smallest footprint gap between ``timed`` and the reserved paths from ``t0`` on."""
    paths = [timed if j == i else r for j, r in enumerate(reserved)]
    shifted = [TimedPath(p.after(t0).waypoints, p.after(t0).times - t0) for p in paths]
    return min_separation_um(problem, shifted)[0]


def _check_replan(problem, i, single, t0, reserved, timed):
    assert timed.start_s == pytest.approx(t0)
    assert np.allclose(timed.waypoints[0], single.scenario.start)
    validate_plan(single, Plan.from_waypoints(single, timed.geometric(), "multi", PlanStats(0.0)))
    need = np.diff(timed.times) - motion_durations_s(timed.waypoints, 1.0, 0.25)
    assert need.min() >= -1e-9
    assert _gap_after(problem, i, timed, reserved, t0) >= problem.separation_um - 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_replan_one_around_a_crossing_reservation(method):
    problem = _crossing()
    base = problem.scenario.base
    straight = planners.solve(problem.single(0), problem.planner).waypoints
    reserved = [TimedPath.at_full_speed(straight, base.speed_um_s, base.omega_rad_s), None]
    planner = planners.MULTI.create(method)
    single = problem.single(1, start=(50.0, 10.0, math.pi / 2))
    timed = planner.replan_one(problem, 1, single, 0.0, reserved)
    _check_replan(problem, 1, single, 0.0, [reserved[0], timed], timed)


@pytest.mark.parametrize("method", METHODS)
def test_replan_one_from_mid_plan(method):
    problem = _problem(load_multi_scenario("multi6").first(3))
    plan = planners.plan_multi(problem, method)
    i = int(np.argmax([p.end_s for p in plan.paths]))
    t0 = 0.4 * plan.paths[i].end_s
    state = plan.paths[i].state_at(t0) + np.array([0.3, -0.2, 0.0])  # the estimate is off a little
    single = problem.single(i, plan.goals[i], start=state)
    reserved = [None if j == i else p for j, p in enumerate(plan.paths)]
    timed = planners.MULTI.create(method).replan_one(problem, i, single, t0, reserved)
    _check_replan(problem, i, single, t0, [timed if j == i else p for j, p in enumerate(plan.paths)], timed)


def test_replan_one_start_too_close_to_a_reservation():
    problem = _crossing()
    reserved = [TimedPath.parked((50.0, 23.5, 0.0)), None]  # the facing beads 1.4 µm apart
    single = problem.single(1, start=(50.0, 10.0, math.pi / 2))
    for method in ("prioritised", "pvd"):
        with pytest.raises(NoPathError) as exc:
            planners.MULTI.create(method).replan_one(problem, 1, single, 0.0, reserved)
        assert exc.value.reason == "start_in_collision"


# -- the checker --------------------------------------------------------------------------------------
def test_checker_rejects_motion_too_fast():
    problem = _crossing()
    plan = planners.plan_multi(problem, "prioritised")
    fast = list(plan.paths)
    fast[0] = TimedPath(fast[0].waypoints, fast[0].times * 0.9)
    with pytest.raises(PlanValidationError) as exc:
        validate_multi_plan(problem, dataclasses.replace(plan, paths=tuple(fast)))
    assert exc.value.check == "timing"


def test_checker_rejects_overlapping_footprints():
    problem = _crossing()
    plan = planners.plan_multi(problem, "sequential")
    base = problem.scenario.base
    naive = tuple(TimedPath.at_full_speed(p.waypoints, base.speed_um_s, base.omega_rad_s) for p in plan.plans)
    with pytest.raises(PlanValidationError) as exc:
        validate_multi_plan(problem, dataclasses.replace(plan, paths=naive))
    assert exc.value.check == "separation"


def test_checker_rejects_wrong_assignment():
    problem = _problem(load_multi_scenario("multi3"))
    plan = planners.plan_multi(problem, "pvd")
    with pytest.raises(PlanValidationError):
        validate_multi_plan(problem, dataclasses.replace(plan, assignment=(0, 0, 1)))


def test_checker_rejects_a_plan_through_an_obstacle():
    problem = _crossing()
    plan = planners.plan_multi(problem, "prioritised")
    sc = dataclasses.replace(problem.scenario, base=problem.scenario.base.replace(obstacles=[[30.0, 50.0, 2.0]]))
    with pytest.raises(PlanValidationError):
        validate_multi_plan(dataclasses.replace(problem, scenario=sc), plan)


# -- reservations -------------------------------------------------------------------------------------
def test_reservations_rows():
    problem = _crossing()  # two G4: five discs of 2.5 µm, bounding discs of 7.5 µm
    path = TimedPath(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 1.0]]),
                     [5.0, 15.0, 20.0, 24.0])
    theirs = problem.formations[0].footprint()
    seg = Reservations.of(problem, 1, [path, None]).seg  # our bounding disc: one row per disc of theirs
    before, after = seg[seg[:, 0] == -np.inf], seg[seg[:, 1] == np.inf]
    moving = seg[(seg[:, 4] != 0) & np.isfinite(seg[:, 0])]
    turning = seg[seg[:, 0] == 20.0]
    waiting = seg[seg[:, 0] == 15.0]
    assert len(before) == len(after) == len(moving) == len(waiting) == 5 and len(turning) == 1 and len(seg) == 21
    assert np.allclose(np.sort(moving[:, 2]), np.sort(theirs.at(np.zeros(3))[0][:, 0]))  # the footprint, rigid
    assert np.allclose(moving[:, 4:6], [1.0, 0.0]) and np.all(moving[:, 1] == 15.0)
    assert np.allclose(moving[:, 6], 2.5 + 7.5 + 2.0, atol=1e-3)
    assert np.all(before[:, 1] == 5.0) and np.all(after[:, 0] == 24.0)  # the wait and the turn then parked
    assert np.allclose(turning[0, [1, 2, 3, 6]], [24.0, 10.0, 0.0, 7.5 + 7.5 + 2.0], atol=1e-3)  # turning: bounding
    exact = Reservations.of(problem, 1, [path, None], heading=0.0).seg  # ours fixed: every pair of discs
    assert len(exact) == 4 * 25 + 5
    assert np.allclose(exact[np.isfinite(exact[:, 0]) & (exact[:, 4] != 0), 6], 2.5 + 2.5 + 2.0, atol=1e-3)


def test_sample_path_keeps_waypoints_and_steps():
    w = np.array([[0.0, 0.0, 0.0], [3.2, 0.0, 0.0], [3.2, 0.0, 2.0]])
    s = sample_path(w, 0.5, math.pi / 4)
    assert np.allclose(s[0], w[0]) and np.allclose(s[-1], w[-1])
    assert np.any(np.all(np.isclose(s, w[1]), axis=1))
    d = np.diff(s, axis=0)
    assert np.hypot(d[:, 0], d[:, 1]).max() <= 0.5 + 1e-12 and np.abs(d[:, 2]).max() <= math.pi / 4 + 1e-12


# -- impossible cases and options ---------------------------------------------------------------------
def _two_goals(kind: str, g0, g1) -> MultiProblem:
    ms = MultiScenario.from_dict({
        "name": "tight", "workspace": [0.0, 0.0, 120.0, 60.0], "separation_um": 2.0,
        "cells": [{"start": [15.0, 15.0, 0.0], "goal": g0, "formation": kind},
                  {"start": [15.0, 45.0, 0.0], "goal": g1, "formation": kind}],
    })
    return _problem(ms)


def test_goals_closer_than_the_bounding_discs():
    # G4 footprints 16 µm apart side by side keep 3.9 µm; their bounding discs would touch
    problem = _two_goals("G4", [80.0, 30.0, 0.0], [96.0, 30.0, 0.0])
    for method in METHODS:
        validate_multi_plan(problem, planners.plan_multi(problem, method))


def test_no_path_when_goals_are_too_close():
    # G6 one above the other 16 µm apart: the beads facing each other 1 µm apart, below the separation
    problem = _two_goals("G6", [80.0, 22.0, 0.0], [80.0, 38.0, 0.0])
    for method in METHODS:
        with pytest.raises(NoPathError):
            planners.plan_multi(problem, method)


def test_no_path_when_a_goal_is_walled_off():
    ms = MultiScenario.from_dict({
        "name": "walled", "workspace": [0.0, 0.0, 100.0, 60.0],
        "obstacles": [[70.0, y, 2.5] for y in np.arange(2.5, 60.0, 4.0).tolist()],
        "cells": [{"start": [15.0, 15.0, 0.0], "goal": [90.0, 30.0, 0.0], "formation": "G4"},
                  {"start": [15.0, 45.0, 0.0], "goal": [40.0, 30.0, 0.0], "formation": "G4"}],
    })
    for method in METHODS:
        with pytest.raises(NoPathError):
            planners.plan_multi(_problem(ms), method)


def test_registry_and_options():
    assert planners.multi_available() == ["prioritised", "pvd", "sequential"]
    assert planners.MULTI.settings("prioritised")().headings == 8
    with pytest.raises(OptionError):
        planners.MULTI.create("prioritised", bogus=1)
    with pytest.raises(OptionError):
        planners.plan_multi(_crossing(), "nope")
    plan = planners.plan_multi(_crossing(), "prioritised", headings=16, resolution_um=2.0)
    validate_multi_plan(_crossing(), plan)


def test_sequential_baseline_keeps_the_best_order_of_all():
    """For up to four cells every order is compared: the baseline's makespan is the smallest over
    all of them (brute force over the permutations of three cells)."""
    from cellgrip.multicell import load_multi_scenario
    from planners.assignment import assign_goals
    from planners.multi import SequentialPlanner

    sc = load_multi_scenario("multi6").first(3)
    problem = MultiProblem.of(sc, choose_formations(sc, 200, 2.0), clearance_um=2.0)
    plan = SequentialPlanner().plan(problem)
    asg = assign_goals(problem)
    every = [max(p.end_s for p in SequentialPlanner._in_order(problem, asg, list(o)))
             for o in itertools.permutations(range(3))]
    assert plan.makespan_s == pytest.approx(min(every)) and plan.stats.extra["orders_tried"] == 6
    assert max(every) > 1.2 * min(every)  # the order matters here


def test_pvd_replan_goes_round_a_formation_parked_on_its_static_path():
    """In closed loop a formation may stop for good on another's shortest path: pvd's replan then
    takes a static path round it instead of failing to time the blocked one."""
    from planners.multi import PVDPlanner

    sc = MultiScenario.from_dict({"workspace": [0.0, 0.0, 100.0, 60.0],
                                  "cells": [{"start": [12.0, 14.0, 0.0], "goal": [88.0, 46.0, 0.0]},
                                            {"start": [12.0, 46.0, 0.0], "goal": [88.0, 14.0, 0.0]}]})
    problem = MultiProblem.of(sc, ["G4", "G4"], clearance_um=0.5)
    parked = TimedPath.parked([50.0, 30.0, 0.0], 0.0)  # on cell 0's straight line, for ever
    path = PVDPlanner().replan_one(problem, 0, problem.single(0), 0.0, [None, parked])
    assert np.allclose(path.waypoints[-1][:2], [88.0, 46.0])
    fp = problem.formations[0].footprint()
    t = np.linspace(0.0, path.end_s + 5.0, 4000)
    from cellgrip.multicell import pair_gaps_um

    assert pair_gaps_um(fp, path, fp, parked, t).min() >= problem.separation_um - 0.05
