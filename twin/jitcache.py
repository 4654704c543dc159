"""Keep numba's on-disk cache honest across edits of the modules a kernel inlines.

numba keys a cached function on its own source file only (path, size and
modification time). A kernel that inlines helpers from other modules (the
simulator's tick loop inlines the AMB network, the firmware and the contact
model) would otherwise load a stale machine-code copy after one of those
modules changed, silently running old physics. :func:`invalidate_if_changed`
stores a hash of the dependencies beside the cache and drops the module's cached
functions when it differs.
"""
from __future__ import annotations

import hashlib
from pathlib import Path


def invalidate_if_changed(module_file: str, dependencies: list[str]) -> bool:
    """Delete ``module_file``'s numba cache files if any dependency's source changed.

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
    removed = False
    for f in list(cache.glob(f"{src.stem}.*.nbi")) + list(cache.glob(f"{src.stem}.*.nbc")):
        try:
            f.unlink()
            removed = True
        except OSError:
            pass
    try:
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # read-only install: numba then does not cache either
        pass
    return removed
