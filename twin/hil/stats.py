"""The HIL statistics of a run: counters, log2 histograms, the loop delay the controller gave.

Like the counters of the trusted HIL systems (task execution time and overruns, late loops,
per-step compute and idle time), every figure here is counted by the port in C and read once
after the run: ticks, answers on time / late / missing / stale / duplicate / malformed / wrong CRC /
wrong session / wrong sender, the longest run of missing answers, watchdog trips, deadline misses,
late starts and overruns of the twin's own compute, and log2 histograms (bin ``b`` holds values in
``[2^(b-1), 2^b)`` ns) of the start lateness, the twin's compute between two ticks and the answer
latency. The headroom is what was left of a 25 us period after the twin's tick and the answer.
"""
from __future__ import annotations

import numpy as np

from twin.hil.port import PERIOD_NS, STOP_REASONS

COUNTS = ("on_time", "late", "missing", "stale", "duplicate", "malformed", "bad_crc", "wrong_session",
          "wrong_sender", "future", "holds", "zeroed", "watchdog_trips", "rearms", "tripped_ticks",
          "longest_miss_run", "deadline_misses", "late_starts", "overruns", "reg_frames", "reg_writes",
          "regs_mismatch", "tx_full", "ctrl_status_faults")


def _hist(bins: list[int]) -> dict:
    """A log2 histogram: the upper edges (us) of the non-empty range and the counts."""
    b = np.asarray(bins, np.int64)
    nz = np.nonzero(b)[0]
    if nz.size == 0:
        return {"upper_edge_us": [], "count": []}
    lo, hi = int(nz[0]), int(nz[-1])
    return {"upper_edge_us": [(2 ** i) / 1e3 for i in range(lo, hi + 1)], "count": [int(v) for v in b[lo:hi + 1]]}


def _quantile_us(bins: list[int], q: float) -> float | None:
    """The upper edge (us) of the log2 bin holding the q-quantile (an upper bound within a factor 2)."""
    b = np.asarray(bins, np.float64)
    if b.sum() == 0:
        return None
    i = int(np.searchsorted(np.cumsum(b) / b.sum(), q))
    return (2 ** i) / 1e3


def summarise(raw: dict, *, mode: str, url: str, settings, granted: dict | None, preflight: dict | None,
              bye: dict | None) -> dict:
    """The ``hil`` section of the run summary from the port's raw statistics."""
    ticks = raw["ticks"]
    paced = mode != "lockstep"
    applied = sum(raw["age"])
    out = {
        "controller": url, "mode": mode, "ticks": ticks,
        **{k: raw[k] for k in COUNTS},
        "stop_reason": STOP_REASONS[raw["stop_reason"]] or None,
        "stop_tick": raw["stop_tick"] if raw["stop_tick"] >= 0 else None,
        "first_trip_tick": raw["first_trip_tick"] if raw["first_trip_tick"] >= 0 else None,
        "loop_delay_ticks": {"applied_in_own_tick": raw["age"][0], "applied_one_tick_late": raw["age"][1],
                             "older": int(sum(raw["age"][2:])), "applied": applied},
        "answer_latency_us": {"mean": (raw["sum_latency_ns"] / raw["n_latency"] / 1e3) if raw["n_latency"] else None,
                              "max": raw["max_latency_ns"] / 1e3, "p50_le": _quantile_us(raw["h_latency"], 0.5),
                              "p99_le": _quantile_us(raw["h_latency"], 0.99), "hist": _hist(raw["h_latency"])},
        "twin_compute_us": {"max": raw["max_compute_ns"] / 1e3, "p50_le": _quantile_us(raw["h_compute"], 0.5),
                            "p99_le": _quantile_us(raw["h_compute"], 0.99), "hist": _hist(raw["h_compute"])},
        "settings": {"answer_budget_us": settings.answer_budget_s * 1e6, "hold_ticks": settings.hold_ticks,
                     "trip_ticks": settings.trip_ticks, "max_misses": settings.max_misses if mode == "strict" else None,
                     "max_late_ticks": settings.max_late_ticks,
                     "lockstep_timeout_s": settings.lockstep_timeout_s if not paced else None,
                     "vanish_s": settings.vanish_s},
    }
    if paced:
        head = raw["min_headroom_ns"]
        out["start_lateness_us"] = {"max": raw["max_lateness_ns"] / 1e3,
                                    "p50_le": _quantile_us(raw["h_lateness"], 0.5),
                                    "p99_le": _quantile_us(raw["h_lateness"], 0.99), "hist": _hist(raw["h_lateness"])}
        # 0 %: at least one tick started late (no headroom left); the lateness figures say by how much
        out["min_headroom_percent"] = (max(0.0, 100.0 * head / PERIOD_NS) if head != np.iinfo(np.int64).max
                                       else None)
        out["deadline_miss_per_million"] = 1e6 * raw["deadline_misses"] / ticks if ticks else None
    if granted:
        out["realtime"] = granted
    if preflight:
        out["preflight"] = preflight
    if bye:
        out["controller_goodbye"] = bye
    return out


def report(h: dict) -> str:
    """The console report of the ``hil`` section."""
    lines = [f"hardware in the loop: {h['controller']}, {h['mode']}, {h['ticks']:,} ticks"]
    ld = h["loop_delay_ticks"]
    lines.append(f"  answers: {h['on_time']:,} on time, {h['late']:,} late (applied at the next PWM update), "
                 f"{h['missing']:,} missing ({h['holds']:,} held, {h['zeroed']:,} zeroed), "
                 f"longest run of misses {h['longest_miss_run']:,}")
    lines.append(f"  discarded: {h['stale']:,} stale, {h['duplicate']:,} duplicate, {h['malformed']:,} malformed, "
                 f"{h['bad_crc']:,} bad CRC, {h['wrong_session']:,} wrong session, {h['wrong_sender']:,} wrong "
                 f"sender, {h['future']:,} future; {h['tx_full']:,} samples not sent (ring full)")
    lines.append(f"  loop delay applied: {ld['applied_in_own_tick']:,} in their own tick, "
                 f"{ld['applied_one_tick_late']:,} one tick late, {ld['older']:,} older")
    lines.append(f"  watchdog: {h['watchdog_trips']} trip(s)"
                 + (f", first at tick {h['first_trip_tick']:,}" if h["first_trip_tick"] is not None else "")
                 + f", {h['rearms']} re-arm(s), {h['tripped_ticks']:,} ticks tripped")
    al = h["answer_latency_us"]
    if al["mean"] is not None:
        lines.append(f"  answer latency: mean {al['mean']:.2f} us, p50 <= {al['p50_le']:.2f} us, "
                     f"p99 <= {al['p99_le']:.2f} us, max {al['max']:.1f} us")
    tc = h["twin_compute_us"]
    if tc["p50_le"] is not None:
        lines.append(f"  twin compute per tick: p50 <= {tc['p50_le']:.2f} us, p99 <= {tc['p99_le']:.2f} us, "
                     f"max {tc['max']:.1f} us")
    if h["mode"] != "lockstep":
        sl = h["start_lateness_us"]
        lines.append(f"  deadlines: {h['deadline_misses']:,} missed ({h['deadline_miss_per_million']:,.0f} per "
                     f"million ticks), {h['late_starts']:,} late starts (worst {sl['max']:.1f} us), "
                     f"{h['overruns']:,} overruns of the twin's compute")
        if h["min_headroom_percent"] is not None:
            lines.append(f"  smallest headroom: {h['min_headroom_percent']:.0f} % of the 25 us period")
    if h["reg_frames"]:
        lines.append(f"  register writes over the port: {h['reg_writes']:,} in {h['reg_frames']:,} frames, "
                     f"{h['regs_mismatch']:,} answers with another register CRC")
    if h.get("stop_reason"):
        lines.append(f"  RUN STOPPED at tick {h['stop_tick']:,}: {h['stop_reason']}")
    return "\n".join(lines)
