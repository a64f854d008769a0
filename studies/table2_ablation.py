"""Table II under each physical mechanism alone and in combination (the ablation).

The bisections are a harness study (``studies/specs/table2-ablation.toml``): its grid carries the
mechanisms that change the simulated transports, as :class:`~cellgrip.sim.transport.TransportSpec`
fields, for every formation and speed:

* ``object_kind`` — the gripped object: ``"cell"`` or ``"bead"`` (the paper's Table II: a silica
  bead resting on the coverslip);
* ``slm_response_s`` — the LC switch of each SLM tick (:mod:`cellgrip.sim.slm`); 0 is instant;
* ``beads_at_object_height`` — the gripper beads at the object's height on the coverslip
  (in-plane contact), with its wall drag, instead of 1 µm above the glass.

The turned bead patterns (``formation_heading_deg``: G3 at 60°, one bead trailing on the axis and
a pair ahead at ±60°; G4 at 45°, a bead leading and one trailing on the axis) are a second,
side study of the same store (:data:`TURNED_SPEC`, named :data:`TURNED_STUDY`; ``--run-turned``
runs it): a grid parameter is a parameter of every point of its grid, so adding the heading to
the main spec would change the keys of all its trials. Their sets (:data:`TURNED_HEADINGS`) take
G2 and G6 from the searches of their heading-0 twin, G3 and G4 from the side study, and the
report sets each beside its twin (the formations ordered by power at each speed, ``P(10)/P(7)``).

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
    python studies/table2_ablation.py out/table2-ablation.db --run-turned --engine process --workers 2 --out out/table2-ablation

Sets whose searches are not all done in the store (a study still running, or a reduced spec
without their mechanisms) are listed as missing, not fitted.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Mapping
from pathlib import Path

from cellgrip.errors import CellgripError, OptionError
from cellgrip.files import write_json, write_text
from cellgrip.formations import KINDS
from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PAPER_TABLE2_SPEEDS_UM_S

SIM_KEYS = ("object_kind", "slm_response_s", "beads_at_object_height", "update_rate_hz",
            "physics.capture_range_scale", "formation_heading_deg")
"""The grid parameters of the ablation studies that change the simulated transports."""

TURNED_HEADINGS = {"G2": 0.0, "G3": 60.0, "G4": 45.0, "G6": 0.0}
"""``formation_heading_deg`` of each formation in the turned sets: G3 and G4 with a bead on the
axis of travel (G3: one trailing, a pair ahead at ±60°; G4: one leading, one trailing), G2 and G6
as in Table I."""

TURNED_STUDY = "table2-ablation-turned"
"""Name of the side study of the turned patterns in the ablation's store."""

TURNED_SPEC = """\
# The turned bead patterns of the Table II ablation: G3 at 60° and G4 at 45° (a bead on the axis of
# travel), for the sets bead+hologram+height and bead+hologram+height+3d; run as a side study of the
# ablation's store (python studies/table2_ablation.py STORE --run-turned), whose main spec
# (studies/specs/table2-ablation.toml) holds their heading-0 twins and G2/G6.
[study]
name = "table2-ablation-turned"
kind = "transport"
description = "Table II's minimum power of G3 turned 60° and G4 turned 45° (bead, computed hologram, beads at the object's height; capture range 1 and 0.92)."
trial_timeout_s = 1200.0

[grid]
formation = ["G3", "G4"]
speed_um_s = [7.0, 8.5, 10.0]
object_kind = ["bead"]
slm_response_s = [0.0]
beads_at_object_height = [true]
update_rate_hz = [15.0]
"physics.capture_range_scale" = [1.0, 0.92]
formation_heading_deg = [60.0, 45.0]

[fixed]
distance_um = 100.0

[[exclude]]
formation = "G3"
formation_heading_deg = 45.0

[[exclude]]
formation = "G4"
formation_heading_deg = 60.0

[bisection]
seeds = 10
required = 9
rel_tol = 0.03
failure_modes = true
"""
"""The side study of the turned patterns (same protocol as the main spec)."""


def _set(name: str, object_kind: str, hologram: str, slm_response_s: float = 0.0, height: bool = False,
         rate_hz: float = 15.0, capture: float = 1.0, headings: Mapping | None = None,
         twin: str | None = None) -> dict:
    s = {"name": name, "object_kind": object_kind, "hologram": hologram, "slm_response_s": slm_response_s,
         "beads_at_object_height": height, "update_rate_hz": rate_hz, "physics.capture_range_scale": capture}
    if headings is not None:
        s["formation_heading_deg"] = dict(headings)
        s["twin"] = twin
    return s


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
    _set("bead+hologram+height+turned", "bead", "computed", height=True, headings=TURNED_HEADINGS,
         twin="bead+hologram+height"),
    _set("bead+hologram+height+3d+turned", "bead", "computed", height=True, capture=0.92, headings=TURNED_HEADINGS,
         twin="bead+hologram+height+3d"),
)
"""The mechanism sets: the simulated mechanisms (:data:`SIM_KEYS`, a set's heading per formation)
and the hologram model; a turned set names its heading-0 ``twin``."""


def simulation_key(values, kind: str | None = None) -> tuple:
    """The values of :data:`SIM_KEYS` of a grid point, or of a set for the formation ``kind``
    (a set's ``formation_heading_deg`` is per formation; a parameter not given has its
    :class:`TransportSpec` or :class:`PhysicalParams` default)."""
    from cellgrip.physics import PhysicalParams
    from cellgrip.sim.transport import TransportSpec

    defaults = {f.name: f.default for f in dataclasses.fields(TransportSpec) if f.name in SIM_KEYS}
    defaults["physics.capture_range_scale"] = PhysicalParams().capture_range_scale
    heading = values.get("formation_heading_deg", defaults["formation_heading_deg"])
    if isinstance(heading, Mapping):
        heading = heading.get(kind, defaults["formation_heading_deg"])
    return (str(values.get("object_kind", defaults["object_kind"])),
            float(values.get("slm_response_s", defaults["slm_response_s"])),
            bool(values.get("beads_at_object_height", defaults["beads_at_object_height"])),
            float(values.get("update_rate_hz", defaults["update_rate_hz"])),
            float(values.get("physics.capture_range_scale", defaults["physics.capture_range_scale"])),
            float(heading))


def headings_of(mech: Mapping) -> dict:
    """``formation_heading_deg`` of a set per formation (0 for every formation of a set without)."""
    return {k: simulation_key(mech, k)[SIM_KEYS.index("formation_heading_deg")] for k in KINDS}


def stored_searches(store_path) -> tuple:
    """``(spec, {simulation key: {(kind, speed): PointResult}})`` of the store's bisection study
    and, if the store holds it, the side study of the turned patterns (:data:`TURNED_STUDY`),
    which must have the same protocol."""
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
        side = store.con.execute("SELECT id, spec_text FROM studies WHERE name = ? AND current = 0 ORDER BY id LIMIT 1",
                                 (TURNED_STUDY,)).fetchone()
        if side is not None and side["id"] != row["id"]:
            turned = parse_spec(side["spec_text"], source=f"{store_path} ({TURNED_STUDY})", check=False)
            if turned.bisection != spec.bisection or turned.fixed != spec.fixed:
                raise OptionError(f"store {store_path}: its study {TURNED_STUDY!r} has another protocol "
                                  f"([bisection] or [fixed]) than {spec.name!r}")
            found += points(turned, store, side["id"])
    groups: dict[tuple, dict] = {}
    for p in found:
        groups.setdefault(simulation_key(p.point), {})[(p.point["formation"], float(p.point["speed_um_s"]))] = p
    return spec, groups


def run_turned(store_path, engine: str = "serial", workers: int | None = None, progress: bool = False,
               echo=print):
    """Run (or resume) the side study of the turned patterns (:data:`TURNED_SPEC`) in the store;
    its trials shared with other studies of the store are reused. Returns the run's summary."""
    from studies.harness import parse_spec, run_study

    return run_study(parse_spec(TURNED_SPEC, source=TURNED_STUDY), store_path, engine=engine, workers=workers,
                     progress=progress, echo=echo, side=True)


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
        found = {}
        for kind in KINDS:  # each formation from the searches of its own heading
            found.update({key: p for key, p in groups.get(simulation_key(mech, kind), {}).items() if key[0] == kind})
        if not found:
            missing[mech["name"]] = "not in the study's grid"
            continue
        turned = {k: h for k, h in headings_of(mech).items() if h}
        absent = [k for k in turned if not any(kind == k for kind, _ in found)]
        if absent:
            missing[mech["name"]] = (", ".join(f"{k} at {turned[k]:g}°" for k in absent) + " not in the store "
                                     f"(run its side study {TURNED_STUDY!r}: --run-turned)")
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
        transport = {k: v for k, v in zip(SIM_KEYS, simulation_key(mech, kinds[0]))
                     if not k.startswith("physics.") and k != "formation_heading_deg"}
        protocol = {"seeds": len(b.seeds), "required": b.required, "distance_um": float(first.get("distance_um", 100.0)),
                    "rel_tol": b.rel_tol}
        res = tabulate(found, kinds, speeds, params, transport, protocol)
        if turned:
            res["protocol"]["formation_heading_deg"] = {k: headings_of(mech)[k] for k in kinds}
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
    order = [" < ".join(sorted(kinds, key=lambda k: mp[k][i])) for i in range(len(speeds))]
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
        "order": order,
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


def format_turned(turned: list, results: dict) -> str:
    """Each turned set beside its heading-0 twin (markdown): the formations ordered by power at
    every speed, at how many speeds G2 < G3 < G4 < G6 holds, and ``P(10)/P(7)``."""
    lines = ["| mechanism set | G3 / G4 heading | formations by power at 7 / 8.5 / 10 µm/s | ordering held (speeds) | "
             "P(10)/P(7) G2 / G3 / G4 / G6 |", "|---|---|---|---|---|"]

    def row(name: str, r: dict) -> str:
        s, h = r["summary"], headings_of(r["mechanisms"])
        speeds = " / ".join(f"{v:g}" for v in r["result"]["speeds_um_s"])
        law = " / ".join(f"{s['p10_over_p7'][k]:.2f}" for k in s["p10_over_p7"])
        order = " ; ".join(s["order"]) if speeds == "7 / 8.5 / 10" else f"{speeds} µm/s: " + " ; ".join(s["order"])
        return (f"| {name} | {h['G3']:g}° / {h['G4']:g}° | {order} | {s['ordering_speeds']}/{s['speeds']} | {law} |")

    for name, r in turned:
        twin = r["mechanisms"]["twin"]
        if twin in results:
            lines.append(row(twin, results[twin]))
        lines.append(row(name, r))
    return "\n".join(lines)


def format_table(results: dict, missing: dict | None = None) -> str:
    """The ablation table (markdown), each set's Table II beside the paper and the sets not fitted."""
    lines = ["| mechanism set | ordering held (speeds) | within 2× | geometric-mean factor | "
             "P(10)/P(7) G2 / G3 / G4 / G6 | fitted constants |", "|---|---|---|---|---|---|"]
    lines += [format_row(name, r["summary"]) for name, r in results.items()]
    lines.append("")
    turned = [(name, r) for name, r in results.items() if r["mechanisms"].get("twin")]
    if turned:
        lines.append(format_turned(turned, results))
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
    ap.add_argument("--run-turned", action="store_true",
                    help=f"first run (or resume) the side study {TURNED_STUDY!r} of the turned patterns in the store")
    ap.add_argument("--engine", choices=("serial", "process", "dask"), default="serial",
                    help="with --run-turned: where its trials run (default serial)")
    ap.add_argument("--workers", type=int, default=None, help="with --run-turned: processes / Dask workers")
    args = ap.parse_args(argv)
    try:
        only = set(args.sets.split(",")) if args.sets else None
        if args.run_turned:
            if not args.store.exists():
                raise OptionError(f"store {args.store}: no such file (run the ablation spec with `cellgrip study run` first)")
            run_turned(args.store, args.engine, args.workers, progress=sys.stderr.isatty(),
                       echo=lambda line: print(line, file=sys.stderr))
        results, missing = analyse(args.store, only)
        text = save(args.out, results, missing)
    except CellgripError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
