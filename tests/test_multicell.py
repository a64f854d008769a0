"""Several cells: the scenario, the shared budget, timed paths and the independent multi-plan check."""

import math

import numpy as np
import pytest

import planners
from cellgrip.errors import PlanValidationError, ScenarioError
from cellgrip.multicell import (MultiPlan, MultiProblem, MultiScenario, TimedPath, check_budget, choose_formations,
                                is_multi_file, load_multi_scenario, min_separation_um, motion_durations_s,
                                validate_multi_plan)
from cellgrip.planning import Plan, PlanStats


def _two(goals=True, **kw) -> MultiScenario:
    data = {"workspace": [0.0, 0.0, 100.0, 60.0],
            "cells": [{"start": [10.0, 15.0, 0.0], "goal": [90.0, 45.0, 0.0]},
                      {"start": [10.0, 45.0, 0.0], "goal": [90.0, 15.0, 0.0]}]}
    if not goals:
        for c in data["cells"]:
            del c["goal"]
        data["sites"] = [[90.0, 45.0, 0.0], [90.0, 15.0, 0.0]]
    data.update(kw)
    return MultiScenario.from_dict(data)


def test_shipped_multi_scenarios_load_with_sites_and_obstacles():
    for name, n in (("multi3", 3), ("multi6", 6)):
        ms = load_multi_scenario(name)
        assert ms.n_cells == n and ms.sites is not None and len(ms.sites) == n
        assert ms.base.workspace == (0.0, 0.0, 150.0, 120.0) and len(ms.base.obstacles) == 30
        assert is_multi_file(name)
    assert not is_multi_file("fig5")
    assert load_multi_scenario("multi6").first(4).n_cells == 4


def test_to_dict_round_trips():
    ms = load_multi_scenario("multi3")
    again = MultiScenario.from_dict(ms.to_dict())
    assert again.to_dict() == ms.to_dict()


@pytest.mark.parametrize("change, message", [
    ({"cells": []}, "at least one"),
    ({"cells": [{"start": [10.0, 15.0, 0.0]}]}, "goal is missing"),
    ({"cells": [{"start": [10.0, 15.0, 0.0], "goal": [200.0, 0.0, 0.0]}]}, "outside the workspace"),
    ({"cells": [{"start": [10.0, 15.0, 0.0], "goal": [20.0, 0.0, 0.0], "formation": "G5"}]}, "formation must be one of"),
    ({"cells": [{"start": [10.0, 15.0, 0.0], "colour": 1}]}, "unknown key 'colour'"),
    ({"sites": [[50.0, 30.0, 0.0]]}, "not both"),
    ({"separation_um": -1.0}, "separation_um"),
])
def test_bad_scenarios_name_the_field(change, message):
    data = {"workspace": [0.0, 0.0, 100.0, 60.0],
            "cells": [{"start": [10.0, 15.0, 0.0], "goal": [90.0, 45.0, 0.0]}]}
    data.update(change)
    with pytest.raises(ScenarioError, match=message):
        MultiScenario.from_dict(data)


def test_more_cells_than_sites_is_refused():
    data = _two(goals=False).to_dict()
    data["sites"] = data["sites"][:1]
    with pytest.raises(ScenarioError, match="2 cells but only 1 sites"):
        MultiScenario.from_dict(data)


def test_overlapping_starts_and_goals_are_refused():
    ms = _two()
    data = ms.to_dict()
    data["cells"][1]["start"] = [20.0, 15.0, 0.0]  # 10 µm apart: two 7.5 µm footprints overlap
    with pytest.raises(ScenarioError, match=r"cells\[0\] and cells\[1\]: their formations overlap at the start"):
        MultiProblem.of(MultiScenario.from_dict(data), ["G4", "G4"])
    data = ms.to_dict()
    data["cells"][1]["goal"] = [90.0, 38.0, 0.0]
    with pytest.raises(ScenarioError, match="goals 0 and 1"):
        MultiProblem.of(MultiScenario.from_dict(data), ["G4", "G4"])
    data = ms.to_dict()
    data["cells"][0]["goal"] = [12.0, 45.0, 0.0]  # where cell 1 sits at its start
    with pytest.raises(ScenarioError, match=r"lies inside the footprint of cells\[1\] at its start"):
        MultiProblem.of(MultiScenario.from_dict(data), ["G4", "G4"])


def test_budget_counts_traps_and_power():
    check_budget(["G4", "G4", "G4"], 200, 2.0)  # 3 × 0.6 W
    with pytest.raises(ScenarioError, match="laser budget.*2.4 W.*max_total_power_w = 2"):
        check_budget(["G4"] * 4, 200, 2.0)
    with pytest.raises(ScenarioError, match="need 12 traps.*max_traps = 10"):
        check_budget(["G6", "G6"], 10, 5.0)


def test_choose_formations_steps_down_under_the_budget():
    ms = load_multi_scenario("multi6")
    assert choose_formations(ms.first(3), 200, 2.0) == ("G4", "G4", "G4")
    four = choose_formations(ms.first(4), 200, 2.0)
    assert sorted(four) == ["G3", "G3", "G4", "G4"]  # 2.0 W: as much G4 as fits
    six = choose_formations(ms, 200, 2.0)
    powers = {"G2": 0.2, "G3": 0.4, "G4": 0.6, "G6": 1.0}
    assert sum(powers[k] for k in six) <= 2.0 + 1e-12
    assert choose_formations(ms.first(2), 200, 2.0, override="G6") == ("G6", "G6")
    with pytest.raises(ScenarioError, match="laser budget"):
        choose_formations(ms, 200, 2.0, override="G4")
    with pytest.raises(ScenarioError, match="laser budget"):
        choose_formations(ms, 200, 0.5)


def test_timed_path_interpolates_waits_and_turns():
    tp = TimedPath.at_full_speed([[0, 0, 0], [10, 0, 0], [10, 0, 1.0]], 1.0, 0.25)
    assert tp.times.tolist() == [0.0, 10.0, 14.0]
    s = tp.states_at([-1.0, 5.0, 12.0, 99.0])
    assert np.allclose(s, [[0, 0, 0], [5, 0, 0], [10, 0, 0.5], [10, 0, 1.0]])
    waited = TimedPath([[0, 0, 0], [0, 0, 0], [4, 0, 0]], [0.0, 3.0, 7.0])
    assert waited.waits_s() == 3.0 and waited.geometric().tolist() == [[0, 0, 0], [4, 0, 0]]
    assert np.allclose(waited.after(5.0).waypoints, [[2, 0, 0], [4, 0, 0]])
    # the heading turns the short way round across ±π
    wrap = TimedPath([[0, 0, 3.0], [0, 0, -3.0]], [0.0, 1.0])
    assert abs(wrap.state_at(0.5)[2] - (3.0 + (2 * math.pi - 6.0) / 2)) < 1e-12
    assert np.allclose(motion_durations_s([[0, 0, 0], [3, 4, 0], [3, 4, 1]], 2.0, 0.5), [2.5, 2.0])


def _plan_of(problem, i, goal, waypoints, times, name="hand") -> tuple[TimedPath, Plan]:
    single = problem.single(i, goal)
    tp = TimedPath(waypoints, times)
    return tp, Plan.from_waypoints(single, tp.geometric(), name, PlanStats(0.0))


def _crossing():
    """Two G4 whose straight paths cross at the field's centre (at the same time at full speed)."""
    ms = _two()
    pr = MultiProblem.of(ms, ["G4", "G4"], clearance_um=0.5)
    goals = ms.goals()
    paths = [TimedPath.at_full_speed([ms.cells[i].start, goals[i]], 1.0, 0.25) for i in range(2)]
    return ms, pr, goals, paths


def test_validator_catches_crossing_paths_and_accepts_a_wait():
    ms, pr, goals, paths = _crossing()
    gap, t, i, j = min_separation_um(pr, paths)
    assert gap < 0 and (i, j) == (0, 1) and 30 < t < 55
    plans = tuple(Plan.from_waypoints(pr.single(k, goals[k]), paths[k].waypoints, "hand", PlanStats(0.0)) for k in range(2))
    bad = MultiPlan("hand", goals, None, tuple(paths), plans, PlanStats(0.0))
    with pytest.raises(PlanValidationError, match="cells 0 and 1 come") as err:
        validate_multi_plan(pr, bad)
    assert err.value.check == "separation"
    # cell 1 waits 30 s at its start: they pass one after the other
    w1 = paths[1].waypoints
    tp1 = TimedPath(np.vstack([w1[:1], w1]), np.concatenate([[0.0], paths[1].times + 30.0]))
    good = MultiPlan("hand", goals, None, (paths[0], tp1), plans, PlanStats(0.0))
    validate_multi_plan(pr, good)
    assert good.makespan_s == pytest.approx(paths[1].end_s + 30.0)


def test_validator_catches_a_motion_faster_than_eq6_and_a_wrong_path():
    ms, pr, goals, paths = _crossing()
    plans = tuple(Plan.from_waypoints(pr.single(k, goals[k]), paths[k].waypoints, "hand", PlanStats(0.0)) for k in range(2))
    w1 = paths[1].waypoints
    slow = TimedPath(np.vstack([w1[:1], w1]), np.concatenate([[0.0], paths[1].times + 30.0]))
    fast = TimedPath(slow.waypoints, slow.times * np.array([1.0, 1.0, 0.9]))
    with pytest.raises(PlanValidationError, match="faster than Eq. 6") as err:
        validate_multi_plan(pr, MultiPlan("hand", goals, None, (paths[0], fast), plans, PlanStats(0.0)))
    assert err.value.check == "timing"
    late = TimedPath(slow.waypoints, slow.times + 1.0)
    with pytest.raises(PlanValidationError, match="starts at 1"):
        validate_multi_plan(pr, MultiPlan("hand", goals, None, (paths[0], late), plans, PlanStats(0.0)))
    other = TimedPath.at_full_speed([ms.cells[1].start, [50.0, 45.0, 0.0], goals[1]], 1.0, 0.25)
    with pytest.raises(PlanValidationError, match="not its plan's path"):
        validate_multi_plan(pr, MultiPlan("hand", goals, None, (paths[0], other), plans, PlanStats(0.0)))


def test_validator_checks_the_site_assignment():
    ms = _two(goals=False)
    pr = MultiProblem.of(ms, ["G4", "G4"], clearance_um=0.5)
    goals = ms.sites[[1, 0]]
    paths = tuple(TimedPath.at_full_speed([ms.cells[i].start, goals[i]], 1.0, 0.25) for i in range(2))
    plans = tuple(planners.solve(pr.single(i, goals[i])) for i in range(2))
    paths = tuple(TimedPath.at_full_speed(p.waypoints, 1.0, 0.25) for p in plans)
    validate_multi_plan(pr, MultiPlan("hand", goals, (1, 0), paths, plans, PlanStats(0.0)))
    with pytest.raises(PlanValidationError, match="own site"):
        validate_multi_plan(pr, MultiPlan("hand", goals, (1, 1), paths, plans, PlanStats(0.0)))
    with pytest.raises(PlanValidationError, match="assigned sites"):
        validate_multi_plan(pr, MultiPlan("hand", goals, (0, 1), paths, plans, PlanStats(0.0)))
