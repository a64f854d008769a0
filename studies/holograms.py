"""Compute the spot-hologram table the physics model uses (needs ``pip install 'cellgrip[holo]'``).

For each formation's trap pattern (default spacing) and for rings of 1–12 spots, the WGS spot
hologram of :func:`cellgrip.holography.spot_stats`; for each formation and each Table II speed, the
switch profile of one SLM tick's translation (:func:`cellgrip.holography.switch_profile`). Writes
the package data file ``cellgrip/data/hologram_table.json`` (the values and the settings that
produced them, read at import into :data:`cellgrip.holography.TABLE`) and prints it as a table::

    python studies/holograms.py                 # 512² SLM, ~2–5 min on 2 busy cores
    python studies/holograms.py --slm-pixels 128 --out /tmp/table.json   # a quick check
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from cellgrip.files import write_text
from cellgrip.formations import KINDS, Formation
from cellgrip.holography import HologramSettings, optimise_phase, spot_stats, switch_profile, table_to_json
from cellgrip.physics import PAPER_TABLE2_SPEEDS_UM_S

RING_RADIUS_UM = 5.0
"""Radius of the ring patterns of the generic table (the bead–cell contact distance), µm."""

RING_SIZES = tuple(range(1, 13))
"""Numbers of spots of the generic ring table."""

SLM_RATE_HZ = 15.0
"""SLM update rate of the BioRyx 200 (the paper): the jump per tick is ``v / 15 Hz``."""

TABLE_FILE = Path(__file__).resolve().parents[1] / "cellgrip" / "data" / "hologram_table.json"
"""The package data file the table is written to by default (in the checkout)."""


def ring(n: int, radius_um: float = RING_RADIUS_UM) -> np.ndarray:
    """``n`` spots evenly on a circle, µm (one spot: the centre)."""
    if n == 1:
        return np.zeros((1, 2))
    a = 2.0 * math.pi * np.arange(n) / n
    return radius_um * np.column_stack([np.cos(a), np.sin(a)])


def compute(settings: HologramSettings, speeds=PAPER_TABLE2_SPEEDS_UM_S, progress=print) -> dict:
    """Every value of the table, with the settings."""
    t0 = time.perf_counter()
    formations, switch = {}, {}
    for kind in KINDS:
        beads = Formation(kind).beads(0.0, 0.0, 0.0)
        stats = spot_stats(beads, settings)
        formations[kind] = {k: stats[k] for k in ("n", "efficiency", "uniformity", "weakest_efficiency")}
        phase = optimise_phase(beads, settings)
        switch[kind] = {}
        for v in speeds:
            prof = switch_profile(beads, (v / SLM_RATE_HZ, 0.0), settings, steps=11, phase=phase)
            switch[kind][f"{v:g}"] = {"s": prof["s"], "intensity": prof["intensity"], "progress": prof["progress"]}
        progress(f"{kind}: efficiency {stats['efficiency']:.4f}, uniformity {stats['uniformity']:.4f} "
                 f"({time.perf_counter() - t0:.0f} s)")
    rings = {}
    for n in RING_SIZES:
        stats = spot_stats(ring(n), settings)
        rings[n] = {k: stats[k] for k in ("efficiency", "uniformity", "weakest_efficiency")}
        progress(f"ring of {n}: efficiency {stats['efficiency']:.4f} ({time.perf_counter() - t0:.0f} s)")
    return {
        "settings": {**settings.to_dict(), "pixel_um": settings.pixel_um, "ring_radius_um": RING_RADIUS_UM,
                     "switch_shift": "one SLM tick (v / 15 Hz) along +x", "slmsuite": _slmsuite_version()},
        "formations": formations,
        "rings": rings,
        "switch": switch,
    }


def _slmsuite_version() -> str:
    from importlib.metadata import version

    return version("slmsuite")


def format_table(table: dict) -> str:
    """Efficiency, uniformity and mid-switch intensity per formation."""
    lines = ["formation  n  efficiency  uniformity  weakest  min intensity during a switch (7 / 8.5 / 10 µm/s)"]
    for kind, st in table["formations"].items():
        dips = " / ".join(f"{min(p['intensity']):.2f}" for p in table["switch"][kind].values())
        lines.append(f"{kind:>9} {st['n']:>2}  {st['efficiency']:10.4f}  {st['uniformity']:10.4f}  "
                     f"{st['weakest_efficiency']:7.4f}  {dips}")
    lines.append("rings: " + ", ".join(f"{n}: {r['efficiency']:.3f}" for n, r in table["rings"].items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slm-pixels", type=int, default=HologramSettings.slm_pixels)
    ap.add_argument("--iterations", type=int, default=HologramSettings.iterations)
    ap.add_argument("--out", type=Path, default=TABLE_FILE,
                    help="JSON file to write (default cellgrip/data/hologram_table.json)")
    args = ap.parse_args(argv)
    settings = HologramSettings(slm_pixels=args.slm_pixels, iterations=args.iterations)
    table = compute(settings)
    write_text(args.out, table_to_json(table))
    print(format_table(table))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
