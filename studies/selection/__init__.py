"""Formation selection: which gripper for this cell, this speed, this laser budget, with the evidence.

:class:`SelectionRequest` (what is asked) → :func:`select` (runs the trials that decide it,
through a source over the study harness) → :class:`Selection` (per-formation evidence and the
answer). Modules: ``request``, ``trials`` (power grid, trial parameters), ``plan_trials`` (which
trials decide a request), ``evidence``, ``decide`` (the rule), ``direct`` (direct-trapping
dose), ``source`` / ``store_source`` (where rows come from), ``report`` (text), ``maps``
(selection map and Pareto plot).
"""

from .decide import RULES, Decision, decide
from .evidence import FormationEvidence, gather
from .request import SelectionRequest
from .select import Selection, select
from .source import MemorySource

__all__ = ["RULES", "Decision", "FormationEvidence", "MemorySource", "Selection", "SelectionRequest", "decide",
           "gather", "select"]
