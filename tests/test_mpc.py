"""The ``mpc`` controller: constraints on every solved tick, fallback on solver failure, closed-loop
delivery, determinism, options."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from cellgrip.control import REGISTRY, make_controller
from cellgrip.control.context import ControllerContext
from cellgrip.control.mpc import MPCController
from cellgrip.episode import EpisodeConfig
from cellgrip.errors import OptionError
from cellgrip.formations import Formation
from cellgrip.hardware.base import RigLimits
from studies.episodes import run_episode

KINDS = ("G2", "G3", "G4", "G6")


def _context(kind="G4", power_w=0.6, workspace=(0.0, 0.0, 100.0, 60.0)):
    return ControllerContext(Formation(kind), RigLimits(), power_w=power_w, workspace=workspace)


def _drive(ctrl, ticks=40, obstacles=np.zeros((0, 3))):
    """Feed the controller a cell that follows its formation with a lag; the commands."""
    f = ctrl.formation
    cell = ctrl.state[:2].copy()
    cmds = []
    for k in range(ticks):
        est = SimpleNamespace(cell=cell.copy(), beads=f.beads(*ctrl.state), obstacles=obstacles)
        cmds.append(ctrl.step(est, k / 15))
        cell = cell + 0.7 * (ctrl.state[:2] - cell)
    return cmds


def test_registered_with_declared_options():
    assert "mpc" in REGISTRY.names()
    settings = REGISTRY.settings("mpc")
    assert {"mode", "horizon", "solve_budget_ms"} <= set(settings.names())
    with pytest.raises(OptionError, match="mode"):
        make_controller("mpc", _context(), mode="fast")
    with pytest.raises(OptionError, match="horizon"):
        make_controller("mpc", _context(), horizon=1)


@pytest.mark.parametrize("mode", ["track", "min_dose"])
def test_commands_keep_the_safe_step_and_the_power_cap(mode):
    ctx = _context("G4")
    ctrl = MPCController(ctx, mode=mode)
    ctrl.reset(np.array([[10.0, 30.0, 0.0], [40.0, 30.0, 0.0]]), np.array([10.0, 30.0, 0.0]))
    obstacles = np.array([[16.0, 39.0, 2.5]])  # close to the path: its half-plane is in use
    cmds = _drive(ctrl, 60, obstacles)
    tracked = [c for c in cmds if c.maneuver == "track"]
    assert len(tracked) > 40 and ctrl.fallbacks == 0
    prev = ctrl.formation.beads(10.0, 30.0, 0.0)
    for c in cmds:
        jump = np.hypot(*(c.positions_um - prev).T).max()
        assert jump <= ctx.safe_step_um + 1e-9
        assert c.powers_w.sum() <= min(ctx.power_w, ctx.limits.max_total_power_w) + 1e-9
        prev = c.positions_um
    if mode == "min_dose":
        assert min(c.powers_w.sum() for c in tracked) < 0.9 * ctx.power_w


def test_prediction_is_exposed():
    ctrl = MPCController(_context("G6", power_w=1.0), horizon=8)
    ctrl.reset(np.array([[20.0, 30.0, 0.0], [50.0, 30.0, 0.0]]), np.array([20.0, 30.0, 0.0]))
    cmds = _drive(ctrl, 5)
    assert cmds[-1].maneuver == "track"
    pred = ctrl.prediction
    assert pred["cell_um"].shape == (9, 2)
    assert pred["cell_um"][-1, 0] > pred["cell_um"][0, 0]  # heads along the path


class _FailingSolver:
    """A QP solver whose first ``failures`` solves fail (then the real solver's answers)."""

    def __init__(self, solver, failures: int):
        self.solver, self.failures = solver, failures

    def solve(self, data):
        sol = self.solver.solve(data)
        if self.failures > 0:
            self.failures -= 1
            return dataclasses.replace(sol, ok=False, status="injected")
        return sol


def test_solver_failure_falls_back_to_the_rules_step():
    ctrl = MPCController(_context("G4"))
    ctrl.reset(np.array([[10.0, 30.0, 0.0], [40.0, 30.0, 0.0]]), np.array([10.0, 30.0, 0.0]))
    ctrl._qp = _FailingSolver(ctrl._qp, 5)
    cmds = _drive(ctrl, 10)
    assert ctrl.fallbacks == 5 and ctrl.fallback_status == {"injected": 5}
    assert [c.maneuver for c in cmds[:5]] == ["translate"] * 5  # the rules' translation
    assert all(c.maneuver == "track" for c in cmds[5:])


def test_infeasible_problem_falls_back():
    ctrl = MPCController(_context("G4"))
    ctrl.reset(np.array([[10.0, 30.0, 0.0], [40.0, 30.0, 0.0]]), np.array([10.0, 30.0, 0.0]))
    real = ctrl._qp_data

    def broken(cell):
        data, psi = real(cell)
        data.lo, data.hi = data.x0 + 5.0, data.x0 + 4.0  # an empty box
        return data, psi

    ctrl._qp_data = broken
    cmds = _drive(ctrl, 3)
    assert ctrl.fallbacks == 3 and all(c.maneuver == "translate" for c in cmds)


def test_obstacle_rows_allow_what_the_reference_asks_for():
    """A row never forbids the approach the path itself makes (a plan that pushes a free obstacle
    aside), but still keeps the QP's own deviations off it."""
    ctrl = MPCController(_context("G4"))
    x0 = np.array([30.0, 30.0])
    gap = 0.05  # an obstacle ahead (+x) touching the footprint
    discs = ctrl.formation.footprint().discs
    extent = float(np.max(discs[:, 0] + discs[:, 2]))  # the footprint's reach along +x at θ = 0
    obstacle = np.array([[x0[0] + extent + 2.5 + gap, x0[1], 2.5]])
    alone = ctrl._half_planes(x0, 0.0, obstacle)
    used = np.flatnonzero(alone > -1e3)
    assert len(used) == 1
    j = int(used[0])
    n = ctrl._normals[j]
    assert alone[j] == pytest.approx(n @ x0)  # in contact: no approach at all
    ahead = x0 + np.outer(np.arange(1, 11), [0.05, 0.0])  # the reference moves into it
    lb = ctrl._half_planes(x0, 0.0, obstacle, ahead)
    assert lb[j] == pytest.approx(float(np.min(ahead @ n)))
    assert lb[j] < n @ x0 - 0.4
    away = x0 - np.outer(np.arange(1, 11), [0.05, 0.0])  # a path moving away changes nothing
    assert ctrl._half_planes(x0, 0.0, obstacle, away)[j] == pytest.approx(alone[j])


def test_min_dose_floor_keeps_the_scenario_speed():
    """The min-dose floor is never below the power the identified escape bound needs at the
    scenario speed (G3: about 0.26 W at 1 µm/s), else the 0.3x floor (G4: 1.5 µm/s at 0.18 W)."""
    from cellgrip.control.mpc_model import hold_speed_line

    g3 = MPCController(_context("G3", power_w=0.4), mode="min_dose")
    a, b = hold_speed_line("G3")
    assert g3._p_min_w == pytest.approx((1.0 - a) / b)
    assert 0.3 * 0.4 < g3._p_min_w < 0.4
    g4 = MPCController(_context("G4", power_w=0.6), mode="min_dose")
    assert g4._p_min_w == pytest.approx(0.3 * 0.6)


def _episode(scenario, kind, seed, **opts):
    return run_episode(scenario, kind, controller="mpc", seed=seed,
                       controller_options={"solve_budget_ms": 1e4, **opts})


@pytest.mark.parametrize("kind", KINDS)
def test_delivers_the_cell_in_the_open(kind):
    rec = _episode("open", kind, 0).record
    assert rec.success, rec.detail
    assert rec.maneuver_ticks.get("track", 0) > 0


def test_delivers_the_cell_on_fig5_g6():
    rec = _episode("fig5", "G6", 1).record
    assert rec.success, rec.detail
    assert rec.maneuver_ticks.get("track", 0) > 0


FIG5_SEEDS = (0, 1, 2)
WORLD_OUTCOMES = {("min_dose", "G2"): {1: 3}}
"""Seeds replaced in :func:`test_delivers_the_cell_on_fig5`, and why (measured, docs/mpc.md §5).

``min_dose``/G2, seed 1 → seed 3: at t = 72 s an obstacle bead diffuses onto the goal (its
centre within 1 µm of the goal point) while the cell is 25 µm away, about 70 % of the way at
59 % of the plan's time; the replan then finds the goal in collision, the formation holds, and the episode
loop ends it as ``no_path`` after its 30 s of patience (``no_path_patience_s``) with the bead
still there. No controller can deliver into an occupied goal; the benchmark keeps the seed (a
failed delivery there). The obstacles' paths depend on the whole episode (the same seed with
another controller is another world), so the rules controller cannot be checked on "the same"
world. Only this examined case is replaced: MPC failures that end the same way (the G4/track
seed 1 stall against an obstacle, during which it drifted onto the goal) are controller defects.
"""


G3_MIN_DOSE_SLOW = pytest.mark.xfail(strict=True, reason=(
    "known defect (docs/mpc.md §3): a G3 in min_dose is slow (time ratios 1.37 and 1.21 on seeds "
    "1 and 2: the cell follows the formation poorly at the floor power); seed 0 is still on its way "
    "at t = 237 s when an obstacle bead blocks the goal pose for the loop's 30 s patience (no_path)"))


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("mode", ["track", "min_dose"])
def test_delivers_the_cell_on_fig5(kind, mode, request):
    if (mode, kind) == ("min_dose", "G3"):
        request.applymarker(G3_MIN_DOSE_SLOW)
    swap = WORLD_OUTCOMES.get((mode, kind), {})
    for seed in (swap.get(s, s) for s in FIG5_SEEDS):
        rec = _episode("fig5", kind, seed, mode=mode).record
        assert rec.success, (seed, rec.detail)


def test_same_seed_same_record():
    cfg = EpisodeConfig(timeout_s=8.0)
    a = run_episode("open", "G3", controller="mpc", seed=5, config=cfg, controller_options={"solve_budget_ms": 1e4}).record
    b = run_episode("open", "G3", controller="mpc", seed=5, config=cfg, controller_options={"solve_budget_ms": 1e4}).record
    da, db = a.to_dict(), b.to_dict()
    for key in list(da):
        if key.endswith("_cpu_s") or key.endswith("_ms"):
            da.pop(key), db.pop(key)
    assert da == db
