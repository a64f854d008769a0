"""Spot holograms (slmsuite WGS) and the SLM switch profile; the stored table the model uses."""

import numpy as np
import pytest

from cellgrip.formations import Formation
from cellgrip.holography import HologramSettings, far_field, spot_pixels, spot_stats, switch_profile
from cellgrip.holography import TABLE

import slmsuite  # noqa: E402,F401  (the test extra installs it: a missing slmsuite fails, it does not skip)

SMALL = HologramSettings(slm_pixels=128, iterations=10)
"""A 128² SLM (24 µm field) keeps the default suite fast; the slow test recomputes at 512²."""


def test_far_field_of_a_ramp_is_one_spot():
    n = 64
    x = np.arange(n)
    phase = 2 * np.pi * 5 * x[None, :] / n + 0 * x[:, None]
    ff = far_field(phase)
    assert ff.sum() == pytest.approx(1.0)
    assert ff[n // 2, n // 2 + 5] == pytest.approx(1.0, abs=1e-9)


def test_spot_pixels_follow_the_sample_scale():
    s = HologramSettings()
    assert s.pixel_um == pytest.approx(0.532 / 2.8)
    pix = spot_pixels([[0.0, 0.0], [1.9, 0.0]], s)
    assert pix[1, 0] - pix[0, 0] == 10 and pix[0, 1] == pix[1, 1]


def test_small_slm_spot_holograms_are_efficient_and_uniform():
    for kind in ("G2", "G4"):
        st = spot_stats(Formation(kind).beads(0, 0, 0), SMALL)
        assert st["n"] == Formation(kind).n
        assert 0.75 < st["efficiency"] < 0.97
        assert st["uniformity"] > 0.95
        assert st["weakest_efficiency"] <= st["efficiency"] + 1e-12
    one = spot_stats([[0.0, 0.0]], SMALL)
    assert one["efficiency"] == pytest.approx(1.0, abs=1e-3)  # a single blazed grating


def test_switch_dims_mid_way_and_arrives():
    prof = switch_profile(Formation("G2").beads(0, 0, 0), (0.67, 0.0), SMALL, steps=5)
    inten, prog = prof["intensity"], prof["progress"]
    assert inten[0] == pytest.approx(1.0)
    assert min(inten) < 0.6  # the wrap lines of the ramp throw light out of the spots
    assert prog[0] == pytest.approx(0.0, abs=0.05) and prog[-1] > 0.85


@pytest.mark.slow
def test_stored_table_is_what_slmsuite_computes():
    s = HologramSettings(**{k: TABLE["settings"][k] for k in ("slm_pixels", "wavelength_um", "objective_na",
                                                                "pattern_offset_px", "method", "iterations",
                                                                "feedback_exponent", "seed")})
    for kind in ("G2", "G6"):
        st = spot_stats(Formation(kind).beads(0, 0, 0), s)
        for key in ("efficiency", "uniformity", "weakest_efficiency"):
            assert st[key] == pytest.approx(TABLE["formations"][kind][key], abs=2e-3)


def test_generator_writes_a_table_that_loads(tmp_path):
    from cellgrip.holography import table_from_json, table_to_json
    from studies import holograms

    out = tmp_path / "hologram_table.json"
    assert holograms.main(["--slm-pixels", "128", "--iterations", "3", "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    table = table_from_json(text)
    assert table_to_json(table) == text
    assert table["settings"]["slm_pixels"] == 128 and table["settings"]["iterations"] == 3
    for key in ("formations", "rings", "switch"):
        assert list(table[key]) == list(TABLE[key])
    assert 0.75 < table["formations"]["G4"]["efficiency"] < 0.97
