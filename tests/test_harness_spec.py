"""Study specs: every bad-spec case stops with one line naming the key; grid expansion, exclusions, keys."""

from __future__ import annotations

import pytest

from cellgrip.errors import SpecError
from studies.harness import Trial, load_spec, parse_spec, trial_key

GOOD = """
[study]
name = "t"
kind = "plan"
[grid]
planner = ["astar", "rrtstar"]
formation = ["G2", "G4"]
seed = {start = 0, count = 3}
[fixed]
scenario = "open"
time_limit_s = 0.2
[options.planner.astar]
headings = 8
[[exclude]]
planner = "astar"
formation = "G2"
"""


def _replace(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


def test_grid_expansion_exclusion_and_options():
    spec = parse_spec(GOOD)
    trials = spec.trials()
    combos = {(t.params["planner"], t.params["formation"]) for t in trials}
    assert combos == {("astar", "G4"), ("rrtstar", "G2"), ("rrtstar", "G4")}
    assert len(trials) == 9 and len({t.key for t in trials}) == 9
    astar = [t for t in trials if t.params["planner"] == "astar"]
    assert all(t.params["planner_options"] == {"headings": 8} for t in astar)
    # options of a component go only to the trials that use it
    assert all("planner_options" not in t.params for t in trials if t.params["planner"] == "rrtstar")
    assert [t.params["seed"] for t in astar] == [0, 1, 2]


def test_option_sweep_in_the_grid():
    text = _replace('planner = ["astar", "rrtstar"]', 'planner = ["astar"]\n"options.planner.astar.headings" = [4, 16]')
    text = text.replace('[[exclude]]\nplanner = "astar"\nformation = "G2"\n', "").replace("[options.planner.astar]\nheadings = 8\n", "")
    spec = parse_spec(text)
    assert sorted({t.params["planner_options"]["headings"] for t in spec.trials()}) == [4, 16]


def test_keys_are_stable_and_canonical():
    # a fixed expected value: the key depends only on the canonical parameters (no path, host, order)
    params = {"planner": "astar", "formation": "G4", "scenario": "open", "seed": 0}
    import hashlib

    text = '{"kind":"plan","params":{"formation":"G4","planner":"astar","scenario":"open","seed":0}}'
    assert trial_key("plan", params) == hashlib.sha256(text.encode()).hexdigest()[:20] == "164fee7591c18ce0138f"
    assert Trial("plan", dict(reversed(list(params.items())))).key == trial_key("plan", params)
    a = parse_spec(GOOD.replace("time_limit_s = 0.2", "time_limit_s = 1"))
    b = parse_spec(GOOD.replace("time_limit_s = 0.2", "time_limit_s = 1.0"))
    assert [t.key for t in a.trials()] == [t.key for t in b.trials()]  # 1 and 1.0 are the same float
    reordered = GOOD.replace('formation = ["G2", "G4"]\n', "").replace("[grid]\n", '[grid]\nformation = ["G2", "G4"]\n')
    assert {t.key for t in parse_spec(reordered).trials()} == {t.key for t in parse_spec(GOOD).trials()}


BAD = [
    ("unknown top-level table", GOOD + "\n[sweep]\nx = 1\n", "unknown key 'sweep'"),
    ("unknown study key", _replace('kind = "plan"', 'kind = "plan"\nworkers = 2'), "study.workers"),
    ("missing kind", _replace('kind = "plan"\n', ""), "study.kind: missing"),
    ("bad kind", _replace('kind = "plan"', 'kind = "race"'), "study.kind"),
    ("unknown grid parameter", _replace("[grid]\n", '[grid]\nplaner = ["astar"]\n'), "grid.planer: unknown parameter"),
    ("unknown fixed parameter", _replace("[fixed]\n", "[fixed]\nspeed = 3\n"), "fixed.speed: unknown parameter"),
    ("unknown planner", _replace('["astar", "rrtstar"]', '["astar", "rrtstarr"]'), "grid.planner: unknown planner 'rrtstarr'"),
    ("unknown formation", _replace('["G2", "G4"]', '["G2", "G5"]'), "grid.formation: unknown formation 'G5'"),
    ("unknown scenario", _replace('scenario = "open"', 'scenario = "nowhere"'), "fixed.scenario"),
    ("unknown option", _replace("headings = 8", "headingz = 8"), "options.planner.astar"),
    ("option out of range", _replace("headings = 8", "headings = 7"), "options.planner.astar"),
    ("option of an unknown component", _replace("[options.planner.astar]", "[options.planner.dijkstra]"), "options.planner.dijkstra"),
    ("value out of range", _replace("time_limit_s = 0.2", "time_limit_s = 0.2\nclearance_um = -1.0"), "clearance_um"),
    ("wrong type", _replace("time_limit_s = 0.2", 'time_limit_s = "fast"'), "fixed.time_limit_s: must be a number"),
    ("empty list", _replace('formation = ["G2", "G4"]', "formation = []"), "grid.formation: empty list"),
    ("scalar in grid", _replace('formation = ["G2", "G4"]', 'formation = "G2"'), "grid.formation: must be a list"),
    ("duplicate value", _replace('formation = ["G2", "G4"]', 'formation = ["G2", "G2"]'), "grid.formation: value 'G2' given twice"),
    ("in grid and fixed", _replace('scenario = "open"', 'scenario = "open"\nformation = "G2"'), "fixed.formation: also in [grid]"),
    ("bad seed range", _replace("seed = {start = 0, count = 3}", "seed = {start = 0, count = 0}"), "grid.seed"),
    ("exclude unknown key", _replace('formation = "G2"\n', 'formation = "G2"\nscenario = "open"\n'), "exclude[0].scenario"),
    ("exclude unknown value", _replace('planner = "astar"\nformation', 'planner = "prm"\nformation'), "exclude[0].planner: 'prm'"),
    ("everything excluded", _replace('planner = "astar"\nformation = "G2"', 'planner = ["astar", "rrtstar"]'), "empty grid"),
    ("missing required", _replace('scenario = "open"\n', ""), "grid.scenario: missing"),
    ("not TOML", "[study\nname=", "not valid TOML"),
    ("bisection on a plan study", GOOD + "\n[bisection]\nseeds = 3\n", "bisection: only transport"),
]


@pytest.mark.parametrize("case, text, fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_is_one_line_naming_the_key(case, text, fragment):
    with pytest.raises(SpecError) as err:
        parse_spec(text, source="s.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("s.toml: ")
    assert fragment in msg, msg


def test_bad_controller_option_and_episode_values():
    text = """
[study]
name = "e"
kind = "episode"
[grid]
formation = ["G3"]
[fixed]
planner = "astar"
controller = "rules"
scenario = "open"
%s
"""
    with pytest.raises(SpecError, match="options.controller.rules"):
        parse_spec(text % "[options.controller.rules]\nl_th_um = -1.0")
    with pytest.raises(SpecError, match="options.estimator.kalman"):
        parse_spec(text % "[options.estimator.kalman]\nnonsense = 1.0")
    with pytest.raises(SpecError, match="camera.noise_um"):
        parse_spec(text % '"camera.noise_um" = "loud"')
    with pytest.raises(SpecError, match="grid.controller: unknown controller"):
        parse_spec(text.replace('controller = "rules"\n', "").replace('formation = ["G3"]', 'formation = ["G3"]\ncontroller = ["pid"]') % "")
    spec = parse_spec(text % '"camera.noise_um" = 0.05\nflow_um_s = [0.5, 0]\ntimeout_s = 5')
    t = spec.trials()[0]
    assert t.params["camera.noise_um"] == 0.05 and t.params["flow_um_s"] == [0.5, 0.0] and t.params["timeout_s"] == 5.0


def test_shipped_specs_are_valid():
    from pathlib import Path

    specs = sorted((Path(__file__).resolve().parent.parent / "studies" / "specs").glob("*.toml"))
    assert {p.stem for p in specs} >= {"planner-comparison", "controller-comparison", "table2", "formation-selection"}
    for p in specs:
        spec = load_spec(p)
        assert spec.points(), p


def test_cli_bad_spec_exits_2_with_one_line(run_cli, tmp_path):
    (tmp_path / "bad.toml").write_text(_replace('["G2", "G4"]', '["G2", "G9"]'))
    r = run_cli("study", "run", "bad.toml", "--store", "s.db")
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "grid.formation" in lines[0], r.stderr
    assert not (tmp_path / "s.db").exists()  # stopped before the store was touched


def test_transport_spacing_is_a_parameter_checked_against_table_one():
    """A transport study can sweep the formation's spacing; a spacing outside Table I's valid
    range stops the spec with the key and the range; the run uses the spacing."""
    from cellgrip.sim.transport import run_transport
    from studies.harness.params import transport_inputs

    text = """
[study]
name = "spacing"
kind = "transport"
[grid]
formation = ["G4"]
spacing_um = [%s]
[fixed]
speed_um_s = 5.0
distance_um = 2.0
per_trap_sample_w = 0.01
"""
    spec = parse_spec(text % "5.0, 6.5")
    pts = spec.points()
    assert [p["spacing_um"] for p in pts] == [5.0, 6.5] and len({spec.trial(p).key for p in pts}) == 2
    ts, power, seed, physics = transport_inputs(pts[1])
    assert ts.formation(ts.physics(physics)).spacing == 6.5
    assert run_transport(ts, power, seed, physics).time_s > 0
    with pytest.raises(SpecError, match=r"grid\.spacing_um: .*spacing of G4 must be in \["):
        parse_spec(text % "1.0")
