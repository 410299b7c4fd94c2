"""``prb-swim spine ...``, ``fit gantry``, ``optimize spine``: the bistable spine (003)."""
from __future__ import annotations

from prb_swim.systems.spine import spine


def add_set(sp):
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a spec value by its dotted key, e.g. rod.links=40 (repeatable)")


def register(sub, parents) -> None:
    fsub, osub = parents["fit"], parents["optimize"]
    fg = fsub.add_parser("gantry", help="gantry friction from measured mean speeds at several constraint lengths")
    fg.add_argument("speeds", help="CSV: constraint_length [m], speed [m/s] (one row per run)")
    fg.add_argument("--spec", required=True, help="spine spec (TOML)")
    fg.add_argument("--out", required=True, help="fit record to write (fits/NAME.json)")
    fg.add_argument("--plot", help="PNG of measured and simulated speeds")
    add_set(fg)
    fg.set_defaults(func=run_fit_gantry)
    # --- the bistable spine (prb_swim.systems.spine.spine) --------------------------------------------------
    sp = sub.add_parser("spine", help="the bistable fiberglass spine of 003")
    ssub = sp.add_subparsers(dest="spine_command", metavar="WHAT")
    for name, hlp in (("states", "the two mirror C states with the servo held at zero"),
                      ("threshold", "smallest servo amplitude that snaps the spine through (bisection)"),
                      ("speed", "mean forward swimming speed (regression over a window)"),
                      ("sweep", "swimming speed against constraint length (CSV + PNG)")):
        q = ssub.add_parser(name, help=hlp)
        q.add_argument("--spec", default=None, help="spine spec (default: the built-in models/bistable_spine.toml)")
        q.add_argument("--out", help="write the result (JSON, or CSV for sweep)")
        add_set(q)
        if name == "threshold":
            q.add_argument("--frequency", type=float, help="servo frequency [Hz] (default: the spec's)")
            q.add_argument("--tolerance-deg", type=float, default=1.0, help="bisection tolerance [deg]")
        if name == "sweep":
            q.add_argument("--lengths", default="0.18,0.20,0.22,0.24,0.26",
                           help="constraint lengths [m], comma-separated")
        q.add_argument("--plot", help={"states": "PNG of the two mirror C states",
                                       "threshold": "PNG of the bisection's trials against servo amplitude",
                                       "speed": "PNG of the head's forward displacement and top-view path",
                                       "sweep": "PNG of speed against constraint length"}[name])
        q.set_defaults(func=run_spine)
    sp.set_defaults(_group_parser=sp)
    os_ = osub.add_parser("spine", help="maximise spine speed over constraint length and servo amplitude")
    os_.add_argument("--spec", default=None, help="spine spec (default: the built-in one)")
    os_.add_argument("--length-bounds", type=float, nargs=2, default=(0.18, 0.26), metavar=("LO", "HI"),
                     help="constraint length bounds [m]")
    os_.add_argument("--amplitude-bounds-deg", type=float, nargs=2, default=(80.0, 130.0), metavar=("LO", "HI"),
                     help="servo amplitude bounds [deg]")
    os_.add_argument("--max-simulations", type=int, default=40, help="simulation budget")
    os_.add_argument("--out", help="write the result (JSON)")
    os_.add_argument("--plot", help="PNG of the evaluated designs (length x amplitude, coloured by speed)")
    add_set(os_)
    os_.set_defaults(func=run_optimize)


def run_spine(args) -> int:
    return spine.run_cli(args)


def run_fit_gantry(args) -> int:
    return spine.run_fit_gantry_cli(args)


def run_optimize(args) -> int:
    return spine.run_optimize_cli(args)
