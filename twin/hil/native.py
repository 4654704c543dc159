"""Build (once, cached) and load the C side of the HIL port (``native/hilport.c``).

The library is compiled with the system C compiler (``$CC`` or ``cc``/``gcc``) into a cache folder
keyed by the source's hash and the compiler's version, written atomically (build in a temporary
folder, then rename), so two processes that build at once do not see a half-written library.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

from twin.errors import InputError

SOURCE = Path(__file__).resolve().parent / "native" / "hilport.c"
CFLAGS = ("-O2", "-fPIC", "-shared", "-Wall")
LIB_NAME = "libhilport.so"
I64 = ctypes.c_int64


def find_cc() -> str:
    """Path of the C compiler; InputError naming how to get one."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise InputError("cc", "(C compiler)", "not found; the HIL port is compiled with it on first use "
                                          "(Debian: apt-get install gcc, or set CC)")


def _cache_root() -> Path:
    return Path(os.environ.get("AMB_TWIN_HIL_BUILD", Path(tempfile.gettempdir()) / "amb-twin-hil"))


def build() -> Path:
    """Compile ``hilport.c`` if its cached build is missing; returns the library's path."""
    cc = find_cc()
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.encode())
    h.update(" ".join(CFLAGS).encode())
    out = _cache_root() / h.hexdigest()[:16]
    lib = out / LIB_NAME
    if lib.exists():
        return lib
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="build-", dir=out.parent))
    res = subprocess.run([cc, *CFLAGS, "-o", str(work / LIB_NAME), str(SOURCE)], capture_output=True, text=True)
    if res.returncode != 0:
        shutil.rmtree(work, ignore_errors=True)
        raise RuntimeError(f"compiling {SOURCE.name} failed:\n{res.stderr.strip()}")
    try:
        work.rename(out)
    except OSError:  # another process finished first
        shutil.rmtree(work, ignore_errors=True)
    return lib


@lru_cache(maxsize=1)
def lib() -> ctypes.CDLL:
    """The loaded library with its functions' signatures declared."""
    so = ctypes.CDLL(str(build()))
    p = ctypes.c_void_p
    so.hil_crc32c.argtypes, so.hil_crc32c.restype = [ctypes.c_char_p, I64], ctypes.c_uint32
    so.hil_crc32c_table.argtypes, so.hil_crc32c_table.restype = [ctypes.c_char_p, I64], ctypes.c_uint32
    so.hil_now_ns.argtypes, so.hil_now_ns.restype = [], I64
    so.hil_port_open.argtypes = [p, ctypes.c_char_p, ctypes.c_char_p, p, ctypes.c_char_p]
    so.hil_port_open.restype = I64
    so.hil_port_step.argtypes, so.hil_port_step.restype = [I64] * 6, I64
    so.hil_port_stats.argtypes, so.hil_port_stats.restype = [I64, p], None
    so.hil_port_stop.argtypes, so.hil_port_stop.restype = [I64, p, I64], I64
    so.hil_port_trace.argtypes, so.hil_port_trace.restype = [I64, p, p, I64], None
    so.hil_port_ping.argtypes, so.hil_port_ping.restype = [I64, I64, p, I64], I64
    so.hil_port_close.argtypes, so.hil_port_close.restype = [I64], None
    so.hil_serve.argtypes = [p, ctypes.c_char_p, p, I64, I64, p, p, ctypes.c_char_p]
    so.hil_serve.restype = I64
    so.hil_probe_pacing.argtypes, so.hil_probe_pacing.restype = [I64, I64, I64, p, p], I64
    return so


def crc32c(data: bytes) -> int:
    """CRC32C (Castagnoli, reflected 0x82F63B78, init and final xor 0xFFFFFFFF) of ``data``, as the port computes it."""
    return int(lib().hil_crc32c(data, len(data)))
