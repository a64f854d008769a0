"""Transport scenarios: workspace, static obstacles, start and goal; TOML reading and writing.

A scenario file is flat TOML::

    name = "fig5"                      # optional
    description = "..."                # optional
    workspace = [0.0, 0.0, 120.0, 80.0]  # xmin, ymin, xmax, ymax (µm)
    start = [10.0, 40.0, 0.0]          # x, y (µm), theta (rad)
    goal = [110.0, 40.0, 0.0]
    speed_um_s = 1.0                   # optional, v of Eq. 6 (default 1)
    omega_rad_s = 0.25                 # optional, ω of Eq. 6 (default 0.25)
    obstacles = [[30.0, 40.0, 2.5]]    # optional, [x, y, radius] (µm)

    [dynamics]                         # optional, how obstacles move in closed loop
    obstacle_kind = "bead"             # "bead" or "cell" (index contrast, density); all diffuse
    flow_um_s = [0.0, 0.0]             # uniform drift of every particle, µm/s

    [cell]                             # optional, the gripped cell (default: a disc of 2.5 µm)
    shape = "ellipse"                  # "disc" | "ellipse" | "polygon" | "discs" (cellgrip.shapes)
    a_um = 3.75
    b_um = 2.5

    [random_obstacles]                 # optional, seeded generator; added to `obstacles`
    count = 40
    seed = 7
    radius = 2.5                       # µm
    keep_clear_um = 12.0               # no obstacle centre this close to start or goal
    min_gap_um = 1.0                   # between random obstacles

Planners treat obstacles as static; in closed loop the simulator lets them diffuse (and drift
with ``flow_um_s``), and the episode replans around where they went.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .errors import ScenarioError
from .options import is_integer, is_number
from .shapes import DEFAULT_RADIUS_UM, CellShape

_REQUIRED = ("workspace", "start", "goal")
_OPTIONAL = ("name", "description", "obstacles", "speed_um_s", "omega_rad_s", "dynamics", "cell", "random_obstacles")
_DYNAMICS_KEYS = ("obstacle_kind", "flow_um_s")
OBSTACLE_KINDS = ("bead", "cell")
_RANDOM_KEYS = {"count": int, "seed": int, "radius": float, "keep_clear_um": float, "min_gap_um": float}
_RANDOM_REQUIRED = ("count", "seed")


def random_obstacles(
    workspace,
    count: int,
    seed: int,
    radius: float = 2.5,
    keep_clear: list[tuple[float, float]] = (),
    keep_clear_um: float = 10.0,
    min_gap_um: float = 1.0,
    existing: np.ndarray | None = None,
    max_tries: int = 200_000,
) -> np.ndarray:
    """Seeded, non-overlapping random disc obstacles ``(count, 3)`` inside ``workspace``.

    Centres stay at least ``keep_clear_um`` from every point of ``keep_clear`` (start, goal),
    and discs keep ``min_gap_um`` from each other and from ``existing`` obstacles.

    Raises
    ------
    ScenarioError
        If ``count`` discs cannot be placed (the workspace is too full).
    """
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = workspace
    placed = [] if existing is None else [tuple(o) for o in np.asarray(existing, float).reshape(-1, 3)]
    out = []
    tries = 0
    while len(out) < count:
        tries += 1
        if tries > max_tries:
            raise ScenarioError(
                f"random_obstacles: could place only {len(out)} of count={count} discs of radius {radius:g} µm; "
                "lower count or min_gap_um"
            )
        x = rng.uniform(xmin + radius, xmax - radius)
        y = rng.uniform(ymin + radius, ymax - radius)
        if any(math.hypot(x - px, y - py) < keep_clear_um for px, py in keep_clear):
            continue
        if any(math.hypot(x - ox, y - oy) < radius + orad + min_gap_um for ox, oy, orad in placed):
            continue
        placed.append((x, y, radius))
        out.append((x, y, radius))
    return np.array(out, dtype=float).reshape(-1, 3)


def _as_float(key: str, value: Any) -> float:
    if not is_number(value):
        what = "finite" if isinstance(value, float) else "a number"
        raise ScenarioError(f"{key} must be {what}; got {value!r}")
    return float(value)


def _as_vector(key: str, value: Any, length: int) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise ScenarioError(f"{key} must be a list of {length} numbers; got {value!r}")
    return tuple(_as_float(f"{key}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True, eq=False)
class Scenario:
    """One transport problem.

    Parameters
    ----------
    workspace
        ``(xmin, ymin, xmax, ymax)`` in µm.
    obstacles
        Static disc obstacles ``(m, 3)`` ``[x, y, radius]`` in µm.
    start, goal
        ``(x, y, θ)`` of the cell and formation heading (µm, rad).
    speed_um_s, omega_rad_s
        Linear and angular speed of the trap ensemble, the v and ω of Eq. 6.
    obstacle_kind
        What the obstacles are in closed loop, ``"bead"`` or ``"cell"`` (they diffuse freely).
    flow_um_s
        Uniform flow ``(vx, vy)`` drifting every particle in closed loop, µm/s.
    cell
        The gripped cell's outline (:class:`cellgrip.shapes.CellShape`); ``None`` is Table I's
        disc of 2.5 µm (a disc of 2.5 µm given here is stored as ``None``).
    name, description
        Free text.

    Raises
    ------
    ScenarioError
        Naming the field and what is allowed.
    """

    workspace: tuple[float, float, float, float]
    obstacles: np.ndarray
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    speed_um_s: float = 1.0
    omega_rad_s: float = 0.25
    obstacle_kind: str = "bead"
    flow_um_s: tuple[float, float] = (0.0, 0.0)
    cell: CellShape | None = None
    name: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        ws = _as_vector("workspace", self.workspace, 4)
        if not (ws[0] < ws[2] and ws[1] < ws[3]):
            raise ScenarioError(f"workspace must be [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax; got {list(ws)}")
        object.__setattr__(self, "workspace", ws)
        obs = self.obstacles
        if isinstance(obs, np.ndarray):
            obs = obs.tolist()
        if not isinstance(obs, (list, tuple)):
            raise ScenarioError(f"obstacles must be a list of [x, y, radius]; got {obs!r}")
        rows = [_as_vector(f"obstacles[{i}]", o, 3) for i, o in enumerate(obs)]
        for i, (_, _, r) in enumerate(rows):
            if r <= 0:
                raise ScenarioError(f"obstacles[{i}] radius must be > 0 µm; got {r:g}")
        arr = np.array(rows, dtype=float).reshape(-1, 3)
        arr.setflags(write=False)
        object.__setattr__(self, "obstacles", arr)
        for key in ("start", "goal"):
            x, y, th = _as_vector(key, getattr(self, key), 3)
            if not (ws[0] <= x <= ws[2] and ws[1] <= y <= ws[3]):
                raise ScenarioError(
                    f"{key} ({x:g}, {y:g}) is outside the workspace x in [{ws[0]:g}, {ws[2]:g}], y in [{ws[1]:g}, {ws[3]:g}] µm"
                )
            object.__setattr__(self, key, (x, y, th))
        for key in ("speed_um_s", "omega_rad_s"):
            v = _as_float(key, getattr(self, key))
            if v <= 0:
                raise ScenarioError(f"{key} must be > 0; got {v:g}")
            object.__setattr__(self, key, v)
        if self.obstacle_kind not in OBSTACLE_KINDS:
            raise ScenarioError(f"dynamics.obstacle_kind must be one of {', '.join(OBSTACLE_KINDS)}; got {self.obstacle_kind!r}")
        object.__setattr__(self, "flow_um_s", _as_vector("dynamics.flow_um_s", self.flow_um_s, 2))
        cell = self.cell
        if isinstance(cell, dict):
            cell = CellShape.from_dict(cell)
        if cell is not None and not isinstance(cell, CellShape):
            raise ScenarioError(f"cell must be a table with key shape; got {cell!r}")
        if cell is not None and cell.round and cell.r_um == DEFAULT_RADIUS_UM:
            cell = None
        object.__setattr__(self, "cell", cell)
        for key in ("name", "description"):
            if not isinstance(getattr(self, key), str):
                raise ScenarioError(f"{key} must be a string; got {getattr(self, key)!r}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d.update(changes)
        return Scenario(**d)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (the TOML keys)."""
        return {
            "name": self.name,
            "description": self.description,
            "workspace": list(self.workspace),
            "start": list(self.start),
            "goal": list(self.goal),
            "speed_um_s": self.speed_um_s,
            "omega_rad_s": self.omega_rad_s,
            "obstacles": self.obstacles.tolist(),
            "dynamics": {"obstacle_kind": self.obstacle_kind, "flow_um_s": list(self.flow_um_s)},
            **({"cell": self.cell.to_dict()} if self.cell is not None else {}),
        }

    def to_toml(self) -> str:
        """TOML text that :func:`load_scenario` reads back to an equal scenario.

        Floats are written with ``repr`` (shortest exact form), one obstacle per line.
        """
        d = self.to_dict()
        lines = [f"{k} = {tomli_w.dumps({k: d[k]}).split(' = ', 1)[1].strip()}" for k in ("name", "description")]
        for k in ("workspace", "start", "goal"):
            lines.append(f"{k} = [{', '.join(repr(float(v)) for v in d[k])}]")
        lines += [f"speed_um_s = {d['speed_um_s']!r}", f"omega_rad_s = {d['omega_rad_s']!r}"]
        rows = [f"  [{', '.join(repr(float(v)) for v in row)}]," for row in d["obstacles"]]
        lines.append("obstacles = [" + ("\n" + "\n".join(rows) + "\n]" if rows else "]"))
        lines += ["", "[dynamics]", f"obstacle_kind = {d['dynamics']['obstacle_kind']!r}".replace("'", '"'),
                  f"flow_um_s = [{', '.join(repr(float(v)) for v in self.flow_um_s)}]"]
        if self.cell is not None:
            lines += ["", "[cell]"] + tomli_w.dumps(self.cell.to_dict()).strip().splitlines()
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scenario") -> "Scenario":
        """Build from the TOML keys, expanding a ``[random_obstacles]`` table."""
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: expected a table of keys")
        unknown = sorted(set(data) - set(_REQUIRED) - set(_OPTIONAL))
        if unknown:
            raise ScenarioError(
                f"{source}: unknown key {unknown[0]!r}; allowed keys are {', '.join(_REQUIRED + _OPTIONAL)}"
            )
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise ScenarioError(f"{source}: missing required key {missing[0]!r} (required: {', '.join(_REQUIRED)})")
        kwargs = {k: data[k] for k in data if k not in ("random_obstacles", "dynamics", "cell")}
        if "cell" in data:
            kwargs["cell"] = CellShape.from_dict(data["cell"])
        kwargs.setdefault("obstacles", [])
        kwargs.update(_dynamics_spec(data.get("dynamics", {})))
        scenario = cls(**kwargs)  # validates everything but the random table
        if "random_obstacles" in data:
            scenario = with_random_obstacles(scenario, data["random_obstacles"],
                                             [scenario.start[:2], scenario.goal[:2]])
        return scenario


def with_random_obstacles(scenario: "Scenario", table: Any, keep_clear) -> "Scenario":
    """``scenario`` with the obstacles of a ``[random_obstacles]`` table added, their centres
    kept clear of the points ``keep_clear`` (start and goal; every start and site of several
    cells)."""
    spec = _random_spec(table)
    extra = random_obstacles(
        scenario.workspace,
        spec["count"],
        spec["seed"],
        radius=spec.get("radius", 2.5),
        keep_clear=list(keep_clear),
        keep_clear_um=spec.get("keep_clear_um", 10.0),
        min_gap_um=spec.get("min_gap_um", 1.0),
        existing=scenario.obstacles,
    )
    return scenario.replace(obstacles=np.vstack([scenario.obstacles, extra]))


def _dynamics_spec(spec: Any) -> dict[str, Any]:
    if not isinstance(spec, dict):
        raise ScenarioError("dynamics must be a table with keys obstacle_kind, flow_um_s")
    unknown = sorted(set(spec) - set(_DYNAMICS_KEYS))
    if unknown:
        raise ScenarioError(f"dynamics: unknown key {unknown[0]!r}; allowed keys are {', '.join(_DYNAMICS_KEYS)}")
    return dict(spec)


def _random_spec(spec: Any) -> dict[str, Any]:
    if not isinstance(spec, dict):
        raise ScenarioError("random_obstacles must be a table with keys count, seed[, radius, keep_clear_um, min_gap_um]")
    unknown = sorted(set(spec) - set(_RANDOM_KEYS))
    if unknown:
        raise ScenarioError(f"random_obstacles: unknown key {unknown[0]!r}; allowed keys are {', '.join(_RANDOM_KEYS)}")
    for k in _RANDOM_REQUIRED:
        if k not in spec:
            raise ScenarioError(f"random_obstacles: missing required key {k!r}")
    out: dict[str, Any] = {}
    for k, v in spec.items():
        if _RANDOM_KEYS[k] is int:
            if not is_integer(v) or v < 0:
                raise ScenarioError(f"random_obstacles.{k} must be a non-negative integer; got {v!r}")
            out[k] = v
        else:
            out[k] = _as_float(f"random_obstacles.{k}", v)
            if out[k] < 0 or (k == "radius" and out[k] == 0):
                raise ScenarioError(f"random_obstacles.{k} must be {'> 0' if k == 'radius' else '>= 0'}; got {v!r}")
    return out


def read_scenario_toml(path: str | Path) -> tuple[Path | Traversable, dict[str, Any]]:
    """The file of ``path`` (a file or a shipped name) and its TOML keys; :class:`ScenarioError`
    for a missing file or invalid TOML."""
    p = resolve_scenario_path(path)
    try:
        return p, tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file.

    A name without a directory or suffix that is not an existing file (``"fig5"``) is looked
    up among the shipped scenarios.

    Raises
    ------
    ScenarioError
        For a missing file, invalid TOML, or any invalid key (the message names it).
    """
    p, data = read_scenario_toml(path)
    scenario = Scenario.from_dict(data, source=str(p))
    if not scenario.name:
        scenario = scenario.replace(name=Path(p.name).stem)
    return scenario


def shipped_scenarios_dir() -> Traversable:
    """Folder of the scenarios shipped with the toolkit: the package data ``cellgrip/scenarios/``
    (read through :mod:`importlib.resources`, so it works from an installed wheel)."""
    return resources.files("cellgrip") / "scenarios"


def resolve_scenario_path(path: str | Path) -> Path | Traversable:
    """The file for ``path``, or the shipped scenario of that name."""
    p = Path(path)
    if p.is_file():
        return p
    if p.parent == Path("."):  # a shipped name; its stem may hold a dot ("fig5-ellipse1.5")
        for name in dict.fromkeys((p.name + ".toml", p.name) if p.suffix != ".toml" else (p.name,)):
            shipped = shipped_scenarios_dir() / name
            if shipped.is_file():
                return shipped
    raise ScenarioError(f"scenario file {str(path)!r} not found (shipped: {', '.join(list_shipped())})")


def list_shipped() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(f.name.removesuffix(".toml") for f in shipped_scenarios_dir().iterdir()
                  if f.name.endswith(".toml") and f.is_file())
