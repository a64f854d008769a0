"""A simulated holographic tweezers: the rig's limits in front of a :class:`~cellgrip.sim.Simulator`.

:class:`SimulatedRig` is a :class:`~cellgrip.hardware.TweezersRig` backend. Trap commands take
effect at SLM ticks; :meth:`read` advances the simulator to the next camera frame's delivery and
returns its detections. It keeps the laser books: laser power per trap → power at the sample
(``η_sample · η_hologram(n) · P_i``), laser energy, and of every particle the exposure dose and
the peak intensity of the traps' ray cones inside it (:mod:`cellgrip.dose`). With
``slm_switching`` (:class:`~cellgrip.sim.slm.SlmSwitching`) each new hologram is shown through the
liquid crystal's switch: the traps dim and pass through intermediate positions for ~1.4 response
times after the tick.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from numba import njit

from ..measurement import Measurement
from ..options import NoOptions
from ..sim import Camera, Simulator
from ..sim.slm import SlmSwitching
from ..physics import PhysicalParams
from .base import RigLimits, SampleTruth, TweezersRig


def _dose_tables(params, radii: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per distinct radius: the mask of its particles, and the stacked tables of
    :meth:`~cellgrip.physics.PhysicalParams.mean_intensity_table` and
    :meth:`~cellgrip.physics.PhysicalParams.peak_intensity_table` (offsets ``(G, M)`` µm, mean and
    peak intensity per watt ``(G, M)`` 1/µm² of a cell of that radius) with the table row of each
    particle ``(N,)``."""
    distinct = np.unique(radii)
    mean = [params.mean_intensity_table("cell", float(r)) for r in distinct]
    peak = [params.peak_intensity_table("cell", float(r))[1] for r in distinct]
    group_of = np.searchsorted(distinct, radii).astype(np.int64)
    return ([radii == r for r in distinct], np.array([t[0] for t in mean]), np.array([t[1] for t in mean]),
            np.array(peak), group_of)


def _aspect_of(body) -> float:
    """Long over short axis of an elliptical body (drawn as one ellipse), else 1."""
    if body.model != "ellipse":
        return 1.0
    d = body.discs
    reach = float((np.hypot(d[:, 0], d[:, 1]) + d[:, 2]).max())
    return reach / float(d[:, 2].max())


@njit(cache=True)
def _interp_right0(x, xp, fp):
    """``np.interp(x, xp, fp, right=0.0)`` of one value, the same float operations (``xp``
    strictly increasing)."""
    n = len(xp)
    if math.isnan(x):
        return x
    if x > xp[n - 1]:
        return 0.0
    if x < xp[0]:
        return fp[0]
    if x == xp[n - 1]:
        return fp[n - 1]
    lo, hi = 0, n - 1  # xp[lo] <= x < xp[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    if xp[lo] == x:
        return fp[lo]
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    r = slope * (x - xp[lo]) + fp[lo]
    if math.isnan(r):  # numpy tries the other end
        r = slope * (x - xp[lo + 1]) + fp[lo + 1]
        if math.isnan(r) and fp[lo] == fp[lo + 1]:
            r = fp[lo]
    return r


@njit(cache=True)
def _trap_intensities(pos, traps, offsets, mean, peak, group_of):
    """``(N, K)`` mean and ``(N, K)`` peak intensity per watt of trap j's light in particle i,
    1/µm²: the tables of the particle's radius (row ``group_of[i]`` of ``offsets``, ``mean``,
    ``peak``) at the distance ``hypot(pos[i] − traps[j])`` (as
    :meth:`~cellgrip.physics.PhysicalParams.mean_intensity_per_w` and
    :meth:`~cellgrip.physics.PhysicalParams.peak_intensity_per_w`)."""
    n, k = pos.shape[0], traps.shape[0]
    out_mean = np.empty((n, k))
    out_peak = np.empty((n, k))
    for i in range(n):
        g = group_of[i]
        for j in range(k):
            d = math.hypot(pos[i, 0] - traps[j, 0], pos[i, 1] - traps[j, 1])
            out_mean[i, j] = _interp_right0(d, offsets[g], mean[g])
            out_peak[i, j] = _interp_right0(d, offsets[g], peak[g])
    return out_mean, out_peak


class SimulatedRig(TweezersRig):
    """The rig of the paper, simulated.

    Parameters
    ----------
    simulator
        The world to drive (its particles are what the camera sees).
    limits
        Rig limits (default: BioRyx 200).
    camera
        Detection model (default :class:`~cellgrip.sim.Camera` with the noise of
        ``simulator.params.camera_noise_um``).
    seed
        Seed of the camera's noise; default the simulator's seed.
    dose_interval_s
        Sampling interval of the exposure-dose integral, s (0.005).
    slm_switching
        The LC switch of each hologram change (default ``None``: holograms change at once).
        Its duration must end within one SLM tick.
    particle_index
        Particle name → simulator particle index (``"cell"``, ``"bead:<i>"``, ``"obstacle:<j>"``,
        see :class:`~cellgrip.hardware.base.SampleTruth`); with it the rig reports its
        :meth:`ground_truth`. ``None``: which particle is what is not known (no ground truth).
    vision
        A :class:`~cellgrip.hardware.vision.FrameVision`: every frame is rendered and its
        detections come from an image detector (the camera gives only the frame times and the
        latency). ``None`` (default): the camera's position model.

    Notes
    -----
    The rig clock only moves inside :meth:`read` (and :meth:`advance_to`): a controller that
    reads a frame, computes and commands sees no time pass, as if it were infinitely fast;
    latency is the camera's. Trap updates land on the first simulator step at or after the tick
    (within one ``dt``).

    Exposure books (:mod:`cellgrip.dose`), sampled every ``dose_interval_s``:

    * the exposure dose (:meth:`exposure_dose_j_um2`): the dose rate of a particle is
      ``Σ_j P_sample,j · Ī(|x − T_j|)``, the volume-mean intensity of every trap's ray cone inside
      the particle (W/µm²), integrated over time (left Riemann sum), J/µm² — the light energy that
      crossed it per unit area (linear absorption). A directly trapped cell sits in the focus; a
      gripped one is crossed by the part of each bead trap's cone that passes beside the bead
      (≈ 1.1 % of the direct value per touching trap of equal power at NA 1.25);
    * the peak intensity (:meth:`peak_intensity_w_um2`): the largest over the samples of
      ``max_j P_sample,j · I_peak(|x − T_j|)``, the brightest point of the particle in the
      brightest trap's light, W/µm² (non-linear damage; the traps' cones peak at different points
      of a gripped cell, their overlap is neglected).
    """

    Settings = NoOptions  # its world comes from the simulator and WorldConfig; no options of its own

    serial_only = False  # every instance is its own simulated world: trials may run in parallel

    def __init__(self, simulator: Simulator, limits: RigLimits | None = None, camera: Camera | None = None,
                 seed: int | None = None, dose_interval_s: float = 0.005,
                 slm_switching: SlmSwitching | None = None, particle_index: Mapping[str, int] | None = None,
                 vision=None, trap_map=None, power_map=None):
        super().__init__(limits)
        self.vision = vision
        self.true_trap_map = trap_map
        """Where a command really lands (a :class:`~cellgrip.calibration.TrapMap`; ``None``: where commanded)."""
        self.true_power_map = power_map
        """How the trap power really varies across the field (a :class:`~cellgrip.calibration.PowerMap`; ``None``: flat)."""
        if slm_switching is not None:
            if not isinstance(slm_switching, SlmSwitching):
                raise TypeError(f"slm_switching must be a SlmSwitching or None; got {type(slm_switching).__name__}")
            if slm_switching.duration_s >= 1.0 / self.limits.update_rate_hz:
                raise ValueError(
                    f"slm_switching.response_time_s={slm_switching.response_time_s:g} s: the switch "
                    f"({slm_switching.duration_s:.3g} s) must end within one SLM tick "
                    f"({1.0 / self.limits.update_rate_hz:.3g} s)")
        self.slm_switching = slm_switching
        self._shown_positions: np.ndarray | None = None
        if not isinstance(simulator, Simulator):
            raise TypeError(f"simulator must be a Simulator; got {type(simulator).__name__}")
        self.simulator = simulator
        self.camera = camera if camera is not None else Camera(noise_um=simulator.params.camera_noise_um)
        if not isinstance(self.camera, Camera):
            raise TypeError(f"camera must be a Camera; got {type(self.camera).__name__}")
        if not (math.isfinite(dose_interval_s) and dose_interval_s > 0):
            raise ValueError(f"dose_interval_s must be > 0 s; got {dose_interval_s!r}")
        self.dose_interval_s = float(dose_interval_s)
        self._particle_index = None if particle_index is None else self._checked_index(particle_index, simulator)
        self._rng = np.random.default_rng(np.random.SeedSequence([simulator.seed if seed is None else int(seed), 0xCA3]))
        self._clock = simulator.t
        # (t_s, positions, laser powers, intensity factor or None for a commanded hologram)
        self._schedule: list[tuple[float, np.ndarray, np.ndarray, float | None]] = []
        self._next_frame = int(math.floor(self._clock * self.camera.frame_rate_hz + 1e-9)) + 1
        self._snapshots: dict[int, np.ndarray] = {}
        self._dose = np.zeros(simulator.n_particles)
        self._peak = np.zeros(simulator.n_particles)
        self._dose_groups = None  # (particles, masks, tables, row of each particle): radii are fixed once added
        self._next_dose_t = self._clock
        self._laser_powers = np.zeros(0)
        self.trap_log: list[tuple[float, np.ndarray, np.ndarray]] = []
        """Every hologram shown: ``(t_s it took effect in the simulator, positions, laser powers)``."""
        self.last_frame_positions_um: np.ndarray | None = None
        """True ``(N, 2)`` positions of every particle at the exposure of the last frame read, µm."""
        self._bodies_seen: tuple[int, int] | None = None  # (particles, bodies) the body tables were made for

    @staticmethod
    def _checked_index(index: Mapping[str, int], simulator: Simulator) -> dict[str, int]:
        out = {}
        for name, i in dict(index).items():
            if not isinstance(name, str) or isinstance(i, bool) or not isinstance(i, (int, np.integer)) \
                    or not 0 <= i < simulator.n_particles:
                raise ValueError(f"particle_index must map names to particle indices 0..{simulator.n_particles - 1}; "
                                 f"got {name!r}: {i!r}")
            out[name] = int(i)
        return out

    # -- what the rig reports ------------------------------------------------------------------
    def physics(self) -> PhysicalParams:
        """The simulator's physics."""
        return self.simulator.params

    def flow_um_s(self) -> tuple[float, float]:
        """The simulator's uniform flow ``(vx, vy)``, µm/s."""
        return tuple(float(v) for v in self.simulator.flow_um_s)

    def measurement_noise_um(self) -> float:
        """The detections' noise per axis, µm: the camera's, or the image detector's."""
        return float(self.vision.noise_um if self.vision is not None else self.camera.noise_um)

    def ground_truth(self) -> SampleTruth | None:
        """The simulator's particles by name, when the rig was given its ``particle_index``."""
        return None if self._particle_index is None else SampleTruth(self.simulator, dict(self._particle_index))

    # -- hooks ---------------------------------------------------------------------------------
    def _now_hw(self) -> float:
        return self._clock

    def _set_traps_hw(self, positions_um, powers_w, apply_at_s) -> None:
        if self.true_trap_map is not None and len(positions_um):
            positions_um = self.true_trap_map.apply(positions_um)
        if self.true_power_map is not None and len(positions_um):
            powers_w = powers_w * self.true_power_map.factor(positions_um)
        self._schedule = [s for s in self._schedule if s[0] < apply_at_s - 1e-12]
        self._schedule.append((apply_at_s, positions_um, powers_w, None))

    def fast_track(self, duration_s: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """A fast position detector (a QPD, a camera region of interest): the true positions of
        every particle sampled at ``rate_hz`` for ``duration_s``, without detection noise.

        The rig clock moves on by ``duration_s``; the frames of that time are not delivered and
        no exposure dose is booked meanwhile.

        Returns
        -------
        t_s, positions_um
            ``(T,)`` times, s, and ``(T, N, 2)`` positions, µm.
        """
        if not (rate_hz > 0 and duration_s * rate_hz >= 2):
            raise ValueError(f"fast_track needs rate_hz > 0 and at least 2 samples; got {duration_s!r} s at {rate_hz!r} Hz")
        self._advance(max([self._clock] + [s[0] for s in self._schedule]))  # every command shown
        traj = self.simulator.run(duration_s, record_every_s=1.0 / rate_hz)
        self._clock = self.simulator.t
        self._snapshots.clear()
        self._next_frame = int(math.floor(self._clock * self.camera.frame_rate_hz + 1e-9)) + 1
        self._next_dose_t = max(self._next_dose_t, self._clock)
        return traj.t, traj.positions

    def _emergency_stop_hw(self) -> None:
        """Every trap off at the rig clock, applied to the simulator at once."""
        self._set_traps_hw(np.zeros((0, 2)), np.zeros(0), self._clock)
        self._advance(self._clock)

    def _read_hw(self) -> Measurement:
        idx = self._next_frame
        t_f = idx / self.camera.frame_rate_hz
        deliver = t_f + self.camera.latency_s
        self._advance(max(deliver, self._clock))
        pos = self._snapshots.pop(idx)
        self._next_frame = idx + 1
        self.last_frame_positions_um = pos
        sim = self.simulator
        if sim.n_bodies:
            return self._observe_bodies(pos, t_f, deliver)
        if self.vision is not None:
            return self.vision.observe(pos, sim.radii, sim.kinds, t_f, deliver, self._rng)
        return self.camera.observe(pos, sim.radii, t_f, self._rng, self.limits.field_of_view_um)

    def _observe_bodies(self, pos: np.ndarray, t_f: float, deliver: float) -> Measurement:
        """A frame of a scene with rigid bodies (non-round cells): each body is seen as one object
        at its reference point, with the radius of its area and the direction of its long axis.

        The position model measures that direction with the noise of
        :meth:`cellgrip.shapes.CellShape.orientation_noise_rad` (drawn after the camera's own
        draws) for each labelled detection (a camera ``with_ids``; unlabelled detections carry
        none). An image detector sees an elliptical body rendered as one ellipse of its area and
        aspect, and measures the direction itself, from the outline.
        """
        pos, rad, kinds, theta, aspect, keep = self._collapsed(pos)
        if self.vision is not None:
            return self.vision.observe(pos, rad, kinds, t_f, deliver, self._rng, orientations_rad=theta, aspects=aspect)
        m = self.camera.observe(pos, rad, t_f, self._rng, self.limits.field_of_view_um)
        body_rows = {int(r): j for j, r in enumerate(self._body_rows)}
        ids = m.ids
        if ids is None:
            return m
        ori = np.full(len(ids), np.nan)
        noise = self._body_noise
        seen = [(k, body_rows[int(i)]) for k, i in enumerate(ids) if int(i) in body_rows]
        draws = self._rng.standard_normal(len(seen)) if seen else ()
        for (k, b), xi in zip(seen, draws):
            ori[k] = (theta[self._body_rows[b]] + noise[b] * xi) % math.pi
        return Measurement(m.t_s, m.positions, m.radii, keep[ids] if len(ids) else ids, m.received_s,
                           orientations_rad=ori)

    def _collapsed(self, pos: np.ndarray):
        """The scene with each body as one object: positions, radii, kinds, long-axis directions
        (NaN for discs), aspects (long over short axis: 1 but for elliptical bodies) and the
        simulator particle of each row."""
        sim = self.simulator
        if self._bodies_seen != (sim.n_particles, sim.n_bodies):  # (the scene's particles once added stay)
            self._prepare_bodies()
        rows, n = self._keep, len(self._keep)
        out_pos = pos[rows].copy()
        rad = sim.radii[rows].copy()
        kinds = tuple(sim.kinds[i] for i in rows)
        theta = np.full(n, np.nan)
        aspect = np.ones(n)
        for b, row in enumerate(self._body_rows):
            members = sim.body_members(b)
            d = sim.bodies[b].discs[:, :2]
            p = pos[members]
            dc, pc = d - d.mean(axis=0), p - p.mean(axis=0)
            th = math.atan2(float((dc[:, 0] * pc[:, 1] - dc[:, 1] * pc[:, 0]).sum()), float((dc * pc).sum()))
            c, s = math.cos(th), math.sin(th)
            mx, my = d.mean(axis=0)
            out_pos[row] = p.mean(axis=0) - (c * mx - s * my, s * mx + c * my)  # the reference point
            rad[row] = self._body_radius[b]
            theta[row] = (th + self._body_axis[b]) % math.pi
            aspect[row] = self._body_aspect[b]
        return out_pos, rad, kinds, theta, aspect, np.asarray(rows)

    def _prepare_bodies(self) -> None:
        """What a frame of bodies needs, per body: its rows, noise, long axis, radius and aspect."""
        from ..errors import OptionError
        from ..shapes import CellShape

        sim = self.simulator
        if self.vision is not None and any(b.model != "ellipse" for b in sim.bodies):
            raise OptionError("an image detector sees a non-round cell only as an ellipse; a cluster or polygon "
                              "cell needs the position model (--vision positions)")
        members = [sim.body_members(b) for b in range(sim.n_bodies)]
        drop = set()
        for m in members:
            drop.update(int(i) for i in m[1:])
        self._keep = [i for i in range(sim.n_particles) if i not in drop]
        row_of = {p: r for r, p in enumerate(self._keep)}
        self._body_rows = [row_of[int(m[0])] for m in members]
        shapes = [CellShape("discs", discs=body.discs) for body in sim.bodies]
        noise = self.camera.noise_um
        self._body_noise = [s.orientation_noise_rad(noise) for s in shapes]
        self._body_axis = [s.axis_rad for s in shapes]
        self._body_radius = [s.equivalent_radius_um for s in shapes]
        self._body_aspect = [_aspect_of(b) for b in sim.bodies]
        self._bodies_seen = (sim.n_particles, sim.n_bodies)

    # -- simulated time ------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Let the simulated world run until ``t_s`` (s) without reading a frame."""
        if t_s < self._clock:
            raise ValueError(f"t_s must not be before the rig clock {self._clock:g} s; got {t_s!r}")
        self._advance(t_s)

    def _advance(self, t_target: float) -> None:
        sim = self.simulator
        if len(self._dose) < sim.n_particles:
            self._dose = np.append(self._dose, np.zeros(sim.n_particles - len(self._dose)))
            self._peak = np.append(self._peak, np.zeros(sim.n_particles - len(self._peak)))
        period = 1.0 / self.camera.frame_rate_hz
        while True:
            k = self._next_unsnapped_frame()  # (showing traps and the dose leave the snapshots alone)
            t_frame = k * period
            t_trap = self._schedule[0][0] if self._schedule else math.inf
            t_next = min(t_frame, t_trap, self._next_dose_t, t_target)
            if t_next > t_target:
                break
            if (t_next == t_frame < t_target and t_trap > t_frame + 1e-12
                    and self._next_dose_t > t_frame + 1e-12):
                # a frame alone at its time: one simulator call through it to the next event
                t_end = min((k + 1) * period, t_trap, self._next_dose_t, t_target)
                self._snapshots[k] = sim.advance_to(t_end, record_at_s=t_frame)
                continue  # (what happens at t_end, the next pass does)
            sim.advance_to(t_next)
            if self._schedule and self._schedule[0][0] <= t_next + 1e-12:
                self._show(self._schedule.pop(0))
            if self._next_dose_t <= t_next + 1e-12:
                self._accumulate_dose()
                self._next_dose_t += self.dose_interval_s
            if t_frame <= t_next + 1e-12:
                self._snapshots[k] = sim.positions
            if t_next >= t_target:
                break
        self._clock = t_target

    def _show(self, entry) -> None:
        """Put one scheduled pattern on the simulator (a commanded hologram starts its LC switch)."""
        sim = self.simulator
        t_apply, q, pw, factor = entry
        if factor is None and self.slm_switching is not None:
            stages = self.slm_switching.stages_between(self._shown_positions, q)
            self._schedule[0:0] = [(t_apply + dt, qs, pw, f) for dt, qs, f in stages[1:]]
            _, q_show, factor = stages[0]
        else:
            q_show = q
        sample_w = sim.params.sample_power_w(pw)
        if factor is not None:
            sample_w = sample_w * factor
        sim.set_checked_traps(q_show, sample_w)  # the command was checked by set_traps
        self._laser_powers = pw
        if entry[3] is None:
            self._shown_positions = np.asarray(q, float)
            self.trap_log.append((sim.t, q, pw))

    def _next_unsnapped_frame(self) -> int:
        k = self._next_frame
        while k in self._snapshots:
            k += 1
        return k

    def _accumulate_dose(self) -> None:
        sim = self.simulator
        traps, sample_w = sim.traps
        if len(traps) == 0 or sim.n_particles == 0:
            return
        if self._dose_groups is None or self._dose_groups[0] != sim.n_particles:
            self._dose_groups = (sim.n_particles, *_dose_tables(sim.params, sim.radii))
        _, groups, offsets, mean, peak, group_of = self._dose_groups
        intensity, peak_per_w = _trap_intensities(sim.positions, traps, offsets, mean, peak, group_of)
        if len(groups) == 1:  # one radius: no gather and scatter
            rate = intensity @ sample_w
        else:
            rate = np.zeros(len(intensity))
            for sel in groups:
                rate[sel] = intensity[sel] @ sample_w
        self._dose[: len(rate)] += rate * self.dose_interval_s
        brightest = (peak_per_w * sample_w).max(axis=1)
        np.maximum(self._peak[: len(brightest)], brightest, out=self._peak[: len(brightest)])

    # -- laser books ---------------------------------------------------------------------------
    @property
    def sample_powers_w(self) -> np.ndarray:
        """Power of each trap at the sample now, W."""
        return self.simulator.traps[1]

    def exposure_dose_j_um2(self, index: int | None = None):
        """Exposure dose of particle ``index`` (or of all, ``(N,)``), J/µm².

        The time integral of the volume-mean intensity of the traps' light inside the particle
        (the light energy that crossed it per unit area; see the class notes).
        """
        if index is None:
            return self._dose.copy()
        return float(self._dose[index])

    def peak_intensity_w_um2(self, index: int | None = None):
        """Peak intensity of the traps' light at any point of particle ``index`` (or of all,
        ``(N,)``), the largest over the dose samples so far, W/µm² (see the class notes)."""
        if index is None:
            return self._peak.copy()
        return float(self._peak[index])

    @property
    def cell_dose_j_um2(self) -> float:
        """Largest exposure dose of any particle of kind ``"cell"``, J/µm² (0 if none)."""
        return self._largest_of_cells(self._dose)

    @property
    def cell_peak_intensity_w_um2(self) -> float:
        """Largest peak intensity of any particle of kind ``"cell"`` so far, W/µm² (0 if none)."""
        return self._largest_of_cells(self._peak)

    def _largest_of_cells(self, book: np.ndarray) -> float:
        cells = [i for i, k in enumerate(self.simulator.kinds) if k == "cell"]
        return float(book[cells].max()) if cells else 0.0
