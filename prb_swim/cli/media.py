"""``prb-swim render | track | plot``: video, marker tracking and figures from saved results."""
from __future__ import annotations

from prb_swim.media import plot, render, track


def register(sub, parents) -> None:
    r = sub.add_parser("render", help="render a run offscreen to an MP4 (simulates SPEC, or --run RUN.csv --spec SPEC)")
    render.add_render_arguments(r)
    r.set_defaults(func=render.render_cli)
    t = sub.add_parser("track", help="track coloured markers in a video into a trace that prb-swim fit reads")
    track.add_track_arguments(t)
    t.set_defaults(func=track.track_cli)
    pl = sub.add_parser("plot", help="re-plot saved results: sweep heat maps, base wrench, paths")
    pl.set_defaults(_group_parser=pl)
    psub = pl.add_subparsers(dest="plot_command", metavar="WHAT")
    plot.add_arguments(psub)
    for name, p in psub.choices.items():
        p.set_defaults(func=plot.run_cli)
