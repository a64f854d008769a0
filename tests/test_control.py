"""The rules controller (Section V) on a kinematic plant: maneuver order, increments, retain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cellgrip.options import NoOptions

from cellgrip.control import REGISTRY, MANEUVERS, Controller, ControllerContext, TrapCommand, available, make_controller
from cellgrip.control.rules import RulesController, RulesSettings, compress_waypoints
from cellgrip.errors import OptionError
from cellgrip.estimation import Estimate
from cellgrip.formations import Formation
from cellgrip.hardware import RigLimits
from cellgrip.planning import eq6_cost_s

RATE = 15.0


def _context(f: Formation, max_step_um: float | None = None, **kw) -> ControllerContext:
    """The rig at RATE; ``max_step_um``: the safe step the controller is left with (µm)."""
    lim = RigLimits(update_rate_hz=RATE) if max_step_um is None else \
        RigLimits(update_rate_hz=RATE, max_step_um=max_step_um + math.sqrt(2.0) * RigLimits().min_step_um)
    return ControllerContext(f, lim, **kw)


def _estimate(cell, beads, t=0.0):
    n = len(beads)
    return Estimate(t_s=t, received_s=t, cell=np.asarray(cell, float), cell_cov=np.eye(2) * 1e-4, cell_missed=0,
                    beads=np.asarray(beads, float), bead_covs=np.zeros((n, 2, 2)), bead_missed=np.zeros(n, int),
                    obstacles=np.zeros((0, 3)), obstacle_vars=np.zeros(0), obstacle_ids=np.zeros(0, int))


def _run(ctrl: RulesController, start, max_ticks=20000, push=None):
    """Ideal plant: the cell sits at the commanded centre, beads in their traps."""
    f = ctrl.formation
    cell = np.asarray(start[:2], float)
    beads = f.beads(*start)
    log = []
    for k in range(max_ticks):
        if push is not None:
            beads = push(k, beads)
        cmd = ctrl.step(_estimate(cell, beads, k / RATE), k / RATE)
        log.append(cmd)
        cell, beads = cmd.state[:2].copy(), cmd.positions_um.copy()
        if cmd.finished:
            break
    return log


def test_registry_and_protocol():
    assert "rules" in available()
    ctrl = make_controller("rules", _context(Formation("G3"), speed_um_s=2.0))
    assert isinstance(ctrl, Controller) and ctrl.context.speed_um_s == 2.0
    assert ctrl.formation is ctrl.context.formation
    with pytest.raises(OptionError, match="unknown option 'speed'"):
        make_controller("rules", _context(Formation("G3")), speed=2.0)
    with pytest.raises(OptionError, match="l_th_um"):
        RulesSettings(l_th_um=-1)
    with pytest.raises(OptionError, match="unknown controller"):
        make_controller("nope", _context(Formation("G3")))
    with pytest.raises(OptionError, match="maneuver"):
        TrapCommand(np.zeros((1, 2)), np.zeros(1), "not a label", np.zeros(3))
    with pytest.raises(OptionError, match="maneuver"):
        TrapCommand(np.zeros((1, 2)), np.zeros(1), "", np.zeros(3))
    assert TrapCommand(np.zeros((1, 2)), np.zeros(1), "track", np.zeros(3)).maneuver == "track"


def test_unknown_or_invalid_controller_option_names_the_option_and_its_range():
    ctx = _context(Formation("G3"))
    with pytest.raises(OptionError, match=r"controller rules: option l_th_um must be a number > 0; got -1"):
        make_controller("rules", ctx, l_th_um=-1.0)
    with pytest.raises(OptionError, match=r"option heading_tol_rad must be a number in \(0, 3.14159"):
        make_controller("rules", ctx, heading_tol_rad=4.0)
    with pytest.raises(OptionError, match="approach_um must be >= w_th_um"):
        make_controller("rules", ctx, w_th_um=2.0, approach_um=1.0)
    # the rig's rate, safe step, speeds and power are the context's, not options
    for pushed in ("speed_um_s", "update_rate_hz", "max_step_um", "power_w", "omega_rad_s"):
        with pytest.raises(OptionError, match=f"unknown option '{pushed}'.*valid options are l_th_um"):
            make_controller("rules", ctx, **{pushed: 1.0})
    assert REGISTRY.settings("rules") is RulesSettings
    assert make_controller("rules", ctx, l_th_um=1.25).settings.l_th_um == 1.25


class _Still:
    """A plug-in controller that keeps the traps where the formation starts and says ``track``."""

    name = "still"
    Settings = NoOptions

    def __init__(self, context: ControllerContext, **options):
        self.context = context
        self._w = np.zeros((0, 3))
        self._x = np.zeros(3)

    formation = property(lambda self: self.context.formation)
    waypoints = property(lambda self: self._w.copy())
    waypoint_index = property(lambda self: len(self._w))
    finished = property(lambda self: True)
    state = property(lambda self: self._x.copy())

    def reset(self, waypoints, state) -> None:
        self._x = np.asarray(state, float).copy()
        self.set_waypoints(waypoints)

    def set_waypoints(self, waypoints) -> None:
        self._w = np.asarray(waypoints, float).reshape(-1, 3)

    def step(self, estimate, t_s):
        f = self.formation
        return TrapCommand(f.beads(*self._x), np.full(f.n, self.context.power_per_trap_w), "track", self._x.copy(),
                           len(self._w), True)


def test_a_plug_in_controller_registered_in_the_test():
    REGISTRY.register("still", _Still)
    try:
        assert "still" in available()
        ctrl = make_controller("still", _context(Formation("G4"), power_w=0.4))
        assert isinstance(ctrl, Controller)
        ctrl.reset(np.zeros((1, 3)), [5.0, 5.0, 0.0])
        cmd = ctrl.step(None, 0.0)
        assert cmd.maneuver == "track" and np.allclose(cmd.powers_w, 0.1)
    finally:
        REGISTRY.unregister("still")


def test_compress_waypoints():
    w = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0.5], [2, 0, 1.0], [2, 1, 1.0], [2, 1, 1.0]], float)
    out = compress_waypoints(w, needs_rotation=True)
    np.testing.assert_allclose(out, [[0, 0, 0], [2, 0, 0], [2, 0, 1.0], [2, 1, 1.0]])
    g6 = np.array([[0, 0, 0], [1, 1, 0], [2, 2, 0], [3, 2, 0]], float)
    np.testing.assert_allclose(compress_waypoints(g6, needs_rotation=False), [[0, 0, 0], [2, 2, 0], [3, 2, 0]])


@pytest.mark.parametrize("kind", ["G2", "G3"])
def test_rotate_before_translate_and_per_tick_increments(kind):
    """Fig. 6's sequence: rotate to face W1, translate to it, rotate and translate to W2."""
    f = Formation(kind)
    cfg = _context(f)
    ctrl = RulesController(cfg)
    w = np.array([[0, 0, 0], [0, 0, math.pi / 2], [0, 10, math.pi / 2], [0, 10, 0], [8, 10, 0]], float)
    ctrl.reset(w, w[0])
    log = _run(ctrl, w[0])
    names = [c.maneuver for c in log]
    runs = [m for i, m in enumerate(names) if i == 0 or names[i - 1] != m]
    assert runs[:4] == ["rotate", "translate", "rotate", "translate"]
    assert "retain" not in names
    states = np.array([c.state for c in log])
    steps = np.hypot(*np.diff(states[:, :2], axis=0).T)
    turns = np.abs(np.diff(np.unwrap(states[:, 2])))
    assert steps.max() <= cfg.step_um + 1e-12 and turns.max() <= cfg.step_rad + 1e-12
    # never rotate and translate in the same tick
    assert not np.any((steps > 1e-12) & (turns > 1e-12))
    # inverse kinematics: the traps are the generator's beads for the commanded state
    for c in log[::50]:
        np.testing.assert_allclose(c.positions_um, f.beads(*c.state))
    # executed ticks match Eq. 6 up to the waypoint threshold
    eq6 = eq6_cost_s(18.0, math.pi, cfg.speed_um_s, cfg.omega_rad_s, True)
    assert log[-1].finished
    w_th_um = ctrl.settings.w_th_um
    assert abs(len(log) / RATE - eq6) < 2 * w_th_um / cfg.speed_um_s + 0.5
    assert np.hypot(*(log[-1].state[:2] - w[-1, :2])) <= w_th_um + 1e-9


@pytest.mark.parametrize("kind", ["G4", "G6"])
def test_g4_g6_translate_only(kind):
    f = Formation(kind)
    ctrl = RulesController(_context(f))
    w = np.array([[0, 0, 0], [5, 5, 0], [5, 12, 0], [0, 12, 0]], float)
    ctrl.reset(w, w[0])
    log = _run(ctrl, w[0])
    assert {c.maneuver for c in log} == {"translate", "hold"} or {c.maneuver for c in log} == {"translate"}
    assert all(c.state[2] == 0.0 for c in log)
    assert log[-1].finished


def test_bead_pushed_beyond_l_th_gives_retain_then_resumes():
    f = Formation("G6")
    ctrl = RulesController(_context(f), l_th_um=0.75)
    cfg = ctrl.settings
    w = np.array([[0, 0, 0], [20, 0, 0]], float)
    ctrl.reset(w, w[0])

    def push(k, beads):
        beads = beads.copy()
        if 30 <= k < 60:  # bead 2 held 1.2 µm off its place for 2 s
            beads[2] += [0.0, 1.2]
        elif 60 <= k < 66:  # then relaxing back through l_th
            beads[2] += [0.0, 1.2 * (66 - k) / 6]
        return beads

    log = _run(ctrl, w[0], push=push)
    names = [c.maneuver for c in log]
    assert names[:30] == ["translate"] * 30
    assert set(names[30:60]) == {"retain"}
    assert "translate" in names[60:]
    assert log[-1].finished
    assert max(c.bead_deviation_um.max() for c in log[30:60]) > cfg.l_th_um
    # a deviation below the threshold does not retain
    ctrl.reset(w, w[0])
    small = _run(ctrl, w[0], push=lambda k, b: b + np.where(np.arange(len(b))[:, None] == 2, [0.0, 0.5], 0.0))
    assert "retain" not in {c.maneuver for c in small}


def test_retain_recentres_on_a_slipped_cell_within_the_rig_step():
    f = Formation("G2")
    ctrl = RulesController(_context(f, max_step_um=0.3))
    w = np.array([[0, 0, 0], [20, 0, 0]], float)
    ctrl.reset(w, w[0])
    beads = f.beads(0, 0, 0)
    cmd = ctrl.step(_estimate([0.0, 0.0], beads), 0.0)
    cmd = ctrl.step(_estimate([1.5, 0.0], beads), 1 / RATE)  # the cell drifted ahead
    x_before = cmd.state.copy()
    cmd = ctrl.step(_estimate([1.5, 0.0], cmd.positions_um), 2 / RATE)  # step (iii) uses X_c^{t-1}
    assert cmd.maneuver == "retain"
    assert np.hypot(*(cmd.state[:2] - x_before[:2])) == pytest.approx(0.3)


def test_maneuver_names():
    assert MANEUVERS == ("retain", "rotate", "translate", "hold")
