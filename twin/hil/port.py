"""The twin's side of the HIL port: open, handshake, the per-tick hook, statistics, stop.

:class:`TwinPort` opens the transport, runs the handshake (the first register set and its CRC32C,
a random session nonce) and hands the simulator's kernel ``[address of hil_port_step, handle]``
for ``SimData.ext_ctrl`` (:mod:`twin.sim.extctrl`); the kernel then calls the C port once per
tick in place of the built-in firmware. What a tick does, which answer applies to which tick and
what the watchdog does are in ``PROTOCOL.md``.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from firmware_model import regmap as rm
from twin.errors import InputError
from twin.hil import native
from twin.hil.url import Url

MODES = ("lockstep", "soft", "strict")
PERIOD_NS = 25_000              # the 40 kHz main cycle
#: lockstep: give the core away (sched_yield) after this many empty polls; on a shared machine this was
#: faster than pure spinning (hil-bench over shm at load 6: 35,100 ticks/s against 24,900 spinning, 19,500
#: yielding every 256 polls); a paced run never yields
LOCKSTEP_SPIN_YIELD = 16
NHIST = 32

#: field order of ``port_config`` in hilport.c (all int64)
CONFIG_FIELDS = ("mode", "period_ns", "answer_budget_ns", "lockstep_timeout_ns", "vanish_ns", "connect_ns",
                 "hold_ticks", "trip_ticks", "max_misses", "max_late_ticks", "late_start_ns", "nreg", "start_tick",
                 "angle_reg", "spin_yield", "udp", "port", "bind_port", "ncounter")
#: scalar fields of ``port_stats`` in hilport.c (all int64), then the histograms
STAT_FIELDS = ("ticks", "on_time", "late", "missing", "stale", "duplicate", "malformed", "bad_crc",
               "wrong_session", "wrong_sender", "future", "deadline_misses", "late_starts", "overruns",
               "longest_miss_run", "watchdog_trips", "rearms", "holds", "zeroed", "reg_frames", "reg_writes",
               "regs_mismatch", "tx_full", "min_headroom_ns", "max_lateness_ns", "max_compute_ns",
               "max_latency_ns", "sum_latency_ns", "n_latency", "stop_reason", "stop_tick", "first_trip_tick",
               "ctrl_status_faults", "tripped_ticks")
HISTS = ("h_lateness", "h_compute", "h_latency")
STOP_REASONS = ("", "strict miss limit", "controller lost", "controller said goodbye")
#: bits of the per-tick trace (hilport.c TR_*)
TRACE_FLAGS = {"on_time": 1, "late": 2, "held": 4, "zeroed": 8, "tripped": 16, "late_start": 32,
               "deadline_miss": 64}


def angle_register() -> int:
    """Index of the encoder-angle register (sent in each SAMPLE, not as a register write), -1 if none."""
    return int(getattr(rm, "R_ANGLE", -1))


class _Config(ctypes.Structure):
    _fields_ = [(f, ctypes.c_int64) for f in CONFIG_FIELDS]


class _Stats(ctypes.Structure):
    _fields_ = ([(f, ctypes.c_int64) for f in STAT_FIELDS] + [("age", ctypes.c_int64 * 8)]
                + [(h, ctypes.c_int64 * NHIST) for h in HISTS])


@dataclass(frozen=True)
class PortSettings:
    """How the twin's side paces, waits and guards (SI: seconds; ticks of 25 us).

    Attributes
    ----------
    mode : {"lockstep", "soft", "strict"}
    answer_budget_s : float
        soft/strict: an answer must arrive within this time after its sample was sent
        (default 20 us: the 25 us period less 5 us for the twin's own tick).
    lockstep_timeout_s : float
        lockstep: a tick whose answer has not come after this long counts as missing.
    vanish_s : float
        no valid frame for this long: the controller is lost, the run ends (exit 2).
    connect_s : float
        the handshake's time-out.
    hold_ticks : int
        missing answers hold the last duty this many ticks, then the duty is zero.
    trip_ticks : int
        this many missing answers in a row trip the amplifier (40 = 1 ms).
    max_misses : int
        strict: the run stops at deadline miss number ``max_misses + 1``.
    max_late_ticks : int
        an answer up to this many ticks old is applied late (at the next PWM update); older is stale.
    late_start_s : float
        soft/strict: a tick that starts later than this after its deadline counts as a late start.
    """
    mode: str = "lockstep"
    answer_budget_s: float = 20e-6
    lockstep_timeout_s: float = 0.5
    vanish_s: float = 2.0
    connect_s: float = 5.0
    hold_ticks: int = 2
    trip_ticks: int = 40
    max_misses: int = 0
    max_late_ticks: int = 1
    late_start_s: float = 1e-6


class TwinPort:
    """The twin's end of a HIL connection (one run)."""

    def __init__(self, url: Url, regs: np.ndarray, settings: PortSettings, *, start_tick: int = 0,
                 bind: str = "127.0.0.1", bind_port: int = 0, angle_reg: int = -1):
        if settings.mode not in MODES:
            raise InputError("--mode", settings.mode, f"one of {', '.join(MODES)}")
        self.url, self.settings = url, settings
        self.regs = np.ascontiguousarray(regs, np.int64)
        lib = native.lib()
        ns = lambda s: int(round(s * 1e9))  # noqa: E731
        cfg = _Config(mode=MODES.index(settings.mode), period_ns=PERIOD_NS, answer_budget_ns=ns(settings.answer_budget_s),
                      lockstep_timeout_ns=ns(settings.lockstep_timeout_s), vanish_ns=ns(settings.vanish_s),
                      connect_ns=ns(settings.connect_s), hold_ticks=settings.hold_ticks,
                      trip_ticks=settings.trip_ticks, max_misses=settings.max_misses,
                      max_late_ticks=settings.max_late_ticks, late_start_ns=ns(settings.late_start_s),
                      nreg=self.regs.shape[0], start_tick=start_tick, angle_reg=angle_reg,
                      spin_yield=LOCKSTEP_SPIN_YIELD if settings.mode == "lockstep" else 0, udp=int(url.scheme == "udp"),
                      port=url.port, bind_port=bind_port, ncounter=rm.NCOUNTER)
        err = ctypes.create_string_buffer(256)
        target = (url.name if url.scheme == "shm" else url.host).encode()
        self.handle = lib.hil_port_open(ctypes.byref(cfg), target, bind.encode(),
                                        self.regs.ctypes.data, err)
        if not self.handle:
            raise ConnectionError(err.value.decode(errors="replace"))
        self.bye_counters: np.ndarray | None = None
        self.bye_answers: int | None = None

    def hook(self) -> np.ndarray:
        """``[address of hil_port_step, handle]`` for ``SimData.ext_ctrl[:2]``."""
        addr = ctypes.cast(native.lib().hil_port_step, ctypes.c_void_p).value
        return np.array([addr, self.handle], np.int64)

    def stats(self) -> dict:
        """The port's counters and histograms so far (ints; histograms as lists of 32 log2 bins in ns)."""
        s = _Stats()
        native.lib().hil_port_stats(self.handle, ctypes.byref(s))
        out = {f: int(getattr(s, f)) for f in STAT_FIELDS}
        out["age"] = list(s.age)
        for h in HISTS:
            out[h] = list(getattr(s, h))
        return out

    def trace(self, flags: np.ndarray | None, latency_ns: np.ndarray | None) -> None:
        """Let the port write each tick's flags (int16, ``TRACE_FLAGS``) and answer latency (int32 ns)
        into these arrays at index ``(tick - start) % len`` (None: no trace)."""
        self._trace = (flags, latency_ns)  # keep them alive while the port writes into them
        if flags is None:
            native.lib().hil_port_trace(self.handle, None, None, 0)
        else:
            native.lib().hil_port_trace(self.handle, flags.ctypes.data, latency_ns.ctypes.data, flags.shape[0])

    def ping(self, n: int = 2000, timeout_s: float = 0.05) -> np.ndarray:
        """Round-trip times (s) of ``n`` PING frames (NaN: lost); the controller's state is untouched."""
        rtt = np.zeros(n, np.int64)
        native.lib().hil_port_ping(self.handle, n, rtt.ctypes.data, int(timeout_s * 1e9))
        return np.where(rtt >= 0, rtt * 1e-9, np.nan)

    def stop(self, wait_s: float = 0.5) -> None:
        """Send STOP and keep the controller's goodbye (its own counter totals), if it comes."""
        bye = np.zeros(32, np.int64)
        n = native.lib().hil_port_stop(self.handle, bye.ctypes.data, int(wait_s * 1e9))
        if n >= 0:
            self.bye_answers, self.bye_counters = int(n), bye

    def close(self) -> None:
        if getattr(self, "handle", 0):
            native.lib().hil_port_close(self.handle)
            self.handle = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
