"""Sub-pixel centres of round particles in a contrast image, in pixel coordinates ``(col, row)``.

* :func:`radial_symmetry` — the point nearest, in the least-squares sense, to every line through
  a pixel-corner gradient (Parthasarathy 2012, Nat. Methods 9:724), the lines weighted by the
  squared gradient over the distance to the current centre, over a disc of radius ``radius_px``;
  iterated, re-centring the disc. Gradients of any sign count, so a bead's bright core and dark
  rim both vote; a particle cut by the frame edge is still found from its visible part.
* :func:`weighted_centroid` — the centroid of the positive contrast above ``floor`` within
  ``radius_px``, iterated (the core of a bead).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _radial_once(img, valid, use_valid, cx, cy, radius_px):
    h, w = img.shape
    r2 = radius_px * radius_px
    i0 = max(0, int(math.floor(cy - radius_px)) - 1)
    i1 = min(h - 2, int(math.ceil(cy + radius_px)) + 1)
    j0 = max(0, int(math.floor(cx - radius_px)) - 1)
    j1 = min(w - 2, int(math.ceil(cx + radius_px)) + 1)
    a11 = a12 = a22 = b1 = b2 = 0.0
    for i in range(i0, i1 + 1):
        py = i + 0.5
        for j in range(j0, j1 + 1):
            px = j + 0.5
            dx = px - cx
            dy = py - cy
            d2 = dx * dx + dy * dy
            if d2 > r2:
                continue
            if use_valid and not (valid[i, j] and valid[i, j + 1] and valid[i + 1, j] and valid[i + 1, j + 1]):
                continue
            p00, p01 = float(img[i, j]), float(img[i, j + 1])
            p10, p11 = float(img[i + 1, j]), float(img[i + 1, j + 1])
            gx = 0.5 * ((p01 - p00) + (p11 - p10))
            gy = 0.5 * ((p10 - p00) + (p11 - p01))
            g2 = gx * gx + gy * gy
            if g2 <= 0.0:
                continue
            wgt = g2 / math.sqrt(d2 + 1.0)
            # unit normal of the gradient line, n = (-gy, gx) / |g|; the line's points c satisfy n·(c - p) = 0
            nx = -gy
            ny = gx
            f = wgt / g2
            a11 += f * nx * nx
            a12 += f * nx * ny
            a22 += f * ny * ny
            npd = nx * px + ny * py
            b1 += f * nx * npd
            b2 += f * ny * npd
    det = a11 * a22 - a12 * a12
    if det <= 1e-12 * (a11 + a22) ** 2 or det == 0.0:
        return cx, cy, False
    return (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det, True


@njit(cache=True)
def _radial_all(img, valid, use_valid, centres, radius_px, iterations, max_shift_px):
    out = centres.copy()
    ok = np.ones(centres.shape[0], dtype=np.bool_)
    for k in range(centres.shape[0]):
        cx, cy = centres[k, 0], centres[k, 1]
        for _ in range(iterations):
            nx, ny, good = _radial_once(img, valid, use_valid, cx, cy, radius_px)
            if not good:
                break
            cx, cy = nx, ny
        if (cx - centres[k, 0]) ** 2 + (cy - centres[k, 1]) ** 2 > max_shift_px * max_shift_px:
            ok[k] = False
            cx, cy = centres[k, 0], centres[k, 1]
        out[k, 0] = cx
        out[k, 1] = cy
    return out, ok


def radial_symmetry(img: np.ndarray, centres_px: np.ndarray, radius_px: float, iterations: int = 3,
                    max_shift_px: float | None = None, valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refined ``(k, 2)`` ``(col, row)`` centres and a ``(k,)`` flag of those that converged.

    Parameters
    ----------
    img
        Image ``(h, w)``: a frame (``uint8``/``uint16``) or a float contrast image.
    centres_px
        ``(k, 2)`` initial centres, px.
    radius_px
        Radius of the disc of gradients used, px.
    iterations
        Re-centring passes.
    max_shift_px
        A centre moving further than this from its start is kept at its start and flagged
        (default ``radius_px``).
    valid
        Optional boolean image: gradients touching a pixel where it is False are left out
        (the discs of other particles).
    """
    c = np.ascontiguousarray(centres_px, dtype=np.float64).reshape(-1, 2)
    lim = float(radius_px if max_shift_px is None else max_shift_px)
    mask = np.ones((1, 1), np.bool_) if valid is None else np.ascontiguousarray(valid, dtype=np.bool_)
    img = np.ascontiguousarray(img)
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        img = img.astype(np.float32)
    return _radial_all(img, mask, valid is not None, c, float(radius_px),
                       int(iterations), lim)


@njit(cache=True)
def _centroid_all(img, centres, radius_px, floor, iterations):
    h, w = img.shape
    out = centres.copy()
    r2 = radius_px * radius_px
    for k in range(centres.shape[0]):
        cx, cy = centres[k, 0], centres[k, 1]
        for _ in range(iterations):
            i0 = max(0, int(math.floor(cy - radius_px)))
            i1 = min(h - 1, int(math.ceil(cy + radius_px)))
            j0 = max(0, int(math.floor(cx - radius_px)))
            j1 = min(w - 1, int(math.ceil(cx + radius_px)))
            s = sx = sy = 0.0
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    if (j - cx) ** 2 + (i - cy) ** 2 > r2:
                        continue
                    v = img[i, j] - floor
                    if v > 0.0:
                        s += v
                        sx += v * j
                        sy += v * i
            if s <= 0.0:
                break
            cx, cy = sx / s, sy / s
        out[k, 0] = cx
        out[k, 1] = cy
    return out


def weighted_centroid(img: np.ndarray, centres_px: np.ndarray, radius_px: float, floor: float = 0.0,
                      iterations: int = 3) -> np.ndarray:
    """Refined ``(k, 2)`` ``(col, row)`` centres: the centroid of ``img − floor`` (> 0) within ``radius_px``."""
    c = np.ascontiguousarray(centres_px, dtype=np.float64).reshape(-1, 2)
    return _centroid_all(np.ascontiguousarray(img, dtype=np.float32), c, float(radius_px), float(floor), int(iterations))
