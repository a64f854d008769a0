"""How a transport ends: one vocabulary for closed-loop episodes and open-loop runs.

The closed-loop episode (:mod:`cellgrip.episode`) ends in any of :data:`OUTCOMES`; the
open-loop straight-line transport of Table II (:mod:`cellgrip.sim.transport`) ends in one of
:data:`TRANSPORT_OUTCOMES`, a subset (it neither plans nor has a time budget).
"""

from __future__ import annotations

GOAL_REACHED = "goal_reached"
"""The cell arrived (the only success)."""

CELL_LEFT_GRIPPER = "cell_left_gripper"
"""The cell slipped out of the formation (off its place by more than the grip tolerance)."""

BEAD_LOST = "bead_lost"
"""A bead left its trap (farther from the trap centre than the trap's force peak)."""

TIMEOUT = "timeout"
"""The time budget ran out first."""

NO_PATH = "no_path"
"""The planner found no path (at the start or on a replan)."""

RIG_FAULT = "rig_fault"
"""The rig's hardware failed (a driver error); the laser was commanded to zero."""

SAFETY_OUTCOMES = ("camera_stall", "cell_lost", "detector_error", "estimator_error", "planner_error",
                   "planner_timeout", "controller_error", "bad_command", "dose_limit", "user_stop")
"""Ends by a safety action of the loop's watchdog (:mod:`cellgrip.episode.safety`), each named
for its cause: no frame (``camera_stall``), the cell unseen (``cell_lost``), a step that raised
(``detector_error`` ... ``controller_error``), a replan past its deadline (``planner_timeout``),
a non-finite or refused command (``bad_command``), the dose budget (``dose_limit``) or a stop
request (``user_stop``); the laser was commanded to zero."""

OUTCOMES = (GOAL_REACHED, CELL_LEFT_GRIPPER, BEAD_LOST, TIMEOUT, NO_PATH, RIG_FAULT) + SAFETY_OUTCOMES
"""Ways an episode ends (re-exported as :data:`cellgrip.episode.OUTCOMES`)."""

TRANSPORT_OUTCOMES = (GOAL_REACHED, BEAD_LOST, CELL_LEFT_GRIPPER)
"""Ways an open-loop straight-line transport ends."""

__all__ = ["BEAD_LOST", "CELL_LEFT_GRIPPER", "GOAL_REACHED", "NO_PATH", "OUTCOMES", "RIG_FAULT", "SAFETY_OUTCOMES", "TIMEOUT",
           "TRANSPORT_OUTCOMES"]
