"""The compiled step loop of a scene with rigid bodies (:class:`~cellgrip.sim.bodies.RigidBody`).

:func:`advance_rigid` is :func:`cellgrip.sim._kernel.advance` with rigid bodies: the forces on
every disc are the same (the kernel's neighbour lists, trap force table, contact and wall law:
:func:`~cellgrip.sim._kernel._add_forces`, inlined), contacts between members of one body are
dropped from the pair list, free discs take the same Euler–Maruyama step every step (no exact
free-diffusion blocks), and each body takes one step of its pose from the force and torque on its
members, after which the members are put back at their body-frame offsets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernel import ZIG_RATIO, ZIG_X, _add_forces, _build_lists, _next_normal, _next_u01, _put, _step_disc


@njit(cache=True)
def _drop_intra_body_pairs(pairs, counts, body_of):
    """Remove from the first ``counts[0]`` rows of ``pairs`` every pair of members of one body
    (``body_of`` (N,): body index, −1 for a free disc); keeps the order of the rest."""
    k = 0
    for p in range(counts[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if body_of[i] >= 0 and body_of[i] == body_of[j]:
            continue
        pairs[k, 0] = i
        pairs[k, 1] = j
        k += 1
    counts[0] = k


@njit(cache=True, inline="always")
def _deviate(rng, noise_kind, zx, zr, sqrt3):
    """One unit-variance deviate: Gaussian (ziggurat) for ``noise_kind`` 0, uniform for 1."""
    if noise_kind == 0:
        return _next_normal(rng, zx, zr)
    return sqrt3 * (2.0 * _next_u01(rng) - 1.0)


@njit(cache=True, inline="always")
def _place_members(pos, ref, b, body_start, body_len, offsets, pose, half_skin2, cs):
    """Put the members of body ``b`` at ``pose[b] ⊕ offsets`` (µm) and ``cs[b]`` at
    ``(cos θ, sin θ)``; True if a member has moved more than half the skin (``half_skin2``, µm²)
    since the last list build."""
    x0 = pose[b, 0]
    y0 = pose[b, 1]
    c = math.cos(pose[b, 2])
    s = math.sin(pose[b, 2])
    cs[b, 0] = c
    cs[b, 1] = s
    moved = False
    for i in range(body_start[b], body_start[b] + body_len[b]):
        if _put(pos, ref, i, x0 + c * offsets[i, 0] - s * offsets[i, 1], y0 + s * offsets[i, 0] + c * offsets[i, 1],
                half_skin2):
            moved = True
    return moved


@njit(cache=True)
def place_bodies(pos, body_start, body_len, offsets, pose):
    """Put every body's members at their pose (``pos`` (N, 2) µm, updated in place)."""
    cs = np.empty((pose.shape[0], 2))
    for b in range(pose.shape[0]):
        _place_members(pos, pos, b, body_start, body_len, offsets, pose, np.inf, cs)


@njit(cache=True, error_model="numpy", fastmath={"contract", "arcp", "nsz"})
def advance_rigid(pos, n_steps, dt, mobility, noise_amp, radii, inv_radius, kind, traps, trap_force_scale,
                  tables, ds, u_max, contact_k, walls, has_walls, drift, rng, noise_kind,
                  record_every, out, out_start, skin, pairs, tpairs, near_wall, ref, counts, valid,
                  active, isolated, tconst,
                  body_of, offsets, body_start, body_len, pose, body_mob, body_chol, body_amp, body_drift,
                  out_theta):
    """Advance discs and rigid bodies by ``n_steps`` Euler–Maruyama steps, in place.

    The arguments up to ``tconst`` are those of :func:`cellgrip.sim._kernel.advance` (units
    there; ``active``, ``isolated`` are only the list builder's scratch here). Then:

    Parameters
    ----------
    body_of
        (N,) body of each particle, −1 for a free disc.
    offsets
        (N, 2) body-frame offset of each member from its body's reference point, µm (rows of
        free discs unused).
    body_start, body_len
        (B,) first member and number of members of each body (members are contiguous).
    pose
        (B, 3) ``[x, y, θ]`` of each body's reference point (µm, µm, rad); updated in place.
        θ is not wrapped.
    body_mob, body_chol
        (B, 3, 3) body-frame mobility M = Ξ⁻¹ (µm/(pN·s), 1/(pN·s), 1/(pN·µm·s)) and its
        lower Cholesky factor L (L·Lᵀ = M).
    body_amp
        √(2·kT·dt), √(pN·µm·s).
    body_drift
        (B, 2) body-frame Itô drift of the reference point, ``kT·J·M_tθ`` (µm/s; J the 90°
        rotation, M_tθ the translation–rotation column of M): zero for a body whose reference
        point is its centre of mobility, otherwise what keeps the reference point's diffusion
        right with a θ-dependent world-frame mobility.
    out_theta
        (T, B) recorded θ (rad), written with ``out``.

    Each step: forces on every disc (traps, contacts between discs of different bodies, walls);
    every free disc moves by ``(F/γ + u_flow)·dt + √(2kT·dt/γ)·ξ`` (two deviates, in index
    order); then, with three deviates per body after the discs', each body's pose moves by
    ``ΔX = R·(M·(Rᵀ F, τ) + (drift, 0))·dt + √(2kT·dt)·R·L·ξ + (u_flow, 0)·dt``, where F and
    τ = Σ (r_i × F_i) (about the reference point) are the force and torque on its members and
    R the rotation by θ (with 1 in the θ row), and its members are placed at the new pose.

    Returns
    -------
    int
        Number of records written.
    """
    n = pos.shape[0]
    nb = pose.shape[0]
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
    g = np.zeros(3)
    xi = np.zeros(3)
    cs = np.empty((nb, 2))  # cos θ, sin θ of each body
    for b in range(nb):
        cs[b, 0] = math.cos(pose[b, 2])
        cs[b, 1] = math.sin(pose[b, 2])
    if valid[0] == 0:
        _build_lists(pos, radii, traps, u_max, skin, walls, has_walls, pairs, tpairs, near_wall, ref, counts,
                     active, isolated, tconst, trap_force_scale, kind, inv_ds, m)
        _drop_intra_body_pairs(pairs, counts, body_of)
        valid[0] = 1
    for step in range(n_steps):
        for i in range(n):
            fx[i] = 0.0
            fy[i] = 0.0
        _add_forces(pos, fx, fy, radii, traps, tpairs, tconst, flat, m, pairs, near_wall, counts, contact_k, walls)
        rebuild = False
        # free discs: the step of _kernel.advance
        for i in range(n):
            if body_of[i] < 0 and _step_disc(i, pos, ref, fx, fy, mobility, noise_amp, drift, dt, rng, noise_kind,
                                             zx, zr, sqrt3, half_skin2):
                rebuild = True
        # rigid bodies
        for b in range(nb):
            x0 = pose[b, 0]
            y0 = pose[b, 1]
            c = cs[b, 0]
            s = cs[b, 1]
            f_x = 0.0
            f_y = 0.0
            tau = 0.0
            for i in range(body_start[b], body_start[b] + body_len[b]):
                f_x += fx[i]
                f_y += fy[i]
                tau += (pos[i, 0] - x0) * fy[i] - (pos[i, 1] - y0) * fx[i]
            g[0] = c * f_x + s * f_y  # body frame
            g[1] = -s * f_x + c * f_y
            g[2] = tau
            for k in range(3):
                xi[k] = _deviate(rng, noise_kind, zx, zr, sqrt3)
            u0 = body_drift[b, 0] * dt
            u1 = body_drift[b, 1] * dt
            u2 = 0.0
            for k in range(3):
                u0 += body_mob[b, 0, k] * g[k] * dt + body_amp * body_chol[b, 0, k] * xi[k]
                u1 += body_mob[b, 1, k] * g[k] * dt + body_amp * body_chol[b, 1, k] * xi[k]
                u2 += body_mob[b, 2, k] * g[k] * dt + body_amp * body_chol[b, 2, k] * xi[k]
            pose[b, 0] = x0 + c * u0 - s * u1 + drift[0] * dt
            pose[b, 1] = y0 + s * u0 + c * u1 + drift[1] * dt
            pose[b, 2] += u2
            if _place_members(pos, ref, b, body_start, body_len, offsets, pose, half_skin2, cs):
                rebuild = True
        if rebuild:
            _build_lists(pos, radii, traps, u_max, skin, walls, has_walls, pairs, tpairs, near_wall, ref, counts,
                         active, isolated, tconst, trap_force_scale, kind, inv_ds, m)
            _drop_intra_body_pairs(pairs, counts, body_of)
        if record_every > 0 and (step + 1) % record_every == 0 and n_rec < max_rec:
            for i in range(n):
                out[out_start + n_rec, i, 0] = pos[i, 0]
                out[out_start + n_rec, i, 1] = pos[i, 1]
            for b in range(nb):
                out_theta[out_start + n_rec, b] = pose[b, 2]
            n_rec += 1
    return n_rec
