"""The light of a trap's ray cone inside a cell (cellgrip.dose) against independent computations."""

import inspect
import math

import numpy as np
import pytest

from cellgrip import dose
from cellgrip.physics import PhysicalParams, _compute_ray_optics_table

A = 2.5  # cell radius, µm
TOUCHING = 5.0  # a cell touching a 2.5 µm gripper bead is 5 µm from that bead's focus


@pytest.fixture(scope="module")
def p():
    return PhysicalParams()


def _monte_carlo_mean(offset_um, radius_um, sin_alpha_max, n=1_000_000, seed=0):
    """Mean intensity per W from rays drawn from the aperture distribution: density ∝ sin α cos α
    makes sin²α uniform on [0, sin²α_max]; each ray's line through the focus crosses the sphere
    (centre (s, 0, 0)) with the chord 2·sqrt(a² − b²), b from the quadratic's discriminant.
    Returns the estimate and its standard error, 1/µm²."""
    rng = np.random.default_rng(seed)
    sin_a = np.sqrt(rng.uniform(0.0, sin_alpha_max**2, n))
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    d = np.column_stack([sin_a * np.cos(phi), sin_a * np.sin(phi), np.sqrt(1.0 - sin_a**2)])
    # |t·d − c|² = a²: t² − 2(d·c)t + |c|² − a² = 0, chord = t₊ − t₋ = 2·sqrt((d·c)² − |c|² + a²)
    dc = d[:, 0] * offset_um
    disc = dc * dc - offset_um**2 + radius_um**2
    chords = np.where(disc > 0, 2.0 * np.sqrt(np.maximum(disc, 0.0)), 0.0)
    volume = 4.0 / 3.0 * math.pi * radius_um**3
    return chords.mean() / volume, chords.std() / math.sqrt(n) / volume


def test_aperture_sampling_is_the_force_tables():
    defaults = inspect.signature(_compute_ray_optics_table).parameters
    assert dose.RAY_SAMPLING == (defaults["n_alpha"].default, defaults["n_phi"].default)
    d, w = dose.aperture_rays(0.9)
    assert d.shape == (120 * 96, 3) and w.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert d[:, 2].min() > math.sqrt(1 - 0.9**2)


@pytest.mark.parametrize("na, offset_um", [(1.25, 0.0), (1.25, 1.3), (1.25, 2.5), (1.25, 4.0), (1.25, TOUCHING),
                                           (1.25, 6.5), (1.2, TOUCHING)])
def test_mean_intensity_agrees_with_monte_carlo_rays(p, na, offset_um):
    sin_max = na / p.medium_index
    mc, err = _monte_carlo_mean(offset_um, A, sin_max)
    model = float(dose.mean_intensity_per_w(offset_um, A, sin_max))
    assert abs(model - mc) <= 4.0 * err + 2e-3 * model
    # and the rig's table, interpolated, follows the model
    table = float(PhysicalParams(numerical_aperture=na).mean_intensity_per_w(offset_um))
    assert table == pytest.approx(model, rel=2e-3, abs=1e-7)


def test_mean_intensity_limits_and_monotone(p):
    direct = float(p.mean_intensity_per_w(0.0))
    assert direct == pytest.approx(1.5 / (math.pi * A**2), rel=1e-12)  # every chord is 2a
    reach = A / math.sqrt(1.0 - (p.numerical_aperture / p.medium_index) ** 2)
    assert float(dose.mean_intensity_per_w(reach, A, p.numerical_aperture / p.medium_index)) == 0.0
    assert float(p.mean_intensity_per_w(reach * 1.05)) == 0.0 == float(p.mean_intensity_per_w(50.0))
    curve = p.mean_intensity_per_w(np.linspace(0.0, 10.0, 400))
    assert np.all(np.diff(curve) <= 1e-15) and curve[-1] == 0.0
    assert p.mean_intensity_per_w(-1.0) == p.mean_intensity_per_w(1.0)
    assert p.mean_intensity_per_w(1.0, radius_um=4.0) < p.mean_intensity_per_w(1.0)


def test_touching_trap_gives_a_few_per_cent_of_direct(p):
    sin_max = p.numerical_aperture / p.medium_index
    mc_touch, err = _monte_carlo_mean(TOUCHING, A, sin_max, seed=1)
    mc_direct, _ = _monte_carlo_mean(0.0, A, sin_max, seed=2)
    ratio = float(p.mean_intensity_per_w(TOUCHING) / p.mean_intensity_per_w(0.0))
    assert 1e-3 < ratio < 0.1
    assert ratio == pytest.approx(mc_touch / mc_direct, abs=4.0 * err / mc_direct + 1e-4)


def test_narrower_aperture_spares_a_touching_cell_more():
    wide = PhysicalParams(numerical_aperture=1.25)
    narrow = PhysicalParams(numerical_aperture=1.2)
    assert narrow.mean_intensity_per_w(TOUCHING) < wide.mean_intensity_per_w(TOUCHING)
    assert narrow.mean_intensity_per_w(0.0) == pytest.approx(wide.mean_intensity_per_w(0.0), rel=1e-12)


def test_peak_intensity_limits_and_monotone(p):
    focal = p.focal_peak_intensity_per_w()
    assert focal == pytest.approx(1.0 / (math.pi * p.beam_waist_um**2))  # Airy peak π·NA²/λ²
    assert focal == pytest.approx(math.pi * 1.25**2 / 0.532**2)
    # the focus in the cell: the focal peak; just outside it the cone is still as bright
    np.testing.assert_allclose(p.peak_intensity_per_w([0.0, 1.0, 2.4]), focal, rtol=1e-12)
    assert p.peak_intensity_per_w(A + 0.01) == pytest.approx(focal)
    assert float(p.peak_intensity_per_w(8.0)) == 0.0  # past a / cos α_max: the cone misses
    curve = p.peak_intensity_per_w(np.linspace(0.0, 10.0, 400))
    assert np.all(np.diff(curve) <= 1e-12)
    assert 0 < p.peak_intensity_per_w(TOUCHING) < 1e-2 * focal


@pytest.mark.parametrize("offset_um", [2.7, 3.5, TOUCHING, 6.5])
def test_peak_intensity_is_the_brightest_point_of_the_sphere(p, offset_um):
    """Brute force: the cone's intensity at many points of the sphere's surface (the brightest
    point of a ray's path through the sphere is where it enters) never exceeds the model's peak,
    and the brightest of them comes close to it."""
    sin_max = p.numerical_aperture / p.medium_index
    focal = p.focal_peak_intensity_per_w()
    rng = np.random.default_rng(7)
    u = rng.normal(size=(400_000, 3))
    points = np.array([offset_um, 0.0, 0.0]) + A * u / np.linalg.norm(u, axis=1, keepdims=True)
    brute = dose.cone_intensity_per_w(points, sin_max, focal).max()
    model = float(dose.peak_intensity_per_w(offset_um, A, sin_max, focal))
    assert brute <= model * (1 + 1e-9)
    assert brute >= 0.97 * model


def test_dose_table_from_the_disk_cache_is_bit_identical(tmp_path, monkeypatch):
    """The table the simulated rig books with is written to the disk cache once and read back
    exactly as computed."""
    monkeypatch.setenv("CELLGRIP_CACHE_DIR", str(tmp_path))
    args = (2.0, 0.9, 15.0)
    computed = dose._compute_dose_table(*args)
    dose.dose_table.cache_clear()
    first = dose.dose_table(*args)
    dose.dose_table.cache_clear()
    again = dose.dose_table(*args)
    dose.dose_table.cache_clear()
    assert len(list(tmp_path.glob("dose-*.npz"))) == 1
    for a, b, c in zip(computed, first, again):
        assert a.dtype == c.dtype and np.array_equal(a, b) and np.array_equal(a, c)
