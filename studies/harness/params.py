"""What a trial of each kind accepts, and how its parameters become the objects that run it.

Parameters are declared per kind (:func:`declared`): a few of the harness's own (``planner``,
``formation``, ``scenario``, ``seed``, ...) and every field of the settings dataclasses the trial
is built from, found by introspection so that a new field (of
:class:`~cellgrip.episode.EpisodeConfig`, :class:`~cellgrip.sim.transport.TransportSpec`,
:class:`~cellgrip.physics.PhysicalParams`, the camera, the rig limits) is a study parameter at
once. Nested settings are named with a dot: ``physics.temperature_k``, ``camera.noise_um``,
``limits.max_step_um``.

The builders (:func:`plan_problem`, :func:`episode_inputs`, :func:`transport_inputs`) are used
twice: by the spec check, once per distinct combination (so an out-of-range value stops the
study before any trial, with the constructor's message), and by the trial itself.
:func:`check_options` validates a component's options through its declared settings.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from pathlib import Path
from typing import Any, Mapping

from cellgrip.errors import OptionError, SpecError

OMPL_PLANNERS = ("rrtstar", "prmstar", "prm")
"""Planners that take ``time_limit_s`` and ``seed`` when they declare no settings (before the
seams work lands every planner declares its own)."""

ROLES = ("planner", "controller", "estimator")
"""Components whose options a spec sets in ``[options.ROLE.NAME]``."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One declared parameter: name, kind (``float``, ``int``, ``bool``, ``str``, ``list``,
    ``dict`` or ``None`` for anything JSON), whether ``None`` is allowed, and a doc line."""

    name: str
    kind: type | None
    none_ok: bool = False
    doc: str = ""

    def coerce(self, value: Any, where: str) -> Any:
        """``value`` in canonical form (integers given for a float become floats)."""
        bad = SpecError(f"{where}: must be {self.describe()}; got {value!r}")
        if value is None:
            if self.none_ok:
                return None
            raise bad
        k = self.kind
        if k is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            return float(value)
        if k is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad
            return value
        if k is bool and not isinstance(value, bool):
            raise bad
        if k is str and not isinstance(value, str):
            raise bad
        if k is list:
            if not isinstance(value, (list, tuple)):
                raise bad
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        if k is dict and not isinstance(value, Mapping):
            raise bad
        return value

    def describe(self) -> str:
        noun = {float: "a number", int: "an integer", bool: "true or false", str: "a string", list: "a list",
                dict: "a table", None: "a value"}[self.kind]
        return noun + (" or none" if self.none_ok else "")


def _kind_of(hint: Any) -> tuple[type | None, bool]:
    """(kind, none_ok) of a type hint."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        kind, _ = _kind_of(args[0]) if len(args) == 1 else (None, False)
        return kind, True
    if hint in (float, int, bool, str):
        return hint, False
    if hint is tuple or origin in (tuple, list, typing.Sequence) or hint is list:
        return list, False
    if origin in (dict, Mapping) or hint is dict:
        return dict, False
    import collections.abc as abc

    if origin in (abc.Sequence,):
        return list, False
    if origin in (abc.Mapping,):
        return dict, False
    return None, False


def _fields(cls, prefix: str = "", skip: tuple[str, ...] = ()) -> dict[str, Param]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in skip or f.name.startswith("_"):
            continue
        kind, none_ok = _kind_of(hints.get(f.name, Any))
        out[prefix + f.name] = Param(prefix + f.name, kind, none_ok, f"{cls.__name__}.{f.name}")
    return out


_COMMON = {
    "formation": Param("formation", str, doc="formation kind: G2, G3, G4 or G6"),
    "spacing_um": Param("spacing_um", float, doc="formation spacing, µm (Table I's valid range; default: beads touch the cell)"),
    "seed": Param("seed", int, doc="seed of the trial (simulator, camera, sampling planners)"),
}


@functools.lru_cache(maxsize=None)
def declared(kind: str) -> dict[str, Param]:
    """The parameters a trial of ``kind`` accepts, by name."""
    from cellgrip.hardware.base import RigLimits
    from cellgrip.physics import PhysicalParams

    physics = _fields(PhysicalParams, "physics.")
    _planned = {  # what plan and episode trials share: a planner on a scenario
        "planner": Param("planner", str, doc="planner registry name"),
        "scenario": Param("scenario", str, doc="shipped scenario name or TOML file (relative to the spec)"),
        "time_limit_s": Param("time_limit_s", float, doc="time limit of the randomised planners (those with a seed), s"),
    }
    if kind == "plan":
        return {
            **_COMMON,
            **_planned,
            "clearance_um": Param("clearance_um", float, doc="clearance of the problem, µm"),
            "rotation_cost": Param("rotation_cost", bool, doc="Eq. 6 counts rotation for G2/G3"),
        }
    if kind == "episode":
        from cellgrip.episode import EpisodeConfig
        from cellgrip.sim import Camera

        return {
            **_COMMON,
            **_planned,
            "controller": Param("controller", str, doc="controller registry name"),
            "rig": Param("rig", str, doc="rig registry name (default simulated)"),
            "rig_options": Param("rig_options", dict, doc="keyword arguments building a rig other than the simulated one"),
            "speed_um_s": Param("speed_um_s", float, doc="transport speed v of Eq. 6, µm/s (default: the scenario's)"),
            "omega_rad_s": Param("omega_rad_s", float, doc="angular speed ω of Eq. 6, rad/s (default: the scenario's)"),
            "flow_um_s": Param("flow_um_s", list, doc="uniform flow (vx, vy), µm/s"),
            "obstacle_kind": Param("obstacle_kind", str, doc="bead or cell"),
            "dose_interval_s": Param("dose_interval_s", float, doc="dose sampling interval, s"),
            **_fields(EpisodeConfig, skip=("controller", "controller_options", "planner_options", "estimator_options")),
            **_fields(Camera, "camera."),
            **_fields(RigLimits, "limits."),
            **physics,
        }
    if kind == "transport":
        from cellgrip.sim.transport import TransportSpec

        return {
            **_COMMON,
            "per_trap_sample_w": Param("per_trap_sample_w", float, doc="power of each trap at the sample, W"),
            **_fields(TransportSpec, skip=("kind",)),
            **physics,
        }
    raise SpecError(f"study.kind must be one of plan, episode, transport; got {kind!r}")


REQUIRED = {
    "plan": ("planner", "formation", "scenario"),
    "episode": ("planner", "controller", "formation", "scenario"),
    "transport": ("formation", "speed_um_s"),
}
"""Parameters every trial of a kind must have (``seed`` defaults to 0, the transport's power
comes from the grid or the bisection)."""


# -- components -------------------------------------------------------------------------------
def registry(role: str):
    """The registry of planners or controllers (estimators: ``None`` until they have one)."""
    if role == "planner":
        import planners

        return planners.REGISTRY
    if role == "controller":
        from cellgrip.control import REGISTRY

        return REGISTRY
    try:  # the estimator registry arrives with the seams work
        from cellgrip.estimation import REGISTRY as est  # type: ignore[attr-defined]
    except ImportError:
        return None
    return est


def settings_of(role: str, name: str):
    """The declared settings class of a component, or ``None`` if it declares none."""
    reg = registry(role)
    if reg is None:
        return None
    reg.get(name)  # unknown name: OptionError listing the valid ones
    try:
        return reg.settings(name)
    except OptionError:
        return None


def check_options(role: str, name: str, options: Mapping[str, Any]) -> dict:
    """Validate ``options`` of the component ``role``/``name``; return them canonical.

    Uses the component's declared settings (``REGISTRY.settings(name).from_mapping``); a
    component without declared settings is checked the way it checks itself (constructing it,
    or its options function).

    Raises
    ------
    OptionError
        Unknown component, unknown option or value out of range (the message names them).
    """
    options = dict(options)
    settings = settings_of(role, name)
    if settings is not None:
        values = settings.from_mapping(options).to_dict()
        return {k: _plain(values[k]) for k in options}
    _check_undeclared(role, name, options)
    return options


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _check_undeclared(role: str, name: str, options: dict) -> None:
    """Validation of components that declare no settings yet (before the seams work)."""
    if role == "controller":
        from cellgrip.control import make_controller
        from cellgrip.formations import Formation

        make_controller(name, Formation("G3"), **options)
    elif role == "estimator":
        from cellgrip.estimation import EstimatorConfig

        EstimatorConfig(**options)
    elif name == "astar":
        from planners.astar import AStarOptions

        AStarOptions.from_mapping(options)
    elif name in OMPL_PLANNERS:
        from planners.ompl_planners import check_options as ompl_check

        ompl_check(name, options)
    elif name == "trajopt":
        from planners.trajopt import check_options as trajopt_check

        trajopt_check(options)


def planner_takes(name: str, option_name: str) -> bool:
    """Whether the planner declares ``option_name`` (``seed``, ``time_limit_s``)."""
    settings = settings_of("planner", name)
    if settings is not None:
        return option_name in settings.names()
    return name in OMPL_PLANNERS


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
    try:
        from cellgrip.hardware import REGISTRY as rigs  # type: ignore[attr-defined]
    except ImportError:
        rigs = None
    if rigs is not None:
        return rigs.get(name)
    from cellgrip.hardware import SimulatedRig

    if name != "simulated":
        raise OptionError(f"unknown rig {name!r}; available: simulated")
    return SimulatedRig


def serial_only(params: Mapping[str, Any]) -> bool:
    """True when the trial runs on a rig that takes one trial at a time (real hardware)."""
    return bool(getattr(rig_class(params.get("rig", "simulated")), "serial_only", False))


# -- builders ---------------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _scenario(name: str, base_dir: str):
    from cellgrip.scenario import load_scenario

    candidate = Path(base_dir) / name if base_dir else None
    if candidate is not None and candidate.suffix == ".toml" and candidate.exists():
        return load_scenario(candidate)
    return load_scenario(name)


def _nested(params: Mapping[str, Any], prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in params.items() if k.startswith(prefix)}


def scenario_of(params: Mapping[str, Any], base_dir: str = ""):
    """The trial's scenario, with ``speed_um_s``/``omega_rad_s`` overrides (episodes)."""
    sc = _scenario(params["scenario"], base_dir)
    over = {k: params[k] for k in ("speed_um_s", "omega_rad_s") if k in params}
    return dataclasses.replace(sc, **over) if over else sc


def formation_of(params: Mapping[str, Any], physics=None):
    from cellgrip.formations import Formation

    kw = {}
    if physics is not None:
        kw = {"bead_radius": physics.bead_radius_um, "cell_radius": physics.cell_radius_um}
    return Formation(params["formation"], spacing=params.get("spacing_um"), **kw)


def physics_of(params: Mapping[str, Any]):
    from cellgrip.physics import PhysicalParams

    over = _nested(params, "physics.")
    return PhysicalParams(**over) if over else PhysicalParams()


def plan_problem(params: Mapping[str, Any], base_dir: str = ""):
    """The :class:`~cellgrip.planning.PlanningProblem` of a plan trial."""
    from cellgrip.planning import PlanningProblem

    kw = {k: params[k] for k in ("clearance_um", "rotation_cost") if k in params}
    return PlanningProblem(scenario_of(params, base_dir), formation_of(params), options=planner_options(params), **kw)


_WORLD_KEYS = ("flow_um_s", "obstacle_kind", "dose_interval_s")


def episode_inputs(params: Mapping[str, Any], base_dir: str = "") -> dict:
    """Keyword arguments of :func:`studies.episodes.run_episode` for an episode trial."""
    from cellgrip.episode import EpisodeConfig, WorldConfig
    from cellgrip.hardware.base import RigLimits
    from cellgrip.sim import Camera

    rig_class(params.get("rig", "simulated"))
    sc = scenario_of(params, base_dir)
    physics = physics_of(params)
    cfg_fields = {f.name for f in dataclasses.fields(EpisodeConfig)} - {"controller", "controller_options", "planner_options", "estimator_options"}
    cfg = EpisodeConfig(
        controller=params["controller"],
        planner_options=planner_options(params),
        controller_options=dict(params.get("controller_options", {})),
        estimator_options=dict(params.get("estimator_options", {})),
        **{k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items() if k in cfg_fields},
    )
    world_kw = {"flow_um_s": sc.flow_um_s, "obstacle_kind": sc.obstacle_kind}
    world_kw.update({k: (tuple(params[k]) if isinstance(params[k], list) else params[k]) for k in _WORLD_KEYS if k in params})
    camera = _nested(params, "camera.")
    limits = _nested(params, "limits.")
    world = WorldConfig(physics=physics, limits=RigLimits(**limits) if limits else RigLimits(),
                        camera=Camera(**camera) if camera else None, **world_kw)
    return dict(scenario=sc, formation=formation_of(params, physics), planner=params["planner"],
                controller=params["controller"], seed=int(params.get("seed", 0)), config=cfg, world=world)


def transport_inputs(params: Mapping[str, Any]) -> tuple:
    """``(TransportSpec, per_trap_sample_w, seed, PhysicalParams)`` of a transport trial."""
    from cellgrip.sim.transport import TransportSpec

    spec_fields = {f.name for f in dataclasses.fields(TransportSpec)} - {"kind"}
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items() if k in spec_fields}
    spec = TransportSpec(params["formation"], **kw)
    physics = physics_of(params)
    spec.formation(spec.physics(physics))  # a spacing outside Table I's range fails here, before any trial
    power = params.get("per_trap_sample_w")
    return spec, power, int(params.get("seed", 0)), physics


__all__ = ["Param", "REQUIRED", "ROLES", "check_options", "declared", "episode_inputs", "plan_problem",
           "planner_options", "rig_class", "serial_only", "transport_inputs"]
