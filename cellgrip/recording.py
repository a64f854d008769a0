"""Episode recordings: one HDF5 file per closed-loop episode, written and read back.

:class:`EpisodeRecorder` attaches to a rig before the episode (it taps ``rig.read`` and
``rig.set_traps`` and, with an image detector, the frame sink of
:class:`~cellgrip.hardware.vision.FrameVision`), streams the camera frames into a temporary file
as they come, and at :meth:`EpisodeRecorder.finish` writes the rest and renames the file into
place: a failed episode leaves no file (:meth:`EpisodeRecorder.abort`). :func:`read_recording`
reads one back (:class:`Recording`); :class:`~cellgrip.hardware.replay.ReplayRig` serves it to
the loop again and :mod:`cellgrip.episode.replay` says where a replay's decisions differ from the
recorded ones.

Layout (format ``cellgrip-episode``, version 1; times are rig-clock s, positions µm, powers W)::

    /                 attrs: format, format_version, cellgrip_version, created (ISO 8601 UTC),
                      scenario (name), scenario_toml, formation, planner, seed, config_hash,
                      episode_config (JSON), world_config (JSON), rig (class), limits (JSON),
                      physics (JSON, "" unknown), flow_um_s (JSON), measurement_noise_um (NaN
                      unknown), detector ("positions" or the image detector), detector_options
                      (JSON), frame_camera (JSON, "" without frames), radii_um (JSON), outcome,
                      record (the EpisodeRecord as JSON), clock_start_s (rig clock before the
                      first frame)
    frames            (F, H, W) uint8/uint16, one chunk per frame, lzf (or frame_compression); only with
                      an image detector
    detections/       per frame: t_s, received_s, clock_s (rig clock after the read) (F,),
                      offsets (F+1,) int64, has_ids (F,) bool; per detection (concatenated):
                      positions (D, 2), radii (D,), ids (D,) int64 (-1: unlabelled),
                      kinds (D,) uint8 (0 unknown, 1 bead, 2 cell), orientations_rad (D,)
    cycles/           per logged control cycle: t_s (s from the start), cell (T, 2),
                      beads (T, n, 2), traps (T, n, 2), state (T, 3), maneuver (T,) bytes,
                      waypoint_index (T,), obstacle_offsets (T+1,), obstacles (O, 3)
    plans/            t_s (P,) (s from the start), offsets (P+1,), waypoints (W, 3)
    commands/         every accepted set_traps: t_s (rig clock), applied_at_s, offsets,
                      positions (K, 2), powers_w (K,)
    applied/          every hologram the rig showed (a simulated rig): t_s, offsets, positions,
                      powers_w
    events/           attrs scripted (JSON); t_s, target (bytes), from_um, to_um of those applied
    truth/            a simulated rig: t_s (F,), positions (F, N, 2) at each frame's exposure,
                      radii (N,), kinds (N,) bytes; attrs index (JSON: name -> row)

Ragged data are concatenated rows with ``offsets``: item ``i`` is rows
``offsets[i]:offsets[i + 1]``.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import CellgripError
from .measurement import Measurement

FORMAT = "cellgrip-episode"
FORMAT_VERSION = 1
_KIND_CODES = {"bead": 1, "cell": 2}
_KIND_NAMES = np.array(["", "bead", "cell"])
_COMPRESSION = "gzip"
_FRAME_FILTERS = {"lzf": {"compression": "lzf"}, "gzip": {"compression": "gzip", "compression_opts": 1},
                  "szip": {"compression": "szip", "compression_opts": ("nn", 32)}}


class RecordingError(CellgripError, ValueError):
    """A file that is not a readable cellgrip episode recording."""


def _ragged(rows: Sequence[np.ndarray], width: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated rows and their ``(len + 1,)`` offsets."""
    lengths = [len(r) for r in rows]
    offsets = np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64)
    shape = (0,) if width is None else (0, width)
    data = np.concatenate([np.asarray(r, float).reshape((-1,) + shape[1:]) for r in rows]) if rows else np.zeros(shape)
    return data, offsets


def _split(data: np.ndarray, offsets: np.ndarray) -> list[np.ndarray]:
    return [data[offsets[i]:offsets[i + 1]] for i in range(len(offsets) - 1)]


def _put(group, name: str, data, **kw) -> None:
    data = np.asarray(data)
    if data.dtype == object or data.dtype.kind == "U":
        data = np.asarray([str(v).encode() for v in data.reshape(-1)], dtype="S" if data.size else "S1").reshape(data.shape)
    if data.size > 256 and data.ndim >= 1:
        kw = {"compression": _COMPRESSION, "compression_opts": 4, "chunks": True, **kw}
    group.create_dataset(name, data=data, **kw)


def _json(value: Any) -> str:
    from .episode.records import _json_default

    return json.dumps(value, default=_json_default, sort_keys=True)


class EpisodeRecorder:
    """Records one episode into the HDF5 file ``path`` (layout: the module docstring).

    Parameters
    ----------
    path
        The file to write (``.h5``); it appears only when :meth:`finish` succeeds.
    frame_compression
        HDF5 filter of the frames: ``"lzf"`` (default), ``"gzip"`` (level 1: smaller, about three
        times the CPU) or ``"szip"`` (nearest-neighbour Rice coding: smaller and cheaper than lzf
        on noisy frames; readers need an HDF5 built with libaec).

    Notes
    -----
    Use: ``rec.attach(rig)`` before the episode, then ``rec.finish(result, ...)`` after it, or
    ``rec.abort()`` when it failed. Frames go to a temporary file next to ``path`` as they are
    rendered; everything else is kept in memory (a few arrays per frame) and written at the end.
    """

    def __init__(self, path, frame_compression: str = "lzf"):
        import h5py

        if frame_compression not in _FRAME_FILTERS:
            raise RecordingError(f"frame_compression must be one of {', '.join(_FRAME_FILTERS)}; "
                                 f"got {frame_compression!r}")
        self.frame_compression = frame_compression
        self.path = Path(path)
        if self.path.is_dir():
            raise RecordingError(f"--record: {self.path} is a folder; give a file name (.h5)")
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._file = h5py.File(self._tmp, "w")
        self._frames = None
        self._n_frames = 0
        self._queue: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        self._writer_error: str | None = None
        self.rig = None
        self.reads: list[tuple[Measurement, float]] = []  # (measurement, rig clock after the read)
        self.truth: list[np.ndarray] = []
        self.commands: list[tuple[float, float, np.ndarray, np.ndarray]] = []
        self.clock_start_s = math.nan

    # -- while the episode runs ------------------------------------------------------------------
    def attach(self, rig) -> None:
        """Tap ``rig``'s reads, commands and (with an image detector) frames."""
        self.rig = rig
        self.clock_start_s = float(rig.time_s)
        read, set_traps = rig.read, rig.set_traps

        def recorded_read(timeout_s: float | None = None) -> Measurement | None:
            m = read(timeout_s)
            if m is None:  # no frame within the watchdog's timeout: nothing to record
                return None
            self.reads.append((m, float(rig.time_s)))
            truth = getattr(rig, "last_frame_positions_um", None)
            if truth is not None:
                self.truth.append(np.array(truth, float))
            return m

        def recorded_set_traps(positions_um, powers_w) -> float:
            now = float(rig.time_s)
            applied = set_traps(positions_um, powers_w)
            pos, pw = rig.commanded_traps
            self.commands.append((now, float(applied), pos, pw))
            return applied

        rig.read, rig.set_traps = recorded_read, recorded_set_traps
        vision = getattr(rig, "vision", None)
        if vision is not None:
            sink = vision.sink

            def recorded_sink(t_s, frame, m) -> None:
                self.add_frame(frame)
                if sink is not None:
                    sink(t_s, frame, m)

            vision.sink = recorded_sink

    def add_frame(self, frame: np.ndarray) -> None:
        """Append one camera frame to the ``frames`` stack (compressed and written by a
        background thread; the caller must not change ``frame`` afterwards)."""
        if self._frames is None:
            h, w = frame.shape
            self._frames = self._file.create_dataset("frames", shape=(0, h, w), maxshape=(None, h, w),
                                                     dtype=frame.dtype, chunks=(1, h, w),
                                                     **_FRAME_FILTERS[self.frame_compression])
            self._queue = queue.Queue(maxsize=32)
            self._writer = threading.Thread(target=self._write_frames, name="recording-frames", daemon=True)
            self._writer.start()
        if self._writer_error is not None:
            raise RecordingError(f"writing frame {self._n_frames} failed: {self._writer_error}")
        self._queue.put((self._n_frames, frame))
        self._n_frames += 1

    def _write_frames(self) -> None:
        """The frame writer: compress and write each frame as its own chunk (h5py releases the
        GIL while HDF5 compresses and writes, so this runs beside the episode)."""
        ds = self._frames
        while True:
            item = self._queue.get()
            if item is None:
                return
            i, frame = item
            try:
                if i >= ds.shape[0]:
                    ds.resize(i + 64, axis=0)
                ds.write_direct(np.ascontiguousarray(frame), dest_sel=np.s_[i])
            except Exception as exc:  # reported to the episode at the next frame or at finish
                self._writer_error = f"{type(exc).__name__}: {exc}"

    def _stop_writer(self) -> None:
        if self._writer is not None:
            self._queue.put(None)
            self._writer.join()
            self._writer = None
        if self._writer_error is not None:
            raise RecordingError(f"writing the frames failed: {self._writer_error}")

    # -- at the end ----------------------------------------------------------------------------
    def abort(self) -> None:
        """Drop the temporary file (the episode failed: no recording)."""
        try:
            try:
                self._stop_writer()
            except RecordingError:
                pass
            self._file.close()
        finally:
            self._tmp.unlink(missing_ok=True)

    def finish(self, result, *, scenario, formation, planner: str, seed, config, world=None,
               events_applied: Sequence[Mapping[str, Any]] = ()) -> Path:
        """Write everything but the frames and move the file into place; returns its path.

        Parameters
        ----------
        result
            The :class:`~cellgrip.episode.EpisodeResult`.
        scenario, formation, planner, seed, config, world
            What ran (:class:`~cellgrip.scenario.Scenario`, :class:`~cellgrip.formations.Formation`,
            planner name, seed, :class:`~cellgrip.episode.EpisodeConfig`,
            :class:`~cellgrip.episode.WorldConfig` or ``None``).
        events_applied
            The scripted events as applied (``{"t_s", "target", "from_um", "to_um"}``).
        """
        try:
            self._write(result, scenario, formation, planner, seed, config, world, events_applied)
            self._file.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def _write(self, result, scenario, formation, planner, seed, config, world, events_applied) -> None:
        from . import __version__

        f, rig = self._file, self.rig
        self._stop_writer()
        if self._frames is not None:
            self._frames.resize(self._n_frames, axis=0)
        physics, flow, noise = rig.physics(), rig.flow_um_s(), rig.measurement_noise_um()
        vision = getattr(rig, "vision", None)
        a = f.attrs
        a.update({
            "format": FORMAT, "format_version": FORMAT_VERSION, "cellgrip_version": __version__,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "scenario": scenario.name, "scenario_toml": scenario.to_toml(), "formation": formation.kind,
            "planner": planner, "seed": -1 if seed is None else int(seed), "config_hash": result.record.config_hash,
            "episode_config": _json(config.to_dict()),
            "world_config": _json(world.to_dict()) if world is not None else "",
            "rig": type(rig).__name__, "limits": _json(dataclasses.asdict(rig.limits)),
            "physics": _json(dataclasses.asdict(physics)) if physics is not None else "",
            "flow_um_s": _json(None if flow is None else list(flow)),
            "measurement_noise_um": math.nan if noise is None else float(noise),
            "detector": world.detector if world is not None else "positions",
            "detector_options": _json(dict(world.detector_options) if world is not None else {}),
            "frame_camera": _json(dataclasses.asdict(vision.frames)) if vision is not None else "",
            "radii_um": _json({"bead": formation.bead_radius, "cell": formation.cell_radius}),
            "outcome": result.record.outcome, "record": _json(result.record.to_dict()),
            "clock_start_s": self.clock_start_s,
        })
        self._write_detections(f.create_group("detections"))
        self._write_log(result.log, f)
        g = f.create_group("commands")
        _put(g, "t_s", [c[0] for c in self.commands])
        _put(g, "applied_at_s", [c[1] for c in self.commands])
        self._put_traps(g, [c[2] for c in self.commands], [c[3] for c in self.commands])
        log = getattr(rig, "trap_log", None)
        if log is not None:
            g = f.create_group("applied")
            _put(g, "t_s", [e[0] for e in log])
            self._put_traps(g, [e[1] for e in log], [e[2] for e in log])
        g = f.create_group("events")
        g.attrs["scripted"] = _json([dataclasses.asdict(e) for e in world.events] if world is not None else [])
        ev = list(events_applied)
        _put(g, "t_s", [e["t_s"] for e in ev])
        _put(g, "target", np.array([e["target"] for e in ev], dtype=object))
        _put(g, "from_um", np.array([e["from_um"] for e in ev], float).reshape(-1, 2))
        _put(g, "to_um", np.array([e["to_um"] for e in ev], float).reshape(-1, 2))
        truth = rig.ground_truth()
        if truth is not None and len(self.truth) == len(self.reads):
            g = f.create_group("truth")
            _put(g, "t_s", [m.t_s for m, _ in self.reads])
            n = max((len(p) for p in self.truth), default=0)
            pos = np.full((len(self.truth), n, 2), np.nan)
            for i, p in enumerate(self.truth):
                pos[i, :len(p)] = p
            _put(g, "positions", pos)
            _put(g, "radii", np.asarray(truth.particles.radii, float))
            _put(g, "kinds", np.array(list(truth.particles.kinds), dtype=object))
            g.attrs["index"] = _json(dict(truth.index))

    @staticmethod
    def _put_traps(g, positions, powers) -> None:
        pos, offsets = _ragged(positions, 2)
        _put(g, "offsets", offsets)
        _put(g, "positions", pos)
        _put(g, "powers_w", _ragged(powers, None)[0])

    def _write_detections(self, g) -> None:
        ms = [m for m, _ in self.reads]
        _put(g, "t_s", [m.t_s for m in ms])
        _put(g, "received_s", [m.received_s for m in ms])
        _put(g, "clock_s", [c for _, c in self.reads])
        pos, offsets = _ragged([m.positions for m in ms], 2)
        _put(g, "offsets", offsets)
        _put(g, "positions", pos)
        _put(g, "radii", _ragged([m.radii for m in ms], None)[0])
        _put(g, "has_ids", np.array([m.ids is not None for m in ms], bool))
        ids = [m.ids if m.ids is not None else np.full(len(m), -1) for m in ms]
        _put(g, "ids", np.concatenate(ids).astype(np.int64) if ids else np.zeros(0, np.int64))
        kinds = [np.zeros(len(m), np.uint8) if m.kinds is None else
                 np.array([_KIND_CODES[k] for k in m.kinds.tolist()], np.uint8) for m in ms]
        _put(g, "kinds", np.concatenate(kinds) if kinds else np.zeros(0, np.uint8))
        _put(g, "orientations_rad", _ragged([np.full(len(m), np.nan) if m.orientations_rad is None
                                             else m.orientations_rad for m in ms], None)[0])

    @staticmethod
    def _write_log(log, f) -> None:
        g = f.create_group("cycles")
        arr = log.arrays()
        for key in ("t_s", "cell", "beads", "traps", "state", "waypoint_index"):
            _put(g, key, arr[key])
        _put(g, "maneuver", arr["maneuver"])
        obs, offsets = _ragged(log.obstacles, 3)
        _put(g, "obstacle_offsets", offsets)
        _put(g, "obstacles", obs)
        g = f.create_group("plans")
        _put(g, "t_s", [t for t, _ in log.plans])
        wp, offsets = _ragged([w for _, w in log.plans], 3)
        _put(g, "offsets", offsets)
        _put(g, "waypoints", wp)


# -- reading ------------------------------------------------------------------------------------
@dataclass
class Recording:
    """A recording read back (:func:`read_recording`): the root attributes (JSON decoded) and
    every group as a dict of arrays (``frames`` is not loaded: see ``frame_count``)."""

    path: Path
    attrs: dict
    detections: dict
    cycles: dict
    plans: dict
    commands: dict
    applied: dict | None
    events: dict
    truth: dict | None
    frame_count: int
    frame_shape: tuple | None

    def measurements(self) -> list[Measurement]:
        """The recorded detections, one :class:`~cellgrip.measurement.Measurement` per frame."""
        d = self.detections
        off = d["offsets"]
        out = []
        for i in range(len(d["t_s"])):
            s = slice(off[i], off[i + 1])
            kinds = d["kinds"][s]
            out.append(Measurement(
                float(d["t_s"][i]), d["positions"][s], d["radii"][s], ids=d["ids"][s] if d["has_ids"][i] else None,
                received_s=float(d["received_s"][i]), kinds=_KIND_NAMES[kinds] if kinds.size and kinds.all() else None,
                orientations_rad=None if np.isnan(d["orientations_rad"][s]).all() else d["orientations_rad"][s]))
        return out

    def command_list(self) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
        """The recorded commands ``(t_s, applied_at_s, positions (k, 2), powers (k,))``."""
        c = self.commands
        pos, pw = _split(c["positions"], c["offsets"]), _split(c["powers_w"], c["offsets"])
        return [(float(t), float(a), p, w) for t, a, p, w in zip(c["t_s"], c["applied_at_s"], pos, pw)]


_JSON_ATTRS = ("episode_config", "world_config", "limits", "physics", "flow_um_s", "detector_options",
               "frame_camera", "radii_um", "record")


def _group(f, name: str) -> dict | None:
    if name not in f:
        return None
    out = {}
    for k, ds in f[name].items():
        v = ds[()]
        out[k] = v.astype(str) if v.dtype.kind == "S" else v
    out.update({f"attr:{k}": v for k, v in f[name].attrs.items()})
    return out


def read_recording(path) -> Recording:
    """Read the recording at ``path``.

    Raises
    ------
    FileNotFoundError
        When there is no such file.
    RecordingError
        For a file that is not HDF5, is damaged, or is not a cellgrip episode recording.
    """
    import h5py

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no recording at {p}")
    try:
        with h5py.File(p, "r") as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT:
                raise RecordingError(f"{p}: not a cellgrip episode recording (no format={FORMAT!r} attribute)")
            if int(attrs.get("format_version", -1)) > FORMAT_VERSION:
                raise RecordingError(f"{p}: recording format_version {attrs['format_version']} is newer than "
                                     f"this cellgrip reads ({FORMAT_VERSION})")
            for k in _JSON_ATTRS:
                attrs[k] = json.loads(attrs[k]) if attrs.get(k) else None
            frames = f.get("frames")
            return Recording(p, attrs, _group(f, "detections"), _group(f, "cycles"), _group(f, "plans"),
                             _group(f, "commands"), _group(f, "applied"), _group(f, "events"), _group(f, "truth"),
                             0 if frames is None else frames.shape[0], None if frames is None else frames.shape[1:])
    except RecordingError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise RecordingError(f"{p}: not a readable cellgrip recording ({type(exc).__name__}: {exc})") from None


__all__ = ["EpisodeRecorder", "FORMAT", "FORMAT_VERSION", "Recording", "RecordingError", "read_recording"]
