"""The Table II ablation: a harness study (studies/specs/table2-ablation.toml) and its analysis
over the store (studies/table2_ablation.py), on a tiny protocol."""

import math
from pathlib import Path

import pytest

from cellgrip.errors import OptionError
from cellgrip.formations import KINDS, Formation
from cellgrip.physics import HOLOGRAM_MODELS
from cellgrip.sim.transport import TransportSpec, run_transport
from studies import table2_ablation as abl
from studies.harness import load_spec, parse_spec, run_study

SPEC = Path(__file__).resolve().parents[1] / "studies" / "specs" / "table2-ablation.toml"

TINY = """
[study]
name = "tiny-ablation"
kind = "transport"
[grid]
formation = ["G2", "G3", "G4", "G6"]
speed_um_s = [7.0, 10.0]
object_kind = ["bead"]
[fixed]
distance_um = 4.0
[bisection]
seeds = 1
required = 1
rel_tol = 0.1
"""


def test_shipped_spec_is_a_study_of_exactly_the_sets_mechanisms():
    spec = load_spec(SPEC)
    assert spec.kind == "transport" and spec.bisection.required == 9 and len(spec.bisection.seeds) == 10
    points = spec.points()
    assert len(points) == 4 * 3 * 12 and all(p["distance_um"] == 100.0 for p in points)
    assert not any("formation_heading_deg" in p for p in points)  # the old points keep their trial keys
    turned = parse_spec(abl.TURNED_SPEC)  # G3 at 60° and G4 at 45°, two sets, three speeds
    assert turned.name == abl.TURNED_STUDY and (turned.bisection, turned.fixed) == (spec.bisection, spec.fixed)
    extra = turned.points()
    assert len(extra) == 2 * 3 * 2
    assert all(p["formation_heading_deg"] == abl.TURNED_HEADINGS[p["formation"]] != 0 for p in extra)
    assert ({abl.simulation_key(p) for p in points + extra}
            == {abl.simulation_key(s, k) for s in abl.MECHANISM_SETS for k in KINDS})
    sets = {s["name"]: s for s in abl.MECHANISM_SETS}
    for s in sets.values():
        if "twin" in s:  # a turned set is its twin but for the headings of G3 and G4
            twin = sets[s["twin"]]
            assert {k: abl.simulation_key(s, k) for k in ("G2", "G6")} == {k: abl.simulation_key(twin, k) for k in ("G2", "G6")}
            assert all(abl.simulation_key(s, k)[:-1] == abl.simulation_key(twin, k)[:-1] for k in KINDS)
    names = [s["name"] for s in abl.MECHANISM_SETS]
    assert "baseline" in names and len(names) == len(set(names))
    assert all(s["hologram"] in HOLOGRAM_MODELS for s in abl.MECHANISM_SETS)


def test_tiny_ablation_shares_searches_between_hologram_models(tmp_path):
    store = tmp_path / "abl.db"
    run_study(parse_spec(TINY), store, progress=False)
    res, missing = abl.analyse(store)
    assert set(res) == {"bead", "bead+hologram"}  # the sets of the simulated bead, instant SLM, beads above
    assert missing["baseline"] == "not in the study's grid" and len(missing) == len(abl.MECHANISM_SETS) - 2
    fitted, computed = res["bead"], res["bead+hologram"]
    # the same transports: only the power split differs
    assert computed["result"]["per_trap_sample_power_w"] == fitted["result"]["per_trap_sample_power_w"]
    assert computed["result"]["runs"] == fitted["result"]["runs"] > 0
    assert computed["result"]["min_power_w"] != fitted["result"]["min_power_w"]
    s = computed["summary"]
    assert s["hologram_loss_per_spot"] == 0.0 and 0 < s["sample_efficiency"] <= 1
    assert 0 <= s["ordering_speeds"] <= 2 and 0 <= s["within_2x"] <= s["entries"] == 8
    assert s["geometric_mean_factor"] >= 1.0
    assert set(s["p10_over_p7"]) == {"G2", "G3", "G4", "G6"} and all(r > 0 for r in s["p10_over_p7"].values())
    # the summary counts this set's own Table II: recounted from its minimum powers and ratios
    r = computed["result"]
    mp, ratios = r["min_power_w"], [x for k in ("G2", "G3", "G4", "G6") for x in r["ratio_to_paper"][k]]
    assert s["entries"] == len(ratios) and s["within_2x"] == sum(0.5 <= x <= 2.0 for x in ratios) == 7
    assert s["ordering_speeds"] == sum(mp["G2"][i] < mp["G3"][i] < mp["G4"][i] < mp["G6"][i] for i in (0, 1)) == 0
    assert s["geometric_mean_factor"] == pytest.approx(math.exp(sum(abs(math.log(x)) for x in ratios) / 8), rel=1e-12)
    assert s["geometric_mean_factor"] > fitted["summary"]["geometric_mean_factor"] > 1.0  # β fits better
    assert s["p10_over_p7"] == pytest.approx({k: mp[k][1] / mp[k][0] for k in mp}, rel=1e-12)
    # a hologram model scales each formation's power by a constant: the speed law is the same
    assert s["p10_over_p7"] == pytest.approx(fitted["summary"]["p10_over_p7"], rel=1e-9)
    assert (s["sample_efficiency"], s["rms_log_error"]) == (r["calibration"]["sample_efficiency"],
                                                            r["calibration"]["rms_log_error"])
    cal = fitted["result"]["calibration"]  # β fitted: never worse than β = 0
    assert cal["hologram"] == "per_spot_loss" and cal["rms_log_error"] <= cal["one_constant"]["rms_log_error"] + 1e-12
    text = abl.save(tmp_path / "out", res, missing)
    assert (tmp_path / "out" / "ablation.json").exists() and "| bead+hologram |" in text and "not fitted: baseline" in text
    assert abl.main([str(store), "--out", str(tmp_path / "o2"), "--sets", "bead"]) == 0
    assert "| bead |" in (tmp_path / "o2" / "ablation.md").read_text()


def test_bad_requests_name_what_is_wrong(tmp_path, capsys):
    with pytest.raises(OptionError, match="friction"):
        abl.analyse(tmp_path / "none.db", only={"friction"})
    with pytest.raises(OptionError, match="no such file"):
        abl.analyse(tmp_path / "none.db")
    assert abl.main([str(tmp_path / "none.db")]) == 2 and "error:" in capsys.readouterr().err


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


def test_transport_with_a_turned_g4_has_beads_on_the_axis_and_runs():
    spec = TransportSpec("G4", 7.0, distance_um=2.0, formation_heading_deg=45)
    form = spec.formation()
    c = form.contact
    assert spec.formation_heading_deg == 45.0 and form.heading_deg == 45.0
    offsets = form.body_offsets()
    for target in ((c, 0.0), (-c, 0.0), (0.0, c), (0.0, -c)):  # one leading, one trailing on the axis
        assert min(math.hypot(x - target[0], y - target[1]) for x, y in offsets) < 1e-9
    res = run_transport(spec, 0.05, seed=0)
    assert res.outcome in ("goal_reached", "bead_lost", "cell_left_gripper") and res.time_s > 0
    # heading 0 is Table I's pattern and the same transport as without the option
    plain = TransportSpec("G4", 7.0, distance_um=2.0)
    assert (TransportSpec("G4", 7.0, distance_um=2.0, formation_heading_deg=0.0).formation().body_offsets()
            == Formation("G4").body_offsets()).all()
    assert run_transport(TransportSpec("G4", 7.0, distance_um=2.0, formation_heading_deg=0.0), 0.05, seed=0) == \
        run_transport(plain, 0.05, seed=0)


TINY_HEIGHT = TINY.replace('object_kind = ["bead"]', 'object_kind = ["bead"]\nbeads_at_object_height = [true]')
TINY_TURNED = TINY_HEIGHT.replace('name = "tiny-ablation"', f'name = "{abl.TURNED_STUDY}"').replace(
    'formation = ["G2", "G3", "G4", "G6"]', 'formation = ["G3", "G4"]\nformation_heading_deg = [60.0, 45.0]') + """
[[exclude]]
formation = "G3"
formation_heading_deg = 45.0
[[exclude]]
formation = "G4"
formation_heading_deg = 60.0
"""


def test_turned_set_takes_g2_g6_from_its_twin_and_g3_g4_from_the_side_study(tmp_path):
    store = tmp_path / "abl.db"
    run_study(parse_spec(TINY_HEIGHT), store, progress=False)
    res, missing = abl.analyse(store, only={"bead+hologram+height", "bead+hologram+height+turned"})
    assert set(res) == {"bead+hologram+height"} and "--run-turned" in missing["bead+hologram+height+turned"]
    run_study(parse_spec(TINY_TURNED), store, progress=False, side=True)
    res, missing = abl.analyse(store, only={"bead+hologram+height", "bead+hologram+height+turned"})
    assert not missing
    twin, turned = (res[n]["result"] for n in ("bead+hologram+height", "bead+hologram+height+turned"))
    pt, pu = twin["per_trap_sample_power_w"], turned["per_trap_sample_power_w"]
    assert pt["G2"] == pu["G2"] and pt["G6"] == pu["G6"]
    assert turned["protocol"]["formation_heading_deg"] == abl.TURNED_HEADINGS
    s = res["bead+hologram+height+turned"]["summary"]
    assert len(s["order"]) == 2 and all(sorted(o.split(" < ")) == sorted(KINDS) for o in s["order"])
    text = abl.format_table(res)
    assert "| bead+hologram+height | 0° / 0° |" in text and "| bead+hologram+height+turned | 60° / 45° |" in text
    # a side study with another protocol is refused
    store2 = tmp_path / "abl2.db"
    run_study(parse_spec(TINY_HEIGHT), store2, progress=False)
    run_study(parse_spec(TINY_TURNED.replace("rel_tol = 0.1", "rel_tol = 0.2")), store2, progress=False, side=True)
    with pytest.raises(OptionError, match="another protocol"):
        abl.analyse(store2)
