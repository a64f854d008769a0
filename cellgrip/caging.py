"""Beads around any outline, and whether they cage it.

:func:`place_beads` generalises Table I to a cell given as a disc cover
(:meth:`cellgrip.shapes.CellShape.cover`): each bead goes out from the cell's reference point
along its direction to where it keeps a given margin from the nearest cover disc. For a round
cell and Table I's directions and margins it gives Table I's places (to round-off).

:func:`cage_report` says whether the beads cage the cell in the plane: the cell cannot leave
without overlapping a bead, because the beads surround its reference point (no angular gap of
π or more between neighbours) and every gap between neighbouring beads is narrower than the
cell's smallest width (its caliper width: a convex cell passes a slit exactly when its width
fits). The gaps behind the direction of motion (+x of the formation frame) are the ones a pushed
cell presses against; the report lists them apart (a G2 holds nothing but pushes, a G3 holds
its rear pair's gap). For a non-convex outline the width rule is a heuristic: the tests compare
it with a brute-force search of the cell's free poses (:func:`escapes`).

Units: µm, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def place_beads(cover: np.ndarray, angles_rad, margins_um, bead_radius_um: float) -> np.ndarray:
    """Bead centres ``(n, 2)`` (µm, cell frame): bead ``i`` on the ray at ``angles_rad[i]``, the
    nearest to the reference point that keeps ``margins_um[i]`` from every cover disc.

    Along the ray ``ρ·u``, a bead clears disc ``(c, r)`` by ``m`` once
    ``|ρu − c| ≥ r + r_b + m``, i.e. beyond ``ρ = u·c + √((u·c)² − |c|² + (r + r_b + m)²)``;
    the bead sits at the largest of these over the discs (exact, no search).
    """
    cover = np.asarray(cover, float).reshape(-1, 3)
    ang = np.asarray(angles_rad, float).reshape(-1)
    m = np.broadcast_to(np.asarray(margins_um, float), ang.shape)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    uc = u @ cover[:, :2].T  # (n, k)
    reach = cover[:, 2][None, :] + bead_radius_um + m[:, None]
    disc = uc * uc - (cover[:, :2] ** 2).sum(axis=1)[None, :] + reach * reach
    rho = np.where(disc >= 0.0, uc + np.sqrt(np.maximum(disc, 0.0)), 0.0).max(axis=1)
    return rho[:, None] * u


@dataclass(frozen=True)
class CageReport:
    """Whether beads cage a cell (see the module docstring).

    Attributes
    ----------
    caged
        The cell cannot leave: the beads surround it and every neighbour gap is narrower than
        its width minus the margin.
    holds_rear
        Every gap facing backwards (its midpoint at ``x < 0`` in the formation frame) is that
        narrow: pushed along +x, the cell cannot squeeze out behind.
    gaps_um
        Surface gap of each neighbouring bead pair (in angular order), µm.
    rear
        Which of those gaps face backwards.
    width_um
        The cell's smallest caliper width, µm.
    largest_angle_rad
        The largest angle between neighbouring beads about the cell's reference point.
    """

    caged: bool
    holds_rear: bool
    gaps_um: tuple[float, ...]
    rear: tuple[bool, ...]
    width_um: float
    largest_angle_rad: float


def cage_report(cover: np.ndarray, beads: np.ndarray, bead_radius_um: float, margin_um: float = 0.0) -> CageReport:
    """Check whether beads ``(n, 2)`` (cell frame, µm) cage the cell of ``cover``."""
    from .shapes import _caliper_width

    beads = np.asarray(beads, float).reshape(-1, 2)
    width = _caliper_width(np.asarray(cover, float).reshape(-1, 3))
    order = np.argsort(np.arctan2(beads[:, 1], beads[:, 0]))
    b = beads[order]
    ang = np.arctan2(b[:, 1], b[:, 0])
    steps = np.diff(np.concatenate([ang, ang[:1] + 2 * math.pi]))
    nxt = np.roll(b, -1, axis=0)
    gaps = np.hypot(*(nxt - b).T) - 2.0 * bead_radius_um
    mid_x = 0.5 * (b[:, 0] + nxt[:, 0])
    rear = mid_x < 0.0
    narrow = gaps < width - margin_um
    largest = float(steps.max()) if len(b) > 1 else 2 * math.pi
    surrounded = len(b) >= 3 and largest < math.pi
    return CageReport(caged=bool(surrounded and narrow.all()), holds_rear=bool(narrow[rear].all()) if rear.any() else False,
                      gaps_um=tuple(float(g) for g in gaps), rear=tuple(bool(r) for r in rear), width_um=float(width),
                      largest_angle_rad=largest)


def escapes(cover: np.ndarray, beads: np.ndarray, bead_radius_um: float, step_um: float = 0.1, turns: int = 36,
            radius_um: float | None = None) -> bool:
    """Brute force: can the cell get from its pose ``(0, 0, 0)`` to beyond ``radius_um`` of the
    beads' centre without overlapping a bead?

    A flood fill over a grid of cell poses ``(x, y, θ)`` (``step_um`` apart, ``turns``
    headings), a pose free when no cover disc overlaps a bead, neighbours the six grid moves
    (θ wrapping around). Slow (seconds): a test oracle, not a planner.
    """
    cover = np.asarray(cover, float).reshape(-1, 3)
    beads = np.asarray(beads, float).reshape(-1, 2)
    reach = float((np.hypot(cover[:, 0], cover[:, 1]) + cover[:, 2]).max())
    far = float(np.hypot(beads[:, 0], beads[:, 1]).max()) + bead_radius_um
    if radius_um is None:
        radius_um = far + reach
    n = int(math.ceil(radius_um / step_um))
    xs = np.arange(-n, n + 1) * step_um
    th = np.arange(turns) * (2 * math.pi / turns)
    free = np.empty((turns, len(xs), len(xs)), bool)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    for k, t in enumerate(th):
        c, s = math.cos(t), math.sin(t)
        cx = cover[:, 0] * c - cover[:, 1] * s
        cy = cover[:, 0] * s + cover[:, 1] * c
        ok = np.ones(gx.shape, bool)
        for (dx, dy, r) in zip(cx, cy, cover[:, 2]):
            for bx, by in beads:
                ok &= np.hypot(gx + dx - bx, gy + dy - by) >= r + bead_radius_um
        free[k] = ok
    from scipy import ndimage

    # wrap θ: label on a stack with the first heading repeated at the end, then join labels
    stacked = np.concatenate([free, free[:1]], axis=0)
    structure = ndimage.generate_binary_structure(3, 1)
    labels, _ = ndimage.label(stacked, structure=structure)
    start = labels[0, n, n]
    if start == 0:
        raise ValueError("the cell overlaps a bead at its starting pose")
    # labels of heading 0 and of its copy at 2π are the same poses: join them
    both = (labels[0] > 0) & (labels[-1] > 0)
    links = set(zip(labels[0][both].tolist(), labels[-1][both].tolist()))
    same, grew = {int(start)}, True
    while grew:
        grew = False
        for a, b in links:
            if (a in same) != (b in same):
                same.update((a, b))
                grew = True
    region = np.isin(labels, list(same))
    out = np.hypot(gx, gy) >= radius_um - step_um
    return bool((region[:, out]).any())


__all__ = ["CageReport", "cage_report", "escapes", "place_beads"]
