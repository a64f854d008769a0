"""Table II under each physical mechanism alone and in combination (the ablation of issue 12).

Each mechanism set of a TOML spec (``studies/specs/table2-ablation.toml``) is one run of the
Table II bisection (:func:`studies.figures.table2.compute`) with the mechanisms switched on:

* ``object`` — the gripped object: ``"cell"`` or ``"bead"`` (the paper's Table II: a silica bead
  resting on the coverslip);
* ``hologram`` — ``"per_spot_loss"`` (the former law ``1/(1 + β(n−1))``, β fitted) or
  ``"computed"`` (each formation's WGS spot-hologram efficiency, :mod:`cellgrip.hologram`);
* ``slm_response_ms`` — the LC switch of each SLM tick (:mod:`cellgrip.sim.slm`); 0 is instant;
* ``beads_at_object_height`` — the gripper beads at the object's height on the coverslip
  (in-plane contact), with its wall drag, instead of 1 µm above the glass.

Every set is fitted with at most two global constants (η_sample; β only with ``per_spot_loss``)
by least squares on log power; no per-formation or per-speed factor. The summary per set: at how
many speeds the bead-count ordering G2 < G3 < G4 < G6 holds, how many entries are within 2×, the
geometric mean of ``max(r, 1/r)`` over the entries (``r`` = simulated / paper; the plain geometric
mean is 1 by the fit), and ``P(10)/P(7)`` per formation::

    python studies/table2_ablation.py studies/specs/table2-ablation.toml --out out/table2-ablation
    python studies/table2_ablation.py SPEC --seeds 4 --sets baseline,bead     # a quick look
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import tomllib
from pathlib import Path

from cellgrip.errors import OptionError
from cellgrip.files import write_json, write_text
from cellgrip.formations import KINDS
from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PAPER_TABLE2_SPEEDS_UM_S, PhysicalParams

SET_KEYS = {"name", "object", "hologram", "slm_response_ms", "beads_at_object_height"}
PROTOCOL_KEYS = {"seeds", "required", "distance_um", "rel_tol", "speeds"}


def load_spec(path: Path) -> dict:
    """The spec's protocol and mechanism sets; every unknown key is an :class:`OptionError`."""
    try:
        spec = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise OptionError(f"cannot read the ablation spec {path}: {exc}") from None
    protocol = spec.get("protocol", {})
    bad = set(protocol) - PROTOCOL_KEYS
    if bad:
        raise OptionError(f"[protocol]: unknown key(s) {sorted(bad)}; valid: {sorted(PROTOCOL_KEYS)}")
    sets = spec.get("set", [])
    if not sets:
        raise OptionError(f"{path}: no [[set]] of mechanisms")
    for i, s in enumerate(sets):
        bad = set(s) - SET_KEYS
        if bad or "name" not in s:
            raise OptionError(f"[[set]] #{i + 1}: needs 'name'; unknown key(s) {sorted(bad)}; valid: {sorted(SET_KEYS)}")
    return {"protocol": protocol, "sets": sets}


def params_for(mechanisms: dict, base: PhysicalParams | None = None) -> PhysicalParams:
    """The physical parameters of one mechanism set."""
    p = base or PhysicalParams()
    changes = {"hologram": mechanisms.get("hologram", "per_spot_loss")}
    try:
        return dataclasses.replace(p, **changes)
    except ValueError as exc:
        raise OptionError(f"set {mechanisms.get('name')!r}: {exc}") from None


def summarise(result: dict) -> dict:
    """Ordering, within-2×, geometric-mean factor and speed-law ratio of one Table II result."""
    speeds = result["speeds_um_s"]
    mp = result["min_power_w"]
    kinds = [k for k in KINDS if k in mp]
    ordered = sum(all(mp[a][i] < mp[b][i] for a, b in zip(kinds, kinds[1:])) for i in range(len(speeds)))
    ratios = [r for k in kinds for r in result["ratio_to_paper"][k] if r is not None]
    within = sum(0.5 <= r <= 2.0 for r in ratios)
    gm_factor = math.exp(sum(abs(math.log(r)) for r in ratios) / len(ratios))
    law = {}
    if 7.0 in speeds and 10.0 in speeds:
        i7, i10 = speeds.index(7.0), speeds.index(10.0)
        law = {k: mp[k][i10] / mp[k][i7] for k in kinds}
    return {
        "ordering_speeds": ordered,
        "speeds": len(speeds),
        "within_2x": within,
        "entries": len(ratios),
        "geometric_mean_factor": gm_factor,
        "p10_over_p7": law,
        "sample_efficiency": result["calibration"]["sample_efficiency"],
        "hologram_loss_per_spot": result["calibration"]["hologram_loss_per_spot"],
        "rms_log_error": result["calibration"]["rms_log_error"],
    }


def simulation_key(mech: dict) -> tuple:
    """What the simulated transports depend on (the hologram only changes the power split)."""
    return (mech.get("object", "cell"), float(mech.get("slm_response_ms", 0.0)),
            bool(mech.get("beads_at_object_height", False)))


def run(spec: dict, seeds: int | None = None, only=None, workers: int = 2, progress=print, on_set=None,
        reuse: dict | None = None) -> dict:
    """Run every (or the named) mechanism set; returns ``{name: {"mechanisms", "result", "summary"}}``.

    Sets that simulate the same transports (:func:`simulation_key`) share one bisection run.
    ``reuse`` maps simulation keys to earlier Table II results of the same protocol (e.g. from
    :func:`load_reuse`). ``on_set(results)`` is called after each set (e.g. to save partial results).
    """
    from studies.figures.table2 import compute

    proto = dict(spec["protocol"])
    if seeds is not None:
        proto["seeds"] = seeds
        proto["required"] = math.ceil(0.9 * seeds - 1e-9)
    speeds = ",".join(f"{v:g}" for v in proto.get("speeds", PAPER_TABLE2_SPEEDS_UM_S))
    out = {}
    cache = dict(reuse or {})
    for mech in spec["sets"]:
        if only and mech["name"] not in only:
            continue
        t0 = time.perf_counter()
        key = simulation_key(mech)
        res = compute(speeds=speeds, seeds=int(proto.get("seeds", 10)), required=proto.get("required"),
                      distance_um=float(proto.get("distance_um", 100.0)), rel_tol=float(proto.get("rel_tol", 0.03)),
                      workers=workers, no_progress=True, params=params_for(mech),
                      object_kind=mech.get("object", "cell"), slm_response_ms=float(mech.get("slm_response_ms", 0.0)),
                      beads_at_object_height=bool(mech.get("beads_at_object_height", False)), reuse=cache.get(key))
        cache.setdefault(key, res)
        out[mech["name"]] = {"mechanisms": mech, "result": res, "summary": summarise(res)}
        progress(f"{mech['name']}: {format_row(mech['name'], out[mech['name']]['summary'])} "
                 f"({res['runs']} transports, {time.perf_counter() - t0:.0f} s)")
        if on_set is not None:
            on_set(out)
    return out


def load_reuse(path: Path, protocol: dict) -> dict:
    """Simulation key → Table II result from an earlier ``ablation.json`` with the same protocol."""
    import json

    data = json.loads(Path(path).read_text())
    out = {}
    for entry in data.values():
        prot = entry["table2"]["protocol"]
        if all(prot.get(k) == protocol.get(k) for k in ("seeds", "required", "distance_um", "rel_tol") if k in protocol):
            out[simulation_key(entry["mechanisms"])] = entry["table2"]
    return out


def save(out_dir: Path, results: dict) -> str:
    """Write ``ablation.json`` and ``ablation.md`` under ``out_dir``; returns the markdown."""
    write_json(out_dir / "ablation.json", {n: {"mechanisms": r["mechanisms"], "summary": r["summary"],
                                                "table2": r["result"]} for n, r in results.items()})
    text = format_table(results)
    write_text(out_dir / "ablation.md", text + "\n")
    return text


def format_row(name: str, s: dict) -> str:
    """One row of the ablation table (markdown)."""
    law = " / ".join(f"{s['p10_over_p7'][k]:.2f}" for k in s["p10_over_p7"])
    consts = f"η={s['sample_efficiency']:.3g}" + (f", β={s['hologram_loss_per_spot']:.2f}"
                                                   if s["hologram_loss_per_spot"] else "")
    return (f"| {name} | {s['ordering_speeds']}/{s['speeds']} | {s['within_2x']}/{s['entries']} | "
            f"{s['geometric_mean_factor']:.2f} | {law} | {consts} |")


def format_table(results: dict) -> str:
    """The ablation table (markdown) and each set's Table II beside the paper."""
    lines = ["| mechanism set | ordering held (speeds) | within 2× | geometric-mean factor | "
             "P(10)/P(7) G2 / G3 / G4 / G6 | fitted constants |", "|---|---|---|---|---|---|"]
    lines += [format_row(name, r["summary"]) for name, r in results.items()]
    lines.append("")
    for name, r in results.items():
        res = r["result"]
        cells = []
        for i, v in enumerate(res["speeds_um_s"]):
            cells.append(f"{v:g}: " + ", ".join(
                f"{k} {res['min_power_w'][k][i]:.2f}/{PAPER_TABLE2_MIN_POWER_W[k][PAPER_TABLE2_SPEEDS_UM_S.index(v)]:.1f}"
                for k in res["min_power_w"]))
        modes = "; ".join(f"{key} {dict(c)}" for key, c in res["outcomes_below_threshold"].items())
        lines.append(f"- {name} (simulated/paper W) — " + " | ".join(cells))
        lines.append(f"  failures just below threshold: {modes}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("--out", type=Path, default=Path("out/table2-ablation"))
    ap.add_argument("--seeds", type=int, default=None, help="override the spec's seeds (required = 90 %)")
    ap.add_argument("--sets", default=None, help="comma-separated set names (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reuse", type=Path, default=None,
                    help="an earlier ablation.json: its bisections of the same protocol are reused")
    args = ap.parse_args(argv)
    try:
        spec = load_spec(args.spec)
        only = set(args.sets.split(",")) if args.sets else None
        proto = dict(spec["protocol"])
        if args.seeds is not None:
            proto.update(seeds=args.seeds, required=math.ceil(0.9 * args.seeds - 1e-9))
        reuse = load_reuse(args.reuse, proto) if args.reuse else None
        results = run(spec, args.seeds, only, args.workers, on_set=lambda r: save(args.out, r), reuse=reuse)
    except OptionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(save(args.out, results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
