"""Trap list → SLM phase inside one SLM tick: weighted Gerchberg–Saxton on the trap fields only.

:class:`HologramEngine` computes the phase of a phase-only SLM that puts a trap of a given power
at each given sample position, by the weighted Gerchberg–Saxton algorithm of Di Leonardo, Ianni
and Ruocco (Opt. Express 15, 1913 (2007), "GSW") evaluated on the trap fields only: the field of
the SLM at trap ``j`` is ``V_j = (1/N) Σ_m exp(i(φ_m − Δ_jm))`` with ``Δ_jm`` the phase of trap
``j``'s blazed grating at pixel ``m``, and each iteration sets

    φ_m = arg Σ_j w_j · V_j/|V_j| · exp(iΔ_jm),    w_j ← w_j · ⟨|V|/√p⟩ / (|V_j|/√p_j),

for target powers ``p_j``. In-plane traps have separable gratings,
``exp(iΔ_j) = e_y,j ⊗ e_x,j``, so both sums are matrix products of the ``N × N`` SLM field with
``N × n`` tables (two GEMMs of ``N² n`` complex products per iteration, no FFT), and
``exp(iφ) = E / |E|`` needs no trigonometry. Each frame starts from the previous frame's phase and
trap coefficients (each trap's weight and phase, the state of GSW; warm start): each trap is put
at its new place with them, and a few iterations restore the uniformity when traps move a little;
a pure translation of the whole pattern is the previous phase times one phase ramp, without
iterating.

The map from sample µm to SLM frequencies is a :class:`~.optics.FourierMap` (a calibration),
given to the engine, never assumed. Each frame reports its predicted spot powers, the
efficiency (share of the light in all traps) and the uniformity (slmsuite's
``1 − (max − min)/(max + min)`` of the power per target power). The power reaching each trap also
falls with the SLM's pixel envelope, ``sinc²(fx)·sinc²(fy)`` (:meth:`HologramEngine.envelope`).

numpy by default; ``backend="cupy"`` (or ``"auto"`` with a GPU present) runs the same code on
CuPy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import OptionError, RigLimitError
from ..options import Settings, option
from .optics import FourierMap, SlmOptics, pixel_envelope


@dataclass(frozen=True)
class EngineSettings(Settings):
    """Options of :class:`HologramEngine`.

    Attributes
    ----------
    iterations
        GSW iterations per frame from the previous frame's phase. 3 (a few suffice from a warm
        start; docs/holography.md).
    first_iterations
        GSW iterations of the first frame (and of a frame with a new number of traps). 20.
    max_traps
        Most traps one hologram may hold. 200.
    translation_tolerance
        Largest difference between two traps' frequency shifts, cycles per pixel, for a frame
        to count as a pure translation (one ramp, no iterations). 1e-9.
    feedback_exponent
        Exponent ``α`` of the weight feedback, ``w ← w · (⟨|V|/√p⟩ / (|V_j|/√p_j))^α``. 1 (Di
        Leonardo et al.).
    pair_feedback_exponent
        ``α`` for a hologram of two traps. 0.2: two equal fields project onto a two-level
        phase whose split is infinitely sensitive to their weights, and with α = 1 the pair
        settles on an unequal split (uniformity 0.2; docs/holography.md).
    seed
        Seed of the first frame's random trap phases. 0.
    backend
        ``"numpy"``, ``"cupy"`` (a GPU; the optional extra ``gpu``) or ``"auto"`` (CuPy when a
        GPU is present).
    """

    component: ClassVar[str] = "hologram"

    iterations: int = option(3, "GSW iterations per frame from the previous frame's phase", ge=0, le=1000)
    first_iterations: int = option(20, "GSW iterations of a first frame", ge=1, le=10000)
    max_traps: int = option(200, "most traps one hologram may hold", ge=1, le=10000)
    translation_tolerance: float = option(1e-9, "frequency tolerance of a pure translation, cycles/pixel", ge=0)
    feedback_exponent: float = option(1.0, "exponent of the GSW weight feedback", gt=0, le=2)
    pair_feedback_exponent: float = option(0.2, "exponent of the GSW weight feedback for two traps", gt=0, le=2)
    seed: int = option(0, "seed of the first frame's random trap phases", ge=0)
    backend: str = option("numpy", "array library", choices=("numpy", "cupy", "auto"))


@dataclass
class HologramFrame:
    """One computed hologram.

    Attributes
    ----------
    phase_rad
        ``(height_px, width_px)`` SLM phase in ``(−π, π]``, rad (a numpy array).
    spot_powers
        ``(n,)`` share of the SLM's light in each trap (before the pixel envelope).
    efficiency
        ``Σ spot_powers``: the share of the light in all traps.
    uniformity
        ``1 − (max − min)/(max + min)`` of ``spot_powers / target``.
    iterations
        GSW iterations this frame took (0: a pure translation or an unchanged pattern).
    compute_s
        Wall time of the computation, s.
    """

    phase_rad: np.ndarray
    spot_powers: np.ndarray
    efficiency: float
    uniformity: float
    iterations: int
    compute_s: float


@dataclass
class HologramEngine:
    """Weighted Gerchberg–Saxton on the trap fields of one SLM (see the module docstring).

    Parameters
    ----------
    optics
        The SLM (:class:`~.optics.SlmOptics`).
    fourier
        The sample → SLM-frequency map (default: ``optics.fourier_map()``, the ideal one); a map
        made for an SLM of another shape is refused.
    settings
        :class:`EngineSettings` (``EngineSettings.from_mapping({...})`` from a user's options).
    """

    optics: SlmOptics = field(default_factory=SlmOptics)
    fourier: FourierMap | None = None
    settings: EngineSettings = field(default_factory=EngineSettings)

    Settings: ClassVar[type[EngineSettings]] = EngineSettings

    def __post_init__(self) -> None:
        if not isinstance(self.optics, SlmOptics):
            raise TypeError(f"optics must be a SlmOptics; got {type(self.optics).__name__}")
        if self.fourier is None:
            self.fourier = self.optics.fourier_map()
        if tuple(self.fourier.shape) != self.optics.shape:
            raise OptionError(f"the Fourier map was made for an SLM of {tuple(self.fourier.shape)} pixels; "
                              f"this SLM has {self.optics.shape}")
        self.xp = _array_module(self.settings.backend)
        xp = self.xp
        h, w = self.optics.shape
        self._x = xp.arange(w, dtype=xp.float64) - (w - 1) / 2
        self._y = xp.arange(h, dtype=xp.float64) - (h - 1) / 2
        self._u = None  # exp(iφ) of the last frame, complex64 (h, w)
        self._freq = None  # (n, 2) frequencies of the last frame
        self._target = None
        self._c = None  # (n,) complex trap coefficients (weight · phase) of the last frame
        self._last: HologramFrame | None = None
        self._rng = np.random.default_rng(self.settings.seed)

    # -- the computation -----------------------------------------------------------------------
    def compute(self, positions_um, powers=None) -> HologramFrame:
        """The hologram of traps at ``positions_um`` ``(n, 2)`` µm with relative ``powers``
        ``(n,)`` (default equal).

        Raises
        ------
        RigLimitError
            ``max_traps``, ``slm_frequency`` or ``zero_order_clearance_um`` (nothing is computed).
        ValueError
            For malformed input.
        """
        t0 = time.perf_counter()
        pos = np.asarray(positions_um, float).reshape(-1, 2)
        n = len(pos)
        if n > self.settings.max_traps:
            raise RigLimitError(f"max_traps: {n} traps requested; the hologram engine holds at most {self.settings.max_traps}")
        if not np.isfinite(pos).all():
            raise ValueError("positions_um must be finite")
        target = np.ones(n) if powers is None else np.asarray(powers, float).reshape(-1)
        if len(target) != n or not np.isfinite(target).all() or (target < 0).any():
            raise ValueError(f"powers must be {n} finite values >= 0")
        freq = self.fourier.check(pos)
        if n == 0 or target.sum() <= 0:
            return self._frame(self.xp.ones(self.optics.shape, self.xp.complex64), np.zeros(n), target, 0, t0)
        target = target / target.sum()
        xp = self.xp
        same_set = self._u is not None and self._freq is not None and len(self._freq) == n
        if same_set and np.allclose(target, self._target, rtol=0, atol=1e-12):
            shift = freq - self._freq
            if np.ptp(shift, axis=0).max() <= self.settings.translation_tolerance:
                d = shift.mean(axis=0)
                if np.abs(d).max() > 0:
                    ex, ey = self._ramps(d[None, :])
                    self._u = self._u * (ey @ ex.T)  # one ramp: the outer product of its row and column
                self._freq = freq
                return self._frame(self._u, self._last.spot_powers.copy(), target, 0, t0)
        ex, ey = self._ramps(freq)
        sq = np.sqrt(target)
        if same_set:
            # warm start: the last frame's trap phases and weights, each trap at its new place
            c = self._c
            if not np.allclose(target, self._target, rtol=0, atol=1e-12):
                c = c / np.maximum(np.sqrt(self._target), 1e-300) * sq
            iters = self.settings.iterations
        else:
            c = sq * np.exp(1j * self._rng.uniform(0, 2 * math.pi, n))
            iters = self.settings.first_iterations
        w_ = np.abs(c)
        alpha = self.settings.pair_feedback_exponent if n == 2 else self.settings.feedback_exponent
        u = self._project(ex, ey, xp.asarray(c, dtype=xp.complex64))
        for _ in range(iters):
            v = self._fields(u, ex, ey)
            a = np.abs(v)
            ratio = np.where(sq > 0, a / np.maximum(sq, 1e-300), 0.0)
            gain = np.mean(ratio[sq > 0]) / np.maximum(ratio, 1e-300)
            w_ = np.where(sq > 0, w_ * gain ** alpha, 0.0)
            c = w_ * v / np.maximum(a, 1e-300)
            u = self._project(ex, ey, xp.asarray(c, dtype=xp.complex64))
        v = self._fields(u, ex, ey)
        self._u, self._freq, self._target, self._c = u, freq, target, c
        return self._frame(u, np.abs(v) ** 2, target, iters, t0)

    def envelope(self, positions_um) -> np.ndarray:
        """``(n,)`` relative power a trap at each position receives from the SLM's pixel aperture,
        ``sinc²(fx)·sinc²(fy)`` (1 at the zero order)."""
        return pixel_envelope(self.fourier.frequencies(positions_um))

    @property
    def last(self) -> HologramFrame | None:
        """The last frame computed."""
        return self._last

    def reset(self) -> None:
        """Forget the warm start (the next frame starts from random trap phases)."""
        self._u = self._freq = self._target = self._c = None

    # -- pieces --------------------------------------------------------------------------------
    def _ramps(self, freq):
        xp = self.xp
        fx = xp.asarray(freq[:, 0])
        fy = xp.asarray(freq[:, 1])
        ex = xp.exp(2j * math.pi * xp.outer(self._x, fx)).astype(xp.complex64)  # (w, n)
        ey = xp.exp(2j * math.pi * xp.outer(self._y, fy)).astype(xp.complex64)  # (h, n)
        return ex, ey

    def _fields(self, u, ex, ey) -> np.ndarray:
        """``(n,)`` complex field at each trap, normalised so ``|V|²`` is its share of the light."""
        h, w = self.optics.shape
        t = u @ ex.conj()  # (h, n)
        v = (ey.conj() * t).sum(axis=0) / (h * w)
        return _to_numpy(v).astype(np.complex128)

    def _project(self, ex, ey, c):
        """``exp(i·arg Σ_j c_j e_y,j ⊗ e_x,j)`` ``(h, w)`` complex64."""
        xp = self.xp
        e = (ey * c[None, :]) @ ex.T
        mag = xp.abs(e)
        xp.maximum(mag, 1e-30, out=mag)
        xp.reciprocal(mag, out=mag)
        e *= mag  # (a real factor: cheaper than a complex division)
        return e

    def _frame(self, u, powers, target, iters, t0) -> HologramFrame:
        xp = self.xp
        phase = _to_numpy(xp.angle(u)).astype(np.float32)
        powers = np.asarray(powers, float)
        eff = float(powers.sum())
        rel = powers[target > 0] / target[target > 0] if len(powers) else np.zeros(0)
        unif = float(1.0 - (rel.max() - rel.min()) / (rel.max() + rel.min())) if len(rel) and rel.max() > 0 else 1.0
        frame = HologramFrame(phase, powers, eff, unif, int(iters), time.perf_counter() - t0)
        self._last = frame
        return frame


def _array_module(backend: str) -> Any:
    if backend == "numpy":
        return np
    try:
        import cupy

        if cupy.cuda.runtime.getDeviceCount() > 0:
            return cupy
    except Exception as exc:  # no CuPy, or no GPU
        if backend == "cupy":
            raise OptionError(f"hologram: option backend 'cupy' needs CuPy and a GPU (pip install 'cellgrip[gpu]'); {exc}") from exc
        return np
    if backend == "cupy":
        raise OptionError("hologram: option backend 'cupy' needs a GPU; none was found")
    return np


def _to_numpy(a) -> np.ndarray:
    return a.get() if hasattr(a, "get") else np.asarray(a)
