"""The reference controller: the bit-exact firmware (or the Verilated RTL) behind the HIL protocol.

``twin hil-controller --listen URL --firmware PARAMS`` runs, in its own process, the C serve loop of
``native/hilport.c``: it waits for a twin's handshake, checks that the twin's first register set is
the one loaded from PARAMS (CRC32C), then answers every sample with the duty codes of one main
cycle of the controller, applies the register writes the twin sends between samples, and ends
with its counter totals when the twin says STOP. The controller's step is compiled code with the
signature of the simulator's external-controller hook (:mod:`twin.sim.extctrl`): for the firmware
a numba ``cfunc`` around :func:`firmware_model.kernel.fw_step`, for the RTL the Verilator harness's
``rtl_fw_step``. No Python runs per sample. Faults (:mod:`twin.hil.faults`) can be injected.

This is also the example to copy for a board: receive SAMPLE, run the controller, send DUTY.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import carray, cfunc, types
from numba.extending import intrinsic

import firmware_model
from firmware_model import regmap as rm
from firmware_model.kernel import fw_step
from twin.hil import native
from twin.hil.port import LOCKSTEP_SPIN_YIELD, angle_register
from twin.hil.url import Url
from twin.jitcache import invalidate_if_changed

_FW = Path(firmware_model.__file__).resolve().parent
invalidate_if_changed(__file__, [str(_FW / f) for f in ("kernel.py", "fixed.py", "formats.py", "regmap.py")])

SERVE_FIELDS = ("udp", "port", "nreg", "angle_reg", "accept_ns", "idle_ns", "rearm_after", "kind",
                "datapath_version", "nfaults", "spin_yield")
SERVE_STATS = ("samples", "answers", "reg_frames", "malformed", "bad_crc", "wrong_session", "wrong_sender",
               "dropped", "delayed", "corrupted", "duplicated", "old", "from_other", "stopped_at", "end_reason")
#: what hil_serve's return code means
END_REASONS = {0: "the twin stopped the run", 1: "no twin connected in time", 2: "the twin went silent",
               3: "interrupted"}
KIND_FIRMWARE, KIND_RTL = 1, 2


class _Serve(ctypes.Structure):
    _fields_ = [(f, ctypes.c_int64) for f in SERVE_FIELDS]


class _ServeStats(ctypes.Structure):
    _fields_ = [(f, ctypes.c_int64) for f in SERVE_STATS]


@intrinsic
def _i64_ptr(typingctx, addr):
    """An int64 address as a pointer to int64 (the hook passes every pointer as int64)."""
    if not isinstance(addr, types.Integer):
        return None
    ptr = types.CPointer(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(ptr))

    return ptr(addr), codegen


@cfunc(types.int64(types.int64, types.int64, types.int64, types.int64, types.int64, types.int64), cache=True)
def fw_controller_step(handle, mode, regs_p, adc_p, duty_p, cnt_p):
    """One main cycle of the bit-exact firmware, with the hook's signature (``handle``: its state array)."""
    state = carray(_i64_ptr(handle), (rm.NSTATE,))
    duty = carray(_i64_ptr(duty_p), (4,))
    if mode == 1:   # held in reset: the state cleared, no output
        for q in range(rm.NSTATE):
            state[q] = 0
        for ch in range(4):
            duty[ch] = 0
        return 0
    fw_step(carray(_i64_ptr(regs_p), (rm.NREG,)), state, carray(_i64_ptr(cnt_p), (rm.NCOUNTER,)),
            carray(_i64_ptr(adc_p), (8,)), duty)
    return 0


@dataclass
class ServeResult:
    """What one served session did."""
    code: int
    reason: str
    stats: dict


def serve(url: Url, regs: np.ndarray, *, rtl: bool = False, faults: np.ndarray | None = None,
          accept_s: float = 0.0, idle_s: float = 60.0, rearm_after: int = 0, ready=None) -> ServeResult:
    """Serve one twin at ``url`` with the controller whose first register set is ``regs``.

    Parameters
    ----------
    url : Url
        Where to listen (shm: the segment is created here; udp: bound here).
    regs : ndarray (NREG,) int64
        The register set loaded (the twin's handshake must carry the same).
    rtl : bool
        Run the Verilated RTL instead of the numba firmware.
    faults : ndarray (n, 4), optional
        From :func:`twin.hil.faults.parse_faults`.
    accept_s : float
        Wait this long for a twin (0: forever). ``idle_s``: after the handshake, silence this long ends
        the session. ``rearm_after``: while tripped, request a re-arm after this many samples (0: never).
    ready : callable, optional
        Called once the port is about to listen (a test's or the CLI's "listening" line).
    """
    angle_reg = angle_register()
    regs = np.ascontiguousarray(regs, np.int64)
    faults = np.zeros((0, 4), np.int64) if faults is None else np.ascontiguousarray(faults, np.int64)
    rtl_ctrl = None
    state = np.zeros(rm.NSTATE, np.int64)
    if rtl:
        from firmware_model.rtl.sim import RtlController, build
        build()
        rtl_ctrl = RtlController(regs, state)
        addr, handle = (int(v) for v in rtl_ctrl.controller_hook())
    else:
        addr, handle = fw_controller_step.address, state.ctypes.data
    cfg = _Serve(udp=int(url.scheme == "udp"), port=url.port, nreg=regs.shape[0], angle_reg=angle_reg,
                 accept_ns=int(accept_s * 1e9), idle_ns=int(idle_s * 1e9), rearm_after=rearm_after,
                 kind=KIND_RTL if rtl else KIND_FIRMWARE, datapath_version=int(regs[rm.R_VERSION]),
                 nfaults=faults.shape[0], spin_yield=LOCKSTEP_SPIN_YIELD)
    st = _ServeStats()
    err = ctypes.create_string_buffer(256)
    target = (url.name if url.scheme == "shm" else url.host).encode()
    if ready is not None:
        ready()
    try:
        code = native.lib().hil_serve(ctypes.byref(cfg), target, regs.ctypes.data, addr, handle,
                                      faults.ctypes.data, ctypes.byref(st), err)
    finally:
        if rtl_ctrl is not None:
            rtl_ctrl.close()
    if code < 0:
        raise ConnectionError(err.value.decode(errors="replace"))
    return ServeResult(int(code), END_REASONS.get(int(code), "?"), {f: int(getattr(st, f)) for f in SERVE_STATS})
