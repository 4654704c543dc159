"""The view layer of a run built while the run is logged, instead of by reading its log back.

:class:`LiveView` takes the blocks, shapes and events that the simulator hands to the
log writer (:class:`twin.sim.logio.BlockLogger` taps them) and feeds the blocks to the
view layer's collector (:class:`twin.runlog.viewlayer._Collector`) on a thread of its
own, through a bounded queue: the kernel runs without Python's lock on the main thread,
so the collector's numpy work overlaps it. The arrays are cast to the channels' stored
dtypes exactly as the writer casts them, so the collector sees the values that reading
the log back would give, in the same blocks.

At the end :func:`write_live_view_layer` writes ``<stem>.view.rrd`` from memory, after
checking that the live data is the read-back's: the log is closed and complete, every
block from tick 0 to the log's end tick reached the collector, the envelope window
chosen from the planned ticks is the one the log's tick count gives, the channels and
clearances are the ones the read-back would use. If any of that fails (an interrupted
or stopped run, an error in the collector) it builds the layer from the log as
:func:`twin.runlog.viewlayer.build_view_layer` does, so the file is always the one
``twin view`` would build.
"""
from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from twin.runlog.reader import log_info
from twin.runlog.viewdata import NEEDED
from twin.runlog.viewlayer import (_progress, build_view_layer, finish_view_data, logged_ticks, new_collector,
                                   read_channels, view_gaps, window_for_ticks, write_view_layer)

#: blocks waiting for the collector (0.1 s of the run each, about 0.6 MB of view channels)
QUEUE_BLOCKS = 16


class LiveView:
    """Collects a run's view data from the blocks as they are logged.

    Parameters
    ----------
    channels : sequence of twin.runlog.Channel
        The log writer's channels (their stored dtypes).
    tick_ns : int
        Duration of a tick (ns), the log's.
    planned_ticks : int
        Ticks the run is to last (it sets the envelope window).
    limits_m : dict
        The run summary's ``limits_m`` as it will be (clearance per location, m).
    """

    def __init__(self, channels, tick_ns: int, planned_ticks: int, limits_m: dict):
        by_name = {c.name: c for c in channels}
        self.channels = read_channels(by_name)
        self.tick_s = tick_ns * 1e-9
        self.planned = int(planned_ticks)
        self.window = window_for_ticks(self.planned)
        self.gaps = view_gaps({"limits_m": dict(limits_m)})
        self.error: str | None = None
        missing = [c for c in NEEDED if c not in by_name]
        if missing:
            self.error = f"the log has no channels {missing}"
        self._dtype = {c: np.dtype(by_name[c].dtype).newbyteorder("<") for c in self.channels if c in by_name}
        self._nfields = {c: len(by_name[c].fields) for c in self._dtype}
        self._col = new_collector(self.tick_s, self.window, {"limits_m": dict(limits_m)})
        self._first: int | None = None
        self._next: int | None = None
        self.events: list[dict] = []
        self._shapes: list[tuple] = []
        self._q: queue.Queue = queue.Queue(maxsize=QUEUE_BLOCKS)
        self._thread = threading.Thread(target=self._work, name="twin-view", daemon=True)
        self._thread.start()
        self._closed = False
        self._data = None

    # fed by the logger --------------------------------------------------------------------
    def block(self, first_tick: int, arrays: dict) -> None:
        """A block of every channel, as given to ``RunLogWriter.append`` (copied only where cast)."""
        if self.error is not None:
            return
        first_tick = int(first_tick)
        if self._next is not None and first_tick != self._next:
            self.error = f"block at tick {first_tick} does not continue the blocks at {self._next}"
            return
        a = {}
        for c, dt in self._dtype.items():
            if c not in arrays:
                self.error = f"a block without {c}"
                return
            v = np.asarray(arrays[c])
            if v.ndim == 1 and self._nfields[c] == 1:
                v = v[:, None]
            a[c] = np.ascontiguousarray(v, dtype=dt)
        n = len(a["speed"])
        if not n:
            return
        if self._first is None:
            self._first = first_tick
        self._next = first_tick + n
        self._q.put((first_tick, a))

    def shape(self, tick: int, z_m, x_m, y_m) -> None:
        """A deflection shape, as given to ``RunLogWriter.shape`` (kept as the log stores it: float64)."""
        self._shapes.append((int(tick), np.array(z_m, np.float64), np.array(x_m, np.float64),
                             np.array(y_m, np.float64)))

    def event(self, tick: int, kind: str, text: str, value: float = float("nan")) -> None:
        """An event, as given to ``RunLogWriter.event``."""
        self.events.append({"tick": int(tick), "kind": kind, "text": str(text), "value": float(value)})

    # collector thread ---------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if self.error is None:
                try:
                    self._col.add(*item)
                except Exception as exc:  # the read-back path will build the layer
                    self.error = f"collector: {type(exc).__name__}: {exc}"

    def close(self) -> None:
        """Wait for the collector to take every queued block, then stop its thread."""
        if not self._closed:
            self._closed = True
            self._q.put(None)
            self._thread.join()

    # the end ------------------------------------------------------------------------------
    def shapes(self):
        """The shapes as :func:`twin.runlog.reader.read_shapes` returns them (in log order)."""
        rows = sorted(self._shapes, key=lambda r: r[0])   # stable: ties keep the order they were logged in
        return (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows]),
                np.array([r[2] for r in rows]), np.array([r[3] for r in rows]))

    def mismatch(self, info, summary: dict | None) -> str | None:
        """Why the live data would differ from reading the log ``info`` back, or None if it would not."""
        if self.error is not None:
            return self.error
        if not info.complete:
            return "the log is not complete"
        end = info.metadata.get("twin.run.end", {})
        ticks = logged_ticks(info)
        if self._first is None or not ticks:
            return "no block was logged"
        if self._first != int(end.get("first_tick", -1)) or self._next != int(end.get("end_tick", -1)):
            return f"the blocks span ticks {self._first}..{self._next}, the log {end.get('first_tick')}..{end.get('end_tick')}"
        if ticks != self.planned:
            return f"the run logged {ticks} of the {self.planned} planned ticks"
        if window_for_ticks(ticks) != self.window:
            return f"the run logged {ticks} ticks: window {window_for_ticks(ticks)}, not the planned {self.window}"
        if read_channels(info.channels) != self.channels:
            return "the log's channels differ"
        if info.tick_ns * 1e-9 != self.tick_s:
            return "the log's tick differs"
        want = view_gaps(summary)
        if sorted(want) != sorted(self.gaps) or not np.array_equal([want[k] for k in sorted(want)],
                                                                   [self.gaps[k] for k in sorted(want)],
                                                                   equal_nan=True):
            return "the summary's clearances differ from the planned ones"
        return None

    def view_data(self, info, summary: dict | None):
        """The run's :class:`ViewData` (as :func:`twin.runlog.viewlayer.collect` of its log), or None
        with :attr:`error` set when the live data does not match the log (see :meth:`mismatch`)."""
        self.close()
        why = self.mismatch(info, summary)
        if why is not None:
            self.error = why
            return None
        if self._data is None:   # the collector is finished once
            events = sorted(self.events, key=lambda e: e["tick"])   # the log's order: by tick, then as logged
            self._data = finish_view_data(self._col, events, info, summary)
        return self._data


def write_live_view_layer(live: LiveView | None, path, out, *, summary: dict | None,
                          progress: Callable[[str], None] | None = None) -> Path:
    """Write the view layer ``out`` of the closed log ``path`` from ``live``'s data, or from the log
    (:func:`twin.runlog.viewlayer.build_view_layer`) when there is none or it does not match; return ``out``."""
    progress = progress or _progress
    path, out = Path(path), Path(out)
    t0 = time.perf_counter()
    d = None
    if live is not None:
        info = log_info(path)   # metadata through the log's summary: no chunk is read
        d = live.view_data(info, summary)
        if d is None:
            progress(f"  view layer: built from the log ({live.error})")
    if d is None:
        return build_view_layer(path, out, summary=summary, progress=progress)
    return write_view_layer(out, path, info, d, live.shapes(), summary, progress=progress, t0=t0)
