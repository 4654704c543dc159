"""Weighting functions of the generalized plant (paper Section 3.1, Eqs. 12-16, and Eq. 21).

All weights are diagonal (the same scalar function on every channel) and
dimensionless after scaling: an input weight maps a normalised disturbance
``w`` (|w| <= 1) to its physical size, an output weight maps a physical
output to a fraction of what is allowed. Angular frequencies are
``2 pi f`` with ``f`` in Hz as the paper gives them.

* ``W_dq = k_dq diag(1/dq_max)`` (Eq. 12), ``k_dq = 1.25``, ``dq_max`` = 0.2, 0.4, 0.4,
  0.2, 2 mm at nodes 2, 3, 6, 8, 9 (touchdown upper, AMB upper, AMB lower, touchdown
  lower, specimen), x and y.
* ``W_I(s) = k_I / I_B (s + w2) w1 / ((s + w1) w2)``, ``W_U(s)`` the same with ``1/U_max``
  (Eq. 13): ``k = 1.6``, ``w1 = 2 pi 5 kHz``, ``w2 = 2 pi 500 Hz``: gain ``k/I_B`` at low
  frequency, ten times that above 5 kHz.
* ``W_n(s) = n_max (3 s + 3 w_n)/(s + 3 w_n)`` (Eq. 14), ``w_n = 2 pi 500 Hz``,
  ``n_max`` = 1 um (position), 1.2 mA (current). **Reading of Eq. 14:** the paper typesets
  ``(3s + 3 w_n I)/(s + 3 w_n) I``; the inner ``I`` is the identity that belongs outside
  (a scalar numerator cannot carry it). So the weight is ``n_max`` at low frequency
  (3 w_n / 3 w_n = 1; the measured noise level, as the text says it is "scaled with" n_max),
  has its zero at ``w_n`` (500 Hz) and its pole at ``3 w_n`` (1.5 kHz), and is ``3 n_max``
  at high frequency: "the gain ... again increased for high frequencies", as the text says.
  The alternative reading with the zero at ``3 w_n`` (numerator ``3(s + w_n)`` misplaced)
  would give a DC gain of 1/3 n_max, below the measured noise, which contradicts the text.
* ``W_Ud = U_d,max = 0.1 U_max`` (Eq. 15).
* ``W_Fun(s, Omega) = (0.02 Omega s)^4 / (s^2 + 0.02 Omega s + Omega^2)^4 Omega^2/sqrt(2)
  diag(m_i e_i)`` (Eq. 16): a fourth-order band-pass at the spin speed (gain 1 at
  ``s = j Omega``) times the unbalance force amplitude ``m e Omega^2``, split over the x and y
  inputs (1/sqrt(2) each, so any phase between them gives at most ``m e Omega^2``). At
  ``Omega = 0`` the weight is zero (no unbalance force).
* ``W_S(s) = 10^-0.6 (s + w_S2)/(s + w_S1)`` (Eq. 21), ``w_S1 = 2 pi 1 mHz``, ``w_S2 =
  2 pi 1.5 Hz``. **Reading of Eq. 21:** the paper sets the fraction inside the exponent
  (``10^{-0.6 (s + w_S2)/(s + w_S1)}``), which is not a rational transfer function and
  could not be a state-space weight in ``hinfstruct``. We read it as the constant
  ``10^-0.6`` (the 12 dB ISO limit, as the text says: "divided by 10^0.6 (12 dB)") times a
  first-order lag-lead: ``10^-0.6`` above 1.5 Hz, rising to ``10^-0.6 * 1500`` below 1 mHz,
  which gives the "good tracking at low frequencies" and keeps the first backward mode
  from sinking to very low frequencies that the text names as its purpose.
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class FirstOrderWeight:
    """``gain (s + zero) / (s + pole)`` (zero and pole in rad/s); ``pole = None``: constant ``gain``."""
    gain: float
    zero: float | None = None
    pole: float | None = None

    def at(self, s: np.ndarray) -> np.ndarray:
        """Complex value at ``s`` (array, rad/s)."""
        s = np.asarray(s, complex)
        if self.pole is None:
            return np.full(s.shape, self.gain, complex)
        return self.gain * (s + self.zero) / (s + self.pole)

    def tf(self) -> control.TransferFunction:
        """As a python-control ``TransferFunction``."""
        if self.pole is None:
            return control.tf([self.gain], [1.0])
        return control.tf([self.gain, self.gain * self.zero], [1.0, self.pole])


@dataclass(frozen=True)
class DesignSpec:
    """Every number of the paper's weighted plant (Section 3.1-3.2); SI units.

    ``dq_max_m`` is in the order of :data:`twin.analysis.linear.DEFLECTION_LOCATIONS`.
    """
    k_dq: float = 1.25
    dq_max_m: tuple[float, ...] = (0.2e-3, 0.4e-3, 0.4e-3, 0.2e-3, 2.0e-3)
    k_i: float = 1.6
    k_u: float = 1.6
    f_w1_hz: float = 5000.0
    f_w2_hz: float = 500.0
    n_q_max_m: float = 1.0e-6
    n_i_max_a: float = 1.2e-3
    f_wn_hz: float = 500.0
    ud_fraction: float = 0.1
    bandpass_relative_width: float = 0.02
    s_limit: float = 10.0 ** -0.6
    f_s1_hz: float = 1.0e-3
    f_s2_hz: float = 1.5
    #: speed always included in both design sets (the paper's overshoot margin)
    overshoot_speed_rpm: float = 31_000.0


def w_dq(spec: DesignSpec) -> np.ndarray:
    """Eq. 12: ``(10,)`` gains on ``dq`` (x, y at each location), 1/m."""
    return np.repeat(spec.k_dq / np.asarray(spec.dq_max_m), 2)


def w_current(spec: DesignSpec, bias_a: float) -> FirstOrderWeight:
    """Eq. 13, ``W_I`` (1/A)."""
    w1, w2 = TWO_PI * spec.f_w1_hz, TWO_PI * spec.f_w2_hz
    return FirstOrderWeight(spec.k_i / bias_a * w1 / w2, w2, w1)


def w_voltage(spec: DesignSpec, u_max_v: float) -> FirstOrderWeight:
    """Eq. 13, ``W_U`` (1/V)."""
    w1, w2 = TWO_PI * spec.f_w1_hz, TWO_PI * spec.f_w2_hz
    return FirstOrderWeight(spec.k_u / u_max_v * w1 / w2, w2, w1)


def w_noise(n_max: float, spec: DesignSpec) -> FirstOrderWeight:
    """Eq. 14: ``n_max (3 s + 3 w_n)/(s + 3 w_n)`` (m or A)."""
    wn = TWO_PI * spec.f_wn_hz
    return FirstOrderWeight(3.0 * n_max, wn, 3.0 * wn)


def w_voltage_disturbance(spec: DesignSpec, u_max_v: float) -> FirstOrderWeight:
    """Eq. 15: ``U_d,max = 0.1 U_max`` (V)."""
    return FirstOrderWeight(spec.ud_fraction * u_max_v)


def w_sensitivity(spec: DesignSpec) -> FirstOrderWeight:
    """Eq. 21 (as read in the module docstring)."""
    return FirstOrderWeight(spec.s_limit, TWO_PI * spec.f_s2_hz, TWO_PI * spec.f_s1_hz)


def unbalance_bandpass(s: np.ndarray, omega: float, spec: DesignSpec) -> np.ndarray:
    """Eq. 16's band-pass ``(b s)^4 / (s^2 + b s + Omega^2)^4``, ``b = 0.02 Omega``; 0 at Omega = 0."""
    s = np.asarray(s, complex)
    if omega <= 0.0:
        return np.zeros(s.shape, complex)
    b = spec.bandpass_relative_width * omega
    return (b * s) ** 4 / (s * s + b * s + omega * omega) ** 4


def unbalance_gains(unbalances_kg_m, omega: float) -> np.ndarray:
    """Eq. 16's constant part: ``(8,)`` = ``m_i e_i Omega^2 / sqrt(2)`` for x and y of each plane (N)."""
    return np.repeat(np.asarray(unbalances_kg_m, float) * omega ** 2 / np.sqrt(2.0), 2)


def unbalance_bandpass_tf(omega: float, spec: DesignSpec) -> control.TransferFunction:
    """Eq. 16's band-pass as a ``TransferFunction`` (zero at Omega = 0)."""
    if omega <= 0.0:
        return control.tf([0.0], [1.0])
    b = spec.bandpass_relative_width * omega
    den = np.array([1.0])
    for _ in range(4):
        den = np.polymul(den, [1.0, b, omega * omega])
    return control.tf([b ** 4, 0, 0, 0, 0], den)
