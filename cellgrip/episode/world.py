"""The world of an episode: :class:`WorldConfig` and :class:`ScriptedEvent` (the simulated world
around a scenario), :func:`simulated_rig` (the scenario as a simulated world), the
scripted-event hook ``_EventHook`` and :func:`estimator_context` (what the estimator is told
about the rig).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ..errors import OptionError
from ..estimation import EstimatorContext
from ..formations import Formation
from ..hardware.base import RigLimits, TweezersRig
from ..scenario import Scenario
from ..options import Settings, option
from ..physics import PhysicalParams
from ..slm import SLM_RATE_HZ


@dataclass(frozen=True)
class ScriptedEvent(Settings):
    """A scripted change of the simulated world at a set time (for tests and figures).

    Parameters
    ----------
    t_s
        Simulated time at which it happens, s.
    target
        ``"cell"``, ``"bead:<i>"`` (gripper bead i, formation order) or ``"obstacle:<j>"``
        (scenario obstacle j).
    displacement_um
        ``(dx, dy)`` added to the particle's position, µm (a push); or
    position_um
        ``(x, y)`` the particle is moved to, µm (a placement).
    """

    component: ClassVar[str] = "scripted event"

    t_s: float = option(dataclasses.MISSING, "simulated time at which it happens, s", kind=float, ge=0)
    target: str = option(dataclasses.MISSING, "cell, bead:<i> or obstacle:<j>", kind=str)
    displacement_um: tuple[float, float] | None = option(None, "(dx, dy) added to the position, µm", kind=tuple,
                                                         length=2, none_ok=True)
    position_um: tuple[float, float] | None = option(None, "(x, y) the particle is moved to, µm", kind=tuple,
                                                     length=2, none_ok=True)

    def check(self) -> None:
        if (self.displacement_um is None) == (self.position_um is None):
            raise OptionError("ScriptedEvent needs exactly one of displacement_um or position_um")
        kind, _, idx = self.target.partition(":")
        if kind not in ("cell", "bead", "obstacle") or (kind != "cell" and not idx.isdigit()):
            raise OptionError(f"ScriptedEvent.target must be 'cell', 'bead:<i>' or 'obstacle:<j>'; got {self.target!r}")


@dataclass(frozen=True)
class WorldConfig(Settings):
    """The simulated world around a scenario.

    Parameters
    ----------
    physics
        :class:`~cellgrip.physics.PhysicalParams` (default physics: Brownian motion at 20 °C).
    limits
        Rig limits (BioRyx 200 defaults).
    camera
        The camera (:class:`cellgrip.sim.Camera`); ``None``: its defaults.
    flow_um_s
        Uniform flow ``(vx, vy)`` advecting every particle, µm/s.
    obstacle_kind
        Particle kind of the scenario's obstacles in the simulator (``"bead"`` or ``"cell"``);
        every obstacle diffuses freely.
    events
        :class:`ScriptedEvent` s.
    dose_interval_s
        Sampling interval of the rig's exposure-dose integral, s (one SLM tick by default: the
        traps move only at ticks, and at µm/s the beads move little within one).
    detector
        How the rig's camera makes its detections: ``"positions"`` (default: the position model
        of :class:`~cellgrip.sim.Camera`, true positions plus Gaussian noise, labelled) or the
        name of an image detector (:mod:`cellgrip.vision`: ``"opencv"``, ``"trackpy"``, a
        plug-in) run on brightfield frames rendered by ``frames``.
    detector_options
        The image detector's own options (``cellgrip options detector NAME``).
    frames
        The frame renderer (:class:`~cellgrip.sim.frames.FrameCamera`) of an image detector;
        ``None``: its defaults with the frame placed on the rig's field of view (set so when the
        world is built).
    vision_noise_um
        The rms detection error per axis the estimator assumes with an image detector, µm.
        0.03: the ``opencv`` detector's bead error on the default frames (docs/vision.md).
    """

    component: ClassVar[str] = "world"

    physics: PhysicalParams = field(default_factory=PhysicalParams)
    limits: RigLimits = field(default_factory=RigLimits)
    camera: Any = None
    flow_um_s: tuple[float, float] = option((0.0, 0.0), "uniform flow (vx, vy) advecting every particle, µm/s",
                                            length=2)
    obstacle_kind: str = option("bead", "particle kind of the scenario's obstacles", choices=("bead", "cell"))
    events: Sequence[ScriptedEvent] = ()
    dose_interval_s: float = option(1.0 / SLM_RATE_HZ, "sampling interval of the exposure-dose integral, s", gt=0)
    detector: str = option("positions",
                           "detections from the position model (positions) or an image detector on rendered frames")
    detector_options: Mapping[str, Any] = option({}, "the image detector's own options")
    frames: Any = None
    vision_noise_um: float = option(0.03, "rms detection error the estimator assumes with an image detector, µm",
                                    gt=0)

    def check(self) -> None:
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_s)))
        if self.detector != "positions":
            from .. import vision

            names = ["positions", *vision.available()]
            if self.detector not in names:
                raise OptionError(f"world: option detector must be one of {', '.join(names)}; got {self.detector!r}")
            options = dict(self.detector_options)
            values = vision.REGISTRY.settings(self.detector).from_mapping(options).to_dict()
            object.__setattr__(self, "detector_options", {k: values[k] for k in options})
            if self.frames is None:
                from ..hardware.vision import FrameVision

                object.__setattr__(self, "frames", FrameVision.frames_on(self.limits.field_of_view_um))
        elif self.detector_options:
            raise OptionError("world: option detector_options needs an image detector (detector is 'positions')")

    def to_dict(self) -> dict[str, Any]:
        from ..sim import Camera

        cam = self.camera if self.camera is not None else Camera()
        return {
            "physics": dataclasses.asdict(self.physics),
            "limits": dataclasses.asdict(self.limits),
            "camera": dataclasses.asdict(cam),
            "flow_um_s": list(self.flow_um_s),
            "obstacle_kind": self.obstacle_kind,
            "events": [dataclasses.asdict(e) for e in self.events],
            "dose_interval_s": self.dose_interval_s,
            **({} if self.detector == "positions" else {
                "detector": self.detector, "detector_options": dict(self.detector_options),
                "frames": dataclasses.asdict(self.frames) if self.frames is not None else None,
                "vision_noise_um": self.vision_noise_um}),
        }


class _EventHook:
    """Applies scripted events to the simulator of a simulated rig as frames pass."""

    def __init__(self, simulator, index: dict[str, int], events: Sequence[ScriptedEvent]):
        self.simulator = simulator
        self.index = index
        self.pending = list(events)
        self.applied: list[dict] = []

    def __call__(self, t_s: float) -> None:
        sim = self.simulator
        while self.pending and self.pending[0].t_s <= t_s:
            e = self.pending.pop(0)
            i = self.index[e.target]
            pos = sim.positions
            before = pos[i].copy()
            pos[i] = pos[i] + np.asarray(e.displacement_um, float) if e.displacement_um is not None else np.asarray(e.position_um, float)
            for b in range(sim.n_bodies):  # a member of a rigid body moves the whole body
                members = sim.body_members(b)
                if i in members:
                    pos[members] += pos[i] - before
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
    index = populate(sim, scenario, formation, world)
    rig = SimulatedRig(sim, limits=world.limits, camera=world.camera if world.camera is not None else Camera(), seed=seed,
                       dose_interval_s=world.dose_interval_s, particle_index=index,
                       vision=_vision(world, {"bead": formation.bead_radius, "cell": formation.cell_radius}))
    return rig, _EventHook(sim, index, world.events)


def populate(sim, scenario: Scenario, formation: Formation, world: WorldConfig) -> dict[str, int]:
    """Put the scenario's cell, the formation's beads at the start and the obstacles into ``sim``;
    the index of each (``"cell"``, ``"bead:i"``, ``"obstacle:j"``). Checks the world's events'
    targets."""
    x, y, th = scenario.start
    if formation.oriented:  # a non-round cell: a rigid body of its cover's discs (cellgrip.sim.bodies)
        members = sim.body_members(sim.add_body(cell_body(formation.cell, world.physics), x, y, th))
        index = {"cell": int(members[0]), **{f"cell:{m}": int(i) for m, i in enumerate(members[1:], 1)}}
    else:
        index = {"cell": sim.add_particle(x, y, radius=formation.cell_radius, kind="cell")}
    for i, (bx, by) in enumerate(formation.beads(x, y, th)):
        index[f"bead:{i}"] = sim.add_particle(float(bx), float(by), radius=formation.bead_radius, kind="bead")
    for j, (ox, oy, r) in enumerate(scenario.obstacles):
        index[f"obstacle:{j}"] = sim.add_particle(float(ox), float(oy), radius=float(r), kind=world.obstacle_kind)
    for e in world.events:
        if e.target not in index:
            raise OptionError(f"ScriptedEvent target {e.target!r} does not exist (have {', '.join(index)})")
    return index


def cell_body(shape, physics=None):
    """The simulator's rigid body of a non-round cell (:class:`cellgrip.shapes.CellShape`): an
    ellipse with Perrin's friction, any other outline as a cluster of its cover's spheres."""
    from ..sim.bodies import RigidBody

    if shape.shape != "ellipse":
        return RigidBody.cluster(shape.cover(), physics)
    body = RigidBody.ellipse(shape.a_um, shape.b_um, shape.cover(), physics)
    t = math.radians(shape.orientation_deg)
    if not t:
        return body
    turn = np.eye(3)
    turn[:2, :2] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
    return RigidBody(body.discs, turn @ body.friction @ turn.T, body.kind, body.gap_um, body.model)


def _vision(world: WorldConfig, radii_um: dict[str, float]):
    """The rig's frame pipeline of an image detector (looking for the scene's radii unless its
    options say otherwise), or ``None`` for the position model."""
    if world.detector == "positions":
        return None
    from ..hardware.vision import FrameVision

    return FrameVision.on_field(world.limits.field_of_view_um, world.detector, world.detector_options,
                                frames=world.frames, noise_um=world.vision_noise_um, radii_um=radii_um)


def estimator_context(rig: TweezersRig, formation: Formation, power_per_trap_w: float | None = None,
                      trap_model: bool = True) -> EstimatorContext:
    """What an estimator can know of ``rig``: field of view, camera noise and, for a simulated
    rig, the physics and flow of its simulator.

    Parameters
    ----------
    rig
        The rig: its limits, and what it reports (:meth:`~cellgrip.hardware.TweezersRig.physics`,
        :meth:`~cellgrip.hardware.TweezersRig.flow_um_s`,
        :meth:`~cellgrip.hardware.TweezersRig.measurement_noise_um`; a simulated rig reports all
        three, a real rig perhaps none).
    formation
        The gripper formation (number of beads, radii).
    power_per_trap_w
        Laser power of each gripper trap, W.
    trap_model
        Let the estimator model the gripper beads as held by their traps when the physics is known.
    """
    noise, flow = rig.measurement_noise_um(), rig.flow_um_s()
    turn = {}
    if formation.oriented:
        physics = rig.physics()
        if physics is not None:
            mobility = cell_body(formation.cell, physics).mobility
            turn["cell_rotational_diffusion_rad2_s"] = float(physics.kt_pn_um * mobility[2, 2])
        if noise is not None:
            turn["orientation_noise_rad"] = float(formation.cell.orientation_noise_rad(noise))
    return EstimatorContext.for_formation(
        formation,
        field_of_view_um=rig.limits.field_of_view_um,
        measurement_noise_um=float(noise) if noise is not None else None,
        physics=rig.physics(),
        flow_um_s=tuple(float(v) for v in flow) if flow is not None else None,
        power_per_trap_w=power_per_trap_w,
        trap_model=trap_model,
        **turn,
    )
