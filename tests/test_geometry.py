"""cellgrip.motion: exact capsule and arc gaps against dense sampling, walls, the state gap, and
the compiled kernels against the plain numpy oracle (``oracle_geometry``) on random cases.

Every check compares the exact sweep against an independent sampler (disc centres computed
here with cos/sin). Exact gap ``e`` and the sampled minimum ``s`` over samples ``δ`` µm apart
must satisfy ``s - δ/2 - 1e-9 <= e <= s + 1e-9``: the exact sweep is a minimum over a continuum
that contains the samples, and a gap is 1-Lipschitz in the disc position.
"""

import math

import numpy as np
import pytest

from cellgrip import Formation
import oracle_geometry as oracle
from cellgrip.geometry import Footprint, colliding_discs
from cellgrip.motion import (
    discs_gap,
    obstacle_gaps,
    path_gap,
    rotation_gap,
    segment_gap,
    state_gap,
    translation_gap,
)

WS = (0.0, 0.0, 60.0, 50.0)


def centres(discs, states):
    """Disc centres (n, k, 2) of footprint rows ``[dx, dy, r]`` at states (n, 3)."""
    states = np.atleast_2d(np.asarray(states, float))
    c, s = np.cos(states[:, 2:3]), np.sin(states[:, 2:3])
    x = states[:, :1] + c * discs[:, 0] - s * discs[:, 1]
    y = states[:, 1:2] + s * discs[:, 0] + c * discs[:, 1]
    return np.stack([x, y], axis=-1)


def sampled_gap(discs, states, obstacles, workspace):
    """Smallest surface gap over sampled states (n, 3), computed independently."""
    p = centres(discs, states)
    r = discs[:, 2]
    x0, y0, x1, y1 = workspace
    best = np.minimum.reduce([p[..., 0] - r - x0, x1 - p[..., 0] - r, p[..., 1] - r - y0, y1 - p[..., 1] - r]).min()
    obstacles = np.asarray(obstacles, float).reshape(-1, 3)
    if len(obstacles):
        d = np.hypot(p[..., None, 0] - obstacles[:, 0], p[..., None, 1] - obstacles[:, 1])
        best = min(best, (d - r[:, None] - obstacles[:, 2]).min())
    return float(best)


def random_footprint(rng, k):
    rho = rng.uniform(0.0, 6.0, k)
    rho[0] = 0.0
    phi = rng.uniform(-math.pi, math.pi, k)
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0.5, 3.0, k)])


@pytest.mark.parametrize("seed", range(12))
def test_translation_gap_is_exact_against_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    discs = random_footprint(rng, rng.integers(1, 7))
    fp = Footprint(discs)
    obstacles = np.column_stack([rng.uniform(5, 55, 6), rng.uniform(5, 45, 6), rng.uniform(1, 4, 6)])
    p0 = rng.uniform([12, 12], [48, 38])
    p1 = p0 + rng.uniform(-10, 10, 2)
    th = rng.uniform(-math.pi, math.pi)
    exact = float(translation_gap(fp, th, p0[None], p1[None], obstacles, WS)[0])
    length = float(np.hypot(*(p1 - p0)))
    n = max(2, int(math.ceil(length / 0.01)) + 1)
    t = np.linspace(0.0, 1.0, n)
    states = np.column_stack([p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]), np.full(n, th)])
    sampled = sampled_gap(discs, states, obstacles, WS)
    step = length / (n - 1)
    assert sampled - step / 2 - 1e-9 <= exact <= sampled + 1e-9


@pytest.mark.parametrize("seed", range(12))
def test_rotation_gap_is_exact_against_dense_sampling(seed):
    rng = np.random.default_rng(100 + seed)
    discs = random_footprint(rng, rng.integers(2, 7))
    fp = Footprint(discs)
    obstacles = np.column_stack([rng.uniform(5, 55, 6), rng.uniform(5, 45, 6), rng.uniform(1, 4, 6)])
    c = rng.uniform([12, 12], [48, 38])
    th0 = rng.uniform(-math.pi, math.pi)
    th1 = th0 + rng.uniform(-math.pi + 1e-3, math.pi - 1e-3)
    exact = float(rotation_gap(fp, c[None], th0, th1, obstacles, WS)[0])
    reach = np.hypot(discs[:, 0], discs[:, 1]).max()
    n = int(math.ceil(abs(th1 - th0) * reach / 0.01)) + 2
    th = np.linspace(th0, th1, n)
    states = np.column_stack([np.full(n, c[0]), np.full(n, c[1]), th])
    sampled = sampled_gap(discs, states, obstacles, WS)
    step = abs(th1 - th0) / (n - 1) * reach
    assert sampled - step / 2 - 1e-9 <= exact <= sampled + 1e-9


def test_rotation_takes_the_shortest_way():
    """A bead that would hit an obstacle only on the long way round stays clear."""
    fp = Footprint(np.array([[0, 0, 1.0], [5, 0, 1.0]]))
    obstacle = np.array([[25.0, 31.0, 1.0]])  # 6 µm straight above the centre (25, 25)
    # from -60° to +60° the short way passes 0° (away from the obstacle at +90°)
    gap = rotation_gap(fp, [[25.0, 25.0]], math.radians(-60), math.radians(60), obstacle, WS)[0]
    assert gap > 0.5
    # the long way round (same end headings, +300°) would pass +90°
    long_way = state_gap(fp, [[25.0, 25.0, math.radians(90)]], obstacle, WS)[0]
    assert long_way < 0
    # from 80° to 100° passes right through it
    gap = rotation_gap(fp, [[25.0, 25.0]], math.radians(80), math.radians(100), obstacle, WS)[0]
    assert gap < 0
    # wrap-around: 170° to -170° is a 20° turn through 180°, the long way would pass +90°
    gap = rotation_gap(fp, [[25.0, 25.0]], math.radians(170), math.radians(-170), obstacle, WS)[0]
    assert gap > 0.5


@pytest.mark.parametrize(
    "th0, th1, wall",
    [
        (-0.3, 0.3, "xmax"),  # bead passes through angle 0: reaches x = cx + rho
        (math.pi - 0.3, -math.pi + 0.3, "xmin"),  # through π (across the wrap)
        (math.pi / 2 - 0.2, math.pi / 2 + 0.2, "ymax"),
        (-math.pi / 2 - 0.2, -math.pi / 2 + 0.2, "ymin"),
    ],
)
def test_rotation_wall_extremes_inside_the_arc(th0, th1, wall):
    """The bead's extreme position lies inside the arc, not at its ends: the gap sees it."""
    rho, rb = 6.0, 1.0
    fp = Footprint(np.array([[0, 0, 2.0], [rho, 0, rb]]))
    cx, cy = 30.0, 25.0
    margin = 0.1  # the bead reaches the wall within this margin at the extreme
    ws = {
        "xmax": (0, 0, cx + rho + rb + margin, 50),
        "xmin": (cx - rho - rb - margin, 0, 60, 50),
        "ymax": (0, 0, 60, cy + rho + rb + margin),
        "ymin": (0, cy - rho - rb - margin, 60, 50),
    }[wall]
    exact = float(rotation_gap(fp, [[cx, cy]], th0, th1, np.zeros((0, 3)), ws)[0])
    assert exact == pytest.approx(margin, abs=1e-9)
    ends = state_gap(fp, [[cx, cy, th0], [cx, cy, th1]], None, ws)
    assert ends.min() > margin + 0.01  # the end points alone would miss it


def test_translation_towards_walls_and_exact_touch():
    fp = Footprint.disc(2.0)
    gap = translation_gap(fp, 0.0, [[10.0, 25.0]], [[57.0, 25.0]], None, WS)[0]
    assert gap == pytest.approx(60.0 - 57.0 - 2.0)
    # obstacle exactly touching the capsule's side
    obstacle = np.array([[30.0, 29.0, 2.0]])
    gap = translation_gap(fp, 0.0, [[10.0, 25.0]], [[50.0, 25.0]], obstacle, WS)[0]
    assert gap == pytest.approx(0.0, abs=1e-12)
    # beyond the segment end the capsule is round
    obstacle = np.array([[55.0, 28.0, 1.0]])
    gap = translation_gap(fp, 0.0, [[10.0, 25.0]], [[50.0, 25.0]], obstacle, WS)[0]
    assert gap == pytest.approx(math.hypot(5.0, 3.0) - 3.0)


def test_zero_length_motions_equal_the_state_gap():
    rng = np.random.default_rng(5)
    fp = Formation("G3").footprint()
    obstacles = np.column_stack([rng.uniform(5, 55, 8), rng.uniform(5, 45, 8), np.full(8, 2.5)])
    for _ in range(10):
        s = np.array([*rng.uniform([10, 10], [50, 40]), rng.uniform(-3, 3)])
        g = state_gap(fp, s[None], obstacles, WS)[0]
        assert translation_gap(fp, s[2], s[None, :2], s[None, :2], obstacles, WS)[0] == pytest.approx(g)
        assert rotation_gap(fp, s[None, :2], s[2], s[2], obstacles, WS)[0] == pytest.approx(g)
        assert sampled_gap(fp.discs, s[None], obstacles, WS) == pytest.approx(g)


def test_colliding_discs_agrees_with_state_gap():
    rng = np.random.default_rng(9)
    fp = Formation("G4").footprint()
    obstacles = np.column_stack([rng.uniform(5, 55, 10), rng.uniform(5, 45, 10), np.full(10, 2.5)])
    for _ in range(40):
        s = np.array([*rng.uniform([0, 0], [60, 50]), rng.uniform(-3, 3)])
        g = state_gap(fp, s[None], obstacles, WS)[0]
        assert bool(colliding_discs(fp, s, obstacles, WS, 0.5)) == (g < 0.5)


@pytest.mark.parametrize("seed", range(4))
def test_segment_gap_of_combined_motion_is_conservative(seed):
    rng = np.random.default_rng(200 + seed)
    fp = Formation("G3").footprint()
    obstacles = np.column_stack([rng.uniform(5, 55, 6), rng.uniform(5, 45, 6), np.full(6, 2.5)])
    s0 = np.array([*rng.uniform([15, 15], [45, 35]), rng.uniform(-3, 3)])
    s1 = s0 + np.array([*rng.uniform(-6, 6, 2), rng.uniform(-1.5, 1.5)])
    bound = segment_gap(fp, s0, s1, obstacles, WS)
    t = np.linspace(0, 1, 4001)
    states = s0 + t[:, None] * np.array([s1[0] - s0[0], s1[1] - s0[1], (s1[2] - s0[2] + np.pi) % (2 * np.pi) - np.pi])
    sampled = sampled_gap(fp.discs, states, obstacles, WS)
    assert bound <= sampled + 1e-9
    assert bound >= sampled - 0.1  # not uselessly loose (max_step 0.05 µm)


def test_path_gap_is_the_minimum_over_its_segments():
    fp = Formation("G2").footprint()
    obstacles = np.array([[30.0, 32.0, 2.5], [45.0, 20.0, 2.5]])
    w = np.array([[15.0, 20.0, 0.0], [35.0, 20.0, 0.0], [35.0, 20.0, 1.2], [40.0, 31.0, 1.2]])
    w[3, :2] = w[2, :2] + 12.0 * np.array([math.cos(1.2), math.sin(1.2)])
    per_segment = [segment_gap(fp, a, b, obstacles, WS) for a, b in zip(w[:-1], w[1:])]
    assert path_gap(fp, w, obstacles, WS) == pytest.approx(min(per_segment))


# -- compiled kernels against the numpy oracle --------------------------------------------------
def random_case(rng, n):
    discs = random_footprint(rng, int(rng.integers(1, 7)))
    obstacles = np.column_stack([rng.uniform(0, 60, 8), rng.uniform(0, 50, 8), rng.uniform(0.5, 4, 8)])
    return Footprint(discs), obstacles, rng.uniform([5, 5], [55, 45], (n, 2)), rng.uniform(-4, 4, n)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_gaps_match_the_numpy_oracle(seed):
    rng = np.random.default_rng(300 + seed)
    fp, obs, p0, th0 = random_case(rng, 60)
    p1 = p0 + rng.uniform(-12, 12, p0.shape)
    th1 = th0 + rng.uniform(-math.pi, math.pi, len(th0))
    th1[:5] = th0[:5]  # zero rotations are the state gap
    th1[5:8] = th0[5:8] + math.pi  # half turns, the sense fixed by the wrap
    states = np.column_stack([p0, th0])
    np.testing.assert_allclose(state_gap(fp, states, obs, WS), oracle.state_gap(fp, states, obs, WS), rtol=0, atol=1e-9)
    np.testing.assert_allclose(translation_gap(fp, th0, p0, p1, obs, WS), oracle.translation_gap(fp, th0, p0, p1, obs, WS),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(rotation_gap(fp, p0, th0, th1, obs, WS), oracle.rotation_gap(fp, p0, th0, th1, obs, WS),
                               rtol=0, atol=1e-9)
    assert translation_gap(fp, 0.3, p0[0], p1[0], None, WS)[0] == pytest.approx(
        oracle.translation_gap(fp, 0.3, p0[:1], p1[:1], None, WS)[0], abs=1e-9)
    for s0 in states[:10]:
        np.testing.assert_allclose(obstacle_gaps(fp, s0, obs), oracle.obstacle_gaps(fp, s0, obs), rtol=0, atol=1e-9)
        centres = fp.at(s0[None])[0] + rng.uniform(-1, 1, (len(fp.discs), 2))
        assert discs_gap(centres, fp.discs[:, 2], obs, WS) == pytest.approx(
            oracle.discs_gap(centres, fp.discs[:, 2], obs, WS), abs=1e-9)


def test_obstacle_and_disc_gaps_without_obstacles():
    fp = Formation("G3").footprint()
    assert obstacle_gaps(fp, (30.0, 25.0, 0.4), np.zeros((0, 3))).shape == (0,)
    centres = fp.at(np.array([[30.0, 25.0, 0.4]]))[0]
    walls = float(state_gap(fp, [[30.0, 25.0, 0.4]], None, WS)[0])
    assert discs_gap(centres, fp.discs[:, 2], None, WS) == pytest.approx(walls, abs=1e-12)
