"""``prb-swim sweep SWEEP.toml``: run (or resume) a design sweep."""
from __future__ import annotations

from prb_swim.scale import sweep


def register(sub, parents) -> None:
    s = sub.add_parser("sweep", help="run (or resume) a design sweep over a base spec; results CSV")
    sweep.add_sweep_arguments(s)
    s.set_defaults(func=sweep.run_cli)
