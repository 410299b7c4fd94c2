"""Design sweeps: run one evaluator per point of a grid, Latin-hypercube or random design.

:func:`run_sweep` evaluates every point of a :class:`~prb_swim.scale.designs.Sweep` (a sweep file)
and keeps a results CSV (:mod:`prb_swim.scale.results`) that is rewritten atomically after every
completed point, so an interrupted sweep resumes where it stopped and the finished file is the same,
byte for byte, as an uninterrupted run's. Points run on an *executor*
(:mod:`prb_swim.scale.executors`):

- ``"process"``: in this process, or on the one process pool (:class:`prb_swim.core.pool.Pool`)
  of ``workers`` spawned processes;
- ``"batch"``: the points whose models share one structure (they differ in values only) are
  stepped together (:mod:`prb_swim.scale.batch_executor`, systems the registry marks
  ``batchable``); the others run as "process" (with a note);
- ``"dask"``: one task per point on dask.distributed, a LocalCluster or the cluster at
  ``scheduler`` (a shared filesystem: the workers read the base spec at its absolute path).

Every executor has the same resume and error semantics. A point whose evaluator raises a
:class:`~prb_swim.core.errors.PrbSwimError` (a diverged simulation, a bad value) or returns a NaN
metric is recorded with a one-line ``error`` and blank metrics, and the sweep goes on (an infinite
metric is kept: ``inf`` in the CSV); any other exception is a bug and propagates (the CSV keeps
every point done before).

Progress is reported through a ``progress(done, total, note)`` callback: ``note`` is "" when a
point completes, else a one-line message (the design and executor, the points resumed from the
results file, rows dropped, what runs where). The library prints nothing.

- :func:`sweep`: the Python API, ``prb_swim.sweep(spec, grid, metrics, ...)`` -> a
  :class:`SweepTable` of inputs and metrics (``prb_swim.scale.sweep``, this module, is callable
  and is that function too).
- :func:`run_sweep`: run (and resume) a sweep into a CSV; returns the rows in point order.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import types
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.io import check_output_dirs
from prb_swim.core.pool import check_workers
from prb_swim.scale.batch_executor import run_batch
from prb_swim.scale.designs import (POINT_COLUMN, TAIL_COLUMNS, Sweep, cell, design_points,  # noqa: F401
                                    load_sweep, parse_sweep)
from prb_swim.scale.evaluators import is_import_string, resolve_system, system_names
from prb_swim.scale.executors import EXECUTORS, dask_client, run_dask, run_process
from prb_swim.scale.results import Results, fingerprint, read_results

__all__ = ["run_sweep", "sweep", "SweepTable"]


def _positive(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise InputError(f"--{name}: must be a positive integer, got {v!r}")
    return v


def _reporter(progress):
    """``progress`` as a callable (done, total, note); None/False/True (the old flag) report nothing."""
    if progress is None or isinstance(progress, bool):
        return lambda done, total, note="": None
    if not callable(progress):
        raise InputError(f"progress: must be a callback progress(done, total, note), got {progress!r}")
    return progress


def run_sweep(sweep, out_csv, *, workers: int | None = None, progress=None,
              retry_failed: bool = False, executor: str = "process", scheduler: str | None = None,
              chunk: int = 1, backend: str = "auto", batch_size: int | None = None,
              threads: int = 1, restart: bool = False, allow_code: bool = False) -> list[dict]:
    """Run (or resume) ``sweep`` (a :class:`~prb_swim.scale.designs.Sweep` or a sweep-file path) into
    ``out_csv``.

    Args:
        workers: worker processes (default: the file's ``workers``, else 1). 1 runs every point
            in this process; more run them on the one process pool ("spawn" start: every worker
            imports the evaluator afresh, whatever MuJoCo callbacks or threads this process holds).
        progress: a callback ``progress(done, total, note)``: called once before any point runs
            (``note`` describes the design, the executor and the points already in ``out_csv``),
            with a one-line ``note`` for each message (rows dropped, what runs where), and with
            ``note`` "" after every completed point (``done`` of ``total`` points are in the file).
            None reports nothing.
        retry_failed: rerun the points an existing ``out_csv`` records as failed.
        executor: where points run:

            - "process": one at a time here (``workers`` 1) or on a pool of ``workers`` processes;
            - "batch": points whose models share one structure (they differ only in values:
              stiffness, damping, friction, fluid coefficients, the motor's amplitude and
              frequency...) are stepped together (:mod:`prb_swim.scale.batch_executor`; systems the
              registry marks ``batchable``); ``workers`` > 1 runs the batches on the process
              pool. Points whose structure no other point shares, and systems that are not
              batchable, run as "process" (with a note);
            - "dask": every point a task on dask.distributed: a LocalCluster of ``workers``
              processes (one thread each), or the cluster whose scheduler is ``scheduler``.
        scheduler: "tcp://HOST:PORT" of a running dask scheduler (executor "dask" only).
        chunk: "batch": steps a fluid force is held for (1: the callback path up to round-off).
        backend: "batch": "auto", "batch" (mujoco.batch) or "rollout" (mujoco.rollout).
        batch_size: "batch": at most this many points a batch (default: a structure's points,
            shared out over the workers).
        threads: "batch": MuJoCo threads stepping each batch (within one process).
        restart: start over: ignore (and overwrite) an existing ``out_csv`` instead of resuming it.
        allow_code: allow a ``system`` that is a ``"module:function"`` import string rather than a
            registered system (built-in or an installed entry point), and a ``scheduler``: importing
            the one and unpickling the other's results run code, so such a sweep file or cluster is
            as trusted as a Python script. Off by default.

    ``out_csv`` gets the columns ``point`` (0-based, design order), the axis keys, the metrics,
    ``error`` ("" on success) and ``wall_time`` [s] (a batch's wall time shared equally among its
    points), and is rewritten atomically after every completed point (a batch's points complete
    together), rows sorted by point, with a ``# fingerprint: {...}`` comment line
    (:func:`prb_swim.scale.results.fingerprint`: the base spec's contents, ``sweep.fixed``, the system,
    the metrics, the package version). If it exists (and not ``restart``), its fingerprint must be
    this sweep's (else InputError saying what changed), and its rows that match the design (point
    index and axis values) are kept and not rerun (failed ones too, unless ``retry_failed``); rows
    that no longer match are dropped (with a note). Every executor has these semantics.

    Returns:
        The rows in point order: dicts of ``point``, the axis values, the metrics (float, None when
        the point failed), ``error`` and ``wall_time``.

    Raises:
        InputError: a bad ``workers``/``executor``/``scheduler``/``chunk``, a missing output
            directory, an unreachable scheduler, or an existing ``out_csv`` whose columns are not
            this sweep's (the file is left untouched).
        SpecError: a bad sweep file or an evaluator that cannot be imported.
        Whatever non-prb_swim exception an evaluator raises (a bug), after the points done so far
        have been written.
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    report = _reporter(progress)
    if executor not in EXECUTORS:
        raise InputError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise InputError("--scheduler: only with --executor dask")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InputError(f"--scheduler: must be an address like tcp://HOST:PORT, got {scheduler!r}")
    if scheduler is not None and not allow_code:
        raise InputError(f"--scheduler: the results of a dask cluster are unpickled here, so its scheduler and "
                         f"workers can run code in this process: pass --allow-code (allow_code=True) only for a "
                         f"cluster you trust like your own Python ({scheduler})")
    chunk = _positive("chunk", chunk)
    threads = _positive("threads", threads)
    if batch_size is not None:
        _positive("batch-size", batch_size)
    workers = check_workers((sweep.workers or 1) if workers is None else workers, "--workers")
    out_csv = os.fspath(out_csv)
    check_output_dirs(out_csv)
    if os.path.isdir(out_csv):
        raise InputError(f"{out_csv}: is a directory, not a results file")
    if not allow_code and is_import_string(sweep.system):
        raise SpecError("sweep.system", f"{sweep.system!r} is not a registered system ({', '.join(system_names())}) "
                                        "but Python code to import, which runs with your rights: pass --allow-code "
                                        "(allow_code=True) only for a sweep file you trust like a script")
    resolve_system(sweep.system)                     # a bad evaluator fails before anything runs
    points = design_points(sweep)
    total = len(points)
    res = Results(sweep, out_csv, points, sweep.metrics, fingerprint=fingerprint(sweep))
    notes = []
    if os.path.exists(out_csv) and not restart:
        res.metrics, res.rows, dropped = read_results(out_csv, sweep, points, res.cells, res.fingerprint)
        if dropped:
            notes.append(f"sweep {sweep.name}: note: dropping {dropped} row(s) of {out_csv} that do not match "
                         "the design")
    todo = [i for i in range(total) if i not in res.rows or (retry_failed and res.rows[i][1])]
    ran = [total - len(todo)]                       # points in the file (kept, or completed now)
    with contextlib.ExitStack() as stack:
        # connect (or start the cluster) before the results file is touched: a bad address writes nothing
        client, what = stack.enter_context(dask_client(scheduler, workers)) if executor == "dask" and todo \
            else (None, "")
        pool = workers > 1 and len(todo) > 1 and executor == "process"
        report(ran[0], total, f"sweep {sweep.name}: {total} points ({sweep.design}, {sweep.system})"
               + (f", {ran[0]} already in {out_csv}" if ran[0] else "")
               + (f", {min(workers, len(todo))} workers" if pool else "")
               + (f"; dask: {what}" if client is not None else ""))
        for text in notes:
            report(ran[0], total, text)
        res.write()
        base = os.path.abspath(sweep.base)

        def done(i, raw, error, wall):
            res.record(i, raw, error, wall)
            ran[0] += 1
            report(ran[0], total, "")

        def note(text):
            report(ran[0], total, text)

        stack.callback(res.write)                   # however the sweep stops: every completed point on disk
        if todo:
            if executor == "dask":
                run_dask(sweep, base, points, todo, client, done)
            elif executor == "batch":
                run_batch(sweep, base, points, todo, workers, done, note, chunk=chunk, backend=backend,
                          batch_size=batch_size, threads=threads)
            else:
                run_process(sweep, base, points, todo, workers, done, note)
    return res.dicts()


# ------------------------------------------------------------------------------- the Python API
class SweepTable:
    """The results of :func:`sweep`: one row per design point, in point order.

    Attributes:
        columns: the column names: ``point``, the axis keys, the metrics, ``error``, ``wall_time``.
        rows: a list of dicts (column -> value; a failed point's metrics are None).
        inputs, metrics: the axis keys and the metric names.
        path: the results CSV (None when the sweep ran into a temporary file).

    ``table["thrust"]`` is a column as a NumPy array (float, NaN where a point failed; object
    arrays for non-numeric axes), ``table[3]`` a row, ``len(table)`` the number of points;
    ``table.failed`` the failed rows.
    """

    def __init__(self, columns, rows, inputs, metrics, path=None):
        self.columns, self.rows = list(columns), list(rows)
        self.inputs, self.metrics, self.path = tuple(inputs), tuple(metrics), path

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, key):
        if isinstance(key, str):
            return self.column(key)
        return self.rows[key]

    def column(self, name: str):
        if name not in self.columns:
            raise KeyError(f"no column {name!r} (columns: {', '.join(self.columns)})")
        vals = [r[name] for r in self.rows]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            return np.array([math.nan if v is None else v for v in vals], float)
        return np.array(vals, dtype=object)

    @property
    def failed(self) -> list:
        return [r for r in self.rows if r["error"]]

    def __repr__(self) -> str:
        return (f"SweepTable({len(self.rows)} points, inputs {list(self.inputs)}, metrics {list(self.metrics)}, "
                f"{len(self.failed)} failed)")


def _range_value(key: str, v):
    """An API axis value: a list (values), a (low, high) tuple or a range dict -> the file's form."""
    if isinstance(v, tuple):
        if len(v) != 2:
            raise SpecError(f"sweep.axes.{key}", f"a range is (low, high), got {v!r}")
        return {"low": v[0], "high": v[1]}
    if isinstance(v, Mapping):
        return dict(v)
    if isinstance(v, (list, range)) or (hasattr(v, "tolist") and not isinstance(v, (str, bytes))):
        vals = v.tolist() if hasattr(v, "tolist") else list(v)
        return [x.item() if hasattr(x, "item") else x for x in vals]
    raise SpecError(f"sweep.axes.{key}", f"must be a list of values or a (low, high) range, got {v!r}")


def sweep(spec, grid=None, metrics=None, *, samples=None, design: str | None = None, seed: int = 0,
          system: str = "rod", fixed: dict | None = None, executor: str = "process", workers: int | None = None,
          scheduler: str | None = None, out=None, progress=None, retry_failed: bool = False,
          name: str | None = None, chunk: int = 1, backend: str = "auto",
          batch_size: int | None = None, threads: int = 1) -> SweepTable:
    """Evaluate ``spec`` over a design and return the table of inputs and metrics.

    ``prb_swim.sweep`` and ``prb_swim.scale.sweep`` (the module, which is callable) are this function.
    Examples::

        prb_swim.scale.sweep("models/flapping_strip.toml", {"motor.frequency": [1.0, 2.0, 4.0]}, ["thrust"])
        prb_swim.scale.sweep(spec, {"rod.joint_damping": (1e-4, 1e-3)}, samples=16)          # a Latin hypercube
        prb_swim.scale.sweep(spec, samples=[{"motor.frequency": 1.5, "rod.joint_damping": 2e-4}, ...])

    Args:
        spec: the base spec file (a path; the evaluator reads it, in worker processes too).
        grid: dotted spec key -> a list of values (the full factorial, last key fastest), or, with
            ``samples`` an integer, -> a list (categorical) or a range ``(low, high)`` /
            ``{"low": .., "high": .., "log": bool, "integer": bool}``.
        metrics: the metric columns to keep, in order (default: all the evaluator returns).
        samples: an integer (that many points of a Latin hypercube, or of a random design with
            ``design="random"``, over ``grid``), or a list of point dicts (the design itself;
            ``grid`` must then be None).
        design, seed: "lhs" (default with ``samples``) or "random", and its seed.
        system: the evaluator: a system of :mod:`prb_swim.systems.registry` with one ("rod",
            "microswimmer") or a "module:function" import string.
        fixed: dotted key -> value applied to every point.
        executor, workers, scheduler, retry_failed, chunk, backend, batch_size, threads: as
            :func:`run_sweep`.
        out: a results CSV to write (and resume from); default: a temporary file, removed after.
        progress: a callback ``progress(done, total, note)``, as :func:`run_sweep`.
        name: the sweep's name (default "sweep").

    Returns:
        :class:`SweepTable`.

    Raises:
        SpecError naming ``sweep.<key>`` for a bad design; the errors of :func:`run_sweep`.
    """
    t: dict = {"system": system, "base": os.fspath(spec), "name": name or "sweep"}
    if metrics is not None:
        t["metrics"] = list(metrics)
    if fixed:
        t["fixed"] = dict(fixed)
    explicit = None
    if samples is not None and not isinstance(samples, int):
        if grid is not None:
            raise SpecError("sweep.samples", "give either a list of points or grid with a number of samples")
        explicit = [dict(p) for p in samples]
        if not explicit or not all(explicit):
            raise SpecError("sweep.samples", "must be a non-empty list of non-empty point dicts")
        keys = list(dict.fromkeys(k for p in explicit for k in p))
        missing = [(i, k) for i, p in enumerate(explicit) for k in keys if k not in p]
        if missing:
            raise SpecError("sweep.samples", f"point {missing[0][0]} has no value for {missing[0][1]!r} "
                                             "(every point gives every key)")
        axes = {}
        for k in keys:
            vals = []
            for p in explicit:
                if not any(cell(p[k]) == cell(x) for x in vals):
                    vals.append(p[k])
            axes[k] = vals
        t["axes"] = axes
    else:
        if not isinstance(grid, Mapping) or not grid:
            raise SpecError("sweep.axes", "give grid (dotted key -> values or ranges) or samples (a list of points)")
        t["axes"] = {k: _range_value(k, v) for k, v in grid.items()}
        if samples is not None:
            t["design"] = design or "lhs"
            t["samples"] = samples
            t["seed"] = seed
        elif design not in (None, "grid"):
            raise SpecError("sweep.samples", f"design {design!r} needs samples (the number of points)")
    sw = parse_sweep({"sweep": t})
    if explicit is not None:
        sw = replace(sw, design="points", points=tuple({k: p[k] for k in sw.keys} for p in explicit))
    if out is None:
        with tempfile.TemporaryDirectory(prefix="prb-swim-sweep-") as tmp:
            rows = run_sweep(sw, os.path.join(tmp, "results.csv"), workers=workers, progress=progress,
                             retry_failed=retry_failed, executor=executor, scheduler=scheduler, chunk=chunk,
                             backend=backend, batch_size=batch_size, threads=threads,
                             allow_code=is_import_string(system))
        path = None
    else:
        path = os.fspath(out)
        rows = run_sweep(sw, path, workers=workers, progress=progress, retry_failed=retry_failed,
                         executor=executor, scheduler=scheduler, chunk=chunk, backend=backend,
                         batch_size=batch_size, threads=threads, allow_code=is_import_string(system))
    ms = [c for c in (rows[0] if rows else {}) if c not in (POINT_COLUMN, *sw.keys, *TAIL_COLUMNS)]
    return SweepTable([POINT_COLUMN, *sw.keys, *ms, *TAIL_COLUMNS], rows, sw.keys, ms, path)


class _CallableModule(types.ModuleType):
    """``prb_swim.scale.sweep`` is both this module and, called, :func:`sweep` (so the package can export
    the function under the module's name without shadowing the module)."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
