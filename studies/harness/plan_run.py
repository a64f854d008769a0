"""One planner run, timed and checked: :class:`RunRecord` and :func:`run_plan_once`.

The ``plan`` trial of the study harness (:func:`studies.harness.trials.run_plan`) and the run
of the planner bench (:mod:`studies.planner_bench`, whose records these are).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import planners
from cellgrip.errors import NoPathError, OptionError, PlanValidationError
from cellgrip.planning import PlanningProblem, path_gap_for, validate_plan


@dataclass(frozen=True)
class RunRecord:
    """One planner run: plain numbers (NaN where no plan came back).

    ``iterations``, ``samples`` and ``expansions`` are the planner's work counters
    (:class:`cellgrip.planning.PlanStats`: OMPL/IPOPT iterations, samples or knots, A* node
    expansions); ``plan_status`` is the planner's own status of the plan (``exact``,
    ``warm_start``, ...), ``status`` the benchmark's (solved, invalid, a failure reason).
    """

    scenario: str
    formation: str
    planner: str
    run: int
    seed: int
    solved: bool
    status: str
    time_s: float
    cpu_s: float
    cost_s: float
    length_um: float
    rotation_rad: float
    waypoints: int
    min_gap_um: float
    iterations: int
    samples: int
    detail: str = ""
    expansions: int = 0
    plan_status: str = ""

    @property
    def problem(self) -> str:
        return f"{self.scenario}/{self.formation}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def run_plan_once(problem: PlanningProblem, scenario_name: str, planner: str, run: int, seed: int) -> RunRecord:
    """One timed call of the registered ``planner`` on ``problem``, its plan checked with
    :func:`cellgrip.planning.validate_plan`.

    Parameters
    ----------
    problem
        The planning problem (its options are the planner's).
    scenario_name
        The scenario's name, for the record.
    planner
        Registry name.
    run, seed
        Run number and seed, for the record (the seed reaches the planner through
        ``problem.options``).

    Returns
    -------
    RunRecord
        Solved, invalid (a plan :func:`~cellgrip.planning.validate_plan` rejects), a failure
        reason of :class:`~cellgrip.errors.NoPathError`, or ``error`` (any other exception: a
        planner bug must not stop a long benchmark; it is recorded with its message).

    Raises
    ------
    OptionError
        An unknown or invalid planner option.
    """
    nan = float("nan")
    base = dict(scenario=scenario_name, formation=problem.formation.kind, planner=planner, run=run, seed=seed)
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        plan = planners.solve(problem, planner)
    except NoPathError as exc:
        return RunRecord(**base, solved=False, status=exc.reason, time_s=time.perf_counter() - t0,
                         cpu_s=time.process_time() - c0, cost_s=nan,
                         length_um=nan, rotation_rad=nan, waypoints=0, min_gap_um=nan, iterations=0, samples=0,
                         detail=str(exc))
    except OptionError:
        raise
    except Exception as exc:  # a planner bug must not stop a long benchmark; it is recorded
        return RunRecord(**base, solved=False, status="error", time_s=time.perf_counter() - t0,
                         cpu_s=time.process_time() - c0, cost_s=nan,
                         length_um=nan, rotation_rad=nan, waypoints=0, min_gap_um=nan, iterations=0, samples=0,
                         detail=f"{type(exc).__name__}: {exc}")
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - c0
    gap = path_gap_for(problem, plan.waypoints)
    status, detail = "solved", ""
    try:
        validate_plan(problem, plan)
    except PlanValidationError as exc:
        status, detail = "invalid", str(exc)
    return RunRecord(**base, solved=status == "solved", status=status, time_s=elapsed, cpu_s=cpu, cost_s=plan.cost_s,
                     length_um=plan.length_um, rotation_rad=plan.rotation_rad, waypoints=len(plan.waypoints),
                     min_gap_um=gap, iterations=int(plan.stats.iterations), samples=int(plan.stats.samples),
                     detail=detail, expansions=int(plan.stats.expansions), plan_status=str(plan.stats.status))


__all__ = ["RunRecord", "run_plan_once"]
