"""A study is a file: the TOML spec, its validation and its expansion into trials.

A spec (see ``studies/specs/*.toml`` and the README's "Studies" section)::

    [study]
    name = "planner-comparison"      # required
    kind = "plan"                    # required: plan | episode | transport
    description = "..."
    trial_timeout_s = 120            # wall-clock limit of one trial, s (a longer one is a failed row)
    max_attempts = 3                 # a trial whose worker died this often is failed
    save_logs = false                # episodes: write each time series beside the store

    [grid]                           # every value a list; the study is the product
    planner = ["astar", "rrtstar"]
    formation = ["G2", "G4"]
    scenario = ["fig5"]
    seed = { start = 0, count = 10 } # or a list of integers
    "options.planner.astar.headings" = [8, 16]   # a component option swept like a parameter

    [fixed]                          # one value for every trial
    clearance_um = 0.5

    [options.planner.rrtstar]        # per-component options, checked by the component's settings
    range_um = 40.0

    [[exclude]]                      # combinations left out: every key given must match
    planner = "rrtstar"
    formation = ["G2"]

    [bisection]                      # transport studies: minimum power per grid point (Table II)
    seeds = 10
    required = 9
    rel_tol = 0.03

:func:`load_spec` checks all of it before any trial runs; any error is a
:class:`~cellgrip.errors.SpecError` whose one-line message names the file and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from cellgrip.errors import CellgripError, SpecError
from cellgrip.options import Declaration

from . import params as P
from .keys import KINDS, Trial, canonical_json

TOP_KEYS = ("study", "grid", "fixed", "options", "exclude", "bisection")
STUDY_KEYS = {
    "name": Declaration(str, "name of the study"),
    "kind": Declaration(str, "plan, episode or transport"),
    "description": Declaration(str, "what the study is for"),
    "trial_timeout_s": Declaration(float, "wall-clock limit of one trial, s"),
    "max_attempts": Declaration(int, "attempts of a trial whose worker died"),
    "save_logs": Declaration(bool, "write each episode's time series beside the store"),
}
BISECTION_KEYS = {
    "seeds": Declaration(int, "seeds per power level"),
    "seed_start": Declaration(int, "first seed"),
    "required": Declaration(int, "successes a power level needs"),
    "rel_tol": Declaration(float, "relative width at which the bisection stops"),
    "failure_modes": Declaration(bool, "record how the runs below the minimum failed"),
}
OPTION_PARAMS = {"planner": "planner_options", "controller": "controller_options", "estimator": "estimator_options"}
"""Where each role's options go in a trial's parameters."""


@dataclass(frozen=True)
class BisectionSpec:
    """The minimum-power search of a transport study (the protocol of Table II).

    Attributes
    ----------
    seeds
        Seeds run at every tested power (common random numbers).
    required
        Successes needed for a power to pass (9 of 10 in Table II).
    rel_tol
        The search stops when the bracket ``hi / lo`` is below ``1 + rel_tol``.
    failure_modes
        Also run every seed at the largest failing power (how the formation fails).
    """

    seeds: tuple[int, ...] = tuple(range(10))
    required: int = 9
    rel_tol: float = 0.03
    failure_modes: bool = True


@dataclass(frozen=True)
class StudySpec:
    """A validated study spec (build it with :func:`load_spec` or :func:`parse_spec`)."""

    name: str
    kind: str
    text: str
    source: str = "<spec>"
    base_dir: str = ""
    description: str = ""
    grid: Mapping[str, tuple] = field(default_factory=dict)
    fixed: Mapping[str, Any] = field(default_factory=dict)
    options: Mapping[str, Mapping[str, Mapping[str, Any]]] = field(default_factory=dict)
    exclude: tuple = ()
    trial_timeout_s: float | None = None
    max_attempts: int = 3
    save_logs: bool = False
    bisection: BisectionSpec | None = None

    @property
    def content(self) -> dict:
        """The spec's meaning as plain data (comments and layout of the text do not count)."""
        return {"name": self.name, "kind": self.kind, "grid": {k: list(v) for k, v in self.grid.items()},
                "fixed": dict(self.fixed), "options": self.options, "exclude": list(self.exclude),
                "trial_timeout_s": self.trial_timeout_s, "max_attempts": self.max_attempts,
                "save_logs": self.save_logs,
                "bisection": None if self.bisection is None else {**self.bisection.__dict__,
                                                                  "seeds": list(self.bisection.seeds)}}

    @property
    def hash(self) -> str:
        """SHA-256 (hex) of :attr:`content`."""
        return hashlib.sha256(canonical_json(self.content).encode()).hexdigest()

    def points(self) -> list[dict]:
        """Every grid combination merged with the fixed settings, exclusions removed, in grid order."""
        names = list(self.grid)
        out = []
        for values in itertools.product(*(self.grid[n] for n in names)):
            combo = dict(zip(names, values))
            if any(_matches(combo, ex) for ex in self.exclude):
                continue
            out.append({**self.fixed, **combo})
        return out

    def trial(self, point: Mapping[str, Any]) -> Trial:
        """The trial of one point: options of the components it uses folded into it."""
        params = {k: v for k, v in point.items() if not k.startswith("options.")}
        for role, key in OPTION_PARAMS.items():
            name = point.get(role) if role != "estimator" else point.get("estimator", "kalman")
            opts = dict(self.options.get(role, {}).get(name, {})) if name is not None else {}
            for k, v in point.items():
                if k.startswith(f"options.{role}."):
                    comp, _, opt = k[len(f"options.{role}."):].partition(".")
                    if comp == name:
                        opts[opt] = v
            if opts:
                params[key] = opts
        return Trial(self.kind, params)

    def trials(self) -> list[Trial]:
        """The study's trials (a bisection study makes its trials as it goes: none here)."""
        if self.bisection is not None:
            return []
        return [self.trial(p) for p in self.points()]


def _matches(combo: Mapping[str, Any], exclude: Mapping[str, tuple]) -> bool:
    return all(combo.get(k) in vals for k, vals in exclude.items())


def load_spec(path: str | Path) -> StudySpec:
    """Read and check a spec file (see the module docstring); :class:`SpecError` on any error."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec ({exc.strerror or exc})") from None
    return parse_spec(text, source=str(path), base_dir=str(path.parent))


def parse_spec(text: str, source: str = "<spec>", base_dir: str = "", check: bool = True) -> StudySpec:
    """Check a spec's text and return the :class:`StudySpec` (``check=False``: the structure
    only, not the values of every combination; for specs already stored)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from None
    try:
        spec = _build(data, text, source, base_dir, check)
        if check:
            _check_points(spec)
    except SpecError as exc:
        msg = str(exc)
        raise SpecError(msg if msg.startswith(source) else f"{source}: {msg}") from None
    return spec


def _build(data: dict, text: str, source: str, base_dir: str, check: bool = True) -> StudySpec:
    for k in data:
        if k not in TOP_KEYS:
            raise SpecError(f"unknown key {k!r}; a spec has the tables {', '.join(TOP_KEYS)}")
    study = _table(data, "study", required=True)
    for k, v in study.items():
        if k not in STUDY_KEYS:
            raise SpecError(f"study.{k}: unknown key; valid keys are {', '.join(STUDY_KEYS)}")
        study[k] = P.coerce(STUDY_KEYS[k], v, f"study.{k}")
    for k in ("name", "kind"):
        if not study.get(k):
            raise SpecError(f"study.{k}: missing (required)")
    kind = study["kind"]
    if kind not in KINDS:
        raise SpecError(f"study.kind: must be one of {', '.join(KINDS)}; got {kind!r}")
    timeout = study.get("trial_timeout_s")
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise SpecError(f"study.trial_timeout_s: must be a number > 0 s; got {timeout!r}")
    attempts = study.get("max_attempts", 3)
    if attempts < 1:
        raise SpecError(f"study.max_attempts: must be an integer >= 1; got {attempts!r}")
    declared = P.declared(kind)
    grid = _grid(_flatten(_table(data, "grid", required=True), "grid"), declared)
    fixed = {}
    for k, v in _flatten(_table(data, "fixed"), "fixed").items():
        if k in grid:
            raise SpecError(f"fixed.{k}: also in [grid]; give each parameter in one place")
        fixed[k] = P.coerce(_param(k, declared, f"fixed.{k}"), v, f"fixed.{k}")
    options = _options(_table(data, "options"), check)
    exclude = _excludes(data.get("exclude", []), grid, declared)
    bisection = _bisection(data.get("bisection"), kind, grid, fixed)
    for req in P.REQUIRED[kind]:
        if req not in grid and req not in fixed:
            raise SpecError(f"grid.{req}: missing; a {kind} study needs {', '.join(P.REQUIRED[kind])} in [grid] or [fixed]")
    if kind == "transport" and bisection is None and "per_trap_sample_w" not in grid and "per_trap_sample_w" not in fixed:
        raise SpecError("grid.per_trap_sample_w: missing; give the power or a [bisection] table")
    return StudySpec(name=study["name"], kind=kind, text=text, source=source, base_dir=base_dir,
                     description=study.get("description", ""), grid=grid, fixed=fixed, options=options,
                     exclude=exclude, trial_timeout_s=timeout, max_attempts=attempts,
                     save_logs=study.get("save_logs", False), bisection=bisection)


def _table(data: Mapping, name: str, required: bool = False) -> dict:
    if name not in data:
        if required:
            raise SpecError(f"[{name}]: missing (required)")
        return {}
    v = data[name]
    if not isinstance(v, Mapping):
        raise SpecError(f"{name}: must be a table")
    return dict(v)


def _flatten(table: Mapping, where: str, prefix: str = "") -> dict:
    out = {}
    for k, v in table.items():
        name = prefix + k
        if isinstance(v, Mapping) and not (name == "seed" and set(v) <= {"start", "count"}):
            out.update(_flatten(v, where, name + "."))
        else:
            out[name] = v
    return out


def _param(name: str, declared: Mapping[str, Declaration], where: str) -> Declaration:
    if name.startswith("options."):
        role, _, rest = name[len("options."):].partition(".")
        comp, _, opt = rest.partition(".")
        if role not in P.ROLES or not comp or not opt:
            raise SpecError(f"{where}: an option sweep is named options.ROLE.NAME.OPTION with ROLE one of {', '.join(P.ROLES)}")
        return P.ANY
    if name not in declared:
        close = [d for d in declared if d.split(".")[-1] == name.split(".")[-1]]
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise SpecError(f"{where}: unknown parameter{hint}; see `cellgrip study params KIND` for the valid ones")
    return declared[name]


def _grid(grid: Mapping, declared: Mapping[str, Declaration]) -> dict[str, tuple]:
    if not grid:
        raise SpecError("[grid]: empty; give at least one parameter with a list of values")
    out = {}
    for k, v in grid.items():
        where = f"grid.{k}"
        param = _param(k, declared, where)
        if k == "seed" and isinstance(v, Mapping):
            start, count = v.get("start", 0), v.get("count")
            if any(isinstance(x, bool) or not isinstance(x, int) for x in (start, count)) or start < 0 or count < 1:
                raise SpecError(f"{where}: a seed range is {{start = S, count = N}} with integers S >= 0, N >= 1; got {dict(v)!r}")
            v = list(range(start, start + count))
        if not isinstance(v, list):
            raise SpecError(f"{where}: must be a list of values (one value goes in [fixed])")
        if not v:
            raise SpecError(f"{where}: empty list (empty grid)")
        values = tuple(P.coerce(param, x, where) for x in v)
        seen = set()
        for x in values:
            text = json.dumps(x, sort_keys=True)
            if text in seen:
                raise SpecError(f"{where}: value {x!r} given twice")
            seen.add(text)
        if k == "seed" and any(s < 0 for s in values):
            raise SpecError(f"{where}: seeds must be integers >= 0")
        out[k] = values
    return out


def _options(table: Mapping, check: bool = True) -> dict:
    out: dict[str, dict] = {}
    for role, comps in table.items():
        if role not in P.ROLES:
            raise SpecError(f"options.{role}: unknown component kind; valid are {', '.join(P.ROLES)}")
        if not isinstance(comps, Mapping):
            raise SpecError(f"options.{role}: must be a table of [options.{role}.NAME] tables")
        out[role] = {}
        for name, opts in comps.items():
            where = f"options.{role}.{name}"
            if not isinstance(opts, Mapping):
                raise SpecError(f"{where}: must be a table of options")
            try:
                out[role][name] = P.check_options(role, name, dict(opts)) if check else dict(opts)
            except CellgripError as exc:
                raise SpecError(f"{where}: {exc}") from None
    return out


def _excludes(items, grid: Mapping[str, tuple], declared) -> tuple:
    if not isinstance(items, list):
        raise SpecError("exclude: must be an array of tables ([[exclude]])")
    out = []
    for i, ex in enumerate(items):
        if not isinstance(ex, Mapping) or not ex:
            raise SpecError(f"exclude[{i}]: must be a non-empty table")
        clean = {}
        for k, v in _flatten(ex, "exclude").items():
            where = f"exclude[{i}].{k}"
            if k not in grid:
                raise SpecError(f"{where}: not a [grid] parameter; exclusions pick grid values")
            param = _param(k, declared, where)
            values = v if isinstance(v, list) and param.kind is not tuple else [v]
            values = tuple(P.coerce(param, x, where) for x in values)
            for x in values:
                if x not in grid[k]:
                    raise SpecError(f"{where}: {x!r} is not a value of grid.{k}")
            clean[k] = values
        out.append(clean)
    return tuple(out)


def _bisection(table, kind: str, grid: Mapping, fixed: Mapping) -> BisectionSpec | None:
    if table is None:
        return None
    if kind != "transport":
        raise SpecError(f"bisection: only transport studies search a minimum power; this study is {kind}")
    if not isinstance(table, Mapping):
        raise SpecError("bisection: must be a table")
    vals = {}
    for k, v in table.items():
        if k not in BISECTION_KEYS:
            raise SpecError(f"bisection.{k}: unknown key; valid keys are {', '.join(BISECTION_KEYS)}")
        vals[k] = P.coerce(BISECTION_KEYS[k], v, f"bisection.{k}")
    for k in ("per_trap_sample_w", "seed"):
        if k in grid or k in fixed:
            raise SpecError(f"{'grid' if k in grid else 'fixed'}.{k}: set by the bisection; remove it")
    n, start = vals.get("seeds", 10), vals.get("seed_start", 0)
    if n < 1 or start < 0:
        raise SpecError(f"bisection.seeds: must be an integer >= 1 (and seed_start >= 0); got {n!r}")
    required = vals.get("required", math.ceil(0.9 * n - 1e-9))
    if not 1 <= required <= n:
        raise SpecError(f"bisection.required: must be in [1, seeds = {n}]; got {required!r}")
    rel_tol = vals.get("rel_tol", 0.03)
    if not 0 < rel_tol < 1:
        raise SpecError(f"bisection.rel_tol: must be in (0, 1); got {rel_tol!r}")
    return BisectionSpec(tuple(range(start, start + n)), required, rel_tol, vals.get("failure_modes", True))


def _check_points(spec: StudySpec) -> None:
    """Build every distinct combination (seed aside) once: any invalid value stops the study here."""
    points = spec.points()
    if not points:
        raise SpecError("[grid]: every combination is excluded (empty grid)")
    seen = set()
    for point in points:
        trial = spec.trial({**{k: v for k, v in point.items() if k != "seed"}, "seed": 0})
        text = canonical_json(trial.params)
        if text in seen:
            continue
        seen.add(text)
        check_trial_params(spec.kind, trial.params, spec.base_dir, origin=_origin(spec, point))


def _origin(spec: StudySpec, point: Mapping[str, Any]) -> dict[str, str]:
    return {k: ("grid" if k in spec.grid else "fixed") for k in point}


def check_trial_params(kind: str, params: Mapping[str, Any], base_dir: str = "",
                       origin: Mapping[str, str] | None = None) -> None:
    """Check one trial's parameters by building what runs it; :class:`SpecError` naming the key.

    ``origin`` maps a parameter to the spec table it came from (``grid``/``fixed``).
    """
    origin = origin or {}

    def where(name: str) -> str:
        return f"{origin.get(name, 'grid')}.{name}"

    from cellgrip.formations import KINDS as FORMATIONS

    if params.get("formation", "auto" if kind == "multi" else None) not in (*FORMATIONS, *(("auto",) if kind == "multi" else ())):
        raise SpecError(f"{where('formation')}: unknown formation {params.get('formation')!r}; choose from {', '.join(FORMATIONS)}")
    for role in ("planner", "controller"):
        if role in params:
            name = params[role]
            try:
                P.check_options(role, name, params.get(OPTION_PARAMS[role], {}))
            except CellgripError as exc:
                key = where(role) if f"{role} {name!r}" in str(exc) else f"options.{role}.{name}"
                raise SpecError(f"{key}: {exc}") from None
    if "scenario" in params:
        try:
            if kind == "multi":
                P._multi_scenario(params["scenario"], base_dir)
            else:
                P.scenario_of({"scenario": params["scenario"]}, base_dir)
        except CellgripError as exc:
            raise SpecError(f"{where('scenario')}: {exc}") from None
    try:
        if kind == "plan":
            P.plan_problem(params, base_dir)
        elif kind == "episode":
            P.episode_inputs(params, base_dir)
            P.serial_only(params)
        elif kind == "multi":
            import planners

            planners.MULTI.get(params["method"])
            P.multi_inputs(params, base_dir)
        else:
            P.transport_inputs(params)
    except (CellgripError, ValueError, TypeError) as exc:
        named = [k for k in params if k.split(".")[-1] in str(exc)]
        key = where(named[0]) if named else ", ".join(f"{k}={v!r}" for k, v in params.items() if k != "seed")
        raise SpecError(f"{key}: {exc}") from None


def spec_text(data: Mapping[str, Any]) -> str:
    """The TOML text of spec data (tables ``study``, ``grid``, ``fixed``, a list ``exclude``, ...;
    tuples are written as arrays) — how tools write the studies they run."""
    import tomli_w

    return tomli_w.dumps(json.loads(json.dumps(data)))


__all__ = ["BisectionSpec", "StudySpec", "check_trial_params", "load_spec", "parse_spec", "spec_text"]
