#!/usr/bin/env python
"""Benchmark batched Jacobians on the deflection fit (not a test).

The fit of ``prb-swim fit deflection`` on the shipped synthetic trace (models/data/deflection_trace.csv,
models/deflection_strip.toml: 10 links, no fluid; truth k = 0.80 N m/rad, c = 3.0e-4 N m s/rad),
4 starts, the same options as :func:`prb_swim.fitting.deflection.fit_deflection`, run four ways:

    serial        fit_deflection itself: SciPy's finite differences, one simulation at a time
    batched       fitting.fit(..., evaluate_many=batch.DeflectionEvaluator(prob)): the Jacobian's
                  simulations (k, c and u0 columns; release time and offset need none) in one
                  mujoco.rollout call, one thread
    batched-2     the same on 2 MuJoCo threads (the rollout releases the GIL)
    speculative-2 each residual evaluated together with its Jacobian's points, 2 threads

and, when ``mujoco.sysid`` is installed (the ``mujoco[sysid]`` extra), MuJoCo's own identification on
the same trace and model (scripts/compare_sysid.py's setup: it cannot fit the initial deflection,
release time or rest offset, so it is given the first sample's deflection).

Reported: wall time [s], simulations of the strip, residual evaluations (nfev), the fitted k and c
and their difference from the serial fit, and the speed-up over the serial fit.

    python scripts/bench_fit.py [--starts 4] [--links N] [--truncate F] [--no-sysid]

(mujoco.sysid runs on the default problem only: 10 links, window to 0.8.)
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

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


def serial(defl, starts, overrides, truncate):
    from prb_swim.fitting.deflection import fit_deflection

    t0 = time.perf_counter()
    res = fit_deflection(defl, SPEC, starts=starts, overrides=overrides, truncate=truncate)
    return time.perf_counter() - t0, res, res.extra["simulations"]


def batched(defl, starts, threads, overrides, truncate, speculative=False):
    """fit_deflection's fit, with the batch hook (the same problem, parameters, starts and options)."""
    from prb_swim.fitting import deflection as dfl
    from prb_swim.engine.batch import DeflectionEvaluator
    from prb_swim.core.errors import SimulationDiverged
    from prb_swim.fitting.fitter import fit

    t0 = time.perf_counter()
    model = dfl.StripModel(SPEC, overrides)
    prob = dfl.DeflectionProblem(model, defl, truncate=truncate)
    params = prob.parameters()
    k_spec, c_spec = dfl.spec_values(model)
    extra = []
    pk, pc = params[0], params[1]
    if pk.lower <= k_spec <= pk.upper and pc.lower <= c_spec <= pc.upper and c_spec > 0:
        extra.append({"stiffness": k_spec, "damping": c_spec})
    ev = DeflectionEvaluator(prob, threads=threads)
    res = fit(prob.residual, params, starts=max(1, starts), seed=0, start_points=extra[:max(0, starts - 1)],
              skip_errors=(SimulationDiverged,), diff_step=1e-7, ftol=1e-9, xtol=1e-9, gtol=1e-10, refine=2,
              evaluate_many=ev, speculative=speculative)
    return time.perf_counter() - t0, res, model.simulations


def sysid(defl, ref_res):
    try:
        import mujoco.sysid  # noqa: F401
    except ImportError:
        return None, "mujoco.sysid is not installed (pip install \"mujoco[sysid]\")"
    import compare_sysid

    try:
        r = compare_sysid.sysid_fit(defl, ref_res.problem, "mujoco")
    except Exception as exc:  # report, do not hide
        return None, f"mujoco.sysid failed: {type(exc).__name__}: {exc}"
    return r, r["note"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--links", type=int, default=None,
                    help="links of the strip (default: the spec's 10; more links, costlier simulations)")
    ap.add_argument("--truncate", type=float, default=0.8,
                    help="fit until the amplitude falls to this fraction (smaller: a longer window)")
    ap.add_argument("--no-sysid", action="store_true")
    args = ap.parse_args(argv)
    overrides = OVERRIDES + ([f"rod.links={args.links}"] if args.links else [])
    import mujoco

    from prb_swim.fitting.traces import deflection_signal, read_trace

    defl = deflection_signal(read_trace(TRACE))
    print(f"trace: models/data/deflection_trace.csv (synthetic; truth k = {TRUE['stiffness']}, "
          f"c = {TRUE['damping']}); model models/deflection_strip.toml ({args.links or 10} links), window to "
          f"{args.truncate:g} of the amplitude; {args.starts} starts; mujoco {mujoco.__version__}; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    batched(defl, 1, 1, overrides, args.truncate)         # warm-up (imports, caches), not timed
    rows = []
    w, ref, sims = serial(defl, args.starts, overrides, args.truncate)
    rows.append(("serial (fit_deflection)", w, ref, sims))
    for name, threads, spec in (("batched, 1 thread", 1, False), ("batched, 2 threads", 2, False),
                                ("speculative, 2 threads", 2, True)):
        w, res, sims = batched(defl, args.starts, threads, overrides, args.truncate, spec)
        rows.append((name, w, res, sims))
    k0, c0 = ref.values["stiffness"], ref.values["damping"]
    print()
    print(f"{'fit':<26} {'wall [s]':>8} {'speed-up':>8} {'sims':>5} {'nfev':>5} {'k [N m/rad]':>12} "
          f"{'c [N m s/rad]':>13} {'|dk|/k, |dc|/c vs serial':>26}")
    for name, w, res, sims in rows:
        k, c = res.values["stiffness"], res.values["damping"]
        d = f"{abs(k - k0) / k0:.1e}, {abs(c - c0) / c0:.1e}"
        print(f"{name:<26} {w:>8.2f} {rows[0][1] / w:>7.2f}x {sims:>5d} {res.nfev:>5d} {k:>12.6g} {c:>13.6g} {d:>26}")
    if not args.no_sysid and args.links is None and args.truncate == 0.8:
        r, note = sysid(defl, ref)
        if r is None:
            print(f"mujoco.sysid: {note}")
        else:
            k, c = r["k"], r["c"]
            print(f"{'mujoco.sysid (mujoco)':<26} {r['wall']:>8.2f} {rows[0][1] / r['wall']:>7.2f}x {r['sims']:>5d} "
                  f"{r['nfev']:>5d} {k:>12.6g} {c:>13.6g} {'(' + note + ')':>26}")
    print("  sims: simulations of the strip (cache misses on (k, c, u0); sysid: models built and rolled out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
