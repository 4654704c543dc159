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
