"""Setting up the rig for an episode: :func:`simulated_rig` (the scenario as a simulated world),
the scripted-event hook ``_EventHook`` and ``_estimator_config_for`` (estimator noise models
from the rig).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import OptionError
from ..estimation import EstimatorConfig
from ..formations import Formation
from ..hardware.base import TweezersRig
from ..scenario import Scenario
from .config import EpisodeConfig, ScriptedEvent, WorldConfig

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


def _estimator_config_for(rig: TweezersRig, formation: Formation, power_per_trap_w: float, cfg: EpisodeConfig) -> EstimatorConfig:
    """Noise models from the rig: camera noise and, for a simulated rig, the physics."""
    kw: dict[str, Any] = {"field_of_view_um": rig.limits.field_of_view_um}
    sim = getattr(rig, "simulator", None)
    cam = getattr(rig, "camera", None)
    if cam is not None:
        kw["measurement_noise_um"] = max(float(cam.noise_um), 1e-3)
    if sim is not None:
        p = sim.params
        kw["cell_diffusion_um2_s"] = p.diffusion_um2_s(formation.cell_radius, p.cell_gap_um)
        kw["bead_diffusion_um2_s"] = p.diffusion_um2_s(formation.bead_radius, p.bead_gap_um)
        kw["obstacle_diffusion_um2_s"] = max(p.diffusion_um2_s(p.bead_radius_um, p.bead_gap_um),
                                             p.diffusion_um2_s(p.cell_radius_um, p.cell_gap_um))
        flow = getattr(sim, "_flow", None)
        if flow is not None:
            kw["flow_um_s"] = tuple(float(v) for v in flow)
        if cfg.trap_model:
            sample_w = float(p.sample_power_w(np.full(formation.n, power_per_trap_w))[0])
            k = p.trap_stiffness_pn_um(sample_w)
            kw["trap_relaxation_s"] = p.drag_pn_s_um(formation.bead_radius, p.bead_gap_um) / k
            kw["trap_variance_um2"] = p.kt_pn_um / k
    kw.update(cfg.estimator_options)
    return EstimatorConfig(**kw)
