"""OMPL planners (rrtstar, prmstar, prm) and the shared motion model they plan with."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import planners
from cellgrip.errors import NoPathError, OptionError
from cellgrip.formations import Formation
from cellgrip.planning import PlanningProblem, path_gap_for, plan_cost_s, validate_plan
from cellgrip.scenario import Scenario, load_scenario
from oracle_geometry import rotation_gap, translation_gap
from planners._motion import CostModel, MotionChecker, executable_waypoints, improve_path

OMPL = ("rrtstar", "prmstar", "prm")

# an iteration budget (deterministic with a seed) and a generous clock as a safety net
BUDGET = {"max_iterations": 1500, "time_limit_s": 30.0, "seed": 3}


def problem(scenario, kind, **options):
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return PlanningProblem(sc, Formation(kind), options=options)


def test_registered():
    assert set(OMPL) <= set(planners.available())


@pytest.mark.parametrize("planner", OMPL)
@pytest.mark.parametrize("scenario", ["open", "fig5", "narrow"])
@pytest.mark.parametrize("kind", ["G2", "G6"])
def test_valid_path_with_eq6_cost(planner, scenario, kind):
    pr = problem(scenario, kind, **BUDGET)
    plan = planners.solve(pr, planner)
    validate_plan(pr, plan)  # start/goal, clearance along every motion, Eq. 6, G2 motion model
    assert plan.cost_s == pytest.approx(plan_cost_s(pr, plan.waypoints), rel=1e-12)
    assert path_gap_for(pr, plan.waypoints) >= pr.clearance_um - 1e-9
    assert plan.planner == planner
    # never cheaper than the straight line, for G6 the exact lower bound
    sc = pr.scenario
    straight = math.hypot(sc.goal[0] - sc.start[0], sc.goal[1] - sc.start[1]) / sc.speed_um_s
    assert plan.cost_s >= straight - 1e-9


@pytest.mark.parametrize("planner", OMPL)
def test_blocked_raises(planner):
    pr = problem("blocked", "G6", max_iterations=150, time_limit_s=10.0, seed=0)
    with pytest.raises(NoPathError) as err:
        planners.solve(pr, planner)
    assert err.value.reason == "exhausted"
    pr = problem("blocked", "G2", time_limit_s=0.1)
    with pytest.raises(NoPathError) as err:
        planners.solve(pr, planner)
    assert err.value.reason in ("timeout", "exhausted")


@pytest.mark.parametrize("planner", OMPL)
def test_start_in_collision(planner):
    sc = load_scenario("open")
    sc = sc.replace(obstacles=[[sc.start[0] + 3.0, sc.start[1], 2.5]])
    with pytest.raises(NoPathError) as err:
        planners.solve(problem(sc, "G3", **BUDGET), planner)
    assert err.value.reason == "start_in_collision"


@pytest.mark.parametrize("planner", OMPL)
def test_same_seed_same_path(planner):
    opts = {"max_iterations": 300, "time_limit_s": 20.0, "seed": 11}
    a = planners.solve(problem("fig5", "G3", **opts), planner)
    b = planners.solve(problem("fig5", "G3", **opts), planner)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert a.stats.extra["raw_cost_s"] == b.stats.extra["raw_cost_s"]
    c = planners.solve(problem("fig5", "G3", **{**opts, "seed": 12}), planner)
    assert c.stats.extra["raw_cost_s"] != a.stats.extra["raw_cost_s"]


def test_simplify_never_worse_and_recorded():
    pr = problem("fig5", "G3", **BUDGET)
    plan = planners.solve(pr, "rrtstar")
    raw = plan.stats.extra["raw_cost_s"]
    assert plan.cost_s <= raw + 1e-9
    plain = planners.solve(pr.with_options(simplify=False), "rrtstar")
    validate_plan(pr, plain)
    assert plain.cost_s == pytest.approx(raw, rel=1e-12)  # the raw tree path, executed as is


@pytest.mark.parametrize(
    "options,needle",
    [
        ({"no_such": 1}, "unknown option 'no_such'"),
        ({"time_limit_s": 0}, "time_limit_s must be a number in (0, 3600]"),
        ({"seed": -1}, "seed must be an integer"),
        ({"max_iterations": 0}, "max_iterations must be an integer >= 1"),
        ({"goal_bias": 2}, "goal_bias must be a number in [0, 1]"),
        ({"simplify": "yes"}, "simplify must be true or false"),
    ],
)
def test_options_validated(options, needle):
    with pytest.raises(OptionError, match=None) as err:
        planners.solve(problem("open", "G6", **options), "rrtstar")
    assert needle in str(err.value)


def test_quiet_and_no_leak_warnings():
    code = (
        "import planners\n"
        "from cellgrip.scenario import load_scenario\n"
        "from cellgrip.formations import Formation\n"
        "from cellgrip.planning import PlanningProblem\n"
        "for p in ('rrtstar', 'prmstar', 'prm'):\n"
        "    planners.solve(PlanningProblem(load_scenario('open'), Formation('G3'), options={'max_iterations': 200, 'seed': 1}), p)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = r.stdout + r.stderr
    assert "Info:" not in out and "Debug:" not in out
    assert "leaked" not in out


# -- the motion model --------------------------------------------------------------------------
def _random_edges(pr, n, rng):
    ws = pr.scenario.workspace
    for _ in range(n):
        s0 = (rng.uniform(ws[0], ws[2]), rng.uniform(ws[1], ws[3]), rng.uniform(-4, 4))
        ang, d = rng.uniform(-math.pi, math.pi), rng.uniform(0, 12)
        yield s0, (s0[0] + d * math.cos(ang), s0[1] + d * math.sin(ang), rng.uniform(-4, 4))


@pytest.mark.parametrize("kind", ["G2", "G3", "G6"])
def test_checker_matches_exact_sweeps(kind):
    """edge_ok is the conjunction of the exact sweeps (numpy oracle) of the executed motions."""
    pr = problem("cluttered", kind)
    chk = MotionChecker(pr)
    sc, fp, c = pr.scenario, pr.footprint, pr.clearance_um
    rng = np.random.default_rng(4)
    agree = 0
    for s0, s1 in _random_edges(pr, 400, rng):
        if pr.heading_motion:
            phi = math.atan2(s1[1] - s0[1], s1[0] - s0[0])
            gaps = [
                rotation_gap(fp, np.array([s0[:2]]), s0[2], phi, sc.obstacles, sc.workspace)[0],
                translation_gap(fp, phi, np.array([s0[:2]]), np.array([s1[:2]]), sc.obstacles, sc.workspace)[0],
                rotation_gap(fp, np.array([s1[:2]]), phi, s1[2], sc.obstacles, sc.workspace)[0],
            ]
        else:
            gaps = [translation_gap(fp, s0[2], np.array([s0[:2]]), np.array([s1[:2]]), sc.obstacles, sc.workspace)[0]]
        expected = min(gaps) >= c
        got = chk.edge_ok(s0, s1, pr.heading_motion)
        if abs(min(gaps) - c) > 1e-9:  # away from the boundary both must agree exactly
            assert got == expected, (s0, s1, gaps)
        agree += got == expected
    assert agree >= 399


@pytest.mark.parametrize("kind", ["G3", "G6"])
def test_edge_cost_is_eq6_of_executed_waypoints(kind):
    pr = problem("open", kind)
    cost = CostModel.of(pr)
    rng = np.random.default_rng(2)
    sc = pr.scenario
    states = np.column_stack([rng.uniform(10, 90, 7), rng.uniform(10, 50, 7), rng.uniform(-3, 3, 7)])
    states[0] = sc.start
    states[-1] = sc.goal
    wp = executable_waypoints(states, pr.heading_motion, sc.start, sc.goal)
    if pr.heading_motion:
        assert cost.path_s(states) == pytest.approx(plan_cost_s(pr, wp), rel=1e-12)
        for a, b in zip(wp[:-1], wp[1:]):  # each waypoint step rotates or translates, never both
            assert np.allclose(a[:2], b[:2]) or a[2] == b[2]
    else:
        assert cost.path_s(states) == pytest.approx(plan_cost_s(pr, wp), rel=1e-12)
        assert np.all(wp[:, 2] == sc.start[2])


def test_objective_is_not_path_length():
    """OMPL's SE(2) path length weighs yaw by 0.5; Eq. 6 charges |Δθ|/ω for G2/G3."""
    pr = problem("open", "G3")
    cost = CostModel.of(pr)
    turn = cost.edge_s((0, 0, 0), (0, 0, 1.0))
    assert turn == pytest.approx(1.0 / pr.scenario.omega_rad_s)
    # the move faces the way it goes: going backwards costs two half turns
    assert cost.edge_s((0, 0, 0), (-10, 0, 0)) == pytest.approx(10 / pr.scenario.speed_um_s + 2 * math.pi / pr.scenario.omega_rad_s)
    assert cost.edge_s((0, 0, 0), (10, 0, 0)) != cost.edge_s((10, 0, 0), (0, 0, 0))


def test_improve_path_is_cheaper_and_valid():
    pr = problem("fig5", "G3", **BUDGET, simplify=False)
    tree = planners.solve(pr, "rrtstar").waypoints  # the raw tree path, as executed
    assert path_gap_for(pr, tree) >= pr.clearance_um - 1e-9
    states, c = improve_path(tree, MotionChecker(pr), CostModel.of(pr), pr.scenario.start, pr.scenario.goal)
    wp = executable_waypoints(states, True, pr.scenario.start, pr.scenario.goal)
    assert c < plan_cost_s(pr, tree)
    assert c == pytest.approx(plan_cost_s(pr, wp), rel=1e-12)
    assert path_gap_for(pr, wp) >= pr.clearance_um - 1e-9


def test_goal_heading_irrelevant_for_g6_but_kept_for_g3():
    sc = Scenario(workspace=(0, 0, 60, 40), obstacles=[], start=(10, 20, 0.3), goal=(50, 20, 2.0))
    for kind in ("G3", "G6"):
        pr = PlanningProblem(sc, Formation(kind), options=BUDGET)
        plan = planners.solve(pr, "rrtstar")
        validate_plan(pr, plan)
        if kind == "G6":
            assert np.all(plan.waypoints[:, 2] == 0.3)
        else:
            assert plan.waypoints[-1, 2] == pytest.approx(2.0)


def test_eq6_objective_plans_cheaper_than_path_length_and_near_astar(monkeypatch):
    """On fig5 G3 at the same seed and iteration budget, RRT* with the Eq. 6 objective finds a
    tree path of lower Eq. 6 cost than RRT* with OMPL's ``PathLengthOptimizationObjective``
    (built here through the same OMPL API in place of the Eq. 6 class), and RRT*'s cost is
    within a stated factor of the lattice A*'s (132.1 s).

    Measured over seeds 0–9 (1500 iterations, no simplification): Eq. 6 tree / path-length tree
    0.67–0.82 (seeds 0–4), Eq. 6 tree / A* 0.96–1.08, path-length tree / A* 1.22–1.51; with
    simplification (which recovers most of a path-length tree's loss, so it is compared without)
    RRT* / A* 0.86–0.93. Bounds: tree < 0.9 × path-length tree, tree < 1.15 × A*,
    0.8 × A* < simplified < A*.
    """
    from planners import ompl_planners

    opts = {**BUDGET, "simplify": False}
    astar = planners.solve(problem("fig5", "G3"), "astar").cost_s
    eq6 = planners.solve(problem("fig5", "G3", **opts), "rrtstar")
    simplified = planners.solve(problem("fig5", "G3", **BUDGET), "rrtstar")
    with monkeypatch.context() as m:
        m.setattr(ompl_planners, "_objective_class", lambda ob, cost, se2, theta0: ob.PathLengthOptimizationObjective)
        length = planners.solve(problem("fig5", "G3", **opts), "rrtstar")
    validate_plan(problem("fig5", "G3"), length)  # a valid plan, only optimised for another cost
    assert eq6.cost_s < 0.9 * length.cost_s
    assert eq6.cost_s < 1.15 * astar
    assert 0.8 * astar < simplified.cost_s < astar


@pytest.mark.parametrize("planner", ["rrtstar", "prmstar"])
def test_free_rotation_g4_on_the_ellipse_plans_in_se2(planner):
    """G4 gripping fig5-ellipse1.5's cell turns it in place (free rotation): SE(2), Eq. 6 with the turns."""
    sc = load_scenario("fig5-ellipse1.5")
    pr = PlanningProblem(sc, Formation.for_scenario("G4", sc), options={"max_iterations": 3000, "time_limit_s": 30.0,
                                                                          "seed": 3})
    assert pr.free_rotation
    plan = planners.solve(pr, planner)
    validate_plan(pr, plan)
    assert plan.stats.extra["state_space"] == "SE2"
    assert plan.cost_s == pytest.approx(plan.length_um / sc.speed_um_s + plan.rotation_rad / sc.omega_rad_s, rel=1e-12)
    w = plan.waypoints
    turned = np.abs(np.diff(w[:, 2])) > 1e-9
    moved = np.hypot(*np.diff(w[:, :2], axis=0).T) > 1e-9
    assert not np.any(turned & moved)
