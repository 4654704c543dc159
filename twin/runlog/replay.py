"""``twin replay``: a self-contained Rerun recording (``.rrd``) of a run, to keep or hand on.

The recording is the run's view layer (:mod:`twin.runlog.viewlayer`; built
once beside the log if it has none) with its blueprint, plus, for a window
(``t_from``/``t_to``), the full-rate data of every channel in that window in
a tab of its own, shown first. ``twin view`` shows the same without writing
a file.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def replay(path, out, *, t_from: float | None = None, t_to: float | None = None,
           progress: Callable[[str], None] = _progress) -> Path:
    """Write a Rerun recording of a run log.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` log.
    out : str or Path
        Output ``.rrd``; written under a temporary name and renamed when complete.
    t_from, t_to : float, optional
        Full-rate window (s from the start of the run); none: the view layer only.
    progress : callable
        Called with a line of progress text.

    Returns
    -------
    Path
        ``out``.
    """
    from twin.runlog.viewblueprint import TAB_NAMES
    from twin.runlog.viewer import open_view
    from twin.runlog.viewlayer import written_atomically

    out = Path(out)
    t0 = time.perf_counter()
    with written_atomically(out) as tmp:
        session = open_view(path, sink=tmp, t_from=t_from, t_to=t_to)
        if session.extra_tabs:
            session.show_tab(len(TAB_NAMES))
        session.rec.flush()
        session.rec.disconnect()
    progress(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
    return out
