"""What every frame detector is: the :class:`Detector` protocol and the shared pipeline steps.

A detector is built as ``cls(grid, **options)`` with the camera's :class:`~.grid.PixelGrid` and
its declared options (the class attribute ``Settings``), and turns one frame into a
:class:`~cellgrip.measurement.Measurement` in workspace µm with ``kinds`` (``"bead"`` /
``"cell"``), cell outlines and orientations. :class:`DetectorSettings` holds the options every
built-in detector shares (sizes, flat-field correction, cell segmentation);
:func:`measurement_of` assembles the measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import cv2
import numpy as np

from ..errors import OptionError
from ..measurement import Measurement
from ..options import Settings, option
from .background import contrast, shrink
from .beadprofile import bead_profile, divide_beads
from .cells import CellFit, dark_regions, find_cells
from .grid import PixelGrid


CELL_KEEP_OUT_UM = 2.0
"""Margin beyond the nominal cell radius, µm, around a dark region's centroid whose pixels stay out
of the fit of the beads' profile (the centroid of a partly hidden cell lies within ≈ 1 µm of its
centre)."""


@runtime_checkable
class Detector(Protocol):
    """Frames in, detections out."""

    name: str
    grid: PixelGrid

    def detect(self, frame: np.ndarray, t_s: float, received_s: float | None = None) -> Measurement:
        """The detections of ``frame`` (``(height_px, width_px)`` of the grid) exposed at ``t_s``, s."""
        ...


@dataclass(frozen=True)
class DetectorSettings(Settings):
    """Options shared by the built-in detectors.

    Attributes
    ----------
    bead_radius_um
        Radius of a bead, µm; beads are reported at this radius. 2.5 (5 µm silica).
    cell_radius_um
        Nominal radius of a cell, µm (sets the areas a cell region may have). 2.5.
    background_factor
        Shrink factor of the frame for the flat-field median, px. 24 (4.5 µm at 0.1875 µm/px; the
        5 × 5 median then spans 22.5 µm, more than a G6 formation holding its cell, 15 µm, whose
        dark rims bias a smaller median).
    smooth_px
        σ of the Gaussian smoothing of the contrast before bead detection, px. 1.0.
    cell_threshold
        A smoothed contrast below ``−cell_threshold`` is dark (a cell). 0.025.
    cell_smooth_px
        σ of the smoothing for cell segmentation, px. 2.0.
    cell_min_area
        Smallest cell region, in units of ``π cell_radius²`` (a cell mostly outside the frame is
        dropped below it). 0.25.
    bead_mask
        Radius of the disc left out around each bead when looking for cells, bead radii. 1.3.
    cell_darkest
        A dark region whose smoothed contrast (beads divided out) falls below ``−cell_darkest``
        somewhere is not a cell but the rim of a bead that was not found (one cut by the frame).
        0.2 (the simulated cell's darkest smoothed contrast is ≈ −0.11; raise it for dark cells).
    divide_beads
        Fit the beads' common radial profile and divide it out of the frame before fitting the
        cells (:mod:`.beadprofile`), so the beads gripping a cell do not hide its outline. True;
        False fits the cells on the frame with the bead discs left out.
    work_scale
        Segmentation (bead cores, cells) runs on the frame shrunk by this factor; the bead
        centres are refined on the full frame. 2 (a cell is still 13 px across).
    """

    component: ClassVar[str] = "detector"

    bead_radius_um: float = option(2.5, "radius of a bead, µm (beads are reported at it)", gt=0, le=50)
    cell_radius_um: float = option(2.5, "nominal radius of a cell, µm", gt=0, le=100)
    background_factor: int = option(24, "shrink factor of the frame for the flat-field median, px", ge=2, le=128)
    smooth_px: float = option(1.0, "sigma of the contrast smoothing before bead detection, px", ge=0, le=10)
    cell_threshold: float = option(0.025, "smoothed contrast below -cell_threshold is dark (a cell)", gt=0, lt=1)
    cell_smooth_px: float = option(2.0, "sigma of the smoothing for cell segmentation, px", ge=0, le=20)
    cell_min_area: float = option(0.25, "smallest cell region, units of pi cell_radius^2", gt=0, le=1)
    bead_mask: float = option(1.3, "disc left out around each bead when looking for cells, bead radii", ge=1, le=3)
    cell_darkest: float = option(0.2, "a region darker than -cell_darkest somewhere is a bead's rim, not a cell",
                                 gt=0, le=1)
    divide_beads: bool = option(True, "divide the beads' fitted radial profile out before fitting cells")
    work_scale: int = option(2, "segmentation runs on the frame shrunk by this factor (refinement at full size)",
                             choices=(1, 2, 4))


class FrameDetector:
    """Shared frame handling of the built-in detectors: checks, flat field, cells, the measurement.

    A subclass sets ``name`` and ``Settings`` and implements :meth:`find_beads`.
    """

    name: ClassVar[str] = "detector"
    Settings: ClassVar[type[DetectorSettings]] = DetectorSettings

    def __init__(self, grid: PixelGrid, settings: DetectorSettings | None = None, **options):
        if not isinstance(grid, PixelGrid):
            raise OptionError(f"detector {self.name!r} needs a PixelGrid; got {type(grid).__name__}")
        if settings is not None and options:
            raise OptionError(f"detector {self.name!r}: pass settings= or options, not both")
        self.grid = grid
        self.settings = settings if settings is not None else self.Settings.from_mapping(options)

    def find_beads(self, frame: np.ndarray, con: np.ndarray, scale: int) -> np.ndarray:
        """``(k, 2)`` ``(col, row)`` centres of the beads of ``frame`` (as taken, full size), px.

        ``con`` is the contrast of the frame shrunk by ``scale`` (pixel ``(c, r)`` of it is at
        ``(scale·c + (scale − 1)/2, ...)`` of the frame).
        """
        raise NotImplementedError

    def detect(self, frame: np.ndarray, t_s: float, received_s: float | None = None) -> Measurement:
        """The beads and cells of ``frame`` exposed at ``t_s``, s (received at ``received_s``, default ``t_s``)."""
        frame = np.asarray(frame)
        if frame.shape != self.grid.shape:
            raise ValueError(f"frame must have the grid's shape {self.grid.shape}; got {frame.shape}")
        s = self.settings
        k = s.work_scale
        p = self.grid.pixel_um * k
        con = contrast(shrink(frame, k), max(2, s.background_factor // k))
        beads = self.find_beads(frame, con, k)
        off = (k - 1) / 2
        cells = self.find_cells(con, (beads - off) / k, p)
        cells = [CellFit((c.centre_px[0] * k + off, c.centre_px[1] * k + off), c.radius_px * k, c.orientation_rad,
                         c.outline_px * k + off) for c in cells]
        return self.measurement_of(beads, cells, t_s, received_s)

    def find_cells(self, con: np.ndarray, beads_px: np.ndarray, pixel_um: float) -> list[CellFit]:
        """The cells of the contrast image ``con`` (pixels of ``pixel_um`` µm) with the beads at
        ``beads_px`` ``(k, 2)`` ``(col, row)``.

        With ``divide_beads``: the dark regions outside the bead discs say where cells may be;
        the beads' profile is fitted away from them, and each cell is fitted in a window around
        its region with the beads divided out. Otherwise the cells are fitted on ``con`` with the
        bead discs left out.
        """
        s = self.settings
        a_cell, a_bead = s.cell_radius_um / pixel_um, s.bead_radius_um / pixel_um
        smooth = s.cell_smooth_px * self.grid.pixel_um / pixel_um
        look = (s.cell_threshold, smooth, s.cell_min_area * math.pi * a_cell ** 2, 4.0 * math.pi * a_cell ** 2)
        # a bead and a cell cannot overlap by half their contact distance
        checks = dict(darkest=s.cell_darkest, min_bead_distance_px=0.5 * (a_bead + a_cell))
        mask = s.bead_mask * a_bead
        if not (s.divide_beads and len(beads_px)):
            return find_cells(con, beads_px, mask, *look, **checks)
        # where cells may be: on the contrast shrunk twice more (pixel (c, r) there is at
        # (2c + 0.5, 2r + 0.5) here), with half the smallest area (the fit decides)
        h, w = con.shape
        coarse = cv2.resize(con, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        near = dark_regions(coarse, (beads_px - 0.5) / 2, mask / 2, look[0], smooth / 2, look[2] / 8,
                            look[3] / 4) * 2 + 0.5
        if not len(near):
            return []
        # the centre of a cell lies within a cell radius plus CELL_KEEP_OUT_UM of its visible part's centroid
        profile = bead_profile(con, beads_px, a_bead, near, a_cell + CELL_KEEP_OUT_UM / pixel_um)
        half = int(math.ceil(2 * a_cell + CELL_KEEP_OUT_UM / pixel_um + 3 * smooth)) + 2
        out: list[CellFit] = []
        for cx, cy in near:
            c0, r0 = max(0, int(cx) - half), max(0, int(cy) - half)
            c1, r1 = min(w, int(cx) + half + 1), min(h, int(cy) + half + 1)
            shift = np.array([c0, r0], float)
            window = divide_beads(con[r0:r1, c0:c1], beads_px - shift, profile)
            for fit in find_cells(window, beads_px - shift, 0.0, *look, **checks, frame_px=(-c0, -r0, w - c0, h - r0)):
                x, y = fit.centre_px[0] + c0, fit.centre_px[1] + r0
                if all(math.hypot(x - o.centre_px[0], y - o.centre_px[1]) > a_cell for o in out):
                    out.append(CellFit((x, y), fit.radius_px, fit.orientation_rad, fit.outline_px + shift))
        return out

    def measurement_of(self, beads_px, cells, t_s, received_s) -> Measurement:
        """The measurement of bead centres ``(k, 2)`` px and :class:`~.cells.CellFit` s, dropping
        detections whose centre is off the frame."""
        g = self.grid
        p = g.pixel_um
        b = g.to_um(np.asarray(beads_px, float).reshape(-1, 2))
        c = g.to_um(np.array([f.centre_px for f in cells], float).reshape(-1, 2))
        pos = np.vstack([b, c])
        radii = np.concatenate([np.full(len(b), self.settings.bead_radius_um), [f.radius_px * p for f in cells]])
        kinds = np.array(["bead"] * len(b) + ["cell"] * len(c))
        ori = np.concatenate([np.full(len(b), np.nan), [f.orientation_rad for f in cells]])
        outlines = [None] * len(b) + [g.to_um(f.outline_px) for f in cells]
        on = g.contains(pos)
        t_s = float(t_s)
        return Measurement(t_s, pos[on], radii[on], None, t_s if received_s is None else float(received_s),
                           kinds=kinds[on], orientations_rad=ori[on],
                           contours=tuple(o for o, k in zip(outlines, on) if k))
