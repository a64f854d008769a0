"""Light of a focused trap inside a cell: the two exposure quantities the rig books.

A trap is the ray cone of the objective's aperture converging on the focus and diverging past
it, the model of the trap forces (:func:`cellgrip.physics._compute_ray_optics_table`): rays at
polar angles ``0 ≤ α ≤ α_max`` (``sin α_max = NA / n_medium``, 70° at NA 1.25 in water) and all
azimuths, a uniformly filled aplanatic pupil carrying the power ``dP ∝ sin α cos α dα dφ``,
sampled on the same midpoint grid (:data:`RAY_SAMPLING`). The cell is a sphere of radius ``a``
centred in the focal plane at lateral offset ``s`` from the focus. Each ray is a straight line
through the focus: refraction at the cell (index contrast 1.04) is neglected, and a bead
trapped at the focus does not bend the rays (they cross its surface at normal incidence).

Two quantities, per watt of the trap at the sample:

* :func:`mean_intensity_per_w` — the volume-mean intensity in the cell, 1/µm²:
  ``Σ_rays P_ray · L_ray / V_cell`` with ``L`` the chord of the ray's line through the sphere.
  Times the power and integrated over time it is the energy of the light that crossed the cell
  per unit area, J/µm² (the linear-absorption dose: heating, one-photon photochemistry). A focus
  at the cell's centre gives every ray the chord ``2a``: ``1.5/(πa²)``; a focus farther than
  ``a / cos α_max`` from the centre gives 0 (the cone misses the sphere).
* :func:`peak_intensity_per_w` — the largest intensity at any point of the cell, 1/µm²
  (non-linear damage). The cone's intensity at distance ``r`` from the focus along a ray of
  angle α is ``cos α / (π sin²α_max · r²)`` per W (the aperture weighting per solid angle),
  largest where the ray enters the sphere; it is capped by the diffraction-limited focal peak,
  the Airy peak of the uniformly filled pupil ``π·NA²/λ²`` per W (half the peak ``2/(πw0²)`` of
  a Gaussian beam of waist ``w0 = λ/(π·NA)``), which is the value whenever the focus lies in
  the cell.

Who uses which: the episode record's ``exposure_dose_j_um2`` (:class:`~cellgrip.hardware.SimulatedRig`'s
books), ``cellgrip select``'s lowest-dose rule and ``--max-dose`` budget and the direct-trapping
comparison of ``studies/selection/direct.py`` are the mean-intensity dose; the record's
``peak_intensity_w_um2`` is the peak, which no tool optimises. The MPC's ``mode="min_dose"``
minimises the laser energy ``Σ P·Δt`` (:mod:`cellgrip.control.mpc`), proportional to the dose
while the cell keeps its place in the formation (every bead trap at the same distance).

:func:`dose_table` tabulates both against ``s`` for one (radius, aperture, focal peak), in
memory and on disk (:mod:`cellgrip.table_cache`); :class:`cellgrip.physics.PhysicalParams`
interpolates it (:meth:`~cellgrip.physics.PhysicalParams.mean_intensity_per_w`,
:meth:`~cellgrip.physics.PhysicalParams.peak_intensity_per_w`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .table_cache import cached_arrays

RAY_SAMPLING = (120, 96)
"""Midpoint nodes in the polar angle α and the azimuth φ of the aperture: those of the trap-force
table (:func:`cellgrip.physics._compute_ray_optics_table`)."""

DOSE_TABLE_POINTS = 801
"""Lateral offsets of the dose table, uniform over ``0 ≤ s ≤`` :data:`DOSE_TABLE_REACH` ``· a / cos α_max``."""

DOSE_TABLE_REACH = 1.02
"""The table ends just past the offset ``a / cos α_max`` beyond which the cone misses the cell."""

PEAK_ANGLES = 2001
"""Polar angles over which :func:`peak_intensity_per_w` searches the brightest entry point."""


def aperture_rays(sin_alpha_max: float, n_alpha: int = RAY_SAMPLING[0], n_phi: int = RAY_SAMPLING[1]):
    """Unit directions and power weights of the sampled aperture.

    Parameters
    ----------
    sin_alpha_max
        ``NA / n_medium`` of the objective, in (0, 1).
    n_alpha, n_phi
        Midpoint nodes in α over ``[0, α_max]`` and in φ over ``[0, 2π)``.

    Returns
    -------
    directions : ndarray, shape (n_alpha·n_phi, 3)
        Unit vectors ``(sin α cos φ, sin α sin φ, cos α)``.
    weights : ndarray, shape (n_alpha·n_phi,)
        Share of the beam's power of each ray, ``∝ sin α cos α`` (uniformly filled aplanatic
        pupil), summing to 1.
    """
    alpha_max = math.asin(sin_alpha_max)
    alpha = (np.arange(n_alpha) + 0.5) * alpha_max / n_alpha
    phi = (np.arange(n_phi) + 0.5) * 2.0 * math.pi / n_phi
    al, ph = np.meshgrid(alpha, phi, indexing="ij")
    w = np.sin(al) * np.cos(al)
    w = w / w.sum()
    d = np.stack([np.sin(al) * np.cos(ph), np.sin(al) * np.sin(ph), np.cos(al)], axis=-1)
    return d.reshape(-1, 3), w.ravel()


def chord_lengths_um(directions, centre_um, radius_um: float) -> np.ndarray:
    """Chords of lines through the origin (the focus) across a sphere, µm.

    Parameters
    ----------
    directions : array_like, shape (..., 3)
        Unit directions of the lines.
    centre_um : array_like, shape (3,)
        Centre of the sphere, µm.
    radius_um
        Its radius, µm.

    Returns
    -------
    ndarray, shape (...)
        ``2·sqrt(a² − b²)`` with ``b`` the distance of the centre from the line; 0 for a miss.
    """
    d = np.asarray(directions, float)
    c = np.asarray(centre_um, float)
    along = d @ c
    b2 = c @ c - along * along
    return 2.0 * np.sqrt(np.maximum(radius_um * radius_um - b2, 0.0))


def mean_intensity_per_w(offsets_um, radius_um: float, sin_alpha_max: float,
                         n_alpha: int = RAY_SAMPLING[0], n_phi: int = RAY_SAMPLING[1]) -> np.ndarray:
    """Volume-mean intensity of the ray cone inside a sphere, per watt at the sample, 1/µm².

    ``Σ_rays w · L / V`` with the chords ``L`` (:func:`chord_lengths_um`) of the sampled
    aperture (:func:`aperture_rays`) across the sphere of radius ``radius_um`` centred in the focal
    plane at lateral distances ``offsets_um`` (µm, any shape) from the focus.
    """
    s = np.abs(np.asarray(offsets_um, float))
    d, w = aperture_rays(sin_alpha_max, n_alpha, n_phi)
    dx2 = d[:, 0] * d[:, 0]
    a2 = radius_um * radius_um
    volume = 4.0 / 3.0 * math.pi * radius_um**3
    flat = s.ravel()
    out = np.empty(flat.shape)
    for lo in range(0, flat.size, 64):  # (offsets × rays) chunks of ~0.7 M values
        sk = flat[lo:lo + 64, None]
        # line through the focus along d, sphere centre (s, 0, 0): b² = s²·(1 − dx²)
        chords = 2.0 * np.sqrt(np.maximum(a2 - sk * sk * (1.0 - dx2), 0.0))
        out[lo:lo + 64] = chords @ w / volume
    return out.reshape(s.shape)


def focal_peak_per_w(numerical_aperture: float, wavelength_um: float) -> float:
    """Diffraction-limited peak intensity at the focus per watt, 1/µm²: the Airy peak ``π·NA²/λ²``
    of a uniformly filled pupil (λ in vacuum; 17.3 per W at NA 1.25, 532 nm)."""
    return math.pi * numerical_aperture**2 / wavelength_um**2


def cone_intensity_per_w(points_um, sin_alpha_max: float, focal_peak: float) -> np.ndarray:
    """Intensity of the ray cone at points, per watt at the sample, 1/µm².

    ``min(cos α / (π sin²α_max · r²), focal_peak)`` inside the converging and the diverging cone
    (``α ≤ α_max`` from the axis, ``r`` the distance from the focus at the origin), 0 outside.

    Parameters
    ----------
    points_um : array_like, shape (..., 3)
        Points, µm, the focus at the origin and the optical axis along z.
    sin_alpha_max
        ``NA / n_medium``.
    focal_peak
        The cap at the focus, 1/µm² per W (:func:`focal_peak_per_w`).
    """
    p = np.asarray(points_um, float)
    r2 = np.sum(p * p, axis=-1)
    r = np.sqrt(r2)
    cos_a = np.divide(np.abs(p[..., 2]), r, out=np.ones_like(r), where=r > 0)
    inside = cos_a >= math.sqrt(1.0 - sin_alpha_max**2)
    with np.errstate(divide="ignore"):
        ray = cos_a / (math.pi * sin_alpha_max**2 * r2)
    return np.where(inside, np.minimum(ray, focal_peak), 0.0)


def peak_intensity_per_w(offsets_um, radius_um: float, sin_alpha_max: float, focal_peak: float,
                         n_angles: int = PEAK_ANGLES) -> np.ndarray:
    """Largest intensity of the ray cone at any point of a sphere, per watt at the sample, 1/µm².

    Along a ray the intensity ``cos α / (π sin²α_max · r²)`` is largest where the ray enters the
    sphere, at ``r = s·sin α − sqrt(a² − s²·cos²α)`` for the ray tilted towards the sphere's
    centre (the azimuth that brings a ray of given tilt nearest); the largest over
    ``α ∈ [acos(a/s), α_max]`` (``n_angles`` nodes, ends included), capped by ``focal_peak``,
    which is also the value when the focus is in the sphere (``s ≤ a``); 0 when the cone misses
    it (``s·cos α_max ≥ a``).

    Parameters
    ----------
    offsets_um
        Lateral distances of the sphere's centre from the focus, µm (any shape).
    radius_um
        Sphere radius, µm.
    sin_alpha_max
        ``NA / n_medium``.
    focal_peak
        Diffraction-limited focal peak per watt, 1/µm² (:func:`focal_peak_per_w`).
    n_angles
        Polar angles searched.
    """
    s = np.abs(np.asarray(offsets_um, float))
    a = float(radius_um)
    alpha_max = math.asin(sin_alpha_max)
    out = np.zeros(s.shape)
    flat_s, flat_out = s.ravel(), out.reshape(-1)
    flat_out[flat_s <= a] = focal_peak
    t = np.linspace(0.0, 1.0, n_angles)
    for i in np.flatnonzero((flat_s > a) & (flat_s * math.cos(alpha_max) < a)):
        si = flat_s[i]
        alpha = math.acos(a / si) + t * (alpha_max - math.acos(a / si))
        entry = si * np.sin(alpha) - np.sqrt(np.maximum(a * a - (si * np.cos(alpha)) ** 2, 0.0))
        with np.errstate(divide="ignore"):
            ray = np.cos(alpha) / (math.pi * sin_alpha_max**2 * entry * entry)
        flat_out[i] = min(float(ray.max()), focal_peak)
    return out


@lru_cache(maxsize=16)
def dose_table(radius_um: float, sin_alpha_max: float, focal_peak: float):
    """Mean and peak intensity per watt against the lateral offset, kept in memory and on disk.

    Parameters
    ----------
    radius_um
        Cell radius, µm.
    sin_alpha_max
        ``NA / n_medium``.
    focal_peak
        Diffraction-limited focal peak per watt, 1/µm².

    Returns
    -------
    offsets_um : ndarray, shape (M,)
        :data:`DOSE_TABLE_POINTS` offsets from 0 to :data:`DOSE_TABLE_REACH` ``· a / cos α_max``, µm.
    mean : ndarray, shape (M,)
        :func:`mean_intensity_per_w` at each, 1/µm².
    peak : ndarray, shape (M,)
        :func:`peak_intensity_per_w` at each, 1/µm².
    """
    params = (radius_um, sin_alpha_max, focal_peak, RAY_SAMPLING, DOSE_TABLE_POINTS, DOSE_TABLE_REACH, PEAK_ANGLES)
    return cached_arrays("dose", params, lambda: _compute_dose_table(radius_um, sin_alpha_max, focal_peak),
                         code=(_compute_dose_table, aperture_rays, mean_intensity_per_w, peak_intensity_per_w))


def _compute_dose_table(radius_um: float, sin_alpha_max: float, focal_peak: float):
    """:func:`dose_table` without the caches."""
    reach = DOSE_TABLE_REACH * radius_um / math.sqrt(1.0 - sin_alpha_max**2)
    offsets = np.linspace(0.0, reach, DOSE_TABLE_POINTS)
    return (offsets, mean_intensity_per_w(offsets, radius_um, sin_alpha_max),
            peak_intensity_per_w(offsets, radius_um, sin_alpha_max, focal_peak))


__all__ = ["DOSE_TABLE_POINTS", "RAY_SAMPLING", "aperture_rays", "chord_lengths_um", "cone_intensity_per_w",
           "dose_table", "focal_peak_per_w", "mean_intensity_per_w", "peak_intensity_per_w"]
