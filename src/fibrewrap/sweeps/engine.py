"""The Dask side of a sweep: a cluster (local or existing), one task a sample, results as they come.

By default :func:`open_client` starts a ``LocalCluster`` of one single-threaded worker
process per core on this machine's loopback address, each with one BLAS thread; with
``scheduler`` it connects to an existing cluster (``dask scheduler`` / ``dask worker``,
dask-jobqueue).  :func:`solve` submits the bodies once and one task per sample
(:func:`fibrewrap.sweeps.task.run_sample`) and hands each result over as it arrives.  A
task whose worker dies is run again elsewhere by the scheduler (up to
``distributed.scheduler.allowed-failures`` times, 3 by default); past that the sample is
``lost``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
from collections.abc import Callable, Iterator

from ..errors import EnvError
from .task import ERROR, LOST, run_sample

DASHBOARD_PORT = 8787
"""The dashboard's port when it is free (else any free port)."""
CONNECT_TIMEOUT_S = 30
"""How long to try to reach an existing scheduler, s."""
ONE_THREAD = {"OPENBLAS_NUM_THREADS": 1, "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1}
"""Set in every local worker process before it starts (numpy reads them on import)."""


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def local_cluster(workers: int | None):
    """A LocalCluster: ``workers`` processes (default: one per core), a thread and a BLAS
    thread each, on 127.0.0.1, its dashboard on port 8787 if free."""
    import dask  # noqa: PLC0415
    from distributed import LocalCluster  # noqa: PLC0415

    n = workers or os.cpu_count() or 1
    port = DASHBOARD_PORT if _port_free(DASHBOARD_PORT) else 0
    environ = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in ONE_THREAD.items()}
    with dask.config.set(environ):
        return LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=f"127.0.0.1:{port}",
            silence_logs=logging.ERROR,
        )


@contextlib.contextmanager
def open_client(client=None, scheduler: str | None = None, workers: int | None = None) -> Iterator:
    """The client to run on: ``client`` itself, one to ``scheduler``, or a new LocalCluster's.

    What this opens, it closes.

    Raises
    ------
    EnvError
        A scheduler that cannot be reached in :data:`CONNECT_TIMEOUT_S`.
    """
    from distributed import Client  # noqa: PLC0415

    if client is not None:
        yield client
        return
    if scheduler is not None:
        try:
            c = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise EnvError(
                f"--scheduler {scheduler}: cannot reach the scheduler in {CONNECT_TIMEOUT_S} s "
                f"({' '.join(str(exc).split())})"
            ) from None
        with c:
            yield c
        return
    with local_cluster(workers) as cluster, Client(cluster) as c:
        yield c


def describe(client) -> tuple[int, str | None]:
    """(workers, dashboard address or None when the scheduler serves none)."""
    services = client.scheduler_info().get("services", {})
    link = client.dashboard_link if "dashboard" in services else None
    return len(client.nthreads()), link  # every worker (scheduler_info may list a few)


class _AboveBars(logging.Handler):
    """Write log records with ``tqdm.write``: on their own line, above the progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm  # noqa: PLC0415

        tqdm.write(f"fibrewrap: {self.format(record)}", file=sys.stderr)


@contextlib.contextmanager
def logs_above_bars() -> Iterator[None]:
    """Route the warnings of Dask's scheduler and nannies (this process) above the bar."""
    logger = logging.getLogger("distributed")
    handlers, level = list(logger.handlers), logger.level
    handler = _AboveBars()
    handler.setFormatter(logging.Formatter("dask: %(message)s"))
    for h in handlers:
        logger.removeHandler(h)
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        for h in handlers:
            logger.addHandler(h)
        logger.setLevel(level)


def _import_fibrewrap() -> None:
    import fibrewrap.sweeps.task  # noqa: F401, PLC0415 (the solver, the scene, the bodies)


def warm_up(client, prefix: str) -> list:
    """Have every worker import the solver now (a second), not with its first sample.

    Returns the tasks' futures: hold them until the samples are submitted (a released
    future's task is not run).
    """
    workers = list(client.nthreads())
    return [
        client.submit(_import_fibrewrap, key=f"{prefix}-warm-{i}", workers=[w], pure=False)
        for i, w in enumerate(workers)
    ]


def _identity(value):
    """A task that returns its argument: data the scheduler can make again if it is lost."""
    return value


def _outcome(client, future) -> dict:
    """A finished future's result, or the record of a lost or failed sample."""
    from distributed.scheduler import KilledWorker  # noqa: PLC0415

    try:
        return future.result()
    except KilledWorker as exc:
        return {"status": LOST, "reason": f"the workers running it died ({exc})"}
    except Exception as exc:
        if client.status not in ("running", "connecting"):
            raise EnvError(f"lost the Dask scheduler ({type(exc).__name__}); finished samples "
                           "are kept: run again with --resume") from None  # fmt: skip
        text = " ".join(str(exc).split())
        return {"status": ERROR, "reason": f"{type(exc).__name__}: {text}"}


def solve(client, jobs, bodies, on_result: Callable[[int, dict], None], prefix: str) -> None:
    """Run one task per sample on ``client`` and pass each result on as it arrives.

    Parameters
    ----------
    client : distributed.Client
    jobs : iterable of (int, Scene)
        The samples to solve and their scenes; each is submitted as it comes, and the
        results that have arrived meanwhile are handed over.
    bodies : list of Body
        The sweep's bodies (:func:`fibrewrap.sweeps.task.shared_bodies`), sent once: a task
        of their own, which the scheduler runs again if every copy is lost with its worker.
    on_result : callable
        ``on_result(sample, result)`` with :func:`~fibrewrap.sweeps.task.run_sample`'s dict
        (or a lost or failed sample's ``status`` and ``reason``), in the order they finish.
    prefix : str
        Task keys are ``PREFIX-bodies`` and ``PREFIX-SAMPLE``: unique to the sweep.
    """
    from distributed import as_completed  # noqa: PLC0415

    shared = client.submit(_identity, bodies, key=f"{prefix}-bodies", pure=False)
    client.replicate([shared])  # on every worker: the samples go where a worker is free
    futures: dict = {}
    finished = as_completed()

    def hand_over(done) -> None:
        for future in done:
            k = futures.pop(future)
            result = _outcome(client, future)
            future.release()
            on_result(k, result)

    try:
        for k, scene in jobs:  # each submitted as soon as it is made: the workers start at once
            future = client.submit(run_sample, scene, shared, key=f"{prefix}-{k}", pure=False)
            futures[future] = k
            finished.add(future)
            hand_over(finished.next_batch(block=False))
        for future in finished:
            hand_over([future])
    finally:
        if futures:  # interrupted: what is left is not run
            client.cancel(list(futures))
        shared.release()
