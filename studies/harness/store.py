"""The study store: one SQLite file (WAL mode) holding studies, trials and their results.

Schema::

    studies(id, name, kind, spec_text, spec_hash, code_version, created, updated, current)
    trials(key PRIMARY KEY, kind, params JSON, status pending|running|done|failed, attempts,
           worker, host, pid, lease_until, started, finished, wall_s, error, code_version)
    study_trials(study_id, key, seq)            -- which trials a study holds, in grid order
    results_plan / results_episode / results_transport(key PRIMARY KEY, one column per result
           field, flat: ``maneuvers.rotate``; added when a field first appears)

A trial's key is the hash of its parameters (:mod:`studies.harness.keys`), so a trial belongs
to every study that asks for it and runs once per store. Every change is one short
transaction (``BEGIN IMMEDIATE``):

* :meth:`Store.claim` moves pending trials to ``running`` for one worker (``host:pid:token``)
  with a lease, in the same transaction that selects them, so two runners never take the same
  trial;
* :meth:`Store.finish` writes the result row and ``done``/``failed`` in one transaction, only if
  the trial is still running for that worker: a killed process leaves either the whole row or
  nothing, never a duplicate;
* :meth:`Store.reset_stale` puts back to pending the trials of a dead runner (same host: its
  pid is gone; any host: its lease, renewed by :meth:`Store.heartbeat`, has expired).

Per-trial time series (episode studies with ``save_logs``) go beside the database:
``STORE.logs/KEY.json``.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import sqlite3
import time
import uuid
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

from cellgrip.errors import SpecError

from .keys import KINDS, Trial, canonical_json

STATUSES = ("pending", "running", "done", "failed")
LEASE_S = 120.0
"""How long a claim stays valid without a heartbeat, s (runners renew it every ~10 s)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta(name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS studies(
    id INTEGER PRIMARY KEY AUTOINCREMENT, name TEXT NOT NULL, kind TEXT NOT NULL,
    spec_text TEXT NOT NULL, spec_hash TEXT NOT NULL, code_version TEXT NOT NULL,
    created TEXT NOT NULL, updated TEXT NOT NULL, current INTEGER NOT NULL DEFAULT 1);
CREATE TABLE IF NOT EXISTS trials(
    key TEXT PRIMARY KEY, kind TEXT NOT NULL, params TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'pending' CHECK (status IN ('pending', 'running', 'done', 'failed')),
    attempts INTEGER NOT NULL DEFAULT 0, worker TEXT, host TEXT, pid INTEGER, lease_until REAL,
    started TEXT, finished TEXT, wall_s REAL, error TEXT, code_version TEXT);
CREATE INDEX IF NOT EXISTS trials_status ON trials(status);
CREATE TABLE IF NOT EXISTS study_trials(
    study_id INTEGER NOT NULL REFERENCES studies(id), key TEXT NOT NULL REFERENCES trials(key),
    seq INTEGER NOT NULL, PRIMARY KEY (study_id, key));
"""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def code_version() -> str:
    """cellgrip's version and, in a git checkout, the commit (``+dirty`` with local changes)."""
    import subprocess

    import cellgrip

    root = Path(cellgrip.__file__).resolve().parent.parent
    version = cellgrip.__version__
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=5)
        if head.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            version += f"+g{head.stdout.strip()}" + (".dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return version


def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sql_type(v: Any) -> str:
    if isinstance(v, bool):
        return "BOOLEAN"
    if isinstance(v, int):
        return "INTEGER"
    if isinstance(v, float):
        return "REAL"
    return "TEXT"


def _q(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _insert_study(c: sqlite3.Connection, name: str, kind: str, spec_text: str, spec_hash: str, version: str,
                  current: bool) -> int:
    """Insert a studies row (created and updated now); its id."""
    return int(c.execute(
        "INSERT INTO studies(name, kind, spec_text, spec_hash, code_version, created, updated, current) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (name, kind, spec_text, spec_hash, version, _now(), _now(), int(current))).lastrowid)


def _use_wal(con: sqlite3.Connection, timeout_s: float = 60.0) -> None:
    """Put the database in WAL mode (a setting kept in the file).

    The switch needs the file to itself for a moment and SQLite does not wait for that: when
    runners open a new store at once, all but one see "database is locked". They retry until it
    is switched (on a WAL database the pragma changes nothing and takes no lock).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            con.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class Store:
    """A study store (created if missing).

    Parameters
    ----------
    path
        The SQLite file.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.con = sqlite3.connect(str(self.path), timeout=60.0, isolation_level=None, check_same_thread=False)
        self.con.row_factory = sqlite3.Row
        _use_wal(self.con)
        self.con.execute("PRAGMA synchronous=NORMAL")
        self.con.execute("PRAGMA busy_timeout=60000")
        with self.write() as c:
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    c.execute(statement)
            c.execute("INSERT OR IGNORE INTO meta VALUES ('schema', '1')")
        self._columns: dict[str, dict[str, str]] = {}

    def close(self) -> None:
        self.con.close()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def logs_dir(self) -> Path:
        """Folder of the per-trial time series, ``STORE.logs``."""
        return self.path.with_name(self.path.name + ".logs")

    @contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (``BEGIN IMMEDIATE``: taken before any read, so read-then-write
        decisions cannot race another process)."""
        self.con.execute("BEGIN IMMEDIATE")
        try:
            yield self.con
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        self.con.execute("COMMIT")

    # -- studies --------------------------------------------------------------------------------
    def current_study(self) -> sqlite3.Row | None:
        """The study the store's reports read (the last one started)."""
        return self.con.execute("SELECT * FROM studies WHERE current = 1 ORDER BY id DESC LIMIT 1").fetchone()

    def study(self, study_id: int | None = None) -> sqlite3.Row:
        """A study by id (default: the current one); :class:`SpecError` if the store holds none."""
        row = self.current_study() if study_id is None else self.con.execute(
            "SELECT * FROM studies WHERE id = ?", (study_id,)).fetchone()
        if row is None:
            raise SpecError(f"{self.path}: holds no study" + ("" if study_id is None else f" with id {study_id}"))
        return row

    def register(self, spec, trials: Sequence[Trial] = (), force: bool = False,
                 grows: "callable | None" = None) -> tuple[int, int]:
        """Record ``spec`` as the store's study and add its trials; ``(study id, trials added)``.

        The same spec continues the current study. A spec whose trials include all of the
        current study's (more seeds or grid values; ``grows(old_spec_text)`` decides) grows it.
        Any other change is refused unless ``force``, which starts a new study in this store
        (trials with unchanged parameters keep their results).
        """
        version = code_version()
        with self.write() as c:
            cur = c.execute("SELECT * FROM studies WHERE current = 1 ORDER BY id DESC LIMIT 1").fetchone()
            if cur is not None and cur["spec_hash"] == spec.hash:
                sid = cur["id"]
            elif cur is not None and not force and not (cur["kind"] == spec.kind and grows is not None and grows(cur["spec_text"])):
                raise SpecError(
                    f"{self.path}: holds study {cur['name']!r} (created {cur['created']}) with a different spec whose "
                    f"trials are not all in this one; rerun its spec to resume it, give --force to start a new study "
                    f"in this store (trials with unchanged parameters keep their results), or use another --store")
            elif cur is not None and not force:
                sid = cur["id"]
                c.execute("UPDATE studies SET spec_text = ?, spec_hash = ?, name = ?, updated = ?, code_version = ? "
                          "WHERE id = ?", (spec.text, spec.hash, spec.name, _now(), version, sid))
            else:
                c.execute("UPDATE studies SET current = 0")
                sid = _insert_study(c, spec.name, spec.kind, spec.text, spec.hash, version, current=True)
            added = self._add(c, sid, trials)
        return sid, added

    def side_study(self, name: str, kind: str, note: str) -> int:
        """Id of the study ``name`` that holds trials added by a tool rather than a spec (for
        example ``cellgrip select``), created on first use; it never becomes the store's
        current study, so ``status`` and ``report`` keep reading the study the user ran.

        ``note`` is stored as its spec text (a comment saying where its trials come from).
        """
        with self.write() as c:
            row = c.execute("SELECT id FROM studies WHERE name = ? ORDER BY id LIMIT 1", (name,)).fetchone()
            if row is not None:
                return int(row[0])
            text = note if note.endswith("\n") else note + "\n"
            return _insert_study(c, name, kind, text, hashlib.sha256(text.encode()).hexdigest(), self._version(),
                                 current=False)

    def add_trials(self, study_id: int, trials: Iterable[Trial]) -> int:
        """Add trials to a study (existing keys are shared, not duplicated); how many are new to it."""
        with self.write() as c:
            return self._add(c, study_id, list(trials))

    def _add(self, c: sqlite3.Connection, sid: int, trials: Sequence[Trial]) -> int:
        if not trials:
            return 0
        seq0 = c.execute("SELECT COALESCE(MAX(seq), -1) + 1 FROM study_trials WHERE study_id = ?", (sid,)).fetchone()[0]
        c.executemany("INSERT OR IGNORE INTO trials(key, kind, params) VALUES (?, ?, ?)",
                      [(t.key, t.kind, canonical_json(t.params)) for t in trials])
        before = c.execute("SELECT COUNT(*) FROM study_trials WHERE study_id = ?", (sid,)).fetchone()[0]
        c.executemany("INSERT OR IGNORE INTO study_trials(study_id, key, seq) VALUES (?, ?, ?)",
                      [(sid, t.key, seq0 + i) for i, t in enumerate(trials)])
        return c.execute("SELECT COUNT(*) FROM study_trials WHERE study_id = ?", (sid,)).fetchone()[0] - before

    def keys(self, study_id: int) -> list[str]:
        """Keys of a study's trials, in grid order."""
        return [r[0] for r in self.con.execute("SELECT key FROM study_trials WHERE study_id = ? ORDER BY seq", (study_id,))]

    # -- work -----------------------------------------------------------------------------------
    def claim(self, study_id: int, worker: str, n: int, lease_s: float = LEASE_S) -> list[tuple[str, str, dict]]:
        """Take up to ``n`` pending trials of a study for ``worker``; ``[(key, kind, params)]``."""
        host, pid = socket.gethostname(), os.getpid()
        with self.write() as c:
            rows = c.execute("SELECT t.key, t.kind, t.params FROM trials t JOIN study_trials s ON s.key = t.key "
                             "WHERE s.study_id = ? AND t.status = 'pending' ORDER BY s.seq LIMIT ?",
                             (study_id, int(n))).fetchall()
            lease = time.time() + lease_s
            c.executemany("UPDATE trials SET status = 'running', worker = ?, host = ?, pid = ?, lease_until = ?, "
                          "started = ?, attempts = attempts + 1 WHERE key = ? AND status = 'pending'",
                          [(worker, host, pid, lease, _now(), r["key"]) for r in rows])
        return [(r["key"], r["kind"], json.loads(r["params"])) for r in rows]

    def heartbeat(self, worker: str, lease_s: float = LEASE_S) -> None:
        """Renew the lease of every trial ``worker`` runs."""
        with self.write() as c:
            c.execute("UPDATE trials SET lease_until = ? WHERE worker = ? AND status = 'running'",
                      (time.time() + lease_s, worker))

    def finish(self, key: str, worker: str, outcome: Mapping[str, Any]) -> bool:
        """Record a trial's outcome (:func:`studies.harness.trials.execute`) in one transaction.

        Returns False (and writes nothing) when the trial is no longer running for ``worker``
        (its claim was reset after a lost lease and someone else took it).
        """
        status = outcome["status"]
        version = self._version()
        try:
            with self.write() as c:
                self._finish(c, key, worker, status, outcome, version)
        except _Lost:
            return False
        return True

    def _finish(self, c: sqlite3.Connection, key: str, worker: str, status: str, outcome: Mapping[str, Any],
                version: str) -> None:
        cur = c.execute("UPDATE trials SET status = ?, wall_s = ?, error = ?, finished = ?, lease_until = NULL, "
                        "code_version = ? WHERE key = ? AND status = 'running' AND worker = ?",
                        (status, outcome.get("wall_s"), outcome.get("error"), _now(), version, key, worker))
        if cur.rowcount != 1:
            raise _Lost(key)
        if status == "done" and outcome.get("result") is not None:
            kind = c.execute("SELECT kind FROM trials WHERE key = ?", (key,)).fetchone()[0]
            self._write_result(c, kind, key, outcome["result"])

    def release(self, key: str, worker: str, error: str, max_attempts: int) -> bool:
        """A trial whose worker died: back to pending, or failed after ``max_attempts``;
        whether it failed."""
        with self.write() as c:
            cur = c.execute("UPDATE trials SET status = CASE WHEN attempts >= ? THEN 'failed' ELSE 'pending' END, "
                            "error = CASE WHEN attempts >= ? THEN ? ELSE error END, worker = NULL, lease_until = NULL "
                            "WHERE key = ? AND status = 'running' AND worker = ?",
                            (max_attempts, max_attempts, f"{error} (attempt {max_attempts} of {max_attempts})", key, worker))
            if cur.rowcount == 0:  # not this worker's trial any more
                return False
            row = c.execute("SELECT status FROM trials WHERE key = ?", (key,)).fetchone()
        return row["status"] == "failed"

    def reset_stale(self) -> int:
        """Put back to pending every trial whose runner is gone; how many."""
        host, now = socket.gethostname(), time.time()
        with self.write() as c:
            rows = c.execute("SELECT key, worker, host, pid, lease_until FROM trials WHERE status = 'running'").fetchall()
            stale = [(r["key"], r["worker"]) for r in rows
                     if (r["lease_until"] or 0) < now or (r["host"] == host and not _pid_alive(r["pid"]))]
            c.executemany("UPDATE trials SET status = 'pending', worker = NULL, lease_until = NULL "
                          "WHERE key = ? AND worker = ? AND status = 'running'", stale)
        return len(stale)

    def retry_failed(self, study_id: int) -> int:
        """Failed trials of a study back to pending (``--retry-failed``); how many."""
        with self.write() as c:
            return c.execute("UPDATE trials SET status = 'pending', attempts = 0, error = NULL WHERE status = 'failed' "
                             "AND key IN (SELECT key FROM study_trials WHERE study_id = ?)", (study_id,)).rowcount

    def _version(self) -> str:
        if not hasattr(self, "_code_version"):
            self._code_version = code_version()
        return self._code_version

    def _write_result(self, c: sqlite3.Connection, kind: str, key: str, result: Mapping[str, Any]) -> None:
        table = f"results_{kind}"
        cols = self._table_columns(c, table)
        for name, v in result.items():
            if name not in cols and name != "key":
                c.execute(f"ALTER TABLE {table} ADD COLUMN {_q(name)} {_sql_type(v) if v is not None else ''}")
                cols[name] = _sql_type(v)
        names = ["key", *result]
        c.execute(f"INSERT OR REPLACE INTO {table}({', '.join(map(_q, names))}) VALUES ({', '.join('?' * len(names))})",
                  [key, *(_sql_value(v) for v in result.values())])

    def _table_columns(self, c: sqlite3.Connection, table: str) -> dict[str, str]:
        c.execute(f"CREATE TABLE IF NOT EXISTS {table}(key TEXT PRIMARY KEY REFERENCES trials(key))")
        return {r[1]: r[2] for r in c.execute(f"PRAGMA table_info({table})")}

    # -- reading --------------------------------------------------------------------------------
    def counts(self, study_id: int) -> dict[str, int]:
        """Trials of a study by status."""
        out = dict.fromkeys(STATUSES, 0)
        for status, n in self.con.execute("SELECT t.status, COUNT(*) FROM trials t JOIN study_trials s ON s.key = t.key "
                                          "WHERE s.study_id = ? GROUP BY t.status", (study_id,)):
            out[status] = n
        return out

    def rows(self, study_id: int | None = None, keys: Iterable[str] | None = None,
             status: str | None = None) -> list[dict[str, Any]]:
        """Trials with their parameters and results as dicts (``params`` decoded, result columns merged).

        ``study_id`` selects a study's trials (default: the current study, or every trial of
        the store when ``keys`` is given); ``keys`` a set of trials; ``status`` one status.
        """
        if keys is not None:
            wanted = list(dict.fromkeys(keys))
            rows = []
            for i in range(0, len(wanted), 500):
                chunk = wanted[i:i + 500]
                sql = f"SELECT * FROM trials WHERE key IN ({', '.join('?' * len(chunk))})"
                args: list[Any] = list(chunk)
                if status is not None:
                    sql += " AND status = ?"
                    args.append(status)
                rows += [dict(r) for r in self.con.execute(sql, args)]
        else:
            sid = self.study()["id"] if study_id is None else study_id
            sql = "SELECT t.* FROM trials t JOIN study_trials s ON s.key = t.key WHERE s.study_id = ?"
            args = [sid]
            if status is not None:
                sql += " AND t.status = ?"
                args.append(status)
            rows = [dict(r) for r in self.con.execute(sql + " ORDER BY s.seq", args)]
        results = self._results({r["kind"] for r in rows}, [r["key"] for r in rows] if keys is not None else None)
        for r in rows:
            r["params"] = json.loads(r["params"])
            r["result"] = results.get(r["key"])
        return rows

    def query(self, kind: str | None = None, status: str | None = "done", **where: Any) -> list[dict[str, Any]]:
        """Every trial of the store (any study) whose parameters equal ``where``.

        Parameter names with a dot or a component option are given as a mapping:
        ``store.query("transport", formation="G4", **{"physics.cell_radius_um": 3.0})``.
        Rows as in :meth:`rows`.
        """
        sql, args = "SELECT key FROM trials WHERE 1", []
        if kind is not None:
            sql += " AND kind = ?"
            args.append(kind)
        if status is not None:
            sql += " AND status = ?"
            args.append(status)
        for name, value in where.items():
            sql += " AND json_extract(params, ?) IS ?"
            args += ['$."' + name.replace('"', '\\"') + '"', json.loads(canonical_json({"v": value}))["v"]]
        keys = [r[0] for r in self.con.execute(sql, args)]
        return self.rows(keys=keys) if keys else []

    def _results(self, kinds: Iterable[str], keys: Sequence[str] | None = None) -> dict[str, dict]:
        """Result rows by key (of ``keys`` only, when given)."""
        out = {}
        for kind in kinds:
            if kind not in KINDS:
                continue
            table = f"results_{kind}"
            if not self.con.execute("SELECT 1 FROM sqlite_master WHERE name = ?", (table,)).fetchone():
                continue
            types = {r[1]: r[2] for r in self.con.execute(f"PRAGMA table_info({table})")}
            if keys is None:
                cursors = [self.con.execute(f"SELECT * FROM {table}")]
            else:
                cursors = [self.con.execute(f"SELECT * FROM {table} WHERE key IN ({', '.join('?' * len(keys[i:i + 500]))})",
                                            keys[i:i + 500]) for i in range(0, len(keys), 500)]
            for cur in cursors:
                for r in cur:
                    d = dict(r)
                    for k, t in types.items():
                        if t == "BOOLEAN" and d.get(k) is not None:
                            d[k] = bool(d[k])
                    out[d.pop("key")] = d
        return out

    def write_log(self, key: str, log: Any) -> Path:
        """Write a trial's time series beside the store (atomic)."""
        from cellgrip.files import write_json

        return write_json(self.logs_dir / f"{key}.json", log)


class _Lost(Exception):
    """The trial is no longer running for this worker (its claim was reset)."""


def _sql_value(v: Any) -> Any:
    if isinstance(v, float) and v != v:
        return None
    return v


def new_worker_id() -> str:
    """``host:pid:token``, unique per runner."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


__all__ = ["LEASE_S", "STATUSES", "Store", "code_version", "new_worker_id"]
