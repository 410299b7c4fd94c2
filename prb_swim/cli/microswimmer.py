"""``prb-swim microswimmer run | motor``, ``reproduce microswimmer-guidelines`` (002)."""
from __future__ import annotations

from prb_swim.systems.microswimmer import report, swimmer


def register(sub, parents) -> None:
    mw = sub.add_parser("microswimmer", help="the one-point-actuated microswimmer of 002")
    mw.set_defaults(_group_parser=mw)
    msub = mw.add_subparsers(dest="microswimmer_command", metavar="WHAT")
    swimmer.add_arguments(msub)
    for name, p in msub.choices.items():
        p.set_defaults(func=swimmer.run_cli)
    g = parents["reproduce"].add_parser(
        "microswimmer-guidelines",
        help="002 Table 3: stiffness-distribution guidelines and the paper's trends from a microswimmer sweep")
    report.add_reproduce_arguments(g)
    g.set_defaults(func=report.run_reproduce_cli)
