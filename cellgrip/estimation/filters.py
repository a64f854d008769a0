"""The Kalman filters of :class:`~cellgrip.estimation.KalmanEstimator`, in scalars and arrays.

:class:`CellFilter` is the gripped cell's filter (filterpy's equations in scalars);
:class:`FilterBank` holds the gripper beads and the obstacles as rows of arrays, each an
independent 2-D filter with isotropic covariance, advanced by compiled per-frame loops.
Positions µm, variances µm².
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


class CellFilter:
    """The gripped cell's Kalman filter: :class:`filterpy.kalman.KalmanFilter` with ``F = B = H = I``
    and isotropic ``P``, ``Q``, ``R``, in scalars.

    With every matrix a multiple of the identity, filterpy's equations (predict
    ``x ← Fx + Bu``, ``P ← FPFᵀ + Q``; update with the gain ``K = PHᵀ·S⁻¹`` and Joseph's form
    ``P ← (I − KH)P(I − KH)ᵀ + KRKᵀ``) keep ``P = p·I``. This computes the diagonal with the same
    floating-point operations in the same order (``S⁻¹ = s/(s·s)``, the 2×2 adjugate over the
    determinant), so it gives filterpy's numbers without its per-call matrix products
    (tests/test_estimation.py compares the two on random sequences).

    Attributes
    ----------
    x0, x1
        State, µm (plain floats: the per-frame arithmetic is a handful of scalar operations;
        :attr:`x` is the ``(2,)`` array).
    p
        Per-axis variance, µm².
    """

    __slots__ = ("x0", "x1", "p", "r2")

    def __init__(self, xy, var: float, r2: float):
        self.x0, self.x1 = np.array(xy, dtype=float).reshape(2).tolist()
        self.p = float(var)
        self.r2 = float(r2)

    @property
    def x(self) -> np.ndarray:
        """``(2,)`` state, µm (a new array)."""
        return np.array((self.x0, self.x1))

    @property
    def P(self) -> np.ndarray:
        """``(2, 2)`` covariance, µm²."""
        return np.array([[self.p, 0.0], [0.0, self.p]])

    def predict(self, q: float, u=None) -> None:
        """``x ← x + u`` (``u`` a pair, µm, optional), ``p ← p + q`` (µm²)."""
        if u is not None:
            self.x0 = self.x0 + u[0]
            self.x1 = self.x1 + u[1]
        self.p = self.p + q

    def update(self, z) -> None:
        """Correct with a detection ``z`` (a pair, µm) of variance ``r2`` per axis."""
        p, r2 = self.p, self.r2
        s = p + r2
        k = p * (s / (s * s))
        self.x0 = self.x0 + k * (z[0] - self.x0)
        self.x1 = self.x1 + k * (z[1] - self.x1)
        i_k = 1.0 - k
        self.p = i_k * p * i_k + k * r2 * k


class OrientationFilter:
    """The gripped cell's orientation θ (rad): a scalar Kalman filter of an axial measurement.

    The camera measures the direction of the cell's long axis, an angle known only modulo π.
    Predict: ``θ ← θ + Δθ`` (the commanded turn of the formation since the last frame),
    ``p ← p + q`` with ``q = 2·D_r·dt + (drive·Δθ)²``. Update with a measured axis ``z``: ``z`` is
    first moved by a multiple of π to the nearest of ``θ``'s axis (``θ + axis``, ``axis`` the
    long axis in the cell's frame), then the scalar Kalman update with variance ``r2`` (rad²).
    The track therefore keeps which end is which from its prior, as long as its error stays
    below π/2 — a rod's ends look alike, a budding pair's do not, and the filter treats both
    alike.

    Attributes
    ----------
    theta
        State, rad (unwrapped: it counts whole turns).
    p
        Variance, rad².
    """

    __slots__ = ("theta", "p", "r2", "axis")

    def __init__(self, theta: float, var: float, r2: float, axis_rad: float = 0.0):
        self.theta = float(theta)
        self.p = float(var)
        self.r2 = float(r2)
        self.axis = float(axis_rad)

    def predict(self, q: float, dtheta: float = 0.0) -> None:
        """``θ ← θ + dtheta`` (rad), ``p ← p + q`` (rad²)."""
        self.theta = self.theta + dtheta
        self.p = self.p + q

    def innovation(self, z: float) -> float:
        """The measured axis ``z`` (rad, any multiple of π) minus the predicted one, in ``[−π/2, π/2)``."""
        d = z - (self.theta + self.axis)
        return d - math.pi * math.floor(d / math.pi + 0.5)

    def update(self, z: float) -> None:
        """Correct with a measured long-axis direction ``z``, rad (modulo π)."""
        p, r2 = self.p, self.r2
        k = p / (p + r2)
        self.theta = self.theta + k * self.innovation(z)
        self.p = (1.0 - k) * p * (1.0 - k) + k * r2 * k


# -- the bank's per-frame loops, compiled (the numpy expressions they replace, element by element, in
# the same order: the same numbers; a frame costs a few dispatches instead of dozens of small array ops).
# ``disc`` is the bank's ``(N, 3)`` [x, y, radius] array.
@njit(cache=True)
def _relax_rows(disc, var, n, a, c, traps, aa, qv, q_rest):
    """Rows ``0..n-1`` relax towards ``traps``: ``x ← x·a + c·T``, ``var ← var·aa + qv``
    (``c = 1 − a``, ``aa = a²``, ``qv = (kT/k)(1 − a²)``); the other rows diffuse,
    ``var ← var + q_rest``."""
    for i in range(n):
        disc[i, 0] = disc[i, 0] * a + c * traps[i, 0]
        disc[i, 1] = disc[i, 1] * a + c * traps[i, 1]
        var[i] = var[i] * aa + qv
    for i in range(n, len(var)):
        var[i] = var[i] + q_rest


@njit(cache=True, inline="always")
def _ends(disc, missed, i, max_missed, box):
    """Row ``i`` has missed ``max_missed`` frames or left the box ``(xmin, ymin, xmax, ymax)``."""
    x, y = disc[i, 0], disc[i, 1]
    return missed[i] >= max_missed or x < box[0] or y < box[1] or x > box[2] or y > box[3]


@njit(cache=True, boundscheck=True)  # rows and dets index arrays: an IndexError, never a stray write
def _correct_rows(disc, var, hits, missed, rows, dets, z, zr, r2, first_obstacle, max_missed, box):
    """Every row misses a frame; ``rows`` are corrected by detections ``dets`` of ``z`` (variance
    ``r2``): ``k = v/(v + r2)``, ``x ← x + k·(z − x)``, ``v ← v·(1 − k)``, a hit; obstacle rows
    (``≥ first_obstacle``) also move their radius a fifth of the way to the detection's.
    Returns how many obstacle rows now end (:func:`_ends`)."""
    for i in range(len(missed)):
        missed[i] += 1
    for j in range(len(rows)):
        r, d = rows[j], dets[j]
        v = var[r]
        k = v / (v + r2)
        disc[r, 0] = disc[r, 0] + k * (z[d, 0] - disc[r, 0])
        disc[r, 1] = disc[r, 1] + k * (z[d, 1] - disc[r, 1])
        var[r] = v * (1.0 - k)
        hits[r] += 1
        missed[r] = 0
        if r >= first_obstacle:
            disc[r, 2] = disc[r, 2] + 0.2 * (zr[d] - disc[r, 2])
    n_end = 0
    for i in range(first_obstacle, len(missed)):
        n_end += _ends(disc, missed, i, max_missed, box)
    return n_end


@njit(cache=True)
def _alive_rows(disc, missed, first_obstacle, max_missed, box):
    """The rows that live on: those before ``first_obstacle`` and the others that do not end."""
    alive = np.ones(len(missed), np.bool_)
    for i in range(first_obstacle, len(missed)):
        alive[i] = not _ends(disc, missed, i, max_missed, box)
    return alive


class FilterBank:
    """A bank of independent 2-D Kalman filters with isotropic covariances, as arrays.

    Row ``i`` holds the state ``x[i]`` (µm) and per-axis variance ``var[i]`` (µm²) of one
    track. With isotropic process and measurement noise the covariance stays ``var·I``, so the
    Kalman equations reduce to elementwise operations on rows (identical to a filterpy
    ``KalmanFilter`` with ``F = a·I``, ``B = b·I``, ``H = I``: see ``tests/test_estimation.py``),
    run by compiled loops (:func:`_relax_rows`, :func:`_correct_rows`).

    Attributes
    ----------
    disc
        ``(N, 3)`` ``[x, y, radius]`` µm per row (what an estimate reports of an obstacle);
        :attr:`x` and :attr:`radius` are views of it.
    var, ids, hits, missed, ext
        ``(N,)`` variance µm², track id, detections so far, consecutive misses, external
        (detection) id or -1.
    """

    _FIELDS = ("ids", "disc", "var", "hits", "missed", "ext")

    def __init__(self) -> None:
        self.ids = np.zeros(0, int)
        self.disc = np.zeros((0, 3))
        self.var = np.zeros(0)
        self.hits = np.zeros(0, int)
        self.missed = np.zeros(0, int)
        self.ext = np.zeros(0, int)

    @property
    def x(self) -> np.ndarray:
        """``(N, 2)`` positions, µm (a view of :attr:`disc`)."""
        return self.disc[:, :2]

    @property
    def radius(self) -> np.ndarray:
        """``(N,)`` radii, µm (a view of :attr:`disc`)."""
        return self.disc[:, 2]

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, mask: np.ndarray) -> None:
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[mask])

    def add(self, ids, x, var, radius, ext) -> None:
        k = len(ids)
        disc = np.empty((k, 3))
        disc[:, :2] = np.asarray(x, float).reshape(-1, 2)
        disc[:, 2] = radius
        self.ids = np.concatenate([self.ids, ids])
        self.disc = np.vstack([self.disc, disc])
        self.var = np.concatenate([self.var, np.broadcast_to(np.asarray(var, float), (k,))])
        self.hits = np.concatenate([self.hits, np.ones(k, int)])
        self.missed = np.concatenate([self.missed, np.zeros(k, int)])
        self.ext = np.concatenate([self.ext, np.broadcast_to(np.asarray(ext, int), (k,))])

    def relax(self, n: int, a: float, traps: np.ndarray, qv: float, q_rest: float = 0.0) -> None:
        """Rows ``0..n-1`` take an Ornstein–Uhlenbeck step towards ``traps`` ``(n, 2)`` µm:
        ``x ← a·x + (1 − a)·T``, ``var ← a²·var + qv`` (µm²); the others ``var ← var + q_rest``."""
        _relax_rows(self.disc, self.var, n, a, 1.0 - a, traps, a * a, qv, q_rest)

    def correct(self, rows: np.ndarray, z: np.ndarray, dets: np.ndarray, zr: np.ndarray, r2: float,
                first_obstacle: int, max_missed: int, box: np.ndarray) -> int:
        """A frame: every row misses it except ``rows``, corrected by the detections ``z[dets]``
        µm (variance ``r2`` µm², radii ``zr[dets]``); returns how many rows from
        ``first_obstacle`` on now end (``max_missed`` misses, or out of ``box``
        ``(xmin, ymin, xmax, ymax)`` µm). See :func:`_correct_rows`."""
        return _correct_rows(self.disc, self.var, self.hits, self.missed, rows, dets, z, zr, r2, first_obstacle,
                             max_missed, box)

    def alive(self, first_obstacle: int, max_missed: int, box: np.ndarray) -> np.ndarray:
        """``(N,)`` mask of the rows that do not end (the criterion of :meth:`correct`)."""
        return _alive_rows(self.disc, self.missed, first_obstacle, max_missed, box)


__all__ = ["CellFilter", "FilterBank", "OrientationFilter"]
