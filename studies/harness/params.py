"""What a trial of each kind accepts, and how its parameters become the objects that run it.

Parameters are declared per kind (:func:`declared`): a few of the harness's own (``planner``,
``formation``, ``scenario``, ``seed``, ...) and every declared option of the settings the trial
is built from (:class:`~cellgrip.episode.EpisodeConfig`, :class:`~cellgrip.episode.WorldConfig`,
:class:`~cellgrip.sim.transport.TransportSpec`, :class:`~cellgrip.physics.PhysicalParams`, the
camera, the rig limits), asked of each through :meth:`cellgrip.options.Settings.declared`, so
that a new option is a study parameter at once, checked against the same range. Nested settings
are named with a dot: ``physics.temperature_k``, ``camera.noise_um``, ``limits.max_step_um``.

The builders (:func:`plan_problem`, :func:`episode_inputs`, :func:`transport_inputs`) are used
twice: by the spec check, once per distinct combination (so an out-of-range value stops the
study before any trial, with the constructor's message), and by the trial itself.
:func:`check_options` validates a component's options through its declared settings.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any, Mapping

from cellgrip.errors import OptionError, SpecError
from cellgrip.options import Declaration

ROLES = ("planner", "controller", "estimator")
"""Components whose options a spec sets in ``[options.ROLE.NAME]``."""


def _any(value: Any) -> bool:
    return True


ANY = Declaration(object, "any JSON value", test=_any, valid="a value")
"""What an option swept in the grid (``options.ROLE.NAME.OPTION``) accepts here; its component's
settings check it when the trial is built."""


def coerce(decl: Declaration, value: Any, where: str) -> Any:
    """``value`` checked against ``decl`` in the canonical form of a trial's parameters (numbers
    given as integers for a float become floats, lists stay lists); :class:`SpecError` naming
    ``where`` and the valid values."""
    try:
        checked = decl.check("", where, value)
    except OptionError:
        raise SpecError(f"{where}: must be {decl.range_text()}; got {value!r}") from None
    return _plain(checked)


def _declared(settings_cls, prefix: str = "", skip: tuple[str, ...] = ()) -> dict[str, Declaration]:
    """The declarations of a settings class, named ``prefix + option``."""
    return {prefix + name: decl for name, _, decl in settings_cls.declared() if name not in skip}


_COMMON = {
    "formation": Declaration(str, "formation kind: G2, G3, G4 or G6"),
    "spacing_um": Declaration(float, "formation spacing, µm (Table I's valid range; default: beads touch the cell)"),
    "seed": Declaration(int, "seed of the trial (simulator, camera, sampling planners)"),
}


@functools.lru_cache(maxsize=None)
def declared(kind: str) -> dict[str, Declaration]:
    """The parameters a trial of ``kind`` accepts, by name."""
    from cellgrip.hardware.base import RigLimits
    from cellgrip.physics import PhysicalParams

    physics = _declared(PhysicalParams, "physics.")
    _planned = {  # what plan and episode trials share: a planner on a scenario
        "planner": Declaration(str, "planner registry name"),
        "scenario": Declaration(str, "shipped scenario name or TOML file (relative to the spec)"),
        "time_limit_s": Declaration(float, "time limit of the randomised planners (those with a seed), s", gt=0),
        "formation_heading_deg": Declaration(float, "turn of the bead pattern about the cell from the direction of "
                                                    "motion, degrees (default 0)"),
    }
    if kind == "plan":
        return {
            **_COMMON,
            **_planned,
            "clearance_um": Declaration(float, "clearance of the problem, µm", ge=0),
            "rotation_cost": Declaration(bool, "Eq. 6 counts rotation for G2/G3"),
        }
    if kind == "episode":
        from cellgrip.episode import EpisodeConfig, WorldConfig
        from cellgrip.sim import Camera
        from cellgrip.sim.frames import FrameCamera

        return {
            **_COMMON,
            **_planned,
            "rig": Declaration(str, "rig registry name (default simulated; slmsuite-sim: the slmsuite rig on simulated devices)"),
            "rig_options": Declaration(dict, "keyword arguments building a rig other than the simulated one"),
            "speed_um_s": Declaration(float, "transport speed v of Eq. 6, µm/s (default: the scenario's)", gt=0),
            "omega_rad_s": Declaration(float, "angular speed ω of Eq. 6, rad/s (default: the scenario's)", gt=0),
            **_declared(WorldConfig, skip=("events",)),
            **_declared(EpisodeConfig, skip=("controller_options", "planner_options", "estimator_options")),
            **_declared(Camera, "camera."),
            **_declared(FrameCamera, "frames."),
            **_declared(RigLimits, "limits."),
            **physics,
        }
    if kind == "transport":
        from cellgrip.sim.transport import TransportSpec

        return {
            **_COMMON,
            "per_trap_sample_w": Declaration(float, "power of each trap at the sample, W", gt=0),
            **_declared(TransportSpec, skip=("kind",)),
            **physics,
        }
    if kind == "multi":
        from cellgrip.episode import EpisodeConfig
        from cellgrip.episode.multi import MultiConfig
        from cellgrip.sim import Camera

        return {
            "scenario": Declaration(str, "shipped multi-cell scenario name or TOML file (relative to the spec)"),
            "method": Declaration(str, "multi-formation planner (planners.MULTI): sequential, prioritised, pvd"),
            "cells": Declaration(int, "carry the scenario's first N cells (default: all)", ge=1),
            "formation": Declaration(str, "formation of every cell: G2, G3, G4, G6, or auto (the scenario's, else "
                                          "chosen under the shared laser budget)"),
            "controller": Declaration(str, "controller registry name (every formation its own instance)"),
            "seed": _COMMON["seed"],
            **_declared(MultiConfig, skip=("planner_options",)),
            **_declared(EpisodeConfig, skip=("controller", "controller_options", "planner_options", "estimator_options")),
            **_declared(Camera, "camera."),
            **_declared(RigLimits, "limits."),
            **physics,
        }
    raise SpecError(f"study.kind must be one of plan, episode, transport, multi; got {kind!r}")


REQUIRED = {
    "plan": ("planner", "formation", "scenario"),
    "episode": ("planner", "controller", "formation", "scenario"),
    "transport": ("formation", "speed_um_s"),
    "multi": ("method", "scenario"),
}
"""Parameters every trial of a kind must have (``seed`` defaults to 0, the transport's power
comes from the grid or the bisection)."""


# -- components -------------------------------------------------------------------------------
def check_options(role: str, name: str, options: Mapping[str, Any]) -> dict:
    """Validate ``options`` of the component ``role``/``name`` by its declared settings; return
    them canonical (:func:`studies.components.check_options`)."""
    from studies.components import check_options as check

    return check(role, name, options)


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def planner_takes(name: str, option_name: str) -> bool:
    """Whether the planner declares ``option_name`` (``seed``, ``time_limit_s``)."""
    from studies.components import settings_of

    return option_name in settings_of("planner", name).names()


def planner_options(params: Mapping[str, Any]) -> dict:
    """The planner options of a plan or episode trial: the spec's, plus, for a randomised planner
    (one that declares a ``seed``, as in the planner bench), the trial's ``seed`` and
    ``time_limit_s``. Deterministic planners keep their own time limits."""
    name = params["planner"]
    opts = dict(params.get("planner_options", {}))
    if planner_takes(name, "seed"):
        opts.setdefault("seed", int(params.get("seed", 0)))
        if "time_limit_s" in params and planner_takes(name, "time_limit_s"):
            opts.setdefault("time_limit_s", float(params["time_limit_s"]))
    return opts


# -- rigs -------------------------------------------------------------------------------------
def rig_class(name: str) -> type:
    """The rig class registered as ``name`` (``simulated``)."""
    from studies.components import registry

    return registry("rig").get(name)


def serial_only(params: Mapping[str, Any]) -> bool:
    """True when the trial runs on a rig that takes one trial at a time (real hardware)."""
    return bool(getattr(rig_class(params.get("rig", "simulated")), "serial_only", False))


# -- builders ---------------------------------------------------------------------------------
def _scenario_source(name: str, base_dir: str) -> str | Path:
    """A spec's scenario: the TOML file relative to the spec's folder, else the name as given."""
    candidate = Path(base_dir) / name if base_dir else None
    if candidate is not None and candidate.suffix == ".toml" and candidate.exists():
        return candidate
    return name


@functools.lru_cache(maxsize=64)
def _scenario(name: str, base_dir: str):
    from cellgrip.scenario import load_scenario

    return load_scenario(_scenario_source(name, base_dir))


def _nested(params: Mapping[str, Any], prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in params.items() if k.startswith(prefix)}


def scenario_of(params: Mapping[str, Any], base_dir: str = ""):
    """The trial's scenario, with ``speed_um_s``/``omega_rad_s`` overrides (episodes)."""
    sc = _scenario(params["scenario"], base_dir)
    over = {k: params[k] for k in ("speed_um_s", "omega_rad_s") if k in params}
    return dataclasses.replace(sc, **over) if over else sc


def formation_of(params: Mapping[str, Any], physics=None, scenario=None):
    """The trial's formation (gripping ``scenario``'s cell when it has a non-round one)."""
    from cellgrip.formations import Formation

    kw = {}
    if physics is not None:
        kw = {"bead_radius": physics.bead_radius_um, "cell_radius": physics.cell_radius_um}
    if "formation_heading_deg" in params:
        kw["heading_deg"] = params["formation_heading_deg"]
    if scenario is not None and scenario.cell is not None:
        kw["cell"] = scenario.cell
    return Formation(params["formation"], spacing=params.get("spacing_um"), **kw)


def physics_of(params: Mapping[str, Any]):
    from cellgrip.physics import PhysicalParams

    over = _nested(params, "physics.")
    return PhysicalParams(**over) if over else PhysicalParams()


def plan_problem(params: Mapping[str, Any], base_dir: str = ""):
    """The :class:`~cellgrip.planning.PlanningProblem` of a plan trial."""
    from cellgrip.planning import PlanningProblem

    kw = {k: params[k] for k in ("clearance_um", "rotation_cost") if k in params}
    sc = scenario_of(params, base_dir)
    return PlanningProblem(sc, formation_of(params, scenario=sc), options=planner_options(params), **kw)


def episode_inputs(params: Mapping[str, Any], base_dir: str = "") -> dict:
    """Keyword arguments of :func:`studies.episodes.run_episode` for an episode trial."""
    from cellgrip.episode import EpisodeConfig, WorldConfig
    from cellgrip.hardware.base import RigLimits
    from cellgrip.sim import Camera

    rig_class(params.get("rig", "simulated"))
    sc = scenario_of(params, base_dir)
    physics = physics_of(params)
    cfg_fields = set(EpisodeConfig.names()) - {"controller", "controller_options", "planner_options", "estimator_options"}
    cfg = EpisodeConfig(
        controller=params["controller"],
        planner_options=planner_options(params),
        controller_options=dict(params.get("controller_options", {})),
        estimator_options=dict(params.get("estimator_options", {})),
        **{k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items() if k in cfg_fields},
    )
    world_kw = {"flow_um_s": sc.flow_um_s, "obstacle_kind": sc.obstacle_kind}
    world_kw.update({k: (tuple(params[k]) if isinstance(params[k], list) else params[k]) for k in WorldConfig.names() if k in params})
    camera = _nested(params, "camera.")
    limits = _nested(params, "limits.")
    frames = _nested(params, "frames.")
    world = WorldConfig(physics=physics, limits=RigLimits(**limits) if limits else RigLimits(),
                        camera=Camera(**camera) if camera else None,
                        frames=_frames(frames, limits) if frames else None, **world_kw)
    return dict(scenario=sc, formation=formation_of(params, physics, sc), planner=params["planner"],
                controller=params["controller"], seed=int(params.get("seed", 0)), config=cfg, world=world)


@functools.lru_cache(maxsize=64)
def _multi_scenario(name: str, base_dir: str):
    from cellgrip.multicell import load_multi_scenario

    return load_multi_scenario(_scenario_source(name, base_dir))


def multi_inputs(params: Mapping[str, Any], base_dir: str = "") -> dict:
    """Keyword arguments of :func:`studies.episodes.run_multi` for a multi trial
    (the formations chosen, and the budget checked, as :func:`cellgrip.multicell.choose_formations` does)."""
    from cellgrip.episode import EpisodeConfig, WorldConfig
    from cellgrip.episode.multi import MultiConfig
    from cellgrip.hardware.base import RigLimits
    from cellgrip.multicell import choose_formations
    from cellgrip.sim import Camera

    sc = _multi_scenario(params["scenario"], base_dir)
    if "cells" in params:
        sc = sc.first(int(params["cells"]))
    fields = set(EpisodeConfig.names()) - {"controller", "controller_options", "planner_options", "estimator_options"}
    cfg = EpisodeConfig(controller=params.get("controller", "rules"),
                        controller_options=dict(params.get("controller_options", {})),
                        **{k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items() if k in fields})
    multi = MultiConfig(**{k: params[k] for k in MultiConfig.names() if k in params})
    camera, limits = _nested(params, "camera."), _nested(params, "limits.")
    lim = RigLimits(**limits) if limits else RigLimits()
    world = WorldConfig(physics=physics_of(params), limits=lim, camera=Camera(**camera) if camera else None,
                        flow_um_s=sc.base.flow_um_s, obstacle_kind=sc.base.obstacle_kind)
    kind = params.get("formation", "auto")
    powers = {k: cfg.laser_power_w for k in ("G2", "G3", "G4", "G6")} if cfg.laser_power_w is not None else None
    kinds = choose_formations(sc, lim.max_traps, lim.max_total_power_w, None if kind == "auto" else kind, powers)
    return dict(scenario=sc, kinds=kinds, method=params["method"], config=cfg, multi=multi,
                seed=int(params.get("seed", 0)), world=world)


def _frames(frames: Mapping[str, Any], limits: Mapping[str, Any]):
    """The :class:`~cellgrip.sim.frames.FrameCamera` of ``frames.*`` parameters, on the field of
    view of the rig (its corner and size follow the field of view unless given)."""
    import dataclasses

    from cellgrip.hardware.base import RigLimits
    from cellgrip.hardware.vision import FrameVision

    base = FrameVision.frames_on((RigLimits(**limits) if limits else RigLimits()).field_of_view_um)
    return dataclasses.replace(base, **{k: (tuple(v) if isinstance(v, list) else v) for k, v in frames.items()})


def transport_inputs(params: Mapping[str, Any]) -> tuple:
    """``(TransportSpec, per_trap_sample_w, seed, PhysicalParams)`` of a transport trial."""
    from cellgrip.sim.transport import TransportSpec

    spec_fields = set(TransportSpec.names()) - {"kind"}
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items() if k in spec_fields}
    spec = TransportSpec(params["formation"], **kw)
    physics = physics_of(params)
    spec.formation(spec.physics(physics))  # a spacing outside Table I's range fails here, before any trial
    power = params.get("per_trap_sample_w")
    return spec, power, int(params.get("seed", 0)), physics


__all__ = ["ANY", "REQUIRED", "ROLES", "check_options", "coerce", "declared", "episode_inputs", "plan_problem",
           "planner_options", "rig_class", "serial_only", "transport_inputs"]
