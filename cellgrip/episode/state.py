"""The running state of one episode: :class:`EpisodeState`, its :class:`EpisodeBooks` and the
simulator's :class:`GroundTruth`.

:class:`EpisodeState` is what changes from frame to frame (the latest measurement and
estimate, the plan's margins, the replanning clocks, the commands in flight, the outcome);
:class:`EpisodeBooks` is what the record is made from (counts, extremes, CPU times).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..control import MANEUVERS
from ..estimation import Estimate
from ..hardware.base import TweezersRig
from ..measurement import Measurement
from ..planning import Plan
from ..motion import DiscsGap


@dataclass
class EpisodeBooks:
    """What an episode counts while it runs.

    Attributes
    ----------
    control_cpu_s, estimator_cpu_s
        CPU time of the controller with the path checks, and of the estimator, s.
    controller_ms, estimator_ms
        Wall time of every controller step and estimator update, ms.
    maneuver_ticks
        Control ticks per maneuver label (the paper's four always present, others as seen).
    sequence
        Maneuver runs in order, ``[[label, start_s, end_s], ...]`` (s from the first frame).
    min_gap_um, true_min_gap_um
        Smallest gap of the estimated (true: simulated, ``None`` on a real rig) cell and beads
        to the obstacles and walls, µm.
    max_deviation_um
        Largest bead deviation reported by the controller, µm.
    replans, frames, cycles
        Plans after the first, camera frames processed, control cycles commanded.
    """

    control_cpu_s: float = 0.0
    estimator_cpu_s: float = 0.0
    controller_ms: list = field(default_factory=list)
    estimator_ms: list = field(default_factory=list)
    maneuver_ticks: dict = field(default_factory=lambda: {m: 0 for m in MANEUVERS})
    sequence: list = field(default_factory=list)
    min_gap_um: float = math.inf
    true_min_gap_um: float | None = None
    max_deviation_um: float = 0.0
    replans: int = 0
    frames: int = 0
    cycles: int = 0

    def count_maneuver(self, label: str, t_s: float) -> None:
        """One tick of ``label`` at ``t_s`` (s from the first frame): ticks and runs."""
        self.maneuver_ticks[label] = self.maneuver_ticks.get(label, 0) + 1
        if self.sequence and self.sequence[-1][0] == label:
            self.sequence[-1][2] = t_s
        else:
            self.sequence.append([label, t_s, t_s])

    def maneuver_runs(self) -> dict:
        """Number of runs per maneuver label (the paper's four always present)."""
        runs = {m: 0 for m in MANEUVERS}
        for label, *_ in self.sequence:
            runs[label] = runs.get(label, 0) + 1
        return runs


class GroundTruth:
    """The true state a rig reports (:meth:`~cellgrip.hardware.TweezersRig.ground_truth`), as the
    episode reads it: the true cell and the true gap of the grip to the obstacles.

    :meth:`of` returns ``None`` for a rig that reports none (a real rig).
    """

    def __init__(self, simulator, layout: Mapping[str, int], n_beads: int):
        self.simulator = simulator
        self.cell_index = layout["cell"]
        members = [self.cell_index] + [layout[k] for k in sorted((k for k in layout if k.startswith("cell:")),
                                                                  key=lambda k: int(k[5:]))]
        self.grip_index = np.array(members + [layout[f"bead:{i}"] for i in range(n_beads)])
        self.n_cell = len(members)  # the cell's particles (one, or a rigid body's members) lead grip_index
        # a non-round cell is a rigid body of the simulator: the one whose first member is "cell"
        self.cell_body = next((b for b in range(getattr(simulator, "n_bodies", 0))
                               if int(simulator.body_members(b)[0]) == self.cell_index), None)
        self.obstacle_index = np.array([v for k, v in layout.items() if k.startswith("obstacle:")], dtype=int)
        self._gap = None  # (particles, DiscsGap of the grip, obstacle discs buffer [x, y, radius])

    @classmethod
    def of(cls, rig: TweezersRig, n_beads: int) -> "GroundTruth | None":
        truth = rig.ground_truth()
        return None if truth is None else cls(truth.particles, truth.index, n_beads)

    def cell(self) -> np.ndarray:
        """The true cell centre ``(2,)`` (a non-round cell's reference point), µm (a copy)."""
        if self.cell_body is not None:
            return self.simulator.body_poses()[self.cell_body, :2]
        return self.simulator.positions[self.cell_index].copy()

    def cell_pose(self) -> np.ndarray | None:
        """A non-round cell's true pose ``(x, y, θ)`` (µm, rad), ``None`` for a round cell."""
        return None if self.cell_body is None else self.simulator.body_poses()[self.cell_body]

    def min_gap_um(self, workspace) -> float:
        """The true gap of the cell and beads to the obstacles and walls now, µm."""
        sim, oi = self.simulator, self.obstacle_index
        if self._gap is None or self._gap[0] != sim.n_particles:  # radii are fixed once added
            tr = sim.radii
            obs = np.zeros((len(oi), 3))
            obs[:, 2] = tr[oi]
            self._gap = (sim.n_particles, DiscsGap(tr[self.grip_index], workspace), obs)
        _, gap, obs = self._gap
        tp = sim.positions
        obs[:, :2] = tp[oi]
        return gap(tp[self.grip_index], obs)


@dataclass
class EpisodeState:
    """What changes from frame to frame of an episode.

    Attributes
    ----------
    measurement, estimate
        The latest frame and the estimate made from it.
    t_start_s
        Rig time of the first frame, s.
    plan_clearance_um, plan_shrink_um
        The clearance the current plan was made with, and how much it shrank the obstacles
        (pushing through), µm.
    ignored
        Track ids left out of the current plan (they touched the formation).
    first_plan, last_plan
        The first plan and the latest one.
    budget_s
        Time budget of the episode, s.
    last_replan_s, last_try_s
        Rig time of the latest replan and the latest planning attempt, s.
    blocked_since_s
        Since when no path has been found (the formation holds), s; ``None``: not blocked.
    escape_since_s
        Since when the cell has been too far from the formation centre, s; ``None``: it is not.
    guard_hold_since_s
        Since when the contact guard has held the formation, s; ``None``: it does not.
    frame_period_s, prev_frame_s
        Measured period of the camera frames and time of the previous frame, s.
    committed_tick_s
        The SLM tick the latest command lands on, s.
    commands
        The latest trap commands ``(applied_at_s, traps_um, state)``, oldest first (at most 8).
    outcome, detail
        How the episode ended (``None`` while it runs) and in words.
    """

    measurement: Measurement
    estimate: Estimate
    t_start_s: float
    plan_clearance_um: float
    commands: list
    committed_tick_s: float
    plan_shrink_um: float = 0.0
    ignored: set = field(default_factory=set)
    first_plan: Plan | None = None
    last_plan: Plan | None = None
    budget_s: float = math.inf
    last_replan_s: float = 0.0
    last_try_s: float = 0.0
    blocked_since_s: float | None = None
    escape_since_s: float | None = None
    guard_hold_since_s: float | None = None
    frame_period_s: float | None = None
    prev_frame_s: float = 0.0
    outcome: str | None = None
    detail: str = ""

    @property
    def t_s(self) -> float:
        """Rig time of the latest frame, s."""
        return self.measurement.t_s

    @property
    def elapsed_s(self) -> float:
        """Time since the first frame, s."""
        return self.measurement.t_s - self.t_start_s

    def end(self, outcome: str, detail: str) -> None:
        """Set the outcome."""
        self.outcome, self.detail = outcome, detail

    def remember_command(self, applied_at_s: float, traps_um: np.ndarray, state: np.ndarray) -> None:
        """Keep a command (the last 8) to know which one is in force at a frame."""
        self.commands.append((applied_at_s, traps_um, state.copy()))
        if len(self.commands) > 8:
            del self.commands[0]
        self.committed_tick_s = applied_at_s

    def command_in_force(self) -> tuple:
        """``(applied_at_s, traps_um, state)`` of the command in force at the latest frame (the
        latest applied by then; the oldest kept if none is)."""
        t = self.measurement.t_s + 1e-12
        for c in reversed(self.commands):
            if c[0] <= t:
                return c
        return self.commands[0]


__all__ = ["EpisodeBooks", "EpisodeState", "GroundTruth"]
