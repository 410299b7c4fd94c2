#!/usr/bin/env python
"""Benchmark the fixed costs of a sweep: start-up (imports) and the microswimmer's per-run set-up (not a test).

1. ``imports``: ``python -X importtime -c STATEMENT`` in a fresh interpreter, three runs each, the
   median of the top-level import totals [s], for what a spawned sweep worker runs first (the
   ``prb-swim`` script's ``prb_swim.cli.main``, then its task's ``prb_swim.scale.executors``) and for
   ``prb_swim.scale.evaluators`` and the swimmer module. With ``PYTHONDONTWRITEBYTECODE=1`` in the
   environment every package module is compiled from source in every process (~0.3 s of it).
2. ``setup``: the microswimmer's ``run_point`` time outside its compiled loop (``native._sampled_loop``)
   [ms a run], warm: one point of each tail shape first, then 24 points (4 shapes x 2 frequencies x 3
   stiffness distributions, 48 runs), and the time a point spends outside the loop [ms].
3. ``first``: in a fresh interpreter, the worker's imports, then its first and second points [s]
   (the first one loads numba's compiled functions and designs the compensator).

    python scripts/bench_startup.py [--only imports setup first] [--root DIR]

``--root`` runs another checkout's package (e.g. main's) with the same script, for a before/after
in one session.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time

STATEMENTS = ("import prb_swim.cli.main; import prb_swim.scale.executors",
              "import prb_swim.scale.evaluators",
              "from prb_swim.systems.microswimmer import swimmer")

SETUP = r'''
import time
from prb_swim.engine import native
from prb_swim.systems.microswimmer import swimmer as S
loop = [0.0]; rp = [0.0, 0]
o_loop, o_rp = native._sampled_loop, S.run_point
def t_loop(*a, **k):
    t = time.perf_counter(); r = o_loop(*a, **k); loop[0] += time.perf_counter() - t; return r
def t_rp(*a, **k):
    t = time.perf_counter(); r = o_rp(*a, **k); rp[0] += time.perf_counter() - t; rp[1] += 1; return r
native._sampled_loop, S.run_point = t_loop, t_rp
base = "models/microswimmer.toml"
G = ("cylindrical", "conical", "conical_with_sphere", "flat")
for g in G:
    S.evaluate_point(base, {"swimmer.geometry": g, "swimmer.frequency": 50.0, "swimmer.distribution": "ascending linear"})
loop[0] = 0.0; rp[:] = [0.0, 0]
vals = [{"swimmer.geometry": g, "swimmer.frequency": f, "swimmer.distribution": d}
        for g in G for f in (30.0, 90.0) for d in ("uniform", "beam", "exponential a=2")]
t0 = time.perf_counter()
for v in vals:
    S.evaluate_point(base, v)
tot = time.perf_counter() - t0
print(f"{rp[1]} runs: set-up outside the compiled loop {1e3 * (rp[0] - loop[0]) / rp[1]:.2f} ms a run "
      f"(loop {1e3 * loop[0] / rp[1]:.2f} ms a run); a point outside the loop {1e3 * (tot - loop[0]) / len(vals):.2f} ms")
'''

FIRST = r'''
import time
t0 = time.perf_counter()
import prb_swim.cli.main  # noqa: F401  (what a spawned worker re-runs first)
from prb_swim.scale.evaluators import run_point
t1 = time.perf_counter()
v = {"swimmer.geometry": "conical", "swimmer.frequency": 90.0, "swimmer.distribution": "beam"}
run_point("microswimmer", "models/microswimmer.toml", v)
t2 = time.perf_counter()
run_point("microswimmer", "models/microswimmer.toml", {**v, "swimmer.distribution": "uniform"})
t3 = time.perf_counter()
print(f"imports {t1 - t0:.3f} s, first point {t2 - t1:.3f} s, second point {t3 - t2:.3f} s")
'''


def _env(root: str) -> dict:
    return dict(os.environ, PYTHONPATH=root, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))


def import_total(root: str, statement: str) -> float:
    """Seconds: the sum of the top-level cumulative times ``-X importtime`` reports."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", statement], env=_env(root), cwd=root,
                       capture_output=True, text=True, check=True)
    tot = 0
    for line in r.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S.*)$", line)
        if m:
            tot += int(m.group(1))
    return tot / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", default=["imports", "setup", "first"], choices=["imports", "setup", "first"])
    ap.add_argument("--root", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                    help="the checkout whose package is measured (default: this one)")
    args = ap.parse_args()
    root = os.path.abspath(args.root)
    print(f"{root}; load {os.getloadavg()[0]:.2f}; PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '')}")
    if "imports" in args.only:
        for st in STATEMENTS:
            runs = [import_total(root, st) for _ in range(3)]
            print(f"  {st}: median {statistics.median(runs):.3f} s (runs {' '.join(f'{x:.3f}' for x in runs)})")
    for name, code in (("setup", SETUP), ("first", FIRST)):
        if name in args.only:
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", code], env=_env(root), cwd=root, capture_output=True,
                               text=True, check=True)
            print(f"  {name}: {r.stdout.strip()}  [{time.perf_counter() - t:.1f} s]")
    print(f"load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
