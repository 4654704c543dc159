"""The AMB rotor's remagnetisation waveform and its counting, shared by :mod:`twin.thermal.losses`,
:mod:`twin.thermal.fluxdepth` and :mod:`twin.thermal.rotorloss` (SI: T, rad, kg).

* :func:`rotor_waveform`: the flux density a rotor surface point sees over one revolution (the 8 pole
  flux densities, linear to zero at each slot centre; docs in :mod:`twin.thermal.losses`);
* :func:`rainflow_ranges`: rainflow counting (ASTM E1049-85) of a periodic sequence;
* :data:`C_EXCESS`: ``(2 pi)^1.5 <|cos|^1.5>``, the excess-loss normalisation (Bertotti 1998);
* :func:`lamination_mass_kg`: the added (lamination) mass of the stack at a rotor location.
"""
from __future__ import annotations

import math

import numpy as np

#: mean of |cos|^1.5 over a period: Gamma(5/4) / (sqrt(pi) Gamma(7/4))
_MEAN_ABS_COS_1P5 = math.gamma(1.25) / (math.sqrt(math.pi) * math.gamma(1.75))
C_EXCESS = (2.0 * math.pi) ** 1.5 * _MEAN_ABS_COS_1P5


def _turning_points(b: np.ndarray) -> np.ndarray:
    """The periodic sequence's reversals, rotated to start at the largest |B|, closed (first = last)."""
    k0 = int(np.argmax(np.abs(b)))
    x = np.roll(b, -k0)
    x = np.append(x, x[0])
    keep = [x[0]]
    for v in x[1:]:
        if v == keep[-1]:
            continue
        if len(keep) >= 2 and (keep[-1] - keep[-2]) * (v - keep[-1]) > 0:
            keep[-1] = v          # still rising / falling
        else:
            keep.append(v)
    return np.asarray(keep)


def rainflow_ranges(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rainflow count (ASTM E1049-85, three-point rule) of a periodic sequence.

    Returns the ranges ``dB`` and their counts (1 per full cycle, 0.5 per residual half cycle);
    started at the largest |B| a periodic sequence leaves no residue but the closing half cycles.
    """
    ranges, counts, stack = [], [], []
    for v in _turning_points(np.asarray(b, dtype=float)):
        stack.append(v)
        while len(stack) >= 3:
            x = abs(stack[-1] - stack[-2])
            y = abs(stack[-2] - stack[-3])
            if x < y:
                break
            if len(stack) == 3:    # y contains the starting point: a half cycle
                ranges.append(y)
                counts.append(0.5)
                del stack[0]
            else:
                ranges.append(y)
                counts.append(1.0)
                del stack[-3:-1]
    for a, c in zip(stack[:-1], stack[1:]):
        ranges.append(abs(c - a))
        counts.append(0.5)
    return np.asarray(ranges), np.asarray(counts)


def rotor_waveform(pole_b_t: np.ndarray, slot_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Flux density a rotor surface point sees over one revolution, as nodes (angle in rad, B in T).

    Poles at ``theta_p = -22.5 deg + 45 deg p`` (:func:`twin.magnetics.compile_amb`), each face
    ``(1 - slot_fraction) 45 deg`` wide with its own ``B_p``; zero at each slot centre.
    The rotor point at angle ``phi`` (rotor frame) is under the stator angle ``phi`` at time 0;
    turning forward it meets the poles in increasing order.
    """
    pitch = math.pi / 4
    half = 0.5 * (1.0 - slot_fraction) * pitch
    ang, val = [], []
    for p in range(8):
        c = -math.pi / 8 + p * pitch
        ang += [c - half, c + half, c + 0.5 * pitch]
        val += [pole_b_t[p], pole_b_t[p], 0.0]
    ang = np.asarray(ang) - (ang[0])
    return ang, np.asarray(val)


def lamination_mass_kg(rig, location: str, stack_length_m: float) -> float:
    """Added (lamination) mass on the rotor elements within +-stack/2 of ``location`` (kg)."""
    z = np.asarray(rig.rotor.node_z_m)
    zc = z[rig.rotor.locations[location]]
    m = 0.0
    for e, el in enumerate(rig.rotor.elements):
        a, b = max(z[e], zc - stack_length_m / 2), min(z[e + 1], zc + stack_length_m / 2)
        if b > a:
            m += el.added_mass_per_length_kg_m * (b - a)
    return m
