"""The calibrated object: a rig with its run-up controller pair, and how a tunable changes it.

A :class:`Setup` is the rig (:class:`twin.inputs.rig.RigSpec`) with the two decentral
PID sets of the paper's run-up (below / above the switch speed). Tunables are
read and written by name (``twin.calibrate.targets.TUNABLE_PATTERNS``) in the
units of their file keys (m, deg, A/m, ...); the specs stay frozen, a change
gives a new :class:`Setup`.
"""
from __future__ import annotations

import dataclasses as dc
import math
import re
from dataclasses import dataclass

from firmware_model.params import ParameterSet


@dataclass(frozen=True)
class Setup:
    """Rig + run-up controller sets (``low`` below ``switch_rpm``, ``high`` from it on)."""
    rig: object
    low: ParameterSet
    high: ParameterSet
    switch_rpm: float

    def controller_at(self, speed_rpm: float) -> ParameterSet:
        """The set in force at a speed (the run-up's schedule)."""
        return self.low if speed_rpm < self.switch_rpm else self.high


def get_value(s: Setup, name: str) -> float:
    """A tunable's present value (file units)."""
    rot = s.rig.rotor
    if m := re.fullmatch(r"rotor\.modal_damping_ratios\[(\d+)\]", name):
        i = int(m.group(1))
        return rot.modal_damping_ratios[i] if i < len(rot.modal_damping_ratios) else rot.default_modal_damping_ratio
    if name == "amb.air_gap_m":
        return s.rig.amb.air_gap_m
    if name == "pmsm.magnetic_gap_m":
        return s.rig.pmsm.magnetic_gap_m
    if m := re.fullmatch(r"rotor\.unbalances\[(\d+)\]\.phase_deg", name):
        return math.degrees(rot.unbalances[int(m.group(1))].phase_rad)
    if m := re.fullmatch(r"(low|high)\.position\.(upper|lower|both)\.(\w+)", name):
        ps = getattr(s, m.group(1))
        side = "upper" if m.group(2) == "both" else m.group(2)
        return getattr(getattr(ps, f"pos_{side}"), m.group(3))
    raise KeyError(name)


def _set_gain(ps: ParameterSet, side: str, key: str, value: float) -> ParameterSet:
    sides = ("upper", "lower") if side == "both" else (side,)
    return dc.replace(ps, **{f"pos_{sd}": dc.replace(getattr(ps, f"pos_{sd}"), **{key: value}) for sd in sides})


def set_value(s: Setup, name: str, value: float) -> Setup:
    """A new :class:`Setup` with one tunable changed."""
    rig, rot = s.rig, s.rig.rotor
    if m := re.fullmatch(r"rotor\.modal_damping_ratios\[(\d+)\]", name):
        i = int(m.group(1))
        ratios = list(rot.modal_damping_ratios)
        while len(ratios) <= i:
            ratios.append(rot.default_modal_damping_ratio)
        ratios[i] = value
        return dc.replace(s, rig=dc.replace(rig, rotor=dc.replace(rot, modal_damping_ratios=tuple(ratios))))
    if name == "amb.air_gap_m":
        return dc.replace(s, rig=dc.replace(rig, amb=dc.replace(rig.amb, air_gap_m=value)))
    if name == "pmsm.magnetic_gap_m":
        return dc.replace(s, rig=dc.replace(rig, pmsm=dc.replace(rig.pmsm, magnetic_gap_m=value)))
    if m := re.fullmatch(r"rotor\.unbalances\[(\d+)\]\.phase_deg", name):
        ub = list(rot.unbalances)
        k = int(m.group(1))
        ub[k] = dc.replace(ub[k], phase_rad=math.radians(value))
        return dc.replace(s, rig=dc.replace(rig, rotor=dc.replace(rot, unbalances=tuple(ub))))
    if m := re.fullmatch(r"(low|high)\.position\.(upper|lower|both)\.(\w+)", name):
        which, side, key = m.groups()
        return dc.replace(s, **{which: _set_gain(getattr(s, which), side, key, value)})
    raise KeyError(name)


def tie_kd(s: Setup, ratio: float | None) -> Setup:
    """Apply the paper's Kd reduction: the high set's Kd = ``ratio`` x the low set's (both bearings)."""
    if ratio is None:
        return s
    high = s.high
    for side in ("upper", "lower"):
        high = _set_gain(high, side, "kd_a_s_per_m", ratio * getattr(s.low, f"pos_{side}").kd_a_s_per_m)
    return dc.replace(s, high=high)


def is_phase(name: str) -> bool:
    """Unbalance phases only change the forcing, not the closed loop (cheap to vary)."""
    return name.endswith(".phase_deg")
