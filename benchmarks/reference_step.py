"""Plain vectorised-numpy reference of one simulator step (for ``bench_sim.py``).

The same Euler–Maruyama step as :func:`cellgrip.sim._kernel.advance` — the same force table
(``Q(u)/u`` on a grid in ``u²``), all-pairs soft contact, walls, flow and Gaussian noise — written
the obvious way with numpy arrays and no neighbour lists. Not used by the library.
"""

from __future__ import annotations

import numpy as np


class ReferenceStepper:
    """State copied out of a :class:`cellgrip.sim.Simulator`, stepped with numpy."""

    def __init__(self, sim, seed: int = 0):
        self.pos = sim.positions
        self.radii = sim.radii
        self.kind = np.array([0 if k == "bead" else 1 for k in sim.kinds])
        self.gamma = sim.drag_pn_s_um
        self.dt = sim.dt_s
        self.amp = np.sqrt(2.0 * sim.params.kt_pn_um * self.dt / self.gamma)
        self.traps, powers = sim.traps
        self.scale = powers * sim.params.force_per_w_pn()
        self.tables, self.ds, self.u_max = sim.force_table
        self.kc = sim.params.contact_stiffness_pn_um
        self.walls = None if sim.workspace_um is None else np.asarray(sim.workspace_um)
        self.flow = sim.flow_um_s
        self.rng = np.random.default_rng(seed)
        self.s_grid = np.arange(self.tables.shape[1]) * self.ds

    def step(self) -> None:
        p, r = self.pos, self.radii
        f = np.zeros_like(p)
        # traps on every particle
        if len(self.traps):
            d = p[None, :, :] - self.traps[:, None, :]  # (K, N, 2)
            s = (d**2).sum(-1) / r[None, :] ** 2
            g = np.where(self.kind[None, :] == 0,
                         np.interp(s, self.s_grid, self.tables[0], right=0.0),
                         np.interp(s, self.s_grid, self.tables[1], right=0.0))
            f -= ((g * self.scale[:, None] / r[None, :])[:, :, None] * d).sum(0)
        # all-pairs soft contact
        d = p[:, None, :] - p[None, :, :]
        dist = np.sqrt((d**2).sum(-1))
        np.fill_diagonal(dist, np.inf)
        overlap = np.maximum(r[:, None] + r[None, :] - dist, 0.0)
        f += (self.kc * overlap / dist)[:, :, None].__mul__(d).sum(1)
        if self.walls is not None:
            x0, y0, x1, y1 = self.walls
            f[:, 0] += self.kc * (np.maximum(x0 - (p[:, 0] - r), 0) - np.maximum(p[:, 0] + r - x1, 0))
            f[:, 1] += self.kc * (np.maximum(y0 - (p[:, 1] - r), 0) - np.maximum(p[:, 1] + r - y1, 0))
        xi = self.rng.standard_normal(p.shape)
        self.pos = p + (f / self.gamma[:, None] + self.flow) * self.dt + self.amp[:, None] * xi
