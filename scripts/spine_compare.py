"""Paper setting (MuJoCo's native fluid, no added mass) against the complete one (drag callback with
added mass) for the bistable spine: threshold, speeds and fitted gantry friction.

    python scripts/spine_compare.py [SPEC] [SPEEDS.csv]

Defaults: models/bistable_spine.toml and models/data/spine_speeds.csv. About 6 minutes on one core.
"""
import os
import sys

from prb_swim.systems import spine


def main(spec=None, data=None):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = spec or os.path.join(root, "models", "bistable_spine.toml")
    data = data or os.path.join(root, "models", "data", "spine_speeds.csv")
    res = spine.compare_settings(spec, data,
                                 progress=lambda done, total, note: print(note, file=sys.stderr, flush=True))
    print(spine.format_comparison(res))


if __name__ == "__main__":
    main(*sys.argv[1:])
