"""Frame detectors against known truth: accuracy, misses, false positives and time per frame.

Renders seeded frames (:class:`cellgrip.sim.frames.FrameCamera`) of a cell gripped by 2–6
touching beads plus 0–24 free beads (up to 30 beads), at several noise levels (illumination
flux), detects them with each detector and prints one JSON line per detector::

    python benchmarks/bench_vision.py [--frames 60] [--detectors opencv,trackpy] [--seed 0]

A detection matches the nearest true particle of its kind within 1 µm; a true particle whose
centre lies on the frame and has no match is a miss, a detection matching no true particle (on
the frame or just off it) a false positive. ``reference_ms`` is the time of a baseline detector
(threshold, connected components, weighted centroids on 640 × 480 px) in the same run, and
``detect_over_reference`` the detector's median over it: the figure to compare across machines.
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from cellgrip.sim.frames import FrameCamera
from cellgrip.vision import make_detector

def reference_ms(frame: np.ndarray, repeats: int = 30) -> float:
    """Median time, ms, of the common baseline detector on a 640 × 480 crop of ``frame``: Gaussian
    smoothing, a threshold, OpenCV connected components and each component's intensity-weighted
    centroid (``scipy.ndimage.center_of_mass``); measured in the same run, so a detector's time
    can be read as a ratio to it."""
    from scipy import ndimage

    crop = np.ascontiguousarray(frame[:480, :640]).astype(np.float32)
    ms = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sm = cv2.GaussianBlur(crop, (0, 0), 1.0)
        level = float(sm.mean())
        n, labels = cv2.connectedComponents((sm > 1.2 * level).astype(np.uint8), connectivity=8)
        ndimage.center_of_mass(sm - level, labels, range(1, n))
        ms.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ms))


FLUX_E_PER_S = (2.0e6, 1.0e6, 0.5e6)  # 4000, 2000, 1000 e- at 2 ms: shot noise 1.6 %, 2.2 %, 3.2 %
FREE_BEADS = (0, 8, 24)


def scene(rng, n_grip, n_free):
    """Positions ``(N, 2)`` µm, kinds and a touching flag per particle: cell, gripper beads, free beads."""
    cell = rng.uniform([20, 20], [130, 100])
    phase = rng.uniform(0, 2 * np.pi)
    grip = [cell + (5.0 + rng.uniform(0.05, 0.2)) * np.array([np.cos(t), np.sin(t)])
            for t in phase + np.arange(n_grip) * 2 * np.pi / n_grip]
    pos = [cell, *grip]
    while len(pos) < 1 + n_grip + n_free:
        p = rng.uniform([-1, -1], [151, 121])
        if min(np.hypot(*(p - q)) for q in pos) > 5.3:
            pos.append(p)
    kinds = ["cell"] + ["bead"] * (n_grip + n_free)
    touching = [False] + [True] * n_grip + [False] * n_free
    return np.array(pos), kinds, np.array(touching)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--detectors", default="opencv,trackpy")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cams = {f: FrameCamera(flux_e_per_s=f) for f in FLUX_E_PER_S}
    rng = np.random.default_rng(args.seed)
    frames, render_ms = [], []
    for k in range(args.frames):
        cam = cams[FLUX_E_PER_S[k % len(FLUX_E_PER_S)]]
        pos, kinds, touching = scene(rng, 2 + k % 5, FREE_BEADS[(k // 3) % len(FREE_BEADS)])
        t0 = time.perf_counter()
        img = cam.render(pos, np.full(len(pos), 2.5), kinds, rng)
        render_ms.append(1e3 * (time.perf_counter() - t0))
        frames.append((img, pos, np.array(kinds), touching, cam.grid.contains(pos)))
    ref_ms = reference_ms(frames[0][0])
    for name in args.detectors.split(","):
        try:
            det = make_detector(name, cams[FLUX_E_PER_S[0]].grid)
        except Exception as exc:  # a missing optional back-end
            print(json.dumps({"detector": name, "error": str(exc)}))
            continue
        det.detect(frames[0][0], 0.0)  # compile / warm up
        ms, free_sq, touch_sq, cell_sq = [], [], [], []
        truth = misses = fps = dets = 0
        for img, pos, kinds, touching, seen in frames:
            t0 = time.perf_counter()
            m = det.detect(img, 0.0)
            ms.append(1e3 * (time.perf_counter() - t0))
            dets += len(m)
            used = np.zeros(len(m), bool)
            for i in np.flatnonzero(seen):
                d = np.hypot(*(m.positions - pos[i]).T)
                d[(m.kinds != kinds[i]) | used] = np.inf
                j = int(np.argmin(d)) if len(d) else -1
                truth += 1
                if j < 0 or d[j] > 1.0:
                    misses += 1
                    continue
                used[j] = True
                (cell_sq if kinds[i] == "cell" else touch_sq if touching[i] else free_sq).append(d[j] ** 2)
            for j in np.flatnonzero(~used):  # a detection of a particle whose centre is just off the frame is no error
                d = np.hypot(*(pos[~seen] - m.positions[j]).T)
                fps += int(not ((d <= 1.0) & (kinds[~seen] == m.kinds[j])).any())
        beads = free_sq + touch_sq
        print(json.dumps({
            "detector": name, "frames": len(frames),
            "beads_rms_um": round(float(np.sqrt(np.mean(beads))), 4) if beads else None,
            "beads_touching_rms_um": round(float(np.sqrt(np.mean(touch_sq))), 4) if touch_sq else None,
            "cell_rms_um": round(float(np.sqrt(np.mean(cell_sq))), 4) if cell_sq else None,
            "miss_rate": round(misses / max(truth, 1), 4), "false_positive_rate": round(fps / max(dets, 1), 4),
            "detect_median_ms": round(float(np.median(ms)), 2), "detect_p99_ms": round(float(np.percentile(ms, 99)), 2),
            "render_median_ms": round(float(np.median(render_ms)), 2),
            "reference_ms": round(ref_ms, 2), "detect_over_reference": round(float(np.median(ms)) / ref_ms, 2),
        }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
