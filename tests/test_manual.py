"""The ``manual`` planner: hand-picked waypoints through the planner registry."""

import numpy as np
import pytest

import planners
from cellgrip.errors import OptionError
from cellgrip.formations import Formation
from cellgrip.planning import PlanningProblem
from cellgrip.scenario import Scenario
from planners.manual import ManualSettings, ManualWaypoints

SC = Scenario(workspace=(0.0, 0.0, 60.0, 50.0), obstacles=[], start=(15.0, 12.0, 0.0), goal=(38.0, 40.0, 0.0), name="m")


def test_manual_is_registered_with_declared_options():
    assert "manual" in planners.available() and planners.REGISTRY.settings("manual") is ManualSettings
    assert isinstance(planners.get_planner("manual"), ManualWaypoints)
    with pytest.raises(OptionError, match="planner manual: unknown option 'bogus'"):
        ManualSettings.from_mapping({"bogus": 1})
    with pytest.raises(OptionError, match="positions_um must be a non-empty list"):
        ManualSettings.from_mapping({"positions_um": []})


def test_options_and_constructor_give_the_same_plan():
    pts = [(15.0, 30.0), (38.0, 40.0)]
    by_ctor = ManualWaypoints(pts).plan(PlanningProblem(SC, Formation("G3")))
    by_opts = planners.plan(SC, "G3", planner="manual", positions_um=pts)
    assert by_ctor.planner == by_opts.planner == "manual"
    np.testing.assert_array_equal(by_ctor.waypoints, by_opts.waypoints)
    # G3: turn to face W1, go, turn to face W2, go
    assert len(by_ctor.waypoints) == 5 and by_ctor.waypoints[1, 2] == pytest.approx(np.pi / 2)
    with pytest.raises(OptionError, match="positions_um must be given"):
        planners.plan(SC, "G3", planner="manual")
