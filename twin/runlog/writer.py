"""Write a run of the twin as an MCAP log that Rerun opens directly.

Topics (``T`` = tick, ``log_time = T * tick_ns`` ns from the start of the run):

``/full/<channel>``
    protobuf ``twin.runlog.Block``: every tick of one :meth:`RunLogWriter.append`
    block, exact (raw little-endian array, row-major ``(tick_count, field_count)``).
    Each full-rate channel has its own chunks, so reading one channel only
    decompresses that channel.
``/view/<channel>[/<group>]``
    ROS 2 ``sensor_msgs/msg/JointState``, one message per view window of
    ``overview_divider`` ticks, ``position`` = ``[f max, f min, ...]`` for each
    field ``f`` (or the last sample of the window when the channel has
    ``envelope=False``), scaled to ``view_unit``. Rerun plots each name as a line.
``/view/limits/<channel>[/<group>]``
    JointState ``[+limit, -limit]`` in the view unit, for the limit lines.
``/shape``
    protobuf ``twin.runlog.Shape``: rotor deflection along the shaft.
``/events`` and ``/log``
    protobuf ``twin.runlog.Event`` (exact) and ROS 2 ``rcl_interfaces/msg/Log``
    (shown by Rerun as a text log).

Why ROS 2 JointState for the view streams: Rerun's MCAP importer maps it to
``Scalars`` with ``SeriesLines`` names, so the plots exist as soon as the file
is opened; a custom protobuf message would arrive as a struct component that
needs per-field blueprint mappings, and batched arrays would show as lists.

Time: Rerun shows MCAP ``log_time`` as a timestamp (near 1970-01-01) when the
``.mcap`` is opened directly; ``twin view``/``twin replay`` and ``rerun mcap
convert --timeline-type duration`` import it as a duration instead.

Metadata records: ``twin.run`` (``complete=false``, software versions, git
revision, user metadata) first, ``twin.units`` (unit of every field),
``twin.channels``, and ``twin.run.end`` (``complete=true`` only after a clean
:meth:`RunLogWriter.close`). Files given as ``attachments`` are MCAP
attachments written at the start.
"""
from __future__ import annotations

import atexit
import json
import math
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from twin.runlog import schemas
from twin.runlog._kernels import envelope, fill_frames
from twin.runlog.mcapfile import MESSAGE_HEAD, McapFile, message_record

EVENT_KINDS = ("touchdown_contact", "current_limit", "voltage_limit", "fixed_point_overflow",
               "scenario_step", "fault")
_EVENT_LEVEL = {"touchdown_contact": schemas.LOG_ERROR, "fault": schemas.LOG_ERROR,
                "fixed_point_overflow": schemas.LOG_ERROR, "current_limit": schemas.LOG_WARN,
                "voltage_limit": schemas.LOG_WARN, "scenario_step": schemas.LOG_INFO}


@dataclass(frozen=True)
class Channel:
    """One logged signal vector, sampled every tick.

    Parameters
    ----------
    name : str
        Channel name, also the topic suffix (``/full/<name>``).
    fields : tuple of str
        Field names, in column order of the arrays given to ``append``.
    unit : str
        SI unit of every field (``"m"``, ``"A"``, ``"V"``, ``"rad/s"``, ``"1"`` for codes).
    dtype : str
        numpy dtype of the stored values (``"float32"``, ``"float64"``, ``"int16"``, ...).
        Values are cast to it, so logged floats are exact at this precision.
    groups : tuple of (str, tuple of str), optional
        View groups, one plot each (e.g. ``("n2", ("n2_x", "n2_y"))``). Default: one
        group with every field, topic ``/view/<name>``.
    envelope : bool
        If true the view stream holds the max and min of every window (peaks are kept);
        otherwise the last sample of the window.
    view_unit : str, optional
        Unit of the view stream (e.g. ``"mm"``, ``"rpm"``); default ``unit``.
    view_scale : float
        Factor from ``unit`` to ``view_unit``.
    """

    name: str
    fields: tuple[str, ...]
    unit: str
    dtype: str = "float32"
    groups: tuple[tuple[str, tuple[str, ...]], ...] = ()
    envelope: bool = True
    view_unit: str | None = None
    view_scale: float = 1.0

    def to_json(self) -> str:
        """Return the channel as JSON (stored in the log's ``twin.channels`` metadata)."""
        d = asdict(self)
        d["dtype"] = np.dtype(self.dtype).str
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> "Channel":
        """Rebuild a channel from :meth:`to_json` output."""
        d = json.loads(text)
        d["fields"] = tuple(d["fields"])
        d["groups"] = tuple((g, tuple(f)) for g, f in d.get("groups", ()))
        return cls(**d)

    def view_groups(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """Return the view groups, ``(("", fields),)`` when none were given."""
        return self.groups or (("", self.fields),)

    def view_topic(self, group: str) -> str:
        """Topic of the view stream of ``group``."""
        return f"/view/{self.name}" + (f"/{group}" if group else "")


@dataclass
class _ViewTopic:
    """A view JointState topic: which channel columns feed it and its CDR layout."""

    topic: str
    channel: str
    names: tuple[str, ...]
    columns: np.ndarray = field(repr=False)  # column indexes into the channel's window stats
    stat: str = "envelope"  # "envelope", "last", "limit_static", "limit_ref"
    static: tuple[float, float] = (0.0, 0.0)
    scale: float = 1.0
    channel_id: int = 0
    template: schemas.JointStateTemplate | None = None
    frame_offset: int = 0


class _ChunkBuffer:
    """Messages waiting to be written as one chunk."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.channel: list[np.ndarray] = []
        self.log_time: list[np.ndarray] = []
        self.offset: list[np.ndarray] = []
        # single messages: plain lists, converted once at flush (cheaper per message)
        self.one_channel: list[int] = []
        self.one_time: list[int] = []
        self.one_offset: list[int] = []
        self.size = 0

    def add(self, body, channel, log_time, offset) -> None:
        """Add serialized records ``body`` (bytes-like) with the index entries of its messages."""
        body = memoryview(body).cast("B")
        self.parts.append(body)
        self.channel.append(np.asarray(channel, np.uint16).ravel())
        self.log_time.append(np.asarray(log_time, np.uint64).ravel())
        self.offset.append(np.asarray(offset, np.uint64).ravel() + self.size)
        self.size += body.nbytes

    def add_message(self, channel_id: int, log_time_ns: int, payload: bytes) -> None:
        rec = message_record(channel_id, 0, log_time_ns, payload)
        self.parts.append(rec)
        self.one_channel.append(channel_id)
        self.one_time.append(log_time_ns)
        self.one_offset.append(self.size)
        self.size += len(rec)

    def flush_to(self, f: McapFile) -> None:
        if self.parts:
            f.add_chunk(self.parts, np.concatenate(self.channel + [np.array(self.one_channel, np.uint16)]),
                        np.concatenate(self.log_time + [np.array(self.one_time, np.uint64)]),
                        np.concatenate(self.offset + [np.array(self.one_offset, np.uint64)]))
        self.__init__()


def software_versions() -> dict[str, str]:
    """Versions of the software that produced a log, and the git revision of the checkout."""
    import numba
    import rerun

    versions = {"numpy": np.__version__, "numba": numba.__version__, "twin": _dist_version("amb-twin"),
                "rerun_sdk": rerun.__version__, "mcap": _dist_version("mcap")}
    root = Path(__file__).resolve().parents[2]   # the checkout holding twin/
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        versions["git_revision"] = (rev + ("-dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        versions["git_revision"] = "unknown"
    return versions


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


class RunLogWriter:
    """Write a simulated run as an MCAP log, block by block.

    Parameters
    ----------
    path : str or Path
        Output ``.mcap`` file. A Rerun blueprint is written beside it as ``<stem>.rbl``.
    channels : sequence of Channel
        Every channel that each :meth:`append` block provides.
    tick_ns : int
        Duration of one tick (ns); ``log_time = tick * tick_ns``. 25,000 at 40 kHz.
    metadata : mapping of str to str, optional
        Run metadata (seed, scenario name, ...), stored in the ``twin.run`` record.
    attachments : mapping of str to bytes, optional
        Files stored as MCAP attachments (e.g. ``"scenario.toml"``, ``"rig.toml"``).
    overwrite : bool
        If false (default) an existing ``path`` raises ``FileExistsError``.
    overview_divider : int
        Ticks per view window (40 at 40 kHz gives a 1 kHz view stream).
    limits : mapping, optional
        Limit lines for the view plots, keyed by ``"<channel>"`` or ``"<channel>/<group>"``.
        A value ``(low, high)`` is a constant pair in the channel's SI unit; a string
        names a one-field channel whose value ``v`` gives the pair ``(-v, +v)`` (e.g.
        ``{"control_current": "bias_current"}`` for +/-I_B).
    compression : {"zstd", "lz4", ""}
        Chunk compression; zstd level 1 was chosen by ``python -m twin.runlog.bench``.
    compression_level : int
        Level of ``compression``.
    chunk_bytes : int
        Uncompressed size (bytes) at which a chunk is written.
    blueprint : bool
        Write ``<stem>.rbl`` beside the log.
    threaded : bool
        Compress and write chunks on a background thread (see ``McapFile``).
    """

    def __init__(self, path, *, channels, tick_ns: int = 25_000, metadata: Mapping[str, str] | None = None,
                 attachments: Mapping[str, bytes] | None = None, overwrite: bool = False,
                 overview_divider: int = 40, limits: Mapping[str, object] | None = None,
                 compression: str = "zstd", compression_level: int = 1, chunk_bytes: int = 1 << 20,
                 blueprint: bool = True, threaded: bool = True):
        self.path = Path(path)
        self.channels = tuple(channels)
        self.tick_ns = int(tick_ns)
        self.divider = int(overview_divider)
        self.limits = dict(limits or {})
        self.chunk_bytes = int(chunk_bytes)
        if self.divider < 1 or self.tick_ns < 1:
            raise ValueError("tick_ns and overview_divider must be positive")
        names = [c.name for c in self.channels]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate channel names in {names}")
        self._by_name = {c.name: c for c in self.channels}
        for key, lim in self.limits.items():
            chan = key.split("/")[0]
            if chan not in self._by_name:
                raise ValueError(f"limits key {key!r}: no channel {chan!r}")
            if isinstance(lim, str) and (lim not in self._by_name or len(self._by_name[lim].fields) != 1):
                raise ValueError(f"limits[{key!r}] = {lim!r} must name a one-field channel")
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; refusing to overwrite it (pass overwrite=True)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")
        self._f = McapFile(self._stream, compression=compression, level=compression_level, threaded=threaded)
        self._closed = False
        self._next_tick: int | None = None
        self._first_tick: int | None = None
        self._pending: dict[str, np.ndarray] = {}  # rows not yet in a full view window
        self._pending_tick = 0

        # header records: run metadata (incomplete until close), units, attachments
        run = {"complete": "false", "tick_ns": str(self.tick_ns), "overview_divider": str(self.divider),
               "schema_version": "1"}
        run.update(software_versions())
        run.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._f.add_metadata("twin.run", run)
        self._f.add_metadata("twin.units", {f"{c.name}.{f}": c.unit for c in self.channels for f in c.fields})
        self._f.add_metadata("twin.channels", {c.name: c.to_json() for c in self.channels})
        self._f.add_metadata("twin.limits", {k: json.dumps(v) for k, v in self.limits.items()})
        for name, data in (attachments or {}).items():
            media = "application/toml" if name.endswith(".toml") else "application/octet-stream"
            self._f.add_attachment(name, bytes(data), media_type=media)

        # schemas and channels
        proto = {n: self._f.add_schema(f"{schemas.PACKAGE}.{n}", "protobuf", schemas.PROTO_SCHEMA_DATA)
                 for n in ("Block", "Shape", "Event")}
        js = self._f.add_schema(schemas.JOINTSTATE_NAME, "ros2msg", schemas.JOINTSTATE_DEF)
        log = self._f.add_schema(schemas.LOG_NAME, "ros2msg", schemas.LOG_DEF)
        self._full_id = {}
        self._full_buf = {}
        for c in self.channels:
            self._full_id[c.name] = self._f.add_channel(
                f"/full/{c.name}", "protobuf", proto["Block"],
                {"fields": ",".join(c.fields), "unit": c.unit, "dtype": np.dtype(c.dtype).str})
            self._full_buf[c.name] = _ChunkBuffer()
        self._views = self._make_views()
        for v in self._views:
            v.channel_id = self._f.add_channel(v.topic, "cdr", js, {"names": ",".join(v.names)})
        self._shape_id = self._f.add_channel("/shape", "protobuf", proto["Shape"], {"unit": "m"})
        self._event_id = self._f.add_channel("/events", "protobuf", proto["Event"])
        self._log_id = self._f.add_channel("/log", "cdr", log)
        self._view_buf = _ChunkBuffer()
        self._sparse_buf = _ChunkBuffer()  # shapes and events: own chunks, so reading them is cheap
        self._build_frame()
        # a writer never closed (the simulator forgot, or died in Python) still gets its summary
        atexit.register(self._close_at_exit)
        if blueprint:
            from twin.runlog.blueprint import write_blueprint
            write_blueprint(self.path, self.channels, self.limits)

    # view streams ---------------------------------------------------------------------------
    def _make_views(self) -> list[_ViewTopic]:
        views = []
        for c in self.channels:
            unit = c.view_unit or c.unit
            for group, gfields in c.view_groups():
                cols = np.array([c.fields.index(f) for f in gfields])
                short = tuple(f[len(group) + 1:] if group and f.startswith(group + "_") else f for f in gfields)
                if c.envelope:
                    names = tuple(f"{f} {s}" for f in short for s in ("max", "min"))
                    views.append(_ViewTopic(c.view_topic(group), c.name, names, cols, "envelope",
                                            scale=c.view_scale))
                else:
                    names = tuple(f"{f} [{unit}]" for f in short)
                    views.append(_ViewTopic(c.view_topic(group), c.name, names, cols, "last",
                                            scale=c.view_scale))
                lim = self.limits.get(f"{c.name}/{group}" if group else c.name, self.limits.get(c.name))
                if lim is None:
                    continue
                topic = "/view/limits/" + c.view_topic(group)[len("/view/"):]
                names = ("+limit", "-limit")
                if isinstance(lim, str):
                    views.append(_ViewTopic(topic, lim, names, np.array([0]), "limit_ref", scale=c.view_scale))
                else:
                    lo, hi = (float(x) for x in lim)
                    views.append(_ViewTopic(topic, c.name, names, cols[:1], "limit_static", (hi, lo),
                                            scale=c.view_scale))
        return views

    def _build_frame(self) -> None:
        """Lay out one view frame: the Message records of every view topic for one window."""
        parts, off = [], 0
        for v in self._views:
            v.template = schemas.jointstate_template(v.names)
            v.frame_offset = off
            rec = message_record(v.channel_id, 0, 0, v.template.payload)
            parts.append(rec)
            off += len(rec)
        self._frame = np.frombuffer(b"".join(parts), np.uint8)
        self._frame_size = off
        self._head_off = np.array([v.frame_offset for v in self._views], np.int64)
        self._stamp_off = self._head_off + MESSAGE_HEAD + [v.template.stamp_offset for v in self._views]
        self._val_off = self._head_off + MESSAGE_HEAD + [v.template.values_offset for v in self._views]
        self._val_count = np.array([v.template.count for v in self._views], np.int64)
        self._val_start = np.concatenate([[0], np.cumsum(self._val_count)[:-1]]).astype(np.int64)
        self._nvalues = int(self._val_count.sum())
        self._view_ids = np.array([v.channel_id for v in self._views], np.int64)

    def _view_frames(self, tick0: int, stats: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """Encode the view messages of ``nw`` windows starting at ``tick0`` into the view buffer."""
        nw = len(next(iter(stats.values()))[0])
        if nw == 0 or not self._views:
            return
        values = np.empty((nw, self._nvalues))
        for v, c0 in zip(self._views, self._val_start):
            vals = values[:, c0:c0 + v.template.count]
            mx, mn, last = stats[v.channel]
            if v.stat == "envelope":
                vals[:, 0::2] = mx[:, v.columns] * v.scale
                vals[:, 1::2] = mn[:, v.columns] * v.scale
            elif v.stat == "last":
                vals[:] = last[:, v.columns] * v.scale
            elif v.stat == "limit_ref":
                ref = np.abs(last[:, 0]) * v.scale
                vals[:, 0], vals[:, 1] = ref, -ref
            else:
                vals[:, 0], vals[:, 1] = v.static[0] * v.scale, v.static[1] * v.scale
        t_ns = (tick0 + np.arange(nw, dtype=np.int64) * self.divider) * self.tick_ns
        seq = tick0 // self.divider + np.arange(nw, dtype=np.int64)
        buf = np.empty((nw, self._frame_size), np.uint8)
        fill_frames(buf, self._frame, self._head_off, self._stamp_off, self._val_off, self._val_start,
                    self._val_count, values.view(np.uint8), t_ns, seq)
        offsets = np.arange(nw)[:, None] * self._frame_size + self._head_off[None, :]
        ids = np.broadcast_to(self._view_ids, offsets.shape)
        times = np.broadcast_to(t_ns[:, None], offsets.shape)
        self._view_buf.add(buf.data, ids, times, offsets)

    # public API ----------------------------------------------------------------------------
    def append(self, first_tick: int, block: Mapping[str, np.ndarray]) -> None:
        """Log a block of consecutive ticks of every channel.

        Parameters
        ----------
        first_tick : int
            Tick index of row 0. Must continue the previous block (no gaps, no overlap).
        block : mapping of str to ndarray
            For every channel, an array ``(n, nfields)`` (or ``(n,)`` for one field) of
            values in the channel's SI unit; ``n`` is the same for all channels.

        Notes
        -----
        The arrays are copied before this returns, so the caller may reuse its
        preallocated buffers for the next block. Compression and file writes run on
        a background thread; this call only encodes (about 14 ms of CPU per simulated
        second for the standard channels, see ``python -m twin.runlog.bench``).
        """
        self._check_open()
        first_tick = int(first_tick)
        if self._next_tick is not None and first_tick != self._next_tick:
            raise ValueError(f"append: first_tick {first_tick} does not continue the log at {self._next_tick}")
        missing = set(self._by_name) - set(block)
        extra = set(block) - set(self._by_name)
        if missing or extra:
            raise ValueError(f"append: missing channels {sorted(missing)}, unknown channels {sorted(extra)}")
        arrays, n = {}, None
        for c in self.channels:
            a = np.asarray(block[c.name])
            if a.ndim == 1 and len(c.fields) == 1:
                a = a[:, None]
            if a.ndim != 2 or a.shape[1] != len(c.fields):
                raise ValueError(f"append: {c.name} has shape {a.shape}, expected (n, {len(c.fields)})")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(f"append: {c.name} has {a.shape[0]} rows, other channels {n}")
            arrays[c.name] = np.ascontiguousarray(a, dtype=np.dtype(c.dtype).newbyteorder("<"))
        if not n:
            return
        if self._first_tick is None:
            self._first_tick = self._pending_tick = first_tick
        self._next_tick = first_tick + n
        t_ns = first_tick * self.tick_ns

        # full-rate blocks, one chunk stream per channel
        for c in self.channels:
            a = arrays[c.name]
            head = schemas.block_head(first_tick, n, a.shape[1], a.dtype.str, a.nbytes)
            buf = self._full_buf[c.name]
            buf.add_message(self._full_id[c.name], t_ns, head + a.tobytes())
            if buf.size >= self.chunk_bytes:
                buf.flush_to(self._f)

        # view windows aligned on the first tick; carry the rest to the next block
        self._windows(arrays, final=False)
        if self._view_buf.size >= self.chunk_bytes:
            self._view_buf.flush_to(self._f)
            self._sparse_buf.flush_to(self._f)

    def _windows(self, arrays: Mapping[str, np.ndarray] | None, *, final: bool) -> None:
        d = self.divider
        rows = {}
        for c in self.channels:
            parts = [p for p in (self._pending.get(c.name), None if arrays is None else arrays[c.name])
                     if p is not None and len(p)]
            rows[c.name] = parts[0] if len(parts) == 1 else (np.concatenate(parts) if parts else None)
        some = next(iter(rows.values()))
        if some is None:
            return
        total = len(some)
        nw = total // d
        stats = {}
        for name, a in rows.items():
            stats[name] = envelope(a, d)
            self._pending[name] = a[nw * d:].copy()
        self._view_frames(self._pending_tick, stats)
        self._pending_tick += nw * d
        if final and total > nw * d:
            # a last, shorter window
            stats = {name: envelope(a, len(a)) for name, a in self._pending.items()}
            self._view_frames(self._pending_tick, stats)
            self._pending = {}

    def shape(self, tick: int, z_m, x_m, y_m) -> None:
        """Log the rotor deflection shape along the shaft.

        Parameters
        ----------
        tick : int
            Tick of the sample.
        z_m : ndarray (nnodes,)
            Axial node positions (m).
        x_m, y_m : ndarray (nnodes,)
            Lateral deflection of the nodes (m, rotor minus stator).
        """
        self._check_open()
        self._sparse_buf.add_message(self._shape_id, int(tick) * self.tick_ns,
                                     schemas.encode_shape(int(tick), z_m, x_m, y_m))

    def event(self, tick: int, kind: str, text: str, value: float = math.nan) -> None:
        """Log a discrete event.

        Parameters
        ----------
        tick : int
            Tick of the event.
        kind : str
            One of ``EVENT_KINDS``: touchdown_contact, current_limit, voltage_limit,
            fixed_point_overflow, scenario_step, fault.
        text : str
            Human-readable description.
        value : float
            Associated value in SI units (e.g. the current that hit the limit), or NaN.
        """
        self._check_open()
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind {kind!r} is not one of {EVENT_KINDS}")
        t_ns = int(tick) * self.tick_ns
        self._sparse_buf.add_message(self._event_id, t_ns, schemas.encode_event(int(tick), kind, str(text),
                                                                                float(value)))
        line = str(text) if math.isnan(value) else f"{text} (value={value:.6g})"
        self._sparse_buf.add_message(self._log_id, t_ns, schemas.encode_log(t_ns, _EVENT_LEVEL[kind], kind, line))

    def close(self, *, complete: bool = True, reason: str = "") -> None:
        """Flush everything, write the end record and the MCAP summary.

        Parameters
        ----------
        complete : bool
            Whether the run finished; recorded as ``twin.run.end: complete``.
        reason : str
            Why the run ended early, if it did.
        """
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self._close_at_exit)
        try:
            self._windows(None, final=True)
            for buf in self._full_buf.values():
                buf.flush_to(self._f)
            self._view_buf.flush_to(self._f)
            self._sparse_buf.flush_to(self._f)
            first = self._first_tick if self._first_tick is not None else 0
            last = self._next_tick if self._next_tick is not None else first
            self._f.add_metadata("twin.run.end", {"complete": "true" if complete else "false",
                                                  "reason": reason, "first_tick": str(first),
                                                  "end_tick": str(last), "ticks": str(last - first)})
            self._f.finish()
        finally:
            self._f.stop()
            self._stream.close()

    def _close_at_exit(self) -> None:
        if not self._closed:
            self.close(complete=False, reason="process exited without close()")

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: log is closed")

    def __enter__(self) -> "RunLogWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.close(complete=False, reason=f"{exc_type.__name__}: {exc}")
        return False
