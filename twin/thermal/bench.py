"""Benchmark (prints, asserts nothing): a 200,000-cycle test plan for three biases.

    taskset -c 0 python -m twin.thermal.bench [RIG]

Times the plan (the shortest ``t_15k`` by Brent on the periodic steady state, then the
whole test integrated from ambient, 200,000 cycles, per bias), after one warm-up
call that loads the numba cache.
"""
from __future__ import annotations

import sys
import time


def main(argv=None) -> int:
    from twin.thermal.params import load_thermal_rig
    from twin.thermal.planner import plan
    argv = sys.argv[1:] if argv is None else argv
    rig = argv[0] if argv else "scenarios/rigs/reference.toml"
    trig = load_thermal_rig(rig)
    plan(trig, [2.4], max_c=92.0, cycles=10, t30k_s=1.0)        # warm-up (numba cache, imports)
    t0 = time.perf_counter()
    c0 = time.process_time()
    res = plan(trig, [2.4, 2.6, 3.0], max_c=92.0, cycles=200000, t30k_s=1.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    t1 = time.perf_counter()
    plan(trig, [2.4, 2.6, 3.0], max_c=92.0, cycles=200000, t30k_s=1.0, integrate=False)
    search = time.perf_counter() - t1
    for r in res["biases"]:
        print(f"I_B {r['bias_current_a']:.1f} A: t15k {r['t15k_s']:.1f} s, {r['test_days']:.1f} days, "
              f"hottest cycle {r['rotor_upper_max_c']:.2f} C")
    print(f"200,000-cycle plan for 3 biases: {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"(of which the t15k search {search:.2f} s, the 3 x 200,000-cycle integrations the rest)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
