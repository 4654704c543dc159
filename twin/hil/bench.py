"""``twin hil-bench``: lockstep speed over each transport against the in-process loop (prints figures).

The reference controller runs in its own process pinned to one core, the twin's loop to another;
the scenario runs with logging off, first in process (the built-in firmware), then over each
transport. A benchmark, not a test: it asserts nothing.
"""
from __future__ import annotations

import dataclasses
import os
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SCENARIO = ROOT / "scenarios" / "hold_15k.toml"


def _free_udp() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"udp://127.0.0.1:{s.getsockname()[1]}"


def bench(scenario=DEFAULT_SCENARIO, *, seconds: float = 2.0, transports=("shm", "udp"), repeats: int = 3) -> list[dict]:
    """Ticks per second of ``seconds`` simulated, in process and over each transport (best and median of repeats)."""
    import numpy as np

    from twin.hil.port import PortSettings
    from twin.hil.runner import run_hil
    from twin.hil.url import parse_url
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.sim.runner import simulate

    scn = dataclasses.replace(load_scenario(scenario), log="off")
    rig = load_rig(scn.rig_path)
    ticks = int(round(min(seconds, scn.duration_s) * rig.amplifier.main_cycle_hz))
    seconds = ticks / rig.amplifier.main_cycle_hz
    cores = sorted(os.sched_getaffinity(0))
    rows = []
    simulate(scn, rig=rig, progress=False, max_ticks=10)   # compiled (or loaded from the cache) first
    walls = []
    for _ in range(repeats):
        walls.append(simulate(scn, rig=rig, progress=False, max_ticks=ticks).summary["wall_time_s"])
    rows.append({"transport": "in process", "walls": walls})
    for tr in transports:
        walls = []
        for _ in range(repeats):
            url = f"shm://bench-{os.getpid()}" if tr == "shm" else _free_udp()
            cmd = [sys.executable, "-m", "twin.cli", "hil-controller", "--listen", url, "--firmware",
                   str(scn.controller), "--accept-timeout-s", "300"]
            if len(cores) > 1:
                cmd += ["--core", str(cores[0])]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            proc.stdout.readline()
            if len(cores) > 1:
                os.sched_setaffinity(0, {cores[-1]})
            try:
                res = run_hil(scn, rig, parse_url(url), PortSettings(connect_s=120.0), progress=False, max_ticks=ticks)
                walls.append(res.run.summary["wall_time_s"])   # the tick loop alone
                if res.hil["on_time"] != ticks:
                    raise RuntimeError(f"{tr}: {res.hil['on_time']} of {ticks} answers on time")
            finally:
                os.sched_setaffinity(0, cores)
                proc.communicate(timeout=60)
        rows.append({"transport": tr, "walls": walls})
    for r in rows:
        w = np.array(r["walls"])
        r.update(ticks=ticks, best_ticks_per_s=ticks / w.min(), median_ticks_per_s=ticks / float(np.median(w)),
                 rtf_median=seconds / float(np.median(w)))
    return rows


def main(args) -> int:
    rows = bench(args.scenario, seconds=args.seconds, transports=tuple(args.transports.split(",")),
                 repeats=args.repeats)
    print(f"lockstep speed, {Path(args.scenario).name}, {rows[0]['ticks']:,} ticks, logging off, "
          f"{args.repeats} repeats, load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"  {'transport':<11} {'ticks/s (median)':>17} {'ticks/s (best)':>15} {'real-time factor':>17}")
    for r in rows:
        print(f"  {r['transport']:<11} {r['median_ticks_per_s']:>17,.0f} {r['best_ticks_per_s']:>15,.0f} "
              f"{r['rtf_median']:>17.1f}")
    print("  (wall time of the tick loop alone, rotor-loss meter on, as twin run; the controller and the twin "
          "are pinned to different cores)")
    return 0
