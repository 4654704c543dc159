"""Fixed I/O formats and internal number formats of the FPGA controller.

This is the one place that defines how the simulator and the firmware
model exchange numbers. The simulator imports the LSBs and limits from
here; nothing else in the project should repeat them.

Channel order everywhere: ``[upper_x, upper_y, lower_x, lower_y]``.

I/O (fixed, the simulator relies on these)
------------------------------------------
``adc_in`` : int64 (8,)
    Four position codes then four control-current codes, each a signed
    16-bit ADC code in [-32768, 32767]. Positive position code = rotor
    displaced in +axis relative to the stator; positive control current
    produces force towards +axis.
``duty_out`` : int64 (4,)
    Signed PWM compare value in FPGA clock counts, ``|duty| <= duty_max``.
    Mean coil voltage over the main cycle is ``duty / counts_per_cycle * supply``
    (``duty / 2500 * 54 V`` for the paper's amplifier). The constants below
    describe that amplifier; a rig's own ``[amplifier]`` overrides them
    (``params.Amplifier``).

Internal formats (structural, like bit widths in the HDL; not tunable)
----------------------------------------------------------------------
See ``DATAPATH.md``. Briefly: I-domain signals are current-ADC LSBs with
``FRAC_I`` fraction bits, U-domain signals are duty counts with
``FRAC_U`` fraction bits, P-domain signals are position codes; filter
and integrator states carry ``GUARD_STATE`` extra fraction bits; P-domain
low-pass outputs enter multipliers with ``GUARD_P_MUL`` fraction bits.
"""
from __future__ import annotations

# --- ADC inputs -------------------------------------------------------------
ADC_BITS = 16
ADC_MIN = -(1 << (ADC_BITS - 1))          # -32768
ADC_MAX = (1 << (ADC_BITS - 1)) - 1       # 32767
POSITION_FULL_SCALE_M = 0.5e-3            # +/- 0.5 mm
CURRENT_FULL_SCALE_A = 10.0               # +/- 10 A
POSITION_LSB_M = POSITION_FULL_SCALE_M / 32768.0   # 1.52587890625e-08 m
CURRENT_LSB_A = CURRENT_FULL_SCALE_A / 32768.0     # 3.0517578125e-04 A
NCHANNEL = 4                               # upper_x, upper_y, lower_x, lower_y
NADC = 2 * NCHANNEL                        # positions then currents
CHANNEL_NAMES = ("upper_x", "upper_y", "lower_x", "lower_y")

# --- PWM outputs ------------------------------------------------------------
FPGA_CLOCK_HZ = 100_000_000
MAIN_CYCLE_HZ = 40_000
DT_S = 1.0 / MAIN_CYCLE_HZ                 # 25 us
DT_NS = 25_000
COUNTS_PER_CYCLE = FPGA_CLOCK_HZ // MAIN_CYCLE_HZ   # 2500
SUPPLY_VOLTAGE_V = 54.0
DUTY_MAX = 2187                            # counts that can be on (47.25 V mean, floored)
VOLT_PER_COUNT_V = SUPPLY_VOLTAGE_V / COUNTS_PER_CYCLE   # 0.0216 V per count
VOLTAGE_MAX_V = DUTY_MAX * VOLT_PER_COUNT_V              # 47.2392 V (47.25 V rounded down to a count)

# --- internal formats (see DATAPATH.md) --------------------------------------
FRAC_I = 8            # I-domain: current-ADC LSB * 2**-8
FRAC_U = 10           # U-domain: duty count * 2**-10
GUARD_STATE = 16      # extra fraction bits of every filter / integrator state
GUARD_P_MUL = 9       # fraction bits of P-domain low-pass outputs at a multiplier port
W_DATA = 27           # multiplier data port (DSP48E2 A:B 27x18)
W_COEF = 18           # coefficient port, signed
W_SUM = 26            # pre-low-pass sums
W_ACC = 48            # accumulator / state registers
COEF_SHIFT_MAX = 40   # largest right shift a coefficient may use

# --- synchronous compensation (datapath version 3, DATAPATH.md section 3, step 0b) ----
ANGLE_BITS = 32       # encoder angle word: 2^32 = one revolution, unsigned
PHASE_BITS = 16       # phase register: 2^16 = one revolution, unsigned
SINCOS_BITS = 10      # sine table index: the angle's top 10 bits (1024 entries per turn)
SINCOS_ONE = 1 << 16  # table amplitude: sin/cos in s18 with 16 fraction bits (cos 0 = 65536)
GUARD_COMP = 24       # fraction bits of the compensator's integrator states (position code * 2^-24)
COMP_DEMOD_SHIFT = 6  # e * table >> 6: the demodulated error at the gain multiplier (code * 2^-10)
COMP_EST_SHIFT = 15   # state >> 15: the states at the remodulation multiplier (code * 2^-9)
COMP_INT_MAX = (1 << 40) - 1   # |integrator state| limit: 65536 codes, the whole ADC span
