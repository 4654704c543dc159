"""``twin hil``: a scenario run with the controller on the other side of the HIL port.

The run is the same as ``twin run`` (the same model, kernel, log, view layer and summary), with the
kernel's external-controller hook pointing at the port (:class:`twin.hil.port.TwinPort`): each
tick's ADC codes go out, the answered duty codes come back. In lockstep the answer of tick k is
applied in tick k exactly as the built-in firmware's would be, so the trajectory is identical to
``twin run``'s. Paced runs (soft, strict) pin the loop, ask for real-time scheduling, run a
pre-flight check first and count every deadline. The log gains a per-tick trace of the port
(``hil_trace``: what happened to each answer, and its latency), the summary a ``hil`` section.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from twin.hil.port import PortSettings, TwinPort, angle_register
from twin.hil.url import Url

#: kernel block length of a HIL run (ticks): 0.1 s, as ``twin run``
BLOCK_TICKS = 4000


@dataclass
class HilResult:
    """What :func:`run_hil` returns: the run (as :func:`twin.sim.runner.simulate`) and the port's figures."""
    run: object
    hil: dict
    exit_code: int
    message: str


def hil_channels():
    """The log channels a HIL run adds: the port's per-tick trace."""
    from twin.runlog import Channel
    return (Channel("hil_trace", ("flags", "latency"), "1", "int32", envelope=True),)


class _TraceLogger:
    """Wraps the run's block logger: adds the port's trace rows of each block.

    The port writes tick k's trace at ``(k - start) % (2 BLOCK_TICKS)``: the block being logged (on the
    writer's thread) and the block the kernel is filling are the two halves.
    """

    def __init__(self, inner, flags: np.ndarray, lat: np.ndarray, start: int):
        self.inner, self.flags, self.lat, self.start = inner, flags, lat, start

    def __call__(self, out, first, n, m):
        i = (first - self.start) % self.flags.shape[0]
        rows = np.stack([self.flags[i:i + n].astype(np.int32), self.lat[i:i + n].astype(np.int32)], axis=1)
        self.inner.extra = {"hil_trace": rows}
        self.inner(out, first, n, m)


def run_hil(scn, rig, url: Url, settings: PortSettings, *, log_writer=None, progress: bool = True,
            max_ticks: int | None = None, realtime: dict | None = None, preflight: bool = True,
            bind: str = "127.0.0.1") -> HilResult:
    """Run ``scn`` on ``rig`` with the controller at ``url``.

    Parameters
    ----------
    scn, rig : Scenario, RigSpec
    url : Url
    settings : PortSettings
        The mode and the watchdog's, deadlines' and time-outs' settings.
    log_writer : callable, optional
        As for :func:`twin.sim.runner.simulate`; given an ``extra`` attribute for the trace rows.
    realtime : dict, optional
        ``{"core": int | None, "fifo": int}`` for a paced run (:func:`twin.hil.realtime.request_realtime`).
    preflight : bool
        Run the pre-flight check before a paced run.

    Returns
    -------
    HilResult
        ``exit_code`` 0, or 2 when the run ended because the controller was lost or the strict miss
        limit was reached (``message`` says which, in one line).
    """
    from firmware_model import regmap as rm
    from twin.hil import realtime as rt
    from twin.hil import stats as hs
    from twin.sim import model as mdl
    from twin.sim import state
    from twin.sim.runner import make_data, simulate

    m = mdl.compile_model(rig, scn)
    # the kernel's and the loss meter's compilation (or their load from numba's cache) before the
    # controller is connected: a pause of seconds between two ticks would look like a lost twin
    simulate(scn, rig=rig, model=m, data=make_data(m, scn.seed), progress=False, max_ticks=2)
    d = make_data(m, scn.seed)
    port = TwinPort(url, m.regs[0], settings, start_tick=int(d.tick[0]), bind=bind, angle_reg=angle_register())
    granted = pf = None
    try:
        flags = np.zeros(2 * BLOCK_TICKS, np.int16)
        lat = np.zeros(2 * BLOCK_TICKS, np.int32)
        port.trace(flags, lat)
        d.ext_ctrl[:2] = port.hook()
        if settings.mode != "lockstep":
            granted = rt.request_realtime((realtime or {}).get("core"), (realtime or {}).get("fifo", 0))
            if preflight:
                pf = rt.preflight(port, granted)
                print(rt.preflight_table(pf), file=sys.stderr)
        writer = _TraceLogger(log_writer, flags, lat, int(d.tick[0])) if log_writer is not None else None
        try:
            res = simulate(scn, rig=rig, model=m, data=d, log_writer=writer, progress=progress, max_ticks=max_ticks,
                           block_ticks=BLOCK_TICKS)
        finally:
            if settings.mode != "lockstep":
                rt.release_realtime()
        raw = port.stats()
        port.stop()   # also after a lost controller: one that is still there ends its session
        bye = None
        if port.bye_counters is not None:
            bye = {"answers": port.bye_answers, "counters": [int(v) for v in port.bye_counters[:rm.NCOUNTER]]}
    finally:
        port.close()
    h = hs.summarise(raw, mode=settings.mode, url=str(url), settings=settings, granted=granted, preflight=pf, bye=bye)
    res.summary["hil"] = h
    res.summary["controller"] = f"external over the HIL port ({url}, {settings.mode})"
    code, msg = 0, ""
    if d.counts[state.K_EXT_STOP]:
        t_s = d.tick[0] * m.dt_s
        code = 2
        if raw["stop_reason"] == 2:
            msg = (f"the controller at {url} is lost: no valid answer for {settings.vanish_s:g} s "
                   f"(run stopped at {t_s:.4f} s, tick {raw['stop_tick']:,})")
        elif raw["stop_reason"] == 1:
            msg = (f"strict real time: deadline miss {raw['deadline_misses']:,} exceeds --max-misses "
                   f"{settings.max_misses} (run stopped at {t_s:.4f} s, tick {raw['stop_tick']:,})")
        else:
            msg = f"the controller at {url} ended the session (run stopped at {t_s:.4f} s)"
    return HilResult(res, h, code, msg)
