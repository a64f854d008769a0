"""Contacts with free obstacles: the contact books against hand-made motions, and the contact
guard's hold and step aside."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from cellgrip.control import TrapCommand
from cellgrip.episode.contacts import ContactBook, ContactGuard
from cellgrip.formations import Formation


def _truth(positions, radii):
    sim = SimpleNamespace(positions=np.array(positions, float), radii=np.array(radii, float))
    return SimpleNamespace(simulator=sim, grip_index=np.array([0]), obstacle_index=np.array([1]))


@pytest.mark.parametrize("mover", ["formation", "obstacle"])
def test_a_contact_is_booked_with_its_depth_duration_and_who_closed_it(mover):
    # a grip particle (r = 1) and an obstacle (r = 1) 2.5 µm apart; one of them closes 0.6 µm in
    # 0.6 s (depth 0.1 µm), then they part again
    truth = _truth([[0.0, 0.0], [2.5, 0.0]], [1.0, 1.0])
    book = ContactBook(truth, window_s=0.5)
    ts = np.round(np.arange(0, 1.6, 0.1), 10)
    for t in ts:
        x = min(t, 0.6) if t <= 1.0 else 0.6 - (t - 1.0)
        if mover == "formation":
            truth.simulator.positions[0, 0] = x
            commanded = np.array([[x, 0.0]])
        else:
            truth.simulator.positions[1, 0] = 2.5 - x
            commanded = np.array([[0.0, 0.0]])
        book.update(float(t), commanded)
    (c,) = book.contacts(float(ts[-1]))
    assert c.closed_by == mover
    assert c.start_s == pytest.approx(0.6) and c.duration_s == pytest.approx(0.5)  # gap < 0 from 0.6 to 1.1 s
    assert c.depth_um == pytest.approx(0.1)
    assert c.particle == "cell" and c.obstacle == 0


def test_an_obstacle_diffusing_onto_a_still_formation_is_the_obstacles():
    truth = _truth([[0.0, 0.0], [2.05, 0.0]], [1.0, 1.0])
    book = ContactBook(truth)
    book.update(0.0, np.array([[0.0, 0.0]]))
    truth.simulator.positions[0, 0] = 0.1  # the particle jitters in its trap; the command did not move
    book.update(0.1, np.array([[0.0, 0.0]]))
    (c,) = book.contacts(0.1)
    assert c.closed_by == "obstacle" and c.formation_approach_um == 0.0


def _command(f: Formation, state):
    state = np.asarray(state, float)
    return TrapCommand(f.beads(*state), np.full(f.n, 0.1), "translate", state)


def test_the_guard_steps_a_g4_aside_and_holds_a_g3():
    obstacle = np.array([[20.0, 0.4, 1.0]])  # ahead, a little to the left of the path along +x
    for kind, expected in (("G4", "step_aside"), ("G3", "guard_hold")):
        f = Formation(kind)
        guard = ContactGuard(f, diffusion_um2_s=0.1, latency_s=0.15, margin_um=0.05, k_sigma=1.0)
        # place the formation 0.1 µm (grown gap) short of the obstacle
        def gap_at(x):
            c = _command(f, [x, 0.0, 0.0])
            return float(guard._gaps(c.state[:2], c.positions_um, obstacle).min())

        def gap_at_state(c):
            return float(guard._gaps(c.state[:2], c.positions_um, obstacle).min())

        x = brentq(lambda x: gap_at(x) - 0.1, 0.0, 19.0)
        now = _command(f, [x, 0.0, 0.0])
        cmd = _command(f, [x + 0.2, 0.0, 0.0])
        out = guard.filter(cmd, now.state, now.positions_um, now.state[:2], now.positions_um, obstacle)
        assert out.maneuver == expected, kind
        if expected == "step_aside":
            move = out.state[:2] - now.state[:2]
            assert move[0] > 0  # it still advances, sliding along the obstacle, without closing the gap
            assert gap_at_state(out) >= min(gap_at_state(now), guard.margin_um) - 1e-9
        else:
            np.testing.assert_array_equal(out.positions_um, now.positions_um)
        # moving away is never touched
        back = _command(f, [x - 0.2, 0.0, 0.0])
        assert guard.filter(back, now.state, now.positions_um, now.state[:2], now.positions_um, obstacle) is back
