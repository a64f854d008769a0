"""The ``opencv`` detector: bead cores as the local maxima of the smoothed contrast above a
threshold (grey-scale dilation, as trackpy finds features), sub-pixel centres by radial symmetry
(or a weighted centroid), cells by :mod:`.cells`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import math

import cv2
import numpy as np
from numba import njit

from ..options import option
from .background import contrast
from .base import DetectorSettings, FrameDetector
from .refine import radial_symmetry, weighted_centroid


@dataclass(frozen=True)
class OpenCvSettings(DetectorSettings):
    """Options of :class:`OpenCvDetector` (with those of :class:`~.base.DetectorSettings`).

    Attributes
    ----------
    core_threshold
        A bead's core is where the smoothed contrast exceeds it. 0.2 (the simulated core peaks
        at +0.6; a cell never brightens).
    min_core_area_px
        Smallest core: pixels above the threshold within half a bead radius of the maximum,
        full-frame px² (smaller cores are noise or a bead mostly off the frame). 12.
    refine
        Sub-pixel refinement: ``"radial"`` (radial symmetry on the full frame, the default: the
        more accurate, docs/vision.md), ``"centroid"`` (weighted centroid of the core's
        contrast on the full frame) or ``"none"`` (the region's centroid).
    refine_radius
        Radius of the refinement disc, bead radii. 0.85 for radial symmetry (the core and the
        inner flank of the rim, short of a touching neighbour's features); the centroid uses
        half of it.
    """

    component: ClassVar[str] = "detector opencv"

    core_threshold: float = option(0.2, "smoothed contrast above which a pixel is a bead's core", gt=0, lt=10)
    min_core_area_px: int = option(12, "smallest bead core (pixels above the threshold), full-frame px^2", ge=1)
    refine: str = option("radial", "sub-pixel refinement", choices=("radial", "centroid", "none"))
    refine_radius: float = option(0.85, "radius of the refinement disc, bead radii", gt=0, le=2)


class OpenCvDetector(FrameDetector):
    """Beads and cells of a brightfield frame with OpenCV (options: :class:`OpenCvSettings`)."""

    name: ClassVar[str] = "opencv"
    Settings: ClassVar[type[OpenCvSettings]] = OpenCvSettings

    def find_beads(self, frame: np.ndarray, con: np.ndarray, scale: int) -> np.ndarray:
        s = self.settings
        a_px = s.bead_radius_um / self.grid.pixel_um
        sm = cv2.GaussianBlur(con, (0, 0), s.smooth_px / scale) if s.smooth_px > 0 else con
        peaks = core_peaks(sm, s.core_threshold, 0.5 * a_px / scale, s.min_core_area_px / scale ** 2)
        start = peaks * scale + (scale - 1) / 2
        if not len(start) or s.refine == "none":
            return start
        if s.refine == "radial":
            out, _ = radial_symmetry(frame, start, s.refine_radius * a_px, iterations=2, max_shift_px=0.5 * a_px)
            return out
        full = contrast(frame, s.background_factor)
        return weighted_centroid(full, start, 0.5 * s.refine_radius * a_px, floor=0.5 * s.core_threshold)


def core_peaks(sm: np.ndarray, threshold: float, radius: float, min_area: float) -> np.ndarray:
    """``(k, 2)`` ``(col, row)`` of the pixels of ``sm`` above ``threshold`` that are the largest
    within ``radius`` px (the first in raster order among equals) and have at least ``min_area``
    pixels above ``threshold`` within ``radius``."""
    sm = np.ascontiguousarray(sm, dtype=np.float32)
    return _peaks(sm, np.flatnonzero(sm.reshape(-1) > threshold), float(threshold), float(radius), float(min_area))


@njit(cache=True)
def _peaks(sm, candidates, threshold, radius, min_area):
    h, w = sm.shape
    r = int(math.ceil(radius))
    r2 = radius * radius
    out = np.empty((candidates.shape[0], 2))
    k = 0
    for c in candidates:
        i, j = c // w, c % w
        v = sm[i, j]
        peak = True
        area = 0
        for di in range(-r, r + 1):
            ii = i + di
            if ii < 0 or ii >= h:
                continue
            for dj in range(-r, r + 1):
                jj = j + dj
                if jj < 0 or jj >= w or di * di + dj * dj > r2:
                    continue
                u = sm[ii, jj]
                if u > v or (u == v and (di < 0 or (di == 0 and dj < 0))):
                    peak = False
                    break
                if u > threshold:
                    area += 1
            if not peak:
                break
        if peak and area >= min_area:
            out[k, 0] = j
            out[k, 1] = i
            k += 1
    return out[:k]
