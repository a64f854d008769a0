"""Planning inside an episode: :class:`Replanner`, with its ladder of clearances.

The first plan and every replan ask the planner for a path from the current formation state
among the estimated obstacles. A crowded start, diffusing obstacles that close a passage and an
obstacle sitting on the goal pose are met by trying again with smaller margins, without the
obstacles touching the formation, with the obstacles' radii reduced (pushing through) and, for
G2/G3, with another goal heading (see :meth:`Replanner.plan`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import NoPathError
from ..estimation import Estimate
from ..formations import Formation
from ..planning import Plan, Planner, PlanningProblem
from ..scenario import Scenario
from .config import EpisodeConfig
from ..motion import obstacle_gaps, state_gap

_RETRYABLE = ("start_in_collision", "goal_in_collision", "exhausted", "timeout")


@dataclass(frozen=True)
class Attempt:
    """One rung of the ladder: plan with ``clearance_um`` among the obstacles ``keep`` (mask),
    their radii reduced by ``shrink_um``."""

    clearance_um: float
    keep: np.ndarray
    shrink_um: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanChoice:
    """A plan and how it was made.

    Attributes
    ----------
    plan
        The :class:`~cellgrip.planning.Plan`.
    ignored
        Track ids of the obstacles left out (they touched the formation).
    clearance_um
        The clearance it was made with, µm.
    shrink_um
        How much the obstacles' radii were reduced, µm (0: not pushing through).
    """

    plan: Plan
    ignored: set
    clearance_um: float
    shrink_um: float


class Replanner:
    """Plans for an episode and counts the planner's CPU time (``cpu_s``).

    Parameters
    ----------
    planner
        The :class:`~cellgrip.planning.Planner`.
    scenario, formation
        The episode's scenario (goal, workspace, speeds) and formation.
    config
        :class:`~cellgrip.episode.EpisodeConfig` (clearances, push-through, planner options).
    """

    def __init__(self, planner: Planner, scenario: Scenario, formation: Formation, config: EpisodeConfig):
        self.planner = planner
        self.scenario = scenario
        self.formation = formation
        self.config = config
        self.footprint = formation.footprint()
        self.cpu_s = 0.0

    def plan(self, start_state, est: Estimate, push: bool = True, goal_heading: float | None = None) -> PlanChoice:
        """:meth:`plan_once`; a G2/G3 whose goal pose an obstacle has taken (``push``: replans
        only) may arrive at the goal position with another heading, the free one with the largest gap."""
        try:
            return self.plan_once(start_state, est, push, goal_heading)
        except NoPathError as exc:
            if not (push and exc.reason == "goal_in_collision" and self.formation.needs_rotation):
                raise
            gx, gy = self.scenario.goal[0], self.scenario.goal[1]
            headings = np.linspace(-math.pi, math.pi, 16, endpoint=False)
            states = np.column_stack([np.full(16, gx), np.full(16, gy), headings])
            g = state_gap(self.footprint, states, est.obstacles, self.scenario.workspace)
            if g.max() < 0.0:
                raise
            return self.plan_once(start_state, est, push, float(headings[int(np.argmax(g))]))

    def plan_once(self, start_state, est: Estimate, push: bool = True, goal_heading: float | None = None) -> PlanChoice:
        """Plan from ``start_state`` among the estimated obstacles; fall back to smaller margins.

        Tries the full ``plan_clearance_um``; then, if the start is closer than that or the search
        failed, halves of it down to ``check_clearance_um``, half of that and 0 (each as far as the
        start allows); then, if an obstacle touches the formation now (it is being pushed),
        without the touching obstacles; then (``push``, replans only) with the obstacles' radii
        reduced by each of ``push_through_um``. ``goal_heading`` overrides the goal's heading.
        """
        start_state = tuple(float(v) for v in start_state)
        ladder, g_all = self.ladder(start_state, est.obstacles, push)
        last: NoPathError | None = None
        for rung in ladder:
            try:
                plan = self._attempt(start_state, est.obstacles, rung, goal_heading)
            except NoPathError as exc:
                last = exc
                if exc.reason not in _RETRYABLE:
                    break
                continue
            if push and rung.shrink_um == 0.0 and self.config.push_gain_s is not None:
                plan, rung = self._prefer_faster(start_state, est.obstacles, plan, rung, g_all, goal_heading)
            return PlanChoice(plan, set(est.obstacle_ids[~rung.keep].tolist()), rung.clearance_um, rung.shrink_um)
        assert last is not None
        raise last

    def ladder(self, start_state, obstacles: np.ndarray, push: bool) -> tuple[list[Attempt], float]:
        """The rungs to try in order, and the start's smallest gap to obstacles and walls (µm)."""
        cfg = self.config
        gaps = obstacle_gaps(self.footprint, start_state, obstacles)
        wall = float(state_gap(self.footprint, np.asarray(start_state)[None], np.zeros((0, 3)),
                                    self.scenario.workspace)[0])
        g_all = min(wall, float(gaps.min()) if len(gaps) else math.inf)
        touching = gaps < cfg.check_clearance_um
        g_rest = min(wall, float(gaps[~touching].min()) if (~touching).any() else math.inf)
        every = np.ones(len(obstacles), bool)
        attempts = [Attempt(cfg.plan_clearance_um, every)]
        halves = [cfg.plan_clearance_um / 2 ** k for k in range(1, 8)
                  if cfg.plan_clearance_um / 2 ** k > cfg.check_clearance_um]
        for c in (*halves, cfg.check_clearance_um, 0.5 * cfg.check_clearance_um, 0.0):
            c2 = min(c, g_all - 0.05)
            if c2 >= 0 and all(abs(c2 - a.clearance_um) > 1e-9 for a in attempts):
                attempts.append(Attempt(c2, every))
        if touching.any():
            attempts.append(Attempt(max(0.0, min(cfg.check_clearance_um, g_rest - 0.05)), ~touching))
        if push:
            attempts += [Attempt(0.0, every, float(sh)) for sh in cfg.push_through_um]
        return attempts, g_all

    def _prefer_faster(self, start_state, obstacles, plan: Plan, rung: Attempt, g_all: float,
                       goal_heading) -> tuple[Plan, Attempt]:
        """A long detour: a path with the check's margin, or one pushing through obstacles that
        closed a passage, may be ``push_gain_s`` faster; take the first that is."""
        cfg = self.config
        every = np.ones(len(obstacles), bool)
        alternatives = []
        if rung.clearance_um > cfg.check_clearance_um and g_all - 0.05 >= cfg.check_clearance_um:
            alternatives.append(Attempt(cfg.check_clearance_um, every))
        if cfg.push_through_um:
            alternatives.append(Attempt(0.0, every, float(cfg.push_through_um[0])))
        for alt in alternatives:
            try:
                short = self._attempt(start_state, obstacles, alt, goal_heading)
            except NoPathError:
                continue
            if plan.cost_s - short.cost_s > cfg.push_gain_s:
                return short, alt
        return plan, rung

    def _attempt(self, start_state, obstacles: np.ndarray, rung: Attempt, goal_heading) -> Plan:
        o = obstacles[rung.keep].copy()
        if rung.shrink_um:
            o[:, 2] = np.maximum(o[:, 2] - rung.shrink_um, 0.1)
        sc = self.scenario.replace(start=start_state, obstacles=o)
        if goal_heading is not None:
            sc = sc.replace(goal=(sc.goal[0], sc.goal[1], float(goal_heading)))
        problem = PlanningProblem(sc, self.formation, options=self.config.planner_options, clearance_um=rung.clearance_um)
        c0 = time.process_time()
        try:
            return self.planner.plan(problem)
        finally:
            self.cpu_s += time.process_time() - c0


__all__ = ["Attempt", "PlanChoice", "Replanner"]
