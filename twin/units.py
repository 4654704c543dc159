"""Unit conversions at the edges (scenario and rig files, plots, CLI).

Inside the twin everything is SI: m, s, kg, N, A, V, rad, rad/s. These
functions are the only place where rpm, mm, um or g mm are turned into SI.
"""
from __future__ import annotations

import math

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def rpm_to_rad_s(speed_rpm):
    """Speed in rpm to rad/s."""
    return speed_rpm / RPM_PER_RAD_S


def rad_s_to_rpm(speed_rad_s):
    """Speed in rad/s to rpm."""
    return speed_rad_s * RPM_PER_RAD_S


def rad_s_to_hz(omega_rad_s):
    """Angular frequency in rad/s to Hz."""
    return omega_rad_s / (2.0 * math.pi)


def g_mm_to_kg_m(unbalance_g_mm):
    """Unbalance in g mm to kg m (1 g mm = 1e-6 kg m)."""
    return unbalance_g_mm * 1e-6
