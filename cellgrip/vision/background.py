"""Flat-field correction: the smooth illumination of a frame, estimated around the particles.

:func:`contrast` returns ``frame / background − 1``: 0 on empty glass, positive on a bead's bright
core, negative on its dark rim and on a cell. The background is a median of the frame shrunk by
``factor`` (robust to isolated particles) of the frame divided by a quadratic surface fitted to
it (so a field falling towards the corners is not flattened at the edges), refined once by a normalised Gaussian
smoothing of what differs from it, leaving out the pixels that differ by more than
``mask_contrast`` (robust to clusters of particles larger than the median window). The refinement looks at the
frame shrunk by ``factor / 2`` (pixels twice finer than the median's, still smaller than a
particle), so its cost does not grow with the frame's resolution.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from numba import njit


@njit(cache=True)
def _shrink2(frame):
    h, w = frame.shape[0] // 2, frame.shape[1] // 2
    out = np.empty((h, w), np.float32)
    for i in range(h):
        r0 = frame[2 * i]
        r1 = frame[2 * i + 1]
        for j in range(w):
            out[i, j] = 0.25 * (np.float32(r0[2 * j]) + np.float32(r0[2 * j + 1]) + np.float32(r1[2 * j])
                                + np.float32(r1[2 * j + 1]))
    return out


def shrink(frame: np.ndarray, k: int) -> np.ndarray:
    """``frame`` ``(h, w)`` (any numeric dtype) shrunk by the integer ``k``: the float32 mean of
    each ``k × k`` block, ``(h // k, w // k)`` (pixel ``(c, r)`` is at ``(k·c + (k − 1)/2, ...)``
    of the frame)."""
    k = int(k)
    if k == 2:
        return _shrink2(np.ascontiguousarray(frame))
    f = np.asarray(frame, dtype=np.float32)
    if k == 1:
        return f.copy() if f is frame else f
    h, w = f.shape
    return cv2.resize(f[:h - h % k, :w - w % k], (w // k, h // k), interpolation=cv2.INTER_AREA)


def background(frame: np.ndarray, factor: int = 16, mask_contrast: float = 0.03) -> np.ndarray:
    """The illumination of ``frame`` ``(h, w)``, float32 of the same shape, DN."""
    f = np.asarray(frame, dtype=np.float32)
    h, w = f.shape
    factor = max(1, int(min(factor, h // 3, w // 3)))
    # whole blocks only (OpenCV's area resampling is fast for integer ratios); the last rows and
    # columns of a frame not a multiple of ``factor`` take the background of their neighbours
    hh, ww = (h // factor) * factor, (w // factor) * factor
    m = factor // 2 if factor % 2 == 0 else factor
    core = f[:hh, :ww]
    work = core if m == 1 else cv2.resize(core, (ww // m, hh // m), interpolation=cv2.INTER_AREA)
    sw, sh = ww // factor, hh // factor
    small = cv2.resize(work, (sw, sh), interpolation=cv2.INTER_AREA)
    # the medians run on the field divided by a quadratic fitted to it, so a field that falls
    # towards the corners (vignetting) is not flattened where the median window meets the edge
    coef = _quadratic(small, cv2.medianBlur(cv2.medianBlur(small, 5), 5), mask_contrast)
    trend = _surface(coef, sh, sw, sh, sw)
    med = cv2.medianBlur(cv2.medianBlur(small / trend, 5), 5) * trend
    bg0 = cv2.resize(med, (work.shape[1], work.shape[0]), interpolation=cv2.INTER_LINEAR)
    keep = (np.abs(work - bg0) <= mask_contrast * bg0).astype(np.float32)
    num = cv2.resize((work - bg0) * keep, (sw, sh), interpolation=cv2.INTER_AREA)
    den = cv2.resize(keep, (sw, sh), interpolation=cv2.INTER_AREA)
    sigma = 1.5
    num = cv2.GaussianBlur(num, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    den = cv2.GaussianBlur(den, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    est = (med + np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0)).astype(np.float32)
    if (hh, ww) == (h, w):
        return cv2.resize(est, (w, h), interpolation=cv2.INTER_LINEAR)
    # a frame not a multiple of ``factor``: one more row and column of blocks, the quadratic
    # extrapolated and the rest of the estimate (its ratio to the quadratic) continued
    ratio = cv2.copyMakeBorder(est / trend, 0, 1, 0, 1, cv2.BORDER_REPLICATE)
    ext = ratio * _surface(coef, sh + 1, sw + 1, sh, sw)
    return np.ascontiguousarray(cv2.resize(ext, ((sw + 1) * factor, (sh + 1) * factor),
                                           interpolation=cv2.INTER_LINEAR)[:h, :w])


@lru_cache(maxsize=16)
def _design(h: int, w: int, h_fit: int, w_fit: int) -> np.ndarray:
    """``(h·w, 6)`` monomials ``1, x, y, x², xy, y²`` of the pixels of an ``h × w`` grid, with x, y
    scaled so that an ``h_fit × w_fit`` grid spans ``[−0.5, 0.5]``."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = x / max(w_fit - 1, 1) - 0.5, y / max(h_fit - 1, 1) - 0.5
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1).reshape(-1, 6)


def _quadratic(small: np.ndarray, rough: np.ndarray, mask_contrast: float) -> np.ndarray:
    """Coefficients ``(6,)`` of the least-squares quadratic surface through the pixels of
    ``small`` within ``mask_contrast`` of ``rough`` (all of them if too few are)."""
    h, w = small.shape
    a = _design(h, w, h, w)
    ok = (np.abs(small - rough) <= mask_contrast * np.abs(rough)).reshape(-1)
    if ok.sum() < 12:
        ok[:] = True
    ak = a[ok]
    return np.linalg.solve(ak.T @ ak + 1e-12 * np.eye(6), ak.T @ small.reshape(-1)[ok].astype(np.float64))


def _surface(coef: np.ndarray, h: int, w: int, h_fit: int, w_fit: int) -> np.ndarray:
    """The quadratic ``coef`` on an ``h × w`` grid of the fitted grid's pixels, float32 (≥ 1e-3)."""
    return np.maximum((_design(h, w, h_fit, w_fit) @ coef).reshape(h, w), 1e-3).astype(np.float32)


def contrast(frame: np.ndarray, factor: int = 16, mask_contrast: float = 0.03) -> np.ndarray:
    """``frame / background(frame) − 1``, float32 ``(h, w)``."""
    f = np.asarray(frame, dtype=np.float32)
    bg = background(f, factor, mask_contrast)
    out = cv2.divide(f, np.maximum(bg, 1e-3))
    out -= 1.0
    return out
