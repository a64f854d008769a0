"""Running closed-loop episodes: the glue between the planners and :mod:`cellgrip.episode`.

:func:`run_episode` builds the simulated world of a scenario (the gripped cell at the start, the
formation around it, every obstacle a freely diffusing particle), resolves the planner by name
through :mod:`planners` and runs :func:`cellgrip.episode.run_episode`. It lives in ``studies``
because it needs both the planners and cellgrip (cellgrip does not import planners).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import planners
from cellgrip.errors import OptionError
from cellgrip.episode import EpisodeConfig, EpisodeResult, ScriptedEvent, WorldConfig, run_episode as _run_episode
from cellgrip.episode import simulated_rig
from cellgrip.formations import Formation
from cellgrip.scenario import Scenario, load_scenario
from cellgrip.shapes import CellShape


def resolve(scenario: Scenario | str, formation: Formation | str, cell: CellShape | str | None = None,
            heading_deg: float = 0.0) -> tuple[Scenario, Formation]:
    """A :class:`Scenario` (file or shipped name) and a :class:`Formation` (kind or object).

    ``cell`` replaces the scenario's cell (a :class:`~cellgrip.shapes.CellShape` or a ``--cell``
    value such as ``"ellipse:3.75x2.5"``); a formation given as a kind grips the scenario's cell
    with its bead pattern turned ``heading_deg`` degrees.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if cell is not None:
        sc = sc.replace(cell=cell if isinstance(cell, CellShape) else CellShape.parse(cell))
    f = formation if isinstance(formation, Formation) else Formation.for_scenario(formation, sc, heading_deg=heading_deg)
    return sc, f


def run_episode(
    scenario: Scenario | str,
    formation: Formation | str = "G3",
    planner: str = "astar",
    controller: str | None = None,
    seed: int = 0,
    *,
    config: EpisodeConfig | None = None,
    world: WorldConfig | None = None,
    planner_options: Mapping[str, Any] | None = None,
    controller_options: Mapping[str, Any] | None = None,
    estimator: str | None = None,
    estimator_options: Mapping[str, Any] | None = None,
    events: Sequence[ScriptedEvent] = (),
    progress: Callable[[float, float], None] | None = None,
    on_vision_frame: Callable[[float, Any, Any], None] | None = None,
    record: str | Path | None = None,
    rig: str = "simulated",
    realtime: bool = False,
    faults: Sequence[Any] = (),
    stop_event: Any = None,
) -> EpisodeResult:
    """One seeded closed-loop episode on the simulated rig.

    Parameters
    ----------
    scenario, formation
        Scenario (object, file or shipped name) and formation (object or kind).
    planner
        Planner registry name.
    controller
        Controller registry name; ``None``: the config's (``config.controller``, by default
        ``"rules"``).
    seed
        Seed of the simulator and camera.
    config
        :class:`~cellgrip.episode.EpisodeConfig`; ``planner_options``/``controller_options``/
        ``estimator_options``, ``controller`` and ``estimator`` update it.
    world
        :class:`~cellgrip.episode.WorldConfig` (physics, rig limits, camera, flow; by default the
        scenario's ``[dynamics]``: obstacle kind and flow); ``events``
        are added to its scripted events.
    progress
        ``progress(t_elapsed_s, t_budget_s)`` after every control cycle.
    on_vision_frame
        With an image detector (``world.detector``): ``on_vision_frame(t_s, frame, measurement)``
        for every rendered frame and its detections (:class:`~cellgrip.hardware.vision.FrameVision`).
    record
        Write the episode's recording to this HDF5 file (:mod:`cellgrip.recording`); a failed
        episode writes none.
    rig
        ``"simulated"`` (:class:`~cellgrip.hardware.SimulatedRig`) or ``"slmsuite-sim"``: the slmsuite
        rig on simulated devices (:func:`cellgrip.hardware.slmsuite_sim.simulated_slmsuite_rig`:
        holograms on slmsuite's ``SimulatedSLM``, frames detected by ``world.detector``, ``opencv``
        when it is ``positions``); the scenario must lie where its SLM reaches.
    realtime
        With ``rig="slmsuite-sim"``: tie its world to the wall clock (a worker thread writes each
        hologram at its tick; missed ticks are real).
    faults
        :class:`~cellgrip.hardware.faults.Fault` objects to inject (docs/safety.md).
    stop_event
        A ``threading.Event``; set it to stop the episode (traps parked, laser off, ``user_stop``).
    """
    sc, f = resolve(scenario, formation)
    cfg = _merged_config(config or EpisodeConfig(), controller, planner_options, controller_options, estimator,
                         estimator_options)
    world = _world(sc, world, events)
    rig, hook = _simulated(rig, sc, f, seed, world, realtime, on_vision_frame)
    try:
        return _recorded(record, rig, hook, sc, f, planner, cfg, seed, world,
                         progress=progress, faults=faults, stop_event=stop_event)
    finally:
        rig.close()


def _recorded(record, rig, hook, sc: Scenario, f: Formation, planner: str, cfg: EpisodeConfig, seed: int,
              world: WorldConfig, **options) -> EpisodeResult:
    """The episode on ``rig``, written to the recording ``record`` (a path, or ``None``: none;
    an episode that fails writes none)."""
    recorder = None
    try:
        if record is not None:
            from cellgrip.recording import EpisodeRecorder

            recorder = EpisodeRecorder(record)
            recorder.attach(rig)
        result = _run_episode(rig, sc, f, planners.get_planner(planner), cfg, seed=seed, on_frame=hook, world=world,
                              **options)
        if recorder is not None:
            recorder.finish(result, scenario=sc, formation=f, planner=planner, seed=seed, config=cfg, world=world,
                            events_applied=hook.applied)
            recorder = None
        return result
    finally:
        if recorder is not None:
            recorder.abort()


def _world(sc: Scenario, world: WorldConfig | None, events: Sequence[ScriptedEvent]) -> WorldConfig:
    """``world`` (default: the scenario's ``[dynamics]``) with ``events`` added to its scripted events."""
    import dataclasses

    world = world or WorldConfig(flow_um_s=sc.flow_um_s, obstacle_kind=sc.obstacle_kind)
    return dataclasses.replace(world, events=tuple(world.events) + tuple(events)) if events else world


def _simulated(rig: str, sc: Scenario, f: Formation, seed: int, world: WorldConfig, realtime: bool, on_vision_frame):
    """The simulated rig ``rig`` (``"simulated"`` or ``"slmsuite-sim"``) around the scenario, and its
    per-frame hook; ``on_vision_frame`` gets the rendered frames of an image detector."""
    if rig == "slmsuite-sim":
        from cellgrip.hardware.slmsuite_sim import simulated_slmsuite_rig

        detector = world.detector if world.detector != "positions" else "opencv"
        return simulated_slmsuite_rig(sc, f, seed=seed, world=world, realtime=realtime, detector=detector,
                                      detector_options=world.detector_options)
    if rig != "simulated":
        raise OptionError(f"rig must be 'simulated' or 'slmsuite-sim'; got {rig!r}")
    made, hook = simulated_rig(sc, f, seed=seed, world=world)
    if on_vision_frame is not None and made.vision is not None:
        made.vision.sink = on_vision_frame
    return made, hook


def _merged_config(cfg: EpisodeConfig, controller, planner_options, controller_options, estimator,
                   estimator_options) -> EpisodeConfig:
    """``cfg`` with the components and options :func:`run_episode` was given on top of it."""
    import dataclasses

    changes: dict[str, Any] = {}
    if controller is not None and controller != cfg.controller:
        changes["controller"] = controller
    if planner_options:
        changes["planner_options"] = {**cfg.planner_options, **planner_options}
    if controller_options:
        changes["controller_options"] = {**cfg.controller_options, **controller_options}
    if estimator is not None and estimator != cfg.estimator:
        changes["estimator"] = estimator
    if estimator_options:
        changes["estimator_options"] = {**cfg.estimator_options, **estimator_options}
    return dataclasses.replace(cfg, **changes) if changes else cfg


def run_multi(scenario, kinds: Sequence[str] | None = None, method: str = "prioritised", *,
              config: EpisodeConfig | None = None, multi=None, seed: int = 0, world: WorldConfig | None = None,
              progress: Callable[[float, float], None] | None = None, planner_options: Mapping[str, Any] | None = None):
    """Carry every cell of a multi-cell scenario at once (:func:`cellgrip.episode.multi.run_multi_episode`)
    with the multi-formation planner ``method`` of :data:`planners.MULTI` (its ``planner_options``)
    and the sequential planner as the record's baseline.

    ``scenario`` is a :class:`~cellgrip.multicell.MultiScenario` or its file / shipped name;
    ``kinds`` the formation of each cell (default: :func:`~cellgrip.multicell.choose_formations`
    on the world's rig limits)."""
    from cellgrip.episode.multi import run_multi_episode
    from cellgrip.multicell import MultiScenario, choose_formations, load_multi_scenario

    sc = scenario if isinstance(scenario, MultiScenario) else load_multi_scenario(scenario)
    world = world or WorldConfig(flow_um_s=sc.base.flow_um_s, obstacle_kind=sc.base.obstacle_kind)
    if kinds is None:
        kinds = choose_formations(sc, world.limits.max_traps, world.limits.max_total_power_w)
    planner = planners.MULTI.create(method, **dict(planner_options or {}))
    baseline = None if getattr(planner, "one_at_a_time", False) else planners.MULTI.create("sequential")
    return run_multi_episode(sc, kinds, planner, config, multi, baseline=baseline, seed=seed, world=world,
                             progress=progress)


__all__ = ["resolve", "run_episode", "run_multi"]
