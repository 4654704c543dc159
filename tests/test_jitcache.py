"""twin.jitcache: a kernel's numba cache is dropped when a module it inlines changes."""
from twin.jitcache import invalidate_if_changed


def test_cache_dropped_only_when_a_dependency_changes(tmp_path):
    mod = tmp_path / "kern.py"
    dep = tmp_path / "helpers.py"
    mod.write_text("x = 1\n")
    dep.write_text("def f(): return 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()

    def fill():
        for name in ("kern.run-10.py311.nbi", "kern.run-10.py311.1.nbc", "other.g-3.py311.nbi"):
            (cache / name).write_text("")

    fill()
    assert invalidate_if_changed(str(mod), [str(dep)])          # first time: no stamp yet
    assert sorted(p.name for p in cache.glob("*.nb?")) == ["other.g-3.py311.nbi"]
    fill()
    assert not invalidate_if_changed(str(mod), [str(dep)])      # unchanged: cache kept
    assert len(list(cache.glob("kern.*.nb?"))) == 2
    dep.write_text("def f(): return 2\n")
    assert invalidate_if_changed(str(mod), [str(dep)])          # edited helper: cache dropped
    assert not list(cache.glob("kern.*.nb?"))


RACER = """
import json, sys, time
from pathlib import Path
import twin.jitcache  # noqa: F401  (installs the compile lock)
from numba import njit

@njit(cache=True)
def kern(n):
    s = 0.0
    for i in range(n):
        s += (i % 7) * 0.5 - (i % 3) * 0.25
    return s

here = Path(sys.argv[1])
(here / f"ready-{sys.argv[2]}").write_text("")
while not (here / "go").exists():
    time.sleep(0.005)
v = kern(1000)
st = kern.stats
print(json.dumps({"value": v, "hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values())}))
"""


def test_two_processes_on_a_cold_cache_compile_a_function_once(tmp_path):
    """Two processes released at the same instant on an empty cache: one compiles and saves, the other
    waits for the lock and loads the saved copy (numba alone compiles in both: two misses); both get the
    value a plain Python loop gives."""
    import json
    import os
    import subprocess
    import sys
    import time
    (tmp_path / "racer.py").write_text(RACER)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    procs = [subprocess.Popen([sys.executable, str(tmp_path / "racer.py"), str(tmp_path), str(i)],
                              stdout=subprocess.PIPE, text=True, env=env) for i in range(2)]
    t0 = time.monotonic()
    while len(list(tmp_path.glob("ready-*"))) < 2:
        assert time.monotonic() - t0 < 120 and all(p.poll() is None for p in procs)
        time.sleep(0.005)
    (tmp_path / "go").write_text("")
    outs = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    want = sum((i % 7) * 0.5 - (i % 3) * 0.25 for i in range(1000))
    assert all(o["value"] == want for o in outs)
    assert sorted((o["misses"], o["hits"]) for o in outs) == [(0, 1), (1, 0)], outs
    assert len(list((tmp_path / "__pycache__").glob("racer.kern-*.nbc"))) == 1
