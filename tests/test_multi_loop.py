"""Several cells in one closed-loop episode: the shared rig, the coordination, the record, the CLI
and the harness kind, run as a user would."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studies.episodes import run_multi
from cellgrip.episode.multi_world import RigHub, simulated_multi_rig
from cellgrip.errors import ScenarioError
from cellgrip.formations import Formation
from cellgrip.multicell import MultiScenario

ROOT = Path(__file__).resolve().parents[1]


def _crossing() -> MultiScenario:
    """Two cells whose straight paths cross in the middle of an empty 100 × 60 µm field."""
    return MultiScenario.from_dict({
        "name": "crossing", "workspace": [0.0, 0.0, 100.0, 60.0],
        "cells": [{"start": [12.0, 14.0, 0.0], "goal": [88.0, 46.0, 0.0]},
                  {"start": [12.0, 46.0, 0.0], "goal": [88.0, 14.0, 0.0]}]})


def test_the_hub_sends_every_formation_in_one_command_and_hides_the_others():
    sc = _crossing()
    fs = [Formation("G4"), Formation("G3")]
    rig, index = simulated_multi_rig(sc, fs, seed=3)
    parts = [(f.beads(*s), np.full(f.n, 0.1)) for f, s in zip(fs, sc.starts)]
    hub = RigHub(rig, parts)
    for i, (f, s) in enumerate(zip(fs, sc.starts)):
        hub.believe(i, np.vstack([s[None, :2], f.beads(*s)]))
    moved = parts[1][0] + [0.2, 0.0]
    hub.stage(1, moved, parts[1][1])
    m0 = hub.read(0, None)
    m1 = hub.read(1, None)  # the same frame: no second read, no second command
    assert hub.frame_no == 1 and len(hub.applied_at) == 1
    positions, powers = rig.commanded_traps
    assert len(positions) == 7 and np.allclose(positions[4:], rig.limits.quantise(moved))
    assert np.allclose(powers, 0.1)
    # formation 0 sees its cell and 4 beads, not formation 1's cell and 3 beads
    assert len(m0.positions) == 5 and len(m1.positions) == 4
    near = np.hypot(*(m0.positions - sc.starts[1][:2]).T)
    assert near.min() > 5.0
    with pytest.raises(ValueError, match="formation 0 must command 4 traps"):
        hub.stage(0, moved, parts[1][1])


@pytest.mark.parametrize("method", ["prioritised", "pvd"])
def test_two_crossing_cells_are_carried_at_once_without_touching(method):
    res = run_multi(_crossing(), ["G4", "G4"], method, seed=2)
    rec = res.record
    assert rec.success, rec.detail
    assert rec.delivered == 2 and len(rec.per_cell) == 2
    assert rec.inter_formation_collisions == 0 and rec.min_formation_gap_um > 0.0
    assert rec.sequential_makespan_s is not None and rec.makespan_s < rec.sequential_makespan_s
    for cell in rec.per_cell:
        assert cell["true_final_cell_error_um"] < 1.5
    # one laser: both formations' power, Table II's G4 at 7 µm/s each
    assert rec.total_power_w == pytest.approx(1.2)
    json.dumps(rec.to_dict())


def test_sequential_moves_one_cell_after_the_other():
    res = run_multi(_crossing(), ["G4", "G4"], "sequential", seed=2)
    rec = res.record
    assert rec.success, rec.detail
    t0, t1 = (c["transport_time_s"] for c in rec.per_cell)
    first = int(np.argmin([t0, t1]))
    # the second cell leaves only once the first has arrived
    other = res.logs[1 - first]
    k = int(np.argmax(np.hypot(*(np.asarray(other.cell) - np.asarray(other.cell)[0]).T) > 3.0))
    assert other.t_s[k] > min(t0, t1) - 2.0
    assert rec.makespan_ratio == pytest.approx(rec.makespan_s / rec.sequential_makespan_s)


def test_a_budget_the_laser_cannot_give_is_refused():
    import planners
    from cellgrip.episode import EpisodeConfig
    from cellgrip.episode.multi import MultiEpisodeRunner

    planner = planners.MULTI.create("pvd")
    MultiEpisodeRunner(_crossing(), ["G6", "G6"], planner, seed=0)  # 2 × 1.0 W: the 2 W cap exactly
    with pytest.raises(ScenarioError, match="laser budget: formations G4\\+G4 need 3 W"):
        MultiEpisodeRunner(_crossing(), ["G4", "G4"], planner, EpisodeConfig(laser_power_w=1.5), seed=0)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "studies", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=900, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def test_cli_runs_a_multi_cell_scenario(tmp_path):
    (tmp_path / "two.toml").write_text(
        'workspace = [0.0, 0.0, 100.0, 60.0]\nsites = [[88.0, 46.0, 0.0], [88.0, 14.0, 0.0]]\n'
        '[[cells]]\nstart = [12.0, 14.0, 0.0]\n[[cells]]\nstart = [12.0, 46.0, 0.0]\nformation = "G3"\n')
    out = _cli("run", "two.toml", "--multi", "pvd", "--seed", "4", "--json", "rec.json", "--plot", "rec.png", "-q",
               cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    rec = json.loads((tmp_path / "rec.json").read_text())
    assert rec["method"] == "pvd" and rec["formations"] == ["G4", "G3"] and rec["success"]
    assert sorted(rec["assignment"]) == [0, 1] and rec["inter_formation_collisions"] == 0
    assert (tmp_path / "rec.png").stat().st_size > 10_000
    assert "2/2 cells delivered" in out.stdout


@pytest.mark.parametrize("args, message", [
    (["multi3", "--multi", "nosuch"], "unknown multi planner 'nosuch'"),
    (["multi3", "--cells", "7"], "cells must be an integer in [1, 3]"),
    (["fig5", "--multi", "pvd"], "--multi needs a multi-cell scenario"),
    (["multi3", "--formation", "G6"], "laser budget"),
    (["multi3", "--cell", "ellipse:3x2"], "--cell is for single-cell episodes"),
    (["multi3", "--multi", "pvd", "-M", "bogus=1"], "multi planner pvd: unknown option 'bogus'"),
])
def test_cli_bad_multi_input_exits_2_and_writes_nothing(tmp_path, args, message):
    out = _cli("run", *args, "--json", "rec.json", "-q", cwd=tmp_path)
    assert out.returncode == 2, out.stderr[-2000:]
    assert message in out.stderr
    assert not (tmp_path / "rec.json").exists()


def test_harness_kind_multi_checks_its_parameters():
    from cellgrip.errors import SpecError
    from studies.harness import parse_spec

    base = '[study]\nname = "m"\nkind = "multi"\n[grid]\nmethod = ["pvd", "prioritised"]\ncells = [2, 3]\n' \
           'seed = {start = 0, count = 2}\n[fixed]\nscenario = "multi3"\n'
    spec = parse_spec(base)
    assert len(list(spec.trials())) == 8
    with pytest.raises(SpecError, match="grid.cells"):
        parse_spec(base.replace("cells = [2, 3]", "cells = [2, 4]"))
    with pytest.raises(SpecError, match="unknown multi planner"):
        parse_spec(base.replace('"pvd"', '"nosuch"'))
    with pytest.raises(SpecError, match="method"):
        parse_spec(base.replace('method = ["pvd", "prioritised"]\n', ""))


def test_a_replan_too_close_to_a_reservation_lowers_the_separation():
    """A formation that drifted within the separation of another's reservation cannot start a
    plan with it: the replan tries half of it, then none."""
    from cellgrip.episode.multi import MultiEpisodeRunner
    from cellgrip.errors import NoPathError
    from cellgrip.multicell import MultiProblem, TimedPath

    class Picky:
        name = "picky"

        def __init__(self):
            self.seen = []

        def replan_one(self, problem, i, single, t0_s, reserved):
            self.seen.append(problem.separation_um)
            if problem.separation_um > 0.0:
                raise NoPathError("start_in_collision", "too close")
            return TimedPath.parked(single.scenario.start, t0_s)

    sc = _crossing()
    picky = Picky()
    runner = MultiEpisodeRunner(sc, ["G4", "G4"], picky, seed=0)
    runner.problem = MultiProblem(sc, runner.formations, clearance_um=2.0)
    single = runner.problem.single(0)
    timed = runner._replan_with_ladder(0, single, [None, TimedPath.parked(sc.starts[1])])
    assert picky.seen == [2.0, 1.0, 0.0] and timed.end_s == 0.0

    class Blocked(Picky):
        def replan_one(self, problem, i, single, t0_s, reserved):
            self.seen.append(problem.separation_um)
            raise NoPathError("exhausted", "no way")

    runner.planner = blocked = Blocked()
    with pytest.raises(NoPathError, match="no way"):
        runner._replan_with_ladder(0, single, [None, TimedPath.parked(sc.starts[1])])
    assert blocked.seen == [2.0]  # only a start too close is retried


def test_a_changed_reservation_that_meets_another_path_asks_it_to_replan():
    """A formation that stops (blocked, or its episode ended) where another's timed path still
    runs: that other one is asked to replan; one that stops out of the way changes nothing."""
    from types import SimpleNamespace

    import planners
    from cellgrip.episode.multi import MultiEpisodeRunner
    from cellgrip.multicell import MultiProblem, TimedPath

    sc = _crossing()
    coord = MultiEpisodeRunner(sc, ["G4", "G4"], planners.MULTI.create("pvd"), seed=0)
    coord.problem = MultiProblem(sc, coord.formations, clearance_um=2.0)
    coord.runners = [SimpleNamespace(index=k, active=True, replan_request=None) for k in range(2)]
    straight = TimedPath.at_full_speed([[12.0, 14.0, 0.0], [88.0, 14.0, 0.0]], 1.0, 0.25)
    for stop, asked in (([50.0, 45.0, 0.0], False), ([50.0, 24.0, 0.0], True)):
        coord.runners[0].replan_request = None
        coord.reserved = [straight, TimedPath.parked(stop, 0.0)]
        coord.clock.tau_s = 10.0
        coord._changed = {1}
        coord.check_reservations()
        assert (coord.runners[0].replan_request is not None) is asked, stop
    assert "from cell 1's new one" in coord.runners[0].replan_request
    assert coord.runners[1].replan_request is None  # (the one that changed is not asked)


def test_cli_plans_a_multi_cell_scenario(tmp_path):
    out = _cli("plan", "multi3", "--multi", "pvd", "--clearance", "2", "--out", "plan.json", "--plot", "plan.png",
               cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["method"] == "pvd" and len(plan["paths"]) == 3
    assert plan["makespan_s"] <= 0.6 * plan["sequential_makespan_s"]
    assert "valid" in out.stdout and "sequential baseline" in out.stdout
    assert (tmp_path / "plan.png").stat().st_size > 10_000
    bad = _cli("plan", "fig5", "--multi", "pvd", cwd=tmp_path)
    assert bad.returncode == 2 and "--multi needs a multi-cell scenario" in bad.stderr
