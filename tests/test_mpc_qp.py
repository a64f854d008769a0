"""The MPC's QP: the cvxpy specification and the clarabel fast path agree, and solutions keep the
hard constraints. States recorded from closed-loop episodes: tests/data/mpc_states.json."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cellgrip.control.mpc_qp import ClarabelMPC, CvxpyMPC, QPData, QPSpec, QPWeights

STATES = json.loads((Path(__file__).parent / "data" / "mpc_states.json").read_text())


def _case(rec):
    d = {k: (np.asarray(v, float) if isinstance(v, list) else v) for k, v in rec["data"].items()}
    spec = QPSpec(horizon=len(d["ref"]), min_dose=rec["mode"] == "min_dose", alpha_dt_um_w=rec["alpha_dt_um_w"],
                  escape0_um=rec.get("escape0_um", 0.0),
                  weights=QPWeights(energy=rec["energy"]), step_rows=rec["step_rows"])
    return spec, QPData(**d)


@pytest.fixture(scope="module")
def solved():
    out = []
    solvers: dict = {}
    for rec in STATES:
        spec, data = _case(rec)
        if spec not in solvers:
            solvers[spec] = (CvxpyMPC(spec), ClarabelMPC(spec))
        cv, cl = solvers[spec]
        out.append((rec, spec, data, cv.solve(data), cl.solve(data)))
    return out


def test_recorded_states_cover_both_modes_and_obstacles():
    modes = {r["mode"] for r in STATES}
    assert modes == {"track", "min_dose"}
    assert {r["formation"] for r in STATES} >= {"G2", "G3", "G4", "G6"}
    assert any(max(r["data"]["lb"]) > -1e3 for r in STATES)  # some obstacle half-plane in use


def test_cvxpy_and_fast_path_give_the_same_first_move(solved):
    for rec, spec, data, a, b in solved:
        assert a.ok and b.ok, (rec["formation"], a.status, b.status)
        assert np.max(np.abs(a.u[0] - b.u[0])) <= 1e-5, (rec["formation"], rec["mode"], a.u[0], b.u[0])
        if spec.min_dose:
            assert abs(a.p[0] - b.p[0]) <= 1e-5


def test_solutions_keep_the_hard_constraints(solved):
    for rec, spec, data, _, b in solved:
        step = np.hypot(b.u[:, 0], b.u[:, 1])
        assert np.all(step <= data.step_um + 1e-7)  # the safe jump (an octagon inside the disc)
        if data.speed_um is not None:  # the escape bound at a fixed power (octagon around the disc)
            assert np.all(step <= data.speed_um / math.cos(math.pi / 8) + 1e-7)
        if not spec.step_rows:  # left out only when the escape bound is tighter
            assert spec.escape0_um + spec.alpha_dt_um_w * data.p_max_w <= data.step_um
        assert np.all(b.x[1:] >= data.lo - 1e-7) and np.all(b.x[1:] <= data.hi + 1e-7)
        if spec.min_dose:
            assert np.all(b.p <= data.p_max_w + 1e-7) and np.all(b.p >= data.p_min_w - 1e-7)
            bound = spec.escape0_um + spec.alpha_dt_um_w * b.p  # the escape bound (octagon around the disc)
            assert np.all(step <= bound / math.cos(math.pi / 8) + 1e-7)
            assert np.all(np.abs(b.u).max(axis=1) <= bound + 1e-7)
        # the model holds along the prediction
        assert np.allclose(b.x[1:], b.x[:-1] + b.u, atol=1e-7)
        assert np.allclose(b.e[1:], data.phi * (b.e[:-1] - b.u), atol=1e-7)


def test_an_infeasible_problem_is_reported_not_raised():
    spec = QPSpec(horizon=5)
    ref = np.tile([1.0, 0.0], (5, 1))
    # the box excludes the start's neighbourhood entirely: lo > hi
    data = QPData(x0=np.zeros(2), e0=np.zeros(2), d0=np.zeros(2), u_prev=np.zeros(2), ref=ref,
                  lo=np.array([5.0, 5.0]), hi=np.array([4.0, 4.0]))
    for solver in (ClarabelMPC(spec), CvxpyMPC(spec)):
        sol = solver.solve(data)
        assert not sol.ok
        assert sol.u.shape == (5, 2) and math.isfinite(sol.solve_ms)


def test_problem_size_is_fixed():
    a = ClarabelMPC(QPSpec(horizon=10)).size
    b = ClarabelMPC(QPSpec(horizon=10, min_dose=True)).size
    c = ClarabelMPC(QPSpec(horizon=10, min_dose=True, step_rows=False)).size
    assert a["variables"] == 106 and b["variables"] == 116
    assert a["inequalities"] == 10 * (8 + 4 + 8 + 6)  # step, box, half-planes, shape per tick
    assert b["inequalities"] - a["inequalities"] == 100  # 8 escape rows and 2 power rows per tick
    assert b["inequalities"] - c["inequalities"] == 80


def test_the_field_of_view_box_binds_when_the_reference_leaves_it():
    """A reference 10 µm past the box's edge: both solvers stop the formation at the edge (x ≤ hi)
    and go as far as it allows, so the box rows are what holds it (without them it follows the
    reference past the edge)."""
    spec = QPSpec(horizon=8)
    ref = np.tile([10.0, 0.0], (8, 1))
    data = QPData(x0=np.zeros(2), e0=np.zeros(2), d0=np.zeros(2), u_prev=np.zeros(2), ref=ref,
                  lo=np.array([-5.0, -5.0]), hi=np.array([0.5, 5.0]))
    for solver in (ClarabelMPC(spec), CvxpyMPC(spec)):
        sol = solver.solve(data)
        assert sol.ok, sol.status
        assert np.all(sol.x[1:, 0] <= 0.5 + 1e-6)
        assert sol.x[-1, 0] >= 0.5 - 1e-3  # at the edge by the end of the horizon
