"""What a paced run asks of the operating system, and the pre-flight check before it.

A 25 us loop needs a core of its own: the loop is pinned to one core (``sched_setaffinity``),
asks for ``SCHED_FIFO`` (real-time priority) and ``mlockall`` (no page faults). An unprivileged
user is usually refused the last two; the refusal is reported once, never an error. The
pre-flight check measures what the run will meet: the load, busy-wait pacing alone (how late a
25 us deadline is met) and the transport's round trip.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

import numpy as np

from twin.hil import native

MCL_CURRENT, MCL_FUTURE = 1, 2


def request_realtime(core: int | None, fifo_priority: int) -> dict[str, str]:
    """Pin to ``core`` (None: the last allowed core), ask for SCHED_FIFO at ``fifo_priority`` (0: do not
    ask) and mlockall; returns what was granted, one line each."""
    out = {}
    allowed = sorted(os.sched_getaffinity(0))
    core = allowed[-1] if core is None else core
    try:
        os.sched_setaffinity(0, {core})
        out["pinning"] = f"pinned to core {core} (of {len(allowed)} allowed)"
    except OSError as exc:
        out["pinning"] = f"refused ({exc.strerror}); not pinned"
    if fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
            out["scheduler"] = f"SCHED_FIFO priority {fifo_priority}"
        except OSError as exc:
            out["scheduler"] = f"SCHED_FIFO refused ({exc.strerror}); normal time sharing"
    else:
        out["scheduler"] = "normal time sharing (SCHED_FIFO not requested)"
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if fifo_priority > 0:
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            out["memory"] = "locked (mlockall)"
        else:
            out["memory"] = f"mlockall refused ({os.strerror(ctypes.get_errno())}); pages may fault"
    else:
        out["memory"] = "not locked (mlockall not requested)"
    return out


def release_realtime() -> None:
    """Back to normal time sharing and all cores (after the paced run)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    try:
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except OSError:
        pass
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.munlockall()


def _quantiles_us(values_s: np.ndarray) -> dict[str, float]:
    v = values_s[np.isfinite(values_s)]
    if v.size == 0:
        return {"p50_us": float("nan"), "p99_us": float("nan"), "max_us": float("nan")}
    return {"p50_us": float(np.percentile(v, 50) * 1e6), "p99_us": float(np.percentile(v, 99) * 1e6),
            "max_us": float(v.max() * 1e6)}


def preflight(port, granted: dict[str, str], *, periods: int = 40_000, pings: int = 4_000) -> dict:
    """Measure the load, busy-wait pacing alone (``periods`` x 25 us) and ``pings`` round trips."""
    lib = native.lib()
    hist = np.zeros(32, np.int64)
    mx = np.zeros(1, np.int64)
    late = lib.hil_probe_pacing(periods, 25_000, 1_000, hist.ctypes.data, mx.ctypes.data)
    rtt = port.ping(pings)
    return {
        "load_1min": os.getloadavg()[0], "cores": os.cpu_count(), **granted,
        "pacing_periods": int(periods), "pacing_late_over_1us": int(late), "pacing_max_late_us": float(mx[0]) / 1e3,
        "round_trip": {"n": int(pings), "lost": int(np.isnan(rtt).sum()), **_quantiles_us(rtt)},
    }


def preflight_table(pf: dict) -> str:
    """The pre-flight check as one small table."""
    rt = pf["round_trip"]
    rows = [("load (1 min) / cores", f"{pf['load_1min']:.2f} / {pf['cores']}"),
            ("pinning", pf["pinning"]), ("scheduler", pf["scheduler"]), ("memory", pf["memory"]),
            (f"busy-wait pacing, {pf['pacing_periods']:,} x 25 us",
             f"{pf['pacing_late_over_1us']:,} periods late by > 1 us, worst {pf['pacing_max_late_us']:.1f} us"),
            (f"transport round trip, {rt['n']:,} pings",
             f"p50 {rt['p50_us']:.1f} us, p99 {rt['p99_us']:.1f} us, max {rt['max_us']:.1f} us, lost {rt['lost']}")]
    w = max(len(a) for a, _ in rows)
    return "pre-flight check\n" + "\n".join(f"  {a:<{w}}  {b}" for a, b in rows)
