"""The CasADi/IPOPT trajectory optimiser (``trajopt``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import planners
from cellgrip import physics
from cellgrip.errors import NoPathError, OptionError
from cellgrip.formations import Formation
from cellgrip.planning import PlanningProblem, path_gap_for, plan_cost_s, validate_plan
from cellgrip.scenario import Scenario, load_scenario
from planners.trajopt import escape_limited_speed_um_s, knots_from_waypoints, laser_power_w


def problem(scenario, kind, **options):
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return PlanningProblem(sc, Formation(kind), options=options)


@pytest.mark.parametrize("scenario", ["open", "fig5", "narrow"])
@pytest.mark.parametrize("kind", ["G2", "G6"])
def test_valid_and_no_worse_than_astar(scenario, kind):
    pr = problem(scenario, kind)
    plan = planners.solve(pr, "trajopt")
    validate_plan(pr, plan)
    assert plan.cost_s == pytest.approx(plan_cost_s(pr, plan.waypoints), rel=1e-12)
    assert path_gap_for(pr, plan.waypoints) >= pr.clearance_um - 1e-9
    astar = planners.solve(PlanningProblem(pr.scenario, pr.formation), "astar")
    assert plan.cost_s <= astar.cost_s + 1e-9
    extra = plan.stats.extra
    assert extra["ipopt_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # the optimiser's own objective (T with the default zero energy weight) is Eq. 6 of its output
    if plan.stats.status == "exact":
        assert extra["objective"] == pytest.approx(plan.cost_s, rel=1e-6, abs=1e-6)


def test_improves_fig5_g3_over_astar():
    pr = problem("fig5", "G3")
    plan = planners.solve(pr, "trajopt")
    validate_plan(pr, plan)
    assert plan.cost_s < 0.95 * plan.stats.extra["warm_start_cost_s"]


def test_blocked_raises_the_warm_start_reason():
    with pytest.raises(NoPathError) as err:
        planners.solve(problem("blocked", "G3"), "trajopt")
    assert err.value.reason == "exhausted"


def test_infeasible_warm_start_reports_ipopt_status():
    """A straight warm start through a wall of discs with a tiny trust region cannot be repaired."""
    sc = Scenario(workspace=(0, 0, 60, 40), obstacles=[[30, y, 2.5] for y in np.arange(0, 41, 4.0)],
                  start=(10, 20, 0), goal=(50, 20, 0))
    pr = PlanningProblem(sc, Formation("G6"), options={"warm_start": [[10, 20, 0], [50, 20, 0]], "trust_um": 0.5, "shortcut": False})
    with pytest.raises(NoPathError) as err:
        planners.solve(pr, "trajopt")
    assert err.value.reason == "infeasible"
    assert err.value.status and err.value.status != "Solve_Succeeded"


def test_start_in_collision():
    sc = load_scenario("open")
    sc = sc.replace(obstacles=[[sc.start[0] + 3.0, sc.start[1], 2.5]])
    with pytest.raises(NoPathError) as err:
        planners.solve(problem(sc, "G3"), "trajopt")
    assert err.value.reason == "start_in_collision"


@pytest.mark.parametrize(
    "options,needle",
    [
        ({"nope": 1}, "unknown option 'nope'"),
        ({"trust_um": 0}, "trust_um must be a number in (0, 50]"),
        ({"samples": 0}, "samples must be an integer in [1, 32]"),
        ({"warm_start": [[1, 2]]}, "warm_start must be"),
        ({"hessian": "bfgs"}, "hessian must be"),
        ({"power_margin": 0.5}, "power_margin must be a number >= 1"),
    ],
)
def test_options_validated(options, needle):
    with pytest.raises(OptionError) as err:
        planners.solve(problem("open", "G6", **options), "trajopt")
    assert needle in str(err.value)


def test_power_model_and_speed_cap():
    for n in (2, 3, 4, 6):
        assert laser_power_w(8.5, n) == pytest.approx(physics.min_power_w(8.5, n))
    p = laser_power_w(1.0, 3)
    assert escape_limited_speed_um_s(0.5 * p, 3) == pytest.approx(0.5)
    pr = problem("open", "G6", laser_power_w=0.5 * laser_power_w(1.0, 6))
    plan = planners.solve(pr, "trajopt")
    validate_plan(pr, plan)
    assert plan.stats.extra["v_max_um_s"] == pytest.approx(0.5)
    # moving at half the Eq. 6 speed takes twice as long; Eq. 6 (at the scenario's v) is unchanged
    assert plan.stats.extra["duration_s"] == pytest.approx(2 * plan.cost_s, rel=1e-6)
    # energy = ∫ P dt = c · L for the linear power law
    assert plan.stats.extra["laser_energy_j"] == pytest.approx(laser_power_w(1.0, 6) * plan.length_um, rel=1e-4)


def test_energy_weight_changes_only_the_objective_scale_for_a_straight_run():
    pr = problem("open", "G6", energy_weight=2.0)
    plan = planners.solve(pr, "trajopt")
    validate_plan(pr, plan)
    e = plan.stats.extra
    assert e["objective"] == pytest.approx(e["duration_s"] + 2.0 * e["laser_energy_j"], rel=1e-5)


def test_knots_split_large_turns_and_keep_corners():
    start, goal = (0.0, 0.0, 0.0), (10.0, 0.0, math.pi)
    wp = np.array([[0, 0, 0], [10, 0, 0], [10, 0, math.pi]], float)
    k = knots_from_waypoints(wp, True, start, goal, 4.0)
    assert np.allclose(k[0], start) and np.allclose(k[-1, :2], goal[:2])
    assert np.all(np.abs(np.diff(k[:, 2])) <= math.pi / 2 + 1e-12)
    assert k[-1, 2] % (2 * math.pi) == pytest.approx(math.pi)
    steps = np.hypot(*np.diff(k[:, :2], axis=0).T)
    assert steps.max() <= 4.0 + 1e-9
    # a corner of the warm start stays a knot
    wp = np.array([[0, 0, 0], [5, 0, 0], [5, 0, math.pi / 2], [5, 5, math.pi / 2]], float)
    k = knots_from_waypoints(wp, False, (0, 0, 0), (5, 5, 0), 100.0)
    assert any(np.allclose(p, (5, 0)) for p in k[:, :2])


def test_given_warm_start_is_used():
    pr = problem("open", "G6", warm_start=[[10, 30, 0], [50, 45, 0], [90, 30, 0]], shortcut=False, trust_um=3.0)
    plan = planners.solve(pr, "trajopt")
    validate_plan(pr, plan)
    warm = 2 * math.hypot(40, 15)
    assert plan.stats.extra["warm_start_cost_s"] == pytest.approx(warm)
    # the middle knot may move trust_um = 3 µm per axis towards the straight line
    assert plan.cost_s == pytest.approx(2 * math.hypot(40, 12), rel=1e-6)


def test_free_rotation_is_refused_with_a_clear_message():
    sc = load_scenario("fig5-ellipse1.5")
    with pytest.raises(OptionError) as exc:
        planners.plan(sc, "G4", planner="trajopt")
    assert "does not support free rotation" in str(exc.value)
