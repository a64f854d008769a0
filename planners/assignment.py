"""Which cell goes to which goal site: :func:`assign_goals` and the assignments it uses.

The cost of cell ``i`` at site ``k`` is the Eq. 6 cost (s) of the single-formation planner's
static plan (:func:`planners.solve` of :meth:`~cellgrip.multicell.MultiProblem.single` with the
problem's planner and options; ``inf`` when it finds none). Objective ``"total"``: the smallest
sum of costs (:func:`scipy.optimize.linear_sum_assignment`). Objective ``"makespan"``: the
bottleneck assignment, the smallest threshold on the costs under which every cell has a site of
its own (bisection over the sorted distinct costs, each a bipartite matching,
:func:`scipy.sparse.csgraph.maximum_bipartite_matching`), and among the assignments under it the
one of smallest sum. Without sites the cells keep their own goals. The static plans are kept:
the path–velocity decomposition drives them.

Units: s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from cellgrip.errors import NoPathError
from cellgrip.multicell import MultiProblem
from cellgrip.planning import Plan

OBJECTIVES = ("makespan", "total")


@dataclass(frozen=True, eq=False)
class Assignment:
    """The goals of a multi problem and their static plans.

    Attributes
    ----------
    goals
        ``(n, 3)`` each cell's goal.
    sites
        The site of each cell, or ``None`` (cells have their own goals).
    plans
        Each cell's static single-formation plan to its goal (no other formation in the way).
    cost_s
        ``(n, k)`` the Eq. 6 costs (s) the assignment chose from (``k = n`` without sites: the
        cells' own goals), ``inf`` where no static plan was found.
    objective
        ``"makespan"`` or ``"total"``.
    wall_time_s
        Time taken, s (the ``n·k`` static plans and the assignment).
    """

    goals: np.ndarray
    sites: tuple[int, ...] | None
    plans: tuple[Plan, ...]
    cost_s: np.ndarray
    objective: str
    wall_time_s: float

    @property
    def static_costs_s(self) -> np.ndarray:
        """``(n,)`` the static plan cost of each cell, s."""
        return np.array([p.cost_s for p in self.plans])

    def to_extra(self) -> dict[str, Any]:
        """For :attr:`cellgrip.planning.PlanStats.extra`: the objective, the cost matrix
        (``None`` where infeasible) and the sites."""
        c = [[float(v) if np.isfinite(v) else None for v in row] for row in self.cost_s]
        return {"assignment_objective": self.objective, "assignment_cost_s": c,
                "assignment": None if self.sites is None else list(self.sites),
                "assignment_wall_time_s": self.wall_time_s}


def _perfect(allowed: np.ndarray) -> np.ndarray | None:
    """A matching giving every row its own column among ``allowed`` ``(n, k)``, or ``None``."""
    match = maximum_bipartite_matching(csr_matrix(allowed.astype(np.int8)), perm_type="column")
    return match if np.all(match >= 0) else None


def bottleneck_threshold(cost: np.ndarray) -> float:
    """The smallest ``T`` such that every row has its own column with ``cost <= T``.

    Raises
    ------
    NoPathError
        ``exhausted`` when no assignment of finite cost exists.
    """
    c = np.asarray(cost, float)
    values = np.unique(c[np.isfinite(c)])
    if not len(values) or _perfect(np.isfinite(c)) is None:
        raise NoPathError("exhausted", "no assignment of the cells to distinct sites has a static path for every cell")
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if _perfect(c <= values[mid]) is not None:
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo])


def min_total(cost: np.ndarray, threshold: float = np.inf) -> tuple[int, ...]:
    """The columns of the smallest-sum assignment of every row using only ``cost <= threshold``.

    Raises
    ------
    NoPathError
        ``exhausted`` when there is none.
    """
    c = np.asarray(cost, float)
    allowed = np.isfinite(c) & (c <= threshold)
    if _perfect(allowed) is None:
        raise NoPathError("exhausted", "no assignment of the cells to distinct sites has a static path for every cell")
    big = np.where(allowed, c, 0.0).sum() + 1.0  # more than any allowed assignment costs
    rows, cols = linear_sum_assignment(np.where(allowed, c, big))
    return tuple(int(k) for k in cols[np.argsort(rows)])


def assign(cost: np.ndarray, objective: str = "makespan") -> tuple[int, ...]:
    """Each row's column under ``objective`` (``"makespan"``: bottleneck, then smallest sum;
    ``"total"``: smallest sum)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}; got {objective!r}")
    threshold = bottleneck_threshold(cost) if objective == "makespan" else np.inf
    return min_total(cost, threshold)


def static_plans(problem: MultiProblem, goals: np.ndarray) -> tuple[np.ndarray, list[list[Plan | None]]]:
    """Every cell's static plan to every goal: costs ``(n, k)`` (s, ``inf`` where none) and plans."""
    import planners

    n, k = problem.n, len(goals)
    cost = np.full((n, k), np.inf)
    plans: list[list[Plan | None]] = [[None] * k for _ in range(n)]
    for i in range(n):
        for j in range(k):
            try:
                plans[i][j] = planners.solve(problem.single(i, goals[j]), problem.planner)
            except NoPathError:
                continue
            cost[i, j] = plans[i][j].cost_s
    return cost, plans


def assign_goals(problem: MultiProblem) -> Assignment:
    """The goal of every cell (its own, or the assigned site) and its static plan.

    Raises
    ------
    NoPathError
        When some cell has no static path to its own goal, or no assignment of sites gives every
        cell one.
    """
    import planners

    t0 = time.perf_counter()
    sc = problem.scenario
    if sc.sites is None:
        goals = sc.goals()
        own = np.full((problem.n, problem.n), np.inf)
        plans = []
        for i in range(problem.n):
            plan = planners.solve(problem.single(i, goals[i]), problem.planner)
            own[i, i] = plan.cost_s
            plans.append(plan)
        return Assignment(goals, None, tuple(plans), own, problem.objective, time.perf_counter() - t0)
    cost, plans = static_plans(problem, sc.sites)
    sites = assign(cost, problem.objective)
    chosen = tuple(plans[i][k] for i, k in enumerate(sites))
    return Assignment(sc.sites[list(sites)], sites, chosen, cost, problem.objective, time.perf_counter() - t0)


__all__ = ["Assignment", "OBJECTIVES", "assign", "assign_goals", "bottleneck_threshold", "min_total", "static_plans"]
