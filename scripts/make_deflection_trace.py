"""Make the example deflection trace models/data/deflection_trace.csv (synthetic, seeded).

The strip of models/deflection_strip.toml released from a 15 mm tip deflection with known joint
stiffness and damping (different from the spec's 003 Table 1 values, so a fit has to move),
sampled at 360 fps for 1.5 s, in a tracker frame turned by 20 deg and shifted, with 1 % Gaussian
noise. The model's timestep for the synthesis is half the fit's (safety 0.25), so the fit does not
share its discretisation. Run from the repository root:

    python scripts/make_deflection_trace.py
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from prb_swim.fitting.deflection import synthesize  # noqa: E402
from prb_swim.fitting.traces import write_trace  # noqa: E402

TRUE = {"stiffness": 0.80, "damping": 3.0e-4, "initial_deflection": 0.015, "release_time": 0.0008}
NOISE, SEED, ANGLE, OFFSET, DURATION, RATE = 0.01, 3, 20.0, (0.30, 0.10), 1.5, 360.0


def main(out="models/data/deflection_trace.csv"):
    tr = synthesize("models/deflection_strip.toml", TRUE["stiffness"], TRUE["damping"], TRUE["initial_deflection"],
                    duration=DURATION, rate=RATE, noise=NOISE, seed=SEED, angle_deg=ANGLE, offset=OFFSET,
                    release_time=TRUE["release_time"])
    comments = [
        "SYNTHETIC example trace (not a measurement), made by scripts/make_deflection_trace.py:",
        f"models/deflection_strip.toml released with k = {TRUE['stiffness']} N m/rad, c = {TRUE['damping']} N m s/rad,",
        f"initial tip deflection {TRUE['initial_deflection'] * 1e3:g} mm, release {TRUE['release_time'] * 1e3:g} ms after "
        f"the first row; {RATE:g} fps for {DURATION:g} s;",
        f"tracker frame turned {ANGLE:g} deg and shifted {OFFSET} m; Gaussian noise {NOISE * 100:g} % of the "
        f"deflection ({NOISE * TRUE['initial_deflection'] * 1e3:g} mm) per coordinate, numpy seed {SEED}.",
        "Columns: t [s], x, y [m] (tip position in the tracker frame).",
    ]
    write_trace(out, tr.t, tr.pos, comments)
    print(f"wrote {out}: {len(tr.t)} rows")


if __name__ == "__main__":
    main(*sys.argv[1:])
