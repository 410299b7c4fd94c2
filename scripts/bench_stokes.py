#!/usr/bin/env python
"""Benchmark the linear-drag paths, old against new, in one run (not a test).

1. The Wiggins-Goldstein filament (tests/test_wiggins_goldstein.py: L = 1 m, EI = 1 N m^2, 1 Hz,
   20 links, Sp = 2 and 4): thrust error against its linear theory and wall time, on the explicit
   path at half its stable step (the engine's estimate) and on the implicit path at dt = 1e-3 s.
2. The 144-point microswimmer study (models/microswimmer_study.toml) on ``--workers`` processes:
   "old" is today's path (``simulation.timestep = 1e-5``, ``fluid.implicit = false``, no
   extrapolation: the study file as shipped), "new" the implicit drag at 2e-4 s with Richardson
   extrapolation over 2e-4 / 4e-4 s. Printed: both wall times and their ratio, the largest relative deviation of vx
   and fx between them (and the point where it occurs), and Table 3 (our guidelines) of both.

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
OLD = {"simulation.timestep": 1e-5, "fluid.implicit": False, "simulation.extrapolate": False}
#: the implicit path at 20x the step with Richardson extrapolation over dt and 2 dt (4e-4 s is the
#: longest step the 500 Hz compensator accepts)
NEW = {"simulation.timestep": 2e-4, "fluid.implicit": True, "simulation.extrapolate": True}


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


def study(workers: int, keep: str | None, stride: int = 1) -> None:
    base = load_sweep(STUDY)
    if stride > 1:   # every stride-th point (stride 11: 14 points, every distribution, geometry, frequency)
        base = dataclasses.replace(base, design="points", points=tuple(design_points(base)[::stride]))
        print(f"  the study's every {stride}th point: {len(base.points)} points")
    old = dataclasses.replace(base, fixed={**base.fixed, **OLD})
    base = dataclasses.replace(base, fixed={**base.fixed, **NEW})
    tmp = keep or tempfile.mkdtemp(prefix="bench_stokes_")
    os.makedirs(tmp, exist_ok=True)
    times, rows = {}, {}
    for name, sw in (("new", base), ("old", old)):
        out = os.path.join(tmp, f"{name}.csv")
        if os.path.exists(out):
            os.remove(out)
        t0 = time.perf_counter()
        run_sweep(sw, out, workers=workers)
        times[name] = time.perf_counter() - t0
        rows[name] = report.read_results(out)
        failed = len(report.failed_points(rows[name]))
        print(f"  {name}: {len(rows[name])} points, {failed} failed, wall {times[name]:.1f} s on {workers} "
              f"workers", flush=True)
    print(f"  speed-up old / new: {times['old'] / times['new']:.1f}x")
    worst = {}
    for a, b in zip(rows["old"], rows["new"]):
        for k in ("vx", "fx", "efficiency", "cot_m"):
            va, vb = a.get(k), b.get(k)
            if va is None or vb is None or not (np.isfinite(va) and np.isfinite(vb)):
                continue
            dev = abs(vb - va) / max(abs(va), 1e-300)
            if dev > worst.get(k, (0.0, None))[0]:
                worst[k] = (dev, f"{a['swimmer.geometry']} {a['swimmer.frequency']:g} Hz {a['swimmer.distribution']}")
    for k, (dev, where) in worst.items():
        print(f"  max |new - old| / |old| of {k}: {100 * dev:.3f} % ({where})")
    if stride > 1:
        print(f"  (results in {tmp})")
        return
    g_old, g_new = report.guidelines(rows["old"]), report.guidelines(rows["new"])
    same = 0
    print("  Table 3 (ours): geometry, objective: old pick | new pick")
    for a, b in zip(g_old, g_new):
        ok = (a["distribution"], a["mean_rank_distribution"]) == (b["distribution"], b["mean_rank_distribution"])
        same += ok
        print(f"    {a['geometry']:<20} {a['objective']:<19} {a['distribution']!s:<24} "
              f"(mean rank {a['mean_rank_distribution']!s}) | {b['distribution']!s:<24} "
              f"(mean rank {b['mean_rank_distribution']!s}){'' if ok else '   DIFFERS'}")
    print(f"  Table 3 rows unchanged: {same} / {len(g_old)}  (results in {tmp})")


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
    ap.add_argument("--table", default=None, metavar="CSV",
                    help="print Table 3 with each pick's margin from this results file")
    args = ap.parse_args(argv)
    load = os.getloadavg()
    print(f"prb_swim linear-drag benchmark: mujoco {mujoco.__version__}, {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} at start")
    if not args.skip_filament:
        filament(args.filament_all)
    if not args.skip_study:
        study(args.workers, args.keep, args.stride)
    if args.table:
        table_margins(args.table)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
