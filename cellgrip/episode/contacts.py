"""Contacts of the grip with free obstacles: :class:`ContactBook` (what happened, from the
simulator's ground truth) and :class:`ContactGuard` (what the loop does to avoid the contacts
its own motion would cause).

A *contact* is an interval in which the true surface gap between one particle of the grip (the
cell or a gripper bead) and one free obstacle is negative (the soft contact force acts). Each
contact records its start, duration, depth, the two particles, and which side closed the gap:
over the ``window_s`` before the contact began, the approach along the line of centres of the
commanded position of the grip particle (the formation's own motion) is compared with the
approach of the obstacle (its diffusion); the larger one closed it. See docs/safety.md,
"Contacts with obstacles".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..control import TrapCommand
from ..formations import Formation
from .state import GroundTruth


def pair_gaps(centres_um, radii_um, other_um, other_radii_um) -> np.ndarray:
    """``(k, m)`` surface gaps between ``k`` discs (centres ``(k, 2)``, radii ``(k,)``) and ``m``
    others (``(m, 2)``, ``(m,)``), µm (negative: overlapping)."""
    d = np.asarray(centres_um, float)[:, None, :] - np.asarray(other_um, float)[None, :, :]
    return np.hypot(d[..., 0], d[..., 1]) - np.asarray(radii_um, float)[:, None] - np.asarray(other_radii_um, float)[None, :]


@dataclass
class Contact:
    """One contact of a grip particle with an obstacle.

    Attributes
    ----------
    start_s
        When the true gap became negative, s from the first frame.
    duration_s
        How long it stayed negative, s (until the end of the episode if it never opened).
    depth_um
        Largest overlap, µm (minus the smallest gap).
    particle
        ``"cell"`` or ``"bead:<i>"``.
    obstacle
        Index of the obstacle in the scenario.
    closed_by
        ``"formation"`` (the commanded motion of the grip approached the obstacle more than the
        obstacle approached it) or ``"obstacle"``.
    formation_approach_um, obstacle_approach_um
        The two approaches over the window before the start, µm (positive: towards the other).
    """

    start_s: float
    duration_s: float
    depth_um: float
    particle: str
    obstacle: int
    closed_by: str
    formation_approach_um: float
    obstacle_approach_um: float

    def to_dict(self) -> dict:
        return {"start_s": round(self.start_s, 4), "duration_s": round(self.duration_s, 4),
                "depth_um": round(self.depth_um, 5), "particle": self.particle, "obstacle": self.obstacle,
                "closed_by": self.closed_by, "formation_approach_um": round(self.formation_approach_um, 4),
                "obstacle_approach_um": round(self.obstacle_approach_um, 4)}


class ContactBook:
    """Every contact of the grip with a free obstacle over an episode, from the ground truth.

    Parameters
    ----------
    truth
        The episode's :class:`~cellgrip.episode.state.GroundTruth`.
    window_s
        How far back the approaches are measured when a contact begins, s.
    """

    def __init__(self, truth: GroundTruth, window_s: float = 0.5):
        self.truth = truth
        self.window_s = float(window_s)
        self._history: deque = deque()  # (t_s, commanded grip (k, 2), true obstacles (m, 2))
        self._open: dict[tuple[int, int], Contact] = {}
        self.closed: list[Contact] = []

    def update(self, t_s: float, commanded_grip_um: np.ndarray) -> None:
        """Book the contacts at ``t_s`` (s from the first frame); ``commanded_grip_um`` ``(k, 2)``
        is where the command in force puts the cell (the formation centre, or each disc of a
        non-round cell's cover) and each bead, in the order of the truth's ``grip_index``."""
        tr = self.truth
        sim = tr.simulator
        pos, radii = sim.positions, sim.radii
        grip, obs = pos[tr.grip_index], pos[tr.obstacle_index]
        self._history.append((t_s, np.array(commanded_grip_um, float), obs.copy()))
        while len(self._history) > 1 and self._history[1][0] <= t_s - self.window_s:
            self._history.popleft()
        if not len(obs):
            return
        gaps = pair_gaps(grip, radii[tr.grip_index], obs, radii[tr.obstacle_index])
        touching = set(zip(*np.nonzero(gaps < 0.0)))
        for key in list(self._open):
            if key not in touching:
                c = self._open.pop(key)
                c.duration_s = t_s - c.start_s
                self.closed.append(c)
        for i, j in touching:
            key = (int(i), int(j))
            depth = float(-gaps[i, j])
            c = self._open.get(key)
            if c is None:
                self._open[key] = self._begin(t_s, key, grip, obs, depth)
            else:
                c.depth_um = max(c.depth_um, depth)

    def _begin(self, t_s: float, key: tuple[int, int], grip: np.ndarray, obs: np.ndarray, depth: float) -> Contact:
        i, j = key
        t0, grip0, obs0 = self._history[0]
        _, grip1, obs1 = self._history[-1]
        n = obs[j] - grip[i]
        norm = math.hypot(*n.tolist())
        n = n / norm if norm > 0 else np.zeros(2)
        approach_f = float((grip1[i] - grip0[i]) @ n)
        approach_o = float(-(obs1[j] - obs0[j]) @ n)
        closer = "formation" if approach_f > 0.0 and approach_f >= approach_o else "obstacle"
        k = getattr(self.truth, "n_cell", 1)
        return Contact(t_s, 0.0, depth, "cell" if i < k else f"bead:{i - k}", j, closer, approach_f, approach_o)

    def contacts(self, t_end_s: float) -> list[Contact]:
        """Every contact, in order of start; those still open end at ``t_end_s``."""
        still = [Contact(**{**c.__dict__, "duration_s": t_end_s - c.start_s}) for c in self._open.values()]
        return sorted(self.closed + still, key=lambda c: (c.start_s, c.particle, c.obstacle))


class ContactGuard:
    """Hold back a command whose footprint would close the gap to a predicted obstacle.

    The footprint the command asks for (the cell moved with the formation centre, the beads at
    the commanded traps) is checked against the obstacle estimates grown by ``k_sigma`` times
    the rms diffusion over the latency ``latency_s`` (``sqrt(2 D t)`` per axis). When a gap
    would fall below ``margin_um`` *and* shrink, the command is replaced: a formation that does
    not turn (G4, G6) steps aside (the motion's component towards the obstacle removed); if that
    still closes the gap, or for a G2/G3 (which push along their heading), it holds.

    Parameters
    ----------
    formation
        The gripper formation.
    diffusion_um2_s
        Diffusion coefficient of the obstacles, µm²/s.
    latency_s
        Time from the frame the estimate comes from to the moment the command lands, s.
    margin_um, k_sigma
        See above.
    """

    def __init__(self, formation: Formation, diffusion_um2_s: float, latency_s: float, margin_um: float,
                 k_sigma: float):
        self.formation = formation
        self.grow_um = k_sigma * math.sqrt(2.0 * diffusion_um2_s * latency_s)
        self.margin_um = float(margin_um)
        self._radii = np.concatenate([[formation.cell_radius], np.full(formation.n, formation.bead_radius)])
        self._slides = not formation.needs_rotation
        self.holds = 0
        self.steps_aside = 0

    def _gaps(self, cell: np.ndarray, beads: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
        """``(k, m)`` gaps of the cell and beads to the grown obstacles, µm."""
        return pair_gaps(np.vstack([cell[None, :], beads]), self._radii, obstacles[:, :2], obstacles[:, 2] + self.grow_um)

    def _closing(self, new: np.ndarray, now: np.ndarray) -> tuple[int, int] | None:
        """The (particle, obstacle) pair whose gap the command closes below the margin, if any."""
        bad = (new < self.margin_um) & (new < now - 1e-9)
        if not bad.any():
            return None
        k = int(np.argmin(np.where(bad, new, np.inf)))
        return divmod(k, new.shape[1])

    def filter(self, cmd: TrapCommand, state_now: np.ndarray, traps_now: np.ndarray, cell_um: np.ndarray,
               beads_um: np.ndarray, obstacles: np.ndarray) -> TrapCommand:
        """The command to send instead of ``cmd`` (``cmd`` itself when it closes no gap).

        ``state_now`` and ``traps_now`` are the latest command, ``cell_um`` and ``beads_um`` the
        cell and bead estimates and ``obstacles`` ``(m, 3)`` the obstacle estimates. The cell
        is predicted to move with the formation centre, each bead with its trap.
        """
        if not len(obstacles) or len(cmd.positions_um) != len(traps_now):
            return cmd
        cell_now = np.asarray(cell_um, float)
        beads_now = np.asarray(beads_um, float)
        now = self._gaps(cell_now, beads_now, obstacles)
        move = cmd.state[:2] - state_now[:2]
        new = self._gaps(cell_now + move, beads_now + (cmd.positions_um - traps_now), obstacles)
        pair = self._closing(new, now)
        if pair is None:
            return cmd
        f = self.formation
        if self._slides:
            i, j = pair
            centre = (cell_now + move) if i == 0 else beads_now[i - 1] + (cmd.positions_um[i - 1] - traps_now[i - 1])
            n = obstacles[j, :2] - centre
            n = n / max(math.hypot(*n.tolist()), 1e-12)
            aside = move - max(0.0, float(move @ n)) * n
            state = np.array([state_now[0] + aside[0], state_now[1] + aside[1], state_now[2]])
            traps = f.beads(*state)
            if self._closing(self._gaps(cell_now + aside, beads_now + (traps - traps_now), obstacles), now) is None:
                self.steps_aside += 1
                return TrapCommand(traps, cmd.powers_w, "step_aside", state, cmd.waypoint_index, cmd.finished,
                                   cmd.bead_deviation_um, cmd.prediction_um)
        self.holds += 1
        return TrapCommand(np.array(traps_now, float), cmd.powers_w, "guard_hold", np.array(state_now, float),
                           cmd.waypoint_index, cmd.finished, cmd.bead_deviation_um, cmd.prediction_um)


__all__ = ["Contact", "ContactBook", "ContactGuard", "pair_gaps"]
