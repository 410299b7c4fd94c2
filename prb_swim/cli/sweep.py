"""``prb-swim sweep SWEEP.toml --out RESULTS.csv``: run (or resume) a design sweep.

The sweep file is the first positional argument; ``--workers N`` (default: the file's ``workers``, else 1), ``--plot PNG``
and ``--quiet`` mean what they mean everywhere. Progress is a tqdm bar (on a terminal) and one line
per library note (the design, the points resumed from the results file, what runs where); the
result is one summary line on stdout.
"""
from __future__ import annotations

import sys
import time

from prb_swim.cli import common
from prb_swim.media import plot
from prb_swim.scale import EXECUTORS, POINT_COLUMN, TAIL_COLUMNS, load_sweep, run_sweep

__all__ = ["register", "run"]


def register(sub, parents) -> None:
    s = sub.add_parser("sweep", help="run (or resume) a design sweep over a base spec; results CSV")
    s.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML, a [sweep] table; see README, \"Design sweeps\")")
    s.add_argument("--out", required=True, metavar="CSV",
                   help="results CSV (resumed if it exists; rewritten atomically as points complete, at most every 0.5 s and at the end)")
    common.add_plot(s, "PNG of the first metric over the axes (a line for one axis, a heat map for two, "
                       "faceted by a third)")
    common.add_workers(s, "processes to run on (default: the sweep file's workers, else 1: serial)")
    s.set_defaults(workers=None)
    s.add_argument("--executor", choices=EXECUTORS, default="process",
                   help="process: one point at a time, or a process pool with --workers; batch: step the "
                        "points that share one model structure together (rod systems); dask: a "
                        "dask.distributed cluster (default: process)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --executor dask: the scheduler of a running cluster, tcp://HOST:PORT "
                        "(default: a local cluster of --workers processes)")
    s.add_argument("--chunk", type=int, default=1, metavar="N",
                   help="with --executor batch: steps a fluid force is held for (default 1: the "
                        "single-simulation result up to round-off)")
    s.add_argument("--retry-failed", action="store_true",
                   help="rerun the points the results file records as failed")
    s.add_argument("--restart", action="store_true",
                   help="start over: overwrite the results file instead of resuming it (needed when the "
                        "base spec, sweep.fixed, the system, the metrics or prb_swim changed since it was written)")
    s.add_argument("--allow-code", action="store_true",
                   help="allow a sweep.system that is a \"module:function\" import string, and --scheduler "
                        "(importing the one and unpickling the other's results run code: only for a sweep "
                        "file and a cluster you trust like a Python script)")
    common.add_quiet(s)
    s.set_defaults(func=run)


def _metrics(sweep, rows) -> list:
    reserved = (POINT_COLUMN, *sweep.keys, *TAIL_COLUMNS)
    return list(sweep.metrics or []) or [k for k in (rows[0] if rows else {}) if k not in reserved]


def run(args) -> int:
    """``prb-swim sweep``: run (or resume) the sweep, print a one-line summary, plot if asked.
    Bad input raises InputError/SpecError (exit 2 from :func:`prb_swim.cli.main.main`)."""
    common.check_outputs(args.out, args.plot)
    t0 = time.monotonic()
    sweep = load_sweep(args.sweep)
    common.check_outputs(args.out, args.plot, inputs=[args.sweep, sweep.base])
    with common.Progress(args, f"sweep {sweep.name}", unit="point") as bar:
        def progress(done: int, total: int, note: str = "") -> None:
            if note:
                bar.note(note)
            bar(done, total)

        rows = run_sweep(sweep, args.out, workers=args.workers, progress=progress,
                         retry_failed=args.retry_failed, executor=args.executor, scheduler=args.scheduler,
                         chunk=args.chunk, restart=args.restart, allow_code=args.allow_code)
    failed = sum(1 for r in rows if r["error"])
    hint = " (rerun with --retry-failed to retry them)" if failed else ""
    common.say(args, f"sweep {sweep.name}: {len(rows)} points, {failed} failed{hint}, wall time "
                     f"{time.monotonic() - t0:.1f} s; wrote {args.out}")
    if args.plot:
        metrics = _metrics(sweep, rows)
        if not metrics or failed == len(rows):
            print("no plot: no successful point", file=sys.stderr)
            return 0
        plot.sweep_plot(rows, list(sweep.keys)[:3], metrics[0], args.plot)
        common.say(args, f"wrote {args.plot}")
    return 0
