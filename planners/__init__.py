"""Global planners behind the one interface of :mod:`cellgrip.planning`.

``planners.plan(scenario, formation, planner="astar", **options)`` is the short way in;
:data:`REGISTRY` finds planners by name (built-ins below, plus the ``cellgrip.planners``
entry-point group for plug-ins). Each planner class declares its options as the class attribute
``Settings`` (:mod:`cellgrip.options`); ``REGISTRY.settings(name)`` returns it, and
``cellgrip options planner NAME`` prints it. Imports cellgrip only.

Several cells at once: :data:`MULTI` holds the multi-formation planners (``sequential``,
``prioritised``, ``pvd``, plus the ``cellgrip.multi_planners`` entry-point group), each built on
the single planners above; :func:`plan_multi` is the short way in (see :mod:`planners.multi`).
"""

from __future__ import annotations

from typing import Any

from cellgrip.formations import Formation
from cellgrip.multicell import MultiPlan, MultiProblem
from cellgrip.planning import Plan, Planner, PlanningProblem
from cellgrip.registry import Registry
from cellgrip.scenario import Scenario

REGISTRY = Registry("planner", "cellgrip.planners")
REGISTRY.register("astar", "planners.astar:AStarPlanner")
REGISTRY.register("rrtstar", "planners.ompl_planners:RRTStarPlanner")
REGISTRY.register("prmstar", "planners.ompl_planners:PRMStarPlanner")
REGISTRY.register("prm", "planners.ompl_planners:PRMPlanner")
REGISTRY.register("trajopt", "planners.trajopt:TrajOptPlanner")
REGISTRY.register("manual", "planners.manual:ManualWaypoints")

MULTI = Registry("multi planner", "cellgrip.multi_planners")
MULTI.register("sequential", "planners.multi:SequentialPlanner")
MULTI.register("prioritised", "planners.multi:PrioritisedPlanner")
MULTI.register("pvd", "planners.multi:PVDPlanner")

_PROBLEM_FIELDS = ("clearance_um", "rotation_cost", "footprint_override")


def available() -> list[str]:
    """Names of the registered planners."""
    return REGISTRY.names()


def get_planner(name: str) -> Planner:
    """A fresh planner instance by registry name."""
    return REGISTRY.create(name)


def solve(problem: PlanningProblem, planner: str = "astar") -> Plan:
    """Solve a :class:`PlanningProblem` with the named planner."""
    return get_planner(planner).plan(problem)


def plan(scenario: Scenario, formation: Formation | str, planner: str = "astar", **options: Any) -> Plan:
    """Plan a transport path.

    Parameters
    ----------
    scenario
        The scenario.
    formation
        A :class:`Formation` or its kind (``"G3"``).
    planner
        Registry name (see :func:`available`).
    **options
        ``clearance_um``, ``rotation_cost`` and ``footprint_override`` go to the
        :class:`PlanningProblem`; everything else to the planner, which rejects unknown keys.

    Raises
    ------
    NoPathError
        When no path exists or none was found, with the reason.
    """
    if isinstance(formation, str):
        formation = Formation.for_scenario(formation, scenario)
    problem_kw = {k: options.pop(k) for k in _PROBLEM_FIELDS if k in options}
    problem = PlanningProblem(scenario, formation, options=options, **problem_kw)
    return solve(problem, planner)


def multi_available() -> list[str]:
    """Names of the registered multi-formation planners."""
    return MULTI.names()


def plan_multi(problem: MultiProblem, method: str = "prioritised", **options: Any) -> MultiPlan:
    """Plan every cell of a :class:`~cellgrip.multicell.MultiProblem` at once.

    Parameters
    ----------
    problem
        The cells, their formations, goals or sites, and the single planner to build on.
    method
        Registry name in :data:`MULTI` (see :func:`multi_available`).
    **options
        The multi planner's own options (its ``Settings``); unknown keys raise
        :class:`~cellgrip.errors.OptionError`.

    Raises
    ------
    NoPathError
        When the method finds no plan, with the reason.
    """
    return MULTI.create(method, **options).plan(problem)


__all__ = ["MULTI", "REGISTRY", "available", "get_planner", "multi_available", "plan", "plan_multi", "solve"]
