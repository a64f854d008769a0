"""The hologram engine on a recorded trap sequence: time per SLM frame, efficiency, uniformity.

Replays the trap commands of a G6 episode (``cellgrip run fig5 -f G6 --seed 0 --record``,
recorded into a temporary folder unless ``--recording`` names one), moved into the SLM's
addressable field, through :class:`cellgrip.holography.HologramEngine`, one frame per command
(warm-started, as on the rig), and prints one JSON line per SLM size and trap count::

    python benchmarks/bench_hologram.py [--sizes 512,1024] [--traps 6,12,24] [--frames 300]
                                        [--recording ep.h5] [--no-slmsuite]

12 and 24 traps are two and four copies of the formation 12 µm apart; where the sequence does not
fit the SLM's field, its centre path is shrunk about its middle (``path_scale``; each pattern
keeps its shape, the steps between frames shrink with it). The SLM fills the
objective's pupil at every size (the telescope magnification is the pupil's diameter over the
SLM's). ``slmsuite_efficiency`` is slmsuite's ``SpotHologram`` (WGS-Kim, 30 iterations) on the
first frame's pattern, both phases judged by the same far field
(:func:`cellgrip.holography.compare.compare_with_slmsuite`); ``fft_ms`` is one 2D FFT of the
SLM's size measured in the same run (the unit of an FFT-based solver's iteration).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cellgrip.holography import EngineSettings, HologramEngine, SlmOptics
from cellgrip.recording import read_recording

PUPIL_UM = 2 * 1.4 * 3333.0  # 2 NA F of the 60x/1.4 objective


def g6_sequence(path: str | None) -> list[np.ndarray]:
    """The commanded trap positions ``(6, 2)`` µm of a recorded G6 episode, in order."""
    if path is None:
        tmp = tempfile.mkdtemp(prefix="bench-hologram-")
        path = str(Path(tmp) / "g6.h5")
        from studies.cli import main as cellgrip

        with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON lines
            code = cellgrip(["run", "fig5", "-f", "G6", "--seed", "0", "--record", path, "--quiet"])
        if code != 0:
            raise SystemExit("the G6 episode to record did not reach its goal")
    return [p for _, _, p, _ in read_recording(path).command_list() if len(p)]


def fitted(seq: list[np.ndarray], copies: int, optics: SlmOptics) -> tuple[list[np.ndarray], float]:
    """The sequence with ``copies`` copies of each pattern 12 µm apart, centred in the SLM's
    addressable field, and the factor its centre path was shrunk by (about its middle, each
    pattern keeping its shape) to fit there (1: it fits as recorded)."""
    offs = np.array([[12.0 * (k % 2), 12.0 * (k // 2)] for k in range(copies)])
    seq = [np.vstack([p + o for o in offs]) for p in seq]
    x0, y0, x1, y1 = optics.addressable_um()
    margin = 0.5
    centres = np.array([p.mean(axis=0) for p in seq])
    spread = np.vstack([p - p.mean(axis=0) for p in seq])
    half_pattern = np.abs(spread).max(axis=0)
    mid = (centres.min(axis=0) + centres.max(axis=0)) / 2
    half_path = np.maximum((centres.max(axis=0) - centres.min(axis=0)) / 2, 1e-9)
    room = np.array([(x1 - x0) / 2, (y1 - y0) / 2]) - half_pattern - margin
    scale = float(min(1.0, *(room / half_path)))
    if scale <= 0:
        raise SystemExit(f"{copies} copies of the pattern do not fit the SLM's field {optics.addressable_um()}")
    target = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return [p - c + target + scale * (c - mid) for p, c in zip(seq, centres)], scale


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="512,1024")
    ap.add_argument("--traps", default="6,12,24")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--recording", default=None)
    ap.add_argument("--no-slmsuite", action="store_true")
    args = ap.parse_args(argv)
    base = g6_sequence(args.recording)
    for n_px in (int(v) for v in args.sizes.split(",")):
        optics = SlmOptics(width_px=n_px, height_px=n_px, telescope_magnification=PUPIL_UM / (n_px * SlmOptics().pitch_um))
        u = np.exp(1j * np.random.default_rng(0).uniform(0, 6.28, optics.shape)).astype(np.complex64)
        fft_ms = []
        for _ in range(10):
            t0 = time.perf_counter()
            np.fft.fft2(u)
            fft_ms.append(1e3 * (time.perf_counter() - t0))
        for traps in (int(v) for v in args.traps.split(",")):
            seq, scale = fitted(base, traps // 6, optics)
            seq = seq[: args.frames]
            eng = HologramEngine(optics, settings=EngineSettings())
            first = eng.compute(seq[0])
            ms, eff, uni, iters = [], [], [], []
            for p in seq[1:]:
                fr = eng.compute(p)
                ms.append(1e3 * fr.compute_s)
                eff.append(fr.efficiency)
                uni.append(fr.uniformity)
                iters.append(fr.iterations)
            row = {"slm_pixels": n_px, "traps": traps, "frames": len(ms), "median_ms": round(float(np.median(ms)), 2),
                   "p99_ms": round(float(np.percentile(ms, 99)), 2), "max_ms": round(float(np.max(ms)), 2),
                   "first_frame_ms": round(1e3 * first.compute_s, 1),
                   "translations": int(sum(i == 0 for i in iters)),
                   "efficiency": round(float(np.mean(eff)), 4), "uniformity": round(float(np.mean(uni)), 4),
                   "min_uniformity": round(float(np.min(uni)), 4), "path_scale": round(scale, 3),
                   "fft_ms": round(float(np.median(fft_ms)), 2)}
            if not args.no_slmsuite:
                from cellgrip.holography.compare import compare_with_slmsuite

                cmp = compare_with_slmsuite(seq[0], optics, iterations=30)
                row.update({"grid_efficiency": round(cmp["efficiency"], 4),
                            "slmsuite_efficiency": round(cmp["slmsuite_efficiency"], 4),
                            "slmsuite_uniformity": round(cmp["slmsuite_uniformity"], 4)})
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
