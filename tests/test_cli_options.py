"""``cellgrip options KIND NAME`` and the declared planner options behind it."""

import pytest

import planners
from cellgrip.errors import OptionError
from cellgrip.options import options_table
from cellgrip.estimation import REGISTRY as ESTIMATORS



@pytest.mark.parametrize("name", ["astar", "rrtstar", "prmstar", "prm", "trajopt"])
def test_every_planner_declares_its_options(name):
    settings = planners.REGISTRY.settings(name)
    names = settings.names()
    assert "max_iterations" in names  # one name for the iteration limit
    assert not {"max_expansions", "max_iter", "tol"} & set(names)
    assert settings.from_mapping({}).to_dict() == {n: d for n, d, _ in settings.declared()}
    with pytest.raises(OptionError, match=f"planner {name}: unknown option 'bogus'"):
        settings.from_mapping({"bogus": 1})
    with pytest.raises(OptionError, match="max_iterations must be an integer >= 1"):
        settings.from_mapping({"max_iterations": 0})


def test_options_accept_numpy_integers_and_reject_bools():
    import numpy as np

    s = planners.REGISTRY.settings("astar").from_mapping({"headings": np.int64(16), "max_iterations": np.int32(9)})
    assert s.headings == 16 and type(s.headings) is int and s.max_iterations == 9
    with pytest.raises(OptionError, match="headings"):
        planners.REGISTRY.settings("astar").from_mapping({"headings": True})


def test_cli_prints_the_planner_table(run_cli):
    r = run_cli("options", "planner", "astar")
    assert r.returncode == 0, r.stderr
    assert options_table(planners.REGISTRY.settings("astar")) in r.stdout
    for word in ("resolution_um", "headings", "one of 4, 8, 16", "max_iterations"):
        assert word in r.stdout
    r = run_cli("options", "planner")
    assert r.returncode == 0 and r.stdout.split() == planners.available()


@pytest.mark.parametrize("args,needle", [
    (("options", "gizmo", "astar"), "unknown component kind 'gizmo'"),
    (("options", "planner", "nope"), "unknown planner 'nope'"),
])
def test_cli_unknown_kind_or_name_is_one_line_exit_2(run_cli, args, needle):
    r = run_cli(*args)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_plan_and_run_help_point_to_options(run_cli):
    for cmd in ("plan", "run"):
        r = run_cli(cmd, "--help")
        assert r.returncode == 0 and "cellgrip options planner" in r.stdout


def test_cli_prints_the_controller_table(run_cli):
    from cellgrip.control import REGISTRY

    r = run_cli("options", "controller", "rules")
    assert r.returncode == 0, r.stderr
    assert options_table(REGISTRY.settings("rules")) in r.stdout


def test_cli_prints_the_estimator_table(run_cli):
    r = run_cli("options", "estimator", "kalman")
    assert r.returncode == 0, r.stderr
    assert options_table(ESTIMATORS.settings("kalman")) in r.stdout
