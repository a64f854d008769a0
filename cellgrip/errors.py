"""Domain exceptions of cellgrip.

Every error says what was wrong, which field, and the valid range. The CLI turns any
:class:`CellgripError` into one line on stderr and exit code 2.
"""

from __future__ import annotations


class CellgripError(Exception):
    """Base class of every error cellgrip raises on purpose."""


class FormationError(CellgripError, ValueError):
    """An invalid formation kind, spacing or radius."""


class ScenarioError(CellgripError, ValueError):
    """A scenario (or scenario file) with a missing, unknown or invalid key."""


class OptionError(CellgripError, ValueError):
    """An unknown or out-of-range option given to a planner, controller or command."""


class NoPathError(CellgripError):
    """No collision-free path exists or could be found.

    Parameters
    ----------
    reason
        One of :attr:`REASONS`: ``start_in_collision``, ``goal_in_collision``,
        ``start_outside_workspace``, ``goal_outside_workspace``, ``exhausted`` (the search
        space was searched completely), ``timeout`` (a time limit ran out first) or
        ``infeasible`` (an optimiser reported infeasibility).
    detail
        A human-readable explanation (which disc collides, the solver status, ...).
    status
        Optional machine-readable status from the underlying solver (e.g. IPOPT's
        ``return_status`` or OMPL's ``PlannerStatus``).
    """

    REASONS = (
        "start_in_collision",
        "goal_in_collision",
        "start_outside_workspace",
        "goal_outside_workspace",
        "exhausted",
        "timeout",
        "infeasible",
    )

    def __init__(self, reason: str, detail: str = "", status: str | None = None):
        if reason not in self.REASONS:
            raise ValueError(f"NoPathError reason must be one of {self.REASONS}, got {reason!r}")
        self.reason = reason
        self.detail = detail
        self.status = status
        msg = f"no path: {reason.replace('_', ' ')}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class PlanValidationError(CellgripError):
    """A plan that is not a valid solution of its planning problem (:func:`cellgrip.planning.validate_plan`).

    Parameters
    ----------
    check
        Which check failed: one of :attr:`CHECKS` (the last four are the multi-plan checks of
        :func:`cellgrip.multicell.validate_multi_plan`).
    detail
        What was found against what was required (positions in µm, angles in rad, cost in s).
    """

    CHECKS = ("start", "goal", "heading", "clearance", "cost", "motion_model", "cells", "assignment", "timing", "separation")

    def __init__(self, check: str, detail: str):
        if check not in self.CHECKS:
            raise ValueError(f"PlanValidationError check must be one of {self.CHECKS}, got {check!r}")
        self.check = check
        self.detail = detail
        super().__init__(f"invalid plan ({check}): {detail}")


class RigLimitError(CellgripError, ValueError):
    """A trap command refused by the rig because it breaks one of its limits."""


class RigFault(CellgripError):
    """The rig's hardware failed (a driver raised, a device stopped answering); the episode ends
    with the outcome ``rig_fault`` after the rig's :meth:`~cellgrip.hardware.TweezersRig.emergency_stop`."""


class SpecError(CellgripError, ValueError):
    """A study spec (or study store) with a missing, unknown or invalid key; the message names it."""
