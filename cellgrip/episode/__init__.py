"""The closed loop of Fig. 4 against any :class:`~cellgrip.hardware.TweezersRig`: one episode.

Holds :class:`EpisodeConfig` (thresholds, clearances, timeout, power), :class:`EpisodeRecord`
(the plain-number result of docs/design.md, "Results"), :class:`EpisodeLog` (the time series),
:func:`run_episode` (the loop) and, for the simulator, :class:`WorldConfig`,
:class:`ScriptedEvent` and :func:`simulated_rig` (a :class:`~cellgrip.hardware.SimulatedRig`
holding the scenario: the gripped cell at the start, the formation's beads around it, every
scenario obstacle as a freely diffusing particle, optionally advected by a flow).

The loop, once per camera frame::

    measure (rig.read) → estimate (estimator.update) → on the last frame before an SLM tick:
    check the remaining path against the obstacle estimates (PathInvalidError → replan from
    the current state) → control (controller.step) → actuate (rig.set_traps, estimator.apply)
    → book-keep → decide the outcome

The controller and the estimator are found by name (``EpisodeConfig.controller``,
``EpisodeConfig.estimator``) and built from a context: :func:`controller_context` (formation,
rig limits, Eq. 6 speeds, power) and :func:`estimator_context` (what is known of the rig).

An episode ends when the cell is within ``goal_tolerance_um`` of the goal after the controller
has reached the last waypoint (``goal_reached``), when the cell is farther than
``cell_escape_um`` from the formation's centre for ``cell_escape_s`` (``cell_left_gripper``),
when a bead is farther than ``bead_lost_um`` from its trap or unseen for ``bead_lost_frames``
frames (``bead_lost``), at ``timeout``, or when no path is found (``no_path``). This module
does not import the planners: the caller hands in a :class:`~cellgrip.planning.Planner`.

The package's modules: :mod:`.config` (episode settings),
:mod:`.records` (log, record, result, config hash), :mod:`.pathcheck` (remaining-path checks),
:mod:`.replan` (planning with its ladder of clearances),
:mod:`.state` (the running state and books of an episode), :mod:`.world` (world settings,
simulated rig, scripted events, estimator context) and :mod:`.loop` (:func:`run_episode`, one step of Fig. 4
per method of :class:`~cellgrip.episode.loop.EpisodeRunner`). The public names are re-exported here.
"""

from .config import TABLE2_POWER_7UM_S_W, EpisodeConfig
from .loop import EpisodeRunner, controller_context, run_episode
from .pathcheck import PathCheck, PathInvalidError, check_remaining_path, path_within, remaining_path_gap
from ..outcomes import OUTCOMES
from .records import EpisodeLog, EpisodeRecord, EpisodeResult, config_hash
from .world import ScriptedEvent, WorldConfig, estimator_context, simulated_rig

__all__ = [
    "PathCheck",
    "EpisodeConfig",
    "EpisodeLog",
    "EpisodeRecord",
    "EpisodeResult",
    "EpisodeRunner",
    "OUTCOMES",
    "PathInvalidError",
    "ScriptedEvent",
    "TABLE2_POWER_7UM_S_W",
    "WorldConfig",
    "check_remaining_path",
    "config_hash",
    "controller_context",
    "estimator_context",
    "path_within",
    "remaining_path_gap",
    "run_episode",
    "simulated_rig",
]
