"""Limit episodes and milestones of a run, as an engineer reads them.

An **episode** is a stretch of ticks in which a condition holds (the duty code
at its limit, ``|I_c| > I_B``, a radial deflection at or beyond a clearance, the
firmware's saturation counters moving), with gaps shorter than ``hold_ticks``
merged into it. Near a critical speed the PWM duty touches its limit for one
cycle now and then (0.5 % of the ticks of the 300 s run-up, in single ticks
spread over minutes), and the kernel logs every such start (102,021 of them);
merged with a 0.5 s hold they become 105 episodes on the four axes (757 to
930 per axis with a 50 ms hold, 19 to 38 with 0.5 s), each with its start,
end, ticks at the condition and peak value.

A **milestone** is a moment that structures a run: controller switch, bias
change, passage of a critical speed, first touchdown, fault start and end.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass

import numpy as np

#: gaps shorter than this (s) do not end an episode
HOLD_S = 0.5


@dataclass
class Episode:
    """One episode of a condition.

    Attributes
    ----------
    kind : str
        ``voltage_limit``, ``current_limit``, ``touchdown_contact`` or ``fixed_point_overflow``.
    where : str
        Axis or location (``upper x``, ``TDB lower``, ``firmware``).
    start_tick, end_tick : int
        First tick at the condition and one past the last.
    ticks_on : int
        Ticks at the condition inside the episode (gaps excluded).
    peak : float
        Largest value of the watched quantity in the episode (SI, e.g. V, A, m, counts).
    """

    kind: str
    where: str
    start_tick: int
    end_tick: int
    ticks_on: int
    peak: float


@dataclass
class Milestone:
    """A moment of the run: ``kind`` (e.g. ``controller switch``) and a one-line ``text``."""

    tick: int
    kind: str
    text: str


class EpisodeTracker:
    """Episodes of ``len(names)`` conditions given block by block (tick order, no gaps).

    Parameters
    ----------
    kind : str
        Episode kind recorded in every :class:`Episode`.
    names : sequence of str
        One name per condition column (``where``).
    hold_ticks : int
        Gaps of at most this many ticks are merged into the episode.
    """

    def __init__(self, kind: str, names, hold_ticks: int):
        self.kind, self.names, self.hold = kind, tuple(names), int(hold_ticks)
        self._open: list[list | None] = [None] * len(self.names)  # [start, last_on, ticks_on, peak]
        self.episodes: list[Episode] = []

    def add(self, first_tick: int, on: np.ndarray, value: np.ndarray) -> None:
        """Add a block: ``on (n, k)`` bool condition and ``value (n, k)`` the quantity whose peak is kept."""
        for j in range(len(self.names)):
            idx = np.flatnonzero(on[:, j])
            if not len(idx):
                continue
            cuts = np.flatnonzero(np.diff(idx) > self.hold) + 1
            for seg in np.split(idx, cuts):
                peak = float(np.max(np.abs(value[seg, j])))
                t0, t1 = first_tick + int(seg[0]), first_tick + int(seg[-1])
                cur = self._open[j]
                if cur is not None and t0 - cur[1] <= self.hold:
                    cur[1], cur[2], cur[3] = t1, cur[2] + len(seg), max(cur[3], peak)
                else:
                    self._close(j)
                    self._open[j] = [t0, t1, len(seg), peak]

    def add_ticks(self, where: int, ticks, values) -> None:
        """Add isolated condition ticks of column ``where`` (e.g. from events), sorted."""
        ticks = np.asarray(ticks, np.int64)
        values = np.asarray(values, float)
        for t, v in zip(ticks, values):  # events are few after the kernel's own episode logic
            cur = self._open[where]
            if cur is not None and t - cur[1] <= self.hold:
                cur[1], cur[2], cur[3] = int(t), cur[2] + 1, max(cur[3], abs(float(v)))
            else:
                self._close(where)
                self._open[where] = [int(t), int(t), 1, abs(float(v))]

    def _close(self, j: int) -> None:
        cur = self._open[j]
        if cur is not None:
            self.episodes.append(Episode(self.kind, self.names[j], cur[0], cur[1] + 1, cur[2], cur[3]))
            self._open[j] = None

    def finish(self) -> list[Episode]:
        """Close the open episodes; return every episode, sorted by start."""
        for j in range(len(self.names)):
            self._close(j)
        self.episodes.sort(key=lambda e: (e.start_tick, e.where))
        return self.episodes


#: how each episode kind is named in the event log, and the unit of its peak
EPISODE_TEXT = {
    "voltage_limit": ("duty at its limit (coil voltage saturated)", "V", 1.0),
    "current_limit": ("|I_c| > I_B (current command limit)", "A", 1.0),
    "touchdown_contact": ("radial deflection at the clearance (contact)", "um", 1e6),
    "fixed_point_overflow": ("firmware saturation/overflow counters moving", "increments", 1.0),
}


def episode_lines(ep: Episode, tick_s: float) -> tuple[str, str]:
    """Text of the start and the end line of an episode."""
    what, unit, scale = EPISODE_TEXT[ep.kind]
    dur = (ep.end_tick - ep.start_tick) * tick_s
    start = f"{ep.where}: {what} starts"
    share = 100 * ep.ticks_on / max(1, ep.end_tick - ep.start_tick)
    end = (f"{ep.where}: {what} ends after {_duration(dur)} ({ep.ticks_on} ticks at the condition, {share:.2g} % "
           f"of the episode; peak {ep.peak * scale:.3g} {unit})")
    return start, end


def _duration(t_s: float) -> str:
    return f"{t_s * 1e3:.1f} ms" if t_s < 1 else f"{t_s:.2f} s"


def fault_windows(scenario_toml: str | None) -> list[tuple[str, float, float]]:
    """``(kind, at_time_s, duration_s)`` of the scenario's faults (``inf`` = to the end), from its TOML text."""
    if not scenario_toml:
        return []
    try:
        doc = tomllib.loads(scenario_toml)
    except tomllib.TOMLDecodeError:
        return []
    out = []
    for f in doc.get("fault", []):
        out.append((str(f.get("kind", "fault")), float(f.get("at_time_s", 0.0)),
                    float(f.get("duration_s", float("inf")))))
    return out


def crossing_tick(ticks: np.ndarray, rpm: np.ndarray, level_rpm: float) -> int | None:
    """First tick at which the speed reaches ``level_rpm`` (from below, linear between samples), or None."""
    above = np.flatnonzero(rpm >= level_rpm)
    if not len(above):
        return None
    k = int(above[0])
    if k == 0 or rpm[k] == rpm[k - 1]:
        return int(ticks[k])
    f = (level_rpm - rpm[k - 1]) / (rpm[k] - rpm[k - 1])
    return int(round(ticks[k - 1] + f * (ticks[k] - ticks[k - 1])))
