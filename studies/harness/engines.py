"""Where trials run: ``serial`` (this process), ``process`` (local cores), ``dask`` (a cluster).

An engine has ``slots`` (trials it runs at once), ``submit(kind, params, context) -> handle``,
``wait(handles, timeout_s) -> done handles``, ``outcome(handle)`` (the dict of
:func:`studies.harness.trials.execute`, or :class:`WorkerLost` when the process running it
died; the engine recovers from that itself), ``drop(handle)``, ``restart()`` (new workers,
after a trial hung past its timeout) and ``close()``. :func:`studies.harness.runner.run` is the
one loop that claims trials from the store, feeds an engine and commits each result as it
completes.

Every worker runs one numeric thread (:data:`studies.harness.trials.THREAD_ENV` is set before
it imports numpy; in a worker of a cluster started elsewhere, numpy may be loaded already, and
the plugin of :class:`DaskEngine` limits its thread pools instead); numba kernels are compiled once per checkout (``cache=True``) and loaded
once per worker.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing as mp
import os
from typing import Any, Mapping

from cellgrip.errors import OptionError

from .trials import execute, limit_threads

ENGINES = ("serial", "process", "dask")


class WorkerLost(Exception):
    """The worker running a trial died (killed, out of memory, a crash in compiled code)."""


class SerialEngine:
    """Trials one after the other in this process (timeouts by ``SIGALRM``)."""

    name = "serial"
    slots = 1

    def submit(self, kind: str, params: Mapping[str, Any], context: Mapping[str, Any]):
        fut: cf.Future = cf.Future()
        fut.set_result(execute(kind, params, context))
        return fut

    def wait(self, handles, timeout_s: float):
        return list(handles)

    def outcome(self, handle) -> dict:
        return handle.result()

    def drop(self, handle) -> None:
        pass

    def restart(self) -> None:
        pass

    def close(self) -> None:
        pass


def _init_worker() -> None:
    limit_threads()  # (spawned: numpy loaded after THREAD_ENV was inherited, one thread already)


class ProcessEngine:
    """A pool of ``workers`` local processes (``spawn``: nothing of the coordinator is shared)."""

    name = "process"

    def __init__(self, workers: int):
        if workers < 1:
            raise OptionError(f"--workers must be an integer >= 1; got {workers!r}")
        self.slots = int(workers)
        limit_threads()  # inherited by the spawned workers before they import numpy
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(self.slots, mp_context=mp.get_context("spawn"), initializer=_init_worker)

    def submit(self, kind, params, context):
        try:
            fut = self._pool.submit(execute, kind, params, context)
        except cf.process.BrokenProcessPool:
            self.restart()
            fut = self._pool.submit(execute, kind, params, context)
        fut.cellgrip_pool = self._pool  # the pool it runs in (see outcome)
        return fut

    def wait(self, handles, timeout_s: float):
        done, _ = cf.wait(list(handles), timeout=timeout_s, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def outcome(self, handle) -> dict:
        """The trial's result; :class:`WorkerLost` when a process of its pool died.

        A dead process breaks its whole pool: every trial in flight there is lost. The first of
        them replaces the pool; the others find it replaced already and leave the new pool
        (and the trials the runner has given it since) alone.
        """
        try:
            return handle.result()
        except cf.process.BrokenProcessPool as exc:
            if getattr(handle, "cellgrip_pool", None) is self._pool:
                self.restart()
            raise WorkerLost(f"worker process died ({exc.__class__.__name__})") from None

    def drop(self, handle) -> None:
        handle.cancel()

    def restart(self) -> None:
        """A new pool (after a worker died or a trial hung past its timeout)."""
        old = self._pool
        for p in list(getattr(old, "_processes", {}).values()):
            try:
                p.kill()
            except OSError:
                pass
        old.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()

    def close(self) -> None:
        """Stop the pool; a trial still running (after Ctrl-C) is killed, not waited for."""
        for p in list(getattr(self._pool, "_processes", {}).values()):
            if p.is_alive():
                p.kill()
        self._pool.shutdown(wait=False, cancel_futures=True)


def _thread_limit_plugin():
    """A Dask worker plugin setting one numeric thread in every worker of a cluster (the
    environment for what the worker loads later, ``threadpoolctl`` for a numpy it has loaded)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class ThreadLimit(WorkerPlugin):
        name = "cellgrip-thread-limit"

        def setup(self, worker) -> None:
            limit_threads(loaded=True)

    return ThreadLimit()


class DaskEngine:
    """A ``dask.distributed`` cluster: a :class:`~distributed.LocalCluster` of ``workers``
    single-threaded processes, or the cluster at ``scheduler`` (``tcp://HOST:PORT``)."""

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        import dask
        from distributed import Client, LocalCluster

        limit_threads()
        self._cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="30s")
        else:
            n = int(workers or os.cpu_count() or 1)
            if n < 1:
                raise OptionError(f"--workers must be an integer >= 1; got {workers!r}")
            env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
            from .trials import THREAD_ENV

            with dask.config.set({"distributed.nanny.pre-spawn-environ": {**env, **THREAD_ENV},
                                  "distributed.worker.profile.enabled": False}):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self._cluster)
        try:
            self.client.register_plugin(_thread_limit_plugin())
        except Exception:  # noqa: BLE001 - a cluster refusing plugins: the environment variables still apply
            pass
        self.slots = max(1, sum(self.client.nthreads().values()))

    def submit(self, kind, params, context):
        return self.client.submit(execute, kind, params, context, pure=False)

    def wait(self, handles, timeout_s: float):
        from distributed import wait

        try:
            done, _ = wait(list(handles), timeout=timeout_s, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        return list(done)

    def outcome(self, handle) -> dict:
        try:
            return handle.result()
        except Exception as exc:  # KilledWorker, CommClosedError, ...
            raise WorkerLost(f"dask worker lost ({type(exc).__name__}: {exc})".splitlines()[0]) from None

    def drop(self, handle) -> None:
        handle.cancel()

    def restart(self) -> None:
        pass

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_engine(name: str, workers: int | None = None, scheduler: str | None = None):
    """An engine by name (:data:`ENGINES`)."""
    if name == "serial":
        if scheduler:
            raise OptionError("--scheduler is for --engine dask")
        return SerialEngine()
    if name == "process":
        if scheduler:
            raise OptionError("--scheduler is for --engine dask")
        return ProcessEngine(int(workers or os.cpu_count() or 1))
    if name == "dask":
        return DaskEngine(workers, scheduler)
    raise OptionError(f"--engine must be one of {', '.join(ENGINES)}; got {name!r}")


__all__ = ["DaskEngine", "ENGINES", "ProcessEngine", "SerialEngine", "WorkerLost", "make_engine"]
