"""Episode settings: :class:`EpisodeConfig` and :data:`TABLE2_POWER_7UM_S_W` (the default
operating power per formation)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from .. import estimation
from ..errors import OptionError
from ..options import is_integer
from ..physics import PAPER_TABLE2_MIN_POWER_W
from ..validation import check_positive as _pos

TABLE2_POWER_7UM_S_W = {kind: row[0] for kind, row in PAPER_TABLE2_MIN_POWER_W.items()}
"""Total laser power (W) of Table II's 7 µm/s row: the default operating power per formation
(the smallest powers the paper reports; transport at 1 µm/s needs less)."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one closed-loop episode.

    Parameters
    ----------
    controller
        Controller registry name (``"rules"``).
    controller_options
        The controller's own options (for ``rules``: ``l_th_um``, ``w_th_um``, ...); speed,
        angular speed, update rate, safe step and power reach it through its
        :class:`~cellgrip.control.context.ControllerContext`.
    planner_options
        Options passed to the planner (resolution, headings, ...).
    plan_clearance_um
        Clearance every plan keeps from obstacles and walls, µm. 2 µm: obstacles diffuse (a bead
        near the coverslip about 1.4 µm rms per axis in 20 s), and a path that hugs them lets
        them close in on the formation until it can neither turn nor advance; a crowded start
        falls back to smaller margins (see ``check_clearance_um``).
    check_horizon_um
        Only the next ``check_horizon_um`` of the remaining path (cell travel, µm) is checked each
        cycle; farther conflicts are met when they come within it (obstacles diffuse, so a
        distant conflict often dissolves). ``None``: the whole remaining path.
    check_clearance_um
        A remaining path with a smaller gap to the current obstacle estimates is invalid, µm
        (≤ ``plan_clearance_um``; the difference is the hysteresis that keeps diffusing
        obstacles from triggering a replan every tick). A plan that had to be made with a
        smaller margin ``c`` (a crowded start) is held to ``min(check_clearance_um, c/2)``.
    goal_tolerance_um
        Success radius around the goal position, µm (the ``rules`` controller's
        ``approach_um``: a G2/G3 turning in place at the goal lets the cell drift that far).
    timeout_s
        Simulated-time budget, s; ``None``: ``timeout_factor`` × the first plan's Eq. 6 time +
        ``timeout_margin_s``.
    timeout_factor, timeout_margin_s
        See ``timeout_s``.
    bead_lost_um
        A bead farther than this from its trap is lost, µm; ``None``: the bead radius (past the
        peak of the trap force).
    bead_lost_frames
        A bead unseen for this many consecutive frames is lost.
    cell_escape_um
        The cell has left the gripper when farther than this from the commanded formation
        centre, µm; ``None``: the cell radius.
    cell_escape_s
        ... for at least this long, s.
    min_replan_interval_s
        Shortest simulated time between two replans, s (an invalid path found sooner is kept
        until then).
    max_replans
        Replans allowed in one episode; one more ends it with ``no_path``.
    push_through_um
        When a replan finds no path even at zero clearance (diffusing obstacles closed every
        passage), plan again with the obstacles' radii reduced by each of these amounts, µm: the
        formation then pushes the free obstacles aside (a few tenths of a pN suffice at µm/s);
        the path check uses the same reduced radii until the next replan. ``()`` disables it;
        the first plan never uses it (a scenario without a path ends with ``no_path``).
    push_gain_s
        A replan also plans with ``check_clearance_um`` and with the first reduction of
        ``push_through_um``, and takes the first of these paths that is this much faster (Eq. 6,
        s) than the one found with the larger margin (a long detour). ``None``: smaller margins
        and pushing only when there is no other way.
    replan_retry_s
        While no path is found the formation holds still and planning is retried this often, s.
    no_path_patience_s
        ... until no path has been found for this long, s; then the episode ends with ``no_path``.
    laser_power_w
        Total laser power, W, split equally over the traps; ``None``: Table II's 7 µm/s row
        (:data:`TABLE2_POWER_7UM_S_W`).
    trap_model
        Estimate gripper beads with the trap (Ornstein–Uhlenbeck) model when the rig's physics
        is known (simulated rig); otherwise random walks.
    estimator
        Estimator registry name (``"kalman"``; :data:`cellgrip.estimation.REGISTRY`).
    estimator_options
        The estimator's options (for ``kalman``: :class:`~cellgrip.estimation.EstimatorConfig`
        fields), on top of what it derives from the rig.
    log_every
        Record the time series every this many control cycles (≥ 1).
    """

    controller: str = "rules"
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    planner_options: Mapping[str, Any] = field(default_factory=dict)
    plan_clearance_um: float = 2.0
    check_clearance_um: float = 0.25
    check_horizon_um: float | None = 20.0
    goal_tolerance_um: float = 1.5
    timeout_s: float | None = None
    timeout_factor: float = 3.0
    timeout_margin_s: float = 30.0
    bead_lost_um: float | None = None
    bead_lost_frames: int = 15
    cell_escape_um: float | None = None
    cell_escape_s: float = 1.0
    min_replan_interval_s: float = 0.5
    max_replans: int = 200
    push_through_um: tuple[float, ...] = (1.0, 2.0)
    push_gain_s: float | None = 15.0
    replan_retry_s: float = 1.0
    no_path_patience_s: float = 30.0
    laser_power_w: float | None = None
    trap_model: bool = True
    estimator: str = "kalman"
    estimator_options: Mapping[str, Any] = field(default_factory=dict)
    log_every: int = 1

    def __post_init__(self) -> None:
        for name in ("controller", "estimator"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v:
                raise OptionError(f"{name} must be a registry name; got {v!r}")
        for name in ("controller_options", "planner_options", "estimator_options"):
            v = getattr(self, name)
            if not isinstance(v, Mapping):
                raise OptionError(f"{name} must be a mapping of options; got {v!r}")
            object.__setattr__(self, name, dict(v))
        for name in ("goal_tolerance_um", "timeout_factor", "cell_escape_s", "replan_retry_s", "no_path_patience_s"):
            _pos(name, getattr(self, name))
        for name in ("plan_clearance_um", "check_clearance_um", "timeout_margin_s", "min_replan_interval_s"):
            _pos(name, getattr(self, name), allow_zero=True)
        for name in ("timeout_s", "bead_lost_um", "cell_escape_um", "laser_power_w", "check_horizon_um", "push_gain_s"):
            _pos(name, getattr(self, name), allow_none=True)
        if self.check_clearance_um > self.plan_clearance_um:
            raise OptionError(f"check_clearance_um must be <= plan_clearance_um ({self.plan_clearance_um:g} µm); got {self.check_clearance_um:g}")
        for name in ("bead_lost_frames", "log_every"):
            v = getattr(self, name)
            if not is_integer(v) or v < 1:
                raise OptionError(f"{name} must be an integer >= 1; got {v!r}")
        if not is_integer(self.max_replans) or self.max_replans < 0:
            raise OptionError(f"max_replans must be an integer >= 0; got {self.max_replans!r}")
        push = tuple(float(v) for v in self.push_through_um)
        if not all(math.isfinite(v) and v > 0 for v in push):
            raise OptionError(f"push_through_um must be positive finite µm; got {self.push_through_um!r}")
        object.__setattr__(self, "push_through_um", push)
        try:
            valid = estimation.REGISTRY.settings(self.estimator).names()
        except OptionError:
            valid = None  # an estimator without declared options checks its own when built
        unknown = sorted(set(self.estimator_options) - set(valid)) if valid is not None else []
        if unknown:
            raise OptionError(f"unknown estimator option {unknown[0]!r} of {self.estimator}; valid: {', '.join(sorted(valid))}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form."""
        return {f.name: (dict(getattr(self, f.name)) if isinstance(getattr(self, f.name), Mapping) else getattr(self, f.name))
                for f in dataclasses.fields(self)}
