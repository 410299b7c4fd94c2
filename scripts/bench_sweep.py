#!/usr/bin/env python
"""Benchmark the sweep executors on one system (not a test).

The sweep: ``--designs`` (64) points of a Latin hypercube over the demo strip
(models/flapping_strip.toml: a 0.17 m x 40 mm x 0.254 mm fiberglass strip flapped by a position
servo in water, quadratic drag, added mass and buoyancy through the callback, dt = 1e-4 s,
``--links`` links) with axes that change values only: the servo's frequency (2-4 Hz) and amplitude
(10-30 deg), the joint damping (1e-4..1e-3 N m s/rad, log) and the drag coefficient (0.9-1.5); each
point simulates ``--duration`` (1 s) and reduces the second half to the rod evaluator's metrics.

Executors (each writes its own results CSV through prb_swim.scale.run_sweep):

    serial      executor "process", 1 worker: every point in this process
    process-2   executor "process", a pool of 2 spawned processes
    batch       executor "batch", 1 process: all designs stepped together (mujoco.batch, chunk 1)
    batch-2     executor "batch", 2 processes, half the designs each
    dask-2      executor "dask", a LocalCluster of 2 worker processes (one thread each) started by the sweep
    dask-2-warm executor "dask" on a LocalCluster of 2 workers already running (--scheduler ADDRESS)
    batch-threads  executor "batch", 1 process, MuJoCo stepping the batch on 2 threads (threads=2)

Reported per executor: wall time [s] (start to finished file: pool and cluster start-up included),
throughput (simulated seconds per wall second), and the largest relative difference of any metric
from the serial run. Ratios: process-2 / serial (goal >= 1.6), batch / serial (one core; goal
>= 1.5), dask against process-2 and against the points' own time (the overhead of dask; goal
<= 5 %).

    python scripts/bench_sweep.py [--designs 64] [--duration 1.0] [--links 10] [--only serial batch ...]
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from prb_swim import scale as sw  # noqa: E402
from prb_swim.engine import batch, hydro  # noqa: E402
from prb_swim.engine.build import build  # noqa: E402
from prb_swim.engine.simulate import simulate  # noqa: E402
from prb_swim.engine.spec import load_spec, overrides_for  # noqa: E402
from prb_swim.scale.designs import design_points  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
BASE = os.path.join(ROOT, "models", "flapping_strip.toml")
RUNS = ("serial", "process-2", "batch", "batch-2", "dask-2", "dask-2-warm", "batch-threads")
METRICS = ("thrust", "power", "tip_amplitude")


def make_sweep(designs: int, duration: float, links: int) -> sw.Sweep:
    return sw.parse_sweep({"sweep": {
        "name": "bench", "system": "rod", "base": BASE, "metrics": list(METRICS), "design": "lhs",
        "samples": designs, "seed": 0,
        "axes": {"motor.frequency": {"low": 2.0, "high": 4.0},
                 "motor.amplitude_deg": {"low": 10.0, "high": 30.0},
                 "rod.joint_damping": {"low": 1e-4, "high": 1e-3, "log": True},
                 "environment.fluid.cd": {"low": 0.9, "high": 1.5}},
        "fixed": {"rod.links": links, "simulation.duration": duration, "simulation.sample_rate": 200.0}}})


def run(name: str, sweep: sw.Sweep, tmp: str):
    out = os.path.join(tmp, f"{name}.csv")
    if name == "dask-2-warm":
        import logging

        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, silence_logs=logging.ERROR,
                          scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"}) as cluster:
            t0 = time.perf_counter()
            rows = sw.run_sweep(sweep, out, executor="dask", scheduler=cluster.scheduler_address,
                                allow_code=True)   # our own local cluster
            return time.perf_counter() - t0, rows
    kw = {"serial": dict(executor="process", workers=1), "process-2": dict(executor="process", workers=2),
          "batch": dict(executor="batch", workers=1), "batch-2": dict(executor="batch", workers=2),
          "dask-2": dict(executor="dask", workers=2)}[name]
    t0 = time.perf_counter()
    rows = sw.run_sweep(sweep, out, **kw)
    return time.perf_counter() - t0, rows


def run_threads(sweep: sw.Sweep, tmp: str):
    t0 = time.perf_counter()
    rows = sw.run_sweep(sweep, os.path.join(tmp, "batch-threads.csv"), executor="batch", threads=2)
    return time.perf_counter() - t0, rows


def worst_difference(rows, ref) -> float:
    d = 0.0
    for a, b in zip(ref, rows):
        for m in METRICS:
            if a.get(m) is None or b.get(m) is None:
                continue
            d = max(d, abs(b[m] - a[m]) / max(abs(a[m]), 1e-300))
    return d


def per_step(designs: int = 16, duration: float = 0.2, links: int = 10) -> None:
    """Microseconds per design-step: simulate() one design at a time, simulate_batch() all at once, a
    bare mj_step loop with the callback installed and one without it (two repeats)."""
    sweep = make_sweep(designs, duration, links)
    rms = [build(load_spec(BASE, overrides_for({**sweep.fixed, **p}))) for p in design_points(sweep)]
    n = int(round(duration / rms[0].model.opt.timestep))
    simulate(rms[0], 0.01)
    batch.simulate_batch(rms[:2], duration=0.01)

    def bare(with_callback: bool) -> None:
        for r in rms:
            rt, ff = hydro.runtime(r) if with_callback else (r, None)
            m = rt.model
            d = mujoco.MjData(m)
            with hydro.installed(ff):
                for _ in range(n):
                    d.ctrl[0] = 0.1
                    mujoco.mj_step(m, d)

    for _ in range(2):
        t = {}
        for name, fn in (("simulate()", lambda: [simulate(r) for r in rms]),
                         ("simulate_batch", lambda: batch.simulate_batch(rms)),
                         ("mj_step + callback", lambda: bare(True)), ("mj_step, no fluid", lambda: bare(False))):
            t0 = time.perf_counter()
            fn()
            t[name] = (time.perf_counter() - t0) / (n * len(rms)) * 1e6
        print("per design-step [us]: " + ", ".join(f"{k} {v:.1f}" for k, v in t.items())
              + f"; serial / batched {t['simulate()'] / t['simulate_batch']:.2f}x", flush=True)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            names = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")]
        cpu = f"{names[0]} x {len(names)}" if names else cpu
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    return (f"{cpu}; {os.cpu_count()} logical CPUs; load average {load[0]:.2f}; Python "
            f"{platform.python_version()}, mujoco {mujoco.__version__}, numpy {np.__version__}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds per design")
    ap.add_argument("--links", type=int, default=10)
    ap.add_argument("--only", nargs="+", choices=RUNS, default=list(RUNS))
    ap.add_argument("--per-step", action="store_true",
                    help="only the per design-step costs of the serial and batched paths (16 designs, 0.2 s)")
    args = ap.parse_args(argv)
    if args.per_step:
        print(f"machine: {machine()}")
        per_step()
        return 0
    sweep = make_sweep(args.designs, args.duration, args.links)
    print(f"machine: {machine()}")
    print(f"sweep: {args.designs} designs (lhs over frequency, amplitude, damping, cd) of the flapping strip, "
          f"{args.links} links, dt 1e-4 s, {args.duration:g} s each = {args.designs * args.duration:g} simulated s")
    # warm the numba caches (kernel and batched kernel) outside the timings
    results = {}
    with tempfile.TemporaryDirectory(prefix="prb-bench-sweep-") as tmp:
        # (in the run's own directory: a results file left by an older run would be resumed or refused)
        sw.run_sweep(make_sweep(2, 0.01, args.links), os.path.join(tmp, "warm.csv"), executor="batch")
        for name in RUNS:
            if name not in args.only:
                continue
            wall, rows = run_threads(sweep, tmp) if name == "batch-threads" else run(name, sweep, tmp)
            failed = sum(bool(r["error"]) for r in rows)
            results[name] = (wall, rows)
            print(f"  {name:<14} wall {wall:8.2f} s   throughput {args.designs * args.duration / wall:7.2f} "
                  f"sim s / wall s   failed {failed}", flush=True)
    ref = results.get("serial", (None, None))[1]
    print()
    print(f"{'executor':<14} {'wall [s]':>9} {'sim s/wall s':>13} {'vs serial':>10} {'busy':>6} {'max rel diff':>13}")
    for name, (wall, rows) in results.items():
        speed = args.designs * args.duration / wall
        vs = f"{results['serial'][0] / wall:.2f}x" if "serial" in results else "-"
        diff = f"{worst_difference(rows, ref):.1e}" if ref is not None else "-"
        nproc = 2 if name.endswith(("-2", "-2-warm")) else 1
        busy = sum(r.get("wall_time", 0.0) for r in rows) / (nproc * wall)
        print(f"{name:<14} {wall:>9.2f} {speed:>13.2f} {vs:>10} {busy:>5.0%} {diff:>13}")
    print("  busy: the points' own wall times (measured where they ran) / (processes x wall time): what the "
          "executor did not lose to start-up, scheduling and idle workers")
    print()
    w = {k: v[0] for k, v in results.items()}
    if "serial" in w and "process-2" in w:
        print(f"process pool, 2 workers / serial: {w['serial'] / w['process-2']:.2f}x (goal >= 1.6)")
    if "serial" in w and "batch" in w:
        print(f"batched / serial, one core:       {w['serial'] / w['batch']:.2f}x (goal >= 1.5)")
    if "process-2" in w and "dask-2" in w:
        print(f"dask, 2 workers, vs process pool: {100 * (w['dask-2'] / w['process-2'] - 1):+.1f} % wall time, "
              "cluster start-up included")
    if "process-2" in w and "dask-2-warm" in w:
        print(f"dask on a running cluster vs the process pool (its start-up included): "
              f"{100 * (w['dask-2-warm'] / w['process-2'] - 1):+.1f} % wall time (goal <= 5 % overhead)")
    if "dask-2-warm" in results:
        wall, rows = results["dask-2-warm"]
        busy = sum(r["wall_time"] for r in rows) / 2
        print(f"dask on a running cluster, overhead over the points' own time: {100 * (wall / busy - 1):+.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
