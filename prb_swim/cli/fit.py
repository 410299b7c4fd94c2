"""``prb-swim fit deflection``: joint stiffness and damping from a released-strip trace."""
from __future__ import annotations

from prb_swim.fitting import deflection


def add_set(sp):
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a spec value by its dotted key, e.g. rod.links=40 (repeatable)")


def register(sub, parents) -> None:
    fsub = parents["fit"]
    fd = fsub.add_parser("deflection", help="joint stiffness and damping from a released-strip tip trace")
    fd.add_argument("trace", help="CSV: t [s], x, y[, z] [m] tip coordinates (see README)")
    fd.add_argument("--spec", required=True, help="spec of the clamped strip (TOML)")
    fd.add_argument("--out", required=True, help="fit record to write (fits/NAME.json)")
    fd.add_argument("--plot", help="PNG of the measured against the fitted trace")
    fd.add_argument("--truncate", type=float, default=0.8,
                    help="fit until the oscillation amplitude has fallen to this fraction (default 0.8)")
    fd.add_argument("--starts", type=int, default=4, help="multistart count (default 4)")
    fd.add_argument("--threads", type=int, default=None,
                    help="evaluate each residual with its Jacobian points in one batched rollout on N threads "
                         "(same fit, faster; default: one simulation at a time)")
    add_set(fd)
    fd.set_defaults(func=run_deflection)


def run_deflection(args) -> int:
    return deflection.run_cli(args)
