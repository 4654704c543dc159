"""DATAPATH.md section 7 against the RTL: when the ``duty`` port changes, how the host port reads back.

Before, the text said the duty codes were "held until the next tick ends" (the RTL changes them during the
tick, one channel at a time) and that ``host_rdata`` is sign-extended (the counters read back
zero-extended). The clock numbers are read from the text, so text and RTL cannot drift apart again.
Needs the Verilator build of tests/firmware/test_rtl.py (cached; about 40 s the first time).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model import regmap as rm
from firmware_model.rtl import sim
from firmware_model.rtl.bench import random_case

DATAPATH = Path(__file__).resolve().parents[1] / "firmware_model" / "DATAPATH.md"


def _section7() -> str:
    text = DATAPATH.read_text()
    return text[text.index("## 7. RTL"):]



@pytest.fixture(scope="module")
def rtl_lib():
    return sim.build()


def test_duty_port_changes_one_channel_at_a_time_at_the_stated_clocks(rtl_lib):
    m = re.search(r"clocks (\d+), (\d+), (\d+), (\d+) of the tick", _section7())
    assert m, "DATAPATH.md section 7 states the clocks at which the duty port changes"
    stated = [int(v) for v in m.groups()]
    changes = {ch: set() for ch in range(4)}
    for seed in range(1, 30):                                # random cases until every channel has changed
        regs, state0, adc, _ = random_case(seed, 8)
        with sim.RtlController(regs, state0) as rtl:
            before = None
            for t in range(adc.shape[0]):
                trace = rtl.tick_clocks(adc[t])              # (clocks, 4): the port after every clock
                prev = np.vstack([trace[:1] if before is None else before[None, :], trace[:-1]])
                for c, ch in zip(*np.nonzero(trace != prev)):
                    changes[int(ch)].add(int(c) + 1)         # row c is after clock c + 1
                before = trace[-1]
        if all(changes.values()):
            break
    for ch in range(4):
        assert changes[ch], f"channel {ch}: the random case never changed its duty code"
        assert changes[ch] == {stated[ch]}, (ch, sorted(changes[ch]), stated[ch])


def test_counters_read_back_zero_extended_state_sign_extended(rtl_lib):
    s7 = _section7()
    assert "counters zero-extended" in s7 and "read back zero-extended" in s7
    regs, state0, _, _ = random_case(1, 1)
    with sim.RtlController(regs, state0) as rtl:
        rtl.write(0x80 + 0, 0xFFFF_FFFF)                    # counter 0 at its largest 32-bit value
        assert rtl.read(0x80 + 0) == 0xFFFF_FFFF            # zero-extended: not -1
        duty_word = rm.STATE_NAMES_CH.index("duty")
        rtl.write(0x40 + duty_word, -1)                     # state word duty of channel 0
        assert rtl.read(0x40 + duty_word) == -1             # sign-extended
