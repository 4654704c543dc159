"""The protocol as PROTOCOL.md writes it: a controller side written from the page alone talks to the twin."""
from __future__ import annotations

import socket
import struct
import threading

import numpy as np

from .conftest import Collector, load


def crc32c(data: bytes) -> int:
    """Bitwise CRC32C (reflected 0x82F63B78), written from its definition (not the port's table)."""
    c = 0xFFFFFFFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = (c >> 1) ^ (0x82F63B78 if c & 1 else 0)
    return c ^ 0xFFFFFFFF


def test_crc32c_check_value_and_random_frames():
    from twin.hil.native import crc32c as port_crc
    from twin.hil.native import lib
    assert port_crc(b"123456789") == crc32c(b"123456789") == 0xE3069283
    rng = np.random.default_rng(1)
    for n in (0, 1, 7, 9, 52, 72, 1060):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert port_crc(data) == crc32c(data) == lib().hil_crc32c_table(data, n)   # instruction and table


def _frame(ftype: int, nonce: int, tick: int, payload: bytes, size: int) -> bytes:
    body = struct.pack("<IBBHIHHQ", 0x48424D41, 1, ftype, 0, nonce, size, 0, tick) + payload
    body += bytes(size - 4 - len(body))
    return body + struct.pack("<I", crc32c(body))


def _controller_from_the_page(sock: socket.socket, duty: tuple[int, int, int, int], answered: list):
    """HELLO -> HELLO_ACK, SAMPLE k -> DUTY k with fixed codes, STOP -> BYE; every field as PROTOCOL.md says."""
    regs = None
    nonce = 0
    while True:
        data, peer = sock.recvfrom(2048)
        magic, ver, ftype, _, fnonce, size, _, tick = struct.unpack_from("<IBBHIHHQ", data)
        assert magic == 0x48424D41 and ver == 1 and size == len(data)
        assert struct.unpack_from("<I", data, size - 4)[0] == crc32c(data[:-4])
        if ftype == 0x01:
            nonce = fnonce
            n, regs_crc = struct.unpack_from("<II", data, 24)
            regs = np.frombuffer(data, "<i8", n, 32).copy()
            from firmware_model import regmap as rm
            r0 = regs.copy()
            if getattr(rm, "R_ANGLE", -1) >= 0:
                r0[rm.R_ANGLE] = 0
            assert crc32c(r0.tobytes()) == regs_crc
            ack = struct.pack("<IIIIII", 0, regs_crc, 0, int(regs[0]), n, 1)
            sock.sendto(_frame(0x81, nonce, tick, ack, 52), peer)
        elif ftype == 0x03:
            cnt = struct.unpack_from("<I", data, 24)[0]
            idx = struct.unpack_from(f"<{cnt}I", data, 32)
            val = struct.unpack_from(f"<{cnt}q", data, 64)
            regs[list(idx)] = val
        elif ftype == 0x02:
            assert fnonce == nonce
            r0 = regs.copy()
            from firmware_model import regmap as rm
            if getattr(rm, "R_ANGLE", -1) >= 0:
                r0[rm.R_ANGLE] = 0
            payload = struct.pack("<Q4hHHI", tick, *duty, 0, 0, crc32c(r0.tobytes())) + bytes(20)
            sock.sendto(_frame(0x82, nonce, tick, payload, 72), peer)
            answered.append(tick)
        elif ftype == 0x04:
            sock.sendto(_frame(0x84, nonce, tick, struct.pack("<Q", len(answered)) + bytes(256), 292), peer)
            return


def test_a_controller_written_from_the_protocol_page():
    from twin.hil.port import PortSettings
    from twin.hil.runner import run_hil
    from twin.hil.url import parse_url
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(300)
    answered: list = []
    duty = (7, -7, 3, -3)
    th = threading.Thread(target=_controller_from_the_page, args=(sock, duty, answered), daemon=True)
    th.start()
    scn, rig = load("smoke.toml")
    col = Collector()
    res = run_hil(scn, rig, parse_url(f"udp://127.0.0.1:{sock.getsockname()[1]}"),
                  PortSettings(connect_s=120.0), log_writer=col, progress=False, max_ticks=400)
    th.join(30)
    sock.close()
    h = res.hil
    assert h["on_time"] == h["ticks"] == 400 and h["regs_mismatch"] == 0 and h["malformed"] == 0
    assert answered == list(range(400))
    np.testing.assert_array_equal(col.codes, np.tile(duty, (400, 1)))
    assert h["controller_goodbye"]["answers"] == 400
