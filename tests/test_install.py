"""The built wheel alone works: installed into a fresh virtual env outside the checkout, its
``cellgrip`` command plans, runs an episode and a study, and finds its scenarios, study specs and
data files from any folder.

The wheel is built from a copy of the checkout (so no stale ``build/`` folder reaches it), the
dependencies come from the package index, and every command runs with the new env's ``bin`` first
on ``PATH``, no ``PYTHONPATH``, no outer virtual env and the working folder another temporary one.
Marked ``slow`` and ``install``: ``make test`` runs it (``-m "not slow or install"``). It takes
about 6 minutes on 2 busy cores, most of it installing the dependencies and numba's first compile.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.slow, pytest.mark.install]

IGNORED = shutil.ignore_patterns(".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__", "*.pyc",
                                 ".pytest_cache", ".numba_cache", "*.db")

TINY_SPEC = """\
[study]
name = "install-check"
kind = "plan"
[grid]
formation = ["G4", "G6"]
[fixed]
planner = "astar"
scenario = "open"
seed = 0
"""

PROBE = """\
import json
from importlib import resources
import cellgrip, studies
from cellgrip.control.mpc_model import FITTED_GAINS
from cellgrip.holography import TABLE
from cellgrip.scenario import list_shipped, load_scenario
print(json.dumps({
    "cellgrip": cellgrip.__file__, "studies": studies.__file__,
    "shipped": list_shipped(), "fig5": load_scenario("fig5").name,
    "spec": (resources.files("studies") / "specs" / "table2.toml").read_text(encoding="utf-8"),
    "hologram_kinds": sorted(TABLE["formations"]), "mpc_kinds": sorted(FITTED_GAINS),
}))
"""


def _clean_env(venv: Path) -> dict[str, str]:
    """The environment without the outer virtual env or PYTHONPATH, ``venv/bin`` first on PATH."""
    outer = Path(sys.prefix).resolve()
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "PYTHONUSERBASE")}
    path = [p for p in env.get("PATH", "").split(os.pathsep)
            if p and not Path(p).resolve().is_relative_to(outer) and not Path(p).resolve().is_relative_to(ROOT)]
    env["PATH"] = os.pathsep.join([str(venv / "bin"), *path])
    env["PYTHONNOUSERSITE"] = "1"
    env["MPLBACKEND"] = "Agg"
    return env


def _run(cmd, cwd: Path, env=None, timeout: float = 900) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} exited {r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    assert not tmp_path.resolve().is_relative_to(ROOT)
    times: dict[str, float] = {}
    t0 = time.perf_counter()

    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=IGNORED)
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", wheels, src], cwd=tmp_path)
    (wheel,) = wheels.glob("cellgrip-*.whl")
    times["build"] = time.perf_counter() - t0

    venv = tmp_path / "venv"
    env = _clean_env(venv)
    _run([sys.executable, "-m", "venv", venv], cwd=tmp_path, env=env)
    _run([venv / "bin" / "python", "-m", "pip", "install", "--quiet", wheel], cwd=tmp_path, env=env)
    times["install"] = time.perf_counter() - t0 - times["build"]

    work = tmp_path / "elsewhere"
    work.mkdir()
    probe = json.loads(_run([venv / "bin" / "python", "-c", PROBE], cwd=work, env=env).stdout)
    site = (venv / "lib").resolve()
    assert Path(probe["cellgrip"]).resolve().is_relative_to(site), probe["cellgrip"]
    assert Path(probe["studies"]).resolve().is_relative_to(site), probe["studies"]
    assert {"fig5", "open", "cluttered", "narrow", "blocked"} <= set(probe["shipped"])
    assert probe["fig5"] == "fig5"
    assert "[study]" in probe["spec"] and 'name = "table2"' in probe["spec"]
    assert probe["hologram_kinds"] == probe["mpc_kinds"] == ["G2", "G3", "G4", "G6"]

    cellgrip = venv / "bin" / "cellgrip"
    t = time.perf_counter()
    plan = _run([cellgrip, "plan", "fig5", "-f", "G4"], cwd=work, env=env).stdout
    assert "fig5: G4: 4 beads" in plan and "planner astar:" in plan and "Eq. 6 cost" in plan, plan
    times["plan"] = time.perf_counter() - t

    t = time.perf_counter()
    run = _run([cellgrip, "run", "open", "-f", "G4", "--seed", "0"], cwd=work, env=env).stdout
    assert "G4 goal_reached" in run and "seed 0" in run, run
    times["run"] = time.perf_counter() - t

    t = time.perf_counter()
    (work / "tiny.toml").write_text(TINY_SPEC, encoding="utf-8")
    study = _run([cellgrip, "study", "run", "tiny.toml", "--store", "tiny.db", "--quiet"], cwd=work, env=env).stdout
    assert "2 done, 0 failed" in study, study
    con = sqlite3.connect(work / "tiny.db")
    try:
        statuses = [s for (s,) in con.execute("SELECT status FROM trials")]
        solved = [bool(s) for (s,) in con.execute("SELECT solved FROM results_plan")]
    finally:
        con.close()
    assert statuses == ["done", "done"] and solved == [True, True]
    times["study"] = time.perf_counter() - t

    times["total"] = time.perf_counter() - t0
    print("install test times (s):", json.dumps({k: round(v, 1) for k, v in times.items()}))
    shutil.rmtree(venv)  # about 1.3 GB; kept only when the test fails
    shutil.rmtree(src)
