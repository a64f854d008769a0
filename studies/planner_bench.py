"""Planner benchmark: every registered planner on scenario × formation problems, in OMPL's log format.

:func:`run_benchmark` runs, as a study of the harness (:mod:`studies.harness`), each planner
``runs`` times on each problem (randomised planners, those whose declared settings have a
``seed`` — the OMPL ones —, with seeds ``seed, seed + 1, …``
and the time limit of the configuration; A* and the trajectory optimiser are deterministic, keep
their own time limits and are repeated for their timing), checks every returned plan with
:func:`cellgrip.planning.validate_plan`, and returns a :class:`BenchResult` of plain records.

A :class:`BenchResult` prints a summary table (median planning time, median Eq. 6 cost, success
rate per planner and problem), draws a plot, and writes an OMPL benchmark log that OMPL's
``ompl_benchmark_statistics -d out.db out.log`` turns into a Planner Arena database. Each run
carries ``time REAL`` (planning wall time, s), ``cpu_time REAL`` (process CPU time of the
call, s; on a shared machine the wall time includes waiting for a core), ``solved BOOLEAN``, ``status ENUM``,
``cost_s REAL``, ``length_um REAL``, ``rotation_rad REAL`` and a few more columns (see
:data:`RUN_PROPERTIES`).

One log holds one OMPL "experiment". :meth:`BenchResult.write_ompl_log` writes all problems
into one experiment whose planner entries are named ``planner@scenario/formation``;
:meth:`BenchResult.write_ompl_logs` writes one log (one experiment) per problem, which Planner
Arena then offers as separate problems.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import socket
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

import planners as planner_registry
from cellgrip.errors import NoPathError, OptionError, SpecError
from cellgrip.files import save_figure, write_text
from cellgrip.formations import KINDS
from cellgrip.options import is_integer, is_number
from studies.harness.export import flat_params
from studies.harness.plan_run import RunRecord
from studies.harness.spec import spec_text
from studies.harness.store import Store

RANDOMISED_OPTIONS = ("seed", "time_limit_s")
"""Options the bench sets on a randomised planner, one whose settings declare ``seed``
(:meth:`cellgrip.registry.Registry.settings`): ``seed + run`` and the bench's time limit.
Deterministic planners keep their own defaults."""

STATUSES = ("solved", *NoPathError.REASONS, "invalid", "error")
"""Values of the ``status`` ENUM column, in order (the log stores the index)."""

RUN_PROPERTIES = (
    ("time", "REAL"),
    ("cpu_time", "REAL"),
    ("solved", "BOOLEAN"),
    ("status", "ENUM"),
    ("cost_s", "REAL"),
    ("length_um", "REAL"),
    ("rotation_rad", "REAL"),
    ("waypoints", "INTEGER"),
    ("min_gap_um", "REAL"),
    ("seed", "INTEGER"),
    ("iterations", "INTEGER"),
    ("samples", "INTEGER"),
    ("expansions", "INTEGER"),
)
"""Columns of every run in the OMPL log (name, SQL type)."""


@dataclass(frozen=True)
class BenchConfig:
    """What to benchmark.

    Parameters
    ----------
    scenarios
        Scenario names (shipped) or TOML paths.
    formations
        Formation kinds (``"G2"`` …).
    planners
        Registry names; empty means every registered planner.
    runs
        Runs per planner and problem, ≥ 1.
    time_limit_s
        ``time_limit_s`` given to the randomised planners (see :data:`RANDOMISED_OPTIONS`), s (> 0).
    seed
        Seed of run 0; run ``r`` uses ``seed + r`` (≥ 0).
    clearance_um
        Clearance of every problem, µm (≥ 0).
    planner_options
        Extra options per planner name (``{"trajopt": {"samples": 4}}``).
    warmup
        Unrecorded runs of each planner before its first recorded one (imports, numba
        compilation and CasADi plugin loading then stay out of the timings), ≥ 0.
    """

    scenarios: tuple[str, ...]
    formations: tuple[str, ...]
    planners: tuple[str, ...] = ()
    runs: int = 20
    time_limit_s: float = 1.0
    seed: int = 0
    clearance_um: float = 0.5
    planner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    warmup: int = 1

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise OptionError("scenarios: give at least one scenario")
        if not self.formations:
            raise OptionError("formations: give at least one formation")
        for f in self.formations:
            if f not in KINDS:
                raise OptionError(f"formations: {f!r} is not one of {', '.join(KINDS)}")
        if not is_integer(self.runs) or self.runs < 1:
            raise OptionError(f"runs must be an integer >= 1; got {self.runs!r}")
        if not (is_number(self.time_limit_s) and self.time_limit_s > 0):
            raise OptionError(f"time_limit_s must be a number > 0 s; got {self.time_limit_s!r}")
        if not is_integer(self.warmup) or self.warmup < 0:
            raise OptionError(f"warmup must be an integer >= 0; got {self.warmup!r}")
        if not is_integer(self.seed) or self.seed < 0:
            raise OptionError(f"seed must be an integer >= 0; got {self.seed!r}")
        known = planner_registry.available()
        for p in (*self.planners, *self.planner_options):
            if p not in known:
                raise OptionError(f"unknown planner {p!r}; available: {', '.join(known)}")
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "formations", tuple(self.formations))
        object.__setattr__(self, "planners", tuple(self.planners) or tuple(known))
        object.__setattr__(self, "planner_options", {k: dict(v) for k, v in self.planner_options.items()})

    def options_for(self, planner: str, run: int) -> dict:
        """Planner options of one run."""
        opts: dict[str, Any] = {}
        declared = planner_registry.REGISTRY.settings(planner).names()
        if "seed" in declared:
            own = {"seed": self.seed + run, "time_limit_s": float(self.time_limit_s)}
            opts = {k: v for k, v in own.items() if k in declared}
        opts.update(self.planner_options.get(planner, {}))
        return opts


def run_benchmark(config: BenchConfig, progress: bool = True, store=None) -> "BenchResult":
    """Run the benchmark of ``config`` as a study of the harness (:func:`run_as_study`).

    Every run is one ``plan`` trial (:func:`studies.harness.plan_run.run_plan_once`); each planner's first call in the process is
    an unrecorded warm-up (``config.warmup`` > 0; the harness warms once). ``store``: keep the
    trials in this study store (a rerun resumes), else a temporary one. A progress bar when
    ``progress`` and stderr is a terminal.
    """
    return run_as_study(config, progress=progress, store=store)


@dataclass
class SummaryRow:
    """Per planner and problem: runs, success rate, medians over solved runs."""

    problem: str
    planner: str
    runs: int
    success_rate: float
    median_time_s: float
    median_cpu_s: float
    median_cost_s: float
    median_length_um: float
    min_cost_s: float


class BenchResult:
    """The records of one benchmark and what can be made of them."""

    def __init__(self, config: BenchConfig, records: list[RunRecord], started: datetime | None = None, total_s: float = 0.0):
        self.config = config
        self.records = list(records)
        self.started = started or datetime.now()
        self.total_s = float(total_s)

    # -- views ----------------------------------------------------------------------------------
    def problems(self) -> list[str]:
        """``scenario/formation`` labels in run order."""
        return list(dict.fromkeys(r.problem for r in self.records))

    def planners(self) -> list[str]:
        return list(dict.fromkeys(r.planner for r in self.records))

    def select(self, problem: str | None = None, planner: str | None = None) -> list[RunRecord]:
        return [r for r in self.records if (problem is None or r.problem == problem) and (planner is None or r.planner == planner)]

    def summary(self) -> list[SummaryRow]:
        """One row per (problem, planner); time median over all runs, costs over solved ones."""
        rows = []
        for prob in self.problems():
            for pl in self.planners():
                rs = self.select(prob, pl)
                if not rs:
                    continue
                ok = [r for r in rs if r.solved]
                costs = np.array([r.cost_s for r in ok]) if ok else np.array([np.nan])
                rows.append(SummaryRow(
                    problem=prob, planner=pl, runs=len(rs), success_rate=len(ok) / len(rs),
                    median_time_s=float(np.median([r.time_s for r in rs])),
                    median_cpu_s=float(np.median([r.cpu_s for r in rs])),
                    median_cost_s=float(np.median(costs)) if ok else float("nan"),
                    median_length_um=float(np.median([r.length_um for r in ok])) if ok else float("nan"),
                    min_cost_s=float(np.min(costs)) if ok else float("nan"),
                ))
        return rows

    def summary_table(self) -> str:
        """The summary as an aligned text table."""
        head = ("problem", "planner", "runs", "success", "median time", "median CPU", "median cost", "best cost", "median length")
        lines = []
        for r in self.summary():
            lines.append((r.problem, r.planner, str(r.runs), f"{100 * r.success_rate:.0f} %",
                          f"{1e3 * r.median_time_s:.1f} ms", f"{1e3 * r.median_cpu_s:.1f} ms", _fmt(r.median_cost_s, " s"), _fmt(r.min_cost_s, " s"),
                          _fmt(r.median_length_um, " µm")))
        widths = [max(len(h), *(len(l[i]) for l in lines)) if lines else len(h) for i, h in enumerate(head)]
        out = ["  ".join(h.ljust(w) if i < 2 else h.rjust(w) for i, (h, w) in enumerate(zip(head, widths)))]
        out.append("  ".join("-" * w for w in widths))
        for l in lines:
            out.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(l, widths))))
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        return {
            "config": {**dataclasses.asdict(self.config), "planner_options": dict(self.config.planner_options)},
            "started": self.started.isoformat(timespec="seconds"),
            "total_s": self.total_s,
            "records": [r.to_dict() for r in self.records],
            "summary": [dataclasses.asdict(r) for r in self.summary()],
        }

    # -- OMPL benchmark log -------------------------------------------------------------------
    def ompl_log_text(self, problems: Iterable[str] | None = None, experiment: str | None = None) -> str:
        """OMPL benchmark log text of one experiment holding ``problems`` (default: all)."""
        probs = list(problems) if problems is not None else self.problems()
        single = len(probs) == 1
        # OMPL's parser keeps only the last word of the experiment name
        name = (experiment or "cellgrip-planners").replace(" ", "-")
        ompl_version, own_version = _version("ompl"), _version("cellgrip")
        cfg = self.config
        lines = [
            f"cellgrip version {own_version}",
            f"Experiment {name}",
            "4 experiment properties",
            f"scenarios VARCHAR(512) = {','.join(sorted({p.split('/')[0] for p in probs}))}",
            f"formations VARCHAR(64) = {','.join(sorted({p.split('/')[1] for p in probs}))}",
            f"clearance_um REAL = {cfg.clearance_um!r}",
            f"ompl_version VARCHAR(32) = {ompl_version}",
            f"Running on {socket.gethostname() or 'localhost'}",
            f"Starting at {self.started.strftime('%Y-%m-%d %H:%M:%S')}",
            "<<<|",
            f"cellgrip planner benchmark: problems {', '.join(probs)}; randomised planners get time_limit_s = {cfg.time_limit_s:g} "
            f"and seed = {cfg.seed} + run; every plan is checked with cellgrip.planning.validate_plan; cost_s is Eq. 6.",
            "|>>>",
            "<<<|",
            f"{platform.processor() or platform.machine()} ({platform.system()} {platform.release()}, Python {platform.python_version()})",
            "|>>>",
            f"{cfg.seed} is the random seed",
            f"{cfg.time_limit_s!r} seconds per run",
            "0 MB per run",
            f"{cfg.runs} runs per planner",
            f"{self.total_s!r} seconds spent to collect the data",
            "1 enum type",
            "status|" + "|".join(s.replace("_", " ") for s in STATUSES),
        ]
        entries = [(prob, pl) for prob in probs for pl in self.planners() if self.select(prob, pl)]
        lines.append(f"{len(entries)} planners")
        for prob, pl in entries:
            rs = self.select(prob, pl)
            scen, form = prob.split("/")
            lines.append(pl if single else f"{pl}@{prob}")
            opts = {k: v for k, v in cfg.options_for(pl, 0).items() if k != "seed"}
            common = [f"scenario = {scen}", f"formation = {form}", f"planner = {pl}"] + [f"{k} = {v}" for k, v in sorted(opts.items())]
            lines.append(f"{len(common)} common properties")
            lines.extend(common)
            lines.append(f"{len(RUN_PROPERTIES)} properties for each run")
            lines.extend(f"{n} {t}" for n, t in RUN_PROPERTIES)
            lines.append(f"{len(rs)} runs")
            for r in rs:
                vals = [
                    _num(r.time_s), _num(r.cpu_s), "1" if r.solved else "0", str(STATUSES.index(r.status)), _num(r.cost_s),
                    _num(r.length_um), _num(r.rotation_rad), str(r.waypoints), _num(r.min_gap_um), str(r.seed),
                    str(r.iterations), str(r.samples), str(r.expansions),
                ]
                lines.append("; ".join(vals) + "; ")
            lines.append(".")
        return "\n".join(lines) + "\n"

    def write_ompl_log(self, path: str | Path) -> Path:
        """Write one log with every problem (one experiment); returns the path."""
        return write_text(path, self.ompl_log_text())

    def write_ompl_logs(self, folder: str | Path) -> list[Path]:
        """Write one log per problem (``scenario-formation.log``, one experiment each)."""
        folder = Path(folder)
        out = []
        for prob in self.problems():
            scen, form = prob.split("/")
            out.append(write_text(folder / f"{scen}-{form}.log", self.ompl_log_text([prob], experiment=f"{scen}-{form}")))
        return out

    # -- plot ----------------------------------------------------------------------------------
    def plot(self, path: str | Path) -> Path:
        """Per problem: Eq. 6 cost of solved runs and planning time of all runs, per planner."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        probs, pls = self.problems(), self.planners()
        fig, axes = plt.subplots(len(probs), 2, figsize=(10, 2.6 * len(probs) + 0.6), squeeze=False, constrained_layout=True)
        for row, prob in enumerate(probs):
            ax_c, ax_t = axes[row]
            costs = [[r.cost_s for r in self.select(prob, pl) if r.solved] for pl in pls]
            times = [[1e3 * r.time_s for r in self.select(prob, pl)] for pl in pls]
            pos = np.arange(len(pls))
            labels = []
            for i, c in enumerate(costs):
                if c:
                    ax_c.boxplot([c], positions=[i], widths=0.6, showfliers=True)
                rate = len(c) / max(1, len(self.select(prob, pls[i])))
                labels.append(f"{pls[i]}\n{100 * rate:.0f}% solved")
            for i, t in enumerate(times):
                ax_t.boxplot([t], positions=[i], widths=0.6, showfliers=True)
            for ax in (ax_c, ax_t):
                ax.set_xticks(pos)
                ax.set_xticklabels(labels if ax is ax_c else pls, fontsize=8)
                ax.set_xlim(-0.6, len(pls) - 0.4)
            ax_c.set_ylabel(f"{prob}\nEq. 6 cost (s)")
            ax_t.set_ylabel("planning time (ms)")
            ax_t.set_yscale("log")
        axes[0, 0].set_title("Eq. 6 cost of solved runs")
        axes[0, 1].set_title("planning wall time, all runs")
        save_figure(fig, path, dpi=120)
        plt.close(fig)
        return Path(path)


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:  # pragma: no cover - both are installed with the toolkit
        return "0"


def _fmt(v: float, unit: str) -> str:
    return "—" if not math.isfinite(v) else f"{v:.2f}{unit}"


def _num(v: float) -> str:
    return "nan" if not math.isfinite(v) else repr(float(v))


# -- the bench as a study of the harness --------------------------------------------------------
def bench_spec_text(config) -> str:
    """The plan study of a :class:`BenchConfig` (grid in the bench's loop order)."""
    options = {name: dict(opts) for name, opts in config.planner_options.items() if opts}
    data: dict[str, Any] = {
        "study": {"name": "bench-planners", "kind": "plan",
                  "description": "cellgrip bench planners: every planner on scenario x formation problems"},
        "grid": {"scenario": list(config.scenarios), "formation": list(config.formations),
                 "planner": list(config.planners), "seed": {"start": int(config.seed), "count": int(config.runs)}},
        "fixed": {"time_limit_s": float(config.time_limit_s), "clearance_um": float(config.clearance_um)},
    }
    if options:
        data["options"] = {"planner": options}
    return spec_text(data)


def run_as_study(config: BenchConfig, progress: bool = True, store: str | Path | None = None, engine: str = "serial",
                 workers: int | None = None):
    """Run a planner bench as a study of the harness; its :class:`BenchResult`."""
    from cellgrip.scenario import load_scenario

    from studies.harness.presets import _store_path
    from studies.harness.runner import run_study
    from studies.harness.spec import parse_spec

    spec = parse_spec(bench_spec_text(config), source="bench planners")
    with _store_path(store) as path:
        run_study(spec, path, engine=engine, workers=workers, progress=progress)
        with Store(path) as st:
            result = result_from_store(st)
    labels = {name: load_scenario(name).name or name for name in config.scenarios}
    result.records = [dataclasses.replace(r, scenario=labels.get(r.scenario, r.scenario)) for r in result.records]
    result.config = config
    return result


def result_from_store(store, study: int | None = None) -> "BenchResult":
    """The plan trials of a study in a :class:`~studies.harness.store.Store` as a :class:`BenchResult`.

    A grid parameter besides planner, formation, scenario and seed (an option sweep, a
    clearance) is written into the planner's name: ``astar[headings=16]``.
    """
    row = store.study(study)
    rows = [r for r in store.rows(row["id"]) if r["kind"] == "plan" and r["status"] == "done"]
    if not rows:
        raise SpecError(f"{store.path}: no finished plan trials to export")
    core = {"planner", "formation", "scenario", "seed", "time_limit_s", "clearance_um"}
    flat = [flat_params(r["params"]) for r in rows]
    by_planner = defaultdict(list)
    for f in flat:
        by_planner[f["planner"]].append(f)
    varying = {pl: sorted(k for k in set().union(*fs) - core if len({repr(f.get(k)) for f in fs}) > 1)
               for pl, fs in by_planner.items()}
    seeds_of: dict[tuple, list[int]] = defaultdict(list)
    recs = []
    fields = set(RunRecord.__dataclass_fields__)
    for r, f in zip(rows, flat):
        extra = varying[f["planner"]]
        label = f["planner"] + (f"[{','.join(f'{k.split(chr(46))[-1]}={f.get(k)}' for k in extra)}]" if extra else "")
        seeds_of[(f["scenario"], f["formation"], label)].append(int(f.get("seed", 0)))
        res = {k: v for k, v in r["result"].items() if k in fields}
        for k in ("cost_s", "length_um", "rotation_rad", "min_gap_um"):
            res[k] = float("nan") if res.get(k) is None else res[k]
        recs.append((f, label, res))
    records_out = []
    for f, label, res in recs:
        seeds = sorted(seeds_of[(f["scenario"], f["formation"], label)])
        seed = int(f.get("seed", 0))
        records_out.append(RunRecord(scenario=f["scenario"], formation=f["formation"], planner=label,
                                     run=seeds.index(seed), seed=seed, **res))
    opts = defaultdict(dict)
    for f in flat:
        for k, v in f.items():
            if k.startswith("planner_options.") and k not in varying[f["planner"]]:
                opts[f["planner"]][k.split(".", 1)[1]] = v
    first = flat[0]
    config = BenchConfig(
        scenarios=tuple(dict.fromkeys(f["scenario"] for f in flat)),
        formations=tuple(dict.fromkeys(f["formation"] for f in flat)),
        planners=tuple(dict.fromkeys(f["planner"] for f in flat)),
        runs=max(len(v) for v in seeds_of.values()), time_limit_s=float(first.get("time_limit_s", 1.0)),
        seed=min(int(f.get("seed", 0)) for f in flat), clearance_um=float(first.get("clearance_um", 0.5)),
        planner_options=dict(opts), warmup=1)
    started = datetime.fromisoformat(row["created"]).astimezone().replace(tzinfo=None)
    return BenchResult(config, records_out, started, sum(r["wall_s"] or 0.0 for r in rows))


def write_ompl_log(store_path: str | Path, out: str | Path, study: int | None = None) -> Path:
    """Write the OMPL benchmark log of a store's plan trials (one experiment)."""
    with Store(store_path) as store:
        return result_from_store(store, study).write_ompl_log(out)


__all__ = ["BenchConfig", "BenchResult", "RUN_PROPERTIES", "RunRecord", "STATUSES", "bench_spec_text", "result_from_store",
           "run_as_study", "run_benchmark", "write_ompl_log"]
