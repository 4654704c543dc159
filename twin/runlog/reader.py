"""Read run logs back (through the ``mcap`` library) for analysis and tests.

Complete logs are read through their chunk index, so a channel's chunks are the
only ones decompressed. A log without summary (the writing process was killed)
is scanned from the start and read up to its last complete chunk.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk

from twin.checks import check_input_file
from twin.errors import InputError
from twin.runlog import schemas

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class LogInfo:
    """What a log says about itself.

    Attributes
    ----------
    complete : bool
        True only if the writer closed the log after a finished run.
    indexed : bool
        True if the file has its summary (false for a killed writer).
    metadata : dict of str to dict
        MCAP metadata records by name (``twin.run``, ``twin.units``, ...).
    attachments : dict of str to bytes
        Attached files by name.
    channels : dict of str to dict
        Per logged channel: fields, unit, dtype, groups, envelope, view_unit, view_scale.
    topics : list of str
        Every MCAP topic.
    tick_ns : int
        Duration of a tick (ns).
    """

    complete: bool
    indexed: bool
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    topics: list = field(default_factory=list)
    tick_ns: int = 25_000

    def channel_objects(self) -> list:
        """The logged channels as ``Channel`` objects, in logging order."""
        from twin.runlog.writer import Channel
        return [Channel.from_json(json.dumps(c)) for c in self.channels.values()]

    def limits(self) -> dict:
        """The ``limits`` the log was written with."""
        return {k: json.loads(v) for k, v in self.metadata.get("twin.limits", {}).items()}


def _scan(path, *, chunks: bool = True):
    """Yield every record of a possibly truncated MCAP file.

    With ``chunks`` the messages are taken out of their chunks (decompressing them);
    without, chunks are skipped, which is enough for metadata, attachments and channels.
    """
    with open(path, "rb") as f:
        records = StreamReader(f, skip_magic=False, emit_chunks=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception:  # a truncated tail: stop at the last complete record
                return
            if isinstance(rec, Chunk):
                if not chunks:
                    continue
                try:
                    yield from breakup_chunk(rec)
                except Exception:  # a chunk cut short cannot be decompressed
                    return
            else:
                yield rec


def _indexed(path) -> bool:
    try:
        with open(path, "rb") as f:
            make_reader(f).get_summary()
        return True
    except Exception:
        return False


def log_info(path) -> LogInfo:
    """Return metadata, attachments, channels and completeness of a log."""
    path = Path(path)
    info = LogInfo(complete=False, indexed=_indexed(path))
    if info.indexed:
        # through the summary's indexes: no chunk is read
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            info.topics = [c.topic for c in sorted(summary.channels.values(), key=lambda c: c.id)]
            for m in reader.iter_metadata():
                info.metadata[m.name] = dict(m.metadata)
            for a in reader.iter_attachments():
                info.attachments[a.name] = bytes(a.data)
    else:
        for rec in _scan(path, chunks=False):
            if isinstance(rec, Metadata):
                info.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                info.attachments[rec.name] = bytes(rec.data)
            elif isinstance(rec, Channel) and rec.topic not in info.topics:
                info.topics.append(rec.topic)
    info.channels = {k: json.loads(v) for k, v in info.metadata.get("twin.channels", {}).items()}
    info.tick_ns = int(info.metadata.get("twin.run", {}).get("tick_ns", 25_000))
    info.complete = info.metadata.get("twin.run.end", {}).get("complete") == "true"
    return info


def _messages(path, topics: set[str], end_ns: int | None = None, start_ns: int | None = None):
    """Yield ``(topic, log_time, data)`` of ``topics``, in log-time order where indexed."""
    if _indexed(path):
        with open(path, "rb") as f:
            for _, ch, msg in make_reader(f).iter_messages(topics=sorted(topics), starting_at=start_ns,
                                                           ending_before=end_ns):
                yield ch.topic, msg.log_time, msg.data
        return
    ids: dict[int, str] = {}
    out = []
    for rec in _scan(path):
        if isinstance(rec, Channel):
            ids[rec.id] = rec.topic
        elif isinstance(rec, Message) and ids.get(rec.channel_id) in topics:
            if (end_ns is None or rec.log_time < end_ns) and (start_ns is None or rec.log_time >= start_ns):
                out.append((rec.log_time, ids[rec.channel_id], rec.data))
    out.sort(key=lambda r: r[0])
    for t, topic, data in out:
        yield topic, t, data


def _ticks(t_s: float | None, tick_ns: int) -> int | None:
    return None if t_s is None else int(round(t_s * 1e9 / tick_ns))


def read_log(path, channel: str, t_from: float | None = None, t_to: float | None = None):
    """Read one full-rate channel.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` log.
    channel : str
        Channel name (e.g. ``"deflection"``).
    t_from, t_to : float, optional
        Time window (s from the start of the run), ``[t_from, t_to)``.

    Returns
    -------
    ticks : ndarray of int64 (n,)
        Tick of every row.
    values : ndarray (n, nfields)
        Values in the channel's SI unit and stored dtype.
    """
    info = log_info(path)
    if channel not in info.channels:
        raise KeyError(f"{path}: no channel {channel!r}; channels are {sorted(info.channels)}")
    meta = info.channels[channel]
    k0, k1 = _ticks(t_from, info.tick_ns), _ticks(t_to, info.tick_ns)
    ticks, values = [], []
    for _, _, data in _messages(path, {f"/full/{channel}"}, None if k1 is None else k1 * info.tick_ns):
        b = schemas.Block.FromString(data)
        a = np.frombuffer(b.data, np.dtype(b.dtype)).reshape(b.tick_count, b.field_count)
        t = b.first_tick + np.arange(b.tick_count, dtype=np.int64)
        keep = np.ones(len(t), bool)
        if k0 is not None:
            keep &= t >= k0
        if k1 is not None:
            keep &= t < k1
        if keep.any():
            ticks.append(t[keep])
            values.append(a[keep])
    if not ticks:
        return np.zeros(0, np.int64), np.zeros((0, len(meta["fields"])), np.dtype(meta["dtype"]))
    return np.concatenate(ticks), np.concatenate(values)


def read_view(path, topic: str):
    """Read a view (JointState) topic; return ``(log_time_ns (n,), names, values (n, k))``."""
    times, rows, names = [], [], ()
    for _, t, data in _messages(path, {topic}):
        _, names, v = schemas.decode_jointstate(data)
        times.append(t)
        rows.append(v)
    return np.array(times, np.int64), names, (np.array(rows) if rows else np.zeros((0, len(names))))


def read_events(path) -> list[dict]:
    """Return every event as a dict with ``tick``, ``kind``, ``text``, ``value``."""
    return read_events_and_shapes(path, shapes=False)[0]


def read_shapes(path):
    """Return the logged deflection shapes: ``(ticks (n,), z_m (n, nn), x_m (n, nn), y_m (n, nn))``."""
    return read_events_and_shapes(path, events=False)[1]


def read_events_and_shapes(path, *, events: bool = True, shapes: bool = True):
    """Events (as :func:`read_events`) and shapes (as :func:`read_shapes`) in one pass over their chunks.

    They share chunks with the text log, so reading both at once decompresses those chunks once.
    """
    out = []
    ticks, z, x, y = [], [], [], []
    topics = ({"/events"} if events else set()) | ({"/shape"} if shapes else set())
    for topic, _, data in _messages(path, topics):
        if topic == "/events":
            e = schemas.Event.FromString(data)
            out.append({"tick": e.tick, "kind": e.kind, "text": e.text, "value": e.value})
        else:
            s = schemas.Shape.FromString(data)
            ticks.append(s.tick)
            z.append(list(s.z_m))
            x.append(list(s.x_m))
            y.append(list(s.y_m))
    return out, (np.array(ticks, np.int64), np.array(z), np.array(x), np.array(y))


#: longest block ``iter_blocks`` expects (10 s at 40 kHz; the simulator appends 0.1 s blocks)
BLOCK_LOOKBACK_TICKS = 400_000


def iter_blocks(path, channels, t_from: float | None = None, t_to: float | None = None):
    """Read several full-rate channels block by block, in tick order.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` log.
    channels : sequence of str
        Channel names; every ``append`` of the writer logged one block of each.
    t_from, t_to : float, optional
        Time window (s from the start of the run), ``[t_from, t_to)``.

    Yields
    ------
    first_tick : int
        Tick of row 0 of the block.
    arrays : dict of str to ndarray (n, nfields)
        The block of every channel (SI unit, stored dtype), the same ``n`` for all.
    """
    info = log_info(path)
    missing = [c for c in channels if c not in info.channels]
    if missing:
        raise KeyError(f"{path}: no channels {missing}; channels are {sorted(info.channels)}")
    k0, k1 = _ticks(t_from, info.tick_ns), _ticks(t_to, info.tick_ns)
    topics = {f"/full/{c}": c for c in channels}
    # a block is stamped with its first tick: start up to BLOCK_LOOKBACK_TICKS before t_from
    start_ns = None if k0 is None else max(0, k0 - BLOCK_LOOKBACK_TICKS) * info.tick_ns
    pending: dict[int, dict[str, np.ndarray]] = {}
    for topic, _, data in _messages(path, set(topics), None if k1 is None else k1 * info.tick_ns, start_ns):
        b = schemas.Block.FromString(data)
        a = np.frombuffer(b.data, np.dtype(b.dtype)).reshape(b.tick_count, b.field_count)
        row = pending.setdefault(b.first_tick, {})
        row[topics[topic]] = a
        if len(row) < len(channels):
            continue
        del pending[b.first_tick]
        lo = 0 if k0 is None else max(0, k0 - b.first_tick)
        hi = b.tick_count if k1 is None else min(b.tick_count, k1 - b.first_tick)
        if hi > lo:
            yield b.first_tick + lo, {c: row[c][lo:hi] for c in channels}


def check_run_log(path: str | Path, key: str = "LOG"):
    """Check that ``path`` is a run log written by ``twin run``; return its ``LogInfo``.

    A log cut short after its header (a killed run) is accepted: it is read
    up to its last complete chunk. Refused: not an MCAP file, an MCAP file
    that ends inside its header (e.g. only the 8-byte magic), one without
    the ``twin.run`` record or without any logged channel.
    """
    p = check_input_file(path, key)
    with p.open("rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise InputError(str(p), key, "not an MCAP file (bad magic)")
    info = log_info(p)
    if "twin.run" not in info.metadata:
        raise InputError(str(p), key, f"MCAP file of {p.stat().st_size} bytes without the twin.run header record: "
                                      "truncated before its header, or not written by twin run")
    if not info.channels:
        raise InputError(str(p), key, "run log without any channel (truncated inside its header)")
    return info
