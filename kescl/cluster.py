"""One Dask client for the commands that fan work out (`fit-batch`, `bake`).

A named scheduler is joined; otherwise an embedded LocalCluster of one-thread
worker processes is started (each worker builds its own OpenCL context) and
shut down with the client.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Iterator

from kescl.errors import KesclError


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator:
    """A dask.distributed Client on ``scheduler``, or on a fresh LocalCluster of ``workers``
    processes; an unreachable scheduler is one sentence naming --scheduler."""
    from dask.distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="10s")
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
    except OSError as exc:
        if cluster is not None:
            cluster.close()
        raise KesclError(f"cannot reach the Dask scheduler {scheduler or '(local cluster)'} ({exc}); "
                         "check --scheduler.") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
