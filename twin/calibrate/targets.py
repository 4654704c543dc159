"""Calibration files: what to fit (tunables with bounds) against what (targets with their sources).

A calibration file is hand-written TOML (``scenarios/calibration/*.toml``)::

    [calibration]
    name = "paper_pid"
    controller_low = "../../firmware_model/params/pid_runup_low_speed.toml"   # below switch_rpm
    controller_high = "../../firmware_model/params/pid_runup_high_speed.toml" # from switch_rpm on
    switch_rpm = 6000.0
    kd_high_over_low = 0.64      # optional: the high set's Kd tied to the low set's (paper: -36 %)
    prior_weight = 0.1           # optional: pull towards the starting values, per prior_sigma

    [[tunable]]
    name = "amb.air_gap_m"       # see TUNABLE_PATTERNS
    lo = 0.36e-3
    hi = 0.44e-3
    prior_sigma = 0.02e-3        # optional, default (hi - lo) / 2
    reason = "paper Section 2.4: tuned to the measured S_ii"

    [[target]]
    name = "first_critical_rpm"
    quantity = "peak_speed_rpm"  # see QUANTITIES
    location = "specimen"
    range_rpm = [500.0, 4000.0]
    compare = "equal"            # equal (value +- tolerance) | at_least | at_most
    value = 1300.0
    tolerance = 65.0
    weight = 1.0                 # optional
    source = "paper Section 2.4, Fig. 7A: first critical speed passed at 1300 rpm"

Locations (``location``, ``over``, ``peak_of``) are those of
:data:`twin.analysis.unbalance_response.LOCATIONS` (the run summary's names plus
``current_upper``, ``current_lower``); the rig's ``touchdown_upper`` and
``touchdown_lower`` are accepted for ``tdb_upper`` and ``tdb_lower``.

Every key is checked before anything is computed; a bad file raises
:class:`twin.errors.InputError` naming the file, the key and the allowed range.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from twin.errors import InputError
from twin.tomlread import Table, load_toml
from twin.analysis.unbalance_response import LOCATION_ALIASES, LOCATIONS

#: quantity -> (required keys besides the common ones, unit shown in tables)
QUANTITIES = {
    "sensitivity_peak_db": (("controller", "channel", "speed_rpm"), "dB"),
    "peak_speed_rpm": (("location", "range_rpm"), "rpm"),
    "amplitude": (("location", "speed_rpm"), "um|A"),
    "amplitude_ratio_at_peak": (("location", "over", "peak_of", "range_rpm"), "-"),
    "peak_prominence": (("location", "range_rpm"), "-"),
    "peak_share": (("location", "range_rpm"), "-"),
    "max_peak_prominence": (("range_rpm",), "-"),  # optional exclude_rpm = [a, b]
}
COMPARE = ("equal", "at_least", "at_most")
#: a bound is fitted this many tolerances inside (see :meth:`Target.residual`)
BOUND_MARGIN = 0.1
#: tunable names (regular expressions) the calibration knows how to set
TUNABLE_PATTERNS = (
    r"rotor\.modal_damping_ratios\[(\d+)\]",
    r"amb\.air_gap_m",
    r"pmsm\.magnetic_gap_m",
    r"rotor\.unbalances\[(\d+)\]\.phase_deg",
    r"(low|high)\.position\.(upper|lower|both)\.(kp_a_per_m|ki_a_per_m_s|kd_a_s_per_m)",
)


@dataclass(frozen=True)
class Tunable:
    """One calibrated value, in the units of its file key."""
    name: str
    lo: float
    hi: float
    prior_sigma: float
    reason: str


@dataclass(frozen=True)
class Target:
    """One measured fact to meet.

    ``value``/``tolerance`` are in the quantity's display unit (dB, rpm, um
    for deflections, A for currents, plain ratios).
    """
    name: str
    quantity: str
    compare: str
    value: float
    tolerance: float
    weight: float
    source: str
    location: str = ""
    over: str = ""
    peak_of: str = ""
    range_rpm: tuple[float, float] = (0.0, 0.0)
    speed_rpm: float = 0.0
    controller: str = ""
    channel: str = ""
    exclude_rpm: tuple[float, float] | None = None

    def residual(self, metric: float) -> float:
        """Weighted residual: ``(metric - value)/tolerance``, one-sided for the bounds.

        A bound is aimed at ``BOUND_MARGIN`` tolerances inside it, so that a
        fit that ends on the bound still meets it once its values are rounded
        for the files.
        """
        if self.compare == "equal":
            return self.weight * (metric - self.value) / self.tolerance
        if self.compare == "at_least":
            return self.weight * min((metric - self.value) / self.tolerance - BOUND_MARGIN, 0.0)
        return self.weight * max((metric - self.value) / self.tolerance + BOUND_MARGIN, 0.0)

    def met(self, metric: float) -> bool:
        """Within tolerance (equal) or on the right side of the bound."""
        if self.compare == "equal":
            return abs(metric - self.value) <= self.tolerance
        return metric >= self.value if self.compare == "at_least" else metric <= self.value

    def wanted(self) -> str:
        """The paper's value as text, e.g. ``1300 +- 65`` or ``>= 1``."""
        if self.compare == "equal":
            return f"{self.value:g} +- {self.tolerance:g}"
        return f"{'>=' if self.compare == 'at_least' else '<='} {self.value:g}"


@dataclass(frozen=True)
class Calibration:
    """A calibration file, read and checked."""
    name: str
    source: str
    controller_low: Path
    controller_high: Path
    switch_rpm: float
    kd_high_over_low: float | None
    prior_weight: float
    tunables: tuple[Tunable, ...]
    targets: tuple[Target, ...]


def _range(t: Table, key: str, hi_rpm: float) -> tuple[float, float]:
    r = t.numbers(key, lo=0.0, hi=hi_rpm)
    if len(r) != 2 or not r[0] < r[1]:
        raise t.error(key, f"expected [low, high] with low < high (rpm, 0..{hi_rpm:g}), got {r!r}")
    return float(r[0]), float(r[1])


def _read_target(t: Table, max_rpm: float) -> Target:
    name = t.string("name")
    quantity = t.string("quantity", choices=tuple(QUANTITIES))
    kw = {}
    for key in QUANTITIES[quantity][0]:
        if key in ("location", "over", "peak_of"):
            loc = t.string(key, choices=LOCATIONS + tuple(LOCATION_ALIASES))
            kw[key] = LOCATION_ALIASES.get(loc, loc)
        elif key == "range_rpm":
            kw[key] = _range(t, key, max_rpm)
        elif key == "speed_rpm":
            kw[key] = t.number(key, lo=0.0, hi=max_rpm)
        elif key == "controller":
            kw[key] = t.string(key, choices=("low", "high"))
        elif key == "channel":
            kw[key] = t.string(key, choices=("upper", "lower"))
    if quantity == "max_peak_prominence" and t.has("exclude_rpm"):
        kw["exclude_rpm"] = _range(t, "exclude_rpm", max_rpm)
    compare = t.string("compare", choices=COMPARE)
    value = t.number("value")
    tolerance = t.number("tolerance", lo=0.0, lo_open=True)
    weight = t.number("weight", lo=0.0, lo_open=True, hi=1e3, default=1.0)
    source = t.string("source")
    if not source.strip():
        raise t.error("source", "must name where the value comes from (paper section / figure)")
    t.done()
    return Target(name=name, quantity=quantity, compare=compare, value=value, tolerance=tolerance,
                  weight=weight, source=source, **kw)


def _read_tunable(t: Table) -> Tunable:
    name = t.string("name")
    if not any(re.fullmatch(p, name) for p in TUNABLE_PATTERNS):
        raise t.error("name", f"{name!r} is not a known tunable; allowed: " + ", ".join(TUNABLE_PATTERNS))
    lo = t.number("lo")
    hi = t.number("hi")
    if not lo < hi:
        raise t.error("hi", f"{hi:g} must be larger than lo = {lo:g}")
    if name.endswith("gap_m") and not (0.0 < lo):
        raise t.error("lo", f"{lo:g} m: a gap must stay positive (allowed > 0)")
    if "modal_damping" in name and not (0.0 <= lo and hi <= 0.5):
        raise t.error("hi" if hi > 0.5 else "lo", "a modal damping ratio must lie in [0, 0.5]")
    if "position" in name and lo <= 0.0:
        raise t.error("lo", f"{lo:g}: a decentral PID gain must stay positive (allowed > 0)")
    sigma = t.number("prior_sigma", lo=0.0, lo_open=True, default=(hi - lo) / 2.0)
    reason = t.string("reason")
    t.done()
    return Tunable(name, lo, hi, sigma, reason)


def load_calibration(path: str | Path, *, max_rpm: float = 40000.0) -> Calibration:
    """Read and validate a calibration file (paths relative to it)."""
    path = Path(path)
    top = load_toml(path)
    c = top.table("calibration")
    name = c.string("name")
    c.string("description", default="")
    low = path.parent / c.string("controller_low")
    high = path.parent / c.string("controller_high")
    for key, p in (("controller_low", low), ("controller_high", high)):
        if not p.is_file():
            raise c.error(key, f"file {p} not found")
    switch = c.number("switch_rpm", lo=0.0, hi=max_rpm)
    kd_ratio = c.number("kd_high_over_low", lo=0.0, lo_open=True, hi=10.0) if c.has("kd_high_over_low") else None
    prior = c.number("prior_weight", lo=0.0, hi=100.0, default=0.1)
    c.done()
    tunables = tuple(_read_tunable(t) for t in top.tables("tunable", min_count=1))
    names = [u.name for u in tunables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(str(path), "tunable.name", f"each tunable once; repeated: {', '.join(dup)}")
    if kd_ratio is not None:
        tied = [n for n in names if n.startswith("high.") and n.endswith("kd_a_s_per_m")]
        if tied:
            raise InputError(str(path), "tunable.name", f"{tied[0]} is tied to the low set by kd_high_over_low")
    targets = tuple(_read_target(t, max_rpm) for t in top.tables("target", min_count=1))
    tnames = [t.name for t in targets]
    dup = sorted({n for n in tnames if tnames.count(n) > 1})
    if dup:
        raise InputError(str(path), "target.name", f"each target name once; repeated: {', '.join(dup)}")
    top.done()
    return Calibration(name, str(path), low, high, switch, kd_ratio, prior, tunables, targets)
