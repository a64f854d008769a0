"""The study harness: declared studies over planner × controller × formation × scenario × seed.

A study is a TOML file (:mod:`.spec`); its trials (:mod:`.keys`, :mod:`.params`,
:mod:`.trials`) run on an engine (:mod:`.engines`: serial, process, dask) driven by one loop
(:mod:`.runner`) and land in a resumable SQLite store (:mod:`.store`); :mod:`.report` turns a
store into tables with intervals and plots, :mod:`.export` into CSV and OMPL benchmark logs.
Table II's minimum-power search is a study too (:mod:`.bisection`).

Python API::

    from studies.harness import load_spec, run_study, Store, Trial, run_trials, load
    run_study("studies/specs/planner-comparison.toml", "out/planners.db", engine="process")
    df = load("out/planners.db")            # pandas DataFrame: parameters, status, results

    with Store("out/select.db") as store:   # tools built on the harness: run only what is missing
        sid, _ = store.register(spec)
        rows = run_trials(store, sid, [Trial("transport", {...}), ...])
"""

from __future__ import annotations

from .keys import KINDS, Trial, trial_key
from .runner import RunSummary, run, run_study, run_trials
from .spec import StudySpec, load_spec, parse_spec
from .store import Store


def load(store_path, study: int | str | None = None):
    """A store's trials as a pandas DataFrame (see :func:`studies.harness.export.dataframe`)."""
    from .export import dataframe

    return dataframe(store_path, study)


__all__ = ["KINDS", "RunSummary", "Store", "StudySpec", "Trial", "load", "load_spec", "parse_spec", "run", "run_study",
           "run_trials", "trial_key"]
