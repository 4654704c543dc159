"""The view layer of a run log: what an engineer looks at, small enough for a browser.

``build_view_layer(LOG.mcap)`` reads the full-rate log once, block by block, and
writes ``LOG.view.rrd`` beside it (a few tens of MB for the 300 s run-up
instead of 1.7 GB); ``twin view`` does it for a log that has none yet, ``twin run``
for a run that stopped early. A run that logs to its planned end feeds the same
:class:`_Collector` with its blocks while it runs (:mod:`twin.runlog.liveview`) and
writes the layer from memory. The full-rate log is left as it is.

What the layer holds (time line ``time``, a duration from the start of the run):

* **envelopes** ``/plot/<quantity>/<name>``: for every window of ``W`` ticks
  (``W`` = the run's ticks / ``TARGET_WINDOWS``, at least 1 ms) the minimum
  and the maximum sample, each at its own tick, in time order (an
  oscilloscope's peak detect). Every extreme of the full-rate log is in it
  exactly, and with Rerun's ``MinMax`` aggregation no zoom level averages
  a peak away. Radial deflection ``sqrt(x^2 + y^2)`` at the five rotor
  locations (um), sensor positions (um), control currents (A), coil voltages
  (V), current ripple (A), duty codes; each entity carries its ``unit``.
* **limits** ``/limits/...``: air gaps (um), ``+-I_B`` (A), ``+-U_max`` (V) as
  separate series, so that the y range follows the data.
* ``/plot/speed`` (rpm, the last sample of each window) and ``/plot/bias``.
* **orbits** ``/orbit/{upper,lower}/sensor`` (um): every 0.2 s the last two
  revolutions (5 ms .. 0.2 s) at the position sensors (what the firmware
  sees: with sensor noise and runout), at most 150 points each;
  ``/orbit/*/rotor`` the rotor's deflection at the AMB node (3, 6) over the
  same ticks (the model's truth, no sensor chain); ``/orbit/*/air_gap`` the
  AMB air gap as a ring.
* **shapes** ``/shape/rotor``: rotor deflection along the shaft at 10 Hz (3D,
  x and y exaggerated).
* **events** ``/events`` (text log, limit episodes once at their start and
  once at their end, see :mod:`twin.runlog.episodes`), ``/milestones`` (text
  log), ``/states/...`` (state lanes) and ``/markers/<plot>`` (a point per
  milestone at the top of each time plot).
* **summary** ``/summary`` (Markdown) and ``/figures/{over_speed,campbell,one_x}``
  (images with axes: peaks over speed, the Campbell map, and the summary's 1x control current and
  displacement per AMB over speed, compensated bins filled: :mod:`twin.sim.onex`).
"""
from __future__ import annotations

import json
import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np

from twin.errors import InputError
from twin.runlog.episodes import HOLD_S, EpisodeTracker, Milestone, crossing_tick, fault_windows
from twin.runlog.reader import iter_blocks, log_info, read_events_and_shapes
from twin.runlog.viewdata import (AXIS_NAMES, CAMPBELL_DECIMATION, LOCATIONS, MIN_WINDOW_TICKS, NEEDED, OPTIONAL,
                                  ORBIT_EVERY_S,
                                  ORBIT_MAX_S, ORBIT_MIN_S, ORBIT_POINTS, QUANTITIES, SUMMARY_KEYS, TARGET_WINDOWS,
                                  ViewData, bias_lines, bias_transitions)


def view_path(log_path) -> Path:
    """``<stem>.view.rrd`` beside the log."""
    p = Path(log_path)
    return p.with_name(p.stem + ".view.rrd")


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)



#: ticks (1 s at 40 kHz) the collector gathers before processing them: its numpy work per block of the
#: simulator (4,000 ticks) is mostly call overhead
BATCH_TICKS = 40_000


def _changes(values, last, tick0: int, ticks: list, out: list):
    """Append ``(tick, value)`` where ``values`` (a block from ``tick0``) changes, the first sample too when it
    differs from ``last`` (the previous block's last value); return this block's last value."""
    k = np.flatnonzero(np.diff(values)) + 1
    if last is None or values[0] != last:
        k = np.concatenate([[0], k])
    for j in k:
        ticks.append(tick0 + int(j))
        out.append(float(values[j]))
    return float(values[-1])


class _Collector:
    """Consumes full-rate blocks in tick order and keeps the decimated view data."""

    def __init__(self, tick_s: float, window: int, node_ids, gaps_m, duty_max: int):
        self.gaps = np.array([gaps_m[n] for n in node_ids])
        self.d = ViewData(tick_s=tick_s, window_ticks=window, node_ids=tuple(node_ids),
                          gaps_m=tuple(float(g) for g in self.gaps))
        self.w = window
        self.duty_max = duty_max
        self.carry: dict[str, np.ndarray] | None = None
        self.carry_tick = 0
        self.pending: list[dict] = []   # blocks not yet processed, from pending_tick on
        self.pending_tick = 0
        self.pending_n = 0
        self.parts: dict[str, list] = {q.key: [] for q in QUANTITIES}
        self.speed_parts: list = []
        hold = int(round(HOLD_S / tick_s))
        self.volt = EpisodeTracker("voltage_limit", AXIS_NAMES, hold)
        self.curr = EpisodeTracker("current_limit", AXIS_NAMES, hold)
        self.touch = EpisodeTracker("touchdown_contact", [LOCATIONS[n][1] for n in node_ids], hold)
        self.orbit_every = max(1, int(round(ORBIT_EVERY_S / tick_s)))
        self.orbit_max = int(round(ORBIT_MAX_S / tick_s))
        self.tail = np.zeros((0, 8))
        self.next_orbit = self.orbit_every
        self.last_bias = None
        self.last_lower_bias = None

    def add(self, first_tick: int, arrays: dict) -> None:
        """Take the next block (``first_tick`` continues the previous one); it is processed with the blocks
        after it once they hold ``BATCH_TICKS`` (fewer, larger array operations)."""
        if not self.pending:
            self.pending_tick = first_tick
        self.pending.append(arrays)
        self.pending_n += len(arrays["speed"])
        if self.pending_n >= BATCH_TICKS:
            self._flush()

    def _flush(self) -> None:
        parts = self.pending
        if not parts:
            return
        first_tick = self.pending_tick
        if self.carry is not None and len(self.carry["speed"]):
            parts = [self.carry] + parts
            first_tick = self.carry_tick
        arrays = parts[0] if len(parts) == 1 else {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        self.pending, self.pending_n = [], 0
        n = len(arrays["speed"]) // self.w * self.w
        if n:
            self._process(first_tick, {k: v[:n] for k, v in arrays.items()}, self.w)
        self.carry = {k: v[n:] for k, v in arrays.items()}
        self.carry_tick = first_tick + n

    def finish(self) -> ViewData:
        self._flush()
        c = self.carry
        if c is not None and len(c["speed"]):
            self._process(self.carry_tick, c, len(c["speed"]))
        d = self.d
        for q in QUANTITIES:
            if self.parts[q.key]:
                d.env_ticks[q.key] = np.concatenate([p[0] for p in self.parts[q.key]])
                d.env_values[q.key] = np.concatenate([p[1] for p in self.parts[q.key]])
        if self.speed_parts:
            d.speed_ticks = np.concatenate([p[0] for p in self.speed_parts])
            d.speed_rpm = np.concatenate([p[1] for p in self.speed_parts])
        d.episodes = self.volt.finish() + self.curr.finish() + self.touch.finish()
        return d

    def _columns(self, a: dict) -> dict[str, np.ndarray]:
        defl = a["deflection"].astype(np.float64)
        radial = np.hypot(defl[:, 0::2], defl[:, 1::2])
        cols = {"deflection": radial * 1e6, "position": a["sensor_position"].astype(np.float64) * 1e6,
                "current": a["control_current"].astype(np.float64), "voltage": a["coil_voltage"].astype(np.float64),
                "ripple": a["current_ripple"].astype(np.float64), "duty": a["duty"].astype(np.float64)}
        if "amb_rotor_loss" in a:
            cols["rotor_loss"] = a["amb_rotor_loss"].astype(np.float64)
        return cols

    def _process(self, tick0: int, a: dict, w: int) -> None:
        n = len(a["speed"])
        nw = n // w
        cols = self._columns(a)
        base = tick0 + np.arange(nw)[:, None] * w
        for key, v in cols.items():
            r = v.reshape(nw, w, -1)
            imin, imax = r.argmin(axis=1), r.argmax(axis=1)
            vmin = np.take_along_axis(r, imin[:, None, :], 1)[:, 0]
            vmax = np.take_along_axis(r, imax[:, None, :], 1)[:, 0]
            first = imin <= imax
            t = np.stack([np.where(first, imin, imax), np.where(first, imax, imin)], 1) + base[:, :, None]
            val = np.stack([np.where(first, vmin, vmax), np.where(first, vmax, vmin)], 1)
            self.parts[key].append((t.astype(np.int64), val))
        omega = a["speed"][:, 0].astype(np.float64)
        self.speed_parts.append((tick0 + np.arange(nw) * w + w - 1, omega[w - 1::w][:nw] * 60 / (2 * np.pi)))
        # bias current: only where it changes (the lower bearing's too, where it has its own)
        bias = a["bias_current"][:, 0].astype(np.float64)
        self.last_bias = _changes(bias, self.last_bias, tick0, self.d.bias_ticks, self.d.bias_a)
        # episodes
        duty = a["duty"]
        self.volt.add(tick0, np.abs(duty) >= self.duty_max, a["coil_voltage"])
        ic = a["control_current"]
        # each channel against its own bearing's bias (upper x, y; lower x, y)
        lim = np.abs(bias)[:, None]
        if "lower_bias_current" in a:
            lower = a["lower_bias_current"][:, 0].astype(np.float64)
            lim = np.abs(np.repeat(np.column_stack([bias, lower]), 2, axis=1))
            self.last_lower_bias = _changes(lower, self.last_lower_bias, tick0, self.d.lower_bias_ticks,
                                            self.d.lower_bias_a)
        self.curr.add(tick0, np.abs(ic) > lim, ic)
        rad = cols["deflection"] * 1e-6
        self.touch.add(tick0, rad >= self.gaps[None, :], rad)
        # Campbell input: block means of the upper x sensor (the STFT needs far less than 40 kHz)
        q = CAMPBELL_DECIMATION
        m = n // q * q
        self.d.campbell_x.append(a["sensor_position"][:m, 0].astype(np.float64).reshape(-1, q).mean(1))
        self.d.campbell_speed.append(omega[:m].reshape(-1, q).mean(1))
        # sensor x, y upper and lower; deflection x, y at the AMB nodes 3 and 6 (columns 2, 3 and 4, 5)
        amb = [2 * self.d.node_ids.index(n) + k for n in (3, 6) for k in (0, 1)]
        self._orbits(tick0, np.hstack([a["sensor_position"].astype(np.float64),
                                       a["deflection"][:, amb].astype(np.float64)]), omega)
        self.d.end_tick = tick0 + n

    def _orbits(self, tick0: int, pos: np.ndarray, omega: np.ndarray) -> None:
        buf = np.concatenate([self.tail, pos])
        buf0 = tick0 - len(self.tail)
        end = tick0 + len(pos)
        while self.next_orbit <= end:
            t = self.next_orbit
            w = abs(omega[min(t - tick0, len(omega)) - 1]) if t > tick0 else abs(omega[0])
            rev = 2 * np.pi / w / self.d.tick_s if w > 0 else math.inf
            length = int(min(max(2 * rev, ORBIT_MIN_S / self.d.tick_s), self.orbit_max))
            seg = buf[max(0, t - length - buf0):t - buf0]
            step = max(1, len(seg) // ORBIT_POINTS)
            seg = seg[::step]
            self.d.orbit_ticks.append(t)
            for k, key in enumerate(("upper", "lower", "upper_rotor", "lower_rotor")):
                self.d.orbits[key].append(seg[:, 2 * k:2 * k + 2].copy())
            self.next_orbit += self.orbit_every
        self.tail = buf[-self.orbit_max:]


#: bytes of a log per tick with the standard channels: 142 before amb_rotor_loss (1.71 GB / 12,000,000 ticks of the
#: run-up), 150 with it (measured on a 1 s run)
LOG_BYTES_PER_TICK = 150


def _window_ticks(path, info) -> int:
    """Ticks per envelope window: the run's ticks / TARGET_WINDOWS, a multiple of 40 (1 ms).

    A log that was not closed has no tick count; its size gives an estimate.
    """
    ticks = logged_ticks(info)
    if not ticks:
        ticks = Path(path).stat().st_size // LOG_BYTES_PER_TICK
    return window_for_ticks(ticks)


def logged_ticks(info) -> int:
    """The run's ticks as its log's ``twin.run.end`` record states them (0 for a log that was not closed)."""
    return int(info.metadata.get("twin.run.end", {}).get("ticks", 0) or 0)


def window_for_ticks(ticks: int) -> int:
    """Ticks per envelope window of a run of ``ticks`` ticks: ticks / TARGET_WINDOWS up to a multiple of 40."""
    return max(MIN_WINDOW_TICKS, int(math.ceil(ticks / TARGET_WINDOWS / MIN_WINDOW_TICKS)) * MIN_WINDOW_TICKS)


def view_gaps(summary: dict | None) -> dict:
    """Radial clearance (m) per deflection node: the run summary's ``limits_m``, else the channel defaults."""
    from twin.runlog.channels import AIR_GAP_M

    gaps = dict(AIR_GAP_M)
    for n, key in SUMMARY_KEYS.items():
        if summary and key in summary.get("limits_m", {}):
            gaps[n] = float(summary["limits_m"][key])
    return gaps


def new_collector(tick_s: float, window: int, summary: dict | None) -> "_Collector":
    """The collector of a run's view data (the clearances from ``summary``, see :func:`view_gaps`)."""
    from firmware_model.formats import DUTY_MAX
    from twin.runlog.channels import DEFLECTION_NODES

    return _Collector(tick_s, window, DEFLECTION_NODES, view_gaps(summary), DUTY_MAX)


def read_channels(channels) -> tuple[str, ...]:
    """The channels the view layer reads, of those a log has (``channels``: names)."""
    return NEEDED + tuple(c for c in OPTIONAL if c in channels)


def collect(path, *, summary: dict | None = None, progress: Callable[[str], None] = _progress,
            events: list | None = None) -> ViewData:
    """Read a log once and return its :class:`ViewData` (envelopes, orbits, episodes, milestones).

    ``events``: the log's events if already read (:func:`twin.runlog.reader.read_events`).
    """
    info = log_info(path)
    missing = [c for c in NEEDED if c not in info.channels]
    if missing:
        raise ValueError(f"{path}: the view layer needs channels {missing}, which the log does not have")
    tick_s = info.tick_ns * 1e-9
    col = new_collector(tick_s, _window_ticks(path, info), summary)
    t0 = time.perf_counter()
    last = t0
    nblocks = 0
    for first, arrays in iter_blocks(path, read_channels(info.channels)):
        col.add(first, arrays)
        nblocks += 1
        now = time.perf_counter()
        if now - last > 2.0:
            last = now
            progress(f"  view layer: {first * tick_s:7.1f} s of the run read ({now - t0:.0f} s)")
    if not nblocks:
        raise InputError(str(path), "LOG", f"truncated: the file ({Path(path).stat().st_size:,} bytes) ends before "
                                           "the first block in which every channel was logged; nothing to show")
    if events is None:
        events = read_events_and_shapes(path, shapes=False)[0]
    return finish_view_data(col, events, info, summary)


def finish_view_data(col: "_Collector", events: list, info, summary: dict | None) -> ViewData:
    """The :class:`ViewData` of a collector that has had every block of a run, with the run's ``events``
    (dicts as :func:`twin.runlog.reader.read_events` returns them, in log order) and its log's ``info``."""
    d = col.finish()
    d.campbell_x = np.concatenate(d.campbell_x) if d.campbell_x else np.zeros(0)
    d.campbell_speed = np.concatenate(d.campbell_speed) if d.campbell_speed else np.zeros(0)
    hold = int(round(HOLD_S / d.tick_s))
    fx = EpisodeTracker("fixed_point_overflow", ["firmware"], hold)
    ov = [e for e in events if e["kind"] == "fixed_point_overflow"]
    fx.add_ticks(0, [e["tick"] for e in ov], [e["value"] for e in ov])
    d.episodes = sorted(d.episodes + fx.finish(), key=lambda e: (e.start_tick, e.kind, e.where))
    d.milestones = _milestones(d, events, info, summary)
    return d


def _milestones(d: ViewData, events: list, info, summary: dict | None) -> list[Milestone]:
    tick_s = d.tick_s
    out: list[Milestone] = []
    steps = [e for e in events if e["kind"] == "scenario_step"]
    for e in steps:
        out.append(Milestone(e["tick"], "controller switch", e["text"] + _at_speed(d, e["tick"])))
    for lower, name, _, _ in bias_lines(d):
        for t0, t1, b0, b1 in bias_transitions(d, lower):
            ms = (t1 - t0 + 1) * tick_s * 1e3
            out.append(Milestone(t0, "bias change", f"{name} {b0:.4g} A -> {b1:.4g} A in {ms:.2f} ms"
                                 + _at_speed(d, t0)))
    for c in (summary or {}).get("critical_speeds_rpm", []):
        if d.speed_ticks is not None:
            t = crossing_tick(d.speed_ticks, d.speed_rpm, c)
            if t is not None:
                out.append(Milestone(t, "critical speed", f"passing the critical speed {c:.0f} rpm "
                                                          "(peak of the 1x response)"))
    touch = [e for e in d.episodes if e.kind == "touchdown_contact"]
    contacts = [e for e in events if e["kind"] == "touchdown_contact"]
    if contacts:
        out.append(Milestone(contacts[0]["tick"], "first touchdown", contacts[0]["text"]
                             + _at_speed(d, contacts[0]["tick"])))
    elif touch:
        out.append(Milestone(touch[0].start_tick, "first touchdown",
                             f"deflection at the clearance at {touch[0].where}" + _at_speed(d, touch[0].start_tick)))
    faults = [e for e in events if e["kind"] == "fault"]
    name = info.metadata.get("twin.run", {}).get("scenario", "")
    toml = next((v.decode(errors="replace") for k, v in info.attachments.items()
                 if k.endswith(".toml") and k.startswith(name)), None) if name else None
    windows = fault_windows(toml)
    for k, e in enumerate(faults):
        out.append(Milestone(e["tick"], "fault start", e["text"]))
        if k < len(windows) and math.isfinite(windows[k][2]):
            t1 = e["tick"] + int(round(windows[k][2] / tick_s))
            if t1 <= d.end_tick:
                out.append(Milestone(t1, "fault end", e["text"].replace(" starts", " ends")))
    out.sort(key=lambda m: m.tick)
    return out


def _at_speed(d: ViewData, tick: int) -> str:
    if d.speed_ticks is None or not len(d.speed_ticks):
        return ""
    rpm = float(np.interp(tick, d.speed_ticks, d.speed_rpm))
    return f" (at {tick * d.tick_s:.2f} s, {rpm:.0f} rpm)"


def load_summary(log_path) -> dict | None:
    """The run's ``<stem>.summary.json`` beside the log, if there is one."""
    p = Path(log_path)
    s = p.with_name(p.stem + ".summary.json")
    if not s.exists():
        return None
    try:
        return json.loads(s.read_text())
    except (OSError, ValueError):
        return None


@contextmanager
def written_atomically(out: Path):
    """Yield a temporary path beside ``out``; rename it to ``out`` if the block succeeds, else remove it."""
    tmp = out.with_name(out.name + ".part")
    try:
        yield tmp
        tmp.replace(out)
    finally:
        if tmp.exists():
            tmp.unlink()


def build_view_layer(path, out=None, *, summary: dict | None = None,
                     progress: Callable[[str], None] | None = None) -> Path:
    """Read ``path`` (a run log) and write its view layer (``<stem>.view.rrd``); return its path.

    ``summary`` is the run summary (the ``twin run`` dict); by default the
    ``<stem>.summary.json`` beside the log. The file is written to a temporary
    name and renamed when complete.
    """
    progress = progress or _progress
    path = Path(path)
    out = Path(out) if out is not None else view_path(path)
    summary = summary if summary is not None else load_summary(path)
    t0 = time.perf_counter()
    events, shapes = read_events_and_shapes(path)
    d = collect(path, summary=summary, progress=progress, events=events)
    return write_view_layer(out, path, log_info(path), d, shapes, summary, progress=progress, t0=t0)


def write_view_layer(out: Path, path: Path, info, d: ViewData, shapes, summary: dict | None, *,
                     progress: Callable[[str], None], t0: float) -> Path:
    """Write the view layer ``out`` of the log ``path`` from its collected data ``d`` and ``shapes``."""
    from twin.runlog.viewrrd import write_rrd

    with written_atomically(out) as tmp:
        write_rrd(tmp, path, info, d, shapes, summary)
    progress(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
    return out
