#!/usr/bin/env python
"""Benchmark the deflection fit against mujoco.sysid (not a test).

The fit of ``prb-swim fit deflection`` on the shipped synthetic trace (models/data/deflection_trace.csv,
models/deflection_strip.toml: 10 links, no fluid; truth k = 0.80 N m/rad, c = 3.0e-4 N m s/rad):

    default (4 starts)      fit_deflection as the CLI runs it: k, c and the three nuisances (initial
                            deflection, release time, rest offset), 4 starts, correlated-residual intervals
    k, c only (1 start)     fit_deflection restricted to sysid's parameters (u0 = first sample, no
                            release time or offset): the same parameters as mujoco.sysid
    batched 2 threads       the default fit with the batch hook (engine.batch.DeflectionEvaluator, the
                            Jacobian's simulations in one rollout call), 2 MuJoCo threads
    mujoco.sysid            MuJoCo's own identification on the same trace and model (scripts/compare_sysid.py's
                            setup: it cannot fit the initial deflection, release time or rest offset)

Each is run ``--repeats`` times, interleaved (A B C ... A B C ...), so that a machine shared with other
work loads them alike; the table gives the fastest and the median wall time of each, and the ratio
of each to mujoco.sysid's (below 1: faster than sysid). Reported too: simulations, residual
evaluations (nfev), the fitted k and c.

    python scripts/bench_fit.py [--starts 4] [--repeats 5] [--links N] [--truncate F] [--no-sysid]

(mujoco.sysid needs the ``mujoco[sysid]`` extra and runs on the default problem only: 10 links, window to 0.8.)
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from prb_swim.fitting.deflection import fit_deflection  # noqa: E402
from prb_swim.fitting.traces import deflection_signal, read_trace  # noqa: E402

import compare_sysid  # noqa: E402  (scripts/, on the path above; mujoco.sysid itself is imported when used)

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

ROOT = os.path.join(HERE, "..")
SPEC = os.path.join(ROOT, "models", "deflection_strip.toml")
TRACE = os.path.join(ROOT, "models", "data", "deflection_trace.csv")
TRUE = {"stiffness": 0.80, "damping": 3.0e-4}
# scripts/compare_sysid.py lifts the clamp so that sysid's per-column normalisation never divides by
# a zero tip z; the dynamics are the same. Every fitter here gets the same model.
OVERRIDES = ["mount.pos=[0.0, 0.0, 0.05]"]


def default(defl, starts, overrides, truncate):

    t0 = time.perf_counter()
    res = fit_deflection(defl, SPEC, starts=starts, overrides=overrides, truncate=truncate)
    return time.perf_counter() - t0, res, res.extra["simulations"]


def kc_only(defl, starts, overrides, truncate):
    """sysid's parameters: k and c, the initial deflection the first sample's, no release time or offset."""

    t0 = time.perf_counter()
    res = fit_deflection(defl, SPEC, starts=starts, overrides=overrides, truncate=truncate,
                         fit_initial_deflection=False, fit_release_time=False, fit_offset=False)
    return time.perf_counter() - t0, res, res.extra["simulations"]


def batched(defl, starts, overrides, truncate, threads=2, speculative=False):
    """fit_deflection's fit, with the batch hook (the same problem, parameters, starts and options)."""

    t0 = time.perf_counter()
    res = fit_deflection(defl, SPEC, starts=starts, overrides=overrides, truncate=truncate, threads=threads)
    return time.perf_counter() - t0, res, res.extra["simulations"]


def sysid_available():
    try:
        import mujoco.sysid as s

        return hasattr(s, "optimize"), ""
    except ImportError as exc:
        return False, f"mujoco.sysid is not installed (pip install \"mujoco[sysid]\"): {exc}"


def sysid(defl, prob):
    r = compare_sysid.sysid_fit(defl, prob, "mujoco")
    return r["wall"], r, r["sims"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5, help="interleaved runs of each fitter (default 5)")
    ap.add_argument("--links", type=int, default=None,
                    help="links of the strip (default: the spec's 10; more links, costlier simulations)")
    ap.add_argument("--truncate", type=float, default=0.8,
                    help="fit until the amplitude falls to this fraction (smaller: a longer window)")
    ap.add_argument("--no-sysid", action="store_true")
    args = ap.parse_args(argv)
    overrides = OVERRIDES + ([f"rod.links={args.links}"] if args.links else [])
    import mujoco


    defl = deflection_signal(read_trace(TRACE))
    print(f"trace: models/data/deflection_trace.csv (synthetic; truth k = {TRUE['stiffness']}, "
          f"c = {TRUE['damping']}); model models/deflection_strip.toml ({args.links or 10} links), window to "
          f"{args.truncate:g} of the amplitude; {args.starts} starts; mujoco {mujoco.__version__}; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; {args.repeats} interleaved repeats")
    _, ref, _ = default(defl, 1, overrides, args.truncate)      # warm-up (imports, caches), not timed
    runners = [("default (4 starts)" if args.starts == 4 else f"default ({args.starts} starts)",
                lambda: default(defl, args.starts, overrides, args.truncate)),
               ("k, c only (1 start)", lambda: kc_only(defl, 1, overrides, args.truncate)),
               (f"k, c only ({args.starts} starts)", lambda: kc_only(defl, args.starts, overrides, args.truncate)),
               ("default, batched 2 thr.", lambda: batched(defl, args.starts, overrides, args.truncate))]
    use_sysid = not args.no_sysid and args.links is None and args.truncate == 0.8
    if use_sysid:
        ok, why = sysid_available()
        if ok:
            sysid(defl, ref.problem)        # warm-up
            runners.append(("mujoco.sysid (mujoco)", lambda: sysid(defl, ref.problem)))
        else:
            print(why)
    walls = {name: [] for name, _ in runners}
    last = {}
    for _ in range(args.repeats):
        for name, run in runners:
            w, res, sims = run()
            walls[name].append(w)
            last[name] = (res, sims)
    sys_best = min(walls["mujoco.sysid (mujoco)"]) if "mujoco.sysid (mujoco)" in walls else None
    print()
    print(f"{'fit':<26} {'best [s]':>8} {'median':>7} {'/ sysid':>8} {'sims':>5} {'nfev':>5} {'k [N m/rad]':>12} "
          f"{'c [N m s/rad]':>13}  k 95% interval")
    for name, _ in runners:
        res, sims = last[name]
        best, med = min(walls[name]), float(np.median(walls[name]))
        ratio = f"{best / sys_best:>7.2f}x" if sys_best else f"{'-':>8}"
        if isinstance(res, dict):
            k, c, nfev, ci = res["k"], res["c"], res["nfev"], res["ci_k"]
        else:
            k, c, nfev, ci = res.values["stiffness"], res.values["damping"], res.nfev, res.ci95["stiffness"]
        cis = "-" if ci is None else f"[{ci[0]:.5g}, {ci[1]:.5g}]"
        print(f"{name:<26} {best:>8.3f} {med:>7.3f} {ratio} {sims:>5d} {nfev:>5d} {k:>12.6g} {c:>13.6g}  {cis}")
    print("  best = fastest of the repeats; / sysid = best / mujoco.sysid's best (< 1: faster than sysid)")
    print("  sims: simulations of the strip (cache misses on (k, c, u0); sysid: models built and rolled out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
