"""Scenario files: what a run does, declared in TOML and validated before anything runs.

A scenario names a rig, a controller parameter set, a speed profile of
typed steps (PyBaMM's "do this for this long"), parameter/bias switches
(at a time or when the speed first passes a value), faults and the run's
options. Speeds are in rpm and times in s at this edge only; the compiled
:class:`Scenario` is SI.

Example::

    [scenario]
    name = "runup_0_30k"
    rig = "rigs/reference.toml"                 # relative to this file
    controller = "../firmware_model/params/pid_runup_low_speed.toml"
    seed = 1

    [[speed]]
    kind = "ramp"          # "ramp" to to_rpm, or "hold"
    to_rpm = 30000.0
    duration_s = 300.0

    [[switch]]
    at_speed_rpm = 6000.0   # or at_time_s
    controller = "../firmware_model/params/pid_runup_high_speed.toml"

    [[fault]]
    kind = "sensor_lost"    # sensor_lost | supply_dip | unbalance_jump | controller_off
    at_time_s = 2.0
    channel = "upper_x"
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from twin import units
from twin.checks import check_file_stem, num
from twin.errors import InputError
from twin.tomlread import Table, load_toml

CHANNELS = ("upper_x", "upper_y", "lower_x", "lower_y")
FAULT_KINDS = ("sensor_lost", "supply_dip", "unbalance_jump", "controller_off")
LOG_LEVELS = ("full", "overview", "off")
#: longest run a scenario may ask for (s): a fatigue test of 10,000 cycles of 24 s
MAX_DURATION_S = 3.0e5
#: one speed step longer than an hour, or a run longer than PLAUSIBLE_RUN_S, is allowed but
#: warned about: at 40 kHz it takes hours of wall time (and TB of log); the usual cause is a
#: duration in ms written as s
PLAUSIBLE_STEP_S = (1e-4, 3600.0, "a duration in ms written as s?")
PLAUSIBLE_RUN_S = 3600.0


@dataclass(frozen=True)
class SpeedSegment:
    """Constant angular acceleration from ``t0_s`` for ``duration_s`` (SI)."""
    t0_s: float
    duration_s: float
    omega0_rad_s: float
    omega1_rad_s: float


@dataclass(frozen=True)
class Switch:
    """Load another controller parameter set (and its bias current) at a time or speed."""
    at_time_s: float | None
    at_speed_rad_s: float | None
    controller: Path


@dataclass(frozen=True)
class Fault:
    """A fault from ``at_time_s`` for ``duration_s`` (``inf`` = to the end)."""
    kind: str
    at_time_s: float
    duration_s: float
    channel: int = -1                       # sensor_lost
    supply_voltage_v: float = math.nan      # supply_dip
    unbalance_kg_m: float = 0.0             # unbalance_jump
    unbalance_phase_rad: float = 0.0
    node: int = -1


@dataclass(frozen=True)
class Cycle:
    """A scenario's ``[cycle]``: ramp up, hold, ramp down, hold, ``cycles`` times from ``t0_s`` (SI)."""
    low_rad_s: float
    high_rad_s: float
    ramp_up_s: float
    hold_high_s: float
    ramp_down_s: float
    hold_low_s: float
    cycles: int
    t0_s: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (SI)."""
    name: str
    source: Path
    text: str
    rig_path: Path
    controller: Path
    seed: int
    segments: tuple[SpeedSegment, ...]
    switches: tuple[Switch, ...] = ()
    faults: tuple[Fault, ...] = ()
    log: str = "full"
    noise: bool = True
    runout: bool = True
    unbalance: bool = True
    speed_cell_rpm: float = 10.0
    envelope_window_s: float = 0.01
    shape_rate_hz: float = 100.0
    #: the longest speed step: its key (``speed[i].duration_s`` or ``cycle.*``) and duration (s)
    longest_step: tuple[str, float] = ("", 0.0)
    cycle: Cycle | None = None

    @property
    def duration_s(self) -> float:
        last = self.segments[-1]
        return last.t0_s + last.duration_s

    @property
    def max_speed_rad_s(self) -> float:
        return max(max(s.omega0_rad_s, s.omega1_rad_s) for s in self.segments)

    def speed_at(self, t_s: float) -> float:
        """Spin speed (rad/s) of the profile at time ``t_s`` (held after the last step)."""
        return _speed_at(self.segments, t_s)

    def first_time_at_speed(self, w_rad_s: float) -> float | None:
        """First time (s) at which the profile passes ``w_rad_s``; ``None`` if it never does."""
        return _first_time_at_speed(self.segments, w_rad_s)

    def switch_time_s(self, sw: Switch) -> float | None:
        """Time (s) at which ``sw`` fires; ``None`` if never."""
        return sw.at_time_s if sw.at_time_s is not None else self.first_time_at_speed(sw.at_speed_rad_s)

    def controller_speed_ranges(self) -> list[tuple[Path, float, float]]:
        """``(controller file, lowest, highest speed in rad/s)`` over each interval a set is in use.

        The initial set runs from 0 s to the first switch, each switch's set
        until the next one fires (switches in firing order), the last to the end.
        """
        fired = sorted((t, i) for i, sw in enumerate(self.switches) if (t := self.switch_time_s(sw)) is not None)
        starts = [(0.0, self.controller)] + [(t, self.switches[i].controller) for t, i in fired]
        out = []
        for k, (ta, ctrl) in enumerate(starts):
            tb = starts[k + 1][0] if k + 1 < len(starts) else self.duration_s
            times = [ta, tb] + [s.t0_s for s in self.segments if ta < s.t0_s < tb]
            w = [self.speed_at(t) for t in times]
            out.append((ctrl, min(w), max(w)))
        return out


def _path(t: Table, key: str, base: Path) -> Path:
    rel = t.string(key)
    p = (base / rel).resolve()
    if p.is_dir():
        raise t.error(key, f"{rel!r} is a folder (resolved to {p}); expected a file")
    if not p.is_file():
        raise t.error(key, f"file {rel!r} not found (resolved to {p})")
    return p


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file, its rig and its controller files.

    Raises
    ------
    InputError
        For any problem, naming the file, the key and the allowed range,
        before anything is simulated or written.
    """
    path = Path(path)
    top = load_toml(path)
    base = path.resolve().parent
    sc = top.table("scenario")
    name = check_file_stem(sc.string("name", default=path.stem), str(path), "scenario.name")
    sc.string("description", default="")
    rig_path = _path(sc, "rig", base)
    controller = _path(sc, "controller", base)
    seed = sc.integer("seed", lo=0, hi=2**31 - 1, default=0)
    initial_rpm = sc.number("initial_speed_rpm", lo=0, hi=200000, default=0.0)
    sc.done()

    from twin.inputs.rig import load_rig, require_controlled_rig
    rig = load_rig(rig_path)
    require_controlled_rig(rig, "a scenario run")
    max_rpm = units.rad_s_to_rpm(rig.max_speed_rad_s)

    segments = []
    t0, w0 = 0.0, units.rpm_to_rad_s(initial_rpm)
    if initial_rpm > max_rpm:
        raise InputError(str(path), "scenario.initial_speed_rpm",
                         f"{num(initial_rpm)} exceeds the rig's max_speed_rpm; allowed [0, {num(max_rpm)}]")
    steps = top.tables("speed", min_count=1)
    longest = ("", 0.0)
    for st in steps:
        kind = st.string("kind", choices=("ramp", "hold"))
        dur = st.number("duration_s", lo=0, lo_open=True, hi=MAX_DURATION_S, plausible=PLAUSIBLE_STEP_S)
        if dur > longest[1]:
            longest = (st.key("duration_s"), dur)
        repeat = st.integer("repeat", lo=1, hi=100000, default=1) if kind == "hold" else 1
        if kind == "ramp":
            to_rpm = st.number("to_rpm", lo=0, hi=max_rpm)
            w1 = units.rpm_to_rad_s(to_rpm)
        else:
            w1 = w0
        st.done()
        for _ in range(repeat):
            segments.append(SpeedSegment(t0, dur, w0, w1))
            t0 += dur
        w0 = w1
    cyc = top.table("cycle", required=False)
    cycle = None
    if cyc is not None:
        # fatigue cycling: ramp up, hold, ramp down, hold, repeated (paper Section 4)
        lo_w = units.rpm_to_rad_s(cyc.number("low_rpm", lo=0, hi=max_rpm))
        hi_w = units.rpm_to_rad_s(cyc.number("high_rpm", lo=0, hi=max_rpm))
        up = cyc.number("ramp_up_s", lo=0, lo_open=True, hi=3600)
        hold_hi = cyc.number("hold_high_s", lo=0, hi=3600)
        down = cyc.number("ramp_down_s", lo=0, lo_open=True, hi=3600)
        hold_lo = cyc.number("hold_low_s", lo=0, hi=3600)
        n = cyc.integer("cycles", lo=1, hi=200000)
        cyc.done()
        if abs(w0 - lo_w) > 1e-9:
            raise cyc.error("low_rpm", f"the speed steps end at {_rpm_text(w0)} rpm; "
                                       f"the cycle must start there")
        cycle = Cycle(lo_w, hi_w, up, hold_hi, down, hold_lo, n, t0)
        for _ in range(n):
            for dur, a, b in ((up, lo_w, hi_w), (hold_hi, hi_w, hi_w), (down, hi_w, lo_w), (hold_lo, lo_w, lo_w)):
                if dur > 0:
                    segments.append(SpeedSegment(t0, dur, a, b))
                    t0 += dur
    if t0 > MAX_DURATION_S:
        raise InputError(str(path), "speed", f"total duration {num(t0)} s exceeds {num(MAX_DURATION_S)} s")
    segments = tuple(segments)

    switches = []
    for sw in top.tables("switch", required=False):
        at_t = _before_end(sw, "at_time_s", t0) if sw.has("at_time_s") else None
        at_rpm = sw.number("at_speed_rpm", lo=0, hi=max_rpm) if sw.has("at_speed_rpm") else None
        at_w = units.rpm_to_rad_s(at_rpm) if at_rpm is not None else None
        if (at_t is None) == (at_w is None):
            raise sw.error("at_time_s", "give exactly one of at_time_s (s) or at_speed_rpm (rpm)")
        if at_rpm is not None:
            _check_reached(sw, at_rpm, segments)
        switches.append(Switch(at_t, at_w, _path(sw, "controller", base)))
        sw.done()

    faults = []
    for ft in top.tables("fault", required=False):
        kind = ft.string("kind", choices=FAULT_KINDS)
        at = _before_end(ft, "at_time_s", t0)
        dur = ft.number("duration_s", lo=0, lo_open=True, hi=MAX_DURATION_S, default=math.inf) \
            if ft.has("duration_s") else math.inf
        kw = {}
        if kind == "sensor_lost":
            kw["channel"] = CHANNELS.index(ft.string("channel", choices=CHANNELS))
        elif kind == "supply_dip":
            kw["supply_voltage_v"] = ft.number("supply_voltage_v", lo=0, hi=rig.amplifier.supply_voltage_v)
        elif kind == "unbalance_jump":
            kw["unbalance_kg_m"] = units.g_mm_to_kg_m(ft.number("unbalance_g_mm", lo=0, lo_open=True, hi=1e5))
            kw["unbalance_phase_rad"] = math.radians(ft.number("phase_deg", lo=-360, hi=360, default=0.0))
            loc = ft.string("location", choices=tuple(rig.rotor.locations), default="specimen")
            kw["node"] = rig.rotor.locations[loc]
        ft.done()
        faults.append(Fault(kind, at, dur, **kw))

    opt = top.table("simulation", required=False)
    # 10 rpm cells: halving them changes a run-up's peak deflections by < 0.1 % (tests/test_sim_runup.py)
    log, noise, runout, unb, cell, env, shape = "full", True, True, True, 10.0, 0.01, 100.0
    if opt is not None:
        log = opt.string("log", choices=LOG_LEVELS, default=log)
        noise = opt.boolean("noise", default=noise)
        runout = opt.boolean("runout", default=runout)
        unb = opt.boolean("unbalance", default=unb)
        cell = opt.number("speed_cell_rpm", lo=0.1, hi=1000.0, default=cell)
        env = opt.number("envelope_window_s", lo=1e-3, hi=10.0, default=env)
        shape = opt.number("shape_rate_hz", lo=1.0, hi=4000.0, default=shape)
        opt.done()
    top.done()

    # the controller files must load (names their own keys on error)
    from firmware_model.params import load_params
    load_params(controller)
    for sw in switches:
        load_params(sw.controller)
    return Scenario(name=name, source=path.resolve(), text=top.text, rig_path=rig_path,
                    controller=controller, seed=seed, segments=tuple(segments), switches=tuple(switches),
                    faults=tuple(faults), log=log, noise=noise, runout=runout, unbalance=unb, speed_cell_rpm=cell,
                    envelope_window_s=env, shape_rate_hz=shape, longest_step=longest, cycle=cycle)


def _before_end(t: Table, key: str, end_s: float) -> float:
    """A time (s) in ``[0, end_s)``: at or after the end of the run a switch or fault never fires."""
    at = t.number(key, lo=0)
    if at >= end_s:
        raise t.error(key, f"{num(at)} s is not before the end of the run ({num(end_s)} s), so it never "
                           f"fires; allowed [0, {num(end_s)})")
    return at


def _check_reached(sw: Table, at_rpm: float, segments) -> None:
    """A switch speed must be passed before the end of the run, or the switch never fires."""
    t_at = _first_time_at_speed(segments, units.rpm_to_rad_s(at_rpm))
    end = segments[-1].t0_s + segments[-1].duration_s
    if t_at is None:
        lo = min(min(s.omega0_rad_s, s.omega1_rad_s) for s in segments)
        hi = max(max(s.omega0_rad_s, s.omega1_rad_s) for s in segments)
        raise sw.error("at_speed_rpm", f"{num(at_rpm)} rpm is never reached, so the switch never fires; "
                                       f"the speed profile covers [{_rpm_text(lo)}, {_rpm_text(hi)}] rpm")
    if t_at > end - 1e-6:
        raise sw.error("at_speed_rpm", f"{num(at_rpm)} rpm is reached only at the end of the run "
                                       f"({num(end)} s), so the switch never fires")


def _speed_at(segments, t_s: float) -> float:
    for s in reversed(segments):
        if t_s >= s.t0_s:
            tau = min(t_s - s.t0_s, s.duration_s)
            return s.omega0_rad_s + (s.omega1_rad_s - s.omega0_rad_s) * tau / s.duration_s
    return segments[0].omega0_rad_s


def _first_time_at_speed(segments, w: float) -> float | None:
    for s in segments:
        lo, hi = sorted((s.omega0_rad_s, s.omega1_rad_s))
        if lo <= w <= hi:
            if s.omega1_rad_s == s.omega0_rad_s:
                return s.t0_s
            return s.t0_s + (w - s.omega0_rad_s) / (s.omega1_rad_s - s.omega0_rad_s) * s.duration_s
    return None


def _rpm_text(w_rad_s: float) -> str:
    """A speed in rpm for messages; rounded to 1e-6 rpm, which removes only the rpm -> rad/s round trip."""
    return num(round(units.rad_s_to_rpm(w_rad_s), 6))
