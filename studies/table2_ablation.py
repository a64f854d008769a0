"""Table II under each physical mechanism alone and in combination (the ablation).

The bisections are a harness study (``studies/specs/table2-ablation.toml``): its grid carries the
mechanisms that change the simulated transports, as :class:`~cellgrip.sim.transport.TransportSpec`
fields, for every formation and speed:

* ``object_kind`` — the gripped object: ``"cell"`` or ``"bead"`` (the paper's Table II: a silica
  bead resting on the coverslip);
* ``slm_response_s`` — the LC switch of each SLM tick (:mod:`cellgrip.sim.slm`); 0 is instant;
* ``beads_at_object_height`` — the gripper beads at the object's height on the coverslip
  (in-plane contact), with its wall drag, instead of 1 µm above the glass.

This module is the analysis over the store. Each of :data:`MECHANISM_SETS` takes the searches of
its simulated mechanisms and a hologram model — ``"per_spot_loss"`` (the law
``1/(1 + β(n−1))``, β fitted) or ``"computed"`` (each formation's WGS spot-hologram efficiency,
:mod:`cellgrip.holography`), which only changes the power split, so sets differing in it alone share
their transports. Every set is fitted with at most two global constants (η_sample; β only with
``per_spot_loss``) by least squares on log power (:func:`studies.figures.table2.tabulate`); no
per-formation or per-speed factor. The summary per set: at how many speeds the bead-count ordering
G2 < G3 < G4 < G6 holds, how many entries are within 2×, the geometric mean of ``max(r, 1/r)``
over the entries (``r`` = simulated / paper; the plain geometric mean is 1 by the fit), and
``P(10)/P(7)`` per formation::

    cellgrip study run studies/specs/table2-ablation.toml --store out/table2-ablation.db --engine process --workers 2
    python studies/table2_ablation.py out/table2-ablation.db --out out/table2-ablation
    python studies/table2_ablation.py out/table2-ablation.db --sets baseline,bead     # some sets only

Sets whose searches are not all done in the store (a study still running, or a reduced spec
without their mechanisms) are listed as missing, not fitted.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

from cellgrip.errors import CellgripError, OptionError
from cellgrip.files import write_json, write_text
from cellgrip.formations import KINDS
from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PAPER_TABLE2_SPEEDS_UM_S

SIM_KEYS = ("object_kind", "slm_response_s", "beads_at_object_height", "update_rate_hz",
            "physics.capture_range_scale")
"""The grid parameters of the ablation study that change the simulated transports."""


def _set(name: str, object_kind: str, hologram: str, slm_response_s: float = 0.0, height: bool = False,
         rate_hz: float = 15.0, capture: float = 1.0) -> dict:
    return {"name": name, "object_kind": object_kind, "hologram": hologram, "slm_response_s": slm_response_s,
            "beads_at_object_height": height, "update_rate_hz": rate_hz, "physics.capture_range_scale": capture}


MECHANISM_SETS = (
    _set("baseline", "cell", "per_spot_loss"),
    _set("bead", "bead", "per_spot_loss"),
    _set("hologram", "cell", "computed"),
    _set("bead+hologram", "bead", "computed"),
    _set("height", "cell", "per_spot_loss", height=True),
    _set("bead+hologram+height", "bead", "computed", height=True),
    _set("slm", "cell", "per_spot_loss", 0.010),
    _set("bead+hologram+slm", "bead", "computed", 0.010),
    _set("bead+hologram+slm+height", "bead", "computed", 0.010, height=True),
    _set("bead+hologram+slm31", "bead", "computed", 0.031),
    _set("bead+hologram+height+3d", "bead", "computed", height=True, capture=0.92),
    _set("bead+hologram+height+7.5Hz", "bead", "computed", height=True, rate_hz=7.5),
    _set("bead+hologram+height+5Hz", "bead", "computed", height=True, rate_hz=5.0),
    _set("bead+hologram+height+capture0.6", "bead", "computed", height=True, capture=0.6),
)
"""The mechanism sets: the simulated mechanisms (:data:`SIM_KEYS`) and the hologram model."""


def simulation_key(values) -> tuple:
    """The values of :data:`SIM_KEYS` of a set or a grid point (a parameter the point does not
    give has its :class:`TransportSpec` or :class:`PhysicalParams` default)."""
    from cellgrip.physics import PhysicalParams
    from cellgrip.sim.transport import TransportSpec

    defaults = {f.name: f.default for f in dataclasses.fields(TransportSpec) if f.name in SIM_KEYS}
    defaults["physics.capture_range_scale"] = PhysicalParams().capture_range_scale
    return (str(values.get("object_kind", defaults["object_kind"])),
            float(values.get("slm_response_s", defaults["slm_response_s"])),
            bool(values.get("beads_at_object_height", defaults["beads_at_object_height"])),
            float(values.get("update_rate_hz", defaults["update_rate_hz"])),
            float(values.get("physics.capture_range_scale", defaults["physics.capture_range_scale"])))


def stored_searches(store_path) -> tuple:
    """``(spec, {simulation key: {(kind, speed): PointResult}})`` of the store's bisection study."""
    from studies.harness.bisection import points
    from studies.harness.spec import parse_spec
    from studies.harness.store import Store

    if not Path(store_path).exists():
        raise OptionError(f"store {store_path}: no such file (run the ablation spec with `cellgrip study run` first)")
    with Store(store_path) as store:
        row = store.study()
        spec = parse_spec(row["spec_text"], source=str(store_path), check=False)
        if spec.kind != "transport" or spec.bisection is None:
            raise OptionError(f"store {store_path}: its study {spec.name!r} is not a transport study with [bisection]")
        found = points(spec, store, row["id"])
    groups: dict[tuple, dict] = {}
    for p in found:
        groups.setdefault(simulation_key(p.point), {})[(p.point["formation"], float(p.point["speed_um_s"]))] = p
    return spec, groups


def analyse(store_path, only=None) -> tuple[dict, dict]:
    """Fit every (or each named) mechanism set whose searches the store holds, all done.

    Returns ``(results, missing)``: ``{name: {"mechanisms", "result", "summary"}}`` and
    ``{name: why}`` for the sets not fitted.
    """
    from studies.figures.table2 import tabulate
    from studies.harness.params import physics_of

    names = [s["name"] for s in MECHANISM_SETS]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise OptionError(f"--sets: unknown set(s) {unknown}; valid: {', '.join(names)}")
    spec, groups = stored_searches(store_path)
    b = spec.bisection
    results, missing = {}, {}
    for mech in MECHANISM_SETS:
        if only and mech["name"] not in only:
            continue
        found = groups.get(simulation_key(mech))
        if not found:
            missing[mech["name"]] = "not in the study's grid"
            continue
        pending = sum(p.status != "done" for p in found.values())
        if pending:
            missing[mech["name"]] = f"{pending} of {len(found)} searches not done"
            continue
        first = next(iter(found.values())).point
        kinds = [k for k in KINDS if any(k == kind for kind, _ in found)]
        speeds = sorted({v for _, v in found})
        if len(found) != len(kinds) * len(speeds):
            missing[mech["name"]] = "the grid does not hold every formation at every speed"
            continue
        params = dataclasses.replace(physics_of(first), hologram=mech["hologram"])
        transport = {k: v for k, v in zip(SIM_KEYS, simulation_key(mech)) if not k.startswith("physics.")}
        protocol = {"seeds": len(b.seeds), "required": b.required, "distance_um": float(first.get("distance_um", 100.0)),
                    "rel_tol": b.rel_tol}
        res = tabulate(found, kinds, speeds, params, transport, protocol)
        results[mech["name"]] = {"mechanisms": mech, "result": res, "summary": summarise(res)}
    return results, missing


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


def save(out_dir: Path, results: dict, missing: dict | None = None) -> str:
    """Write ``ablation.json`` and ``ablation.md`` under ``out_dir``; returns the markdown."""
    write_json(out_dir / "ablation.json", {n: {"mechanisms": r["mechanisms"], "summary": r["summary"],
                                                "table2": r["result"]} for n, r in results.items()})
    text = format_table(results, missing)
    write_text(out_dir / "ablation.md", text + "\n")
    return text


def format_row(name: str, s: dict) -> str:
    """One row of the ablation table (markdown)."""
    law = " / ".join(f"{s['p10_over_p7'][k]:.2f}" for k in s["p10_over_p7"])
    consts = f"η={s['sample_efficiency']:.3g}" + (f", β={s['hologram_loss_per_spot']:.2f}"
                                                   if s["hologram_loss_per_spot"] else "")
    return (f"| {name} | {s['ordering_speeds']}/{s['speeds']} | {s['within_2x']}/{s['entries']} | "
            f"{s['geometric_mean_factor']:.2f} | {law} | {consts} |")


def format_table(results: dict, missing: dict | None = None) -> str:
    """The ablation table (markdown), each set's Table II beside the paper and the sets not fitted."""
    lines = ["| mechanism set | ordering held (speeds) | within 2× | geometric-mean factor | "
             "P(10)/P(7) G2 / G3 / G4 / G6 | fitted constants |", "|---|---|---|---|---|---|"]
    lines += [format_row(name, r["summary"]) for name, r in results.items()]
    lines.append("")
    for name, r in results.items():
        res = r["result"]
        cells = []
        for i, v in enumerate(res["speeds_um_s"]):
            cells.append(f"{v:g}: " + ", ".join(
                f"{k} {res['min_power_w'][k][i]:.2f}"
                + (f"/{PAPER_TABLE2_MIN_POWER_W[k][PAPER_TABLE2_SPEEDS_UM_S.index(v)]:.1f}"
                   if v in PAPER_TABLE2_SPEEDS_UM_S else "")
                for k in res["min_power_w"]))
        modes = "; ".join(f"{key} {dict(c)}" for key, c in res["outcomes_below_threshold"].items())
        lines.append(f"- {name} (simulated/paper W; {res['runs']} transports) — " + " | ".join(cells))
        lines.append(f"  failures just below threshold: {modes}")
    if missing:
        lines.append("")
        lines.append("not fitted: " + "; ".join(f"{n} ({why})" for n, why in missing.items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", type=Path, help="the store of `cellgrip study run studies/specs/table2-ablation.toml`")
    ap.add_argument("--out", type=Path, default=Path("out/table2-ablation"))
    ap.add_argument("--sets", default=None, help="comma-separated set names (default: all)")
    args = ap.parse_args(argv)
    try:
        only = set(args.sets.split(",")) if args.sets else None
        results, missing = analyse(args.store, only)
        text = save(args.out, results, missing)
    except CellgripError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
