"""The Table II ablation over mechanism sets (studies/table2_ablation.py) on a tiny protocol."""

import math
from pathlib import Path

import pytest

from cellgrip.errors import OptionError
from studies import table2_ablation as abl

SPEC = Path(__file__).resolve().parents[1] / "studies" / "specs" / "table2-ablation.toml"


def test_shipped_spec_loads_and_names_every_mechanism():
    spec = abl.load_spec(SPEC)
    names = [s["name"] for s in spec["sets"]]
    assert "baseline" in names and len(names) == len(set(names))
    for s in spec["sets"]:
        p = abl.params_for(s)
        assert p.hologram == s.get("hologram", "per_spot_loss")


def test_bad_spec_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[set]]\nname = "x"\nfriction = true\n')
    with pytest.raises(OptionError, match="friction"):
        abl.load_spec(bad)
    bad.write_text('[protocol]\nseed = 3\n[[set]]\nname = "x"\n')
    with pytest.raises(OptionError, match="seed"):
        abl.load_spec(bad)


def test_tiny_ablation_shares_bisections_between_hologram_models(tmp_path):
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(
        "[protocol]\nseeds = 1\nrequired = 1\ndistance_um = 4.0\nrel_tol = 0.1\nspeeds = [7.0, 10.0]\n"
        '[[set]]\nname = "fitted"\nobject = "bead"\nhologram = "per_spot_loss"\n'
        '[[set]]\nname = "computed"\nobject = "bead"\nhologram = "computed"\n')
    res = abl.run(abl.load_spec(spec_path), workers=1, progress=lambda *_: None)
    fitted, computed = res["fitted"], res["computed"]
    assert computed["result"]["runs"] == 0  # the same transports: only the power split is redone
    assert computed["result"]["per_trap_sample_power_w"] == fitted["result"]["per_trap_sample_power_w"]
    s = computed["summary"]
    assert s["hologram_loss_per_spot"] == 0.0 and 0 < s["sample_efficiency"] <= 1
    assert 0 <= s["ordering_speeds"] <= 2 and 0 <= s["within_2x"] <= s["entries"] == 8
    assert s["geometric_mean_factor"] >= 1.0
    assert set(s["p10_over_p7"]) == {"G2", "G3", "G4", "G6"} and all(r > 0 for r in s["p10_over_p7"].values())
    text = abl.save(tmp_path / "out", res)
    assert (tmp_path / "out" / "ablation.json").exists() and "| computed |" in text
    assert abl.load_reuse(tmp_path / "out" / "ablation.json", {"seeds": 1})[("bead", 0.0, False)]


def test_summary_counts_ordering_and_factor():
    result = {
        "speeds_um_s": [7.0, 10.0],
        "min_power_w": {"G2": [0.2, 0.5], "G3": [0.4, 0.8], "G4": [0.6, 1.0], "G6": [0.5, 2.0]},
        "ratio_to_paper": {"G2": [1.0, 1.0], "G3": [1.0, 1.0], "G4": [1.0, 1.0], "G6": [0.5, 1.0 / 3.0]},
        "calibration": {"sample_efficiency": 0.03, "hologram_loss_per_spot": 0.0, "rms_log_error": 0.1},
    }
    s = abl.summarise(result)
    assert s["ordering_speeds"] == 1  # G6 < G4 at 7 µm/s
    assert s["within_2x"] == 7
    assert s["geometric_mean_factor"] == pytest.approx(math.exp((math.log(2) + math.log(3)) / 8))
    assert s["p10_over_p7"]["G2"] == pytest.approx(2.5)
