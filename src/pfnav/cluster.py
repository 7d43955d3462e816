"""The Dask cluster pfnav's many-run commands share (``pfnav compare``, ``pfnav batch``):
a local cluster of worker processes, one thread each (every task is a compiled,
single-threaded run), or a running scheduler."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator:
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (``tcp://HOST:PORT``), or
    of a local cluster of ``workers`` processes (default: the cores, at most 4), closed —
    the client and a local cluster — however the block ends. An unreachable scheduler
    raises ``OSError``."""
    from distributed import Client, LocalCluster

    cluster = client = None
    try:
        if scheduler is None:
            cluster = LocalCluster(
                n_workers=workers or min(os.cpu_count() or 1, 4),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout=30)
        yield client
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
