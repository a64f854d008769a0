"""Beads around any outline: Table I as the special case of a disc, and the caging check
against a brute-force search of the cell's free poses."""

from __future__ import annotations

import numpy as np
import pytest

from cellgrip.caging import cage_report, escapes, place_beads
from cellgrip.errors import FormationError
from cellgrip.formations import KINDS, Formation, spacing_range
from cellgrip.shapes import CellShape

ELLIPSE = CellShape("ellipse", a_um=3.75, b_um=2.5)
ELLIPSE2 = CellShape("ellipse", a_um=5.0, b_um=2.5)
YEAST = CellShape("discs", discs=[[-0.86, 0.0, 2.5], [2.34, 0.0, 1.6]])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("heading", [0.0, 45.0, 60.0, -130.0])
def test_the_generator_on_a_disc_gives_table_one_at_every_spacing_and_heading(kind, heading):
    lo, hi = spacing_range(kind)
    for d in np.linspace(lo, hi, 6)[:-1]:
        table = Formation(kind, spacing=d, heading_deg=heading).body_offsets()
        # the same places from the generator, on a disc cover given as a (non-round) cluster of one disc
        angles = np.arctan2(table[:, 1], table[:, 0])
        margins = np.hypot(table[:, 0], table[:, 1]) - 5.0
        assert np.allclose(place_beads(np.array([[0.0, 0.0, 2.5]]), angles, margins, 2.5), table, atol=1e-12)
        t = np.radians(heading)
        rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        assert np.allclose(table, Formation(kind, spacing=d).body_offsets() @ rot.T, atol=1e-12)


def test_heading_zero_offsets_are_bit_identical_to_table_one():
    for kind in KINDS:
        assert np.array_equal(Formation(kind, heading_deg=0.0).body_offsets(), Formation(kind).body_offsets())


@pytest.mark.parametrize("cell", [ELLIPSE, ELLIPSE2, YEAST], ids=["ellipse1.5", "ellipse2", "yeast"])
@pytest.mark.parametrize("kind", KINDS)
def test_beads_touch_a_non_round_cell_at_the_default_spacing(cell, kind):
    f = Formation(kind, cell=cell)
    beads = f.body_offsets()
    cover = f.cell_discs
    gaps = np.hypot(beads[:, None, 0] - cover[None, :, 0], beads[:, None, 1] - cover[None, :, 1]) - cover[None, :, 2] - 2.5
    assert np.allclose(gaps.min(axis=1), 0.0, atol=1e-9)
    assert f.oriented and f.cell_radius == pytest.approx(cell.equivalent_radius_um)
    assert len(f.footprint().discs) == len(cover) + f.n


def test_beads_that_would_overlap_each_other_are_refused():
    with pytest.raises(FormationError, match="two beads overlap"):
        Formation("G2", cell=ELLIPSE, heading_deg=90.0)


CASES = [  # (cell, kind, heading, margin): the oracle decides; the rule must agree
    (ELLIPSE, "G4", 0.0, 0.3),
    (ELLIPSE, "G3", 0.0, 0.3),
    (ELLIPSE2, "G3", 0.0, 0.3),
    (YEAST, "G3", 0.0, 0.3),
    (YEAST, "G3", 60.0, 0.3),
    (ELLIPSE, "G2", 0.0, 0.3),
    (None, "G4", 0.0, 2.3),  # round: neighbour gap 4.75 µm < 5: caged
    (None, "G4", 0.0, 2.6),  # 5.18 µm > 5: the cell slips out
]


@pytest.mark.parametrize("cell,kind,heading,margin", CASES)
def test_cage_rule_agrees_with_brute_force_pose_search(cell, kind, heading, margin):
    f = Formation(kind, cell=cell, heading_deg=heading)
    table = f.body_offsets()
    beads = place_beads(f.cell_discs, np.arctan2(table[:, 1], table[:, 0]), margin, 2.5)
    report = cage_report(f.cell_discs, beads, 2.5)
    assert report.caged == (not escapes(f.cell_discs, beads, 2.5, step_um=0.15, turns=36))


def test_what_cages_on_the_shipped_shapes():
    # G4 and G6 cage every shipped shape; a G3 holds the rear of each but cages only the
    # aspect-1.5 ellipse; a G2 holds only its rear
    for cell in (ELLIPSE, ELLIPSE2, YEAST):
        for kind in ("G4", "G6"):
            assert cage_report(Formation(kind, cell=cell).cell_discs, Formation(kind, cell=cell).body_offsets(), 2.5,
                               margin_um=0.5).caged
        g3 = Formation("G3", cell=cell)
        r = cage_report(g3.cell_discs, g3.body_offsets(), 2.5)
        assert r.holds_rear and r.caged == (cell is ELLIPSE)
        g2 = Formation("G2", cell=cell)
        r = cage_report(g2.cell_discs, g2.body_offsets(), 2.5)
        assert r.holds_rear and not r.caged
    # Table I's round G3: three gaps of 3.66 µm < the cell's 5 µm
    r = cage_report(Formation("G3").cell_discs, Formation("G3").body_offsets(), 2.5)
    assert r.caged and np.allclose(r.gaps_um, 3.66, atol=0.01)
