"""Formation generator (Table I with the contact reading of DESIGN.md)."""

import itertools
import math

import numpy as np
import pytest

from cellgrip import KINDS, Formation, FormationError


@pytest.mark.parametrize("kind", KINDS)
def test_default_spacing_every_bead_touches_the_cell(kind):
    f = Formation(kind)
    b = f.beads(3.0, -2.0, 0.7 if f.needs_rotation else 0.0)
    dist = np.hypot(b[:, 0] - 3.0, b[:, 1] + 2.0)
    np.testing.assert_allclose(dist, f.contact, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("frac", [0.0, 0.5, 0.99])
def test_no_overlaps_across_the_valid_range(kind, frac):
    lo, hi = Formation(kind).spacing_range
    f = Formation(kind, spacing=lo + frac * (hi - lo))
    b = f.beads(0.0, 0.0, 0.3)
    assert np.all(np.hypot(*b.T) >= f.contact - 1e-9), "a bead overlaps the cell"
    for i, j in itertools.combinations(range(f.n), 2):
        assert np.hypot(*(b[i] - b[j])) >= 2 * f.bead_radius - 1e-9, "two beads overlap"


def test_g2_beads_touch_each_other_and_g3_is_equilateral():
    g2 = Formation("G2")
    b = g2.beads(0, 0, 0)
    assert math.isclose(np.hypot(*(b[0] - b[1])), 2 * g2.bead_radius)
    g3 = Formation("G3")
    b = g3.beads(0, 0, 0)
    sides = [np.hypot(*(b[i] - b[j])) for i, j in itertools.combinations(range(3), 2)]
    np.testing.assert_allclose(sides, g3.spacing)
    assert math.isclose(g3.spacing, 2 * math.sqrt(3) * 2.5)


def test_g2_g3_rear_pair_is_behind_the_heading():
    for kind in ("G2", "G3"):
        b = Formation(kind).beads(0, 0, math.pi / 2)  # facing +y
        assert np.all(b[:2, 1] < 0), "the actuator pair must be behind the cell"


@pytest.mark.parametrize("kind", KINDS)
def test_heading_invariance(kind):
    """Rotating the heading rotates the whole formation rigidly about the cell."""
    f = Formation(kind)
    base = f.beads(0.0, 0.0, 0.0)
    for th in (0.3, 1.7, -2.5):
        c, s = math.cos(th), math.sin(th)
        expected = base @ np.array([[c, -s], [s, c]]).T + [1.0, 2.0]
        np.testing.assert_allclose(f.beads(1.0, 2.0, th), expected, atol=1e-12)
    np.testing.assert_allclose(f.beads_many([[1.0, 2.0, 0.4]])[0], f.beads(1.0, 2.0, 0.4))


def test_g4_g6_table_i_angles():
    g4 = Formation("G4")
    ang = np.sort(np.mod(np.arctan2(*g4.beads(0, 0, 0)[:, ::-1].T), 2 * np.pi))
    np.testing.assert_allclose(ang, np.pi / 4 + np.arange(4) * np.pi / 2)
    g6 = Formation("G6")
    ang = np.sort(np.mod(np.arctan2(*g6.beads(0, 0, 0)[:, ::-1].T), 2 * np.pi))
    np.testing.assert_allclose(ang, np.pi / 6 + np.arange(6) * np.pi / 3)


def test_properties():
    assert Formation("G2").needs_rotation and Formation("G3").needs_rotation
    assert not Formation("G4").needs_rotation and not Formation("G6").needs_rotation
    assert [Formation(k).n for k in KINDS] == [2, 3, 4, 6]
    for k in KINDS:
        assert math.isclose(Formation(k).footprint_radius, 7.5)
    f = Formation("G6", bead_radius=1.0, cell_radius=3.0)
    assert math.isclose(f.spacing, 4.0) and math.isclose(f.footprint_radius, 5.0)


@pytest.mark.parametrize("kind,bad", [("G2", 4.9), ("G2", 10.0), ("G3", 8.0), ("G3", 10.5), ("G4", 4.0), ("G4", 7.1),
                                      ("G6", 4.5), ("G6", 10.0)])
def test_invalid_spacing_names_the_valid_range(kind, bad):
    lo, hi = Formation(kind).spacing_range
    with pytest.raises(FormationError, match=r"spacing of .* must be in \[") as exc:
        Formation(kind, spacing=bad)
    assert f"{lo:.4g}" in str(exc.value) and f"{hi:.4g}" in str(exc.value)


def test_invalid_kind_and_radius():
    with pytest.raises(FormationError, match="G2, G3, G4, G6"):
        Formation("G5")
    with pytest.raises(FormationError, match="bead_radius"):
        Formation("G3", bead_radius=-1.0)
    with pytest.raises(FormationError, match="spacing"):
        Formation("G3", spacing=float("nan"))


def test_footprint_has_cell_first():
    fp = Formation("G3").footprint()
    assert fp.discs.shape == (4, 3)
    np.testing.assert_allclose(fp.discs[0], [0, 0, 2.5])
