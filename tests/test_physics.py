"""Physical parameters and models against the values of PHYSICS.md."""

import dataclasses
import math

import numpy as np
import pytest

from cellgrip.physics import (
    PhysicalParams,
    faxen_factor,
    min_power_w,
    power_per_speed_w_s_um,
    quasi_static_load_pn,
    wall_drag_factor,
)


@pytest.fixture(scope="module")
def p():
    return PhysicalParams()


@pytest.mark.parametrize("gap, expected", [(1.0, 1.71), (2.5, 1.39), (5.0, 1.23)])
def test_faxen_factor_matches_physics_md(gap, expected):
    assert faxen_factor(2.5, gap) == pytest.approx(expected, abs=0.006)


def test_faxen_tends_to_bulk_far_from_the_wall():
    assert faxen_factor(2.5, 1e4) == pytest.approx(1.0, abs=1e-3)


def test_wall_drag_is_continuous_and_lubrication_dominates_near_contact():
    gaps = np.geomspace(1e-3, 10.0, 2000)
    f = np.array([wall_drag_factor(2.5, g) for g in gaps])
    assert np.all(np.diff(f) <= 1e-12)  # monotone: closer is stickier
    assert np.max(np.abs(np.diff(f))) < 0.01  # no jump where Faxén meets Goldman–Cox–Brenner
    # Goldman–Cox–Brenner at a yeast cell's 60 nm gravitational height
    assert wall_drag_factor(2.5, 0.06) == pytest.approx(-8 / 15 * math.log(0.06 / 2.5) + 0.9588, rel=1e-12)
    with pytest.raises(ValueError, match="gap_um"):
        wall_drag_factor(2.5, 0.0)


def test_thermal_and_drag_values(p):
    assert p.kt_pn_um == pytest.approx(4.05e-3, rel=0.005)
    # Stokes 6πηa at 20 °C (PHYSICS.md 0.0475) and D = kT/γ (0.085 µm²/s)
    assert p.stokes_drag_pn_s_um(2.5) == pytest.approx(0.0475, rel=0.01)
    assert p.kt_pn_um / p.stokes_drag_pn_s_um(2.5) == pytest.approx(0.085, rel=0.015)
    assert p.drag_pn_s_um(2.5, 1.0) == pytest.approx(p.stokes_drag_pn_s_um(2.5) * faxen_factor(2.5, 1.0))
    assert p.diffusion_um2_s(2.5, 1.0) == pytest.approx(p.kt_pn_um / p.drag_pn_s_um(2.5, 1.0))
    # gravity alone would hold a cell ≈ 60 nm above the glass, a silica bead lower still
    assert 0.04 < p.gravitational_height_um("cell") < 0.09
    assert p.gravitational_height_um("bead") < 0.01


def test_force_scale_is_n_over_c(p):
    assert p.force_per_w_pn() * 1e-3 == pytest.approx(4.44, rel=0.002)


def test_ray_optics_profile_matches_ashkin(p):
    u, q = p.trap_profile_table("bead")
    # peak lateral Q of silica in water near 0.21–0.27 (PHYSICS.md), at an offset ≈ 0.98 a
    assert 0.20 < q.max() < 0.30
    assert u[np.argmax(q)] == pytest.approx(0.98, abs=0.03)
    # linear near the focus: F/x constant to 2 % for x < 0.05 a
    core = (u > 0) & (u < 0.05)
    slope = q[core] / u[core]
    assert np.ptp(slope) / slope.mean() < 0.02
    # falls off past the peak so that a bead can escape
    assert np.interp(1.5, u, q) < 0.1 * q.max()
    assert q[-1] < 1e-3 * q.max()


def test_trap_is_weaker_on_a_cell(p):
    assert p.peak_q("cell") < 0.8 * p.peak_q("bead")
    assert p.trap_stiffness_pn_um(0.01, "cell") < p.trap_stiffness_pn_um(0.01, "bead")


def test_stiffness_and_peak_force_per_milliwatt(p):
    # PHYSICS.md: k ≈ 0.20 pN/µm per mW (ideal), 0.26 measured (van der Horst & Forde); F_max ≈ Q·4.44 pN/mW
    k = p.trap_stiffness_pn_um(1e-3)
    assert 0.18 < k < 0.30
    assert p.trap_stiffness_pn_um(2e-3) == pytest.approx(2 * k)
    assert p.trap_max_force_pn(1e-3) == pytest.approx(p.peak_q() * 4.44, rel=0.005)
    # the profile helper agrees with the stiffness near the focus
    assert p.trap_force_pn(0.01, 1e-3) == pytest.approx(k * 0.01, rel=0.01)


def test_escape_speed_is_peak_force_over_drag(p):
    v = p.escape_speed_um_s(0.01)
    assert v == pytest.approx(p.trap_max_force_pn(0.01) / p.drag_pn_s_um(), rel=1e-12)
    assert 50 < v < 300  # a lone bead in a 10 mW trap follows well above 10 µm/s


def test_power_split(p):
    pp = dataclasses.replace(p, sample_efficiency=0.05, hologram="per_spot_loss", hologram_loss_per_spot=0.25)
    assert pp.hologram_efficiency(1) == 1.0
    assert pp.hologram_efficiency(6) == pytest.approx(1 / (1 + 0.25 * 5))
    assert pp.per_trap_power_w(2.0, 6) == pytest.approx(0.05 * pp.hologram_efficiency(6) * 2.0 / 6)
    np.testing.assert_allclose(pp.sample_power_w([0.5, 0.5]), 0.05 * pp.hologram_efficiency(2) * 0.5)
    effs = [pp.hologram_efficiency(n) for n in range(1, 10)]
    assert np.all(np.diff(effs) < 0)


def test_computed_hologram_efficiency(p):
    from cellgrip.holography import TABLE

    assert p.hologram == "computed"
    for kind, n in (("G2", 2), ("G3", 3), ("G4", 4), ("G6", 6)):
        eff = p.hologram_efficiency(n, kind)
        assert eff == TABLE["formations"][kind]["weakest_efficiency"]
        # ideal-optics WGS: 0.8-0.92 for every pattern, nothing like a steep loss per spot
        assert 0.75 < eff <= TABLE["formations"][kind]["efficiency"] <= 0.95
    assert p.hologram_efficiency(1) == pytest.approx(1.0, abs=1e-6)
    assert p.hologram_efficiency(40) == p.hologram_efficiency(12)  # beyond the table: the largest ring
    assert p.per_trap_power_w(1.0, 4, "G4") == pytest.approx(p.sample_efficiency * p.hologram_efficiency(4, "G4") / 4)
    with pytest.raises(ValueError, match="hologram"):
        PhysicalParams(hologram="ideal")


def test_resting_gaps_are_the_double_layer_heights_unless_set(p):
    # default: the most probable height over the glass, inside the 50–200 nm TIRM measures
    for kind in ("bead", "cell"):
        assert 0.05 < p.resting_gap_um(kind) < 0.2
        assert p.resting_gap_um(kind) > 1.5 * p.gravitational_height_um(kind)
    set_ = PhysicalParams(cell_gap_um=0.06, resting_bead_gap_um=0.0063)
    assert (set_.resting_gap_um("cell"), set_.resting_gap_um("bead")) == (0.06, 0.0063)
    # more salt screens the double layer: the particles sink towards the glass
    assert PhysicalParams(ionic_strength_mm=10.0).resting_gap_um("bead") < 0.5 * p.resting_gap_um("bead")
    with pytest.raises(ValueError, match="kind"):
        p.resting_gap_um("obstacle")


@pytest.mark.parametrize("over, name", [({"cell_zeta_mv": 20.0}, "cell_gap_um"),
                                        ({"cell_density_kg_m3": 990.0}, "cell_density_kg_m3")])
def test_a_cell_the_double_layer_cannot_rest_is_refused(over, name):
    with pytest.raises(ValueError, match=name):
        PhysicalParams(**over)
    PhysicalParams(**over, cell_gap_um=0.1)  # a set gap needs no double layer


def test_default_time_step_follows_the_rules(p):
    dt = p.default_dt_s()
    gamma = p.drag_pn_s_um()
    assert dt <= 0.1 * gamma / p.contact_stiffness_pn_um
    assert dt <= gamma / p.trap_stiffness_pn_um(p.max_trap_power_w) / 20
    assert dt >= 0.9 * 0.1 * gamma / p.contact_stiffness_pn_um  # not needlessly small
    assert PhysicalParams(dt_s=2e-5).default_dt_s() == 2e-5


@pytest.mark.parametrize(
    "field, value",
    [("viscosity_pa_s", -1.0), ("sample_efficiency", 1.5), ("numerical_aperture", 1.4),
     ("cell_index", 1.30), ("wavelength_um", 0.0), ("dt_s", 1.0), ("bead_gap_um", 0.0)],
)
def test_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PhysicalParams(**{field: value})


def test_min_power_law_for_planners(p):
    c = {n: power_per_speed_w_s_um(n, p) for n in (2, 3, 4, 6)}
    assert c[2] < c[3] < c[4] < c[6]
    assert min_power_w(10.0, 2, p) == pytest.approx(10 * c[2])
    assert min_power_w(10.0, "G6", p, margin=2.0) == pytest.approx(20 * c[6])
    np.testing.assert_allclose(min_power_w(np.array([7.0, 10.0]), 4, p), [7 * c[4], 10 * c[4]])
    # quasi-static load: every bead's own drag plus its share of the cell's
    gb, gc = p.drag_pn_s_um(), p.drag_pn_s_um(p.cell_radius_um, p.resting_gap_um("cell"))
    assert quasi_static_load_pn(1.0, "G2", p) > gb + gc / 2
    with pytest.raises(ValueError, match="n_beads"):
        min_power_w(1.0, 5, p)


def test_min_power_law_is_casadi_friendly(p):
    import casadi as ca
    v = ca.SX.sym("v")
    expr = min_power_w(v, 3, p)
    f = ca.Function("P", [v], [expr])
    assert float(f(8.5)) == pytest.approx(min_power_w(8.5, 3, p))


def test_ray_optics_table_from_the_disk_cache_is_bit_identical(tmp_path, monkeypatch):
    """The disk cache returns the computed table exactly; a change of parameters is another file;
    ``CELLGRIP_CACHE_DIR=off`` computes without writing."""
    from cellgrip import physics
    from cellgrip.table_cache import cached_arrays

    monkeypatch.setenv("CELLGRIP_CACHE_DIR", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return physics._compute_ray_optics_table(1.1, 0.9, 12, 8)

    code = (physics._compute_ray_optics_table, physics._fresnel)
    first = cached_arrays("ray-optics-test", (1.1, 0.9, 12, 8), compute, code)
    again = cached_arrays("ray-optics-test", (1.1, 0.9, 12, 8), compute, code)
    assert len(calls) == 1 and len(list(tmp_path.glob("ray-optics-test-*.npz"))) == 1
    for a, b in zip(first, again):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    cached_arrays("ray-optics-test", (1.2, 0.9, 12, 8), lambda: physics._compute_ray_optics_table(1.2, 0.9, 12, 8), code)
    assert len(list(tmp_path.glob("ray-optics-test-*.npz"))) == 2
    monkeypatch.setenv("CELLGRIP_CACHE_DIR", "off")
    cached_arrays("ray-optics-test", (1.1, 0.9, 12, 8), compute, code)
    assert len(calls) == 2
