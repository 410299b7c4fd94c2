#!/usr/bin/env python
"""Benchmark the linear-drag paths, old against new, in one run (not a test).

1. The Wiggins-Goldstein filament (tests/test_wiggins_goldstein.py: L = 1 m, EI = 1 N m^2, 1 Hz,
   20 links, Sp = 2 and 4): thrust error against its linear theory and wall time, on the explicit
   path at half its stable step (the engine's estimate) and on the implicit path at dt = 1e-3 s.
2. The 144-point microswimmer study (models/microswimmer_study.toml) on ``--workers`` processes:
   "old" is the path the study shipped with before issue 18 (explicit drag at ``simulation.timestep =
   1e-5``, no extrapolation), "new" the study as shipped now (the implicit midpoint step at 300 steps
   a drive cycle, no extrapolation) on the process pool, "new (threads)" the same on the batched
   executor (its points together on ``--workers`` threads of this process), "euler-richardson" the
   previous default (the Euler implicit step at 5e-5 s, Richardson over 5e-5 / 1e-4 s), and, unless
   ``--no-reference``, "reference": the explicit path at its converged step (Richardson over 2.5 /
   5 us; 6x the old path's cost). Printed: the wall times and old / new, the largest relative
   deviation of vx, fx, efficiency and cot_m of each from the reference (and where), and Table 3
   (our guidelines) of each.

    python scripts/bench_stokes.py [--workers 2] [--skip-filament] [--skip-study] [--filament-all] [--keep DIR]
                                   [--stride N] [--table RESULTS.csv]

Figures are ratios measured in one run; say how loaded the machine was (the load average is printed).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

import mujoco
import numpy as np

from prb_swim.core.io import REPO_DIR
from prb_swim.scale.designs import design_points
from prb_swim.scale.sweep import load_sweep, run_sweep
from prb_swim.systems.microswimmer import report

sys.path.insert(0, os.path.join(REPO_DIR, "tests"))
import test_wiggins_goldstein as wg  # noqa: E402  (the filament and its theory live with the test)

STUDY = os.path.join(REPO_DIR, "models", "microswimmer_study.toml")
#: the study before issue 18: explicit drag at 10 us, no extrapolation
OLD = {"simulation.timestep": 1e-5, "fluid.implicit": False, "simulation.extrapolate": False}
#: the study as shipped (models/microswimmer.toml's defaults)
NEW = {}
#: the previous default (issue 18's first step): Euler implicit at 5e-5 s, Richardson over 5e-5 / 1e-4 s
EULER_RICHARDSON = {"simulation.timestep": 5e-5, "fluid.implicit_scheme": "euler", "simulation.extrapolate": True}
#: the explicit path at its converged step: Richardson over 2.5 and 5 us (against 1.25 / 2.5 us it
#: moved vx by 0.03 % at the slowest-converging of three points checked; docs/microswimmer.md)
REFERENCE = {"simulation.timestep": 2.5e-6, "fluid.implicit": False, "simulation.extrapolate": True}
INDICES = ("vx", "fx", "efficiency", "cot_m")


def filament(every: bool = False) -> None:
    print("Wiggins-Goldstein filament, 20 links, 2 cycles (thrust over the second), error vs linear theory")
    for sp in (2.0, 4.0):
        T, _ = wg.theory(sp)
        small = wg.explicit_step(sp)
        runs = [("explicit", small, False), ("implicit", 1e-3, True)]
        if every:
            runs += [("implicit", small, True), ("implicit", 1e-4, True), ("implicit", 2e-3, True)]
        for name, dt, imp in runs:
            t0 = time.perf_counter()
            thrust = wg.simulated_thrust(sp, dt, imp)
            el = time.perf_counter() - t0
            print(f"  Sp {sp:g} {name:<8} dt {dt:<9.3g} thrust error {100 * (thrust / T - 1):+6.2f} %  "
                  f"wall {el:7.2f} s", flush=True)


def _worst(rows, ref):
    """{index: (max relative deviation of rows from ref, where)}."""
    worst = {}
    for a, b in zip(ref, rows):
        for k in INDICES:
            va, vb = a.get(k), b.get(k)
            if va is None or vb is None or not (np.isfinite(va) and np.isfinite(vb)):
                continue
            dev = abs(vb - va) / max(abs(va), 1e-300)
            if dev >= worst.get(k, (-1.0, None))[0]:
                worst[k] = (dev, f"{a['swimmer.geometry']} {a['swimmer.frequency']:g} Hz {a['swimmer.distribution']}")
    return worst


def _table3(rows):
    return [(g["geometry"], g["objective"], g["distribution"], g["mean_rank_distribution"])
            for g in report.guidelines(rows)]


def study(workers: int, keep: str | None, stride: int = 1, reference: bool = True) -> None:
    base = load_sweep(STUDY)
    if stride > 1:   # every stride-th point (stride 11: 14 points, every distribution, geometry, frequency)
        base = dataclasses.replace(base, design="points", points=tuple(design_points(base)[::stride]))
        print(f"  the study's every {stride}th point: {len(base.points)} points")
    configs = [("new", NEW, "process"), ("new (threads)", NEW, "batch"), ("euler-richardson", EULER_RICHARDSON, "process"),
               ("old", OLD, "process")] + ([("reference", REFERENCE, "process")] if reference else [])
    tmp = keep or tempfile.mkdtemp(prefix="bench_stokes_")
    os.makedirs(tmp, exist_ok=True)
    times, rows = {}, {}
    for name, over, executor in configs:
        sw = dataclasses.replace(base, fixed={**base.fixed, **over})
        out = os.path.join(tmp, f"{name.replace(' ', '_').strip('()')}.csv")
        if os.path.exists(out):
            os.remove(out)
        t0 = time.perf_counter()
        run_sweep(sw, out, workers=workers, executor=executor, progress=False)
        times[name] = time.perf_counter() - t0
        rows[name] = report.read_results(out)
        failed = len(report.failed_points(rows[name]))
        print(f"  {name}: {len(rows[name])} points, {failed} failed, wall {times[name]:.1f} s on {workers} "
              f"workers", flush=True)
    print(f"  speed-up old / new: {times['old'] / times['new']:.1f}x; old / new (threads): "
          f"{times['old'] / times['new (threads)']:.1f}x")
    ref_name = "reference" if reference else "old"
    for name in ("old", "euler-richardson", "new", "new (threads)"):
        if name == ref_name:
            continue
        for k, (dev, where) in _worst(rows[name], rows[ref_name]).items():
            print(f"  {name}: max |{name} - {ref_name}| / |{ref_name}| of {k}: {100 * dev:.3f} % ({where})")
    if stride > 1:
        print(f"  (results in {tmp})")
        return
    tables = {name: _table3(rows[name]) for name in rows}
    print(f"  Table 3 (ours): geometry, objective: " + " | ".join(f"{n} pick (mean rank)" for n in tables))
    for i, row in enumerate(tables["old"]):
        picks = [tables[n][i] for n in tables]
        flag = "" if len({p[2:] for p in picks}) == 1 else "   DIFFERS"
        print(f"    {row[0]:<20} {row[1]:<19} " + " | ".join(f"{p[2]!s} ({p[3]!s})" for p in picks) + flag)
    for n in tables:
        if n != ref_name:
            same = sum(a[2:] == b[2:] for a, b in zip(tables[n], tables[ref_name]))
            print(f"  Table 3 rows of {n} equal to {ref_name}'s: {same} / {len(tables[n])}")
    print(f"  (results in {tmp})")


def table_margins(path: str) -> None:
    """Table 3 (our guidelines) of a results file with each pick's margin over the runner-up."""
    rows = report.read_results(path)
    print(f"  Table 3 (ours) from {path}: geometry, objective: pick (margin over the runner-up)")
    for g in report.guidelines(rows):
        m = g["margin"]
        print(f"    {g['geometry']:<20} {g['objective']:<19} {g['distribution']!s:<24} "
              f"{'' if m is None else f'{100 * m:.2f} %'} over {g['runner_up']}; mean rank: "
              f"{g['mean_rank_distribution']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-filament", action="store_true")
    ap.add_argument("--skip-study", action="store_true")
    ap.add_argument("--filament-all", action="store_true",
                    help="also the implicit path at the explicit step, 1e-4 and 2e-3 s")
    ap.add_argument("--keep", default=None, metavar="DIR", help="write the study CSVs here")
    ap.add_argument("--stride", type=int, default=1,
                    help="compare old and new on every N-th point of the study only (default 1: all 144)")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the converged explicit reference (6x the old path's cost); compare new with old")
    ap.add_argument("--table", default=None, metavar="CSV",
                    help="print Table 3 with each pick's margin from this results file")
    args = ap.parse_args(argv)
    load = os.getloadavg()
    print(f"prb_swim linear-drag benchmark: mujoco {mujoco.__version__}, {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} at start")
    if not args.skip_filament:
        filament(args.filament_all)
    if not args.skip_study:
        study(args.workers, args.keep, args.stride, not args.no_reference)
    if args.table:
        table_margins(args.table)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
