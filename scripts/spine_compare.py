"""The bistable spine's side-by-side comparisons.

    python scripts/spine_compare.py [SPEC] [SPEEDS.csv]
    python scripts/spine_compare.py placements [SPEC] [--links 10,20,40] [--dynamic 10,20] [--complete]
                                               [--set KEY=VALUE ...]

The first: paper setting (MuJoCo's native fluid, no added mass) against the complete one (drag
callback with added mass): threshold, speeds and fitted gantry friction (defaults
models/bistable_spine.toml and models/data/spine_speeds.csv; about 6 minutes on one core).

``placements``: the quasi-static fold and (at the ``--dynamic`` link counts) the snap threshold at the
spec's 0.5 Hz of 003's equal-links chain (``rod.joint_placement = "link_ends"``) beside ours (joints
at element centres), each link count with the spec's continuum (k and c scaled by N / 10, the step
halved below the stable one where needed); ``--complete`` runs them in the complete setting, ``--set``
adds overrides (a rigid servo: ``--set motor.kp=1000.0 --set motor.torque_limit=0``).
"""
import argparse
import os
import sys

from prb_swim.systems import spine

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _note(done, total, note):
    print(f"[{done}/{total}] {note}", file=sys.stderr, flush=True)


def settings(spec=None, data=None):
    spec = spec or os.path.join(ROOT, "models", "bistable_spine.toml")
    data = data or os.path.join(ROOT, "models", "data", "spine_speeds.csv")
    print(spine.format_comparison(spine.compare_settings(spec, data, progress=_note)))


def placements(argv):
    ap = argparse.ArgumentParser(prog="spine_compare.py placements")
    ap.add_argument("spec", nargs="?", default=os.path.join(ROOT, "models", "bistable_spine.toml"))
    ap.add_argument("--links", default="10,20,40")
    ap.add_argument("--dynamic", default="10,20")
    ap.add_argument("--tolerance-deg", type=float, default=0.5)
    ap.add_argument("--complete", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    rows = spine.compare_placements(a.spec, links=[int(x) for x in a.links.split(",")],
                                    dynamic_links=[int(x) for x in a.dynamic.split(",") if x],
                                    tolerance_deg=a.tolerance_deg,
                                    overrides=(list(spine.COMPLETE) if a.complete else []) + a.set,
                                    progress=_note)
    print(spine.format_placements(rows))


if __name__ == "__main__":
    if sys.argv[1:2] == ["placements"]:
        placements(sys.argv[2:])
    else:
        settings(*sys.argv[1:])
