"""The one process pool: spawned workers, results in order or as they finish, clean cancellation.

Every parallel path in prb_swim (sweeps, fit Jacobians, rig cases) runs on :class:`Pool`:

* workers are **spawned** (never forked: a fork can inherit a half-held lock or MuJoCo's
  process-global callback slot), so the function and its arguments must pickle;
* a worker **exits when its parent dies** (``PR_SET_PDEATHSIG`` on Linux, and everywhere a watchdog
  thread that polls the parent's pid), so killing the parent, as the OOM killer or ``kill PID`` does,
  never leaves idle workers behind;
* on any exception or interrupt in the parent (Ctrl-C, SIGTERM turned into ``KeyboardInterrupt``,
  a bug) the pool **cancels** what has not started and terminates its workers at once, instead of
  waiting for every queued task;
* ``workers <= 1`` runs everything inline in the calling process (same results, no pickling).

Usage::

    with Pool(workers=2) as pool:
        results = pool.map(fn, items)                 # in the order of items
        for i, result in pool.as_completed(fn, items):  # (index, result) as they finish
            ...
"""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from prb_swim.core.errors import InputError

__all__ = ["Pool", "parallel_map", "check_workers"]


def check_workers(workers, name: str = "workers") -> int:
    """``workers`` as a positive int, or :class:`InputError` naming ``name``."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"{name}: must be a positive integer, got {workers!r}")
    return workers


def _watch_parent(parent: int, period: float = 0.5) -> None:
    while True:
        time.sleep(period)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(parent: int) -> None:
    """Runs first in every worker: die with the parent, and leave Ctrl-C to the parent."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Pool:
    """A pool of ``workers`` spawned processes, alive for the ``with`` block (start-up paid once)."""

    def __init__(self, workers: int = 1):
        self.workers = check_workers(workers)
        self._ex: ProcessPoolExecutor | None = None
        self._others: set = set()

    def __enter__(self) -> "Pool":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abandon()
        return False

    def _executor(self) -> ProcessPoolExecutor:
        if self._ex is None:
            self._others = set(multiprocessing.active_children())
            self._ex = ProcessPoolExecutor(max_workers=self.workers,
                                           mp_context=multiprocessing.get_context("spawn"),
                                           initializer=_worker_init, initargs=(os.getpid(),))
        return self._ex

    def map(self, fn, items) -> list:
        """``[fn(x) for x in items]``, computed on the workers; results in the order of ``items``."""
        items = list(items)
        out = [None] * len(items)
        for i, r in self.as_completed(fn, items):
            out[i] = r
        return out

    def as_completed(self, fn, items):
        """Yield ``(index, fn(items[index]))`` as each finishes (in index order when inline).

        An exception raised by ``fn`` propagates (after the pool is abandoned, if it is the
        caller's ``with`` block that ends)."""
        items = list(items)
        if self.workers <= 1 or len(items) < 2:
            for i, x in enumerate(items):
                yield i, fn(x)
            return
        ex = self._executor()
        try:
            futures = {ex.submit(fn, x): i for i, x in enumerate(items)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=futures.get):
                    yield futures[fut], fut.result()
        except BaseException:
            self.abandon()
            raise

    def close(self) -> None:
        """Wait for running work and stop the workers."""
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def abandon(self) -> None:
        """Stop at once: cancel queued work and terminate the workers (after an error or interrupt)."""
        ex, self._ex = self._ex, None
        if ex is None:
            return
        # The workers are the children started since this pool's executor (public API only).
        procs = [p for p in multiprocessing.active_children() if p not in self._others]
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)


def parallel_map(fn, items, workers: int = 1) -> list:
    """``[fn(x) for x in items]`` on a :class:`Pool` of ``workers`` processes, in order."""
    with Pool(workers) as pool:
        return pool.map(fn, items)
