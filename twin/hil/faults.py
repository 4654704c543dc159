"""Faults the reference controller can inject, for testing a twin's (or a board's) reaction.

A fault is ``KIND@TICK[:TICKS[:ARG]]``: from tick ``TICK`` (the tick number of the samples) for
``TICKS`` ticks (default 1):

========= ==============================================================================
drop      send no answer
delay     hold each answer back ``ARG`` ticks (default 1), sent after a later sample
corrupt   send the answer with a broken CRC32C
duplicate send the answer twice
old       answer with the tick number ``ARG`` ticks old (default 3)
stop      stop answering from ``TICK`` on for good (``TICKS`` ignored)
sender    send the answer from another UDP socket (another source port)
========= ==============================================================================
"""
from __future__ import annotations

import re

import numpy as np

from twin.errors import InputError

#: kind -> (code in hilport.c, default argument)
KINDS = {"drop": (1, 0), "delay": (2, 1), "corrupt": (3, 0), "duplicate": (4, 0), "old": (5, 3), "stop": (6, 0),
         "sender": (7, 0)}
_SPEC = re.compile(r"^([a-z]+)@(\d+)(?::(\d+))?(?::(\d+))?$")


def parse_faults(specs: list[str] | None, option: str = "--fault") -> np.ndarray:
    """``(n, 4)`` int64 rows ``(kind code, first tick, ticks, argument)`` from ``KIND@TICK[:TICKS[:ARG]]`` texts."""
    rows = []
    for spec in specs or []:
        m = _SPEC.match(spec.strip())
        if not m or m.group(1) not in KINDS:
            raise InputError(option, spec, f"expected KIND@TICK[:TICKS[:ARG]] with KIND one of {', '.join(KINDS)}")
        code, default = KINDS[m.group(1)]
        ticks = int(m.group(3)) if m.group(3) else 1
        arg = int(m.group(4)) if m.group(4) else default
        if ticks < 1:
            raise InputError(option, spec, "TICKS must be at least 1")
        if m.group(1) in ("delay", "old") and not 1 <= arg <= 200:
            raise InputError(option, spec, "ARG (ticks) must be in 1..200")
        rows.append((code, int(m.group(2)), ticks, arg))
    return np.array(rows, np.int64).reshape(-1, 4)
