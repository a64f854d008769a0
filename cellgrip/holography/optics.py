"""The SLM and the optics between it and the sample: which SLM phase ramp puts a trap where.

A phase-only SLM in a plane conjugate to the objective's back focal plane steers a trap by a
linear phase ramp (a blazed grating): a ramp of ``f`` cycles per SLM pixel deflects the beam
at the SLM by ``λ f / pitch``, which the telescope (magnification ``M`` from the SLM to the
pupil) and the objective (focal length ``F``) turn into a displacement in the sample of
``x = F λ f / (M · pitch)``. The undiffracted light (the zero order, ``f = 0``) lands at a fixed
point of the sample, which the traps must keep away from.

:class:`SlmOptics` declares the SLM (pixels, pitch, the phase–grey-level LUT) and the optics;
:class:`FourierMap` is the sample-µm → SLM-frequency map the hologram engine takes. Its default
comes from the optics (:meth:`SlmOptics.fourier_map`); a measured one (an affine map, the
result of a lab's calibration) replaces it: the engine takes the map as an object and never
assumes the ideal one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import OptionError, RigLimitError
from ..options import Settings, option


@dataclass(frozen=True)
class SlmOptics(Settings):
    """A phase-only SLM and the optics that image it onto the objective's pupil.

    Attributes
    ----------
    width_px, height_px
        SLM pixels. 512 × 512 (the nematic SLMs of holographic tweezers of the BioRyx 200's
        generation; an assumption, the paper names none).
    pitch_um
        Pixel pitch, µm. 15 (a 512 × 512 nematic SLM of that class; an assumption).
    wavelength_um
        Vacuum wavelength, µm. 0.532 (the paper's laser).
    objective_focal_um
        Focal length of the objective, µm. 3333 (a 60x objective with a 200 mm tube lens, the
        paper's Nikon 60x/1.4).
    telescope_magnification
        Magnification from the SLM to the objective's pupil. 1.2 (an assumption: the 7.7 mm SLM
        then fills the 9.3 mm pupil of an NA 1.4, F = 3.33 mm objective).
    zero_order_um
        Sample position of the zero order (undiffracted light), µm. (45, −10): below the
        default field of view of the slmsuite rig (:meth:`addressable_um`).
    zero_order_clearance_um
        No trap may come closer to the zero order, µm. 5.
    lut_levels
        Grey levels of the SLM's drive (``2^bits``). 256.
    phase_range_rad
        Phase the full grey-level range gives, rad. 2π (a LUT-linearised SLM).
    """

    component: ClassVar[str] = "slm"

    width_px: int = option(512, "SLM width, pixels", ge=16, le=8192)
    height_px: int = option(512, "SLM height, pixels", ge=16, le=8192)
    pitch_um: float = option(15.0, "SLM pixel pitch, µm", gt=0, le=100)
    wavelength_um: float = option(0.532, "vacuum wavelength, µm", gt=0.2, lt=3)
    objective_focal_um: float = option(3333.0, "objective focal length, µm", gt=0)
    telescope_magnification: float = option(1.2, "magnification from the SLM to the objective's pupil", gt=0, le=20)
    zero_order_um: tuple[float, float] = option((45.0, -10.0), "sample position of the zero order, µm", length=2)
    zero_order_clearance_um: float = option(5.0, "closest a trap may come to the zero order, µm", ge=0)
    lut_levels: int = option(256, "grey levels of the SLM drive", ge=2, le=65536)
    phase_range_rad: float = option(2 * math.pi, "phase of the full grey-level range, rad", gt=0, le=4 * math.pi)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height_px, width_px)``: the shape of a phase pattern."""
        return (self.height_px, self.width_px)

    @property
    def um_per_cycle(self) -> float:
        """Sample displacement of a ramp of one cycle per pixel, µm: ``F λ / (M · pitch)``."""
        return self.objective_focal_um * self.wavelength_um / (self.telescope_magnification * self.pitch_um)

    def fourier_map(self) -> FourierMap:
        """The ideal sample → SLM-frequency map of these optics (no rotation, no distortion)."""
        s = 1.0 / self.um_per_cycle
        return FourierMap(matrix=((s, 0.0), (0.0, s)), zero_order_um=tuple(self.zero_order_um), shape=self.shape,
                          clearance_um=self.zero_order_clearance_um)

    def addressable_um(self, margin: float = 0.05) -> tuple[float, float, float, float]:
        """The largest ``(xmin, ymin, xmax, ymax)`` rectangle on the far side of the zero order
        (``+y``) whose traps stay within ``0.5 − margin`` cycles per pixel and clear of the zero
        order, µm: the default field of view of a rig on this SLM."""
        half = (0.5 - margin) * self.um_per_cycle
        x0, y0 = self.zero_order_um
        return (x0 - half, y0 + self.zero_order_clearance_um, x0 + half, y0 + half)

    def grey(self, phase_rad: np.ndarray) -> np.ndarray:
        """Grey levels (``uint8`` for ≤ 256 levels, else ``uint16``) of a phase pattern, by the
        linear LUT: ``round(φ mod range / range · levels) mod levels``."""
        levels = self.lut_levels
        g = np.rint(np.mod(phase_rad, self.phase_range_rad) * (levels / self.phase_range_rad)).astype(np.int64) % levels
        return g.astype(np.uint8 if levels <= 256 else np.uint16)


def pixel_envelope(frequencies) -> np.ndarray:
    """``(k,)`` relative power the SLM's square pixel aperture gives a trap at each ``(k, 2)``
    frequency (cycles/pixel): ``sinc²(fx)·sinc²(fy)``, 1 at the zero order."""
    f = np.asarray(frequencies, float).reshape(-1, 2)
    return (np.sinc(f[:, 0]) * np.sinc(f[:, 1])) ** 2


@dataclass(frozen=True)
class FourierMap:
    """Sample position → SLM spatial frequency: ``f = matrix · (x − zero_order_um)``, cycles/pixel.

    Attributes
    ----------
    matrix
        2 × 2 map, cycles per pixel per µm (rows: ``fx``, ``fy``; an ideal map is ``s · I``,
        a measured one carries the camera's rotation, scale and skew).
    zero_order_um
        Sample position of the zero order, µm.
    shape
        ``(height_px, width_px)`` of the SLM the map was made for (a map for another SLM is
        refused by the engine).
    clearance_um
        Closest a trap may come to the zero order, µm.
    """

    matrix: tuple[tuple[float, float], tuple[float, float]]
    zero_order_um: tuple[float, float]
    shape: tuple[int, int]
    clearance_um: float = 5.0

    def __post_init__(self) -> None:
        m = np.asarray(self.matrix, float)
        if m.shape != (2, 2) or not np.isfinite(m).all() or abs(np.linalg.det(m)) < 1e-12:
            raise OptionError(f"FourierMap.matrix must be an invertible 2 x 2 matrix of cycles/pixel per µm; got {self.matrix!r}")
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise OptionError(f"FourierMap.shape must be (height_px, width_px); got {self.shape!r}")

    def frequencies(self, positions_um) -> np.ndarray:
        """``(k, 2)`` ``(fx, fy)`` cycles per pixel of traps at ``(k, 2)`` sample positions, µm."""
        p = np.asarray(positions_um, float).reshape(-1, 2) - np.asarray(self.zero_order_um, float)
        return p @ np.asarray(self.matrix, float).T

    def positions(self, frequencies) -> np.ndarray:
        """The inverse: sample positions ``(k, 2)`` µm of ``(k, 2)`` frequencies, cycles per pixel."""
        f = np.asarray(frequencies, float).reshape(-1, 2)
        return f @ np.linalg.inv(np.asarray(self.matrix, float)).T + np.asarray(self.zero_order_um, float)

    def check(self, positions_um, limit: float = 0.5) -> np.ndarray:
        """The frequencies of ``positions_um``, after checking the SLM can address them.

        Raises
        ------
        RigLimitError
            ``slm_frequency`` for a trap beyond ``limit`` cycles per pixel (the SLM's Nyquist
            limit), ``zero_order_clearance_um`` for one too near the zero order.
        """
        p = np.asarray(positions_um, float).reshape(-1, 2)
        f = self.frequencies(p)
        over = np.abs(f).max(axis=1) > limit if len(f) else np.zeros(0, bool)
        if over.any():
            i = int(np.flatnonzero(over)[0])
            raise RigLimitError(f"slm_frequency: trap {i} at ({p[i, 0]:.2f}, {p[i, 1]:.2f}) µm needs {np.abs(f[i]).max():.3f} "
                                f"cycles/pixel; the SLM addresses at most {limit:g}")
        near = np.hypot(*(p - np.asarray(self.zero_order_um, float)).T) < self.clearance_um if len(p) else np.zeros(0, bool)
        if near.any():
            i = int(np.flatnonzero(near)[0])
            raise RigLimitError(f"zero_order_clearance_um: trap {i} at ({p[i, 0]:.2f}, {p[i, 1]:.2f}) µm is within "
                                f"{self.clearance_um:g} µm of the zero order at {tuple(self.zero_order_um)} µm")
        return f
