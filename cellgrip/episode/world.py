"""Setting up the rig for an episode: :func:`simulated_rig` (the scenario as a simulated world),
the scripted-event hook ``_EventHook`` and :func:`estimator_context` (what the estimator is told
about the rig).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import OptionError
from ..estimation import EstimatorContext
from ..formations import Formation
from ..hardware.base import TweezersRig
from ..scenario import Scenario
from .config import ScriptedEvent, WorldConfig

class _EventHook:
    """Applies scripted events to the rig's simulator as frames pass."""

    def __init__(self, rig, index: dict[str, int], events: Sequence[ScriptedEvent]):
        self.rig = rig
        self.index = index
        self.pending = list(events)
        self.applied: list[dict] = []

    def __call__(self, t_s: float) -> None:
        sim = self.rig.simulator
        while self.pending and self.pending[0].t_s <= t_s:
            e = self.pending.pop(0)
            i = self.index[e.target]
            pos = sim.positions
            before = pos[i].copy()
            pos[i] = pos[i] + np.asarray(e.displacement_um, float) if e.displacement_um is not None else np.asarray(e.position_um, float)
            sim.set_positions(pos)
            self.applied.append({"t_s": float(sim.t), "target": e.target, "from_um": before.tolist(), "to_um": pos[i].tolist()})


def simulated_rig(scenario: Scenario, formation: Formation, seed: int = 0, world: WorldConfig | None = None):
    """A :class:`~cellgrip.hardware.SimulatedRig` holding the scenario with the formation at its start.

    Returns
    -------
    rig, hook
        The rig and a per-frame hook (pass it to :func:`run_episode` as ``on_frame``) that
        applies ``world.events``; ``hook.index`` maps ``"cell"``, ``"bead:i"``, ``"obstacle:j"``
        to simulator particle indices.
    """
    from ..hardware.simulated import SimulatedRig
    from ..sim import Camera, Simulator

    world = world or WorldConfig()
    sim = Simulator(world.physics, seed=seed, workspace_um=scenario.workspace, flow_um_s=world.flow_um_s)
    x, y, th = scenario.start
    index = {"cell": sim.add_particle(x, y, radius=formation.cell_radius, kind="cell")}
    for i, (bx, by) in enumerate(formation.beads(x, y, th)):
        index[f"bead:{i}"] = sim.add_particle(float(bx), float(by), radius=formation.bead_radius, kind="bead")
    for j, (ox, oy, r) in enumerate(scenario.obstacles):
        index[f"obstacle:{j}"] = sim.add_particle(float(ox), float(oy), radius=float(r), kind=world.obstacle_kind)
    rig = SimulatedRig(sim, limits=world.limits, camera=world.camera if world.camera is not None else Camera(), seed=seed,
                       dose_interval_s=world.dose_interval_s)
    rig.particle_index = dict(index)  # lets the episode read ground truth from the simulator
    for e in world.events:
        if e.target not in index:
            raise OptionError(f"ScriptedEvent target {e.target!r} does not exist (have {', '.join(index)})")
    return rig, _EventHook(rig, index, world.events)


def estimator_context(rig: TweezersRig, formation: Formation, power_per_trap_w: float | None = None,
                      trap_model: bool = True) -> EstimatorContext:
    """What an estimator can know of ``rig``: field of view, camera noise and, for a simulated
    rig, the physics and flow of its simulator.

    Parameters
    ----------
    rig
        The rig (a :class:`~cellgrip.hardware.SimulatedRig` exposes its ``camera`` and
        ``simulator``; a real rig only its limits).
    formation
        The gripper formation (number of beads, radii).
    power_per_trap_w
        Laser power of each gripper trap, W.
    trap_model
        Let the estimator model the gripper beads as held by their traps when the physics is known.
    """
    sim = getattr(rig, "simulator", None)
    cam = getattr(rig, "camera", None)
    flow = sim.flow_um_s if sim is not None else None
    return EstimatorContext.for_formation(
        formation,
        field_of_view_um=rig.limits.field_of_view_um,
        measurement_noise_um=float(cam.noise_um) if cam is not None else None,
        physics=sim.params if sim is not None else None,
        flow_um_s=tuple(float(v) for v in flow) if flow is not None else None,
        power_per_trap_w=power_per_trap_w,
        trap_model=trap_model,
    )
