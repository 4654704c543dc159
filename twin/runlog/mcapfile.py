"""A small MCAP file writer that accepts whole chunks of pre-built records.

The ``mcap`` package's ``Writer`` adds one message per Python call (a few
microseconds each), too slow for ~12,000 view messages per simulated second.
This writer keeps the same file structure (the record classes of
``mcap.records`` serialize every non-message record) but takes the
uncompressed body of a chunk as bytes built elsewhere with numpy, plus the
(channel, log_time, offset) of every message in it, and writes the Chunk
record, its MessageIndex records, and on :meth:`McapFile.finish` the summary
section (schemas, channels, statistics, chunk/attachment/metadata indexes,
summary offsets) and footer. Every chunk is flushed to the OS when written, so
a killed process leaves a file readable up to its last complete chunk.
"""
from __future__ import annotations

import queue
import struct
import threading
from typing import BinaryIO, Callable

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer,
                          Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
#: bytes of a Message record before its payload: opcode, length, channel, sequence, log, publish time
MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8


def message_record(channel_id: int, sequence: int, log_time_ns: int, payload: bytes) -> bytes:
    """Return one serialized Message record (opcode, length and body)."""
    return struct.pack("<BQHIQQ", Opcode.MESSAGE, MESSAGE_HEAD - 9 + len(payload), channel_id, sequence,
                       log_time_ns, log_time_ns) + payload


def message_dtype(payload_size: int) -> np.dtype:
    """Return an unaligned structured dtype laid out as a Message record head + payload."""
    return np.dtype({
        "names": ["opcode", "length", "channel", "sequence", "log_time", "publish_time", "payload"],
        "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8", ("u1", (payload_size,))],
        "offsets": [0, 1, 9, 11, 15, 23, 31],
        "itemsize": MESSAGE_HEAD + payload_size,
    })


class McapFile:
    """An MCAP file being written, chunk by chunk.

    Parameters
    ----------
    stream : binary file
        Open for writing, positioned at 0.
    compression : {"zstd", "lz4", ""}
        Chunk compression.
    level : int
        Compression level (zstd: 1..22, lz4: 0 = fast mode).
    threaded : bool
        Compress and write on a background thread (zstd and lz4 release the GIL), so
        the caller only pays for building the chunk bodies. Records are still written
        in call order; at most ``queue_chunks`` chunks wait in memory.
    """

    def __init__(self, stream: BinaryIO, *, compression: str = "zstd", level: int = 1,
                 profile: str = "", library: str = "twin.runlog", threaded: bool = True,
                 queue_chunks: int = 8):
        self._f = stream
        self._error: BaseException | None = None
        self._queue: queue.Queue | None = None
        if threaded:
            self._queue = queue.Queue(maxsize=queue_chunks)
            self._thread = threading.Thread(target=self._work, name="runlog-writer", daemon=True)
            self._thread.start()
        self.compression = compression
        if compression == "zstd":
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=level).compress
        elif compression == "lz4":
            import lz4.frame
            self._compress = lambda b: lz4.frame.compress(b, compression_level=level)
        elif compression == "":
            self._compress = bytes
        else:
            raise ValueError(f"compression must be 'zstd', 'lz4' or '', got {compression!r}")
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = Statistics(attachment_count=0, channel_count=0, channel_message_counts={},
                                 chunk_count=0, message_count=0, message_end_time=0,
                                 message_start_time=0, metadata_count=0, schema_count=0)
        self._any_message = False
        self._submit(lambda: (self._f.write(MAGIC), self._write(Header(profile=profile, library=library))))

    def _work(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            if self._error is None:
                try:
                    job()
                except BaseException as exc:  # re-raised in the caller's thread
                    self._error = exc

    def _submit(self, job: Callable[[], object]) -> None:
        if self._error is not None:
            raise RuntimeError(f"run-log writer thread failed: {self._error!r}") from self._error
        if self._queue is None:
            job()
        else:
            self._queue.put(job)

    def _write(self, record) -> int:
        """Serialize ``record`` at the current position; return its start offset."""
        b = RecordBuilder()
        record.write(b)
        pos = self._f.tell()
        self._f.write(b.end())
        return pos

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema (written at once, and again in the summary); return its id."""
        s = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(s)
        self._submit(lambda: self._write(s))
        self._stats.schema_count += 1
        return s.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict[str, str] | None = None) -> int:
        """Register a channel; return its id."""
        c = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                    metadata=dict(metadata or {}), schema_id=schema_id)
        self._channels.append(c)
        self._submit(lambda: self._write(c))
        self._stats.channel_count += 1
        self._stats.channel_message_counts[c.id] = 0
        return c.id

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """Write a Metadata record (outside any chunk)."""
        metadata = dict(metadata)
        self._submit(lambda: self._add_metadata(name, metadata))

    def _add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        pos = self._f.tell()
        self._write(Metadata(name=name, metadata=dict(metadata)))
        self._metadata_indexes.append(MetadataIndex(offset=pos, length=self._f.tell() - pos, name=name))
        self._stats.metadata_count += 1
        self._f.flush()

    def add_attachment(self, name: str, data: bytes, *, media_type: str = "application/octet-stream",
                       log_time_ns: int = 0) -> None:
        """Write an Attachment record (outside any chunk)."""
        self._submit(lambda: self._add_attachment(name, data, media_type, log_time_ns))

    def _add_attachment(self, name: str, data: bytes, media_type: str, log_time_ns: int) -> None:
        pos = self._f.tell()
        self._write(Attachment(create_time=log_time_ns, log_time=log_time_ns, name=name,
                               media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=pos, length=self._f.tell() - pos, create_time=log_time_ns, log_time=log_time_ns,
            data_size=len(data), name=name, media_type=media_type))
        self._stats.attachment_count += 1
        self._f.flush()

    def add_chunk(self, body, channel: np.ndarray, log_time: np.ndarray,
                  offset: np.ndarray) -> None:
        """Compress and write one chunk and its message indexes.

        Parameters
        ----------
        body : bytes or list of bytes-like
            Serialized Message records (uncompressed chunk content), or parts of it to
            concatenate. Parts must not be modified afterwards.
        channel, log_time, offset : ndarray (nmsg,)
            Channel id, log time (ns) and byte offset in ``body`` of every message.
        """
        if len(channel) == 0:
            return
        # joining the parts is a copy: done on the writer thread too
        self._submit(lambda: self._add_chunk(body if isinstance(body, bytes) else b"".join(body),
                                             channel, log_time, offset))

    def _add_chunk(self, body: bytes, channel: np.ndarray, log_time: np.ndarray, offset: np.ndarray) -> None:
        data = self._compress(body)
        t0, t1 = int(log_time.min()), int(log_time.max())
        start = self._f.tell()
        self._write(Chunk(compression=self.compression, data=data, message_start_time=t0,
                          message_end_time=t1, uncompressed_crc=0, uncompressed_size=len(body)))
        chunk_end = self._f.tell()
        # message indexes, one per channel present, entries sorted by log time
        index_offsets: dict[int, int] = {}
        order = np.lexsort((offset, log_time, channel))
        ch_sorted = channel[order]
        entries = np.empty((len(order), 2), "<u8")
        entries[:, 0] = log_time[order]
        entries[:, 1] = offset[order]
        ids, first = np.unique(ch_sorted, return_index=True)
        bounds = list(first) + [len(order)]
        parts = []
        pos = chunk_end
        for k, cid in enumerate(ids):
            e = entries[bounds[k]:bounds[k + 1]].tobytes()
            rec = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(e), int(cid), len(e)) + e
            index_offsets[int(cid)] = pos
            pos += len(rec)
            parts.append(rec)
            self._stats.channel_message_counts[int(cid)] += bounds[k + 1] - bounds[k]
        self._f.write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            chunk_length=chunk_end - start, chunk_start_offset=start, compression=self.compression,
            compressed_size=len(data), message_end_time=t1, message_index_length=pos - chunk_end,
            message_index_offsets=index_offsets, message_start_time=t0, uncompressed_size=len(body)))
        s = self._stats
        s.message_start_time = t0 if not self._any_message else min(s.message_start_time, t0)
        s.message_end_time = t1 if not self._any_message else max(s.message_end_time, t1)
        self._any_message = True
        s.message_count += len(channel)
        s.chunk_count += 1
        self._f.flush()

    def finish(self) -> None:
        """Write data end, the summary section and the footer; wait for the writer thread."""
        self._submit(self._finish)
        self.join()

    def join(self) -> None:
        """Wait until every submitted record is written (stops the writer thread)."""
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._queue = None
        if self._error is not None:
            raise RuntimeError(f"run-log writer thread failed: {self._error!r}") from self._error

    def stop(self) -> None:
        """Stop the writer thread after the records already submitted (never raises)."""
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._queue = None

    def _finish(self) -> None:
        self._write(DataEnd(data_section_crc=0))
        summary_start = self._f.tell()
        offsets: list[SummaryOffset] = []
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [self._stats]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        for opcode, records in groups:
            if not records:
                continue
            g0 = self._f.tell()
            for r in records:
                self._write(r)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=g0, group_length=self._f.tell() - g0))
        offset_start = self._f.tell()
        for o in offsets:
            self._write(o)
        self._write(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=0))
        self._f.write(MAGIC)
        self._f.flush()
