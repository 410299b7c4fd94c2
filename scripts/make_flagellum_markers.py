"""Make the example marker file models/data/flagellum_markers.csv (synthetic, seeded).

The Smooth-Sil 940 module of models/flagellum_smooth_sil_940.toml in the static test of 001
Sec. IV-B at omega_2 = 0.85 omega_max, turning in the positive direction, with known drag and lift
coefficients C_D = 0.85, C_L = -0.20 (different from both the fit's start, 001's rigid (1.1, -0.1),
and Table II's (1.0, -0.05) for this material and speed, so a fit has to move), a filament of 4
links (so the example fit takes about a minute), and the tracker's heading turned by
0.15 rad about the module axis. Six markers at the default arc lengths (hook 25 and 50 mm,
filament quarter points and tip: 125, 200, 275, 350 mm from the rod base), 25 frames per second
over one motor turn after three turns (t = 4.15..5.51 s, when the simulated shape has settled),
with Gaussian noise of 3 mm on every coordinate (numpy seed 0): the size of a multi-camera DLT
reconstruction's error. The synthesis steps at half the fit's timestep. Run from the repository
root:

    python scripts/make_flagellum_markers.py
    prb-swim fit drag-lift models/flagellum_smooth_sil_940.toml models/data/flagellum_markers.csv \\
        --fraction 0.85 --links 4 --out fits/flagellum_markers.json
"""
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from prb_swim.systems.flagellum.module import OMEGA_MAX  # noqa: E402
from prb_swim.systems.flagellum.drag_lift import synthesize, write_markers  # noqa: E402

SPEC = "models/flagellum_smooth_sil_940.toml"
TRUE = {"cd": 0.85, "cl": -0.20, "azimuth": 0.15}
FRACTION, DIRECTION, LINKS = 0.85, 1, 4
NOISE, SEED, FPS, START_TURNS = 0.003, 0, 25.0, 3


def main(out="models/data/flagellum_markers.csv"):
    period = 2 * math.pi / (FRACTION * OMEGA_MAX)
    t0 = START_TURNS * period
    t = t0 + np.arange(int(math.floor(period * FPS)) + 1) / FPS
    md = synthesize(SPEC, TRUE["cd"], TRUE["cl"], t, fraction=FRACTION, direction=DIRECTION, links=LINKS,
                    azimuth=TRUE["azimuth"], noise=NOISE, seed=SEED, timestep_factor=0.5)
    comments = [
        "SYNTHETIC example marker file (not a measurement), made by scripts/make_flagellum_markers.py:",
        f"{SPEC} in the static test at {FRACTION:g} omega_max (direction {DIRECTION:+d}), filament {LINKS} links,",
        f"C_D = {TRUE['cd']:g}, C_L = {TRUE['cl']:g}, tracker heading turned {TRUE['azimuth']:g} rad about the module axis;",
        f"{FPS:g} frames/s over one motor turn after {START_TURNS} turns; Gaussian noise {NOISE * 1e3:g} mm per "
        f"coordinate, numpy seed {SEED}; timestep half the fit's.",
        "Columns: t [s] since the motor started, m<i>_x, m<i>_y, m<i>_z [m] world frame of the spec.",
    ]
    write_markers(out, md, comments)
    print(f"wrote {out}: {len(md.t)} frames x {md.n_markers} markers, t = {md.t[0]:.4g}..{md.t[-1]:.4g} s")


if __name__ == "__main__":
    main(*sys.argv[1:])
