"""Identification of the MPC model (:mod:`cellgrip.control.mpc_model`) from simulated pushes.

:func:`simulate_push` drives a formation around a free cell on the :class:`~cellgrip.sim.Simulator`
at the SLM rate (traps on the rig's 0.15 µm grid), along one direction at one speed with a seeded
random excitation across and along it; :func:`fit_gains` fits the contact-coupling gains and the
bead lag factor by least squares; :func:`prediction_error` scores a model on a held-out push
(N-tick open-loop prediction of the cell). The script ``studies/identify_mpc.py`` runs the whole
identification and writes the model data file ``cellgrip/data/mpc_model.json`` that
:data:`~cellgrip.control.mpc_model.FITTED_GAINS` and the other fitted tables are read from
(docs/mpc.md).
"""

from __future__ import annotations

import math

import numpy as np

from ..formations import Formation
from ..hardware.base import RigLimits
from ..physics import PhysicalParams
from .mpc_model import PushGains, lag_factor, predict


def simulate_push(formation: Formation, psi_rad: float, speed_um_s: float, total_power_w: float, *,
                  duration_s: float = 20.0, seed: int = 0, excitation: float = 0.5, theta_rad: float = 0.0,
                  params: PhysicalParams | None = None, limits: RigLimits | None = None) -> dict[str, np.ndarray]:
    """Push a free cell with ``formation`` along world angle ``psi_rad`` in the simulator.

    Every SLM tick the formation state moves by ``v·Δt`` along ``psi_rad`` plus a seeded uniform
    excitation of ``±excitation·v·Δt`` on each axis of the push frame (so the gains across the
    push are identifiable); the traps are set on the rig's grid with an equal power split.

    Returns
    -------
    dict
        Per tick k (``K + 1`` rows, state just before command k): ``x`` (commanded formation
        state, µm), ``beads_mean`` (mean bead centre, µm), ``nominal_mean`` (mean of the
        generator's beads at ``x``), ``cell`` (µm), and ``u`` (``K`` rows, the commanded
        displacements, µm); ``tick_s``, ``psi_rad``, ``theta_rad``.
    """
    from ..sim import Simulator

    p = params or PhysicalParams()
    lim = limits or RigLimits()
    dt = lim.tick_period_s
    rng = np.random.default_rng(seed)
    sim = Simulator(p, seed=seed)
    x = np.array([0.0, 0.0])
    ic = sim.add_particle(0.0, 0.0, radius=formation.cell_radius, kind="cell")
    ib = [sim.add_particle(float(bx), float(by), radius=formation.bead_radius, kind="bead")
          for bx, by in formation.beads(0.0, 0.0, theta_rad)]
    per_trap = np.full(formation.n, total_power_w / formation.n)
    sample = p.sample_power_w(per_trap)
    ticks = int(round(duration_s / dt))
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    along, across = np.array([c, s]), np.array([-s, c])
    xs, bm, nm, cell, us = [], [], [], [], []
    for k in range(ticks + 1):
        pos = sim.positions
        xs.append(x.copy())
        bm.append(pos[ib].mean(axis=0))
        nm.append(formation.beads(x[0], x[1], theta_rad).mean(axis=0))
        cell.append(pos[ic].copy())
        if k == ticks:
            break
        step = speed_um_s * dt
        a, b = rng.uniform(-excitation, excitation, 2) * step
        u = (step + a) * along + b * across
        us.append(u)
        x = x + u
        sim.set_traps(lim.quantise(formation.beads(x[0], x[1], theta_rad)), sample)
        sim.advance_to((k + 1) * dt)
    return {"x": np.array(xs), "beads_mean": np.array(bm), "nominal_mean": np.array(nm), "cell": np.array(cell),
            "u": np.array(us), "tick_s": dt, "psi_rad": float(psi_rad), "theta_rad": float(theta_rad)}


def _states(run: dict) -> tuple[np.ndarray, np.ndarray]:
    """Bead lag ``e`` and cell offset ``d`` per tick of a push, µm."""
    e = run["beads_mean"] - run["nominal_mean"]
    d = run["cell"] - run["x"]
    return e, d


def _push_frame(v: np.ndarray, psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])


def _rollout(theta: np.ndarray, phi: float, e0, d0, u, horizon: int) -> np.ndarray:
    """Cell offset ``d`` after ``horizon`` ticks from many starts at once (one push-frame axis).

    ``theta = (g, h, w)``; ``e0, d0`` ``(S,)`` start states; ``u`` ``(S, horizon)`` displacements.
    """
    g, h, w = theta
    e, d = e0.copy(), d0.copy()
    for j in range(horizon):
        e_next = phi * (e - u[:, j])
        d = d + g * (u[:, j] + e_next - e) + h * (e - d) + w - u[:, j]
        e = e_next
    return d


def held_ticks(run: dict, lost_um: float = 1.5) -> int:
    """Ticks of a push before the cell first lies farther than ``lost_um`` from its place (all if never)."""
    _, d = _states(run)
    far = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > lost_um)
    return int(far[0]) if len(far) else len(d)


def fit_gains(runs: list[dict], skip_s: float = 1.0, horizon: int = 10) -> tuple[PushGains, float, dict[str, float]]:
    """Least-squares gains and lag factor from pushes along one direction (relative to the body).

    The lag factor φ comes from the one-tick regression ``e⁺ = φ·(e − u) + const``; the gains
    ``(g, h)`` per push-frame axis (and the drift ``w`` along the push) minimise the squared
    error of the ``horizon``-tick open-loop prediction of the cell offset from every tick
    (:func:`scipy.optimize.least_squares`, bounded to ``g ∈ [0, 1.5]``, ``h ∈ [0, 1]``): the
    error the MPC cares about, and one a one-tick fit of the noisy contact gets badly wrong.

    Parameters
    ----------
    runs
        Pushes of :func:`simulate_push` (same formation, power and body-frame direction); a
        push is used up to the tick its cell is lost (:func:`held_ticks`).
    skip_s
        Transient at the start of each push left out of the fit, s.
    horizon
        Prediction horizon of the fit, ticks.

    Returns
    -------
    gains, phi, residuals
        :class:`PushGains`; the fitted lag factor φ; RMS residuals (µm): ``lag_um`` (one-tick
        bead lag), ``cell_par_um`` and ``cell_perp_um`` (``horizon``-tick cell offset).
    """
    from scipy.optimize import least_squares

    lag_x, lag_y = [], []
    starts = {0: ([], [], []), 1: ([], [], [])}  # axis -> e0, d0, u windows
    targets = {0: [], 1: []}
    for r in runs:
        e, d = _states(r)
        k0 = int(round(skip_s / r["tick_s"]))
        psi = r["psi_rad"]
        ef, df, uf = _push_frame(e, psi), _push_frame(d, psi), _push_frame(r["u"], psi)
        end = min(len(uf), held_ticks(r) - 1)  # a lost cell is no longer pushed
        sl = slice(k0, end)
        lag_x.append(np.column_stack([(ef[:-1] - uf)[sl].reshape(-1), np.tile([1.0, 0.0], len(uf[sl]))]))
        lag_y.append(ef[1:][sl].reshape(-1))
        ks = np.arange(k0, end - horizon + 1)
        if len(ks) == 0:
            continue
        for ax in (0, 1):
            starts[ax][0].append(ef[ks, ax])
            starts[ax][1].append(df[ks, ax])
            starts[ax][2].append(np.stack([uf[k:k + horizon, ax] for k in ks]))
            targets[ax].append(df[ks + horizon, ax])
    al, bl = np.vstack(lag_x), np.concatenate(lag_y)
    cl, *_ = np.linalg.lstsq(al, bl, rcond=None)
    phi = float(np.clip(cl[0], 0.0, 0.999999))
    fitted, rms = {}, {}
    for ax in (0, 1):
        e0, d0, u = (np.concatenate(a) for a in starts[ax])
        y = np.concatenate(targets[ax])
        with_w = ax == 0

        def resid(th):
            full = th if with_w else np.append(th, 0.0)
            return _rollout(full, phi, e0, d0, u, horizon) - y

        x0 = np.array([1.0, 0.2, 0.0] if with_w else [1.0, 0.2])
        lo = [0.0, 0.0, -0.5] if with_w else [0.0, 0.0]
        hi = [1.5, 1.0, 0.5] if with_w else [1.5, 1.0]
        sol = least_squares(resid, x0, bounds=(lo, hi))
        fitted[ax] = sol.x
        rms[ax] = float(np.sqrt(np.mean(sol.fun ** 2)))
    res = {"lag_um": float(np.sqrt(np.mean((al @ cl - bl) ** 2))), "cell_par_um": rms[0], "cell_perp_um": rms[1]}
    gains = PushGains(g_par=float(fitted[0][0]), g_perp=float(fitted[1][0]), h_par=float(fitted[0][1]),
                      h_perp=float(fitted[1][1]), w_par_um=float(fitted[0][2]))
    return gains, phi, res


def tau_from_phi(phi: float, tick_s: float) -> float:
    """Time constant (s) of a per-tick lag factor φ."""
    return -tick_s / math.log(phi) if 0.0 < phi < 1.0 else 0.0


def prediction_error(run: dict, gains: PushGains, phi: float, horizon: int = 10, skip_s: float = 1.0,
                     naive: bool = False) -> float:
    """RMS error (µm) of the model's ``horizon``-tick open-loop prediction of the cell on ``run``.

    From every tick k after ``skip_s`` the model starts at the measured ``x, e, d`` and is rolled
    forward under the commanded displacements; the cell at ``k + horizon`` is compared with the
    simulated one, up to the tick the cell is lost (:func:`held_ticks`). ``naive=True`` scores
    the model "the cell keeps its offset" (``d`` constant).
    """
    e, d = _states(run)
    u = run["u"]
    k0 = int(round(skip_s / run["tick_s"]))
    end = min(len(u), held_ticks(run) - 1)
    errs = []
    for k in range(k0, end - horizon + 1):
        if naive:
            pred = run["x"][k + horizon] + d[k]
        else:
            pred = predict(run["x"][k], e[k], d[k], u[k:k + horizon], gains, run["psi_rad"], phi)["cell"][-1]
        errs.append(pred - run["cell"][k + horizon])
    errs = np.asarray(errs)
    return float(np.sqrt(np.mean(np.sum(errs ** 2, axis=1))))


__all__ = ["fit_gains", "lag_factor", "prediction_error", "simulate_push", "tau_from_phi"]
