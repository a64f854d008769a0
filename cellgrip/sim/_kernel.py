"""The compiled hot path of the simulator: Euler–Maruyama steps of overdamped discs.

Pure functions on arrays, compiled with numba (``cache=True``):

* a xoshiro256++ generator whose 4-word state lives in the caller's array (every
  :class:`~cellgrip.sim.Simulator` owns an independent, reproducible stream) and Gaussian
  deviates from it by the ziggurat method (Marsaglia & Tsang 2000, Doornik's ZIGNOR variant);
* Verlet neighbour lists (particle pairs, trap–particle pairs, particles near a wall) rebuilt
  whenever a particle has moved more than half the skin since the last build — the forces are
  exactly those of the all-pairs sum, only the bookkeeping is cheaper;
* :func:`advance`, the step loop; its force sum (:func:`_add_forces`: traps, soft contact,
  walls) and disc step (:func:`_step_disc`) are inlined helpers that the rigid-body loop
  :func:`cellgrip.sim._rigid.advance_rigid` shares.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NOISE_KINDS = {"gaussian": 0, "uniform": 1}
"""Noise distributions: Gaussian (ziggurat) or uniform of unit variance (Dünweg & Paul 1991)."""

ZIG_C = 128
ZIG_R = 3.442619855899
ZIG_V = 9.91256303526217e-3


def ziggurat_tables() -> tuple[np.ndarray, np.ndarray]:
    """Layer abscissae ``x`` (C + 1,) and ratios ``x[i+1]/x[i]`` (C,) of the 128-layer ziggurat."""
    x = np.zeros(ZIG_C + 1)
    f = math.exp(-0.5 * ZIG_R * ZIG_R)
    x[0] = ZIG_V / f
    x[1] = ZIG_R
    for i in range(2, ZIG_C):
        x[i] = math.sqrt(-2.0 * math.log(ZIG_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    x[ZIG_C] = 0.0
    return x, x[1:] / x[:-1]


ZIG_X, ZIG_RATIO = ziggurat_tables()


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def _next_u64(s):
    """xoshiro256++: next 64-bit word; advances the state ``s`` (uint64[4]) in place."""
    result = _rotl(s[0] + s[3], 23) + s[0]
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@njit(cache=True, inline="always")
def _next_u01(s):
    """A double in [0, 1) from the top 53 bits."""
    return (_next_u64(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _normal_tail(s, negative):
    while True:
        x = math.log(1.0 - _next_u01(s)) / ZIG_R
        y = math.log(1.0 - _next_u01(s))
        if -2.0 * y >= x * x:
            break
    return x - ZIG_R if negative else ZIG_R - x


@njit(cache=True, inline="always")
def _next_normal(s, zx, zr):
    """A standard normal deviate (ziggurat)."""
    while True:
        r = _next_u64(s)
        u = 2.0 * ((r >> np.uint64(11)) * (1.0 / 9007199254740992.0)) - 1.0
        i = np.int64(r & np.uint64(127))
        if abs(u) < zr[i]:
            return u * zx[i]
        if i == 0:
            return _normal_tail(s, u < 0.0)
        x = u * zx[i]
        f0 = math.exp(-0.5 * (zx[i] * zx[i] - x * x))
        f1 = math.exp(-0.5 * (zx[i + 1] * zx[i + 1] - x * x))
        if f1 + _next_u01(s) * (f0 - f1) < 1.0:
            return x


@njit(cache=True)
def seed_state(seed_words):
    """A xoshiro256++ state from four 64-bit words (must not be all zero)."""
    s = np.empty(4, dtype=np.uint64)
    for i in range(4):
        s[i] = np.uint64(seed_words[i])
    return s


@njit(cache=True)
def normals(s, n):
    """``n`` standard normal deviates from the stream ``s`` (for tests of the generator)."""
    out = np.empty(n)
    for k in range(n):
        out[k] = _next_normal(s, ZIG_X, ZIG_RATIO)
    return out


@njit(cache=True)
def _build_lists(pos, radii, traps, reach_u, skin, walls, has_walls, pairs, tpairs, near_wall, ref, counts,
                 active, isolated, tconst, trap_force_scale, kind, inv_ds, m):
    n = pos.shape[0]
    busy = np.zeros(n, dtype=np.bool_)
    npair = 0
    for i in range(n - 1):
        for j in range(i + 1, n):
            cut = radii[i] + radii[j] + skin
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            if dx * dx + dy * dy < cut * cut:
                pairs[npair, 0] = i
                pairs[npair, 1] = j
                npair += 1
                busy[i] = True
                busy[j] = True
    ntp = 0
    for j in range(traps.shape[0]):
        for i in range(n):
            # traps do not move between builds: half the skin covers the particle's motion
            cut = reach_u * radii[i] + 0.5 * skin
            dx = pos[i, 0] - traps[j, 0]
            dy = pos[i, 1] - traps[j, 1]
            if dx * dx + dy * dy < cut * cut:
                tpairs[ntp, 0] = j
                tpairs[ntp, 1] = i
                tpairs[ntp, 2] = kind[i] * m
                ia = 1.0 / radii[i]
                tconst[ntp, 0] = ia * ia * inv_ds
                tconst[ntp, 1] = trap_force_scale[j] * ia
                ntp += 1
                busy[i] = True
    nw = 0
    if has_walls:
        for i in range(n):
            m = radii[i] + skin
            if (pos[i, 0] - walls[0] < m or walls[2] - pos[i, 0] < m or pos[i, 1] - walls[1] < m
                    or walls[3] - pos[i, 1] < m):
                near_wall[nw] = i
                nw += 1
                busy[i] = True
    na = 0
    ni = 0
    for i in range(n):
        ref[i, 0] = pos[i, 0]
        ref[i, 1] = pos[i, 1]
        if busy[i]:
            active[na] = i
            na += 1
        else:
            isolated[ni] = i
            ni += 1
    counts[0] = npair
    counts[1] = ntp
    counts[2] = nw
    counts[3] += 1  # number of builds
    counts[4] = na
    counts[5] = ni


@njit(cache=True)
def _flush_isolated(pos, lag, dt, noise_amp, drift, rng, ref, half_skin2, counts, isolated):
    """Advance every isolated particle by ``lag`` steps of free diffusion at once (exact)."""
    if lag == 0:
        return False
    moved = False
    sq = math.sqrt(lag)
    for p in range(counts[5]):
        i = isolated[p]
        a = noise_amp[i] * sq
        x = pos[i, 0] + drift[0] * dt * lag + a * _next_normal(rng, ZIG_X, ZIG_RATIO)
        y = pos[i, 1] + drift[1] * dt * lag + a * _next_normal(rng, ZIG_X, ZIG_RATIO)
        pos[i, 0] = x
        pos[i, 1] = y
        ddx = x - ref[i, 0]
        ddy = y - ref[i, 1]
        if ddx * ddx + ddy * ddy > half_skin2:
            moved = True
    return moved


@njit(cache=True, inline="always")
def _add_forces(pos, fx, fy, radii, traps, tpairs, tconst, flat, m, pairs, near_wall, counts, contact_k, walls):
    """Add to ``fx``, ``fy`` (N,) (pN) the forces at positions ``pos`` (N, 2) µm: every listed trap
    pair (table ``flat``, row length ``m``), the harmonic soft contact ``contact_k`` (pN/µm) of every
    listed disc pair and the walls ``walls`` (µm) on every listed particle near one.

    Shared by :func:`advance` and :func:`cellgrip.sim._rigid.advance_rigid` (inlined in both).
    """
    # traps act on every particle under them
    for p in range(counts[1]):
        j = tpairs[p, 0]
        i = tpairs[p, 1]
        dx = pos[i, 0] - traps[j, 0]
        dy = pos[i, 1] - traps[j, 1]
        t = (dx * dx + dy * dy) * tconst[p, 0]
        idx = int(t)
        if idx >= m - 1:
            continue
        w = t - idx
        k0 = tpairs[p, 2] + idx
        g = flat[k0] + (flat[k0 + 1] - flat[k0]) * w
        f = g * tconst[p, 1]
        fx[i] -= f * dx
        fy[i] -= f * dy
    # soft contact between all discs
    for p in range(counts[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        cut = radii[i] + radii[j]
        dx = pos[i, 0] - pos[j, 0]
        dy = pos[i, 1] - pos[j, 1]
        r2 = dx * dx + dy * dy
        if r2 >= cut * cut or r2 == 0.0:
            continue
        r = math.sqrt(r2)
        f = contact_k * (cut - r) / r
        fx[i] += f * dx
        fy[i] += f * dy
        fx[j] -= f * dx
        fy[j] -= f * dy
    for p in range(counts[2]):
        i = near_wall[p]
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


@njit(cache=True, inline="always")
def _put(pos, ref, i, x, y, half_skin2):
    """Set ``pos[i]`` to ``(x, y)`` µm; True if that is more than half the skin (``half_skin2``,
    µm²) from ``ref[i]``, its position at the last list build."""
    pos[i, 0] = x
    pos[i, 1] = y
    ddx = x - ref[i, 0]
    ddy = y - ref[i, 1]
    return ddx * ddx + ddy * ddy > half_skin2


@njit(cache=True, inline="always")
def _step_disc(i, pos, ref, fx, fy, mobility, noise_amp, drift, dt, rng, noise_kind, zx, zr, sqrt3, half_skin2):
    """One Euler–Maruyama step of disc ``i`` under the force ``(fx[i], fy[i])`` (pN), in place:
    ``x ← x + (F/γ + u_flow)·dt + √(2kT·dt/γ)·ξ`` with two deviates of kind ``noise_kind``
    (0 Gaussian, 1 uniform). True if it has moved more than half the skin since the last build.

    Shared by :func:`advance` and :func:`cellgrip.sim._rigid.advance_rigid` (inlined in both).
    """
    if noise_kind == 0:
        xi1 = _next_normal(rng, zx, zr)
        xi2 = _next_normal(rng, zx, zr)
    else:
        xi1 = sqrt3 * (2.0 * _next_u01(rng) - 1.0)
        xi2 = sqrt3 * (2.0 * _next_u01(rng) - 1.0)
    mob = mobility[i]
    x = pos[i, 0] + (fx[i] * mob + drift[0]) * dt + noise_amp[i] * xi1
    y = pos[i, 1] + (fy[i] * mob + drift[1]) * dt + noise_amp[i] * xi2
    return _put(pos, ref, i, x, y, half_skin2)


@njit(cache=True, error_model="numpy", fastmath={"contract", "arcp", "nsz"})
def advance(pos, n_steps, dt, mobility, noise_amp, radii, inv_radius, kind, traps, trap_force_scale,
            tables, ds, u_max, contact_k, walls, has_walls, drift, rng, noise_kind,
            record_every, out, out_start, skin, pairs, tpairs, near_wall, ref, counts, valid,
            active, isolated, block, tconst):
    """Advance ``pos`` (N, 2) by ``n_steps`` Euler–Maruyama steps, in place.

    Particles with no disc, trap or wall within the neighbour skin ("isolated") feel no force:
    their motion is free diffusion (plus flow), which is integrated exactly in blocks of up to
    ``block`` steps (one Gaussian of variance ``lag·2kT·dt/γ``), flushed before every record,
    every neighbour-list rebuild and at the end of the call.

    Parameters
    ----------
    pos
        (N, 2) positions, µm; updated in place.
    n_steps, dt
        Number of steps and the step, s.
    mobility, noise_amp
        (N,) 1/γ (µm/(pN·s)) and √(2·kT·dt/γ) (µm).
    radii, inv_radius, kind
        (N,) radii (µm), 1/radii and kind codes (0 bead, 1 cell: the row of ``tables``).
    traps, trap_force_scale
        (K, 2) trap positions (µm) and (K,) force scales n_medium·P/c (pN).
    tables, ds, u_max
        (2, M) ``Q(u)/u`` per kind on the grid ``u² = 0, ds, …`` (``u`` = offset/radius),
        C-contiguous; zero past ``u_max``.
    contact_k
        Harmonic overlap stiffness, pN/µm (discs and walls).
    walls, has_walls
        (4,) xmin, ymin, xmax, ymax (µm) of the workspace and whether walls act.
    drift
        (2,) uniform flow velocity, µm/s.
    rng
        uint64[4] xoshiro256++ state; advanced in place.
    noise_kind
        0 Gaussian, 1 uniform (unit variance).
    record_every, out, out_start
        Every ``record_every`` steps the positions go to ``out[out_start + j]``, as long as
        ``out`` has rows left.
    skin, pairs, tpairs, near_wall, ref, counts, valid, active, isolated
        Neighbour-list skin (µm) and storage: (N(N−1)/2, 2) pairs, (K·N, 2) trap–particle
        pairs (trap, particle, table offset), (N,) particles near a wall, (N, 2) positions at the
        last build, int64[6] counts (pairs, trap pairs, wall particles, builds, active,
        isolated), ``valid[0]`` (0 forces a rebuild), (N,) active and isolated particle indices.
    block
        Longest block of exact free-diffusion steps for isolated particles.
    tconst
        (K·N, 2) per trap pair ``1/(a²·ds)`` and ``scale/a`` (filled at each build).

    Returns
    -------
    int
        Number of records written.
    """
    n = pos.shape[0]
    m = tables.shape[1]
    inv_ds = 1.0 / ds
    flat = tables.ravel()
    fx = np.zeros(n)
    fy = np.zeros(n)
    sqrt3 = math.sqrt(3.0)
    half_skin2 = 0.25 * skin * skin
    zx = ZIG_X
    zr = ZIG_RATIO
    n_rec = 0
    max_rec = out.shape[0] - out_start
    lag = 0
    if valid[0] == 0:
        _build_lists(pos, radii, traps, u_max, skin, walls, has_walls, pairs, tpairs, near_wall, ref, counts,
                     active, isolated, tconst, trap_force_scale, kind, inv_ds, m)
        valid[0] = 1
    for step in range(n_steps):
        na = counts[4]
        for p in range(na):
            i = active[p]
            fx[i] = 0.0
            fy[i] = 0.0
        _add_forces(pos, fx, fy, radii, traps, tpairs, tconst, flat, m, pairs, near_wall, counts, contact_k, walls)
        # Euler–Maruyama update of the active particles
        rebuild = False
        for p in range(na):
            if _step_disc(active[p], pos, ref, fx, fy, mobility, noise_amp, drift, dt, rng, noise_kind, zx, zr, sqrt3,
                          half_skin2):
                rebuild = True
        lag += 1
        recording = record_every > 0 and (step + 1) % record_every == 0 and n_rec < max_rec
        if lag >= block or recording or rebuild or step == n_steps - 1:
            if _flush_isolated(pos, lag, dt, noise_amp, drift, rng, ref, half_skin2, counts, isolated):
                rebuild = True
            lag = 0
        if rebuild:
            _build_lists(pos, radii, traps, u_max, skin, walls, has_walls, pairs, tpairs, near_wall, ref, counts,
                         active, isolated, tconst, trap_force_scale, kind, inv_ds, m)
        if recording:
            for i in range(n):
                out[out_start + n_rec, i, 0] = pos[i, 0]
                out[out_start + n_rec, i, 1] = pos[i, 1]
            n_rec += 1
    return n_rec
