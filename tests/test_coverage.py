"""Coverage of the deflection fit's 95 % intervals under realistic tracking (slow; CI's slow step).

40 synthetic released strips that are not the shipped one (models/deflection_strip.toml at 5 links;
k drawn log-uniformly in 0.8 N m/rad * e^[-0.5, 0.5], c in 9e-5 N m s/rad * e^[-0.5, 0.5], initial
deflection 10-20 mm, a random tracker frame), sampled at 240 fps from a synthesis with half the fit's
time step (so neither step divides the frame interval), the release anywhere within the first frame,
with an AR(1) tracking error of 0.1 px per coordinate (0.25 mm per px, correlation 0.7 from frame to
frame), 3 % of the frames dropped at random and a further 30 % of those where the tip moves fastest
(a tracker loses a blurred marker). The truths of k and c must lie inside the reported 95 % intervals
in at least 90 % of the cases. ``python -m pytest -q -m slow tests/test_coverage.py -s`` prints the
figure (docs/fitting.md quotes it).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from prb_swim.core.pool import Pool
from prb_swim.fitting.deflection import fit_deflection, synthesize
from prb_swim.fitting.traces import Trace, deflection_signal

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
SPEC = os.path.join(ROOT, "models", "deflection_strip.toml")
OVERRIDES = ["rod.links=5"]
CASES = 40
RATE = 240.0                 # fps
PIXEL = 0.25e-3              # m per pixel (a 640 px view of 160 mm)
TRACK_PX = 0.1               # tracking error [px] per coordinate
TRACK_RHO = 0.7              # its correlation from one frame to the next


def _case(i: int):
    rng = np.random.default_rng(7000 + i)
    k = 0.8 * math.exp(rng.uniform(-0.5, 0.5))
    c = 0.9e-4 * math.exp(rng.uniform(-0.5, 0.5))
    u0 = rng.uniform(0.010, 0.020)
    t_rel = rng.uniform(0.0, 1.0 / RATE)
    tr = synthesize(SPEC, k, c, u0, duration=1.2, rate=RATE, overrides=OVERRIDES, angle_deg=rng.uniform(-30, 30),
                    offset=(0.2, 0.1), release_time=t_rel)
    s = TRACK_PX * PIXEL
    err = np.zeros_like(tr.pos)
    err[0] = rng.normal(0.0, s, 2)
    for j in range(1, len(err)):
        err[j] = TRACK_RHO * err[j - 1] + math.sqrt(1.0 - TRACK_RHO ** 2) * rng.normal(0.0, s, 2)
    pos = tr.pos + err
    keep = rng.uniform(size=len(pos)) > 0.03
    speed = np.abs(np.gradient(pos[:, 1], tr.t))
    fast = speed > 0.8 * np.max(speed[: len(speed) // 4])
    keep &= ~(fast & (rng.uniform(size=len(pos)) < 0.3))
    keep[0] = True
    return Trace(path=f"<coverage case {i}>", t=tr.t[keep], pos=pos[keep], columns=["t", "x", "y"]), k, c


def _run_case(i: int) -> tuple:
    """(k covered, c covered, fraction of frames dropped, residual AR(1) coefficient) of case ``i``."""
    trace, k, c = _case(i)
    res = fit_deflection(deflection_signal(trace), SPEC, overrides=OVERRIDES)
    assert res.success
    hits = []
    for name, truth in (("stiffness", k), ("damping", c)):
        lo, hi = res.ci95[name]
        p = next(q for q in res.params if q.name == name)
        assert p.lower <= lo <= hi <= p.upper            # inside the bounds, never None here
        hits.append(lo <= truth <= hi)
    return hits[0], hits[1], 1.0 - len(trace) / (1.2 * RATE + 1), res.interval_info["ar1_coefficient"]


@pytest.mark.slow
def test_deflection_intervals_cover_the_truth_under_correlated_tracking_error(record_property):
    with Pool(workers=2) as pool:                   # the cases are independent: two processes
        rows = pool.map(_run_case, range(CASES))
    cov_k = sum(r[0] for r in rows) / CASES
    cov_c = sum(r[1] for r in rows) / CASES
    figure = (f"coverage of the 95 % intervals over {CASES} cases: k {cov_k:.1%}, c {cov_c:.1%} "
              f"(frames dropped {np.mean([r[2] for r in rows]):.1%} on average; residual AR(1) coefficient "
              f"{np.median([r[3] for r in rows]):.2f} median)")
    print("\n" + figure)
    record_property("coverage", figure)
    assert cov_k >= 0.9 and cov_c >= 0.9, figure
