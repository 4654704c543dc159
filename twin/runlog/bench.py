"""Benchmark the run-log writer: ticks/s and MB per simulated second.

Usage::

    python -m twin.runlog.bench [--seconds 10] [--block 4000] [--out DIR]

Blocks of synthetic run-up data for the standard channel set are generated
once (outside the timing, like the simulator's preallocated arrays) and
appended repeatedly with advancing ticks. For each compression setting it
prints the writer throughput in ticks/s, the real-time factor at 40 kHz, the
file size per simulated second and that size extrapolated to a 300 s run-up.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from twin.runlog.channels import standard_channels, standard_limits
from twin.runlog.synthetic import runup_block
from twin.runlog.writer import RunLogWriter

SETTINGS = (("zstd", 1), ("zstd", 3), ("lz4", 0), ("", 0))
TICK_HZ = 40_000


def bench_one(out: Path, compression: str, level: int, seconds: float, block: int) -> dict[str, float]:
    """Write ``seconds`` of simulated run; return ticks/s and MB per simulated second."""
    # a few distinct blocks, reused (generation is not part of the writer's cost)
    blocks = [runup_block(k * block, block, duration_s=seconds) for k in range(8)]
    nblocks = int(seconds * TICK_HZ) // block
    path = out / f"bench_{compression or 'none'}{level}.mcap"
    # warm up imports and the blueprint writer
    with RunLogWriter(out / "warm.mcap", channels=standard_channels(), limits=standard_limits(),
                      overwrite=True) as w:
        w.append(0, blocks[0])
    t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
    with RunLogWriter(path, channels=standard_channels(), limits=standard_limits(), overwrite=True,
                      compression=compression, compression_level=level, blueprint=False) as w:
        for k in range(nblocks):
            w.append(k * block, blocks[k % len(blocks)])
        main_cpu = time.thread_time() - m0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ticks = nblocks * block
    mb = path.stat().st_size / 1e6
    return {"ticks_per_s": ticks / wall, "rtf": ticks / TICK_HZ / wall, "mb_per_sim_s": mb / (ticks / TICK_HZ),
            "wall_s": wall, "ticks_per_cpu_s": ticks / cpu, "ticks_per_main_cpu_s": ticks / main_cpu}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one line per compression setting."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per setting")
    p.add_argument("--block", type=int, default=4000, help="ticks per append")
    p.add_argument("--out", type=Path, default=None, help="directory for the files (default: a temp dir)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        print(f"{args.seconds:g} s simulated, blocks of {args.block} ticks, standard channel set")
        print("ticks/s: wall clock (both threads, to the end of close); ticks/cpu-s: per CPU second of the\n"
              "whole process; main: per CPU second of the caller's thread (what the simulator waits for)")
        print(f"{'compression':<12}{'ticks/s':>10}{'x realtime':>11}{'ticks/cpu-s':>12}{'main':>10}"
              f"{'MB/sim s':>10}{'MB/300 s':>10}")
        for comp, level in SETTINGS:
            r = bench_one(out, comp, level, args.seconds, args.block)
            name = f"{comp or 'none'}-{level}" if comp else "none"
            print(f"{name:<12}{r['ticks_per_s']:>10.3g}{r['rtf']:>11.1f}{r['ticks_per_cpu_s']:>12.3g}"
                  f"{r['ticks_per_main_cpu_s']:>10.3g}{r['mb_per_sim_s']:>10.2f}{300 * r['mb_per_sim_s']:>10.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
