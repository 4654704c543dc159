"""Synthetic run-up data shaped like the simulator's output (for tests, bench, demos).

Not physics: an unbalance response with a resonance near 1300 rpm on a speed
ramp, plus noise, so that plots, envelopes and the Campbell view have
something recognisable to show.
"""
from __future__ import annotations

import numpy as np

from twin.runlog.channels import AIR_GAP_M, DEFLECTION_NODES

TICK_S = 25e-6


def runup_block(first_tick: int, n: int, *, duration_s: float = 300.0, top_rpm: float = 30000.0,
                seed: int = 0) -> dict[str, np.ndarray]:
    """Return one block of every standard channel for ticks ``first_tick .. first_tick+n-1``.

    Parameters
    ----------
    first_tick : int
        Tick of row 0.
    n : int
        Rows.
    duration_s : float
        Length of the linear run-up (s) from 0 to ``top_rpm``.
    top_rpm : float
        Final speed (rpm).
    seed : int
        Noise seed (combined with ``first_tick``, so blocks are reproducible).
    """
    rng = np.random.default_rng([seed, first_tick])
    t = (first_tick + np.arange(n)) * TICK_S
    omega_top = top_rpm * 2 * np.pi / 60
    omega = np.minimum(t / duration_s, 1.0) * omega_top  # rad/s
    phase = 0.5 * omega_top / duration_s * np.minimum(t, duration_s) ** 2
    w1 = 1300 * 2 * np.pi / 60  # first critical speed (rad/s)
    amp = 1.0 / np.sqrt((1 - (omega / w1) ** 2) ** 2 + (0.1 * omega / w1) ** 2) * (omega / w1) ** 2
    amp = 0.15 * amp / (1 + amp)  # fraction of the air gap
    defl = np.empty((n, 2 * len(DEFLECTION_NODES)), np.float32)
    for k, node in enumerate(DEFLECTION_NODES):
        g = AIR_GAP_M[node] * (0.5 if node == 9 else 1.0)
        defl[:, 2 * k] = g * amp * np.cos(phase + k) + 2e-6 * rng.standard_normal(n)
        defl[:, 2 * k + 1] = g * amp * np.sin(phase + k) + 2e-6 * rng.standard_normal(n)
    pos = defl[:, [0, 1, 6, 7]] + 1e-6 * rng.standard_normal((n, 4)).astype(np.float32)
    bias = np.where(omega < 6000 * 2 * np.pi / 60, 7.6, 4.3).astype(np.float32)
    cur = (2.0 * amp[:, None] * np.stack([np.cos(phase), np.sin(phase), np.cos(phase + 1), np.sin(phase + 1)], 1)
           + 0.05 * rng.standard_normal((n, 4))).astype(np.float32)
    volt = (40 * cur + 5 * rng.standard_normal((n, 4))).astype(np.float32)
    adc = np.empty((n, 8), np.int16)
    adc[:, :4] = np.clip(np.round(pos / 0.5e-3 * 32767), -32768, 32767)
    adc[:, 4:] = np.clip(np.round(cur / 10 * 32767), -32768, 32767)
    duty = np.clip(np.round(volt / 150 * 2048), -2048, 2048).astype(np.int16)
    ripple = (0.02 + 0.002 * rng.standard_normal((n, 4))).astype(np.float32)  # PWM ripple, ~20 mA pp
    return {"sensor_adc": adc, "sensor_position": pos.astype(np.float32), "control_current": cur,
            "current_ripple": ripple, "coil_voltage": volt, "duty": duty, "deflection": defl, "speed": omega,
            "bias_current": bias,
            # AMB rotor loss ~ I_B^2 (a f + b f^2), of the order of the reference rig's (twin.thermal.losses)
            "amb_rotor_loss": np.repeat(((bias / 2.4) ** 2 * (0.004 * omega + 1.4e-6 * omega ** 2))[:, None], 2,
                                        axis=1).astype(np.float32)}


def shape_sample(tick: int, *, duration_s: float = 300.0):
    """Return ``(z_m, x_m, y_m)`` of a synthetic bending shape at ``tick`` (11 nodes over 0.9 m)."""
    z = np.linspace(0.0, 0.9, 11)
    b = runup_block(tick, 1, duration_s=duration_s)["deflection"][0]
    mode = np.sin(np.pi * z / 0.9 + 0.3)
    return z, float(b[0]) * 2 * mode, float(b[1]) * 2 * mode
