"""Synchronous compensation in the design model: the firmware's generalized notch at a design speed.

The firmware (``firmware_model/DATAPATH.md`` step 0b; Herzog, Bühler, Gähler, Larsonneur, "Unbalance
compensation using generalized notch filters in the multivariable feedback of magnetic bearings",
IEEE Trans. Control Syst. Technol. 4(5), 1996) subtracts from each position channel the estimate
``y_hat = N(s) e`` of its synchronous part,

    N(s) = k (s cos xi - Omega sin xi) / (s^2 + Omega^2)      (k in 1/s, xi the phase per bearing),

and feeds ``y_c = y - y_hat`` to the controller. At a fixed speed the notch is linear and
time-invariant. In force-free mode ``e = y_c``, so ``y_c = F(s) y`` with

    F(s) = 1 / (1 + N(s)) = (s^2 + Omega^2) / (s^2 + k cos xi s + Omega^2 - k Omega sin xi),

which is zero at ``s = +-j Omega``: the controller sees no 1x, the bearings give no 1x force, the rotor
turns about its inertia axis. The design closes the loop through ``K(s) diag(F, F, F, F, 1, 1, 1, 1)``;
this module gives ``F`` per channel and its realisation (two states per channel,
``x' = (A_n - B_n C_n) x + B_n y``, ``y_c = y - C_n x``, with ``A_n = [[0, 1], [-Omega^2, 0]]``,
``B_n = [0; 1]``, ``C_n = k [-Omega sin xi, cos xi]``), so that the stability test and the exact norms
see the notch's poles too. Force-free mode only: in runout mode ``F = 1 - N`` has its poles on the
imaginary axis (the loop drives the sensor's 1x to zero with whatever current that takes), which is
not a lever for a lower bias (it raises the 1x current).

The notch is switched on at ``from_rpm`` and above (a run-up passes its rigid-body criticals with the
bearings' 1x force; the twin's run-up switched on at 8,000 rpm touched down at the 12,225 rpm critical).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MODES = ("force_free",)


@dataclass(frozen=True)
class DesignCompensation:
    """The notch of the design model: gain (1/s) and phase (deg) per bearing ``(upper, lower)``."""
    gain_per_s: tuple[float, float]
    phase_deg: tuple[float, float]
    from_rpm: float = 0.0
    mode: str = "force_free"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"compensation mode {self.mode!r}: the design models {MODES}")

    def active(self, speed_rpm: float) -> bool:
        """Whether the notch runs at this speed (rpm): on from ``from_rpm``, never at standstill."""
        return speed_rpm > 0.0 and speed_rpm >= self.from_rpm

    def _channels(self):
        k = np.repeat(np.asarray(self.gain_per_s, float), 2)
        xi = np.radians(np.repeat(np.asarray(self.phase_deg, float), 2))
        return k, xi

    def response(self, omega: float, s: np.ndarray) -> np.ndarray:
        """``F(s)`` per position channel, ``(nf, 4)`` complex, at spin speed ``omega`` (rad/s)."""
        s = np.asarray(s, complex)[:, None]
        k, xi = self._channels()
        num = s * s + omega * omega
        return num / (num + k * (s * np.cos(xi) - omega * np.sin(xi)))

    def realisation(self, omega: float):
        """``(A_F (8, 8), B_F (8, 4), C_F (4, 8))`` with ``y_c = C_F x + y``, ``x' = A_F x + B_F y``."""
        k, xi = self._channels()
        A = np.zeros((8, 8))
        B = np.zeros((8, 4))
        C = np.zeros((4, 8))
        for ch in range(4):
            i = 2 * ch
            cn = (-k[ch] * omega * math.sin(xi[ch]), k[ch] * math.cos(xi[ch]))
            A[i, i + 1] = 1.0
            A[i + 1, i] = -omega * omega - cn[0]
            A[i + 1, i + 1] = -cn[1]
            B[i + 1, ch] = 1.0
            C[ch, i], C[ch, i + 1] = -cn[0], -cn[1]
        return A, B, C

    def record(self) -> dict:
        """JSON form (design files, sweep cache keys)."""
        return {"mode": self.mode, "gain_per_s": list(self.gain_per_s), "phase_deg": list(self.phase_deg),
                "from_rpm": self.from_rpm}

    @classmethod
    def from_record(cls, d: dict | None) -> "DesignCompensation | None":
        if not d:
            return None
        return cls(tuple(float(v) for v in d["gain_per_s"]), tuple(float(v) for v in d["phase_deg"]),
                   float(d.get("from_rpm", 0.0)), str(d.get("mode", "force_free")))

    @classmethod
    def of_params(cls, ps, from_rpm: float) -> "DesignCompensation | None":
        """The notch of a firmware parameter set (its ``[compensation]``), on from ``from_rpm``; None when it is off.

        Raises
        ------
        ValueError
            For a set in runout mode, which the design model does not represent (see the module docstring).
        """
        c = ps.compensation
        if not c.enabled:
            return None
        if c.mode not in MODES:
            raise ValueError(f"compensation mode {c.mode!r}: the design model represents {', '.join(MODES)} only")
        return cls((c.upper.gain_per_s, c.lower.gain_per_s), (c.upper.phase_deg, c.lower.phase_deg), float(from_rpm))

    def firmware(self):
        """The firmware's ``[compensation]`` table (:class:`firmware_model.params.Compensation`), switched on."""
        from firmware_model.params import Compensation, NotchBearing
        return Compensation(True, self.mode, NotchBearing(self.gain_per_s[0], self.phase_deg[0]),
                            NotchBearing(self.gain_per_s[1], self.phase_deg[1]))


def augment_loop(A, B, C, comp: DesignCompensation | None, omega: float):
    """The ``u -> y`` plant ``(A, B, C)`` (``y = [y_sen (4); i_f (4)]``) with the notch on ``y_sen`` at ``omega``.

    States ``[x_p; x_F]``: ``x_F' = A_F x_F + B_F C_q x_p``, ``y_c = C_q x_p + C_F x_F``; unchanged when
    ``comp`` is None or not active at ``omega``.
    """
    if comp is None or not comp.active(omega * 30.0 / math.pi):
        return A, B, C
    AF, BF, CF = comp.realisation(omega)
    n = A.shape[0]
    Aa = np.zeros((n + 8, n + 8))
    Aa[:n, :n] = A
    Aa[n:, :n] = BF @ C[:4]
    Aa[n:, n:] = AF
    Ba = np.vstack([B, np.zeros((8, B.shape[1]))])
    Ca = np.zeros((C.shape[0], n + 8))
    Ca[:, :n] = C
    Ca[:4, n:] = CF
    return Aa, Ba, Ca
