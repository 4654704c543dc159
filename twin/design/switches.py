"""Developer switches of the design's optimiser: environment variables for experiments, read once.

The method comparisons in CHANGELOG.md name them (``TWIN_TRUST_FINISH=0``: the trust method without its
epigraph finish). A switch is never needed to reproduce a shipped result. So that one set by hand is
never mistaken for the default:

- a value outside its allowed set stops the import with :class:`twin.errors.InputError`, naming the
  variable, the value and what is allowed, before any design starts;
- every switch that is set is listed in each design's JSON (``switches``, see
  :func:`twin.design.report.write_design`) and enters the sweep's cache keys
  (:func:`twin.design.sweep.design_key`).
"""
from __future__ import annotations

import os

from twin.errors import InputError

#: name -> (kind, default, allowed range or values, what it changes)
SWITCHES = {
    "TWIN_SQP_WIDTH": (float, 0.3, (0.0, 0.5), "the epigraph method's active band below gamma"),
    "TWIN_SQP_PEAKS": (bool, False, None, "points at the refined peaks on the epigraph method's refreshes"),
    "TWIN_TRUST_ITER": (int, 300, (1, 100_000), "the trust method's iterations per pass"),
    "TWIN_TRUST_FTOL": (float, 1e-6, (1e-12, 1e-1), "the trust method's relative tolerance"),
    "TWIN_TRUST_FINISH": (bool, True, None, "the trust method's epigraph finish"),
    "TWIN_TRUST_PEAKS": (bool, True, None, "points at the refined peaks on the trust method's grid"),
    "TWIN_PEAK_STAGES": (int, 2, (1, 10), "parabola stages per refined peak"),
}


def _parse(name: str, text: str):
    kind, _, bounds, what = SWITCHES[name]
    if kind is bool:
        if text not in ("0", "1"):
            raise InputError("environment", name, f"{text!r}; allowed: 0 or 1 ({what})")
        return text == "1"
    try:
        value = kind(text)
    except ValueError:
        raise InputError("environment", name, f"{text!r} is not a{'n integer' if kind is int else ' number'} "
                                              f"({what})") from None
    lo, hi = bounds
    if not lo <= value <= hi:
        raise InputError("environment", name, f"{value} outside the allowed range {lo} .. {hi} ({what})")
    return value


def value(name: str):
    """The switch's value: the environment's if set (validated), else its default."""
    text = os.environ.get(name)
    return SWITCHES[name][1] if text is None else _parse(name, text)


def active() -> dict[str, str]:
    """The switches set in the environment, as given (validated): ``{}`` for a default design."""
    out = {}
    for name in SWITCHES:
        if name in os.environ:
            _parse(name, os.environ[name])
            out[name] = os.environ[name]
    return out
