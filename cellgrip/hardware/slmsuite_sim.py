"""The slmsuite rig on simulated hardware: slmsuite's ``SimulatedSLM``, a sample camera, the simulator.

:class:`SlmsuiteRig` takes the calls a real SLM and camera take; here they reach simulated ones:

* :class:`WorldSLM` — slmsuite's :class:`~slmsuite.hardware.slms.simulated.SimulatedSLM`, which
  also tells the world what it now displays;
* :class:`SampleWorld` — what the displayed hologram does to the sample: the far field of the
  realised phase (``|FFT(exp(iφ))|²``, the SLM's 8-bit quantisation included) has a spot at
  each trap; each spot is found (a local maximum, refined to sub-pixel frequency), its
  share of the light computed exactly at that frequency, and it becomes a trap of the
  :class:`~cellgrip.sim.Simulator` at the sample position the *true* Fourier map gives (which may
  differ from the rig's calibration: the calibration residual), with power
  ``laser · share · sinc²(fx)·sinc²(fy) · η_sample`` (the pixel envelope; η from
  :class:`~cellgrip.physics.PhysicalParams`);
* :class:`SampleCamera` — an slmsuite ``Camera`` whose frames are the simulator's scene rendered
  by :class:`~cellgrip.sim.frames.FrameCamera` (slmsuite's own ``SimulatedCamera`` images the
  trap plane, which a Fourier calibration needs, not beads and cells).

The world's clock is the simulator's. ``realtime=True`` ties it to the wall clock (a frame is
rendered when its time comes; the rig's worker thread races real ticks, so missed ticks are
real); ``realtime=False`` steps it as the rig asks (reproducible, as fast as it computes).
:func:`simulated_slmsuite_rig` builds the whole rig around a scenario.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Mapping

import numpy as np

from ..holography.optics import pixel_envelope
from .base import SampleTruth
from .slmsuite_rig import SlmsuiteRig


def realised_spots(phase_rad: np.ndarray, threshold: float = 0.2, max_spots: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """The spots of a phase pattern's far field: ``(k, 2)`` frequencies, cycles/pixel, and their
    ``(k,)`` shares of the light.

    A spot is a local maximum (3 × 3) of ``|FFT(exp(iφ))|²`` above ``threshold`` times the brightest
    one; its frequency is refined on finer grids of direct Fourier sums and its share computed by
    the direct sum at that frequency. The zero order is left out.
    """
    h, w = phase_rad.shape
    from scipy import fft

    u = np.exp(1j * np.asarray(phase_rad, np.float32)).astype(np.complex64)
    ff = np.abs(np.fft.fftshift(fft.fft2(u))) ** 2 / float(h * w) ** 2  # (scipy: in single precision)
    cy, cx = h // 2, w // 2
    ff0 = ff.copy()
    ff0[cy - 1:cy + 2, cx - 1:cx + 2] = 0.0  # the zero order
    peak = ff0.max()
    if peak <= 0:
        return np.zeros((0, 2)), np.zeros(0)
    pad = np.pad(ff0, 1)
    core = pad[1:-1, 1:-1]
    is_max = core >= threshold * peak
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_max &= core >= pad[1 + di:h + 1 + di, 1 + dj:w + 1 + dj]
    rows, cols = np.nonzero(is_max)
    order = np.argsort(-core[rows, cols])[:max_spots]
    rows, cols = rows[order], cols[order]
    x = np.arange(w) - (w - 1) / 2
    y = np.arange(h) - (h - 1) / 2
    f = np.column_stack([(cols - cx) / w, (rows - cy) / h]).astype(float)
    share = np.zeros(len(f))
    for k in range(len(f)):
        # the spot's peak by two passes of a 7 × 7 grid of direct Fourier sums around it (a sixth, then
        # a thirtieth of a Fourier pixel apart) and a parabola through the best one's neighbours
        for step in (1.0 / 6, 1.0 / 30):
            offs = (np.arange(7) - 3) * step
            fx, fy = f[k, 0] + offs / w, f[k, 1] + offs / h
            t = u @ np.exp(-2j * np.pi * np.outer(x, fx)).astype(np.complex64)  # (h, 7)
            p = np.abs(np.exp(-2j * np.pi * np.outer(y, fy)).astype(np.complex64).T @ t) ** 2  # (7 fy, 7 fx)
            i, j = np.unravel_index(int(np.argmax(p)), p.shape)
            i, j = min(max(i, 1), 5), min(max(j, 1), 5)
            dj = _vertex(p[i, j - 1], p[i, j], p[i, j + 1])
            di = _vertex(p[i - 1, j], p[i, j], p[i + 1, j])
            f[k] = (fx[j] + dj * step / w, fy[i] + di * step / h)
        ex = np.exp(-2j * np.pi * x * f[k, 0]).astype(np.complex64)
        ey = np.exp(-2j * np.pi * y * f[k, 1]).astype(np.complex64)
        share[k] = abs(ey @ (u @ ex)) ** 2 / float(h * w) ** 2
    return f, share.astype(float)


def _vertex(a: float, b: float, c: float) -> float:
    """Offset in ``[−0.5, 0.5]`` of the vertex of the parabola through ``(−1, a), (0, b), (1, c)``."""
    den = a - 2 * b + c
    return min(0.5, max(-0.5, 0.5 * (a - c) / den)) if den < 0 else 0.0


class SampleWorld:
    """The sample under a simulated slmsuite rig (see the module docstring).

    Parameters
    ----------
    simulator
        The :class:`~cellgrip.sim.Simulator` holding the scene.
    frames
        The sample camera's renderer (:class:`~cellgrip.sim.frames.FrameCamera`).
    optics
        The SLM's optics (:class:`~cellgrip.holography.SlmOptics`; the pixel envelope).
    fourier_true
        Where the SLM's frequencies really land in the sample (default: the optics' ideal map).
    frame_rate_hz
        Camera frames per second. 30.
    realtime
        Tie the clock to the wall clock (see the module docstring).
    seed
        Seed of the frames' noise.
    particle_index
        Particle name → simulator index (``"cell"``, ``"bead:i"``, ``"obstacle:j"``).
    slm_switching
        The LC switch of each new hologram (:class:`~cellgrip.sim.slm.SlmSwitching`): the traps
        pass through its stages, dimmed, as on :class:`~cellgrip.hardware.SimulatedRig`; ``None``
        (default): at once.
    """

    def __init__(self, simulator, frames, optics, fourier_true=None, frame_rate_hz: float = 30.0, realtime: bool = False,
                 seed: int = 0, particle_index: Mapping[str, int] | None = None, slm_switching=None):
        self.simulator, self.frames, self.optics = simulator, frames, optics
        self.slm_switching = slm_switching
        self.fourier_true = fourier_true if fourier_true is not None else optics.fourier_map()
        self.frame_period_s = 1.0 / float(frame_rate_hz)
        self.realtime = bool(realtime)
        self.particle_index = dict(particle_index or {})
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x51D]))
        self._lock = threading.RLock()
        self._events: list[tuple[float, str, Any]] = []  # (t_s, "phase" | "stage" | "laser" | "call", value)
        self._spots = (np.zeros((0, 2)), np.zeros(0))  # sample positions, shares × envelope
        self._laser_w = 0.0
        self._t = float(simulator.t)
        self._wall0 = None
        self._next_frame = math.floor(self._t / self.frame_period_s + 1e-9) + 1
        self.shown: list[tuple[float, np.ndarray, np.ndarray]] = []
        """Every pattern the sample felt: ``(t_s, trap positions (k, 2) µm, sample powers (k,) W)``."""

    # -- the clock ----------------------------------------------------------------------------
    def now(self) -> float:
        """The world's time, s."""
        if not self.realtime:
            return self._t
        if self._wall0 is None:
            self._wall0 = time.monotonic() - self._t
        return time.monotonic() - self._wall0

    def call_at(self, t_s: float, fn) -> None:
        """Call ``fn()`` when the world reaches ``t_s`` (a stepped world: what a device does at a
        moment between two frames)."""
        self._schedule("call", fn, t_s)

    def sleep_until(self, t_s: float) -> None:
        """Wait (real time) or step the world (stepped) until ``t_s``."""
        if self.realtime:
            dt = t_s - self.now()
            if dt > 0:
                time.sleep(dt)
        else:
            self.advance(t_s)

    def advance(self, t_s: float) -> None:
        """Run the simulator to ``t_s``, applying what the SLM and laser did on the way."""
        sim = self.simulator
        while (event := self._next_event(t_s)) is not None:
            t_e, what, value = event
            if t_e > sim.t:
                sim.advance_to(t_e)
            self._t = max(self._t, t_e)
            if what == "call":
                value()  # (what it does to the devices is scheduled at this moment)
            elif what == "phase":
                self._switch_to(t_e, self._spots_of(value))
                self._apply()
            elif what == "stage":
                self._spots = value
                self._apply()
            else:
                self._laser_w = float(value)
                self._apply()
        if t_s > sim.t:
            sim.advance_to(t_s)
        self._t = max(self._t, t_s)

    def _next_event(self, t_s: float):
        """The first queued event at or before ``t_s`` (taken off the queue), or ``None``; the lock
        is held only for this, so the devices' threads never wait for the simulator."""
        with self._lock:
            if self._events and self._events[0][0] <= t_s:
                return self._events.pop(0)
        return None

    def _switch_to(self, t_s: float, spots: tuple[np.ndarray, np.ndarray]) -> None:
        """Show ``spots`` from ``t_s``: at once, or through the LC switch's stages (the old and new
        spots paired by least total displacement)."""
        if self.slm_switching is None:
            self._spots = spots
            return
        from scipy.optimize import linear_sum_assignment

        old, (new, rel) = self._spots[0], spots
        if len(old) == len(new) and len(new):
            _, order = linear_sum_assignment(np.hypot(*(old[:, None, :] - new[None, :, :]).transpose(2, 0, 1)))
            new, rel = new[order], rel[order]
        stages = self.slm_switching.stages_between(old if len(old) == len(new) else None, new)
        self._spots = (stages[0][1], rel * stages[0][2])
        for dt, pos, factor in stages[1:]:
            self._schedule("stage", (pos, rel * factor), t_s + dt)

    def _apply(self) -> None:
        sim = self.simulator
        pos, rel = self._spots
        power = sim.params.sample_efficiency * self._laser_w * rel
        sim.set_checked_traps(pos, power)
        self.shown.append((float(sim.t), pos.copy(), power.copy()))

    # -- what the devices tell the world ------------------------------------------------------
    def show_phase(self, phase_rad: np.ndarray) -> None:
        """The SLM now displays ``phase_rad`` (rad): its spots become the traps (worked out when
        the world reaches this moment, so the SLM's write does not carry the simulation's cost)."""
        self._schedule("phase", np.array(phase_rad, np.float32))

    def _spots_of(self, phase_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample positions (µm) of the spots of ``phase_rad`` and their shares times the pixel envelope."""
        f, share = realised_spots(phase_rad)
        return self.fourier_true.positions(f), share * pixel_envelope(f)

    def set_laser_w(self, total_w: float) -> None:
        """The laser now emits ``total_w`` W."""
        self._schedule("laser", float(total_w))

    def _schedule(self, what: str, value, t_s: float | None = None) -> None:
        with self._lock:
            t = self.now() if t_s is None else float(t_s)
            self._events.append((t, what, value))
            self._events.sort(key=lambda e: e[0])

    # -- the sample camera ----------------------------------------------------------------------
    def next_frame(self) -> np.ndarray:
        """The next camera frame (rendered at its time; in real time, when its time comes)."""
        t_f = self._next_frame * self.frame_period_s
        self._next_frame += 1
        if self.realtime:
            self.sleep_until(t_f)
        self.advance(t_f)
        sim = self.simulator
        return self.frames.render(sim.positions, sim.radii, sim.kinds, self._rng)

    def truth(self) -> SampleTruth | None:
        """The simulator's particles by name."""
        return SampleTruth(self.simulator, dict(self.particle_index)) if self.particle_index else None


class WorldLaser:
    """The simulated laser: its power goes to the world."""

    def __init__(self, world: SampleWorld):
        self.world = world
        self.power_w = 0.0

    def set_power_w(self, total_w: float) -> None:
        self.power_w = float(total_w)
        self.world.set_laser_w(total_w)


def _slmsuite():
    import logging
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="cupy is not installed")
        from slmsuite.hardware.cameras.camera import Camera
        from slmsuite.hardware.slms.simulated import SimulatedSLM
    logging.getLogger("slmsuite").setLevel(logging.WARNING)
    return Camera, SimulatedSLM


def world_slm(world: SampleWorld, optics):
    """slmsuite's ``SimulatedSLM`` of ``optics`` that tells ``world`` each phase it displays."""
    _, SimulatedSLM = _slmsuite()

    class WorldSLM(SimulatedSLM):
        """slmsuite's simulated SLM; what it displays reaches the simulated sample."""

        def _set_phase_hw(self, display):
            super()._set_phase_hw(display)
            world.show_phase(self._display2phase(display).astype(np.float32))

    return WorldSLM((optics.width_px, optics.height_px), pitch_um=(optics.pitch_um, optics.pitch_um),
                    wav_um=optics.wavelength_um)


def sample_camera(world: SampleWorld):
    """An slmsuite ``Camera`` whose frames are ``world``'s rendered scene."""
    Camera, _ = _slmsuite()
    grid = world.frames.grid

    class SampleCamera(Camera):
        """The sample camera of a simulated slmsuite rig (frames from the renderer)."""

        def __init__(self):
            super().__init__((grid.width_px, grid.height_px), bitdepth=world.frames.bit_depth, name="sample")
            self._exposure_s = world.frames.exposure_s

        def _get_exposure_hw(self):
            return self._exposure_s

        def _set_exposure_hw(self, exposure_s):
            self._exposure_s = exposure_s

        def _get_image_hw(self, timeout_s=1):
            return world.next_frame()

        def close(self):
            pass

    return SampleCamera()


class SimulatedSlmsuiteRig(SlmsuiteRig):
    """:class:`SlmsuiteRig` on simulated devices, which also reports what the simulator knows."""

    serial_only = False  # each instance has its own simulated devices

    def __init__(self, world: SampleWorld, detector, **kwargs):
        self.world = world
        super().__init__(world_slm(world, kwargs["optics"]), sample_camera(world), detector, clock=world,
                         laser=WorldLaser(world), **kwargs)

    def physics(self):
        return self.world.simulator.params

    def flow_um_s(self):
        return tuple(float(v) for v in self.world.simulator.flow_um_s)

    def ground_truth(self):
        return self.world.truth()

    @property
    def trap_log(self):
        """Every pattern the sample felt (``(t_s, positions, sample powers)``)."""
        return self.world.shown


def simulated_slmsuite_rig(scenario, formation, seed: int = 0, world=None, *, optics=None, fourier=None,
                           fourier_true=None, realtime: bool = False, detector: str = "opencv",
                           detector_options: Mapping[str, Any] | None = None, slm_switching=None):
    """The slmsuite rig on simulated hardware around ``scenario`` with ``formation`` at its start.

    Parameters
    ----------
    scenario, formation, seed, world
        As :func:`cellgrip.episode.simulated_rig` (``world`` a :class:`~cellgrip.episode.WorldConfig`:
        physics, limits, flow, obstacle kind; its field of view must lie where the SLM reaches).
    optics
        The SLM (:class:`~cellgrip.holography.SlmOptics`); default: 512 × 512 with the zero order
        placed just outside the scenario's workspace (below its middle).
    fourier, fourier_true
        The rig's calibration and the true map (default: both the optics' ideal one).
    realtime
        Real-time world (missed ticks are real) or stepped.
    detector, detector_options
        The image detector of the sample camera.
    slm_switching
        The LC switch of each hologram (:class:`~cellgrip.sim.slm.SlmSwitching`; ``None``: at once).

    Returns
    -------
    rig, hook
        The rig and a per-frame hook (applying ``world.events``), as :func:`~cellgrip.episode.simulated_rig`.
    """
    import dataclasses

    from ..episode.world import WorldConfig, _EventHook, populate
    from ..hardware.vision import FrameVision
    from ..holography import SlmOptics
    from ..sim import Simulator
    from ..vision import make_detector

    world_cfg = world or WorldConfig()
    x0, y0, x1, y1 = scenario.workspace
    if optics is None:
        optics = SlmOptics(zero_order_um=((x0 + x1) / 2, y0 - SlmOptics().zero_order_clearance_um - 1.0))
    fov = world_cfg.limits.field_of_view_um
    reach = optics.addressable_um()
    fov = (max(fov[0], reach[0]), max(fov[1], reach[1]), min(fov[2], reach[2]), min(fov[3], reach[3]))
    limits = dataclasses.replace(world_cfg.limits, field_of_view_um=fov)
    sim = Simulator(world_cfg.physics, seed=seed, workspace_um=scenario.workspace, flow_um_s=world_cfg.flow_um_s)
    index = populate(sim, scenario, formation, world_cfg)
    frames = FrameVision.frames_on(fov)
    det_options = dict(detector_options or {})
    det_options.setdefault("bead_radius_um", float(formation.bead_radius))
    det_options.setdefault("cell_radius_um", float(formation.cell_radius))
    det = make_detector(detector, frames.grid, **det_options)
    world = SampleWorld(sim, frames, optics, fourier_true=fourier_true, realtime=realtime, seed=seed,
                        particle_index=index, slm_switching=slm_switching)
    rig = SimulatedSlmsuiteRig(world, det, optics=optics, fourier=fourier, limits=limits,
                               threaded=realtime, noise_um=world_cfg.vision_noise_um)
    return rig, _EventHook(sim, index, world_cfg.events)


__all__ = ["SampleWorld", "SimulatedSlmsuiteRig", "WorldLaser", "realised_spots", "sample_camera",
           "simulated_slmsuite_rig", "world_slm"]
