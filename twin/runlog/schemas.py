"""Message schemas of a run log, built in Python (no ``protoc`` needed).

Two families of schemas are used, each chosen for what reads it:

* **protobuf** ``twin.runlog.Block``, ``Shape``, ``Event``: exact analysis data.
  The descriptors are built as a ``FileDescriptorProto`` at import time and
  stored in the MCAP schema record as a serialized ``FileDescriptorSet``,
  which is what protobuf-aware MCAP readers (Rerun, Foxglove,
  ``mcap-protobuf-support``) expect.
* **ROS 2** ``sensor_msgs/msg/JointState`` and ``rcl_interfaces/msg/Log``
  (CDR encoded): the decimated view streams and the event log. Rerun's MCAP
  importer turns JointState into ``Scalars`` with ``SeriesLines`` names (one
  plotted line per name) and Log into ``TextLog`` without any blueprint
  mapping, which custom protobuf structs would need. JointState is used as a
  generic "named float64 vector" here; only its ``position`` array is filled.

The CDR payloads of the view streams have a fixed layout for a given list of
names, so :func:`jointstate_template` returns a byte template plus the
offsets of the fields that change; the writer fills many messages at once
with numpy instead of encoding them one by one.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "twin.runlog"
PROTO_FILE = "twin/runlog/runlog.proto"


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """Return the ``FileDescriptorProto`` of the run-log protobuf messages."""
    F = descriptor_pb2.FieldDescriptorProto
    fdp = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3")

    def add(msg_name: str, fields: list[tuple[str, int, int, int]]) -> None:
        msg = fdp.message_type.add(name=msg_name)
        for name, number, ftype, label in fields:
            msg.field.add(name=name, number=number, type=ftype, label=label)

    opt, rep = F.LABEL_OPTIONAL, F.LABEL_REPEATED
    # one block of consecutive ticks of one channel, row-major (tick_count, field_count)
    add("Block", [
        ("first_tick", 1, F.TYPE_INT64, opt),
        ("tick_count", 2, F.TYPE_UINT32, opt),
        ("field_count", 3, F.TYPE_UINT32, opt),
        ("dtype", 4, F.TYPE_STRING, opt),
        ("data", 5, F.TYPE_BYTES, opt),
    ])
    # rotor deflection shape along the shaft at one tick
    add("Shape", [
        ("tick", 1, F.TYPE_INT64, opt),
        ("z_m", 2, F.TYPE_DOUBLE, rep),
        ("x_m", 3, F.TYPE_DOUBLE, rep),
        ("y_m", 4, F.TYPE_DOUBLE, rep),
    ])
    # a discrete event (touchdown contact, limit hit, scenario step, ...)
    add("Event", [
        ("tick", 1, F.TYPE_INT64, opt),
        ("kind", 2, F.TYPE_STRING, opt),
        ("text", 3, F.TYPE_STRING, opt),
        ("value", 4, F.TYPE_DOUBLE, opt),
    ])
    return fdp


_FDP = _file_descriptor()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_FDP)

#: serialized ``FileDescriptorSet``: the MCAP schema data of every protobuf schema
PROTO_SCHEMA_DATA = descriptor_pb2.FileDescriptorSet(file=[_FDP]).SerializeToString()

Block = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.Block"))
Shape = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.Shape"))
Event = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.Event"))

def _varint(v: int) -> bytes:
    v &= (1 << 64) - 1  # negative int64 as two's complement, like protobuf
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def block_head(first_tick: int, tick_count: int, field_count: int, dtype: str, nbytes: int) -> bytes:
    """Serialized ``Block`` fields 1-4 and the tag and length of ``data``; the raw data follows.

    Lets the writer append a block's array bytes without another copy through the
    protobuf library; the result parses as a ``Block`` (checked by the tests).
    """
    d = dtype.encode()
    return (b"\x08" + _varint(first_tick) + b"\x10" + _varint(tick_count) + b"\x18" + _varint(field_count)
            + b"\x22" + _varint(len(d)) + d + b"\x2a" + _varint(nbytes))


def _pb_bytes(field: int, data: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(data)) + data


def encode_event(tick: int, kind: str, text: str, value: float) -> bytes:
    """Serialized ``Event`` (hand-encoded: the writer's hot path for frequent events)."""
    return (b"\x08" + _varint(tick) + _pb_bytes(2, kind.encode()) + _pb_bytes(3, text.encode())
            + b"\x21" + struct.pack("<d", value))


def encode_shape(tick: int, z_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> bytes:
    """Serialized ``Shape`` with packed repeated doubles (hand-encoded)."""
    return (b"\x08" + _varint(tick) + _pb_bytes(2, np.asarray(z_m, "<f8").tobytes())
            + _pb_bytes(3, np.asarray(x_m, "<f8").tobytes()) + _pb_bytes(4, np.asarray(y_m, "<f8").tobytes()))


JOINTSTATE_NAME = "sensor_msgs/msg/JointState"
LOG_NAME = "rcl_interfaces/msg/Log"

_TIME_DEF = """================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
_HEADER_DEF = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
"""
JOINTSTATE_DEF = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
    + _HEADER_DEF + _TIME_DEF
).encode()
LOG_DEF = (
    "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
    "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\n"
    "string function\nuint32 line\n" + _TIME_DEF
).encode()

LOG_INFO, LOG_WARN, LOG_ERROR = 20, 30, 40


class _Cdr:
    """Minimal little-endian CDR encoder (ROS 2 ``CDR_LE``)."""

    def __init__(self) -> None:
        self.b = bytearray(b"\x00\x01\x00\x00")  # encapsulation header

    def align(self, n: int) -> None:
        # alignment is relative to the end of the encapsulation header
        self.b.extend(b"\x00" * (-(len(self.b) - 4) % n))

    def u8(self, v: int) -> None:
        self.b.append(v)

    def u32(self, v: int) -> None:
        self.align(4)
        self.b.extend(struct.pack("<I", v))

    def time(self, ns: int) -> int:
        """Write a ``builtin_interfaces/Time``; return the byte offset of ``sec``."""
        self.align(4)
        off = len(self.b)
        self.b.extend(struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000))
        return off

    def string(self, s: str) -> None:
        e = s.encode() + b"\x00"
        self.u32(len(e))
        self.b.extend(e)


@dataclass(frozen=True)
class JointStateTemplate:
    """Fixed CDR layout of a JointState with given names.

    Attributes
    ----------
    payload : bytes
        CDR payload with zero stamp and zero values.
    stamp_offset : int
        Byte offset of ``header.stamp.sec`` (int32; ``nanosec`` uint32 follows).
    values_offset : int
        Byte offset of the first float64 of ``position``.
    count : int
        Number of names and position values.
    """

    payload: bytes
    stamp_offset: int
    values_offset: int
    count: int


def jointstate_template(names: tuple[str, ...]) -> JointStateTemplate:
    """Return the fixed CDR layout of a JointState carrying ``names``."""
    c = _Cdr()
    stamp = c.time(0)
    c.string("")  # frame_id
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.u32(len(names))
    c.align(8)
    values = len(c.b)
    c.b.extend(b"\x00" * (8 * len(names)))
    c.u32(0)  # velocity
    c.u32(0)  # effort
    return JointStateTemplate(bytes(c.b), stamp, values, len(names))


def encode_jointstate(t_ns: int, names: tuple[str, ...], values: np.ndarray) -> bytes:
    """Encode one JointState (slow path, for tests and rare messages)."""
    tpl = jointstate_template(names)
    b = bytearray(tpl.payload)
    b[tpl.stamp_offset:tpl.stamp_offset + 8] = struct.pack("<iI", t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    b[tpl.values_offset:tpl.values_offset + 8 * tpl.count] = np.asarray(values, "<f8").tobytes()
    return bytes(b)


def decode_jointstate(data: bytes) -> tuple[int, tuple[str, ...], np.ndarray]:
    """Decode a JointState written by this module; return (stamp ns, names, position)."""
    pos = 4

    def align(n: int) -> None:
        nonlocal pos
        pos += -(pos - 4) % n

    def u32() -> int:
        nonlocal pos
        align(4)
        (v,) = struct.unpack_from("<I", data, pos)
        pos += 4
        return v

    def string() -> str:
        nonlocal pos
        n = u32()
        s = data[pos:pos + n - 1].decode()
        pos += n
        return s

    align(4)
    sec, nsec = struct.unpack_from("<iI", data, pos)
    pos += 8
    string()
    names = tuple(string() for _ in range(u32()))
    n = u32()
    align(8)
    values = np.frombuffer(data, "<f8", n, pos).copy()
    return sec * 1_000_000_000 + nsec, names, values


def _cdr_string(s: str, pos: int) -> tuple[bytes, int]:
    """CDR string at payload offset ``pos`` (after the encapsulation header): padding, length, bytes."""
    e = s.encode() + b"\x00"
    pad = -pos % 4
    out = b"\x00" * pad + struct.pack("<I", len(e)) + e
    return out, pos + len(out)


def encode_log(t_ns: int, level: int, name: str, text: str) -> bytes:
    """Encode one ``rcl_interfaces/msg/Log`` (CDR): stamp, level, name, msg, file, function, line."""
    parts = [b"\x00\x01\x00\x00", struct.pack("<iIB", t_ns // 1_000_000_000, t_ns % 1_000_000_000, level)]
    pos = 9
    for s in (name, text, "", ""):
        b, pos = _cdr_string(s, pos)
        parts.append(b)
    parts.append(b"\x00" * (-pos % 4) + b"\x00\x00\x00\x00")  # line = 0
    return b"".join(parts)
