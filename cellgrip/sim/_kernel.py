"""The compiled hot path of the simulator: Euler–Maruyama steps of overdamped discs.

Pure functions on arrays, compiled with numba (``cache=True``). The random numbers come from a
xoshiro256+ generator whose 4-word state lives in the caller's array, so every
:class:`~cellgrip.sim.Simulator` owns an independent, reproducible stream.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NOISE_KINDS = {"gaussian": 0, "uniform": 1}
"""Noise distributions: Gaussian (Box–Muller) or uniform of unit variance (Dünweg & Paul 1991)."""


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def _next_u01(s):
    """xoshiro256+ → a double in [0, 1); advances the state ``s`` (uint64[4]) in place."""
    result = s[0] + s[3]
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return (result >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def seed_state(seed_words):
    """A xoshiro256+ state from four 64-bit words (must not be all zero)."""
    s = np.empty(4, dtype=np.uint64)
    for i in range(4):
        s[i] = np.uint64(seed_words[i])
    return s


@njit(cache=True)
def advance(pos, n_steps, dt, mobility, noise_amp, radii, kind, traps, trap_force_scale,
            tables, du, u_max, contact_k, walls, has_walls, drift, rng, noise_kind,
            record_every, out, out_start):
    """Advance ``pos`` (N, 2) by ``n_steps`` Euler–Maruyama steps, in place.

    Parameters
    ----------
    pos
        (N, 2) positions, µm; updated in place.
    n_steps, dt
        Number of steps and the step, s.
    mobility, noise_amp
        (N,) 1/γ (µm/(pN·s)) and √(2·kT·dt/γ) (µm).
    radii, kind
        (N,) radii (µm) and kind codes (0 bead, 1 cell: the row of ``tables``).
    traps, trap_force_scale
        (K, 2) trap positions (µm) and (K,) force scales n_medium·P/c (pN).
    tables, du, u_max
        (2, M) lateral efficiency Q(u) per kind on the grid u = 0, du, …; zero past ``u_max``.
    contact_k
        Harmonic overlap stiffness, pN/µm (discs and walls).
    walls, has_walls
        (4,) xmin, ymin, xmax, ymax (µm) of the workspace and whether walls act.
    drift
        (2,) uniform flow velocity, µm/s.
    rng
        uint64[4] xoshiro256+ state; advanced in place.
    noise_kind
        0 Gaussian, 1 uniform (unit variance).
    record_every, out, out_start
        Every ``record_every`` steps the positions go to ``out[out_start + j]``.

    Returns
    -------
    int
        Number of records written.
    """
    n = pos.shape[0]
    k = traps.shape[0]
    m = tables.shape[1]
    fx = np.zeros(n)
    fy = np.zeros(n)
    sqrt3 = np.sqrt(3.0)
    two_pi = 2.0 * np.pi
    n_rec = 0
    max_r = 0.0
    for i in range(n):
        if radii[i] > max_r:
            max_r = radii[i]
    for step in range(n_steps):
        for i in range(n):
            fx[i] = 0.0
            fy[i] = 0.0
        # traps act on every particle under them
        for j in range(k):
            scale = trap_force_scale[j]
            if scale <= 0.0:
                continue
            tx = traps[j, 0]
            ty = traps[j, 1]
            for i in range(n):
                dx = pos[i, 0] - tx
                dy = pos[i, 1] - ty
                reach = u_max * radii[i]
                if dx > reach or dx < -reach or dy > reach or dy < -reach:
                    continue
                r2 = dx * dx + dy * dy
                if r2 >= reach * reach or r2 == 0.0:
                    continue
                r = np.sqrt(r2)
                u = r / (radii[i] * du)
                idx = int(u)
                if idx >= m - 1:
                    continue
                w = u - idx
                row = kind[i]
                q = tables[row, idx] * (1.0 - w) + tables[row, idx + 1] * w
                f = q * scale / r
                fx[i] -= f * dx
                fy[i] -= f * dy
        # soft contact between all discs
        for i in range(n - 1):
            xi = pos[i, 0]
            yi = pos[i, 1]
            ri = radii[i]
            for j in range(i + 1, n):
                cut = ri + radii[j]
                dx = xi - pos[j, 0]
                if dx >= cut or dx <= -cut:
                    continue
                dy = yi - pos[j, 1]
                if dy >= cut or dy <= -cut:
                    continue
                r2 = dx * dx + dy * dy
                if r2 >= cut * cut:
                    continue
                r = np.sqrt(r2)
                if r > 0.0:
                    f = contact_k * (cut - r) / r
                    fx[i] += f * dx
                    fy[i] += f * dy
                    fx[j] -= f * dx
                    fy[j] -= f * dy
        if has_walls:
            for i in range(n):
                ri = radii[i]
                g = pos[i, 0] - ri - walls[0]
                if g < 0.0:
                    fx[i] -= contact_k * g
                g = walls[2] - pos[i, 0] - ri
                if g < 0.0:
                    fx[i] += contact_k * g
                g = pos[i, 1] - ri - walls[1]
                if g < 0.0:
                    fy[i] -= contact_k * g
                g = walls[3] - pos[i, 1] - ri
                if g < 0.0:
                    fy[i] += contact_k * g
        # Euler–Maruyama update
        for i in range(n):
            if noise_kind == 0:
                # one Box–Muller pair per particle and step: the stream does not depend on how a
                # run is split into calls
                u1 = _next_u01(rng)
                u2 = _next_u01(rng)
                rad = np.sqrt(-2.0 * np.log(1.0 - u1))
                xi1 = rad * np.cos(two_pi * u2)
                xi2 = rad * np.sin(two_pi * u2)
            else:
                xi1 = sqrt3 * (2.0 * _next_u01(rng) - 1.0)
                xi2 = sqrt3 * (2.0 * _next_u01(rng) - 1.0)
            mob = mobility[i]
            pos[i, 0] += (fx[i] * mob + drift[0]) * dt + noise_amp[i] * xi1
            pos[i, 1] += (fy[i] * mob + drift[1]) * dt + noise_amp[i] * xi2
        if record_every > 0 and (step + 1) % record_every == 0:
            for i in range(n):
                out[out_start + n_rec, i, 0] = pos[i, 0]
                out[out_start + n_rec, i, 1] = pos[i, 1]
            n_rec += 1
    return n_rec
