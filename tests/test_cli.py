"""The ``cellgrip`` command as a user runs it: a subprocess in a temporary folder."""

import json

import pytest

from cellgrip import Formation, PlanningProblem, load_scenario, validate_plan
from cellgrip.planning import Plan


def test_help_everywhere(run_cli):
    for args in ([], ["plan"], ["figures"], ["figures", "fig5"], ["demo"]):
        r = run_cli(*args, "--help")
        assert r.returncode == 0, r.stderr
        assert "usage:" in r.stdout


def test_plan_writes_json_and_plot(run_cli, tmp_path):
    r = run_cli("plan", "fig5", "--formation", "G3", "--out", "plan.json", "--plot", "plan.png")
    assert r.returncode == 0, r.stderr
    assert "Eq. 6 cost" in r.stdout
    data = json.loads((tmp_path / "plan.json").read_text())
    assert data["formation"] == "G3" and data["planner"] == "astar"
    assert (tmp_path / "plan.png").stat().st_size > 10_000
    plan = Plan.from_dict(data)
    validate_plan(PlanningProblem(load_scenario("fig5"), Formation("G3")), plan)


def test_plan_options_reach_the_planner(run_cli, tmp_path):
    r = run_cli("plan", "open", "-f", "G6", "-O", "headings=8", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["formation"] == "G6"
    r = run_cli("plan", "open", "-O", "no_such_option=3", "--out", "p.json")
    assert r.returncode == 2
    assert "no_such_option" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "p.json").exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["plan", "missing.toml"], "not found"),
        (["plan", "bad.toml"], "speed_um_s must be > 0"),
        (["plan", "open", "--formation", "G5"], "invalid choice"),
        (["plan", "open", "--clearance", "-1"], "clearance_um must be"),
        (["plan", "open", "--planner", "nope"], "unknown planner 'nope'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run_cli, tmp_path, args, needle):
    (tmp_path / "bad.toml").write_text(load_scenario("open").to_toml().replace("speed_um_s = 1.0", "speed_um_s = -1.0"))
    r = run_cli(*args, "--out", "plan.json", "--plot", "plan.png")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "plan.json").exists() and not (tmp_path / "plan.png").exists()
    assert [p.name for p in tmp_path.iterdir()] in (["bad.toml"], [])


def test_blocked_scenario_exits_1_with_the_reason(run_cli, tmp_path):
    r = run_cli("plan", "blocked", "--out", "plan.json")
    assert r.returncode == 1
    assert "no path" in r.stderr and "exhausted" in r.stderr
    assert not (tmp_path / "plan.json").exists()


def test_figures_fig2(run_cli, tmp_path):
    r = run_cli("figures", "fig2", "--out", "figs")
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "figs" / "fig2.json").read_text())
    assert set(data["formations"]) == {"G2", "G3", "G4", "G6"}
    assert (tmp_path / "figs" / "fig2.png").exists()
    assert "G3" in r.stdout


def test_run_takes_the_flow_from_the_scenario_dynamics(run_cli, tmp_path):
    """``[dynamics] flow_um_s`` is the default of ``--flow``: same configuration hash as passing it."""
    s = load_scenario("open").replace(flow_um_s=(0.3, 0.0), name="openflow")
    (tmp_path / "flow.toml").write_text(s.to_toml())
    hashes = {}
    for label, extra in (("scenario", []), ("explicit", ["--flow", "0.3", "0"]), ("none", ["--flow", "0", "0"])):
        r = run_cli("run", "flow.toml", "-f", "G6", "--timeout", "2", "--quiet", "--json", f"{label}.json", *extra)
        assert r.returncode == 1, r.stderr  # a 2 s budget ends in a timeout
        hashes[label] = json.loads((tmp_path / f"{label}.json").read_text())["config_hash"]
    assert hashes["scenario"] == hashes["explicit"] != hashes["none"]
