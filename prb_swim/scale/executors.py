"""Where a sweep's points run: in this process, on the one process pool, or on dask.distributed.

Every executor calls ``done(i, metrics or None, error or None, wall time [s])`` as each point ``i``
completes (in completion order), and lets a bug's exception propagate after cancelling what has
not started; the sweep records each completed point before the next.

- :func:`run_process`: in this process (``workers`` 1), or on a :class:`prb_swim.core.pool.Pool`
  of spawned workers (which exit with their parent and are terminated on an interrupt).
- :func:`dask_client`, :func:`run_dask`: one task per point on a dask.distributed cluster (a
  LocalCluster started here, or the cluster whose scheduler is given).
- :func:`run_threads`: on threads of this process, for systems whose evaluator steps in compiled
  code without the GIL (:func:`threads_apply`: the process and batched executors' path for them).
- The batched executor is :mod:`prb_swim.scale.batch_executor`.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import logging

from prb_swim.core.errors import InputError
from prb_swim.core.pool import Pool
from prb_swim.engine import native
from prb_swim.scale.designs import point_values
from prb_swim.scale.evaluators import run_point, threaded

__all__ = ["EXECUTORS", "DASK_CONNECT_TIMEOUT", "run_process", "run_threads", "threads_apply", "dask_client",
           "run_dask"]

EXECUTORS = ("process", "batch", "dask")
#: how long a dask scheduler may take to answer before the sweep gives up (a dask duration)
DASK_CONNECT_TIMEOUT = "10s"


def _point_task(args):
    """One point on a pool worker: ``args`` = (system, base, values)."""
    return run_point(*args)


def run_process(sweep, base: str, points: list, todo: list, workers: int, done, note=None) -> None:
    """Every point of ``todo`` (indices into ``points``) in this process (``workers`` 1) or on a
    pool of ``workers`` spawned processes; for a system that steps natively without the GIL
    (:func:`threads_apply`), on ``workers`` threads of this process instead (:func:`run_threads`),
    which ``note(text)``, if given, reports."""
    if threads_apply(sweep.system, workers, len(todo)):
        say = note or (lambda text: None)
        say(f"sweep {sweep.name}: {len(todo)} points together on {min(workers, len(todo))} threads of this "
            f"process (system {sweep.system!r} steps each design in compiled code without the GIL: no "
            "worker start-up; the same results as on processes)")
        alone = run_threads(sweep, base, points, todo, workers, done)
        if alone:
            say(f"sweep {sweep.name}: note: {alone} point(s) needed the Python callback and ran alone")
        return
    tasks = [(sweep.system, base, point_values(sweep, points[i])) for i in todo]
    with Pool(max(1, min(workers, len(todo)))) as pool:
        for j, result in pool.as_completed(_point_task, tasks):
            done(todo[j], *result)


_ALONE = object()


def _strict_point(args):
    """One point on a worker thread, refusing the Python callback (see :func:`prb_swim.engine.native.strict`):
    its result, or ``_ALONE`` for a point that needs the Python path (re-run alone afterwards)."""
    with native.strict():
        try:
            return run_point(*args)
        except native.NotNative:
            return _ALONE


def threads_apply(system, workers: int, points: int) -> bool:
    """Whether ``points`` points of ``system`` on ``workers`` workers run on threads of this process
    (:func:`run_threads`) rather than on spawned processes: a system whose evaluator steps natively
    without the GIL (:func:`~prb_swim.scale.evaluators.threaded`), the native path available, and
    more than one worker and point."""
    return workers > 1 and points > 1 and threaded(system) and native.available()


def run_threads(sweep, base: str, points: list, todo: list, workers: int, done) -> int:
    """Every point of ``todo`` on ``workers`` threads of this process, for a system whose evaluator
    steps natively (:func:`prb_swim.scale.evaluators.threaded`): one import, no worker start-up or
    pickling, the designs' compiled loops running side by side. Results equal the process
    executor's (each simulation has its own model copy and data; the native callback drives only
    registered data). A point that would need the Python passive callback (a process-wide global)
    is run alone on this thread after the others. Returns the number of such points."""
    tasks = [(sweep.system, base, point_values(sweep, points[i])) for i in todo]
    alone = []
    with concurrent.futures.ThreadPoolExecutor(max(1, min(workers, len(todo)))) as pool:
        futures = {pool.submit(_strict_point, t): j for j, t in enumerate(tasks)}
        try:
            for fut in concurrent.futures.as_completed(futures):
                j = futures[fut]
                res = fut.result()
                if res is _ALONE:
                    alone.append(j)
                else:
                    done(todo[j], *res)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    for j in sorted(alone):
        done(todo[j], *run_point(*tasks[j]))
    return len(alone)


@contextlib.contextmanager
def dask_client(scheduler, workers: int, timeout: str | None = None):
    """A dask.distributed Client: of the cluster whose scheduler is at ``scheduler``, or of a
    LocalCluster of ``workers`` processes (one thread each) started here and closed on exit.
    Yields (client, description). ``timeout``: how long the scheduler may take to answer
    (default :data:`DASK_CONNECT_TIMEOUT`)."""
    try:
        from distributed import Client, LocalCluster      # optional, heavy: imported when used
    except ImportError:
        raise InputError("--executor dask: needs dask.distributed (pip install \"dask[distributed]\")") from None
    cluster = client = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=timeout or DASK_CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--scheduler: cannot connect to {scheduler}: {' '.join(str(exc).split())}") from None
            nw = len(client.scheduler_info().get("workers", {}))
            what = f"scheduler {scheduler} ({nw} workers)"
        else:
            # loopback only; no dashboard, and the scheduler's health/metrics HTTP server on a free
            # port (its default, 8787, may be another cluster's)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR,
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            client = Client(cluster)
            what = f"local cluster of {workers} worker process(es)"
        yield client, what
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def run_dask(sweep, base: str, points: list, todo: list, client, done) -> None:
    """Every point of ``todo`` a task (:func:`~prb_swim.scale.evaluators.run_point`) on ``client``'s
    cluster; results are recorded as they complete; a bug's exception cancels the rest and propagates."""
    from distributed import as_completed                   # optional, heavy: imported when used

    futures = {client.submit(run_point, sweep.system, base, point_values(sweep, points[i]), pure=False): i
               for i in todo}
    try:
        for fut in as_completed(futures):
            done(futures[fut], *fut.result())
    finally:
        client.cancel([f for f in futures if not f.done()])
