"""The footprint of a formation: its discs in the formation frame, and what it hits.

A :class:`Footprint` is a set of discs fixed in the formation frame (the cell first, then the
beads); :attr:`Footprint.symmetry_order` is the order of its rotational symmetry about the
origin (the planners identify headings that differ by a multiple of ``2π/order`` for free
rotation). :func:`colliding_discs` names what the footprint hits at a state (for error
messages). The gaps of a footprint at a state and along motions are computed by
:mod:`cellgrip.motion` from the arrays the compiled kernels take: :class:`KernelFootprint`,
:func:`obstacle_array` and :func:`workspace_array`.

Obstacles are ``(m, 3)`` arrays ``[x, y, radius]``; workspaces ``(xmin, ymin, xmax, ymax)``; µm.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np


# -- arrays for the kernels -----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class KernelFootprint:
    """A footprint as the kernels take it (contiguous float64 arrays, µm).

    Attributes
    ----------
    local
        ``(k, 2)`` disc centres in the formation frame.
    radii, rho
        ``(k,)`` disc radii and distances of the centres from the cell centre.
    reach
        ``max(rho + radii)``: the radius of the disc about the cell centre that holds the footprint.
    """

    local: np.ndarray
    radii: np.ndarray
    rho: np.ndarray
    reach: float

    @classmethod
    def of(cls, footprint: "Footprint") -> "KernelFootprint":
        """The arrays of ``footprint``."""
        d = footprint.discs
        local = np.ascontiguousarray(d[:, :2], dtype=np.float64)
        radii = np.ascontiguousarray(d[:, 2], dtype=np.float64)
        rho = np.hypot(local[:, 0], local[:, 1])
        return cls(local, radii, rho, float((rho + radii).max()))


def obstacle_array(obstacles) -> np.ndarray:
    """Obstacles as a contiguous ``(m, 3)`` float64 array ``[x, y, radius]`` (µm); ``None`` is none."""
    if obstacles is None:
        return np.zeros((0, 3))
    return np.ascontiguousarray(np.asarray(obstacles, dtype=np.float64).reshape(-1, 3))


def workspace_array(workspace) -> np.ndarray:
    """Workspace ``(xmin, ymin, xmax, ymax)`` (µm) as a ``(4,)`` float64 array."""
    return np.ascontiguousarray(np.asarray(workspace, dtype=np.float64).reshape(4))


# -- the footprint --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Footprint:
    """Discs ``(k, 3)`` ``[dx, dy, radius]`` in the formation frame, in µm.

    The first ``cell_discs`` rows are conventionally the gripped cell (one disc at the origin, or
    a non-round cell's cover), the others its beads; the count only names the discs in messages.
    The discs are fixed once made (the derived radius and kernel arrays are computed once).
    """

    discs: np.ndarray
    cell_discs: int = 1

    def __post_init__(self) -> None:
        d = np.asarray(self.discs, dtype=float).reshape(-1, 3)
        if d.shape[0] == 0 or np.any(d[:, 2] <= 0) or not np.all(np.isfinite(d)):
            raise ValueError("footprint needs at least one disc with finite centre and positive radius")
        object.__setattr__(self, "discs", d)

    @classmethod
    def disc(cls, radius: float) -> "Footprint":
        """A single disc of ``radius`` µm at the origin (rotation-invariant)."""
        return cls(np.array([[0.0, 0.0, float(radius)]]))

    @cached_property
    def radius(self) -> float:
        """Radius of the smallest origin-centred disc holding the footprint, µm."""
        return float((np.hypot(self.discs[:, 0], self.discs[:, 1]) + self.discs[:, 2]).max())

    @cached_property
    def rotation_invariant(self) -> bool:
        """True when rotating about the origin does not move any disc."""
        return bool(np.all(np.hypot(self.discs[:, 0], self.discs[:, 1]) < 1e-12))

    @cached_property
    def symmetry_order(self) -> int:
        """Order ``m`` of the footprint's rotational symmetry about the origin: the largest ``m``
        such that turning by ``2π/m`` maps the set of discs onto itself, each disc onto one
        disc (a bijection) whose centre lies within :data:`SYMMETRY_TOL_UM` and whose radius
        differs by at most that. 1: no symmetry; 0: rotation-invariant (every disc at the
        origin, every angle maps it onto itself).

        The rotations that map a finite set of discs onto itself form a cyclic group, so the
        largest ``m`` that works is its order; ``m`` divides the number of discs off the origin
        (each is moved, and they fall into orbits of ``m``), which limits the candidates.
        """
        return _symmetry_order(self.discs.tobytes(), self.discs.shape[0])

    @cached_property
    def kernel(self) -> KernelFootprint:
        """The footprint as the compiled gap kernels take it (built once; the discs are fixed)."""
        return KernelFootprint.of(self)

    def at(self, states: np.ndarray) -> np.ndarray:
        """Disc centres ``(m, k, 2)`` for states ``(m, 3)``."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        c, s = np.cos(states[:, 2])[:, None], np.sin(states[:, 2])[:, None]
        ox, oy = self.discs[:, 0], self.discs[:, 1]
        return np.stack([states[:, :1] + c * ox - s * oy, states[:, 1:2] + s * ox + c * oy], axis=-1)


SYMMETRY_TOL_UM = 1e-9
"""Tolerance (µm) of :attr:`Footprint.symmetry_order`: centres and radii match within it."""


@functools.lru_cache(maxsize=256)
def _symmetry_order(key: bytes, k: int) -> int:
    """:attr:`Footprint.symmetry_order` of the ``(k, 3)`` float64 discs ``key`` (their bytes:
    formations build a new footprint per call, the answer is kept per disc set)."""
    d = np.frombuffer(key, dtype=np.float64).reshape(k, 3)
    rho = np.hypot(d[:, 0], d[:, 1])
    off = int(np.count_nonzero(rho > SYMMETRY_TOL_UM))
    if off == 0:
        return 0
    far = int(np.argmax(rho))  # a quick necessary test first: the farthest disc's image must be a disc
    x0, y0, r0 = d[far]
    for m in range(off, 1, -1):
        if off % m:
            continue
        a = 2.0 * np.pi / m
        c, s = np.cos(a), np.sin(a)
        hit = (np.hypot(d[:, 0] - (c * x0 - s * y0), d[:, 1] - (s * x0 + c * y0)) <= SYMMETRY_TOL_UM) & (
            np.abs(d[:, 2] - r0) <= SYMMETRY_TOL_UM)
        if hit.any() and _maps_onto_itself(d, a, SYMMETRY_TOL_UM):
            return m
    return 1


def _maps_onto_itself(discs: np.ndarray, angle: float, tol: float) -> bool:
    """Whether turning ``discs`` ``(k, 3)`` by ``angle`` (rad) about the origin maps them onto
    themselves: a one-to-one matching of turned and original discs, each pair within ``tol``
    µm in centre (Euclidean) and radius."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, r = discs[:, 0], discs[:, 1], discs[:, 2]
    tx, ty = c * x - s * y, s * x + c * y
    dist = np.hypot(tx[:, None] - x[None, :], ty[:, None] - y[None, :])
    close = (dist <= tol) & (np.abs(r[:, None] - r[None, :]) <= tol)
    if not (close.any(axis=1).all() and close.any(axis=0).all()):
        return False
    if (close.sum(axis=1) == 1).all() and (close.sum(axis=0) == 1).all():
        return True  # each turned disc matches exactly one disc: a permutation
    # coincident discs (several candidates): look for a perfect matching
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(~close)
    return bool(close[rows, cols].all())


def colliding_discs(footprint: Footprint, state, obstacles, workspace, clearance_um: float = 0.0) -> list[str]:
    """Human-readable list of what the footprint hits at ``state`` (for error messages)."""
    centres = footprint.at(np.asarray(state, float)[None])[0]
    r = footprint.discs[:, 2]
    hits = []
    obs = obstacle_array(obstacles)
    wx0, wy0, wx1, wy1 = workspace
    for i, ((x, y), ri) in enumerate(zip(centres, r)):
        k = footprint.cell_discs
        name = ("cell" if k == 1 else f"cell disc {i}") if i < k else f"bead {i - k + 1}"
        if min(x - ri - wx0, wx1 - x - ri, y - ri - wy0, wy1 - y - ri) < clearance_um:
            hits.append(f"{name} within {clearance_um:g} µm of a wall")
        for j, (ox, oy, orad) in enumerate(obs):
            if np.hypot(x - ox, y - oy) - ri - orad < clearance_um:
                hits.append(f"{name} within {clearance_um:g} µm of obstacle {j} at ({ox:.1f}, {oy:.1f})")
    return hits
