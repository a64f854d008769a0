"""Cell outlines: a disc, an ellipse, a star-shaped polygon or a cluster of discs.

Every part of the toolkit that touches a cell's outline — the planners' sweeps, the
simulator's contacts, the controllers' footprints — works on discs. A :class:`CellShape`
therefore carries, besides its exact outline, a *cover*: discs ``(k, 3)`` ``[x, y, r]`` in the
cell's frame whose union lies inside the outline and reaches it within
:data:`COVER_TOLERANCE_UM` (the largest distance from a point of the outline to the union, the
one-sided Hausdorff distance, :meth:`CellShape.cover_error_um`). The planners keep a clearance
of 0.5 µm, ten times that tolerance.

The cell's frame has its origin at the area centroid and, for an ellipse, its x axis along the
long axis; ``orientation_deg`` turns the outline in that frame (the angle of the long axis from
the formation's heading). A shape in a scenario's ``[cell]`` table::

    [cell]
    shape = "ellipse"        # "disc" | "ellipse" | "polygon" | "discs"
    a_um = 3.75              # semi-axes of an ellipse (a along the long axis)
    b_um = 2.5
    # r_um = 2.5                              for a disc
    # vertices = [[x, y], ...]                 a star-shaped polygon (µm, about any point)
    # discs = [[x, y, r], ...]                 a cluster (a budding yeast pair)
    orientation_deg = 0.0    # optional

Units: µm, degrees in files and on the command line, radians in code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError

SHAPES = ("disc", "ellipse", "polygon", "discs")
"""Valid values of ``[cell] shape``."""

COVER_TOLERANCE_UM = 0.05
"""Largest distance (µm) from the outline of an ellipse to its disc cover."""

POLYGON_MIN_DISC_UM = 0.5
"""Smallest disc of a polygon's cover, µm (a sharp corner is left uncovered by up to
``r·(1/sin(α/2) − 1)`` for a corner of angle α; :meth:`CellShape.cover_error_um` reports it)."""

_KEYS = {"disc": ("r_um",), "ellipse": ("a_um", "b_um"), "polygon": ("vertices",), "discs": ("discs",)}
DEFAULT_RADIUS_UM = 2.5
"""The round cell of Table I."""


def _positive(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ScenarioError(f"cell.{key} must be a positive number of µm; got {value!r}")
    return float(value)


def _rows(key: str, value: Any, width: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[1] != width or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"cell.{key} must be a list of [{', '.join('xyr'[:width])}] rows of numbers; got {value!r}")
    return arr


def _polygon_area_centroid(v: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    c = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)
    return float(area), c


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of ``points`` ``(m, 2)`` to each segment ``a[i]–b[i]``, ``(m, s)``."""
    ab = b - a
    t = ((points[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None]
    t = np.clip(t, 0.0, 1.0)
    near = a[None] + t[..., None] * ab[None]
    return np.hypot(*(points[:, None, :] - near).transpose(2, 0, 1))


def _inside_polygon(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = v[:, 0][None], v[:, 1][None]
    x1, y1 = np.roll(v[:, 0], -1)[None], np.roll(v[:, 1], -1)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / (y1 - y0) + x0)
    return (crosses.sum(axis=1) % 2) == 1


def _union_distance(points: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Distance of each point to the union of ``discs`` (0 inside), ``(m,)``."""
    d = np.hypot(points[:, None, 0] - discs[None, :, 0], points[:, None, 1] - discs[None, :, 1]) - discs[None, :, 2]
    return np.maximum(d.min(axis=1), 0.0)


@dataclass(frozen=True, eq=False)
class CellShape:
    """A cell's outline in its own frame and the disc cover every collision check uses.

    Parameters
    ----------
    shape
        ``"disc"``, ``"ellipse"``, ``"polygon"`` or ``"discs"``.
    r_um
        Radius of a disc, µm.
    a_um, b_um
        Semi-axes of an ellipse, ``a_um ≥ b_um`` (µm); the long axis is the cell frame's x.
    vertices
        ``(p, 2)`` corners of a star-shaped polygon (about its area centroid), µm.
    discs
        ``(k, 3)`` ``[x, y, r]`` of a cluster of overlapping discs, µm.

    The cell frame's origin is the reference point the planners and the controllers move (the
    state's ``(x, y)``) and the centre the formation turns about: the ellipse's centre, and for
    a polygon or a cluster the point given as ``(0, 0)`` (best near the area centroid,
    :attr:`centroid_um`; ``parse`` shifts a polygon read from a file there).
    orientation_deg
        Angle of the outline in the cell frame (from the formation's heading), degrees.

    Raises
    ------
    ScenarioError
        Naming the key of the ``[cell]`` table that is wrong and what is allowed.
    """

    shape: str = "disc"
    r_um: float | None = None
    a_um: float | None = None
    b_um: float | None = None
    vertices: Any = None
    discs: Any = None
    orientation_deg: float = 0.0
    _outline: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ScenarioError(f"cell.shape must be one of {', '.join(SHAPES)}; got {self.shape!r}")
        given = {k for k in ("r_um", "a_um", "b_um", "vertices", "discs") if getattr(self, k) is not None}
        wanted = set(_KEYS[self.shape])
        if self.shape == "disc" and not given:
            object.__setattr__(self, "r_um", DEFAULT_RADIUS_UM)
            given = {"r_um"}
        if given - wanted:
            raise ScenarioError(f"cell.{sorted(given - wanted)[0]}: not a key of shape {self.shape!r} "
                                f"(it takes {', '.join(_KEYS[self.shape])})")
        if wanted - given:
            raise ScenarioError(f"cell.{sorted(wanted - given)[0]}: missing; shape {self.shape!r} takes {', '.join(_KEYS[self.shape])}")
        o = self.orientation_deg
        if isinstance(o, bool) or not isinstance(o, (int, float)) or not math.isfinite(o):
            raise ScenarioError(f"cell.orientation_deg must be a finite number of degrees; got {o!r}")
        object.__setattr__(self, "orientation_deg", float(o))
        if self.shape == "disc":
            object.__setattr__(self, "r_um", _positive("r_um", self.r_um))
        elif self.shape == "ellipse":
            a, b = _positive("a_um", self.a_um), _positive("b_um", self.b_um)
            if a < b:
                raise ScenarioError(f"cell.a_um must be the long semi-axis (a_um >= b_um); got a_um={a:g}, b_um={b:g}")
            object.__setattr__(self, "a_um", a)
            object.__setattr__(self, "b_um", b)
        elif self.shape == "polygon":
            v = _rows("vertices", self.vertices, 2)
            if len(v) < 3:
                raise ScenarioError(f"cell.vertices needs at least 3 corners; got {len(v)}")
            area, c = _polygon_area_centroid(v)
            if abs(area) < 1e-9:
                raise ScenarioError("cell.vertices: the polygon has no area")
            v = v.copy()
            if area < 0:
                v = v[::-1]
            ang = np.unwrap(np.arctan2(v[:, 1] - c[1], v[:, 0] - c[0]))
            if not (np.all(np.diff(ang) > 0) and ang[-1] - ang[0] < 2 * math.pi):
                raise ScenarioError("cell.vertices must outline a polygon star-shaped about its centroid "
                                    "(every corner seen in turn, counter-clockwise or clockwise)")
            v.setflags(write=False)
            object.__setattr__(self, "vertices", v)
        else:
            d = _rows("discs", self.discs, 3)
            if np.any(d[:, 2] <= 0):
                raise ScenarioError("cell.discs radii must be > 0 µm")
            if len(d) > 1 and not _connected(d):
                raise ScenarioError("cell.discs must overlap into one connected cell")
            d = d.copy()
            d.setflags(write=False)
            object.__setattr__(self, "discs", d)
        object.__setattr__(self, "_outline", self._make_outline())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CellShape):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(sorted(self.to_dict().items())))

    # -- what a scenario file holds ------------------------------------------------------------
    @property
    def round(self) -> bool:
        """True for a disc (every rotation leaves it unchanged)."""
        return self.shape == "disc"

    def to_dict(self) -> dict[str, Any]:
        """The ``[cell]`` table."""
        d: dict[str, Any] = {"shape": self.shape}
        for k in _KEYS[self.shape]:
            v = getattr(self, k)
            d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        if self.orientation_deg:
            d["orientation_deg"] = self.orientation_deg
        return d

    @classmethod
    def from_dict(cls, data: Any) -> "CellShape":
        """From a ``[cell]`` table."""
        if not isinstance(data, dict):
            raise ScenarioError("cell must be a table with key shape and the shape's keys")
        allowed = ("shape", "r_um", "a_um", "b_um", "vertices", "discs", "orientation_deg")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ScenarioError(f"cell: unknown key {unknown[0]!r}; allowed keys are {', '.join(allowed)}")
        return cls(**{k: data[k] for k in data})

    @classmethod
    def parse(cls, text: str) -> "CellShape":
        """From a command-line value: ``disc:R``, ``ellipse:AxB`` (semi-axes, µm),
        ``discs:x,y,r;x,y,r`` or ``polygon:FILE`` (a text file of ``x y`` rows, µm); an
        ``@DEG`` suffix sets the orientation."""
        text = text.strip()
        orientation = 0.0
        if "@" in text:
            text, _, deg = text.rpartition("@")
            orientation = _number("--cell orientation", deg)
        shape, _, arg = text.partition(":")
        if shape not in SHAPES or not arg:
            raise ScenarioError(f"--cell must be disc:R, ellipse:AxB, discs:x,y,r;... or polygon:FILE; got {text!r}")
        if shape == "disc":
            return cls("disc", r_um=_number("--cell radius", arg), orientation_deg=orientation)
        if shape == "ellipse":
            a, sep, b = arg.partition("x")
            if not sep:
                raise ScenarioError(f"--cell ellipse takes the semi-axes as AxB µm (e.g. ellipse:3.75x2.5); got {arg!r}")
            return cls("ellipse", a_um=_number("--cell a", a), b_um=_number("--cell b", b), orientation_deg=orientation)
        if shape == "discs":
            rows = [[_number("--cell discs", v) for v in part.split(",")] for part in arg.split(";") if part.strip()]
            return cls("discs", discs=rows, orientation_deg=orientation)
        path = Path(arg)
        if not path.is_file():
            raise ScenarioError(f"--cell polygon:FILE: file {arg!r} not found")
        try:
            rows = np.loadtxt(path, ndmin=2)
        except ValueError as exc:
            raise ScenarioError(f"--cell polygon:FILE: {arg}: not rows of x y numbers ({exc})") from None
        if rows.ndim != 2 or rows.shape[1] != 2 or len(rows) < 3:
            raise ScenarioError(f"--cell polygon:FILE: {arg}: needs at least 3 rows of x y (µm)")
        area, c = _polygon_area_centroid(rows)
        return cls("polygon", vertices=(rows - c).tolist(), orientation_deg=orientation)

    def rotated(self, orientation_deg: float) -> "CellShape":
        """The same outline at another orientation."""
        d = self.to_dict()
        d["orientation_deg"] = float(orientation_deg)
        return CellShape.from_dict(d)

    def describe(self) -> str:
        """One-line human description."""
        what = {"disc": lambda: f"disc r {self.r_um:g} µm",
                "ellipse": lambda: f"ellipse {self.a_um:g} × {self.b_um:g} µm (aspect {self.a_um / self.b_um:.2g})",
                "polygon": lambda: f"polygon of {len(self.vertices)} corners",
                "discs": lambda: f"{len(self.discs)} discs"}[self.shape]()
        turn = f", at {self.orientation_deg:g}°" if self.orientation_deg else ""
        return f"{what}{turn}, {len(self.cover())} cover discs, equivalent radius {self.equivalent_radius_um:.2f} µm"

    # -- geometry ------------------------------------------------------------------------------
    def _rotation(self) -> np.ndarray:
        t = math.radians(self.orientation_deg)
        return np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])

    def _make_outline(self, n: int = 720) -> np.ndarray:
        t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        if self.shape == "disc":
            pts = self.r_um * np.column_stack([np.cos(t), np.sin(t)])
        elif self.shape == "ellipse":
            pts = np.column_stack([self.a_um * np.cos(t), self.b_um * np.sin(t)])
        elif self.shape == "polygon":
            v = self.vertices
            seg = np.roll(v, -1, axis=0) - v
            per = max(2, n // len(v))
            s = np.linspace(0.0, 1.0, per, endpoint=False)
            pts = (v[:, None, :] + s[None, :, None] * seg[:, None, :]).reshape(-1, 2)
        else:
            pts = _cluster_outline(self.discs, n)
        pts = pts @ self._rotation().T
        pts.setflags(write=False)
        return pts

    def outline(self) -> np.ndarray:
        """Points ``(m, 2)`` along the outline in the cell frame (µm), counter-clockwise."""
        return self._outline

    @cached_property
    def _cover(self) -> np.ndarray:
        if self.shape == "disc":
            discs = np.array([[0.0, 0.0, self.r_um]])
        elif self.shape == "ellipse":
            discs = _ellipse_cover(self.a_um, self.b_um, COVER_TOLERANCE_UM)
        elif self.shape == "discs":
            discs = np.array(self.discs, dtype=float)
        else:
            discs = _polygon_cover(self.vertices, COVER_TOLERANCE_UM, POLYGON_MIN_DISC_UM)
        discs = discs.copy()
        if self.shape != "disc":
            discs[:, :2] = discs[:, :2] @ self._rotation().T
        discs.setflags(write=False)
        return discs

    def cover(self) -> np.ndarray:
        """The disc cover ``(k, 3)`` ``[x, y, r]`` in the cell frame, µm (inside the outline)."""
        return self._cover

    def cover_error_um(self) -> float:
        """Largest distance (µm) from the outline to the cover's union."""
        return float(_union_distance(self._outline, self._cover).max())

    @cached_property
    def area_um2(self) -> float:
        """Area of the outline, µm²."""
        if self.shape == "disc":
            return math.pi * self.r_um ** 2
        if self.shape == "ellipse":
            return math.pi * self.a_um * self.b_um
        if self.shape == "polygon":
            return _polygon_area_centroid(self.vertices)[0]
        pts, cell = self._discs_grid
        return float(len(pts) * cell)

    @cached_property
    def _discs_grid(self) -> tuple[np.ndarray, float]:
        """A cluster's union on a 0.01 µm grid (points inside, cell area), before ``orientation_deg``."""
        return _union_grid(np.asarray(self.discs))

    @cached_property
    def _cover_points(self) -> np.ndarray:
        """Grid points inside the cover's union, cell frame (the cluster's own grid when it is not
        turned: then the cover is its discs)."""
        if self.shape == "discs" and not self.orientation_deg:
            return self._discs_grid[0]
        return _union_grid(np.array(self._cover))[0]

    @cached_property
    def centroid_um(self) -> np.ndarray:
        """Area centroid ``(2,)`` in the cell frame (before ``orientation_deg``), µm."""
        if self.shape in ("disc", "ellipse"):
            return np.zeros(2)
        if self.shape == "polygon":
            return _polygon_area_centroid(self.vertices)[1]
        if len(self.discs) == 1:
            return np.array(self.discs[0, :2])
        return self._discs_grid[0].mean(axis=0)

    @cached_property
    def axis_rad(self) -> float:
        """Direction of the long axis in the cell frame (the principal axis of the cover's area,
        with ``orientation_deg``), rad in ``[−π/2, π/2)``; 0 for a disc."""
        if self.shape == "disc":
            return 0.0
        if self.shape == "ellipse":
            t = math.radians(self.orientation_deg)
        else:
            pts = self._cover_points
            d = pts - pts.mean(axis=0)
            cxx, cyy, cxy = (d[:, 0] ** 2).mean(), (d[:, 1] ** 2).mean(), (d[:, 0] * d[:, 1]).mean()
            t = 0.5 * math.atan2(2 * cxy, cxx - cyy)
        return t - math.pi * math.floor(t / math.pi + 0.5)

    def orientation_noise_rad(self, position_noise_um: float) -> float:
        """Noise (rad) of the long axis measured as the direction between the centroids of the
        outline's two halves, each located with ``position_noise_um`` per axis:
        ``√2·σ/ℓ`` with ``ℓ`` the distance between the half-centroids (for an ellipse ``8a/3π``)."""
        if self.shape == "disc":
            return math.inf
        if self.shape == "ellipse":
            ell = 8.0 * self.a_um / (3.0 * math.pi)
        else:
            pts = self._cover_points
            d = pts - pts.mean(axis=0)
            t = d @ np.array([math.cos(self.axis_rad), math.sin(self.axis_rad)])
            ell = float(t[t > 0].mean() - t[t < 0].mean())
        return math.sqrt(2.0) * float(position_noise_um) / ell

    @property
    def equivalent_radius_um(self) -> float:
        """Radius of the disc of the same area, µm."""
        return math.sqrt(self.area_um2 / math.pi)

    @property
    def reach_um(self) -> float:
        """Largest distance of the outline from the origin, µm."""
        return float(np.hypot(self._cover[:, 0], self._cover[:, 1]).__add__(self._cover[:, 2]).max())

    @cached_property
    def min_width_um(self) -> float:
        """Smallest caliper width of the cover, µm: the narrowest slit the cell passes through."""
        return _caliper_width(self._cover)

    @property
    def symmetry(self) -> int:
        """Order of the outline's rotational symmetry about the origin (0 for a disc: every
        angle; 2 for an ellipse; 1 otherwise)."""
        return {"disc": 0, "ellipse": 2}.get(self.shape, 1)


def _caliper_width(discs: np.ndarray) -> float:
    """Smallest width (µm) of the union of ``discs`` over 1801 directions (0.1°)."""
    th = np.linspace(0.0, math.pi, 1801)
    u = np.column_stack([np.cos(th), np.sin(th)])
    proj = discs[:, :2] @ u.T  # (k, dirs)
    hi = (proj + discs[:, 2:3]).max(axis=0)
    lo = (proj - discs[:, 2:3]).min(axis=0)
    return float((hi - lo).min())


def _number(what: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ScenarioError(f"{what} must be a number; got {text!r}") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{what} must be finite; got {text!r}")
    return v


def _connected(d: np.ndarray) -> bool:
    n = len(d)
    near = np.hypot(d[:, None, 0] - d[None, :, 0], d[:, None, 1] - d[None, :, 1]) < d[:, None, 2] + d[None, :, 2]
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in np.nonzero(near[i])[0]:
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    return len(seen) == n


def _union_grid(d: np.ndarray, step: float = 0.01) -> tuple[np.ndarray, float]:
    lo = (d[:, :2] - d[:, 2:3]).min(axis=0)
    hi = (d[:, :2] + d[:, 2:3]).max(axis=0)
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    gx, gy = np.meshgrid(xs, ys)
    inside = np.zeros(gx.shape, bool)
    for x, y, r in d:
        inside |= (gx - x) ** 2 + (gy - y) ** 2 <= r * r
    return np.column_stack([gx[inside], gy[inside]]), step * step


def _cluster_outline(d: np.ndarray, n: int) -> np.ndarray:
    """Points of the union's boundary, ordered by angle about the origin."""
    pts = []
    per = max(90, n // len(d))
    t = np.linspace(0.0, 2 * math.pi, per, endpoint=False)
    for x, y, r in d:
        p = np.column_stack([x + r * np.cos(t), y + r * np.sin(t)])
        others = np.hypot(p[:, None, 0] - d[None, :, 0], p[:, None, 1] - d[None, :, 1]) < d[None, :, 2] - 1e-9
        pts.append(p[~others.any(axis=1)])
    p = np.vstack(pts)
    return p[np.argsort(np.arctan2(p[:, 1], p[:, 0]))]


def _ellipse_cover(a: float, b: float, tol: float) -> np.ndarray:
    """Discs inscribed in the ellipse ``x²/a² + y²/b² ≤ 1``, centred on its long axis, the
    fewest (symmetric about the centre) that reach the outline within ``tol`` µm.

    The disc centred at ``(x0, 0)`` touching the ellipse has radius
    ``b·√(1 − x0²/(a² − b²))`` for ``|x0| ≤ (a² − b²)/a``; the continuum of such discs fills
    the ellipse exactly (each outline point is touched by the disc centred at the foot of its
    normal), so a fine enough row of them reaches every outline point.
    """
    if a - b < 1e-12:
        return np.array([[0.0, 0.0, a]])
    e2 = a * a - b * b
    xmax = e2 / a
    t = np.linspace(0.0, 2 * math.pi, 1440, endpoint=False)
    outline = np.column_stack([a * np.cos(t), b * np.sin(t)])
    for k in range(1, 400):
        x0 = np.linspace(-xmax, xmax, 2 * k + 1)
        r = b * np.sqrt(np.maximum(1.0 - x0 * x0 / e2, 0.0))
        discs = np.column_stack([x0, np.zeros_like(x0), r])
        if _union_distance(outline, discs).max() <= tol:
            return discs
    raise ValueError(f"no disc cover of the {a:g} × {b:g} µm ellipse within {tol:g} µm")


def _polygon_cover(v: np.ndarray, tol: float, r_min: float) -> np.ndarray:
    """Greedy cover of a polygon by its largest inscribed discs (radius ≥ ``r_min``): each
    step adds the inscribed disc reaching the most outline points still farther than ``tol``
    from the union, until none is left that a disc of radius ≥ ``r_min`` can reach."""
    seg_a, seg_b = v, np.roll(v, -1, axis=0)
    lo, hi = v.min(axis=0), v.max(axis=0)
    step = max(min(hi - lo) / 80.0, 0.02)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    cand = np.column_stack([gx.ravel(), gy.ravel()])
    cand = cand[_inside_polygon(cand, v)]
    rad = _segment_distance(cand, seg_a, seg_b).min(axis=1)
    keep = rad >= r_min
    cand, rad = cand[keep], rad[keep]
    if not len(cand):
        raise ScenarioError(f"cell.vertices: the polygon holds no disc of radius {r_min:g} µm")
    per = max(4, int(np.ceil(np.hypot(*(seg_b - seg_a).T).max() / (tol * 2))))
    s = np.linspace(0.0, 1.0, per, endpoint=False)
    outline = (seg_a[:, None, :] + s[None, :, None] * (seg_b - seg_a)[:, None, :]).reshape(-1, 2)
    dist = np.hypot(outline[:, None, 0] - cand[None, :, 0], outline[:, None, 1] - cand[None, :, 1]) - rad[None]
    reaches = dist <= tol  # (outline, candidates)
    open_ = np.ones(len(outline), bool)
    chosen = [int(np.argmax(rad))]
    open_ &= ~reaches[:, chosen[0]]
    while open_.any():
        gain = reaches[open_].sum(axis=0)
        j = int(np.argmax(gain))
        if gain[j] == 0:
            break
        chosen.append(j)
        open_ &= ~reaches[:, j]
    return np.column_stack([cand[chosen], rad[chosen]])


__all__ = ["COVER_TOLERANCE_UM", "CellShape", "DEFAULT_RADIUS_UM", "SHAPES"]
