"""The MPC's prediction model: a linear, discrete-time model of a formation at the SLM rate.

State at SLM tick k (all µm, world frame):

* ``x`` — the commanded formation state (cell position of the Table I generator); the traps
  integrate the commanded per-tick displacement ``u``: ``x⁺ = x + u``;
* ``e`` — bead lag, mean bead position minus its trap: the beads follow their traps as a
  first-order lag with time constant ``τ = γ_bead/k(P)`` (trap stiffness ``k`` at the
  commanded power): ``e⁺ = φ·(e − u)``, ``φ = exp(−Δt/τ)``;
* ``d`` — cell offset from the formation state, ``d = cell − x``. The cell is pushed by the
  contacting beads: with the push frame ``R(ψ)`` (ψ the push direction),
  ``Δcell = R·G·Rᵀ·Δb + R·H·Rᵀ·(e − d) + R·w``, ``Δb = u + e⁺ − e`` the move of the beads,
  ``G = diag(g_par, g_perp)`` the contact-coupling gains, ``H = diag(h_par, h_perp)`` the
  relaxation of the cell to its place in the formation and ``w = (w_par, 0)`` a drift per tick.

The gains are identified from the simulator (:func:`identify` and the script
``studies/identify_mpc.py``; fitted values, residuals and how to rerun: ``docs/mpc.md``) and
stored in the package data file ``cellgrip/data/mpc_model.json``, read at import into
:data:`FITTED_GAINS` (per formation, power level and push direction relative to the formation's
body frame), :data:`FITTED_LAG_PHI` and :data:`FITTED_HOLD_SPEEDS`; :func:`gains_for` looks the
gains up using the formation's symmetry.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..formations import Formation
from ..physics import PhysicalParams

POWER_LEVELS = ("table2", "low")
"""Power levels of the identification: Table II's 7 µm/s power and :data:`LOW_POWER_FRACTION` of it."""

LOW_POWER_FRACTION = 0.3
"""The ``low`` power level, as a fraction of Table II's 7 µm/s power (the minimum-dose regime)."""

IDENT_DIRECTIONS_DEG = {"G2": (0.0, 30.0), "G3": (0.0, 30.0), "G4": (0.0, 22.5, 45.0), "G6": (0.0, 15.0, 30.0)}
"""Push directions identified per formation, degrees from the body frame's x axis (the heading).

With the formations' symmetry (G2/G3 mirror about the heading, G4 every 90°, G6 every 60°, both
mirror-symmetric) these cover every direction; G2/G3 only translate roughly along the heading
(rotation is a maneuver), so their table stops at 30°.
"""

IDENT_SPEEDS_UM_S = (0.5, 1.0, 1.5)
"""Push speeds of the identification, µm/s."""

def model_to_json(model: dict) -> str:
    """The text of ``cellgrip/data/mpc_model.json`` for ``model`` (keys ``identification``,
    ``fitted_gains``, ``fitted_lag_phi``, ``fitted_hold_speeds``, as :func:`model_from_json`
    returns them); floats as their exact repr."""
    gains = {k: {lv: {repr(float(d)): list(g) for d, g in t.items()} for lv, t in v.items()}
             for k, v in model["fitted_gains"].items()}
    hold = {k: {lv: list(pt) for lv, pt in v.items()} for k, v in model["fitted_hold_speeds"].items()}
    data = {"identification": model["identification"], "fitted_gains": gains,
            "fitted_lag_phi": model["fitted_lag_phi"], "fitted_hold_speeds": hold}
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def model_from_json(text: str) -> dict:
    """The model tables from the text of :func:`model_to_json`: directions as float keys, gain
    rows and hold-speed points as tuples."""
    data = json.loads(text)
    gains = {k: {lv: {float(d): tuple(g) for d, g in t.items()} for lv, t in v.items()}
             for k, v in data["fitted_gains"].items()}
    hold = {k: {lv: tuple(pt) for lv, pt in v.items()} for k, v in data["fitted_hold_speeds"].items()}
    return {"identification": data["identification"], "fitted_gains": gains,
            "fitted_lag_phi": data["fitted_lag_phi"], "fitted_hold_speeds": hold}


def _read_model() -> dict:
    return model_from_json((resources.files("cellgrip") / "data" / "mpc_model.json").read_text(encoding="utf-8"))


MODEL = _read_model()
"""The identified model as read from the package data file ``cellgrip/data/mpc_model.json``
(written by ``studies/identify_mpc.py``): ``identification`` (its ``seed`` and ``duration_s``
per push) and the tables below."""

FITTED_GAINS: dict[str, dict[str, dict[float, tuple[float, float, float, float, float]]]] = MODEL["fitted_gains"]
"""Contact-coupling gains: kind -> power level -> push direction (deg, body frame) ->
``(g_par, g_perp, h_par, h_perp, w_par_um)`` (see :class:`PushGains`). Identification output (seed 0;
docs/mpc.md has the fit's residuals and how to rerun), not hand-tuned: rerun the script to refresh them."""

FITTED_LAG_PHI: dict[str, dict[str, float]] = MODEL["fitted_lag_phi"]
"""Bead lag factor φ per tick: kind -> power level -> φ (``τ = −Δt/ln φ``, compared with ``γ/k`` in docs/mpc.md)."""

FITTED_HOLD_SPEEDS: dict[str, dict[str, tuple[float, float]]] = MODEL["fitted_hold_speeds"]
"""Points of the escape bound: kind -> power level -> (total laser power W, fastest speed µm/s at
which the formation held its cell in every pushed direction of the identification). Lower bounds:
1.5 µm/s was the fastest speed tried. :func:`hold_speed_line` joins them."""


def hold_speed_line(kind: str, table: dict | None = None) -> tuple[float, float] | None:
    """Escape bound ``v ≤ a + b·P`` (µm/s, µm/s per W) through the identified hold speeds.

    The line through the two levels' points (a non-negative slope; flat at the smaller speed
    otherwise), valid between the two powers — the minimum-dose mode's power range. ``None`` for
    an unidentified formation.
    """
    pts = (FITTED_HOLD_SPEEDS if table is None else table).get(kind)
    if not pts or "low" not in pts or "table2" not in pts:
        return None
    (p0, v0), (p1, v1) = pts["low"], pts["table2"]
    if p1 <= p0 or v1 <= v0:
        return float(min(v0, v1)), 0.0
    b = (v1 - v0) / (p1 - p0)
    return float(v0 - b * p0), float(b)


@dataclass(frozen=True)
class PushGains:
    """Contact-coupling gains of one formation for one push direction (push frame).

    Attributes
    ----------
    g_par, g_perp
        Cell displacement per bead displacement along / across the push direction.
    h_par, h_perp
        Per-tick relaxation of the cell offset towards the beads' place (``e − d``), along / across.
    w_par_um
        Drift of the cell along the push direction per tick, µm.
    """

    g_par: float = 1.0
    g_perp: float = 1.0
    h_par: float = 0.0
    h_perp: float = 0.0
    w_par_um: float = 0.0

    def matrices(self, psi_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame ``G``, ``H`` (2×2) and drift ``w`` (2,) for push direction ``psi_rad``."""
        c, s = math.cos(psi_rad), math.sin(psi_rad)
        r = np.array([[c, -s], [s, c]])
        g = r @ np.diag([self.g_par, self.g_perp]) @ r.T
        h = r @ np.diag([self.h_par, self.h_perp]) @ r.T
        return g, h, r[:, 0] * self.w_par_um


def _fold_direction(kind: str, beta_rad: float) -> float:
    """Body-frame push angle folded into the identified range by the formation's symmetry, deg."""
    b = math.degrees(beta_rad) % 360.0
    period = {"G2": 360.0, "G3": 360.0, "G4": 90.0, "G6": 60.0}[kind]
    b = b % period
    return min(b, period - b)


def gains_for(formation: Formation, psi_rad: float, theta_rad: float, level: str = "table2",
              table: dict | None = None) -> PushGains:
    """The identified gains for a push along world angle ``psi_rad`` of a formation at heading ``theta_rad``.

    Linear interpolation between the identified directions (after folding by symmetry); an
    unidentified formation or level gives :class:`PushGains` ``()`` (the cell moves with the beads).
    """
    tab = (FITTED_GAINS if table is None else table).get(formation.kind, {}).get(level)
    if not tab:
        return PushGains()
    beta = _fold_direction(formation.kind, psi_rad - theta_rad)
    dirs = sorted(tab)
    vals = np.array([tab[k] for k in dirs], float)
    row = [float(np.interp(beta, dirs, vals[:, j])) for j in range(vals.shape[1])]
    return PushGains(*row)


def lag_time_constant_s(params: PhysicalParams, formation: Formation, total_power_w: float) -> float:
    """Theory's bead lag time constant ``τ = γ_bead/k`` at total laser power ``total_power_w`` (equal split), s."""
    sample_w = params.per_trap_power_w(total_power_w, formation.n)
    k = params.trap_stiffness_pn_um(sample_w)
    return params.drag_pn_s_um(formation.bead_radius, params.bead_gap_um) / k


def lag_factor(tau_s: float, tick_s: float) -> float:
    """Per-tick lag factor ``φ = exp(−Δt/τ)``."""
    return math.exp(-tick_s / tau_s) if tau_s > 0 else 0.0


def predict(x0, e0, d0, u_seq, gains: PushGains, psi_rad: float, phi: float, drift_um=None) -> dict[str, np.ndarray]:
    """Roll the model forward under the displacements ``u_seq`` ``(N, 2)`` µm.

    Parameters
    ----------
    x0, e0, d0
        Initial formation state, bead lag and cell offset ``(2,)``, µm.
    u_seq
        ``(N, 2)`` per-tick formation displacements, µm.
    gains, psi_rad
        Push gains and push direction (world angle, rad).
    phi
        Bead lag factor per tick.
    drift_um
        Extra per-tick cell drift ``(2,)`` µm (a flow estimate), added to the gains' drift.

    Returns
    -------
    dict
        ``x``, ``e``, ``d``, ``cell``: ``(N + 1, 2)`` arrays, row 0 the initial state.
    """
    g, h, w = gains.matrices(psi_rad)
    if drift_um is not None:
        w = w + np.asarray(drift_um, float)
    u_seq = np.asarray(u_seq, float).reshape(-1, 2)
    n = len(u_seq)
    x = np.zeros((n + 1, 2))
    e = np.zeros((n + 1, 2))
    d = np.zeros((n + 1, 2))
    x[0], e[0], d[0] = x0, e0, d0
    for k in range(n):
        u = u_seq[k]
        x[k + 1] = x[k] + u
        e[k + 1] = phi * (e[k] - u)
        db = u + e[k + 1] - e[k]
        dc = g @ db + h @ (e[k] - d[k]) + w
        d[k + 1] = d[k] + dc - u
    return {"x": x, "e": e, "d": d, "cell": x + d}


__all__ = ["FITTED_GAINS", "FITTED_HOLD_SPEEDS", "FITTED_LAG_PHI", "IDENT_DIRECTIONS_DEG", "IDENT_SPEEDS_UM_S", "LOW_POWER_FRACTION",
           "MODEL", "POWER_LEVELS", "PushGains", "gains_for", "hold_speed_line", "lag_factor",
           "lag_time_constant_s", "model_from_json", "model_to_json", "predict"]
