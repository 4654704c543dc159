"""FPGA-equivalent fixed-point AMB controller (bit-exact), its float reference and tools.

Simulator API (see DATAPATH.md)::

    from firmware_model import fw_step, make_state, make_counters, registers_from_file
    regs = registers_from_file("firmware_model/params/pid_runup_low_speed.toml")  # int64 (NREG,)
    state, counters = make_state(), make_counters()       # int64 (NSTATE,), (NCOUNTER,)
    fw_step(regs, state, counters, adc_in, duty_out)      # adc_in int64 (8,), duty_out int64 (4,)

Switching the bias / gain schedule at run time = passing another ``regs`` array.
The excitation input (test signals added to the ADC codes) = writing the
test-signal registers ``regs[R_TST_POS + ch]``, ``regs[R_TST_CUR + ch]`` between
ticks (``fw_run_excited`` does it from a per-tick block).
"""
from firmware_model.formats import (CURRENT_LSB_A, DUTY_MAX, POSITION_LSB_M,  # noqa: F401
                                    VOLT_PER_COUNT_V)
from firmware_model.kernel import fw_run, fw_run_excited, fw_step, make_counters, make_state  # noqa: F401
from firmware_model.params import build_registers, load_params, registers_from_file  # noqa: F401
