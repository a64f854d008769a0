"""What an episode produces: :data:`OUTCOMES`, :class:`EpisodeLog` (the time series),
:class:`EpisodeRecord` (the plain-number result), :class:`EpisodeResult`, :func:`config_hash`
and the JSON helper ``_json_default``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..planning import Plan



# -- results ---------------------------------------------------------------------------------
@dataclass
class EpisodeLog:
    """Time series of one episode, one row per logged control cycle.

    Attributes
    ----------
    t_s
        ``(T,)`` rig time of the frame each row was computed from, s.
    cell
        ``(T, 2)`` estimated cell centre, µm.
    beads
        ``(T, n, 2)`` estimated bead centres, µm.
    traps
        ``(T, n, 2)`` commanded trap positions, µm.
    state
        ``(T, 3)`` commanded formation state ``(x, y, θ)``.
    maneuver
        ``(T,)`` maneuver names.
    waypoint_index
        ``(T,)`` waypoint being approached.
    obstacles
        Per row, the ``(m_t, 3)`` obstacle estimates ``[x, y, r]``.
    bead_deviation
        ``(T, n)`` bead deviations of controller step (iii), µm.
    true_cell
        ``(T, 2)`` true cell centre from the simulator, µm, or ``None`` on a real rig.
    prediction
        Per row, the ``(N + 1, 2)`` cell path a predictive controller expected over its horizon
        (µm), or ``None``.
    plans
        Every plan's waypoints, with the time it was made (s from the start):
        ``[(t_s, (m, 3) array)]``.
    """

    t_s: list = field(default_factory=list)
    cell: list = field(default_factory=list)
    beads: list = field(default_factory=list)
    traps: list = field(default_factory=list)
    state: list = field(default_factory=list)
    maneuver: list = field(default_factory=list)
    waypoint_index: list = field(default_factory=list)
    obstacles: list = field(default_factory=list)
    bead_deviation: list = field(default_factory=list)
    true_cell: list | None = None
    plans: list = field(default_factory=list)
    prediction: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_s)

    def arrays(self) -> dict[str, np.ndarray]:
        """The fixed-shape series as numpy arrays."""
        out = {k: np.asarray(getattr(self, k)) for k in ("t_s", "cell", "beads", "traps", "state", "waypoint_index", "bead_deviation")}
        out["maneuver"] = np.asarray(self.maneuver, dtype=object)
        if self.true_cell is not None:
            out["true_cell"] = np.asarray(self.true_cell)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (lists)."""
        d = {k: np.asarray(getattr(self, k)).tolist() for k in ("t_s", "cell", "beads", "traps", "state", "waypoint_index", "bead_deviation")}
        d["maneuver"] = list(self.maneuver)
        d["obstacles"] = [np.asarray(o).tolist() for o in self.obstacles]
        d["true_cell"] = None if self.true_cell is None else np.asarray(self.true_cell).tolist()
        d["plans"] = [{"t_s": t, "waypoints": np.asarray(w).tolist()} for t, w in self.plans]
        d["prediction"] = [None if p is None else np.asarray(p).tolist() for p in self.prediction]
        return d


@dataclass
class EpisodeRecord:
    """The result of one episode: plain numbers (docs/design.md, "Results"), JSON-serialisable.

    Attributes
    ----------
    success
        True when the outcome is ``goal_reached``.
    outcome
        One of :data:`OUTCOMES`.
    transport_time_s
        Rig time from the first frame to the end of the episode, s.
    planned_time_s
        Eq. 6 time of the first plan, s.
    time_ratio
        ``transport_time_s / planned_time_s``.
    path_length_um, rotation_rad
        Distance travelled and total absolute heading change of the commanded formation state.
    planned_length_um, planned_rotation_rad
        The same for the first plan.
    maneuvers
        Number of maneuver runs (consecutive ticks of one maneuver) per maneuver name.
    maneuver_ticks
        Number of control ticks per maneuver name.
    maneuver_sequence
        The runs in order: ``[[name, start_s, end_s], ...]``.
    replans
        Plans made after the first.
    min_clearance_um
        Smallest gap between the estimated cell and beads and the estimated obstacles or walls
        over the episode, µm.
    max_bead_deviation_um
        Largest bead deviation of controller step (iii), µm.
    laser_energy_j
        Laser energy drawn, J (∫ total laser power dt).
    exposure_dose_j_um2
        Exposure dose at the cell, J/µm²: the light energy of the traps that crossed the cell per
        unit area (∫ volume-mean intensity dt; linear absorption), from the rig's books
        (:mod:`cellgrip.dose` on the simulated rig); ``None`` if the rig keeps none.
    peak_intensity_w_um2
        Largest intensity of the traps' light at any point of the cell over the episode, W/µm²
        (non-linear damage), from the rig's books; ``None`` if the rig keeps none.
    planning_cpu_s, control_cpu_s, estimator_cpu_s
        CPU time of planning (all plans), of the controller with the path checks, and of the
        estimator, s.
    controller_median_ms, estimator_median_ms
        Median wall time per call, ms.
    cycles, frames
        Control cycles (SLM ticks commanded) and camera frames processed.
    final_cell_error_um
        Distance of the final cell estimate from the goal, µm.
    true_final_cell_error_um, true_min_clearance_um
        The same from the simulator's ground truth (``None`` on a real rig).
    formation, planner, controller, scenario
        What ran.
    seed
        The episode's seed (``None`` if the rig is not seeded).
    controller_p99_ms
        99th percentile of the controller's wall time per call, ms.
    controller_fallbacks
        Ticks on which a controller with a fallback (``mpc``: the rules step after a failed or
        late solve) used it.
    contacts
        Every contact of the cell or a bead with a free obstacle (true gap below zero), from the
        ground truth: ``start_s``, ``duration_s``, ``depth_um``, ``particle``, ``obstacle``,
        ``closed_by`` (``"formation"`` or ``"obstacle"``) and the two approaches, µm
        (:class:`~cellgrip.episode.contacts.Contact`); ``None`` on a real rig.
    contacts_by_formation, contacts_by_obstacle
        How many of them the formation's motion closed, and how many an obstacle's diffusion.
    guard_holds, guard_steps_aside
        Ticks on which the contact guard held the formation, or stepped it aside.
    safety_events
        Every safety action of the watchdog (:class:`~cellgrip.episode.safety.SafetyEvent`):
        ``cause``, ``detail``, ``t_fault_s``, ``t_seen_s``, ``t_frozen_s``, ``t_laser_off_s``,
        ``t_cleared_s`` (s from the first frame; ``None``: did not happen).
    backend_max_jump_um, backend_max_power_w
        Largest jump of one trap between two commands, µm, and largest total laser power, W,
        that reached the rig's backend.
    final_orientation_error_deg, true_final_orientation_error_deg
        A non-round cell's orientation at the end against the goal heading, estimated and true
        (a simulated rig), degrees, modulo the outline's symmetry (180° for an ellipse);
        ``None`` (and left out of :meth:`to_dict`) for a round cell.
    config_hash
        SHA-256 of the full configuration (scenario, formation, planner and its options,
        controller and its options, episode config, rig limits and world), hex.
    detail
        Free text on how it ended.
    """

    success: bool
    outcome: str
    transport_time_s: float
    planned_time_s: float
    time_ratio: float
    path_length_um: float
    rotation_rad: float
    planned_length_um: float
    planned_rotation_rad: float
    maneuvers: dict
    maneuver_ticks: dict
    maneuver_sequence: list
    replans: int
    min_clearance_um: float
    max_bead_deviation_um: float
    laser_energy_j: float
    exposure_dose_j_um2: float | None
    planning_cpu_s: float
    control_cpu_s: float
    estimator_cpu_s: float
    controller_median_ms: float
    estimator_median_ms: float
    cycles: int
    frames: int
    final_cell_error_um: float
    true_final_cell_error_um: float | None
    true_min_clearance_um: float | None
    formation: str
    planner: str
    controller: str
    scenario: str
    seed: int | None
    config_hash: str
    detail: str = ""
    controller_p99_ms: float = 0.0
    controller_fallbacks: int = 0
    peak_intensity_w_um2: float | None = None
    contacts: list | None = None
    contacts_by_formation: int | None = None
    contacts_by_obstacle: int | None = None
    guard_holds: int = 0
    guard_steps_aside: int = 0
    safety_events: list = field(default_factory=list)
    backend_max_jump_um: float = 0.0
    backend_max_power_w: float = 0.0
    final_orientation_error_deg: float | None = None
    true_final_orientation_error_deg: float | None = None

    _OMITTED_WHEN_NONE = ("final_orientation_error_deg", "true_final_orientation_error_deg")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (plain numbers, strings, lists); the orientation errors only for a
        non-round cell."""
        d = dataclasses.asdict(self)
        for k in self._OMITTED_WHEN_NONE:
            if d[k] is None:
                del d[k]
        return json.loads(json.dumps(d, default=_json_default))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def summary(self) -> str:
        """One line for a terminal."""
        m = self.maneuvers
        return (
            f"{self.formation} {self.outcome:<17} t={self.transport_time_s:7.1f} s (plan {self.planned_time_s:6.1f} s, "
            f"×{self.time_ratio:4.2f})  replans {self.replans:2d}  retain/rotate/translate "
            f"{m.get('retain', 0)}/{m.get('rotate', 0)}/{m.get('translate', 0)}  min gap {self.min_clearance_um:5.2f} µm  "
            f"max dev {self.max_bead_deviation_um:4.2f} µm  laser {self.laser_energy_j:6.1f} J"
            + (f"  orientation error {self.final_orientation_error_deg:4.1f}°"
               if self.final_orientation_error_deg is not None else "")
        )


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


@dataclass
class EpisodeResult:
    """What :func:`run_episode` returns: the record, the time series and the plans."""

    record: EpisodeRecord
    log: EpisodeLog
    first_plan: Plan | None
    last_plan: Plan | None


def config_hash(payload: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a configuration mapping, key order independent."""
    text = json.dumps(payload, sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()
