"""Holding a formation to its timed path in closed loop: :class:`PlanClock`, :class:`Schedule` and
:class:`GatedController`.

A multi-formation plan is a set of :class:`~cellgrip.multicell.TimedPath` s in *plan time*: a
formation drives at full speed between its waits. In closed loop a formation is slower than its
plan whenever its controller retains, so plan time is not rig time. One :class:`PlanClock` runs
for all formations: it advances by the control period each tick, but never more than
``slack_s`` past the progress of the formation furthest behind its plan (its position along its
timed path, as a plan time). A formation waits at each stop of its plan until the clock reaches
the stop's departure time. So the formations keep the order in which the plan lets them pass one
another, whatever their speeds, within the slack.
"""

from __future__ import annotations

import math

import numpy as np

from ..control import TrapCommand
from ..multicell import TimedPath
from ..units import wrap_angle_scalar


class PlanClock:
    """Plan time τ (s) shared by the formations of one episode."""

    def __init__(self, slack_s: float):
        self.tau_s = 0.0
        self.slack_s = float(slack_s)

    def advance(self, dt_s: float, progress_s) -> float:
        """τ ← min(τ + dt, min(progress) + slack); never backwards. ``progress_s``: the plan time
        each moving formation has reached (formations waiting or parked left out)."""
        limit = min(progress_s, default=math.inf) + self.slack_s
        self.tau_s = max(self.tau_s, min(self.tau_s + dt_s, limit))
        return self.tau_s


class Schedule:
    """One formation's timed path cut at its stops: the chunks it drives without stopping, each
    with the plan time it may leave (its departure).

    Parameters
    ----------
    timed
        The timed path (plan time).
    """

    def __init__(self, timed: TimedPath):
        self.timed = timed
        w, t = timed.waypoints, timed.times
        moving = np.any(np.abs(np.diff(w, axis=0)) > 1e-12, axis=1) if len(w) > 1 else np.zeros(0, bool)
        self._moving = moving
        chunks, depart = [], []
        k = 0
        while True:
            while k < len(moving) and not moving[k]:  # a wait run
                k += 1
            depart.append(float(t[k]))
            first = k
            while k < len(moving) and moving[k]:
                k += 1
            chunks.append((first, k))  # waypoint indices first..k, driven without a stop
            if k >= len(moving):
                break
        self.chunks = chunks
        self.departures = depart
        self.chunk = -1  # index of the released chunk (-1: none yet)
        self._seg = 0  # the segment progress was last found on

    @property
    def last_released(self) -> bool:
        return self.chunk == len(self.chunks) - 1

    def due(self, tau_s: float) -> bool:
        """True when the next chunk may be released at plan time ``tau_s``."""
        return not self.last_released and tau_s >= self.departures[self.chunk + 1] - 1e-9

    def release(self) -> np.ndarray:
        """Release the next chunk; its geometric waypoints ``(k, 3)``."""
        self.chunk += 1
        a, b = self.chunks[self.chunk]
        self._seg = max(self._seg, a)
        return self.timed.waypoints[a:b + 1]

    def progress_s(self, state, commit: bool = True, at_end: bool = False) -> float | None:
        """The plan time the formation at commanded ``state`` has reached on the released chunk,
        or ``None`` while it waits at the chunk's end (or is parked): the clock need not wait for
        it. ``commit=False``: a look only (the segment found is not remembered); ``at_end``: the
        plan time of the chunk's end there too (when the formation is due to get there)."""
        if self.chunk < 0:
            return None
        a, b = self.chunks[self.chunk]
        if b == a:
            return None
        w, t = self.timed.waypoints, self.timed.times
        x, y, th = float(state[0]), float(state[1]), float(state[2])
        best, best_d, best_f = self._seg, math.inf, 0.0
        for k in range(max(self._seg, a), min(b, self._seg + 8)):
            (x0, y0, t0), (x1, y1, t1) = w[k], w[k + 1]
            dx, dy = x1 - x0, y1 - y0
            ll = dx * dx + dy * dy
            if ll > 1e-18:
                f = min(max(((x - x0) * dx + (y - y0) * dy) / ll, 0.0), 1.0)
                d = math.hypot(x - x0 - f * dx, y - y0 - f * dy)
            else:
                turn = wrap_angle_scalar(t1 - t0)
                f = min(max(wrap_angle_scalar(th - t0) / turn, 0.0), 1.0) if abs(turn) > 1e-12 else 1.0
                d = math.hypot(x - x0, y - y0)
            if d < best_d - 1e-6 or (d <= best_d + 1e-6 and k > best):
                best, best_d, best_f = k, d, f
        if commit:
            self._seg = best
        if best == b - 1 and best_f >= 1.0 - 1e-9 and not at_end:
            return None  # at the stop: waiting is on plan
        return float(t[best] + best_f * (t[best + 1] - t[best]))


class GatedController:
    """A formation controller held to a :class:`Schedule`: it sees only the released chunk of its
    path, the next chunk once the plan clock reaches its departure; a step that would take it
    more than the clock's slack ahead of its plan is held; it is ``finished`` only at the end of
    the last chunk. Everything else is the wrapped controller's.

    Parameters
    ----------
    inner
        The formation's controller (rules or mpc).
    clock
        The episode's :class:`PlanClock`.
    timed_for
        ``waypoints -> TimedPath``: the timed path the multi planner made for a geometric path
        (a path it did not make, e.g. the hold of a blocked formation, is timed at full speed
        from now).
    on_schedule
        Called with each new :class:`Schedule` (the coordinator's reservations follow).
    """

    def __init__(self, inner, clock: PlanClock, timed_for, on_schedule):
        self.inner = inner
        self.clock = clock
        self._timed_for = timed_for
        self._on_schedule = on_schedule
        self.schedule: Schedule | None = None
        self._last = None  # the latest command returned
        self.held = False  # the latest step was held back (ahead of the clock)
        self.holds = 0
        """Ticks the formation was held back because it was ahead of the plan clock."""

    def __getattr__(self, name):
        return getattr(self.inner, name)

    @property
    def finished(self) -> bool:
        return self.inner.finished and (self.schedule is None or self.schedule.last_released)

    def _install(self, waypoints) -> np.ndarray:
        self.schedule = Schedule(self._timed_for(np.asarray(waypoints, float)))
        self._on_schedule(self.schedule)
        return self._released()

    def _released(self) -> np.ndarray:
        s = self.schedule
        if s.due(self.clock.tau_s):
            return s.release()
        # not yet due: stand at the path's start
        return s.timed.waypoints[:1]

    def reschedule(self, timed: TimedPath) -> None:
        """New times for a formation that has not left yet (the same path)."""
        if self.schedule is not None and self.schedule.chunk >= 0:
            raise ValueError("reschedule: the formation has already left")
        self.schedule = Schedule(timed)

    def reset(self, waypoints, state) -> None:
        self.inner.reset(self._install(waypoints), state)

    def set_waypoints(self, waypoints) -> None:
        self.inner.set_waypoints(self._install(waypoints))

    def release_due(self) -> None:
        """Hand the controller the next chunk when the clock has reached its departure."""
        s = self.schedule
        if s is not None and s.due(self.clock.tau_s) and (s.chunk < 0 or self.inner.finished):
            chunk = s.release()
            self.inner.set_waypoints(np.vstack([self.inner.state[None, :], chunk[1:]]) if len(chunk) > 1 else chunk)

    def step(self, estimate, t_s: float):
        """The inner controller's command, or, when it would take the formation further along
        its path than the plan clock allows (``slack_s`` ahead: a controller that cuts corners
        arrives early), the previous command again (maneuver ``schedule_hold``)."""
        self.release_due()
        cmd = self.inner.step(estimate, t_s)
        s, last = self.schedule, self._last
        if s is not None and last is not None:
            ahead = s.progress_s(cmd.state, commit=False, at_end=True)
            self.held = ahead is not None and ahead > self.clock.tau_s + self.clock.slack_s
            if self.held:
                self.inner.hold_at(last.state)
                self.holds += 1
                cmd = TrapCommand(last.positions_um, cmd.powers_w, "schedule_hold", last.state, cmd.waypoint_index,
                                  False, cmd.bead_deviation_um, cmd.prediction_um)
        self._last = cmd
        return cmd

    def progress_s(self) -> float | None:
        """The plan time reached (``None``: waiting at a stop or parked, which includes having
        finished the released chunk: a controller takes a waypoint as reached within its
        tolerance, short of the vertex; or held back, ahead of the clock: its controller's next
        state lies further along the path, e.g. a G2/G3 turning where the plan does not)."""
        if self.schedule is None or self.inner.finished or self.held:
            return None  # (one held back waits for the clock: it must not hold the clock too)
        return self.schedule.progress_s(self.inner.state)


__all__ = ["GatedController", "PlanClock", "Schedule"]
