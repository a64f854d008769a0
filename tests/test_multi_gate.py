"""Holding formations to their timed paths: the plan clock, the schedule's stops, the gated controller."""

import numpy as np
import pytest

from cellgrip.control import TrapCommand
from cellgrip.episode.multi_gate import GatedController, PlanClock, Schedule
from cellgrip.multicell import TimedPath


def _stop_and_go() -> TimedPath:
    # drive 10 µm, wait 5 s, drive 10 µm more; then turn in place
    w = [[0, 0, 0], [10, 0, 0], [10, 0, 0], [20, 0, 0], [20, 0, 1.0]]
    return TimedPath(w, [0.0, 10.0, 15.0, 25.0, 29.0])


def test_schedule_cuts_the_path_at_its_stops():
    s = Schedule(_stop_and_go())
    assert s.chunks == [(0, 1), (2, 4)] and s.departures == [0.0, 15.0]
    assert s.due(0.0)
    assert np.allclose(s.release(), [[0, 0, 0], [10, 0, 0]])
    assert not s.due(14.9) and s.due(15.0)
    assert np.allclose(s.release(), [[10, 0, 0], [20, 0, 0], [20, 0, 1.0]]) and s.last_released
    starts_waiting = Schedule(TimedPath([[0, 0, 0], [0, 0, 0], [5, 0, 0]], [0.0, 7.0, 12.0]))
    assert starts_waiting.chunks == [(1, 2)] and starts_waiting.departures == [7.0]


def test_progress_is_the_plan_time_reached_and_none_at_a_stop():
    s = Schedule(_stop_and_go())
    assert s.progress_s([0, 0, 0]) is None  # nothing released yet
    s.release()
    assert s.progress_s([4.0, 0.3, 0.0]) == pytest.approx(4.0)
    assert s.progress_s([10.0, 0.0, 0.0]) is None  # at the stop: on plan while it waits
    s.release()
    assert s.progress_s([15.0, 0.0, 0.0]) == pytest.approx(20.0)
    assert s.progress_s([20.0, 0.0, 0.5]) == pytest.approx(27.0)  # half the turn
    # a turn set back is less progress on the same segment (segments are never searched backwards)
    assert s.progress_s([20.0, 0.0, 0.2]) == pytest.approx(25.8)


def test_clock_waits_for_the_formation_furthest_behind():
    c = PlanClock(slack_s=0.5)
    assert c.advance(1.0, [10.0, 0.2]) == pytest.approx(0.7)
    assert c.advance(1.0, [10.0, 0.2]) == pytest.approx(0.7)  # held: 0.2 s of progress + slack
    assert c.advance(1.0, []) == pytest.approx(1.7)  # nobody moving: real time
    assert c.advance(1.0, [0.0]) == pytest.approx(1.7)  # never backwards


class _Inner:
    """A controller that drives its waypoints exactly, one per step (or ``stride`` µm per step
    along them, faster than the plan when ``stride`` is large)."""

    def __init__(self):
        self.state = np.zeros(3)
        self.waypoints = np.zeros((1, 3))
        self.k = 0

    def reset(self, waypoints, state):
        self.state = np.asarray(state, float)
        self.set_waypoints(waypoints)

    def set_waypoints(self, waypoints):
        self.waypoints = np.asarray(waypoints, float)
        self.k = 0

    @property
    def finished(self):
        return self.k >= len(self.waypoints) - 1

    def hold_at(self, state):
        self.state = np.asarray(state, float).copy()
        self.k = max(self.k - 1, 0)

    def step(self, estimate, t_s):
        if not self.finished:
            self.k += 1
            self.state = self.waypoints[self.k].copy()
        return TrapCommand(self.state[None, :2].copy(), np.ones(1), "translate", self.state.copy())


def test_gated_controller_waits_at_a_stop_until_the_clock_releases_it():
    clock = PlanClock(0.5)
    seen = []
    g = GatedController(_Inner(), clock, lambda w: _stop_and_go(), seen.append)
    g.reset(_stop_and_go().geometric(), [0, 0, 0])
    assert len(seen) == 1 and g.schedule.chunk == 0 and not g.finished
    g.step(None, 0.0)
    assert np.allclose(g.state, [10, 0, 0]) and g.inner.finished and not g.finished
    clock.tau_s = 14.0
    g.step(None, 0.0)
    assert np.allclose(g.state, [10, 0, 0])  # still waiting: departure at 15 s
    clock.tau_s = 15.0  # released; but 10 µm in one step would be 10 s ahead of the clock
    assert g.step(None, 0.0).maneuver == "schedule_hold" and np.allclose(g.state, [10, 0, 0])
    clock.tau_s = 24.6
    g.step(None, 0.0)
    assert np.allclose(g.state, [20, 0, 0])
    clock.tau_s = 29.0
    g.step(None, 0.0)
    assert np.allclose(g.state, [20, 0, 1.0]) and g.finished


def test_reschedule_only_before_leaving():
    clock = PlanClock(0.5)
    late = TimedPath([[0, 0, 0], [0, 0, 0], [5, 0, 0]], [0.0, 7.0, 12.0])
    g = GatedController(_Inner(), clock, lambda w: late, lambda s: None)
    g.reset(late.geometric(), [0, 0, 0])
    assert g.schedule.chunk == -1 and np.allclose(g.inner.waypoints, [[0, 0, 0]])
    g.reschedule(TimedPath(late.waypoints, late.times + np.array([0, 3.0, 3.0])))
    clock.tau_s = 8.0
    g.step(None, 0.0)
    assert np.allclose(g.state, [0, 0, 0])  # now due at 10 s
    clock.tau_s = 14.6  # due since 10 s; arriving at 15 s is within the slack
    g.step(None, 0.0)
    assert np.allclose(g.state, [5, 0, 0])
    with pytest.raises(ValueError, match="already left"):
        g.reschedule(late)


def test_a_formation_ahead_of_the_clock_is_held():
    # a 10 µm straight path planned over 10 s, driven by a controller that jumps 5 µm a step
    timed = TimedPath([[0, 0, 0], [5, 0, 0], [10, 0, 0]], [0.0, 5.0, 10.0])
    clock = PlanClock(0.5)
    g = GatedController(_Inner(), clock, lambda w: timed, lambda s: None)
    g.reset(timed.geometric(), [0, 0, 0])
    first = g.step(None, 0.0)  # (nothing to hold against yet)
    clock.tau_s = 1.0
    cmd = g.step(None, 0.0)  # would reach 10 µm (plan time 10 s) at τ = 1 s: held at 5 µm
    assert cmd.maneuver == "schedule_hold" and np.allclose(cmd.state, first.state) and g.holds == 1
    assert g.progress_s() is None  # held back, it waits for the clock and must not hold the clock too
    clock.tau_s = 9.6
    assert g.step(None, 0.0).maneuver == "translate" and np.allclose(g.state, [10, 0, 0])
