"""A dask client on a LocalCluster of worker processes or on an existing scheduler, started
and shut down without log noise.

A LocalCluster's nannies and workers log at WARNING while the cluster goes down (worker
processes terminated, heartbeats to a closed scheduler, ``CommClosedError``); none of that is
a fault of the computation. :func:`dask_client` closes the client before the cluster, starts
the workers with ``silence_logs`` at ERROR and holds distributed's loggers of this process at
CRITICAL while it closes, so a finished run ends with its own output only.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

# loggers of this process that report the shutdown of a LocalCluster
SHUTDOWN_LOGGERS = ("distributed", "tornado")


@contextmanager
def quiet_shutdown() -> Iterator[None]:
    """Hold distributed's (and tornado's) loggers of this process at CRITICAL."""
    loggers = [logging.getLogger(name) for name in SHUTDOWN_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


#: the housekeeping intervals of a LocalCluster this module starts: psutil system and
#: memory monitors every 5 s instead of 0.1-0.5 s, the event-loop health tick and work
#: stealing every 0.5 / 1 s instead of 20 / 100 ms. The defaults cost ~0.11 CPU-s per second
#: of an idle 2-worker cluster, these ~0.07 (mostly in the scheduler's process), measured on
#: a 2-core development machine; the diagnosis's tasks run for seconds and the whole serial
#: diagnosis peaks at ~0.4 GB, so nothing waits on these. The workers' statistical profiler (a
#: stack sample every 10 ms) is off: it cost ~10 % of a diagnosis's worker CPU (docs/diagnosis.md,
#: "Speed")
LOCAL_CLUSTER_CONFIG = {
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "5s",
    "distributed.admin.tick.interval": "500ms",
    "distributed.scheduler.work-stealing-interval": "1s",
    "distributed.worker.profile.enabled": False,
}


def start(n_workers: int = 2, scheduler: str | None = None) -> tuple[Any, Any]:
    """(client, cluster): a client of the scheduler at ``scheduler`` (cluster None), else of a
    new LocalCluster of ``n_workers`` single-threaded worker processes."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    # a free port for the dashboard: the default 8787 may be taken by another cluster, and
    # then distributed warns
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        return Client(cluster), cluster


def stop(client: Any, cluster: Any | None) -> None:
    """Close ``client``, then ``cluster`` (if this process started one), quietly."""
    with quiet_shutdown():
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()


@contextmanager
def dask_client(n_workers: int = 2, scheduler: str | None = None) -> Iterator[Any]:
    """``with dask_client(2) as client: ...``: :func:`start`, then :func:`stop` on exit."""
    client, cluster = start(n_workers, scheduler)
    try:
        yield client
    finally:
        stop(client, cluster)
