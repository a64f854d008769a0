"""The hologram engine: GSW on the trap fields against direct Fourier sums, warm starts, translations,
unequal powers, the addressable field, and its quality against slmsuite's WGS-Kim."""

from __future__ import annotations

import numpy as np
import pytest

from cellgrip.errors import OptionError, RigLimitError
from cellgrip.formations import Formation
from cellgrip.holography import EngineSettings, FourierMap, HologramEngine, SlmOptics

OPTICS = SlmOptics(width_px=256, height_px=256)  # small SLM: fast tests


def _dft_powers(phase, freqs):
    """Share of the light at each frequency ``(k, 2)`` cycles/pixel, by the direct Fourier sum."""
    h, w = phase.shape
    x, y = np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2
    u = np.exp(1j * phase.astype(float))
    return np.array([abs((np.exp(-2j * np.pi * fy * y)[:, None] * np.exp(-2j * np.pi * fx * x)[None, :] * u).sum()) ** 2
                     for fx, fy in freqs]) / (h * w) ** 2


def _traps(kind="G6", centre=(25.0, 10.0), theta=0.3):
    return Formation(kind).beads(centre[0], centre[1], theta)


def test_spot_powers_are_the_fourier_sums_and_uniform():
    eng = HologramEngine(OPTICS)
    traps = _traps()
    fr = eng.compute(traps)
    direct = _dft_powers(fr.phase_rad, eng.fourier.frequencies(traps))
    assert fr.spot_powers == pytest.approx(direct, rel=1e-3)
    assert fr.efficiency == pytest.approx(direct.sum(), rel=1e-3) and fr.efficiency > 0.8
    assert fr.uniformity > 0.99 and fr.iterations == EngineSettings().first_iterations


def test_unequal_powers_are_honoured():
    eng = HologramEngine(OPTICS)
    traps = _traps("G4")
    want = np.array([1.0, 2.0, 1.0, 0.5])
    fr = eng.compute(traps, want)
    got = fr.spot_powers / fr.spot_powers.sum()
    assert got == pytest.approx(want / want.sum(), rel=0.02)


def test_warm_frames_keep_the_pattern_and_a_translation_is_one_ramp():
    eng = HologramEngine(OPTICS)
    eng.compute(_traps(centre=(25.0, 10.0)))
    for k in range(1, 6):  # the formation drifts and turns a little each frame
        fr = eng.compute(_traps(centre=(25.0 + 0.2 * k, 10.0 + 0.1 * k), theta=0.3 + 0.02 * k))
        assert fr.iterations == EngineSettings().iterations and fr.uniformity > 0.99
    before = fr
    moved = _traps(centre=(25.0 + 0.2 * 5 + 0.6, 10.0 + 0.5 - 0.3), theta=0.3 + 0.1)
    fr = eng.compute(moved)
    assert fr.iterations == 0
    assert fr.spot_powers == pytest.approx(before.spot_powers)
    assert _dft_powers(fr.phase_rad, eng.fourier.frequencies(moved)) == pytest.approx(before.spot_powers, rel=1e-3)


def test_the_engine_refuses_what_the_slm_cannot_do():
    eng = HologramEngine(OPTICS, settings=EngineSettings(max_traps=4))
    with pytest.raises(RigLimitError, match="max_traps"):
        eng.compute(_traps("G6"))
    eng = HologramEngine(OPTICS)
    with pytest.raises(RigLimitError, match="slm_frequency"):
        eng.compute([[OPTICS.zero_order_um[0] + 0.6 * OPTICS.um_per_cycle, 10.0]])
    with pytest.raises(RigLimitError, match="zero_order_clearance_um"):
        eng.compute([[OPTICS.zero_order_um[0] + 1.0, OPTICS.zero_order_um[1]]])
    with pytest.raises(OptionError, match="256, 256"):
        HologramEngine(OPTICS, fourier=SlmOptics().fourier_map())
    with pytest.raises(OptionError, match="backend"):
        EngineSettings.from_mapping({"backend": "opencl"})


def test_the_addressable_field_is_inside_nyquist_and_off_the_zero_order():
    optics = SlmOptics()
    x0, y0, x1, y1 = optics.addressable_um()
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    fmap = optics.fourier_map()
    assert np.abs(fmap.frequencies(corners)).max() <= 0.5
    fmap.check(corners)  # no error
    assert fmap.positions(fmap.frequencies(corners)) == pytest.approx(corners)


def test_a_measured_map_is_used_as_given():
    s = 1.0 / OPTICS.um_per_cycle
    rot = np.deg2rad(3.0)
    fmap = FourierMap(((1.1 * s * np.cos(rot), -s * np.sin(rot)), (s * np.sin(rot), s * np.cos(rot))),
                      zero_order_um=(20.0, -8.0), shape=OPTICS.shape)
    eng = HologramEngine(OPTICS, fourier=fmap)
    traps = _traps("G3", centre=(20.0, 12.0))
    fr = eng.compute(traps)
    assert _dft_powers(fr.phase_rad, fmap.frequencies(traps)) == pytest.approx(fr.spot_powers, rel=1e-3)


@pytest.mark.parametrize("kind", ["G2", "G3", "G4", "G6"])
def test_efficiency_within_five_percent_of_slmsuite_wgs_kim(kind):
    pytest.importorskip("slmsuite")
    from cellgrip.holography.compare import compare_with_slmsuite

    row = compare_with_slmsuite(_traps(kind), OPTICS, iterations=30)
    assert row["efficiency"] >= 0.95 * row["slmsuite_efficiency"]
    assert row["uniformity"] > 0.97


def test_cupy_backend_where_a_gpu_is():
    cupy = pytest.importorskip("cupy")
    try:
        if cupy.cuda.runtime.getDeviceCount() == 0:
            pytest.skip("no GPU")
    except Exception:
        pytest.skip("no GPU")
    traps = _traps()
    a = HologramEngine(OPTICS).compute(traps)
    b = HologramEngine(OPTICS, settings=EngineSettings(backend="cupy")).compute(traps)
    assert b.spot_powers == pytest.approx(a.spot_powers, rel=1e-3)
