"""Spot holograms of the trap patterns: efficiency, uniformity and the dip while the SLM switches.

A holographic tweezers splits one beam into ``n`` traps with a phase-only spatial light modulator
(SLM) in a plane conjugate to the objective's pupil; the traps are the far field (Fourier
transform) of the SLM's phase pattern. This module computes, for a trap pattern in µm at the
sample:

* :func:`spot_stats` — the phase pattern by weighted Gerchberg–Saxton with slmsuite's
  :class:`~slmsuite.holography.algorithms.SpotHologram` (WGS-Kim; Kim et al., Opt. Lett. 44,
  3178 (2019)) on an ideal SLM of :attr:`HologramSettings.slm_pixels`² pixels, and the share of
  the light in each spot: the diffraction efficiency (all spots) and the uniformity;
* :func:`switch_profile` — what a nematic liquid-crystal SLM shows *while* it switches from one
  hologram to the next. Each pixel's phase moves from its old value to its new one (both in
  ``[0, 2π)``, the LC does not wrap), ``φ(s) = φ_old + s·(φ_new − φ_old)``, ``s`` rising from 0
  to 1 with the LC response (Thalhammer et al., Opt. Express 21, 1779 (2013): ≈ 10 ms). For a
  rigid translation the new hologram is the old one plus a linear phase ramp (the Fourier shift
  theorem); where the ramp wraps, pixels swing by ≈ 2π and throw light out of the spots, so the
  traps dim mid-switch (the intensity fluctuation at each update of Persson et al., Opt. Express
  18, 11250 (2010)) and appear at intermediate positions.

slmsuite (which pulls in OpenCV) is an optional dependency (``pip install cellgrip[holo]``),
imported only inside :func:`spot_stats`. The values the physics model uses are computed once by
``studies/holograms.py`` and stored with their settings in the package data file
``cellgrip/data/hologram_table.json``, read at import into :data:`TABLE`; the model never needs
slmsuite at run time. See ``docs/table2.md`` ("Holograms").

:data:`TABLE` holds:

* ``TABLE['formations'][kind]`` — ``n``, efficiency, uniformity and weakest-trap efficiency of the
  formation's WGS hologram (default spacing);
* ``TABLE['rings'][n]`` — the same for ``n`` spots on a ring (integer keys; used for any other
  pattern);
* ``TABLE['switch'][kind][speed]`` — relative trap intensity and progress along the jump while the
  SLM switches one tick's translation at that speed (µm/s, key as ``f"{v:g}"``); ``s`` is the LC
  progress 0…1;
* ``TABLE['settings']`` — the :class:`HologramSettings` and the rest of what produced the values.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from importlib import resources

import numpy as np



@dataclass(frozen=True)
class HologramSettings:
    """How the spot holograms are computed.

    Attributes
    ----------
    slm_pixels
        SLM side, pixels (square SLM filling the computational grid). 512: the 512 × 512
        nematic SLMs (Boulder Nonlinear Systems) of holographic tweezers of the BioRyx 200's
        generation (assumption: Arryx did not publish its SLM).
    wavelength_um
        Vacuum wavelength, µm. 0.532 (Nd:YAG, the paper).
    objective_na
        Objective NA. 1.4 (Nikon Plan Apo 60x/1.4, the paper). With the SLM imaged onto a filled
        pupil, one far-field pixel at the sample is ``λ / (2·NA)`` = 0.19 µm, and the
        field is ``slm_pixels`` × 0.19 = 97 µm wide.
    pattern_offset_px
        Offset of the pattern's centre from the undiffracted (zero-order) spot, far-field pixels,
        along x and y. ``None``: ``slm_pixels // 8`` (64 px = 12 µm at 512²; patterns are kept
        off the zero order in practice).
    method
        slmsuite optimisation method. ``"WGS-Kim"``.
    iterations
        Iterations of the optimisation. 30.
    feedback_exponent
        WGS feedback exponent. 0.2: with slmsuite's default 0.8 (and with 0.5) a 2-spot pattern
        drifts to an unequal pair (shares 0.70/0.17); 0.2 keeps it equal (``docs/table2.md``).
    seed
        Seed of the random initial phase.
    """

    slm_pixels: int = 512
    wavelength_um: float = 0.532
    objective_na: float = 1.4
    pattern_offset_px: int | None = None
    method: str = "WGS-Kim"
    iterations: int = 30
    feedback_exponent: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.slm_pixels, int) and 16 <= self.slm_pixels <= 4096):
            raise ValueError(f"HologramSettings.slm_pixels must be an integer in [16, 4096]; got {self.slm_pixels!r}")
        for name in ("wavelength_um", "objective_na", "feedback_exponent"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"HologramSettings.{name} must be > 0; got {v!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"HologramSettings.iterations must be an integer ≥ 1; got {self.iterations!r}")
        if self.pattern_offset_px is None:
            object.__setattr__(self, "pattern_offset_px", self.slm_pixels // 8)
        if not (isinstance(self.pattern_offset_px, int) and 0 <= self.pattern_offset_px < self.slm_pixels // 4):
            raise ValueError(f"HologramSettings.pattern_offset_px must be an integer in [0, {self.slm_pixels // 4}); "
                             f"got {self.pattern_offset_px!r}")

    @property
    def pixel_um(self) -> float:
        """Far-field pixel at the sample, µm: ``λ / (2·NA)``."""
        return self.wavelength_um / (2.0 * self.objective_na)

    def to_dict(self) -> dict:
        """Plain values (JSON-ready)."""
        return asdict(self)


def spot_pixels(positions_um, settings: HologramSettings, pad: int = 1) -> np.ndarray:
    """Far-field pixel ``(column, row)`` of each trap, ``(n, 2)`` integers (rounded to the grid).

    ``pad`` > 1: pixels of the far field of the SLM zero-padded ``pad`` times (finer sampling).
    """
    p = np.asarray(positions_um, float).reshape(-1, 2)
    c0 = np.round((p - p.mean(axis=0)) / settings.pixel_um).astype(int)
    return pad * (c0 + settings.slm_pixels // 2 + settings.pattern_offset_px)


def far_field(phase: np.ndarray, pad: int = 1) -> np.ndarray:
    """Far-field intensity of a uniformly lit phase-only SLM, normalised to total 1.

    ``|FFT(exp(iφ))|²`` centred on the zero order (the convention of slmsuite's ``knm``
    pixels: zero order at ``slm_pixels // 2``); ``pad`` zero-pads the SLM to ``pad`` times its
    side, which samples the far field ``pad`` times more finely.
    """
    n = phase.shape[0]
    field = np.fft.fftshift(np.fft.fft2(np.exp(1j * phase), s=(pad * n, pad * n)))
    inten = np.abs(field) ** 2
    return inten / inten.sum()


def spot_powers(intensity: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Share of the light at each spot pixel ``(n,)`` (``pixels`` as ``(column, row)``)."""
    return intensity[pixels[:, 1], pixels[:, 0]]


def optimise_phase(positions_um, settings: HologramSettings | None = None) -> np.ndarray:
    """SLM phase ``(N, N)`` rad for a trap pattern by slmsuite's spot hologram (WGS).

    Parameters
    ----------
    positions_um
        ``(n, 2)`` trap positions at the sample, µm (only their relative layout matters).
    settings
        How to compute (default :class:`HologramSettings`).
    """
    s = settings or HologramSettings()
    return wgs_kim_phase((s.slm_pixels, s.slm_pixels), spot_pixels(positions_um, s), s.method, s.iterations,
                         s.feedback_exponent, s.seed)


def wgs_kim_phase(shape: tuple[int, int], pixels, method: str = "WGS-Kim", iterations: int = 30,
                  feedback_exponent: float = 0.2, seed: int = 0) -> np.ndarray:
    """SLM phase ``shape`` rad of slmsuite's :class:`~slmsuite.holography.algorithms.SpotHologram`
    with spots at the far-field pixels ``pixels`` ``(n, 2)`` ``(column, row)`` (the zero order at
    ``shape // 2``), optimised by ``method`` for ``iterations``."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="cupy is not installed")
            from slmsuite.holography.algorithms import SpotHologram
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("computing holograms with slmsuite needs slmsuite: pip install 'cellgrip[holo]'") from exc
    import logging

    logging.getLogger("slmsuite").setLevel(logging.WARNING)
    pix = np.asarray(pixels).reshape(-1, 2)
    np.random.seed(seed)  # slmsuite draws its initial phase from the global numpy stream
    holo = SpotHologram(tuple(shape), pix.T.astype(float), basis="knm")
    with np.errstate(divide="ignore", invalid="ignore"):
        holo.optimize(method=method, maxiter=iterations, verbose=False, feedback_exponent=feedback_exponent)
    return np.asarray(holo.get_phase(), float)


def spot_stats(positions_um, settings: HologramSettings | None = None) -> dict:
    """Efficiency and uniformity of the spot hologram of a trap pattern.

    Returns
    -------
    dict
        ``efficiency`` (share of the light in all spots), ``uniformity``
        (``1 − (max − min)/(max + min)`` of the spot powers, slmsuite's definition),
        ``weakest_efficiency`` (``n · min_i P_i``: the efficiency an equal split delivers to its
        weakest trap), ``spot_shares`` (each spot's share of the light), ``n``.
    """
    s = settings or HologramSettings()
    phase = optimise_phase(positions_um, s)
    share = spot_powers(far_field(phase), spot_pixels(positions_um, s))
    n = len(share)
    return {
        "n": n,
        "efficiency": float(share.sum()),
        "uniformity": float(1.0 - (share.max() - share.min()) / (share.max() + share.min())),
        "weakest_efficiency": float(n * share.min()),
        "spot_shares": [float(v) for v in share],
    }


def switch_profile(positions_um, shift_um, settings: HologramSettings | None = None, steps: int = 11,
                   phase: np.ndarray | None = None) -> dict:
    """Intensity and position of the traps while the SLM switches to a translated pattern.

    The new hologram is the old one plus the linear phase ramp of the shift ``shift_um``; every
    pixel moves from its old phase to its new one (both wrapped to ``[0, 2π)``) along
    ``φ(s) = φ_old + s·Δφ``, ``s = 0 … 1``. At each ``s`` the light of each trap is summed over a
    window around the segment from its old to its new position (the spot moves through it), and
    the centroid of that window gives how far along the trap has come.

    Parameters
    ----------
    positions_um
        ``(n, 2)`` trap positions before the switch, µm.
    shift_um
        ``(dx, dy)`` rigid translation of the pattern, µm.
    settings
        How to compute.
    steps
        Number of values of ``s`` (uniform in ``[0, 1]``).
    phase
        Phase of the old hologram (default: :func:`optimise_phase`).

    Returns
    -------
    dict
        ``s``; ``intensity`` — the mean over traps of the light in each trap relative to ``s = 0``;
        ``progress`` — the mean centroid position along the shift (0 old, 1 new).
    """
    st = settings or HologramSettings()
    old = optimise_phase(positions_um, st) if phase is None else np.asarray(phase, float)
    n_px = st.slm_pixels
    d = np.asarray(shift_um, float) / st.pixel_um  # far-field pixels
    x = np.arange(n_px)
    # the far field's pixel k holds the spatial frequency k/N: a shift of d pixels is a ramp 2π·d·x/N
    ramp = 2.0 * np.pi * (d[0] * x[None, :] + d[1] * x[:, None]) / n_px
    old_w = np.mod(old, 2.0 * np.pi)
    new_w = np.mod(old + ramp, 2.0 * np.pi)
    delta = new_w - old_w
    pad = 2
    pix = spot_pixels(positions_um, st, pad)
    length = float(np.hypot(*d)) * pad  # padded pixels
    unit = d / np.hypot(*d) if length > 0 else np.zeros(2)
    half = int(math.ceil(length)) + 2 * pad
    s_values = np.linspace(0.0, 1.0, steps)
    inten_s, prog_s = [], []
    base = None
    for s in s_values:
        ff = far_field(old_w + s * delta, pad)
        tot, prog = [], []
        for cx, cy in pix:
            win = ff[cy - half: cy + half + 1, cx - half: cx + half + 1]
            yy, xx = np.mgrid[-half: half + 1, -half: half + 1]
            along = xx * unit[0] + yy * unit[1]
            across = -xx * unit[1] + yy * unit[0]
            # the main lobe of a spot is ±1 pixel (±pad padded pixels) wide
            mask = (along >= -pad) & (along <= length + pad) & (np.abs(across) <= pad)
            w = win * mask
            tot.append(w.sum())
            prog.append((w * along).sum() / w.sum() / length if length > 0 and w.sum() > 0 else 0.0)
        tot = np.array(tot)
        base = tot if base is None else base
        inten_s.append(float(np.mean(tot / base)))
        prog_s.append(float(np.mean(prog)))
    return {"s": [float(v) for v in s_values], "intensity": inten_s, "progress": prog_s,
            "shift_um": [float(v) for v in np.asarray(shift_um, float)]}


def table_to_json(table: dict) -> str:
    """The text of ``cellgrip/data/hologram_table.json`` for ``table`` (floats as their exact repr)."""
    return json.dumps(table, indent=1, allow_nan=False) + "\n"


def table_from_json(text: str) -> dict:
    """The table from the text of :func:`table_to_json` (``rings`` keyed by integer again)."""
    table = json.loads(text)
    table["rings"] = {int(n): v for n, v in table["rings"].items()}
    return table


def _read_table() -> dict:
    return table_from_json((resources.files("cellgrip") / "data" / "hologram_table.json").read_text(encoding="utf-8"))


TABLE: dict = _read_table()
"""The computed spot-hologram values (see the module docstring), read from the package data."""
