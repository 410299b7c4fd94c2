"""Write models/data/spine_speeds.csv: synthetic 'measured' mean speeds for `prb-swim fit gantry`.

NOT measurements: the shipped spine model (paper setting) simulated at each constraint length with a
known gantry friction (frictionloss 0.06 N on each slide, unlike the spec's 0.0907 N, so the fit has
to move), times (1 + 0.05 N(0, 1)) per run, numpy seed 3; four runs per length as in 003 Fig. 5b.

    python scripts/make_spine_speeds.py [OUT.csv]
"""
import os
import sys

from prb_swim.core.io import atomic_write_text
from prb_swim.systems import spine

TRUE_FRICTION = 0.06   # N
NOISE = 0.05           # relative, per run
SEED = 3
LENGTHS = (0.18, 0.20, 0.22, 0.24, 0.26)
RUNS = 4


def main(out=None):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = out or os.path.join(root, "models", "data", "spine_speeds.csv")
    data = spine.synthesize_speeds(os.path.join(root, "models", "bistable_spine.toml"), lengths=LENGTHS,
                                   runs=RUNS, frictionloss=TRUE_FRICTION, noise=NOISE, seed=SEED)
    lines = ["# Example data for `prb-swim fit gantry` -- SYNTHETIC, not measured: made by",
             "# scripts/make_spine_speeds.py from models/bistable_spine.toml (paper setting) with the gantry",
             f"# frictionloss = {TRUE_FRICTION} N (the value a fit should recover), {NOISE:.0%} Gaussian noise per run,",
             f"# numpy seed {SEED}. Columns: constraint_length [m], run [-], speed [m/s] (mean forward speed,",
             "# regression of the head position over the first 4.5 s).",
             "constraint_length,run,speed"]
    for L, v in data.items():
        for i, x in enumerate(v, start=1):
            lines.append(f"{L:.3f},{i},{x:.6f}")
    atomic_write_text(out, "\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
