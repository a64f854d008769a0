"""One rig shared by several formations: :func:`simulated_multi_rig` (the simulated world of a
multi-cell scenario), :class:`RigHub` (every formation's traps in one command per tick, one
camera frame for all) and :class:`FormationView` (the rig as one formation's episode sees it).

Each formation's episode runs on its :class:`FormationView`: its commands are parts of the hub's
one command, and its frames are the hub's frames without the detections of the *other*
formations' cells and beads (those within ``attribution_um`` of where their own estimators put
them): the other formations are known moving obstacles, kept apart by the plan, not obstacles
to plan around. The free obstacles every formation sees and estimates as in a single episode.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..formations import Formation
from ..hardware.base import SampleTruth, TweezersRig
from ..measurement import Measurement
from ..multicell import MultiScenario
from .world import WorldConfig, _vision


def simulated_multi_rig(scenario: MultiScenario, formations: Sequence[Formation], seed: int = 0,
                        world: WorldConfig | None = None, limits=None):
    """A :class:`~cellgrip.hardware.SimulatedRig` holding every cell, each formation at its
    cell's start, and the obstacles. Returns ``(rig, index)``; ``index`` maps ``"c<i>:cell"``,
    ``"c<i>:bead:<k>"`` and ``"obstacle:<j>"`` to simulator particles."""
    from ..hardware.simulated import SimulatedRig
    from ..sim import Camera, Simulator

    world = world or WorldConfig()
    sim = Simulator(world.physics, seed=seed, workspace_um=scenario.base.workspace, flow_um_s=world.flow_um_s)
    index: dict[str, int] = {}
    for i, (f, (x, y, th)) in enumerate(zip(formations, scenario.starts)):
        index[f"c{i}:cell"] = sim.add_particle(float(x), float(y), radius=f.cell_radius, kind="cell")
        for k, (bx, by) in enumerate(f.beads(x, y, th)):
            index[f"c{i}:bead:{k}"] = sim.add_particle(float(bx), float(by), radius=f.bead_radius, kind="bead")
    for j, (ox, oy, r) in enumerate(scenario.base.obstacles):
        index[f"obstacle:{j}"] = sim.add_particle(float(ox), float(oy), radius=float(r), kind=world.obstacle_kind)
    f0 = formations[0]
    rig = SimulatedRig(sim, limits=limits or world.limits, camera=world.camera if world.camera is not None else Camera(),
                       seed=seed, dose_interval_s=world.dose_interval_s, particle_index=index,
                       vision=_vision(world, {"bead": f0.bead_radius, "cell": f0.cell_radius}))
    return rig, index


class RigHub:
    """The shared rig: collects each formation's part of the command, sends them as one command
    when a frame is next read, and hands every formation the same frames.

    Parameters
    ----------
    rig
        The rig.
    parts
        Each formation's traps at the start, ``(n_i, 2)`` µm, and their powers ``(n_i,)`` W.
    attribution_um
        A detection this close to another formation's estimated cell or bead is that formation's.
    """

    def __init__(self, rig: TweezersRig, parts: Sequence[tuple[np.ndarray, np.ndarray]], attribution_um: float = 1.0):
        self.rig = rig
        self.parts = [(np.asarray(p, float).reshape(-1, 2), np.asarray(w, float).reshape(-1)) for p, w in parts]
        self.attribution_um = float(attribution_um)
        self.frame_no = 0
        self.frame: Measurement | None = None
        self.given = [0] * len(parts)
        self.dirty = True
        self.owned = [np.zeros((0, 2))] * len(parts)  # where each formation's cell and beads are believed to be
        self.applied_at: list[float] = []

    def stage(self, i: int, positions_um, powers_w) -> float:
        """Formation ``i``'s part of the next command; the tick it will take effect (s)."""
        pos = np.asarray(positions_um, float).reshape(-1, 2)
        pw = np.asarray(powers_w, float).reshape(-1)
        if len(pos) != len(self.parts[i][0]) or len(pw) != len(pos):
            raise ValueError(f"formation {i} must command {len(self.parts[i][0])} traps with one power each; "
                             f"got {len(pos)} and {len(pw)}")
        self.parts[i] = (pos.copy(), pw.copy())
        self.dirty = True
        return self.rig.limits.next_tick_s(self.rig.time_s + self.rig.command_lead_s)

    def flush(self) -> None:
        """Send every formation's part as one command (when any changed since the last)."""
        if self.dirty and not self.rig.stopped:
            pos = np.vstack([p for p, _ in self.parts])
            pw = np.concatenate([w for _, w in self.parts])
            self.applied_at.append(self.rig.set_traps(pos, pw))
        self.dirty = False

    def read(self, i: int, timeout_s: float | None) -> Measurement | None:
        """The next frame for formation ``i``: a new one from the rig (sending the command first)
        if ``i`` has seen the latest, without the other formations' cells and beads."""
        if self.given[i] == self.frame_no:
            self.flush()
            m = self.rig.read(timeout_s)
            if m is None:
                return None
            self.frame, self.frame_no = m, self.frame_no + 1
        self.given[i] = self.frame_no
        return self._without_others(i, self.frame)

    def believe(self, i: int, centres_um) -> None:
        """Where formation ``i``'s cell and beads are believed to be ``(k, 2)`` µm."""
        self.owned[i] = np.asarray(centres_um, float).reshape(-1, 2)

    def _without_others(self, i: int, m: Measurement) -> Measurement:
        others = [c for j, c in enumerate(self.owned) if j != i and len(c)]
        if not others or not len(m.positions):
            return m
        c = np.vstack(others)
        d = np.hypot(m.positions[:, None, 0] - c[None, :, 0], m.positions[:, None, 1] - c[None, :, 1]).min(axis=1)
        keep = d > self.attribution_um
        if keep.all():
            return m
        pick = lambda a: None if a is None else a[keep]  # noqa: E731
        return Measurement(m.t_s, m.positions[keep], m.radii[keep], pick(m.ids), m.received_s, pick(m.kinds),
                           pick(m.orientations_rad),
                           None if m.contours is None else tuple(c for c, k in zip(m.contours, keep) if k))


class FormationView:
    """The shared rig as formation ``i``'s episode sees it: its part of the command, the hub's
    frames without the other formations, its own cell's dose and ground truth; everything else
    is the rig's."""

    def __init__(self, hub: RigHub, i: int, index: dict[str, int] | None, n_beads: int):
        self._hub, self._i = hub, i
        self._rig = hub.rig
        self._truth_index = None
        if index is not None:
            self._truth_index = {"cell": index[f"c{i}:cell"],
                                 **{f"bead:{k}": index[f"c{i}:bead:{k}"] for k in range(n_beads)},
                                 **{k: v for k, v in index.items() if k.startswith("obstacle:")}}

    def __getattr__(self, name):
        return getattr(self._rig, name)

    def set_traps(self, positions_um, powers_w) -> float:
        return self._hub.stage(self._i, positions_um, powers_w)

    def read(self, timeout_s: float | None = None) -> Measurement | None:
        return self._hub.read(self._i, timeout_s)

    def ground_truth(self) -> SampleTruth | None:
        truth = self._rig.ground_truth()
        return None if truth is None or self._truth_index is None else SampleTruth(truth.particles, self._truth_index)

    @property
    def cell_dose_j_um2(self) -> float | None:
        if self._truth_index is None or not hasattr(self._rig, "exposure_dose_j_um2"):
            return self._rig.cell_dose_j_um2
        return float(self._rig.exposure_dose_j_um2(self._truth_index["cell"]))

    @property
    def cell_peak_intensity_w_um2(self) -> float | None:
        if self._truth_index is None or not hasattr(self._rig, "peak_intensity_w_um2"):
            return self._rig.cell_peak_intensity_w_um2
        return float(self._rig.peak_intensity_w_um2(self._truth_index["cell"]))


class FormationGaps:
    """The true gaps between the formations (cells and beads) of a simulated rig, frame by frame:
    the smallest gap per pair and how often a pair came into contact (gap ≤ 0 after > 0)."""

    def __init__(self, particles, index: dict[str, int], n_beads: Sequence[int]):
        self.particles = particles
        self.groups = [np.array([index[f"c{i}:cell"]] + [index[f"c{i}:bead:{k}"] for k in range(n)])
                       for i, n in enumerate(n_beads)]
        self.min_gap_um = math.inf
        self.collisions = 0
        self._touching: set[tuple[int, int]] = set()
        self.series: list[tuple[float, float]] = []
        """``(t_s, smallest gap between any two formations now, µm)`` per update."""

    def update(self, t_s: float) -> None:
        pos, rad = self.particles.positions, self.particles.radii
        now = math.inf
        for i in range(len(self.groups)):
            for j in range(i + 1, len(self.groups)):
                a, b = self.groups[i], self.groups[j]
                d = np.hypot(pos[a, None, 0] - pos[None, b, 0], pos[a, None, 1] - pos[None, b, 1])
                gap = float((d - rad[a, None] - rad[None, b]).min())
                now = min(now, gap)
                if gap <= 0.0 and (i, j) not in self._touching:
                    self.collisions += 1
                    self._touching.add((i, j))
                elif gap > 0.0:
                    self._touching.discard((i, j))
        self.min_gap_um = min(self.min_gap_um, now)
        self.series.append((float(t_s), now))


__all__ = ["FormationGaps", "FormationView", "RigHub", "simulated_multi_rig"]
