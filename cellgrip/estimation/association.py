"""Which detection belongs to which track: gated global nearest-neighbour assignment and
association by detection id (the data association of :class:`~cellgrip.estimation.KalmanEstimator`).

Tracks are rows of arrays (positions µm, per-axis variances µm², radii µm); detections are
``(k, 2)`` centres and ``(k,)`` apparent radii, µm. Both functions return ``(tracks,
detections)``: index arrays of the associated pairs.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

_BIG = 1e12
"""Cost of a pair outside the gate in the assignment problem (never chosen when any pair fits)."""


def gated_assignment(pos: np.ndarray, var: np.ndarray, rad: np.ndarray, z: np.ndarray, zr: np.ndarray, r2: float,
                     gate_sigmas: float, gate_min_um: float, radius_gate_um: float, rows_allowed=None,
                     cols_allowed=None) -> tuple[np.ndarray, np.ndarray]:
    """Gated global nearest-neighbour assignment of detections ``z`` (radii ``zr``) to tracks.

    Parameters
    ----------
    pos, var, rad
        Tracks: ``(N, 2)`` positions µm, ``(N,)`` per-axis variances µm², ``(N,)`` radii µm.
    z, zr
        Detections: ``(k, 2)`` centres and ``(k,)`` apparent radii, µm.
    r2
        Measurement variance per axis, µm².
    gate_sigmas, gate_min_um, radius_gate_um
        A pair is in the gate when its distance is at most ``max(gate_sigmas·√S, gate_min_um)``
        (``S = var + r2``) and its radius difference at most ``radius_gate_um``.
    rows_allowed, cols_allowed
        Boolean masks restricting the tracks and detections considered.

    Returns
    -------
    tracks, detections
        The pairs minimising the sum of ``d²/S + ln S`` over the gated pairs.
    """
    empty = np.zeros(0, int)
    if len(z) == 0:
        return empty, empty
    s = var + r2
    d2 = (pos[:, None, 0] - z[None, :, 0]) ** 2 + (pos[:, None, 1] - z[None, :, 1]) ** 2
    gate = np.maximum(gate_sigmas**2 * s, gate_min_um**2)
    ok = (d2 <= gate[:, None]) & (np.abs(rad[:, None] - zr[None, :]) <= radius_gate_um)
    if rows_allowed is not None:
        ok &= rows_allowed[:, None]
    if cols_allowed is not None:
        ok &= cols_allowed[None, :]
    rows = np.flatnonzero(ok.any(axis=1))
    if len(rows) == 0:
        return empty, empty
    cols = np.flatnonzero(ok.any(axis=0))
    sub_ok = ok[rows][:, cols]
    # one candidate per row and column: no assignment problem to solve
    if sub_ok.sum() == len(rows) == len(cols):
        r, c = np.nonzero(sub_ok)
        return rows[r], cols[c]
    # imported here: scipy.optimize takes ≈ 1.2 s to import, and labelled detections (the
    # simulated rig's default) never need it — every fresh worker process would pay it
    from scipy.optimize import linear_sum_assignment

    cost = np.where(sub_ok, d2[rows][:, cols] / s[rows, None] + np.log(s[rows, None]), _BIG)
    r, c = linear_sum_assignment(cost)
    good = sub_ok[r, c]
    return rows[r[good]], cols[c[good]]


def by_id(track_ext: np.ndarray, ids: np.ndarray, n_detections: int,
          geometric: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Association by detection id.

    Parameters
    ----------
    track_ext
        ``(N,)`` detection id each track has learnt, ``-1``: none yet.
    ids
        ``(k,)`` ids of the detections.
    n_detections
        ``k``.
    geometric
        ``geometric(rows_allowed, cols_allowed)``: the geometric association (e.g.
        :func:`gated_assignment`) of the tracks without an id to the detections no track claims
        by id (boolean masks), used when there are both.
    """
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    pos = np.minimum(np.searchsorted(sorted_ids, track_ext), max(len(ids) - 1, 0))
    hit = (track_ext >= 0) & (sorted_ids[pos] == track_ext) if len(ids) else np.zeros(len(track_ext), bool)
    tracks = np.flatnonzero(hit)
    dets = order[pos[hit]]
    unlabelled = track_ext < 0
    if unlabelled.any() and n_detections > len(dets):
        free = np.ones(n_detections, bool)
        free[dets] = False
        t_geo, d_geo = geometric(unlabelled, free)
        tracks = np.concatenate([tracks, t_geo])
        dets = np.concatenate([dets, d_geo])
    return tracks, dets


__all__ = ["by_id", "gated_assignment"]
