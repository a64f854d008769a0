"""The SLM switch model (cellgrip.sim.slm) and the stored hologram table it reads (no slmsuite needed)."""

import math

import pytest

from cellgrip.holography import TABLE
from cellgrip.sim.slm import SlmSwitching, mean_switch_profile


def test_stored_table_has_its_settings_and_every_formation():
    assert TABLE["settings"]["slm_pixels"] == 512 and TABLE["settings"]["method"] == "WGS-Kim"
    assert set(TABLE["formations"]) == {"G2", "G3", "G4", "G6"}
    for st in TABLE["formations"].values():
        assert 0.75 < st["weakest_efficiency"] <= st["efficiency"] < 0.95
    s, inten, prog = mean_switch_profile()
    assert inten[0] == inten[-1] == 1.0 and inten.min() < 0.5
    assert prog[0] == 0.0 and prog[-1] == 1.0


def test_slm_switching_schedule():
    sw = SlmSwitching(0.010)
    assert sw.tau_s == pytest.approx(0.010 / math.log(9))
    sched = sw.schedule()
    assert sched[-1] == (pytest.approx(sw.duration_s), 1.0, 1.0)
    assert sw.duration_s < 1 / 15
    starts = [t for t, _, _ in sched]
    assert starts == sorted(starts) and starts[0] == 0.0
    stages = sw.stages_between([[0.0, 0.0]], [[1.0, 0.0]])
    xs = [q[0, 0] for _, q, _ in stages]
    assert xs[-1] == 1.0 and all(0.0 <= x <= 1.0 for x in xs)
    with pytest.raises(ValueError, match="response_time_s"):
        SlmSwitching(0.0)
