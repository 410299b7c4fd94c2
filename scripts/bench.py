#!/usr/bin/env python
"""Benchmark the fluid force paths on a flapping flexible strip (not a test).

For each chain length (``--links``) it steps the same model, a 0.4 m x 40 mm x 0.254 mm fiberglass
strip (E 2e10 Pa, rho 1235 kg/m^3) flapped at its base by a position servo in water at a 1e-4 s
timestep, through four force paths:

    none              no fluid at all (the floor: MuJoCo's own cost of the chain)
    native-inertia    MuJoCo's fluid model, inertia-box shape (option density/viscosity)
    native-ellipsoid  MuJoCo's fluid model, ellipsoid shape (fluidshape="ellipsoid" on every geom)
    callback          our numba kernel through mjcb_passive (quadratic drag + added mass)

and prints, per path, the wall time per simulated second and microseconds per step (the median
over ``--repeats`` timed runs of ``--seconds`` simulated seconds each, time.perf_counter), then the
ratios callback / native-ellipsoid and callback / none. Two loops are timed: ``step`` is the bare
``d.ctrl = target; mj_step`` loop (what the force path costs), ``simulate`` is
:func:`prb_swim.engine.simulate.simulate` end to end (divergence checks and sampling at 1 kHz included).

Everything runs on one core: the process is pinned to one CPU and the thread pools of NumPy and
numba are limited to one thread before they are imported. Every path is warmed up first (numba JIT
or cache load, first-touch allocations) and not timed.

    python scripts/bench.py [--links 10 20] [--seconds 0.5] [--repeats 5] [--no-simulate] [--breakdown]

``--breakdown`` adds, per chain, the step-loop cost with one piece of the callback path added at a
time (MuJoCo's gravcomp for buoyancy, an empty Python callback, the kernel through numba's
dispatcher, the packed hot path, and the shipped path where the kernel carries gravcomp) and isolated call timings.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from prb_swim.engine import hydro  # noqa: E402
from prb_swim.engine.build import build  # noqa: E402
from prb_swim.engine.simulate import simulate  # noqa: E402

TIMESTEP = 1e-4
PATHS = ("none", "native-inertia", "native-ellipsoid", "callback")
FLUIDS = {
    "none": {"model": "none"},
    "native-inertia": {"model": "mujoco", "density": 1000.0, "viscosity": 0.0009, "added_mass": False,
                       "shape": "inertia"},
    "native-ellipsoid": {"model": "mujoco", "density": 1000.0, "viscosity": 0.0009, "added_mass": False,
                         "shape": "ellipsoid"},
    "callback": {"model": "drag", "density": 1000.0, "cd": 1.1, "added_mass": True},
}


def strip_spec(links: int, fluid: dict) -> dict:
    return {
        "name": f"bench_strip_{links}",
        "rod": {"length": 0.4, "links": links,
                "section": {"shape": "rectangle", "width": 0.04, "thickness": 0.000254},
                "material": {"youngs_modulus": 2e10, "density": 1235.0},
                "bending": "planar", "joint_damping": 1e-4},
        "mount": {"type": "hinge", "euler_deg": [90.0, 0.0, 0.0]},   # bending plane horizontal
        "motor": {"control": "position", "kp": 5.0, "kv": 0.02, "amplitude_deg": 30.0, "frequency": 2.0},
        "environment": {"gravity": [0.0, 0.0, -9.81], "fluid": fluid},
        "simulation": {"timestep": TIMESTEP, "integrator": "implicitfast", "duration": 1.0,
                       "sample_rate": 1000.0},
    }


def _step_loop(rm, n_steps: int) -> float:
    """Seconds for n_steps of the bare stepping loop from rest (callback installed if any).

    The callback path steps what simulate() steps: hydro.runtime's copy of the model, whose buoyancy
    and added-mass weight are loads in our kernel instead of MuJoCo's gravcomp.
    """
    rm, forces = hydro.runtime(rm)
    m = rm.model
    d = mujoco.MjData(m)
    targets = rm.spec.motor.target(np.arange(n_steps) * m.opt.timestep)
    step = mujoco.mj_step
    ctrl = d.ctrl
    with hydro.installed(forces):
        mujoco.mj_forward(m, d)
        t0 = time.perf_counter()
        for i in range(n_steps):
            ctrl[0] = targets[i]
            step(m, d)
        t1 = time.perf_counter()
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
        raise RuntimeError("the benchmark model diverged")
    return t1 - t0


def _simulate_loop(rm, seconds: float) -> float:
    t0 = time.perf_counter()
    simulate(rm, seconds)
    return time.perf_counter() - t0


def _median_time(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def _callback_loop(rm, n_steps: int, callback, model=None) -> float:
    """Seconds for n_steps of the bare stepping loop with ``callback`` as mjcb_passive."""
    m = model if model is not None else rm.model
    d = mujoco.MjData(m)
    targets = rm.spec.motor.target(np.arange(n_steps) * m.opt.timestep)
    previous = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(callback)
    step = mujoco.mj_step
    ctrl = d.ctrl
    try:
        mujoco.mj_forward(m, d)
        t0 = time.perf_counter()
        for i in range(n_steps):
            ctrl[0] = targets[i]
            step(m, d)
        return time.perf_counter() - t0
    finally:
        mujoco.set_mjcb_passive(previous)


def breakdown(links: int, n_steps: int, repeats: int) -> None:
    """Where the callback path's time goes (us per step), by removing one piece at a time."""
    import timeit

    floor = build(strip_spec(links, FLUIDS["none"]))
    rm = build(strip_spec(links, FLUIDS["callback"]))
    m = rm.model
    ff = hydro.FluidForces(rm)
    rt, ff_rt = hydro.runtime(rm)   # gravcomp carried by the kernel (what simulate() runs)
    no_gc = rt.model

    def empty(mm, dd):
        pass

    def dispatcher(mm, dd):  # the pre-packing hot path: numba's dispatcher on the 22 bound arrays
        if mm is m:
            if dd is not ff._bound_data:
                ff.apply(dd)
            else:
                hydro.kernel(*ff._bound_args)

    cases = [("floor: no fluid model", floor, None, None),
             ("+ gravcomp (buoyancy, added-mass weight)", rm, None, None),
             ("+ empty Python mjcb_passive", rm, empty, None),
             ("+ kernel via numba dispatcher (22 args)", rm, dispatcher, None),
             ("+ kernel via packed hot path", rm, ff.callback(None), None),
             ("shipped: kernel carries gravcomp (runtime)", rm, ff_rt.callback(None), no_gc)]
    print(f"\n{links} links: per-step cost breakdown of the callback path (step loop, us/step)")
    for name, model, cb, mm in cases:
        _callback_loop(model, min(n_steps, 2000), cb, mm)
        t = _median_time(lambda: _callback_loop(model, n_steps, cb, mm), repeats)
        print(f"  {name:<44}{t / n_steps * 1e6:>8.1f}")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ff.apply(d)
    ff.apply(d)
    cb = ff.callback(None)
    n = 20000
    per = {"numba dispatcher call, 22 bound arrays": lambda: hydro.kernel(*ff._bound_args),
           "packed call (hydro.kernel_packed)": lambda: hydro.kernel_packed(ff._packed),
           "shipped callback body (Python side)": lambda: cb(m, d)}
    print("  isolated calls outside mj_step (us/call, best of 5):")
    for name, fn in per.items():
        fn()
        print(f"    {name:<42}{min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6:>8.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--links", type=int, nargs="+", default=[10, 20], help="chain lengths (default 10 20)")
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated seconds per timed run (default 0.5)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per path; the median is reported (default 5)")
    ap.add_argument("--no-simulate", action="store_true", help="skip the simulate() end-to-end timing")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the first allowed one)")
    ap.add_argument("--breakdown", action="store_true",
                    help="also print where the callback path's per-step time goes")
    args = ap.parse_args(argv)
    if args.seconds <= 0 or args.repeats < 1:
        ap.error("--seconds must be positive and --repeats at least 1")

    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        cpu = args.cpu if args.cpu is not None else allowed[0]
        os.sched_setaffinity(0, {cpu})
        where = f"pinned to CPU {cpu}"
    else:  # pragma: no cover
        where = "not pinned (no sched_setaffinity)"
    n_steps = int(round(args.seconds / TIMESTEP))
    print(f"prb_swim fluid-path benchmark: mujoco {mujoco.__version__}, numpy {np.__version__}, "
          f"python {sys.version.split()[0]}, {where}")
    print(f"strip 0.4 m x 40 mm x 0.254 mm, E 2e10 Pa, rho 1235 kg/m^3, flapped 30 deg at 2 Hz in water; "
          f"dt {TIMESTEP:g} s, implicitfast; {args.seconds:g} s simulated per run, median of {args.repeats}")

    for links in args.links:
        models = {p: build(strip_spec(links, FLUIDS[p])) for p in PATHS}
        # Warm-up: numba JIT / cache load, first-touch allocations, CPU frequency ramp.
        for p in PATHS:
            _step_loop(models[p], min(n_steps, 2000))
            if not args.no_simulate:
                _simulate_loop(models[p], min(args.seconds, 0.05))
        step_t = {p: _median_time(lambda p=p: _step_loop(models[p], n_steps), args.repeats) for p in PATHS}
        sim_t = {}
        if not args.no_simulate:
            sim_t = {p: _median_time(lambda p=p: _simulate_loop(models[p], args.seconds), args.repeats)
                     for p in PATHS}
        print(f"\n{links} links (nv = {models['none'].model.nv})")
        hdr = f"  {'path':<17}{'step: s/sim-s':>15}{'us/step':>10}"
        if sim_t:
            hdr += f"{'simulate: s/sim-s':>20}{'us/step':>10}"
        print(hdr)
        for p in PATHS:
            row = f"  {p:<17}{step_t[p] / args.seconds:>15.3f}{step_t[p] / n_steps * 1e6:>10.1f}"
            if sim_t:
                row += f"{sim_t[p] / args.seconds:>20.3f}{sim_t[p] / n_steps * 1e6:>10.1f}"
            print(row)
        cb = step_t["callback"]
        r_ell, r_none = cb / step_t["native-ellipsoid"], cb / step_t["none"]
        print(f"  ratios (step loop): callback/native-ellipsoid = {r_ell:.2f} (goal <= 0.5), "
              f"callback/none = {r_none:.2f} (goal <= 1.5)")
        if sim_t:
            print(f"  ratios (simulate):  callback/native-ellipsoid = "
                  f"{sim_t['callback'] / sim_t['native-ellipsoid']:.2f}, "
                  f"callback/none = {sim_t['callback'] / sim_t['none']:.2f}")
        if args.breakdown:
            breakdown(links, n_steps, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
