"""Divide the beads out of a frame: their common radial profile, fitted, then removed.

A brightfield frame is, to a good approximation, the illumination times the transmission of each
particle in turn (stacked weak absorbers), so its log-contrast ``log(frame / background)`` is a
sum over particles. The beads of one frame share one radial profile ``f(ρ)`` (same size, same
focus): :func:`bead_profile` fits it, as a piecewise-linear function of the distance to each
bead's centre, by linear least squares to the log-contrast of the pixels near the beads, leaving
out those where a cell may be. A pixel near several beads is modelled as the sum of their
profiles, so touching beads (a G6 formation) do not bias the fit. Subtracting the rendered
profiles (:func:`divide_beads`) leaves the cells, their outlines whole where beads touch them:
the gripper's normal state, where masking the beads would hide most of the cell.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _patch(cx, cy, rho, h, w):
    """Rows ``r0..r1`` and columns ``c0..c1`` (inclusive) of an ``h × w`` image within ``rho`` of
    ``(cx, cy)`` along each axis."""
    return (max(0, int(math.floor(cy - rho))), min(h - 1, int(math.ceil(cy + rho))),
            max(0, int(math.floor(cx - rho))), min(w - 1, int(math.ceil(cx + rho))))


@njit(cache=True)
def _model(shape, centres, f, step, rho_max_px):
    h, w = shape
    out = np.zeros((h, w), np.float32)
    nb = f.shape[0]
    for k in range(centres.shape[0]):
        cx, cy = centres[k, 0], centres[k, 1]
        r0, r1, c0, c1 = _patch(cx, cy, rho_max_px, h, w)
        for i in range(r0, r1 + 1):
            for j in range(c0, c1 + 1):
                x = math.sqrt((j - cx) ** 2 + (i - cy) ** 2) / step
                b = int(x)
                if b >= nb - 1:
                    continue
                t = x - b
                out[i, j] += (1.0 - t) * f[b] + t * f[b + 1]
    return out


@njit(cache=True)
def _fit(con, centres, keep, keep_r, step, nbins, rho_max_px):
    h, w = con.shape
    n = centres.shape[0]
    keep_r2 = keep_r * keep_r
    reach2 = (2.0 * rho_max_px + 2.0) ** 2
    ata = np.zeros((nbins, nbins))
    atb = np.zeros(nbins)
    near = np.empty(n, np.int64)
    idx = np.empty(2 * n, np.int64)
    val = np.empty(2 * n)
    for k in range(n):
        cx, cy = centres[k, 0], centres[k, 1]
        m = 0  # the beads whose patches may overlap bead k's (k among them)
        for q in range(n):
            if (centres[q, 0] - cx) ** 2 + (centres[q, 1] - cy) ** 2 <= reach2:
                near[m] = q
                m += 1
        r0, r1, c0, c1 = _patch(cx, cy, rho_max_px, h, w)
        for i in range(r0, r1 + 1):
            for j in range(c0, c1 + 1):
                if (j - cx) ** 2 + (i - cy) ** 2 >= ((nbins - 1) * step) ** 2:
                    continue
                out = False
                for q in range(keep.shape[0]):
                    if (j - keep[q, 0]) ** 2 + (i - keep[q, 1]) ** 2 < keep_r2:
                        out = True
                        break
                if out:
                    continue
                # the pixel's row of the design matrix: every bead it lies near; a pixel near
                # several beads is counted once, in the patch of the first of them
                e = 0
                first = True
                for a in range(m):
                    q = near[a]
                    x = math.sqrt((j - centres[q, 0]) ** 2 + (i - centres[q, 1]) ** 2) / step
                    b = int(x)
                    if b >= nbins - 1:
                        continue
                    if q < k:
                        first = False
                        break
                    t = x - b
                    idx[e] = b
                    val[e] = 1.0 - t
                    idx[e + 1] = b + 1
                    val[e + 1] = t
                    e += 2
                if not first:
                    continue
                y = math.log(max(1.0 + con[i, j], 1e-3))
                for u in range(e):
                    atb[idx[u]] += val[u] * y
                    for v in range(e):
                        ata[idx[u], idx[v]] += val[u] * val[v]
    # the last knot is zero by construction; a small ridge keeps knots no pixel reached at zero
    for b in range(nbins):
        ata[b, b] += 1e-6
    f = np.linalg.solve(ata[:nbins - 1, :nbins - 1], atb[:nbins - 1])
    out_f = np.zeros(nbins)
    out_f[:nbins - 1] = f
    return out_f


def bead_profile(con: np.ndarray, centres_px: np.ndarray, radius_px: float, keep_out_px: np.ndarray | None = None,
                 keep_out_radius_px: float = 0.0, step_px: float = 0.5, extent: float = 1.5) -> np.ndarray:
    """The beads' common radial log-contrast profile, sampled every ``step_px`` from ρ = 0 px.

    Parameters
    ----------
    con
        Float32 contrast ``frame / background − 1`` ``(h, w)``; the profile is fitted to
        ``log(1 + con)``.
    centres_px
        ``(k, 2)`` ``(col, row)`` bead centres, px.
    radius_px
        Bead radius, px.
    keep_out_px, keep_out_radius_px
        ``(m, 2)`` centres of discs of radius ``keep_out_radius_px`` (px) whose pixels do not
        enter the fit: where cells may be (:func:`.cells.dark_regions`).
    step_px
        Knot spacing of the piecewise-linear profile, px.
    extent
        The profile is zero from ``extent`` bead radii on.

    Returns
    -------
    numpy.ndarray
        Knot values ``f[m]`` at ``ρ = m · step_px``, the last zero.
    """
    img = np.ascontiguousarray(con, dtype=np.float32)
    c = np.ascontiguousarray(centres_px, dtype=np.float64).reshape(-1, 2)
    keep = np.zeros((0, 2)) if keep_out_px is None else np.ascontiguousarray(keep_out_px, dtype=np.float64).reshape(-1, 2)
    rho_max = float(extent * radius_px)
    nbins = int(math.ceil(rho_max / step_px)) + 1
    if not len(c):
        return np.zeros(nbins)
    return _fit(img, c, keep, float(keep_out_radius_px), float(step_px), nbins, rho_max)


def bead_model(shape: tuple[int, int], centres_px: np.ndarray, profile: np.ndarray, step_px: float = 0.5) -> np.ndarray:
    """The log-contrast ``(h, w)`` float32 of beads at ``centres_px`` with the radial ``profile``
    (knots every ``step_px``) of :func:`bead_profile`."""
    c = np.ascontiguousarray(centres_px, dtype=np.float64).reshape(-1, 2)
    f = np.ascontiguousarray(profile, dtype=np.float64)
    return _model(tuple(shape), c, f, float(step_px), float((len(f) - 1) * step_px))


def divide_beads(con: np.ndarray, centres_px: np.ndarray, profile: np.ndarray, step_px: float = 0.5) -> np.ndarray:
    """The contrast ``con`` (float32 ``(h, w)``) with beads of the radial ``profile`` at
    ``centres_px`` (``(k, 2)`` ``(col, row)``, px) divided out: ``exp(log(1 + con) − Σ f) − 1``."""
    lc = np.log(np.maximum(con + 1.0, 1e-3))
    return np.expm1(lc - bead_model(con.shape, centres_px, profile, step_px)).astype(np.float32)
