"""Brightfield camera frames of the simulated scene: what a real rig's camera hands the tracker.

:class:`FrameCamera` is configuration (sensor, optics, illumination, noise);
:meth:`FrameCamera.render` turns true particle positions, radii and kinds into one frame
(``uint8`` or ``uint16``, shape ``(height_px, width_px)``) on the pixel grid
:attr:`FrameCamera.grid` (:class:`cellgrip.vision.PixelGrid`), which a detector
(:mod:`cellgrip.vision`) turns back into a :class:`~cellgrip.measurement.Measurement`.

Image model (every number is an option of :class:`FrameCamera`; docs/vision.md):

* illumination: a mean photo-electron count per pixel ``flux · exposure · S(x, y)`` with ``S`` a
  smooth, seeded shading field (radial vignetting, a linear gradient of random direction and
  two long-wavelength ripples);
* each particle multiplies the illumination by its transmission ``T(ρ)``, ``ρ`` the distance to
  its centre in radii (multiplicative compositing: overlapping or touching particles darken
  and brighten each other as stacked absorbers would). A silica bead slightly out of focus
  acts as a ball lens: a bright core (Gaussian in ρ) and a dark rim near ``ρ ≈ 0.95``; a cell
  is a weak absorber (a few per cent) with a darker membrane ring at ``ρ = 1`` (optionally an
  ellipse of aspect ``cell_aspect``);
* optional defocus blur (Gaussian, σ µm) and motion blur (each particle's image averaged over
  its path during the exposure);
* noise: shot noise (Poisson, or its normal approximation) and Gaussian read noise in
  electrons, then the gain ``(2^bits − 1) / full_well`` to DN, rounding and clipping.

Each particle is drawn in its own patch (``ρ ≤ 1.5``) from a precomputed radial look-up table;
the noise and quantisation are one pass (numba) drawing from a counter-based generator seeded by
the caller's ``rng``, so a frame is a function of the scene and one draw of ``rng``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np
from numba import njit

from ..errors import OptionError
from ..options import Settings, option
from ..vision.grid import PixelGrid

LUT_SIZE = 2048
"""Samples of each radial transmission table over ``0 ≤ ρ ≤ RHO_MAX``."""
RHO_MAX = 1.5
"""Extent of a particle's image, radii: beyond it the transmission is 1."""


@dataclass(frozen=True)
class FrameCamera(Settings):
    """A brightfield camera on the simulated rig.

    Attributes
    ----------
    pixel_um
        Pixel side in the sample plane, µm. 0.1875 (800 px over the 150 µm field of view of
        :class:`cellgrip.hardware.RigLimits`; an assumption, the paper gives no camera).
    width_px, height_px
        Sensor size, px. 800 × 640 (150 × 120 µm at 0.1875 µm/px).
    origin_um
        Workspace ``(x, y)`` of the frame's corner, µm. (0, 0), the corner of the default field
        of view.
    bit_depth
        8 or 12 bits per pixel (``uint8`` / ``uint16`` frames). 8 (a USB machine-vision camera).
    exposure_s
        Exposure time, s. 0.002 (an assumption; short enough that a bead at 15 µm/s moves
        0.03 µm).
    flux_e_per_s
        Photo-electrons per pixel per second at the unobstructed illumination centre. 2.0e6 (an
        assumption: 4000 e⁻ at 2 ms, 40 % of the full well, leaving headroom for bright cores).
    full_well_e
        Full-well capacity, e⁻; the gain maps it to the largest DN. 10000 (an assumption, typical
        of small-pixel CMOS sensors).
    read_noise_e
        rms read noise, e⁻. 5 (an assumption; CMOS sensors read 2–10 e⁻).
    shot_noise
        ``"normal"`` (its normal approximation, fast), ``"poisson"`` (exact, slow) or
        ``"none"``.
    vignetting
        Fractional fall of the illumination from the centre to the corners. 0.15 (an assumption).
    gradient
        Fractional linear illumination gradient across the half-diagonal, random direction. 0.05
        (an assumption).
    ripple
        Amplitude of two long-wavelength (≥ 60 µm) illumination ripples, fraction. 0.02 (an
        assumption).
    background_seed
        Seed of the shading field (direction of the gradient, phases of the ripples). 0.
    defocus_um
        σ of an extra Gaussian defocus blur of the whole image, µm. 0 (the bead profile already is
        that of a slightly defocused sphere).
    bead_core
        Peak relative brightening of a bead's core (lens focusing). 0.6 (an assumption, the look
        of a 5 µm silica bead a few µm out of focus).
    bead_core_sigma
        σ of the core, bead radii. 0.3.
    bead_rim
        Depth of the dark rim, relative. 0.55.
    bead_rim_rho
        Radius of the dark rim, bead radii. 0.95.
    bead_rim_sigma
        σ of the rim, bead radii. 0.1.
    cell_body
        Absorption of a cell's body, relative. 0.06 (an assumption: cells are nearly transparent
        in brightfield).
    cell_membrane
        Depth of the dark membrane ring, relative. 0.18.
    cell_membrane_sigma
        σ of the membrane ring, cell radii. 0.06.
    cell_aspect
        Long over short axis of a cell's outline (area kept). 1.0 (round).
    rotation_deg
        Rotation of the sensor's axes against the sample's, degrees (about the frame's centre):
        the frame shows the sample turned by minus this. 0 (aligned); a detector that assumes
        aligned axes then needs the camera calibration (docs/calibration.md).
    """

    component: ClassVar[str] = "frames"

    pixel_um: float = option(0.1875, "pixel side in the sample plane, µm", gt=0, le=10)
    width_px: int = option(800, "sensor width, px", ge=16, le=16384)
    height_px: int = option(640, "sensor height, px", ge=16, le=16384)
    origin_um: tuple[float, float] = option((0.0, 0.0), "workspace (x, y) of the frame's corner, µm", length=2)
    bit_depth: int = option(8, "bits per pixel (uint8 or uint16 frames)", choices=(8, 12))
    exposure_s: float = option(0.002, "exposure time, s", gt=0, le=10)
    flux_e_per_s: float = option(2.0e6, "photo-electrons per pixel per second at the illumination centre", gt=0)
    full_well_e: float = option(10000.0, "full-well capacity, e- (mapped to the largest DN)", gt=0)
    read_noise_e: float = option(5.0, "rms read noise, e-", ge=0)
    shot_noise: str = option("normal", "shot noise model", choices=("normal", "poisson", "none"))
    vignetting: float = option(0.15, "fractional illumination fall from centre to corners", ge=0, lt=1)
    gradient: float = option(0.05, "fractional linear illumination gradient over the half-diagonal", ge=0, lt=1)
    ripple: float = option(0.02, "amplitude of two long-wavelength illumination ripples, fraction", ge=0, lt=0.5)
    background_seed: int = option(0, "seed of the illumination shading field", ge=0)
    defocus_um: float = option(0.0, "sigma of an extra Gaussian defocus blur, µm", ge=0, le=10)
    bead_core: float = option(0.6, "peak relative brightening of a bead's core", ge=0, le=5)
    bead_core_sigma: float = option(0.3, "sigma of a bead's bright core, bead radii", gt=0, le=1)
    bead_rim: float = option(0.55, "depth of a bead's dark rim, relative", ge=0, lt=1)
    bead_rim_rho: float = option(0.95, "radius of a bead's dark rim, bead radii", gt=0, le=1.2)
    bead_rim_sigma: float = option(0.1, "sigma of a bead's dark rim, bead radii", gt=0, le=0.3)
    cell_body: float = option(0.06, "absorption of a cell's body, relative", ge=0, lt=1)
    cell_membrane: float = option(0.18, "depth of a cell's dark membrane ring, relative", ge=0, lt=1)
    cell_membrane_sigma: float = option(0.06, "sigma of a cell's membrane ring, cell radii", gt=0, le=0.3)
    cell_aspect: float = option(1.0, "long over short axis of a cell's outline", ge=1, le=3)
    rotation_deg: float = option(0.0, "rotation of the sensor's axes against the sample's, degrees", ge=-180, le=180)

    def check(self) -> None:
        if self.bead_rim_rho + 3 * self.bead_rim_sigma > RHO_MAX:
            raise OptionError(f"frames: options bead_rim_rho + 3 bead_rim_sigma must be <= {RHO_MAX} bead radii; "
                              f"got {self.bead_rim_rho!r} + 3 x {self.bead_rim_sigma!r}")

    def _sensor_frame(self, pos, velocities_um_s, orientations_rad):
        """Positions (velocities, orientations) as the rotated sensor sees them."""
        t = -np.radians(self.rotation_deg)
        r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        x0, y0, x1, y1 = self.grid.field_of_view_um
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        pos = c + (pos - c) @ r.T
        if velocities_um_s is not None:
            velocities_um_s = np.asarray(velocities_um_s, float).reshape(-1, 2) @ r.T
        if orientations_rad is not None:
            orientations_rad = np.asarray(orientations_rad, float) + t
        return pos, velocities_um_s, orientations_rad

    @property
    def grid(self) -> PixelGrid:
        """The frame's pixel ↔ workspace mapping."""
        return PixelGrid(self.pixel_um, self.width_px, self.height_px, tuple(self.origin_um))

    @property
    def max_dn(self) -> int:
        """Largest pixel value, DN."""
        return (1 << self.bit_depth) - 1

    @cached_property
    def luts(self) -> dict[str, np.ndarray]:
        """Radial transmission tables ``T(ρ)``, float32, ``LUT_SIZE`` samples over ``[0, RHO_MAX]``."""
        rho = np.linspace(0.0, RHO_MAX, LUT_SIZE)
        bead = (1 + self.bead_core * np.exp(-0.5 * (rho / self.bead_core_sigma) ** 2)
                - self.bead_rim * np.exp(-0.5 * ((rho - self.bead_rim_rho) / self.bead_rim_sigma) ** 2))
        body = 0.5 * (1 - np.tanh((rho - 1) / 0.02))
        cell = (1 - self.cell_body * body) * (1 - self.cell_membrane * np.exp(-0.5 * ((rho - 1) / self.cell_membrane_sigma) ** 2))
        for t in (bead, cell):
            t[-1] = 1.0
        return {"bead": np.maximum(bead, 0.02).astype(np.float32), "cell": cell.astype(np.float32)}

    @cached_property
    def illumination_e(self) -> np.ndarray:
        """Mean photo-electrons per pixel of an empty frame, float32 ``(height_px, width_px)``."""
        h, w = self.height_px, self.width_px
        rng = np.random.default_rng(self.background_seed)
        theta, ph1, ph2, th2 = rng.uniform(0, 2 * np.pi, 4)
        y, x = np.mgrid[0:h, 0:w].astype(np.float64)
        u, v = (x - (w - 1) / 2), (y - (h - 1) / 2)
        half_diag = math.hypot(w / 2, h / 2)
        s = (1 - self.vignetting * (u * u + v * v) / half_diag ** 2
             + self.gradient * (u * math.cos(theta) + v * math.sin(theta)) / half_diag)
        k1 = 2 * np.pi / (2.0 * w)  # a period of twice the width
        k2 = 2 * np.pi / (1.3 * h)
        s += self.ripple * np.sin(k1 * x + ph1) * np.cos(0.3 * k1 * y)
        s += self.ripple * np.sin(k2 * (x * math.cos(th2) + y * math.sin(th2)) + ph2)
        return (self.flux_e_per_s * self.exposure_s * s).astype(np.float32)

    def transmission(self, positions_um, radii_um, kinds, velocities_um_s=None, orientations_rad=None,
                     aspects=None) -> np.ndarray:
        """The scene's transmission ``(height_px, width_px)`` float32 (1 where nothing is), with blur.

        Parameters are those of :meth:`render`.
        """
        pos = np.asarray(positions_um, float).reshape(-1, 2)
        if self.rotation_deg:
            pos, velocities_um_s, orientations_rad = self._sensor_frame(pos, velocities_um_s, orientations_rad)
        n = len(pos)
        rad = np.asarray(radii_um, float).reshape(-1)
        kinds = tuple(kinds)
        if len(rad) != n or len(kinds) != n:
            raise ValueError(f"radii_um and kinds must have one entry per particle ({n}); got {len(rad)}, {len(kinds)}")
        bad = [k for k in kinds if k not in ("bead", "cell")]
        if bad:
            raise ValueError(f"kinds must be 'bead' or 'cell'; got {bad[0]!r}")
        vel = np.zeros((n, 2)) if velocities_um_s is None else np.asarray(velocities_um_s, float).reshape(n, 2)
        ori = np.zeros(n) if orientations_rad is None else np.nan_to_num(np.asarray(orientations_rad, float).reshape(n))
        asp = None if aspects is None else np.asarray(aspects, float).reshape(n)
        p = self.pixel_um
        centre = self.grid.to_px(pos)
        travel = vel * self.exposure_s / p  # px over the exposure
        img = np.ones(self.grid.shape, np.float32)
        luts = self.luts
        for i in range(n):
            cell = kinds[i] == "cell"
            aspect = (self.cell_aspect if asp is None else float(asp[i])) if cell else 1.0
            steps = max(1, min(32, int(math.ceil(math.hypot(*travel[i]) / 0.25))))
            _stamp(img, centre[i, 0], centre[i, 1], rad[i] / p, luts[kinds[i]], aspect, math.cos(ori[i]),
                   math.sin(ori[i]), travel[i, 0], travel[i, 1], steps)
        if self.defocus_um > 0:
            import cv2

            img = cv2.GaussianBlur(img, (0, 0), self.defocus_um / p, borderType=cv2.BORDER_REPLICATE)
        return img

    def render(self, positions_um, radii_um, kinds, rng: np.random.Generator, velocities_um_s=None,
               orientations_rad=None, aspects=None) -> np.ndarray:
        """One frame of the scene, exposed around the given positions.

        Parameters
        ----------
        positions_um, radii_um
            True centres ``(N, 2)`` (mid-exposure) and radii ``(N,)``, µm.
        kinds
            ``N`` of ``"bead"`` / ``"cell"`` (:attr:`cellgrip.sim.Simulator.kinds`).
        rng
            Random generator; the frame's noise takes one draw of it (two with Poisson noise).
        velocities_um_s
            Optional ``(N, 2)`` velocities, µm/s, for motion blur over ``exposure_s``.
        orientations_rad
            Optional ``(N,)`` orientation of each cell's long axis, rad (with ``cell_aspect`` > 1).
        aspects
            Optional ``(N,)`` long over short axis of each cell instead of ``cell_aspect`` (each
            drawn as an ellipse of the area of a disc of its radius).

        Returns
        -------
        numpy.ndarray
            ``(height_px, width_px)``, ``uint8`` for 8 bits, else ``uint16``, DN.
        """
        mean_e = self.illumination_e * self.transmission(positions_um, radii_um, kinds, velocities_um_s, orientations_rad,
                                                         aspects)
        out = np.empty(self.grid.shape, np.uint8 if self.bit_depth == 8 else np.uint16)
        gain = self.max_dn / self.full_well_e
        if self.shot_noise == "poisson":
            mean_e = rng.poisson(mean_e).astype(np.float32)
        seed = int(rng.integers(0, 2 ** 63 - 1))
        _expose(mean_e.reshape(-1), out.reshape(-1), self.shot_noise == "normal", float(self.read_noise_e), gain,
                float(self.max_dn), seed)
        return out


@njit(cache=True)
def _stamp(img, cx, cy, a_px, lut, aspect, c, s, tx, ty, steps):
    """Multiply ``img`` by one particle's transmission in its patch.

    ``(cx, cy)`` is the mid-exposure centre (col, row) px, ``a_px`` the radius px, ``lut`` the
    radial table over ``[0, RHO_MAX]``; an ellipse of long/short axis ``aspect`` (area kept) with
    its long axis along ``(c, s)``; motion blur averages ``steps`` positions along ``(tx, ty)`` px.
    """
    h, w = img.shape
    n_lut = lut.shape[0]
    scale = (n_lut - 1) / RHO_MAX
    ext = RHO_MAX * a_px * math.sqrt(aspect) + 0.5 * (abs(tx) + abs(ty)) + 1.0
    r0 = max(0, int(math.floor(cy - ext)))
    r1 = min(h - 1, int(math.ceil(cy + ext)))
    c0 = max(0, int(math.floor(cx - ext)))
    c1 = min(w - 1, int(math.ceil(cx + ext)))
    sa = math.sqrt(aspect)
    inv_long = 1.0 / (a_px * sa)
    inv_short = sa / a_px
    inv_steps = 1.0 / steps
    for r in range(r0, r1 + 1):
        for q in range(c0, c1 + 1):
            acc = 0.0
            for k in range(steps):
                f = (k + 0.5) * inv_steps - 0.5 if steps > 1 else 0.0
                dx = q - (cx + f * tx)
                dy = r - (cy + f * ty)
                u = (dx * c + dy * s) * inv_long
                v = (-dx * s + dy * c) * inv_short
                x = math.sqrt(u * u + v * v) * scale
                if x >= n_lut - 1:
                    acc += 1.0
                else:
                    i = int(x)
                    t = x - i
                    acc += lut[i] + t * (lut[i + 1] - lut[i])
            img[r, q] *= acc * inv_steps


@njit(cache=True)
def _splitmix(z):
    z = (z + np.uint64(0x9E3779B97F4A7C15))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _expose(mean_e, out, shot, read_e, gain, max_dn, seed):
    """Noise, gain, rounding and clipping of every pixel: ``out = clip(round(gain · e))``.

    ``e = mean + sqrt(mean · shot + read²) · z`` with ``z`` a standard normal deviate approximated
    by the sum of four 16-bit uniforms of one splitmix64 output of ``seed + i`` (Irwin–Hall,
    variance matched, |z| ≤ 3.46).
    """
    read2 = read_e * read_e
    base = np.uint64(seed)
    norm = math.sqrt(3.0) / 65535.0  # four U(0, 1) sum: mean 2, variance 1/3
    for i in range(mean_e.shape[0]):
        m = mean_e[i]
        var = (m if shot else 0.0) + read2
        e = m
        if var > 0.0:
            z = _splitmix(base + np.uint64(i))
            u = ((z & np.uint64(0xFFFF)) + ((z >> np.uint64(16)) & np.uint64(0xFFFF))
                 + ((z >> np.uint64(32)) & np.uint64(0xFFFF)) + (z >> np.uint64(48)))
            e = m + math.sqrt(var) * (float(u) - 2.0 * 65535.0) * norm
        dn = math.floor(e * gain + 0.5)
        out[i] = 0 if dn < 0.0 else (max_dn if dn > max_dn else dn)
