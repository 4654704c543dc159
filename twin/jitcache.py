"""Keep numba's on-disk cache honest across edits, and safe with several processes.

numba keys a cached function on its own source file only (path, size and
modification time). A kernel that inlines helpers from other modules (the
simulator's tick loop inlines the AMB network, the firmware and the contact
model) would otherwise load a stale machine-code copy after one of those
modules changed, silently running old physics. :func:`invalidate_if_changed`
stores a hash of the dependencies beside the cache and drops the module's cached
functions when it differs.

Several processes (the test suite's two workers, a batch's local workers) share
one cache directory. numba writes each file by an atomic rename, but a
function's index is read, extended and written back without a lock: two
processes compiling the same function from a cold cache both compile it (the
same minute of CPU twice) and the later index write drops the other's entry.
Importing this module therefore serialises the compile of each cached function
across processes with an advisory lock (``fcntl.flock``) on a ``.lock`` file
beside its index: the first process compiles and saves, the others wait and then
load the saved copy. The lock is held from the cache look-up to the save, and
released by the kernel if a process dies. Callees are locked inside their
callers' locks (a call graph has no cycles, so no two processes wait on each
other); a process already holding a lock passes through it (numba's own compiler
lock orders threads within one process). Where ``fcntl`` or the lock file is
unavailable, compilation goes on unlocked, as numba does by itself.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import threading
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: numba's own behaviour
    fcntl = None

_HELD: dict[str, int] = {}        # lock path -> depth held by this process
_HELD_GUARD = threading.Lock()


@contextlib.contextmanager
def cache_lock(path: str | os.PathLike):
    """Hold an exclusive inter-process lock on ``path`` (created if missing); re-entrant per process."""
    key = os.fspath(path)
    with _HELD_GUARD:
        nested = key in _HELD
        if nested:
            _HELD[key] += 1
    if nested:
        try:
            yield
        finally:
            with _HELD_GUARD:
                _HELD[key] -= 1
        return
    fd = None
    if fcntl is not None:
        try:
            fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:  # unwritable cache directory: numba does not write there either
            fd = None
    if fd is None:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        with _HELD_GUARD:
            _HELD[key] = 1
        try:
            yield
        finally:
            with _HELD_GUARD:
                del _HELD[key]
    finally:
        os.close(fd)  # releases the flock


def _install_compile_lock() -> bool:
    """Wrap ``numba``'s ``Dispatcher.compile`` so that a cached function compiles in one process at a time."""
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:
        return False
    if getattr(Dispatcher.compile, "_twin_locked", False):
        return True
    original = Dispatcher.compile

    def compile(self, sig):
        index = getattr(getattr(getattr(self, "_cache", None), "_cache_file", None), "_index_path", None)
        if index is None or fcntl is None:       # not cache=True: nothing shared on disk
            return original(self, sig)
        with cache_lock(index + ".lock"):
            return original(self, sig)

    compile._twin_locked = True
    compile.__doc__ = original.__doc__
    Dispatcher.compile = compile
    return True


COMPILE_LOCK = _install_compile_lock()


def invalidate_if_changed(module_file: str, dependencies: list[str]) -> bool:
    """Delete ``module_file``'s numba cache files if any dependency's source changed.

    The check, the deletion and the new stamp happen under one inter-process lock
    and the stamp is replaced atomically, so a process that starts while another
    compiles sees either the old stamp (and waits for the lock) or the new one (and
    keeps the files the other process writes).

    Parameters
    ----------
    module_file : str
        ``__file__`` of the module whose ``@njit(cache=True)`` functions inline the others.
    dependencies : list of str
        Source files those functions depend on (the module itself need not be listed).

    Returns
    -------
    bool
        True if cache files were removed.
    """
    src = Path(module_file)
    cache = src.parent / "__pycache__"
    h = hashlib.sha256()
    for dep in sorted(dependencies):
        h.update(Path(dep).read_bytes())
    digest = h.hexdigest()
    stamp = cache / f"{src.stem}.deps-sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
    except OSError:  # read-only install: numba then does not cache either
        return False
    with cache_lock(cache / f"{src.stem}.deps.lock"):
        try:
            if stamp.read_text() == digest:   # another process renewed it while we waited
                return False
        except OSError:
            pass
        removed = False
        for f in list(cache.glob(f"{src.stem}.*.nbi")) + list(cache.glob(f"{src.stem}.*.nbc")):
            try:
                f.unlink()
                removed = True
            except OSError:
                pass
        try:
            tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
            tmp.write_text(digest)
            os.replace(tmp, stamp)
        except OSError:
            pass
    return removed
