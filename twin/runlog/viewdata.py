"""The view layer's names and data: entity paths, time line, rates, the plotted quantities and
:class:`ViewData`, the one record that :mod:`twin.runlog.viewlayer` collects from a log and its
writers (:mod:`twin.runlog.viewrrd`, :mod:`twin.runlog.viewpanels`) and blueprint
(:mod:`twin.runlog.viewblueprint`) read. It imports nothing of theirs, so every arrow points down.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TIMELINE = "time"
#: windows per run: 2 samples each per series; ~20,000 points per plotted line
TARGET_WINDOWS = 10_000
MIN_WINDOW_TICKS = 40
ORBIT_EVERY_S = 0.2
ORBIT_POINTS = 150
ORBIT_MIN_S, ORBIT_MAX_S = 0.005, 0.2  # length of an orbit strip: two revolutions, within these
SHAPE_RATE_HZ = 10.0
CAMPBELL_DECIMATION = 10

#: the rotor locations of the logged deflection nodes (paper node numbers)
#: (entity name, display name); entity names start with the node, so that Rerun lists them along the shaft
LOCATIONS = {2: ("n2_tdb_upper", "TDB upper"), 3: ("n3_amb_upper", "AMB upper"), 6: ("n6_amb_lower", "AMB lower"),
             8: ("n8_tdb_lower", "TDB lower"), 9: ("n9_specimen", "specimen")}
SUMMARY_KEYS = {2: "node2_touchdown_upper", 3: "node3_amb_upper", 6: "node6_amb_lower",
                8: "node8_touchdown_lower", 9: "node9_specimen"}
AXES = ("upper_x", "upper_y", "lower_x", "lower_y")
AXIS_NAMES = ("upper x", "upper y", "lower x", "lower y")
NEEDED = ("deflection", "sensor_position", "control_current", "coil_voltage", "current_ripple", "duty",
          "speed", "bias_current")
#: read when the log has them (older logs, and runs with one bias for both bearings, do not)
OPTIONAL = ("amb_rotor_loss", "lower_bias_current")


@dataclass(frozen=True)
class Quantity:
    """A plotted quantity: entity group, title, unit and how its columns come from a block."""

    key: str          # entity group: /plot/<key>/<name>
    title: str
    unit: str
    names: tuple[str, ...]
    labels: tuple[str, ...]


QUANTITIES = (
    Quantity("deflection", "radial deflection", "um", tuple(v[0] for v in LOCATIONS.values()),
             tuple(v[1] for v in LOCATIONS.values())),
    Quantity("position", "sensor position", "um", AXES, AXIS_NAMES),
    Quantity("current", "control current", "A", AXES, AXIS_NAMES),
    Quantity("voltage", "coil voltage", "V", AXES, AXIS_NAMES),
    Quantity("ripple", "current ripple (peak-to-peak in a cycle)", "A", AXES, AXIS_NAMES),
    Quantity("duty", "duty code", "counts", AXES, AXIS_NAMES),
    Quantity("rotor_loss", "AMB rotor loss (from the run's pole fluxes)", "W", ("upper", "lower"),
             ("AMB upper", "AMB lower")),
)



@dataclass
class ViewData:
    """Everything the view layer shows, computed from one pass over the log (SI unless named)."""

    tick_s: float
    window_ticks: int
    node_ids: tuple[int, ...]
    #: radial clearance of every node (m): the run summary's limits, else the channel defaults
    gaps_m: tuple[float, ...] = ()
    #: per quantity key: ticks (nw, 2, ncol) and values (nw, 2, ncol) of [min-or-max first, second]
    env_ticks: dict = field(default_factory=dict)
    env_values: dict = field(default_factory=dict)
    speed_ticks: np.ndarray | None = None
    speed_rpm: np.ndarray | None = None
    bias_ticks: list = field(default_factory=list)
    bias_a: list = field(default_factory=list)
    #: the lower bearing's bias of a run whose sets give it one of its own (its log's lower_bias_current;
    #: ``bias_a`` is then the upper bearing's), at every tick where it changed as ``bias_ticks``/``bias_a``;
    #: empty for one bias in both bearings
    lower_bias_ticks: list = field(default_factory=list)
    lower_bias_a: list = field(default_factory=list)
    orbit_ticks: list = field(default_factory=list)
    #: per "upper"/"lower" sensor and "upper_rotor"/"lower_rotor" (AMB node): strips (npts, 2) m
    orbits: dict = field(default_factory=lambda: {"upper": [], "lower": [], "upper_rotor": [], "lower_rotor": []})
    campbell_x: list = field(default_factory=list)
    campbell_speed: list = field(default_factory=list)
    episodes: list = field(default_factory=list)
    milestones: list = field(default_factory=list)
    end_tick: int = 0


#: bias samples that change within this many ticks of each other belong to one transition
#: (the bias amplifier's slew changes I_B every tick for ~1.5 ms)
BIAS_TRANSITION_GAP_TICKS = 40


def current_limit_path(sign: str, lower: bool) -> str:
    """Entity path of a +-I_B limit line of the current plot (``sign`` "+" or "-"; ``lower``: the lower
    bearing's own bias)."""
    return f"/limits/current/{sign}I_B" + ("_lower" if lower else "")


def bias_lines(d: ViewData) -> list[tuple[bool, str, list, list]]:
    """Each bearing's bias as the view names it: ``(lower, name, change ticks, values)``; one line "I_B" for
    one bias in both bearings, "I_B upper" and "I_B lower" where the lower bearing has a bias of its own."""
    if not d.lower_bias_ticks:
        return [(False, "I_B", d.bias_ticks, d.bias_a)]
    return [(False, "I_B upper", d.bias_ticks, d.bias_a), (True, "I_B lower", d.lower_bias_ticks, d.lower_bias_a)]


def bias_transitions(d: ViewData, lower: bool = False) -> list[tuple[int, int, float, float]]:
    """The bias changes of a run as ``(first_tick, last_tick, from_a, to_a)``, one per transition.

    ``d.bias_ticks`` / ``d.bias_a`` hold every tick at which I_B changed (the first entry is the
    start value); a slew of 60 ticks becomes one transition from the value before it to the
    value after it. ``lower``: the lower bearing's own bias (``d.lower_bias_ticks`` / ``d.lower_bias_a``).
    """
    ticks, values = (d.lower_bias_ticks, d.lower_bias_a) if lower else (d.bias_ticks, d.bias_a)
    out: list[tuple[int, int, float, float]] = []
    for k in range(1, len(ticks)):
        t = ticks[k]
        if out and t - out[-1][1] <= BIAS_TRANSITION_GAP_TICKS:
            out[-1] = (out[-1][0], t, out[-1][2], values[k])
        else:
            out.append((t, t, values[k - 1], values[k]))
    return out

