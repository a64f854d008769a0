"""cellgrip: indirect optical-tweezers transport of cells with bead gripper formations.

The domain package: units, formations (Table I), scenarios, collision geometry and the planner
interface (Eq. 6). It imports neither ``planners`` nor ``studies``.
"""

from .errors import CellgripError, FormationError, NoPathError, OptionError, RigLimitError, ScenarioError
from .formations import KINDS, Formation
from .geometry import Footprint
from .planning import Plan, Planner, PlanningProblem, PlanStats, eq6_cost_s, validate_plan
from .scenario import Scenario, load_scenario, random_obstacles

__version__ = "0.1.0"

__all__ = [
    "CellgripError",
    "Footprint",
    "Formation",
    "FormationError",
    "KINDS",
    "NoPathError",
    "OptionError",
    "Plan",
    "PlanStats",
    "Planner",
    "PlanningProblem",
    "RigLimitError",
    "Scenario",
    "ScenarioError",
    "eq6_cost_s",
    "load_scenario",
    "random_obstacles",
    "validate_plan",
]
