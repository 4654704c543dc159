"""Hook for an external controller in the tick loop (for example the RTL under Verilator).

``SimData.ext_ctrl`` holds ``[address, handle]``: 0 selects the built-in bit-exact
firmware (``firmware_model.fw_step``); otherwise the kernel calls, once per tick in
place of ``fw_step``, the C function at ``address``::

    int64_t step(int64_t handle, int64_t mode, int64_t *regs, int64_t *adc,
                 int64_t *duty, int64_t *counters);

``mode`` 0: one main cycle, ``regs`` the register set in force (the kernel writes set
switches and test signals into it, the controller loads what changed), ``adc`` the 8
codes, ``duty`` the 4 duty codes out, ``counters`` the 17 firmware counters out (as
``fw_step`` accumulates them). ``mode`` 1: the controller is held in reset (amplifier
trip): clear its state. The return value is a bit set: 0 for an ordinary tick,
:data:`EXT_TRIP` while the controller side has tripped the amplifier (a HIL port's
watchdog after a run of missing answers, :mod:`twin.hil`: from the next tick on the
kernel treats it as a ``controller_off`` trip until the bit clears, i.e. re-armed),
:data:`EXT_STOP` to end the run after this tick (``SimData.counts[K_EXT_STOP]``; a
strict real-time run's miss limit, a lost controller). Pointers are passed as int64 addresses. The call is made from
nopython code through :func:`call_controller`, so a compiled controller runs at the
kernel's speed and the kernel stays cacheable (the address is data, not code).
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

EXT_TRIP = 1   # return bit: the amplifier is tripped (watchdog), until the bit clears
EXT_STOP = 2   # return bit: stop the run after this tick


@intrinsic
def call_controller(typingctx, fn, handle, mode, regs, adc, duty, counters):
    """Call the C function at address ``fn`` with six int64 arguments; returns its int64 result."""
    args = (fn, handle, mode, regs, adc, duty, counters)
    if not all(isinstance(a, types.Integer) for a in args):
        return None
    sig = types.int64(*args)

    def codegen(context, builder, signature, llargs):
        i64 = ir.IntType(64)
        vals = [builder.sext(v, i64) if v.type.width < 64 else v for v in llargs]
        fnty = ir.FunctionType(i64, [i64] * 6)
        ptr = builder.inttoptr(vals[0], fnty.as_pointer())
        return builder.call(ptr, vals[1:])

    return sig, codegen
