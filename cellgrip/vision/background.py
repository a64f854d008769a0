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
    sw, sh = max(3, w // factor), max(3, h // factor)
    m = max(1, factor // 2)
    work = f if m == 1 else cv2.resize(f, (max(sw, w // m), max(sh, h // m)), interpolation=cv2.INTER_AREA)
    ww, wh = work.shape[1], work.shape[0]
    small = cv2.resize(work, (sw, sh), interpolation=cv2.INTER_AREA)
    # the medians run on the field divided by a quadratic fitted to it, so a field that falls
    # towards the corners (vignetting) is not flattened where the median window meets the edge
    trend = _quadratic(small, cv2.medianBlur(cv2.medianBlur(small, 5), 5), mask_contrast)
    med = cv2.medianBlur(cv2.medianBlur(small / trend, 5), 5) * trend
    bg0 = cv2.resize(med, (ww, wh), interpolation=cv2.INTER_LINEAR)
    keep = (np.abs(work - bg0) <= mask_contrast * bg0).astype(np.float32)
    num = cv2.resize((work - bg0) * keep, (sw, sh), interpolation=cv2.INTER_AREA)
    den = cv2.resize(keep, (sw, sh), interpolation=cv2.INTER_AREA)
    sigma = 1.5
    num = cv2.GaussianBlur(num, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    den = cv2.GaussianBlur(den, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    est = (med + np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0)).astype(np.float32)
    return cv2.resize(est, (w, h), interpolation=cv2.INTER_LINEAR)


def _quadratic(small: np.ndarray, rough: np.ndarray, mask_contrast: float) -> np.ndarray:
    """The least-squares quadratic surface through the pixels of ``small`` within
    ``mask_contrast`` of ``rough`` (all of them if too few are), float32 of its shape."""
    h, w = small.shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = x / max(w - 1, 1) - 0.5, y / max(h - 1, 1) - 0.5
    a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1).reshape(-1, 6)
    ok = (np.abs(small - rough) <= mask_contrast * np.abs(rough)).reshape(-1)
    if ok.sum() < 12:
        ok[:] = True
    coef, *_ = np.linalg.lstsq(a[ok], small.reshape(-1)[ok].astype(np.float64), rcond=None)
    return np.maximum((a @ coef).reshape(h, w), 1e-3).astype(np.float32)


def contrast(frame: np.ndarray, factor: int = 16, mask_contrast: float = 0.03) -> np.ndarray:
    """``frame / background(frame) − 1``, float32 ``(h, w)``."""
    f = np.asarray(frame, dtype=np.float32)
    bg = background(f, factor, mask_contrast)
    out = cv2.divide(f, np.maximum(bg, 1e-3))
    out -= 1.0
    return out
