"""Dask for batches of independent tasks (designs, twin runs): a local cluster or an existing one.

By default the tasks run on a ``LocalCluster`` of worker processes on this machine, one
thread each (the numerical work is single-threaded on purpose, see :mod:`twin`). An
address ``tcp://host:8786`` sends them to an existing cluster instead: start
``dask scheduler`` on one machine and ``dask worker tcp://host:8786 --nthreads 1`` on each
of the others, every machine with amb-twin installed in the same version and the input
files at the same paths (or on a shared file system). A task whose worker dies is
retried twice.
"""
from __future__ import annotations

import os
import socket

from twin.errors import InputError


def check_scheduler(address: str) -> None:
    """Fail fast with a clear message when nothing answers at a scheduler address."""
    host_port = address.split("://", 1)[-1]
    host, _, port = host_port.rpartition(":")
    try:
        with socket.create_connection((host or "localhost", int(port)), timeout=5):
            pass
    except (OSError, ValueError) as exc:
        raise InputError("command line", "--scheduler", f"no Dask scheduler answers at {address} ({exc}); "
                         "start one with `dask scheduler`, or leave --scheduler out for a local cluster") from None


def client_for(scheduler: str | None, workers: int):
    """``(client, cluster)``: an existing scheduler (cluster None), or a local cluster of ``workers`` processes."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        from dask.distributed import Client, LocalCluster
    except ModuleNotFoundError:
        raise InputError("dask", "(batch runs)", "not installed; batches of runs and of designs need the extra "
                                                "'batch': pip install -e '.[batch]'") from None
    if scheduler:
        return Client(scheduler, timeout="10s"), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster), cluster


def close(client, cluster) -> None:
    """Close what :func:`client_for` opened (either may be None)."""
    if client is not None:
        client.close()
    if cluster is not None:
        cluster.close()


def run_tasks(client, tasks: list[tuple], *, progress=None) -> list:
    """Submit ``(label, fn, args)`` tasks; ``progress(k, n, label, result)`` as each finishes; results in order."""
    from dask.distributed import as_completed
    futs = {client.submit(fn, *args, key=f"{label}-{os.getpid()}", retries=2, pure=False): label
            for label, fn, args in tasks}
    out = {}
    for k, fut in enumerate(as_completed(futs), 1):
        out[futs[fut]] = fut.result()
        if progress:
            progress(k, len(futs), futs[fut], out[futs[fut]])
    return [out[label] for label, _, _ in tasks]
