"""Synthetic ADC stimulus: sinusoids + noise + steps that hit the clamps.

Stand-in for ADC codes recorded by the simulator (which will call
:func:`firmware_model.vectors.write_vectors` with real ones).
"""
from __future__ import annotations

import numpy as np

from firmware_model import formats as fm


def synthetic_adc(ticks: int, *, seed: int, full_range: bool = False) -> np.ndarray:
    """ADC codes ``(ticks, 8)`` int64 for open-loop controller exercise.

    Positions: three sinusoids (20 Hz, 180 Hz, 1.3 kHz; up to ~40 um), white
    noise (~1 um rms) and random steps of up to +/-150 um every ~50 ms,
    which drive the current command into its clamp. Currents: sinusoids up
    to ~6 A, noise (~1.2 mA rms) and steps up to +/-9 A, which saturate the
    set voltage. ``full_range=True`` adds bursts of uniformly random codes
    over the whole 16-bit range (overflow exercise).

    Parameters
    ----------
    ticks : int
        Number of 25 us ticks.
    seed : int
        Random seed (``numpy.random.default_rng``).
    full_range : bool
        Add full-range random bursts.

    Returns
    -------
    numpy.ndarray
        int64 ``(ticks, 8)``, clipped to [-32768, 32767].
    """
    rng = np.random.default_rng(seed)
    t = np.arange(ticks) * fm.DT_S
    out = np.zeros((ticks, fm.NADC))
    step_every = 2000
    for j in range(fm.NADC):
        is_pos = j < fm.NCHANNEL
        lsb = fm.POSITION_LSB_M if is_pos else fm.CURRENT_LSB_A
        amps = (np.array([20e-6, 10e-6, 2e-6]) if is_pos else np.array([3.0, 2.0, 1.0]))
        freqs = np.array([20.0, 180.0, 1300.0]) * (1 + 0.05 * j)
        phase = rng.uniform(0, 2 * np.pi, 3)
        sig = (amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * t + phase[:, None])).sum(0)
        sig += rng.normal(0, 1e-6 if is_pos else 1.2e-3, ticks)
        nsteps = ticks // step_every + 1
        levels = rng.uniform(-1, 1, nsteps) * (150e-6 if is_pos else 9.0)
        levels[rng.random(nsteps) < 0.4] = 0.0
        sig += np.repeat(levels, step_every)[:ticks]
        out[:, j] = np.round(sig / lsb)
    if full_range:
        burst = rng.random(ticks) < 0.05
        out[burst] = rng.integers(fm.ADC_MIN, fm.ADC_MAX + 1, (int(burst.sum()), fm.NADC))
    return np.clip(out, fm.ADC_MIN, fm.ADC_MAX).astype(np.int64)
