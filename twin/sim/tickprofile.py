"""Benchmark (prints, asserts nothing): where a tick of the 40 kHz loop goes, step by step.

    python -m twin.sim.tickprofile [SCENARIO] [--ticks 40000] [--repeats 3]

The tick loop (:func:`twin.sim.kernel.run_ticks`) is compiled a second time from its own source with
the processor's cycle counter (``llvm.readcyclecounter``, the TSC on x86) read at the start of each of
its steps, the cycles between two reads added to that step. It runs the scenario (default
``scenarios/hold_15k.toml``) with the log off and the rotor-loss meter's samples on, as ``twin run
--log off`` does, and prints the cycles per tick of each step, its share, and the CPU time per tick
of the instrumented and of the plain loop (the reads cost about 20-40 cycles each, so the shares are
of the instrumented tick). The instrumented copy is compiled without numba's cache (15-25 s).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import types
from pathlib import Path

import numpy as np

#: (source line that starts a step in twin/sim/kernel.py, the step's name); each occurs once
STEPS = (
    ("        # --- schedule: register set switches and faults", "schedule, faults, bias slew"),
    ("        # --- the rotor-loss meter's sample", "rotor-loss meter sample"),
    ("        # --- 1. sense", "sense: ADC codes, noise"),
    ("        # --- 2. firmware", "encoder word"),
    ("        if ctrl_off:\n            # tripped: the controller is held", "firmware"),
    ("        # --- 3. amplifier and coils", "PWM amplifier and coils"),
    ("        # --- 4. forces at the midpoint", "speed profile, speed cell"),
    ("        dx0 = y[mdl.Y_AMB] + 0.5 * dt", "AMB network (2 bearings)"),
    ("        c_phi = math.cos(phi_mid)", "unbalance (sine, cosine)"),
    ("        # --- log the state at t_k", "log rows"),
    ("        # --- statistics on t_k", "statistics"),
    ("        # --- 5. integrate the mechanics", "contact gate"),
    ("        # z <- e^{lambda dt} z", "modal update"),
    ("        if frag_on:\n            _add_input", "fragment, contact forces, contact counts"),
    ("        tick += 1\n        # --- 6. outputs", "output projection"),
    ("        w1, _, phi1 = profile_at", "profile, runout harmonics, sensor chains"),
    ("        b = int(w1 / m.sync_bin_width_rad_s)", "synchronous response"),
    ("        # fixed-point overflow events", "counters, envelopes, shapes"),
)
_END = "        if ext_rc & EXT_STOP and counts"

_COUNTER = '''
from numba.core import cgutils as _cg, types as _nt
from numba.extending import intrinsic as _intrinsic
from llvmlite import ir as _ir


@_intrinsic
def _cycles(typingctx):
    def codegen(context, builder, signature, args):
        fn = _cg.get_or_insert_function(builder.module, _ir.FunctionType(_ir.IntType(64), []),
                                        "llvm.readcyclecounter")
        return builder.call(fn, [])
    return _nt.uint64(), codegen
'''


def instrumented_source(src: str) -> str:
    """``twin/sim/kernel.py``'s source with ``run_ticks(..., prof)`` adding each step's cycles to ``prof``."""
    head = "def run_ticks(m, d, nticks, log_on, out):"
    for marker in [s for s, _ in STEPS] + [_END, head, "invalidate_if_changed(__file__",
                                           "from __future__ import annotations\n"]:
        if src.count(marker) != 1:
            raise RuntimeError(f"twin/sim/kernel.py: the step marker {marker.strip()!r} is not there once; "
                               "twin/sim/tickprofile.py STEPS must follow the kernel")
    src = src.replace("invalidate_if_changed(__file__", "(lambda *deps: None)(__file__")
    src = src.replace("cache=True", "cache=False")
    src = src.replace(head, "def run_ticks(m, d, nticks, log_on, out, prof):")
    first = STEPS[0][0]
    src = src.replace(first, "        t_last = _cycles()\n" + first)
    for k, (marker, _) in enumerate(STEPS[1:] + ((_END, ""),)):
        src = src.replace(marker, f"        t_now = _cycles()\n        prof[{k}] += t_now - t_last\n"
                                  f"        t_last = t_now\n" + marker)
    return src.replace("from __future__ import annotations\n", "from __future__ import annotations\n" + _COUNTER, 1)


def _module():
    from twin.sim import kernel
    mod = types.ModuleType("twin.sim._kernel_cycles")
    mod.__file__ = kernel.__file__
    exec(compile(instrumented_source(Path(kernel.__file__).read_text()), "<twin.sim.kernel, cycle-counted>",
                 "exec"), mod.__dict__)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twin.sim.tickprofile", description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/hold_15k.toml")
    ap.add_argument("--ticks", type=int, default=40000, help="ticks per measurement (default 40,000 = 1 s)")
    ap.add_argument("--repeats", type=int, default=3, help="measurements of each loop (default 3)")
    args = ap.parse_args(argv)
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.sim import kernel
    from twin.sim import model as mdl
    from twin.sim.runner import BLOCK_TICKS, make_block, make_data

    scn = load_scenario(args.scenario)
    rig = load_rig(scn.rig_path)
    m = mdl.compile_model(rig, scn)
    print(f"compiling the cycle-counted tick loop ({scn.name}) ...", file=sys.stderr)
    timed = _module()
    prof = np.zeros(len(STEPS), np.uint64)
    d_timed, d_plain = make_data(m, scn.seed), make_data(m, scn.seed)
    out = make_block(m, BLOCK_TICKS, log_on=False, shapes_per_block=1, meter=True)
    timed.run_ticks(m, d_timed, 10, False, out, prof)
    kernel.run_ticks(m, d_plain, 10, False, out)
    blocks = max(1, args.ticks // BLOCK_TICKS)
    ticks = blocks * BLOCK_TICKS
    cpu = {"timed": [], "plain": []}
    cycles = []
    for _ in range(args.repeats):
        prof[:] = 0
        c0 = time.process_time()
        for _ in range(blocks):
            timed.run_ticks(m, d_timed, BLOCK_TICKS, False, out, prof)
        cpu["timed"].append((time.process_time() - c0) / ticks)
        cycles.append(prof.astype(float) / ticks)
        c0 = time.process_time()
        for _ in range(blocks):
            kernel.run_ticks(m, d_plain, BLOCK_TICKS, False, out)
        cpu["plain"].append((time.process_time() - c0) / ticks)
    cyc = np.median(np.array(cycles), axis=0)
    total = cyc.sum()
    load = f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "?"
    print(f"{scn.name}, {ticks:,} ticks x {args.repeats} (median), load average {load}")
    print(f"{'step':44s} {'cycles/tick':>11s} {'share':>7s}")
    for (_, name), c in sorted(zip(STEPS, cyc), key=lambda x: -x[1]):
        print(f"{name:44s} {c:11.0f} {100 * c / total:6.1f} %")
    t_timed, t_plain = np.median(cpu["timed"]), np.median(cpu["plain"])
    print(f"{'tick':44s} {total:11.0f}  ({1e9 * t_timed / total:.3f} ns per cycle)")
    print(f"CPU per tick: cycle-counted {1e6 * t_timed:.3f} us, the plain loop {1e6 * t_plain:.3f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
