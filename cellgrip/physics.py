"""Physical parameters and models of the trapped-bead world (see ``docs/physics.md``).

This module holds :class:`PhysicalParams` — every physical value the simulator uses, each a
documented default with its source — and the models built on them:

* drag with the wall correction (Faxén far from the wall, Goldman–Cox–Brenner near contact);
* the lateral trap force profile of one focused beam on a sphere, from ray optics (Ashkin 1992):
  it is linear near the focus, peaks near ``x ≈ a`` and falls off to about 1 % of its peak at
  two radii, and it acts on every dielectric sphere under the beam (weaker on a cell, whose index
  contrast is smaller);
* the power split of a holographic tweezers: per-trap power at the sample
  ``η_sample · η_hologram(n) · P / n``, with ``η_hologram`` computed from the trap pattern's
  spot hologram (:mod:`cellgrip.holography`, values in :data:`cellgrip.holography.TABLE`);
* the light of a trap inside a cell (mean and peak intensity, :mod:`cellgrip.dose`) behind the
  exposure books;
* :func:`min_power_w`, a smooth quasi-static laser-power law ``P(v, n)`` for planners.

It holds no dynamics (that is :mod:`cellgrip.sim`) and no rig limits (:mod:`cellgrip.hardware`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import ClassVar

import numpy as np

from .errors import OptionError
from . import dose as _dose
from . import surface as _surface
from .options import Settings, option
from .table_cache import cached_arrays
from .units import kt_pn_um

SPEED_OF_LIGHT_UM_S = 2.99792458e14
"""Speed of light in vacuum, µm/s."""

W_TO_PN_UM_S = 1e18
"""1 W = 1 J/s = 1e18 pN·µm/s."""

# -------------------------------------------------------------------------------------------
# wall correction
# -------------------------------------------------------------------------------------------


def faxen_factor(radius_um: float, gap_um: float) -> float:
    """Faxén factor γ∥/γ for motion parallel to a plane wall.

    ``1 / [1 − (9/16)(a/h) + (1/8)(a/h)³ − (45/256)(a/h)⁴ − (1/16)(a/h)⁵]`` with ``h = a + gap``
    the centre height (Faucheux & Libchaber 1994 form). Valid to about one radius from the wall;
    1.71 / 1.39 / 1.23 at surface gaps 1 / 2.5 / 5 µm for ``a = 2.5 µm``.

    Parameters
    ----------
    radius_um
        Sphere radius ``a``, µm (> 0).
    gap_um
        Surface gap between sphere and wall, µm (≥ 0).
    """
    s = radius_um / (radius_um + gap_um)
    return 1.0 / (1.0 - 9.0 / 16.0 * s + s**3 / 8.0 - 45.0 / 256.0 * s**4 - s**5 / 16.0)


def wall_drag_factor(radius_um: float, gap_um: float) -> float:
    """γ∥/γ for any gap: the larger of Faxén and the Goldman–Cox–Brenner lubrication limit.

    Near contact (gap δ ≪ a) the parallel drag grows like ``−(8/15)·ln(δ/a) + 0.9588``
    (Goldman, Cox & Brenner 1967). The two expressions cross at δ ≈ 0.035·a, so their maximum is
    continuous: Faxén above about 90 nm for a 2.5 µm sphere (2.70 at the 104 nm the resting cell
    hovers at), lubrication below it (4.15 at a 6.3 nm gap).

    Parameters
    ----------
    radius_um
        Sphere radius, µm (> 0).
    gap_um
        Surface gap, µm (> 0).
    """
    if gap_um <= 0:
        raise ValueError(f"gap_um must be > 0 µm (the lubrication drag diverges at contact); got {gap_um!r}")
    gcb = -8.0 / 15.0 * math.log(gap_um / radius_um) + 0.9588
    return max(faxen_factor(radius_um, gap_um), gcb)


# -------------------------------------------------------------------------------------------
# ray optics (Ashkin, Biophys. J. 61, 569 (1992))
# -------------------------------------------------------------------------------------------

PAPER_TABLE2_SPEEDS_UM_S = (7.0, 8.5, 10.0)
"""Transport speeds of the paper's Table II, µm/s."""

PAPER_TABLE2_MIN_POWER_W = {
    "G2": (0.2, 0.3, 0.5),
    "G3": (0.4, 0.5, 0.8),
    "G4": (0.6, 0.8, 1.0),
    "G6": (1.0, 1.5, 2.0),
}
"""Table II of the paper: minimum total laser power (W) per formation at each speed."""

RAY_TABLE_MAX_U = 3.5
"""The lateral trap-force table covers offsets ``0 ≤ x/a ≤ RAY_TABLE_MAX_U`` (zero beyond)."""

RAY_TABLE_POINTS = 351
"""Points of the tabulated force profile (uniform in ``x/a``)."""


def _fresnel(cos_i, cos_t, m):
    rs = (cos_i - m * cos_t) / (cos_i + m * cos_t)
    rp = (m * cos_i - cos_t) / (m * cos_i + cos_t)
    return rs * rs, rp * rp


def _ray_efficiencies(sin_i: np.ndarray, m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ashkin's scattering and gradient efficiencies ``(Q_s, Q_g)`` of rays hitting a sphere of
    relative index ``m`` at incidence ``sin θ = sin_i``, averaged over s and p polarisation
    (circular light), summed over all internal reflections."""
    cos_i = np.sqrt(1.0 - sin_i**2)
    sin_t = sin_i / m
    cos_t = np.sqrt(1.0 - sin_t**2)
    th, r = np.arcsin(sin_i), np.arcsin(sin_t)
    qs_tot = np.zeros_like(sin_i)
    qg_tot = np.zeros_like(sin_i)
    for R in _fresnel(cos_i, cos_t, m):
        T = 1.0 - R
        den = 1.0 + R * R + 2.0 * R * np.cos(2.0 * r)
        qs = 1.0 + R * np.cos(2.0 * th) - T * T * (np.cos(2.0 * th - 2.0 * r) + R * np.cos(2.0 * th)) / den
        qg = R * np.sin(2.0 * th) - T * T * (np.sin(2.0 * th - 2.0 * r) + R * np.sin(2.0 * th)) / den
        qs_tot += 0.5 * qs
        qg_tot += 0.5 * qg
    return qs_tot, qg_tot


def _ray_force(focus, d, w, m: float) -> np.ndarray:
    """Force efficiency vector on a unit sphere at the origin from the rays ``d`` (unit, power
    shares ``w``) through the point ``focus``: ``Σ w·(Q_s d̂ − Q_g q̂)``, ``q̂`` the unit vector
    from the centre to each ray's closest point (Ashkin's ``Q_g < 0`` pulls towards the ray)."""
    fd = d @ focus
    q = focus[None, :] - fd[:, None] * d
    b = np.sqrt(np.einsum("ij,ij->i", q, q))
    hit = b < 1.0
    if not hit.any():
        return np.zeros(3)
    qs, qg = _ray_efficiencies(b[hit], m)
    with np.errstate(invalid="ignore", divide="ignore"):
        qhat = np.where(b[hit, None] > 0, q[hit] / b[hit, None], 0.0)
    return np.sum(w[hit, None] * (qs[:, None] * d[hit] - qg[:, None] * qhat), axis=0)


@lru_cache(maxsize=16)
def _ray_optics_table(relative_index: float, sin_alpha_max: float, n_alpha: int = 120, n_phi: int = 96):
    """:func:`_compute_ray_optics_table`, kept in memory and on disk (:mod:`cellgrip.table_cache`:
    seconds of numpy per process otherwise)."""
    params = (relative_index, sin_alpha_max, n_alpha, n_phi, RAY_TABLE_MAX_U, RAY_TABLE_POINTS)
    return cached_arrays("ray-optics", params,
                         lambda: _compute_ray_optics_table(relative_index, sin_alpha_max, n_alpha, n_phi),
                         code=(_compute_ray_optics_table, _ray_force, _ray_efficiencies, _fresnel,
                               _dose.aperture_rays))


def _compute_ray_optics_table(relative_index: float, sin_alpha_max: float, n_alpha: int = 120, n_phi: int = 96):
    """Dimensionless lateral force Q(u), u = x/a, of a focused beam on a sphere (ray optics).

    The beam is a cone of rays converging on the focus in the sphere's equatorial plane, the
    focus displaced laterally by ``x`` from the centre. The pupil is filled uniformly (aplanatic
    objective: ray weight ∝ sin α cos α). Each ray gives Ashkin's scattering and gradient
    efficiencies (:func:`_ray_efficiencies`). Q is the restoring lateral force in units of
    ``n_medium · P / c`` (positive pulls the sphere back to the focus); P is the whole beam,
    including rays that miss.
    """
    u = np.linspace(0.0, RAY_TABLE_MAX_U, RAY_TABLE_POINTS)
    q = np.array([ray_force_3d(uk, 0.0, relative_index, sin_alpha_max, n_alpha, n_phi)[0] for uk in u])
    q[0] = 0.0
    return u, q


def ray_force_3d(offset_x: float, offset_z: float, relative_index: float, sin_alpha_max: float,
                 n_alpha: int = 120, n_phi: int = 96) -> tuple[float, float]:
    """Restoring force efficiencies ``(Q_x, Q_z)`` of a focused beam on a sphere displaced from
    the focus by ``(x, z) = (offset_x, offset_z)`` radii (``z`` along the beam, downstream > 0).

    Same rays and efficiencies as the lateral table (:func:`_compute_ray_optics_table`, which is
    this at ``z = 0``). ``Q_x > 0`` pulls the sphere back towards the beam axis; ``Q_z > 0``
    pulls it back upstream (towards the focal plane), ``< 0`` pushes it downstream (the
    scattering force wins). In units of ``n_medium · P / c``.
    """
    d, w = _dose.aperture_rays(sin_alpha_max, n_alpha, n_phi)  # midpoint rule in alpha and phi
    # sphere of unit radius at the origin; focus at (-x, 0, -z): the sphere sits at (+x, 0, +z)
    f = _ray_force(np.array([-float(offset_x), 0.0, -float(offset_z)]), d, w, relative_index)
    return float(-f[0]), float(-f[2])


# -------------------------------------------------------------------------------------------
# parameters
# -------------------------------------------------------------------------------------------

HOLOGRAM_MODELS = ("computed", "per_spot_loss")


@dataclass(frozen=True)
class PhysicalParams(Settings):
    """Every physical value of the simulator, with its source (``docs/physics.md``).

    Units: µm, s, pN, W unless a name says otherwise. Edit with :func:`dataclasses.replace`.

    Attributes
    ----------
    temperature_k
        Temperature, K. 293.15 (20 °C, the viscosity below).
    viscosity_pa_s
        Water viscosity, Pa·s. 1.002e-3 at 20 °C (standard tables; 0.8949e-3 at 25 °C).
    bead_radius_um
        Silica gripper/obstacle bead radius, µm. 2.5 (5.0 µm diameter, the paper).
    cell_radius_um
        Cell radius, µm. 2.5 (the paper takes the cell as a 5 µm sphere; yeast is 2–3 µm).
    bead_index, cell_index, medium_index
        Refractive indices: colloidal silica 1.45 (vendor data for silica microspheres: 1.42–1.45;
        the paper's 1.46 is fused silica; the dense 2000 kg/m³ beads are at the upper end),
        yeast ≈ 1.38 (BioNumbers), water 1.33. With 1.45 the peak lateral efficiency of the
        trap (:meth:`peak_q`) is Q = 0.268 at NA 1.25 (0.279 with 1.46, 0.228 with 1.42).
    bead_density_kg_m3, cell_density_kg_m3, medium_density_kg_m3
        2000 (the paper), 1100 (yeast, bionumbers), 998 (water). Only used for the buoyant
        weight (:meth:`buoyant_weight_pn`), which sets how high a resting bead or cell hovers.
    bead_gap_um
        Surface gap between a bead and the coverslip, µm. 1.0: the traps hold the beads just
        clear of the glass (Faxén factor 1.71). Obstacle beads use the same gap (simplification:
        one focal plane).
    cell_gap_um
        Surface gap of the cell above the coverslip, µm. ``None`` (default): its most probable
        height over the glass, where the double-layer repulsion balances its buoyant weight
        (:mod:`cellgrip.surface`, :meth:`resting_gap_um`): 104 nm with the defaults below,
        drag factor 2.7 (Goldman–Cox–Brenner). A number sets a measured gap.
    ionic_strength_mm
        Ionic strength of the medium (1:1 salt), mM. 1.0: an assumption (the paper does not
        name its medium), chosen so that a 5 µm silica bead hovers at 89 nm, inside the
        50–200 nm that total internal reflection microscopy measures for colloids over glass
        in dilute buffers (Prieve 1999). Physiological saline (≈ 150 mM) gives ≈ 10 nm, where
        van der Waals forces (not modelled) matter: set the gaps directly there.
    medium_permittivity
        Relative permittivity of the medium. 80.1 (water at 20 °C, standard tables).
    bead_zeta_mv, glass_zeta_mv, cell_zeta_mv
        Surface (zeta) potentials, mV. Silica beads and the glass coverslip −60 (silica and
        glass at pH ≈ 7 in mM salt: −50 to −80 mV, Kirby & Hasselbrink, Electrophoresis 25,
        187 (2004)); the cell −25 (an assumption within the −10 to −40 mV of electrophoretic
        measurements of yeast cells).
    capture_range_scale
        Scale ``s`` of the offset axis of the lateral force profile: ``Q_s(u) = Q(u/s)``, the same
        peak force at ``s`` times the ray-optics offset (a capture range ``s`` times as wide,
        stiffness ``1/s`` times). 1.0 (ray optics; in 3D ray optics a laterally pulled bead also
        stays axially trapped up to ≈ 0.95 a, docs/table2.md). Values < 1 stand for an axial
        escape earlier than ray optics predicts; the Table II ablation tries them.
    numerical_aperture
        Effective NA of the trapping beam in water. 1.25 (docs/physics.md; a 1.4 NA oil objective
        focusing into water). Sets the ray cone of the trap forces and of the exposure books.
    wavelength_um
        Trapping laser vacuum wavelength, µm. 0.532 (Nd:YAG, the paper). Sets the
        diffraction-limited focal peak of the peak-intensity book (:meth:`focal_peak_intensity_per_w`).
    resting_bead_gap_um
        Surface gap of a free (untrapped) silica bead resting on the coverslip, µm. ``None``
        (default): its most probable height over the glass (as ``cell_gap_um``): 89 nm, drag
        factor 2.75. The gripped object of the paper's Table II is such a bead. Its
        gravitational height kT/(Δρ·V·g), 6.3 nm (:meth:`gravitational_height_um`), is what it
        would be without the double layer.
    sample_efficiency
        η_sample: fraction of the laser power that reaches the sample (SLM, relay optics,
        objective transmission and overfilling). Not found in any source (docs/physics.md):
        **calibrated**, 0.0374, the one global constant of the least-squares (log power) fit of
        the default simulated Table II (bead object, beads at its height, computed hologram) to
        the paper's 12 entries (``studies/figures/table2.py``, ``docs/table2.md``).
    hologram
        How ``η_hologram`` is found: ``"computed"`` (default: the weakest-spot efficiency of
        the pattern's WGS spot hologram on a 512² SLM, :data:`cellgrip.holography.TABLE`) or
        ``"per_spot_loss"`` (the fitted law ``hologram_efficiency_1 / (1 + β·(n − 1))``).
    hologram_efficiency_1
        Diffraction efficiency of a one-spot hologram into its spot for ``"per_spot_loss"``.
        1.0 (losses of the first order are lumped into ``sample_efficiency``).
    hologram_loss_per_spot
        β of the ``"per_spot_loss"`` law, a second calibrated constant: 0.345, the fit of the
        cell-transport Table II (docs/physics.md finds no physical cause for a loss that steep).
        Unused with ``hologram="computed"``.
    contact_stiffness_pn_um
        Harmonic overlap stiffness of the soft contact between discs and with walls, pN/µm.
        100 (the low end of 100–500, docs/physics.md): overlap 0.02 µm at a 2 pN push.
    max_trap_power_w
        Largest per-trap power at the sample the default time step must resolve, W. 0.05
        (k ≈ 10 pN/µm on a bead; the default Table II needs up to 46 mW, for G3 at 10 µm/s).
    dt_s
        Time step, s. ``None``: by the rules of docs/physics.md (:meth:`default_dt_s`).
    camera_noise_um
        Default rms position noise of a detection, µm. 0.02 (10–50 nm with sub-pixel
        tracking at ≈ 107 nm/px; docs/physics.md).
    """

    component: ClassVar[str] = "physics"

    temperature_k: float = option(293.15, "temperature, K: 20 °C, the temperature of the viscosity below", gt=0)
    viscosity_pa_s: float = option(1.002e-3,
        "viscosity of the medium, Pa·s: water at 20 °C, standard tables (0.8949e-3 at 25 °C)", gt=0)
    bead_radius_um: float = option(2.5, "silica bead radius, µm: beads of 5.0 µm diameter (the paper)", gt=0)
    cell_radius_um: float = option(2.5,
        "cell radius, µm: the paper treats the cell as a 5 µm sphere (yeast: 4–6 µm across)", gt=0)
    bead_index: float = option(1.45,
        "refractive index of the beads: colloidal silica, 1.42–1.45 in vendor data (1.46 is fused silica); must "
        "exceed medium_index", gt=0)
    cell_index: float = option(1.38,
        "refractive index of the cell: yeast (BioNumbers); must exceed medium_index", gt=0)
    medium_index: float = option(1.33, "refractive index of the medium: water", gt=0)
    bead_density_kg_m3: float = option(2000.0,
        "bead density, kg/m³: silica (the paper); its buoyant weight sets its height over the glass", gt=0)
    cell_density_kg_m3: float = option(1100.0,
        "cell density, kg/m³: yeast (BioNumbers); its buoyant weight sets its height over the glass", gt=0)
    medium_density_kg_m3: float = option(998.0, "medium density, kg/m³: water", gt=0)
    bead_gap_um: float = option(1.0,
        "surface gap of a trapped bead above the coverslip, µm: the traps hold beads just clear of the glass", gt=0)
    cell_gap_um: float | None = option(None,
        "surface gap of the cell above the coverslip, µm (none: its most probable height over the glass, where the "
        "double layer balances its buoyant weight)", kind=float, gt=0, none_ok=True)
    resting_bead_gap_um: float | None = option(None,
        "surface gap of a free bead resting on the coverslip, µm (none: its most probable height over the glass)",
        kind=float, gt=0, none_ok=True)
    ionic_strength_mm: float = option(1.0,
        "ionic strength of the medium, mM: an assumption (the paper names no medium) that puts a 5 µm silica bead "
        "at 89 nm, within the 50–200 nm TIRM measures over glass (Prieve 1999); ≈ 150 for saline", gt=0)
    medium_permittivity: float = option(80.1, "relative permittivity of the medium: water at 20 °C", gt=1)
    bead_zeta_mv: float = option(-60.0,
        "zeta potential of the silica beads, mV: silica at pH 7 in mM salt, −50 to −80 (Kirby & Hasselbrink 2004)")
    glass_zeta_mv: float = option(-60.0,
        "zeta potential of the coverslip, mV: glass at pH 7 in mM salt, −50 to −80 (Kirby & Hasselbrink 2004)")
    cell_zeta_mv: float = option(-25.0,
        "zeta potential of the cell, mV: an assumption within the −10 to −40 of yeast electrophoresis")
    capture_range_scale: float = option(1.0,
        "scale of the lateral trap-force profile's offset axis (1: ray optics; < 1 a narrower capture range with the "
        "same peak force, a mechanism of the Table II ablation)", gt=0, le=2)
    numerical_aperture: float = option(1.25,
        "effective NA of the trapping beam in water: a 1.4 NA oil objective focusing into water; the ray cone of "
        "the trap forces and of the exposure books; below medium_index", gt=0)
    wavelength_um: float = option(0.532,
        "trapping laser vacuum wavelength, µm: the paper's Nd:YAG laser; sets the focal peak of the peak-intensity "
        "book", gt=0)
    sample_efficiency: float = option(0.0374,
        "fraction of the laser power reaching the sample: calibrated, the one constant of the least-squares fit "
        "(log power) of the simulated Table II to the paper's 12 entries", gt=0, le=1)
    hologram: str = option("computed",
        "how the hologram efficiency is found: computed WGS spot holograms of each pattern, or the per_spot_loss "
        "law", choices=HOLOGRAM_MODELS)
    hologram_efficiency_1: float = option(1.0,
        "one-spot hologram efficiency of the per_spot_loss law (first-order losses are in sample_efficiency)", gt=0, le=1)
    hologram_loss_per_spot: float = option(0.345,
        "β of the per_spot_loss law η₁/(1 + β(n − 1)): calibrated on the cell-transport Table II", ge=0)
    contact_stiffness_pn_um: float = option(100.0,
        "soft-contact stiffness, pN/µm: the low end of the usual 100–500 (0.02 µm overlap at 2 pN)", gt=0)
    max_trap_power_w: float = option(0.05,
        "largest per-trap sample power the default time step resolves, W (≈ 10 pN/µm on a bead)", gt=0)
    dt_s: float | None = option(None,
        "time step, s (none: derived by the time-step rules)", kind=float, gt=0, le=1e-2, none_ok=True)
    camera_noise_um: float = option(0.02,
        "default rms detection noise, µm: sub-pixel tracking, 10–50 nm at ≈ 107 nm/px", ge=0)

    def check(self) -> None:
        if not self.numerical_aperture < self.medium_index:
            raise OptionError(
                f"physics: option numerical_aperture must be in (0, medium_index={self.medium_index:g}); "
                f"got {self.numerical_aperture!r}"
            )
        for name in ("bead_index", "cell_index"):
            if getattr(self, name) <= self.medium_index:
                raise OptionError(
                    f"physics: option {name} must exceed medium_index={self.medium_index:g} (a trap must attract "
                    f"the particle); got {getattr(self, name)!r}"
                )
        for kind, name in (("cell", "cell_gap_um"), ("bead", "resting_bead_gap_um")):
            if getattr(self, name) is not None:
                continue
            if self.buoyant_weight_pn(kind) <= 0:
                raise OptionError(f"physics: option {kind}_density_kg_m3 must exceed medium_density_kg_m3="
                                  f"{self.medium_density_kg_m3:g} for the {kind} to rest on the glass, or set {name}")
            try:
                self.resting_gap_um(kind)
            except ValueError as exc:
                raise OptionError(f"physics: option {name}: {exc}") from None

    # -- thermal ------------------------------------------------------------------------------
    @property
    def kt_pn_um(self) -> float:
        """Thermal energy kT, pN·µm (4.05e-3 at 293 K)."""
        return kt_pn_um(self.temperature_k)

    # -- drag ---------------------------------------------------------------------------------
    def stokes_drag_pn_s_um(self, radius_um: float) -> float:
        """Bulk Stokes drag 6πηa, pN·s/µm (0.0472 for a = 2.5 µm at 20 °C)."""
        # η in Pa·s = N·s/m² = 1e12 pN·s / 1e12 µm² = pN·s/µm²
        return 6.0 * math.pi * self.viscosity_pa_s * radius_um

    def drag_pn_s_um(self, radius_um: float | None = None, gap_um: float | None = None) -> float:
        """Drag coefficient for motion parallel to the coverslip, pN·s/µm.

        ``6πηa · γ∥/γ`` with :func:`wall_drag_factor` (Faxén; Goldman–Cox–Brenner near contact).

        Parameters
        ----------
        radius_um
            Sphere radius, µm; default :attr:`bead_radius_um`.
        gap_um
            Surface gap to the coverslip, µm; default :attr:`bead_gap_um`.
        """
        a = self.bead_radius_um if radius_um is None else float(radius_um)
        g = self.bead_gap_um if gap_um is None else float(gap_um)
        if a <= 0:
            raise ValueError(f"radius_um must be > 0; got {radius_um!r}")
        return self.stokes_drag_pn_s_um(a) * wall_drag_factor(a, g)

    def diffusion_um2_s(self, radius_um: float | None = None, gap_um: float | None = None) -> float:
        """In-plane diffusion coefficient kT/γ∥, µm²/s."""
        return self.kt_pn_um / self.drag_pn_s_um(radius_um, gap_um)

    def resting_gap_um(self, kind: str) -> float:
        """Surface gap of an untrapped object of ``kind`` on the coverslip, µm.

        ``cell_gap_um`` for a cell, ``resting_bead_gap_um`` for a bead; where that is ``None``,
        the most probable height of the object over the glass (:meth:`height_distribution`).
        """
        fixed = self.cell_gap_um if self._kind(kind) == "cell" else self.resting_bead_gap_um
        if fixed is not None:
            return float(fixed)
        key = ("resting_gap", kind)
        if key not in self._memo:
            self._memo[key] = _surface.most_probable_gap_um(*self._surface_terms(kind))
        return self._memo[key]

    def buoyant_weight_pn(self, kind: str = "cell") -> float:
        """Weight minus buoyancy of a bead or cell, pN (0.64 for a 5 µm silica bead, 0.066 for the cell)."""
        a, rho = (self.cell_radius_um, self.cell_density_kg_m3) if self._kind(kind) == "cell" else (
            self.bead_radius_um, self.bead_density_kg_m3)
        return 4.0 / 3.0 * math.pi * (a * 1e-6) ** 3 * (rho - self.medium_density_kg_m3) * 9.81 * 1e12

    def gravitational_height_um(self, kind: str = "cell") -> float:
        """kT / buoyant weight of a bead or cell, µm (6.3 nm for silica, 62 nm for the cell): the
        height scale of gravity alone, and the width of the height distribution's upper tail."""
        return self.kt_pn_um / self.buoyant_weight_pn(kind)

    def debye_length_um(self) -> float:
        """Debye length of the medium, µm (9.6 nm at 1 mM)."""
        return _surface.debye_length_um(self.ionic_strength_mm, self.temperature_k, self.medium_permittivity)

    def height_distribution(self, kind: str = "cell") -> tuple[np.ndarray, np.ndarray]:
        """Boltzmann distribution ``(h µm, p 1/µm)`` of the surface gap of an untrapped bead or cell
        over the glass: double-layer repulsion against buoyant weight (:mod:`cellgrip.surface`)."""
        return _surface.height_distribution(*self._surface_terms(kind), self.kt_pn_um)

    def _surface_terms(self, kind: str) -> tuple[float, float, float]:
        """``(B pN·µm, Debye length µm, buoyant weight pN)`` of a bead or cell over the glass."""
        a, zeta = (self.cell_radius_um, self.cell_zeta_mv) if self._kind(kind) == "cell" else (
            self.bead_radius_um, self.bead_zeta_mv)
        b = _surface.double_layer_prefactor_pn_um(a, zeta, self.glass_zeta_mv, self.temperature_k,
                                                  self.medium_permittivity)
        return b, self.debye_length_um(), self.buoyant_weight_pn(kind)

    @staticmethod
    def _kind(kind: str) -> str:
        if kind not in ("bead", "cell"):
            raise ValueError(f"kind must be 'bead' or 'cell'; got {kind!r}")
        return kind

    # -- trap force ---------------------------------------------------------------------------
    def relative_index(self, kind: str = "bead") -> float:
        """Index contrast m = n_particle / n_medium (1.098 silica, 1.038 yeast)."""
        return (self.cell_index if kind == "cell" else self.bead_index) / self.medium_index

    def force_per_w_pn(self) -> float:
        """Ideal force scale n_medium / c per watt at the sample, pN/W (4.44 pN per mW)."""
        return self.medium_index / SPEED_OF_LIGHT_UM_S * W_TO_PN_UM_S

    def trap_profile_table(self, kind: str = "bead") -> tuple[np.ndarray, np.ndarray]:
        """Tabulated lateral trap efficiency ``(u, Q(u))``, ``u = offset / radius``.

        The restoring force on a particle of radius a at offset x from a trap of power P at the
        sample is ``Q(x/a) · n_medium · P / c`` towards the focus. Ray optics is scale-free, so
        one table per index contrast serves every radius.
        """
        key = ("profile", self._kind(kind))
        if key not in self._memo:
            sin_max = self.numerical_aperture / self.medium_index
            u, q = _ray_optics_table(round(self.relative_index(kind), 12), round(sin_max, 12))
            self._memo[key] = (u * self.capture_range_scale, q) if self.capture_range_scale != 1.0 else (u, q)
        return self._memo[key]

    def trap_force_pn(self, offset_um, power_w: float, kind: str = "bead", radius_um: float | None = None):
        """Magnitude of the restoring lateral force of one trap, pN (towards the focus).

        Parameters
        ----------
        offset_um
            Distance(s) of the particle centre from the focus, µm.
        power_w
            Power of the trap at the sample, W.
        kind
            ``"bead"`` or ``"cell"`` (index contrast).
        radius_um
            Particle radius, µm; default that of ``kind``.
        """
        a = self._radius(kind, radius_um)
        u, q = self.trap_profile_table(kind)
        return np.interp(np.abs(np.asarray(offset_um, float)) / a, u, q, right=0.0) * self.force_per_w_pn() * power_w

    def peak_q(self, kind: str = "bead") -> float:
        """Largest lateral efficiency Q of the profile (0.2–0.3 for silica in water)."""
        return float(self.trap_profile_table(kind)[1].max())

    def peak_offset_um(self, kind: str = "bead", radius_um: float | None = None) -> float:
        """Offset at which the restoring force peaks, µm (≈ a)."""
        u, q = self.trap_profile_table(kind)
        return float(u[np.argmax(q)] * self._radius(kind, radius_um))

    def trap_max_force_pn(self, power_w: float, kind: str = "bead") -> float:
        """Peak lateral force of one trap of power ``power_w`` W at the sample, pN."""
        return self.peak_q(kind) * self.force_per_w_pn() * power_w

    def trap_stiffness_pn_um(self, power_w: float, kind: str = "bead", radius_um: float | None = None) -> float:
        """Linear stiffness near the focus of one trap of power ``power_w`` W at the sample, pN/µm.

        The slope of the force profile at the focus (from the first table points), for a bead by
        default.
        """
        a = self._radius(kind, radius_um)
        u, q = self.trap_profile_table(kind)
        # least-squares slope over the linear core u ≤ 0.1
        core = u <= 0.1
        slope = float(np.sum(u[core] * q[core]) / np.sum(u[core] ** 2))
        return slope / a * self.force_per_w_pn() * power_w

    def escape_speed_um_s(self, power_w: float, kind: str = "bead") -> float:
        """Speed above which a lone particle cannot follow a moving trap, µm/s: F_max / γ.

        Parameters
        ----------
        power_w
            Power of the trap at the sample, W.
        """
        a = self._radius(kind, None)
        gap = self.resting_gap_um("cell") if kind == "cell" else self.bead_gap_um
        return self.trap_max_force_pn(power_w, kind) / self.drag_pn_s_um(a, gap)

    def _radius(self, kind: str, radius_um: float | None) -> float:
        if radius_um is not None:
            return float(radius_um)
        return self.cell_radius_um if kind == "cell" else self.bead_radius_um

    # -- power split --------------------------------------------------------------------------
    def hologram_efficiency(self, n_traps: int, kind: str | None = None) -> float:
        """η_hologram: the share of the light an equal split of ``n_traps`` gives its weakest trap, × n.

        ``hologram="computed"``: the computed WGS value (:data:`cellgrip.holography.TABLE`) of the
        formation ``kind`` when given and of ``n_traps`` spots, else of ``n_traps`` spots on a
        ring (the largest ring computed for more spots: the efficiency barely depends on n).
        ``"per_spot_loss"``: ``hologram_efficiency_1 / (1 + hologram_loss_per_spot · (n − 1))``.
        """
        if n_traps < 1:
            raise ValueError(f"n_traps must be ≥ 1; got {n_traps!r}")
        key = ("hologram_efficiency", n_traps, kind)
        eta = self._memo.get(key)
        if eta is None:
            eta = self._memo[key] = self._hologram_efficiency(n_traps, kind)
        return eta

    def _hologram_efficiency(self, n_traps: int, kind: str | None) -> float:
        """:meth:`hologram_efficiency` without the check and the cache."""
        if self.hologram == "per_spot_loss":
            return self.hologram_efficiency_1 / (1.0 + self.hologram_loss_per_spot * (n_traps - 1))
        from .holography import TABLE

        form = TABLE["formations"].get(kind) if kind is not None else None
        if form is not None and form["n"] == n_traps:
            return float(form["weakest_efficiency"])
        rings = TABLE["rings"]
        return float(rings[min(int(n_traps), max(rings))]["weakest_efficiency"])

    @cached_property
    def _memo(self) -> dict:
        """Values derived from the (frozen) fields, computed once per instance: the hologram
        efficiency per ``(n_traps, kind)`` and the dose table per radius. Not a field: it
        takes no part in ``==``, ``hash``, ``repr`` or :func:`dataclasses.replace`."""
        return {}

    def per_trap_power_w(self, total_laser_power_w: float, n_traps: int, kind: str | None = None) -> float:
        """Per-trap power at the sample for an equal split: η_sample · η_hologram(n) · P / n, W."""
        return self.sample_efficiency * self.hologram_efficiency(n_traps, kind) * total_laser_power_w / n_traps

    def calibrated(self, document) -> "PhysicalParams":
        """These parameters with a ``stiffness`` calibration (docs/calibration.md) applied: the
        sample efficiency that makes :meth:`trap_stiffness_pn_um` at the centre of the field equal
        the measured stiffness per laser watt of one of the calibration's ``traps`` traps."""
        import dataclasses

        fit = document["fit"]
        if document["calibration"]["kind"] != "stiffness":
            raise ValueError(f"PhysicalParams.calibrated needs a stiffness calibration; got {document['calibration']['kind']!r}")
        per_w = float(fit["per_w_pn_um"])
        model = self.trap_stiffness_pn_um(float(self.sample_power_w(np.ones(int(fit["traps"])))[0]))
        return dataclasses.replace(self, sample_efficiency=self.sample_efficiency * per_w / model)

    def sample_power_w(self, laser_powers_w, kind: str | None = None) -> np.ndarray:
        """Power at the sample of each trap given the laser power assigned to each, W.

        ``η_sample · η_hologram(n) · P_i`` with ``n`` the number of traps (``kind``: the formation
        the pattern is, if known); the laser powers sum to the total laser power.
        """
        p = np.asarray(laser_powers_w, float)
        if p.size == 0:
            return p.copy()
        return self.sample_efficiency * self.hologram_efficiency(p.size, kind) * p

    # -- time step ----------------------------------------------------------------------------
    def default_dt_s(self) -> float:
        """Time step by the rules of docs/physics.md, s.

        ``dt ≤ 0.1·γ_min/k_contact`` and ``dt ≤ τ/20`` with ``τ = γ_min/k`` for the stiffest trap
        (:attr:`max_trap_power_w` on a bead), rounded down to two significant digits; 80 µs
        with the defaults. :attr:`dt_s` overrides it.
        """
        if self.dt_s is not None:
            return float(self.dt_s)
        gamma = min(self.drag_pn_s_um(self.bead_radius_um, self.bead_gap_um),
                    self.drag_pn_s_um(self.cell_radius_um, self.resting_gap_um("cell")))
        k = self.trap_stiffness_pn_um(self.max_trap_power_w)
        dt = min(0.1 * gamma / self.contact_stiffness_pn_um, gamma / k / 20.0)
        e = math.floor(math.log10(dt)) - 1
        return round(math.floor(dt / 10.0**e) * 10.0**e, 15)

    # -- light in the cell: the exposure dose ------------------------------------------------
    @property
    def beam_waist_um(self) -> float:
        """Focal spot radius scale, µm: w0 = λ/(π·NA) (0.135 µm). The diffraction-limited focal
        peak intensity per watt is ``1/(π·w0²) = π·NA²/λ²`` (:meth:`focal_peak_intensity_per_w`)."""
        return self.wavelength_um / (math.pi * self.numerical_aperture)

    def focal_peak_intensity_per_w(self) -> float:
        """Diffraction-limited peak intensity at a trap's focus per watt at the sample, 1/µm²: the
        Airy peak ``π·NA²/λ²`` of the uniformly filled pupil (17.3 per W;
        :func:`cellgrip.dose.focal_peak_per_w`)."""
        return _dose.focal_peak_per_w(self.numerical_aperture, self.wavelength_um)

    def mean_intensity_per_w(self, offset_um, kind: str = "cell", radius_um: float | None = None):
        """Volume-mean intensity of one trap's light inside a sphere per watt at the sample, 1/µm².

        The ray cone of the objective's aperture (the trap-force model's NA, sampling and pupil
        filling; :mod:`cellgrip.dose`) focused in the sphere's equatorial plane at lateral
        distance ``offset_um`` (µm) from its centre: ``Σ_rays P_ray·L_ray / V`` per W, ``L`` the
        ray's chord through the sphere. Times the trap's power and integrated over time it is the
        exposure dose (the light energy that crossed the cell per unit area, J/µm²). A trap at
        the centre gives exactly ``1.5/(πa²)``; a gripper bead's trap touching a cell of the
        bead's size (offset 5 µm at NA 1.25) about 1.1 % of that; 0 past
        ``a / cos α_max``. Interpolated linearly in the offset (:meth:`mean_intensity_table`).
        """
        offsets, values = self.mean_intensity_table(kind, radius_um)
        return np.interp(np.abs(np.asarray(offset_um, float)), offsets, values, right=0.0)

    def peak_intensity_per_w(self, offset_um, kind: str = "cell", radius_um: float | None = None):
        """Largest intensity of one trap's light at any point of a sphere per watt at the sample, 1/µm².

        The ray cone's ``cos α / (π sin²α_max r²)`` at the sphere's point nearest the focus along
        the brightest ray, capped by :meth:`focal_peak_intensity_per_w` (the value whenever the
        focus is inside the sphere); :func:`cellgrip.dose.peak_intensity_per_w`. Interpolated
        linearly in the offset (:meth:`peak_intensity_table`).
        """
        offsets, values = self.peak_intensity_table(kind, radius_um)
        return np.interp(np.abs(np.asarray(offset_um, float)), offsets, values, right=0.0)

    def mean_intensity_table(self, kind: str = "cell", radius_um: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The table :meth:`mean_intensity_per_w` interpolates linearly (0 past its end): lateral
        offsets ``(M,)`` µm (increasing from 0) and the mean intensity per watt at each ``(M,)``,
        1/µm². Computed once per radius; do not modify."""
        offsets, mean, _ = self._dose_table(kind, radius_um)
        return offsets, mean

    def peak_intensity_table(self, kind: str = "cell", radius_um: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The table :meth:`peak_intensity_per_w` interpolates linearly (0 past its end): the
        offsets of :meth:`mean_intensity_table` and the peak intensity per watt at each, 1/µm²."""
        offsets, _, peak = self._dose_table(kind, radius_um)
        return offsets, peak

    def _dose_table(self, kind: str, radius_um: float | None):
        a = self._radius(kind, radius_um)
        key = ("dose_table", a)
        table = self._memo.get(key)
        if table is None:
            table = self._memo[key] = _dose.dose_table(round(a, 9), round(self.numerical_aperture / self.medium_index, 12),
                                                       round(self.focal_peak_intensity_per_w(), 12))
        return table


# -------------------------------------------------------------------------------------------
# power law for planners
# -------------------------------------------------------------------------------------------

_KIND_OF_N = {2: "G2", 3: "G3", 4: "G4", 6: "G6"}


def quasi_static_load_pn(speed_um_s: float, kind: str, params: PhysicalParams | None = None,
                         heading_rad: float = 0.0, object_kind: str = "cell") -> float:
    """Largest force one trap must supply to carry a gripped object at ``speed_um_s``, pN.

    Quasi-static, noise-free balance: every bead needs ``γ_bead·v`` to follow its trap; the
    object's drag ``γ_obj·v`` (a cell, or a bead resting on the coverslip: ``object_kind``) is
    shared by the beads behind it, each pushing along its contact normal with one common normal
    force ``f = γ_obj·v / Σ n̂_i·ĥ`` (beads with ``n̂_i·ĥ > 0.05``). The result is the largest
    ``|γ_bead·v·ĥ + f·n̂_i|``.
    """
    from .formations import Formation

    p = params or PhysicalParams()
    f = Formation(kind, bead_radius=p.bead_radius_um, cell_radius=p.cell_radius_um)
    h = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    theta = heading_rad if f.needs_rotation else 0.0
    beads = f.beads(0.0, 0.0, theta)
    normals = -beads / np.linalg.norm(beads, axis=1, keepdims=True)  # bead → cell
    proj = normals @ h
    pushers = proj > 0.05
    gb = p.drag_pn_s_um(p.bead_radius_um, p.bead_gap_um)
    obj_radius = p.cell_radius_um if object_kind == "cell" else p.bead_radius_um
    gc = p.drag_pn_s_um(obj_radius, p.resting_gap_um(object_kind))
    fn = gc / proj[pushers].sum()
    vec = gb * h[None, :] + fn * pushers[:, None] * normals
    loads = np.linalg.norm(vec, axis=1)
    return float(loads.max()) * speed_um_s


def power_per_speed_w_s_um(n_beads: int | str, params: PhysicalParams | None = None) -> float:
    """Coefficient c of the quasi-static power law ``P = c·v``, W·s/µm (see :func:`min_power_w`)."""
    p = params or PhysicalParams()
    kind = n_beads if isinstance(n_beads, str) else _KIND_OF_N.get(int(n_beads))
    if kind is None:
        raise ValueError(f"n_beads must be one of 2, 3, 4, 6 or a formation kind; got {n_beads!r}")
    n = int(kind[1:])
    load_per_speed = quasi_static_load_pn(1.0, kind, p)
    per_trap_sample_w = load_per_speed / p.trap_max_force_pn(1.0, "bead")
    return n * per_trap_sample_w / (p.sample_efficiency * p.hologram_efficiency(n, kind))


def min_power_w(speed_um_s, n_beads: int | str, params: PhysicalParams | None = None, margin: float = 1.0):
    """Minimum total laser power to carry a gripped cell at ``speed_um_s`` with ``n_beads``, W.

    ``P(v, n) = margin · n · F_load(v) / (Q_max · n_m/c) / (η_sample · η_hologram(n))`` with
    ``F_load`` from :func:`quasi_static_load_pn`: the quasi-static (noise-free) escape bound of an
    equal power split. Linear in ``v`` — ``speed_um_s`` may be a number, a numpy array or a CasADi
    symbol. Brownian motion makes the simulated minimum higher (Table II measures it; its ratio to
    this bound is a good ``margin``).

    Parameters
    ----------
    speed_um_s
        Transport speed, µm/s.
    n_beads
        2, 3, 4, 6 or ``"G2"``…``"G6"``.
    params
        Physical parameters (default :class:`PhysicalParams`).
    margin
        Multiplicative safety margin (≥ 1 for a safe plan).
    """
    return margin * power_per_speed_w_s_um(n_beads, params) * speed_um_s
