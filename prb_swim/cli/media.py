"""``prb-swim render | track | plot``: video, marker tracking and figures from saved results.

* ``prb-swim render SPEC --out GAIT.mp4`` simulates SPEC (a rod, a vehicle or a microswimmer spec) and
  renders it; ``prb-swim render SPEC --run RUN.csv --out R.mp4`` replays a ``prb-swim simulate`` CSV
  (the old ``--run RUN.csv --spec SPEC`` still works, with a deprecation line);
* ``prb-swim track VIDEO... --out TRACE.csv`` tracks coloured markers into a trace ``prb-swim fit`` reads;
* ``prb-swim plot sweep|wrench|path FILE --out X.png`` re-plots saved results.

The library (:mod:`prb_swim.media`) does the work; this module checks the arguments, calls it and
prints the closing note.
"""
from __future__ import annotations

import math
import os

import numpy as np

from prb_swim.cli import common
from prb_swim.core.errors import InputError, require_positive
from prb_swim.engine.simulate import read_csv
from prb_swim.media import plot, render, track
from prb_swim.media.calibration import read_calibration, scale_calibration


def register(sub, parents) -> None:
    r = sub.add_parser("render", help="render a run offscreen to an MP4 (simulates SPEC, or replays --run RUN.csv)")
    add_render_arguments(r)
    r.set_defaults(func=run_render)
    t = sub.add_parser("track", help="track coloured markers in a video into a trace that prb-swim fit reads")
    add_track_arguments(t)
    t.set_defaults(func=run_track)
    pl = sub.add_parser("plot", help="re-plot saved results: sweep heat maps, base wrench, paths")
    pl.set_defaults(_group_parser=pl)
    psub = pl.add_subparsers(dest="plot_command", metavar="WHAT")
    add_plot_arguments(psub)
    for p in psub.choices.values():
        p.set_defaults(func=run_plot)


# ------------------------------------------------------------------------------------------ render
def add_render_arguments(parser) -> None:
    """Arguments of ``prb-swim render``."""
    common.add_spec(parser, help="model spec (TOML): a rod spec, a vehicle or a microswimmer spec "
                                 "(with --run: the spec the run was made with)")
    common.add_set(parser)
    parser.add_argument("--run", metavar="RUN.csv",
                        help="render this prb-swim simulate CSV instead of simulating (rod specs)")
    parser.add_argument("--out", required=True, metavar="VIDEO.mp4", help="output video (.mp4: H.264, else mp4v with a note)")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the spec's, or the whole run)")
    parser.add_argument("--start", type=float, default=0.0, help="first video frame at this simulated time [s]")
    parser.add_argument("--fps", type=float, default=30.0, help="video frames per second (default 30)")
    parser.add_argument("--slowdown", type=float, default=1.0,
                        help="video seconds per simulated second (default 1; 10 = ten times slower)")
    parser.add_argument("--width", type=int, default=640, help="image width [px] (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height [px] (default 480)")
    parser.add_argument("--camera", default="auto",
                        help=f"{', '.join(render.PRESETS)} (default auto), or a model camera name (model:NAME)")
    parser.add_argument("--markers", type=int, default=0, metavar="N",
                        help="draw N red marker spheres evenly along the rod (the last at the tip)")
    parser.add_argument("--marker-radius", type=float, help="marker sphere radius [m] (default from the rod)")
    parser.add_argument("--trace", help="measured markers drawn over the body: a marker CSV (world frame) or a "
                                        "deflection trace (registered to the simulated tip)")
    parser.add_argument("--side-by-side", metavar="VIDEO", help="an experiment video shown next to the simulation")
    parser.add_argument("--overlays", default="time,trail,markers",
                        help="comma-separated overlays: time, trail, markers, or none (default all)")
    parser.add_argument("--trail", type=float, help="tip-trail length [s] (default: since the first frame)")
    parser.add_argument("--shadows", action="store_true", help="render shadows (slow on a CPU)")
    parser.add_argument("--mode", default="straight", help="vehicle only: straight, steer or hold")
    common.add_quiet(parser)


def _overlays(text: str) -> tuple:
    ov = [o.strip() for o in text.split(",") if o.strip()]
    overlays = () if ov == ["none"] else tuple(ov)
    bad = [o for o in overlays if o not in render.OVERLAYS]
    if bad:
        raise InputError(f"--overlays: unknown {', '.join(bad)} (choose from {', '.join(render.OVERLAYS)} or none)")
    return overlays


def run_render(args) -> int:
    """``prb-swim render``: check the arguments, render (:func:`prb_swim.media.render.render_spec`), report."""
    common.check_outputs(args.out)
    if not str(args.out).lower().endswith(".mp4"):
        raise InputError(f"{args.out}: the output video must be an .mp4 file")
    for nm in ("duration", "fps", "slowdown", "trail", "marker_radius"):
        require_positive(nm.replace("_", "-"), getattr(args, nm, None))
    if args.markers < 0:
        raise InputError(f"--markers: must be >= 0, got {args.markers}")
    spec_path = common.spec_of(args)
    if not os.path.isfile(spec_path):
        raise InputError(f"{spec_path}: no such spec file")
    overlays = _overlays(args.overlays)
    if args.side_by_side is not None and not os.path.isfile(args.side_by_side):
        raise InputError(f"{args.side_by_side}: no such experiment video")
    stats = render.render_spec(spec_path, args.out, overrides=args.set, run=args.run, markers=args.markers,
                               marker_radius=args.marker_radius, trace=args.trace, mode=args.mode, fps=args.fps,
                               slowdown=args.slowdown, duration=args.duration, start=args.start,
                               width=args.width, height=args.height, camera=args.camera, overlays=overlays,
                               experiment_video=args.side_by_side, trail_seconds=args.trail,
                               shadows=args.shadows)
    src = args.run if args.run else f"{spec_path} (simulated in {stats.prepare_time:.2f} s)"
    common.say(args, f"render: {src}, camera {stats.camera.name}",
               *(f"  note: {note}" for note in stats.notes),
               f"  wrote {args.out}: {stats.summary()}")
    return 0


# ------------------------------------------------------------------------------------------- track
def add_track_arguments(parser) -> None:
    """Arguments of ``prb-swim track``."""
    parser.add_argument("videos", nargs="+", metavar="VIDEO", help="video file(s); several synchronised views "
                                                                    "for 3-D markers")
    parser.add_argument("--out", required=True, metavar="TRACE.csv", help="trace CSV to write")
    parser.add_argument("--format", choices=("deflection", "markers"), default="deflection",
                        help="deflection: t, x, y of the tip (prb-swim fit deflection); markers: t, m1_x, m1_y, "
                             "m1_z, ... (prb-swim fit drag-lift; needs 3-D calibrated views)")
    parser.add_argument("--markers", type=int, default=1, help="markers to track (default 1)")
    parser.add_argument("--color", default="red",
                        help=f"marker colour: {', '.join(track.COLORS)}, or HSV ranges 'H0-H1,S0-S1,V0-V1' "
                             f"(OpenCV units; default red)")
    parser.add_argument("--scale", type=float, help="calibration: metres per pixel")
    parser.add_argument("--calibrate", action="append", default=[], metavar="POINTS.csv",
                        help="calibration points px_x, px_y, x, y (>= 4, homography) or px_x, px_y, x, y, z "
                             "(>= 6, camera matrix); one per video")
    parser.add_argument("--min-area", type=int, default=4, help="smallest marker blob [px^2] (default 4)")
    parser.add_argument("--max-area", type=int, help="largest marker blob [px^2]")
    parser.add_argument("--max-jump", type=float, help="largest motion per frame [px] (default 10 %% of the diagonal)")
    parser.add_argument("--base", action="append", default=[], metavar="COLUMN,ROW",
                        help="pixel position of the body's base, for the order along the body (one per video)")
    parser.add_argument("--start", type=float, default=0.0, help="first video time to track [s]")
    parser.add_argument("--end", type=float, help="last video time to track [s]")
    parser.add_argument("--fps", type=float, help="frame rate [Hz] if the video does not state it")
    parser.add_argument("--time-offset", type=float, default=0.0,
                        help="added to the frame times [s] (markers: time of the first frame since the motor started)")
    parser.add_argument("--min-frames", type=int, default=track.MIN_FRAMES,
                        help=f"fewer frames is an error (default {track.MIN_FRAMES})")
    parser.add_argument("--max-tip-loss", type=float, default=track.MAX_TIP_LOSS, metavar="SHARE",
                        help=f"refuse the trace when the tip (the last marker) is missing in more than this share "
                             f"of the frames (default {track.MAX_TIP_LOSS:g}; a warning above {track.WARN_LOSS:g})")
    parser.add_argument("--arc-lengths", help="markers format: arc lengths of the markers from the rod base [m], "
                                              "comma-separated (default: the six of prb-swim fit drag-lift)")
    common.add_quiet(parser)


def _pair(text: str, what: str):
    try:
        vals = [float(v) for v in str(text).split(",")]
        if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
            raise ValueError
    except ValueError:
        raise InputError(f"--{what}: expected 'COLUMN,ROW' in pixels, got {text!r}") from None
    return vals


def run_track(args) -> int:
    """``prb-swim track``: track, calibrate, write the trace, print the closing note."""
    common.check_outputs(args.out)
    videos = list(args.videos)
    if args.scale is not None and args.calibrate:
        raise InputError("give --scale or --calibrate, not both")
    if args.scale is None and not args.calibrate:
        raise InputError("a calibration is needed: --scale M_PER_PX or --calibrate POINTS.csv")
    if args.calibrate and len(args.calibrate) != len(videos):
        raise InputError(f"--calibrate: one file per video ({len(videos)} videos, {len(args.calibrate)} files)")
    if args.base and len(args.base) != len(videos):
        raise InputError(f"--base: one per video ({len(videos)} videos, {len(args.base)} given)")
    if args.format == "deflection" and len(videos) != 1:
        raise InputError("--format deflection tracks one video")
    if args.min_frames is None or args.min_frames < 1:
        raise InputError(f"--min-frames: must be at least 1, got {args.min_frames}")
    require_positive("scale", args.scale)
    if not 0.0 <= args.max_tip_loss <= 1.0:
        raise InputError(f"--max-tip-loss: a share of the frames, 0 to 1, got {args.max_tip_loss}")
    arcs = None
    if args.arc_lengths:
        try:
            arcs = [float(v) for v in args.arc_lengths.split(",")]
        except ValueError:
            raise InputError(f"--arc-lengths: comma-separated numbers [m], got {args.arc_lengths!r}") from None
    cals = [read_calibration(c) for c in args.calibrate]      # bad calibration fails before tracking
    bases = [_pair(b, "base") for b in args.base] if args.base else [None] * len(videos)
    results = [track.track_video(v, markers=args.markers, color=args.color, min_area=args.min_area,
                                 max_area=args.max_area, max_jump=args.max_jump, base=base, start=args.start,
                                 end=args.end, fps=args.fps, time_offset=args.time_offset,
                                 min_frames=args.min_frames)
               for v, base in zip(videos, bases)]
    if args.scale is not None:
        cals = [scale_calibration(args.scale, r.height) for r in results]
    lines = []
    for r in results:
        lines.append(f"track: {r.path}: {len(r.t)} frames at {r.fps:.6g} fps, {r.width}x{r.height}, "
                     f"{r.n_markers} {r.color} marker(s) from frame {r.first_frame}")
        lines += [f"  note: {note}" for note in r.notes]
        found, warnings = r.loss_report()
        lines += [f"  {line}" for line in found] + [f"  warning: {w}" for w in warnings]
    for r in results:
        track.check_tip_loss(r, max_loss=args.max_tip_loss)
    if args.format == "deflection":
        n = track.write_deflection_trace(args.out, results[0], cals[0], max_tip_loss=args.max_tip_loss)
        lines.append(f"  calibration: {cals[0].describe()}")
    else:
        t, pos, rejected = track.marker_positions_3d(results, cals)
        lines += [f"  calibration: {c.describe()}" for c in cals]
        if rejected:
            lines.append(f"  note: {rejected} marker position(s) whose views disagree by more than "
                         f"{track.MAX_REPROJECTION:g} px left out (swapped or merged in one view)")
        n = track.write_marker_file(args.out, t, pos, arcs,
                                    comments=[f"tracked by prb-swim track from {', '.join(videos)}"])
    lines.append(f"  wrote {args.out}: {n} rows ({args.format} format)")
    common.say(args, *lines)
    return 0


# -------------------------------------------------------------------------------------------- plot
def add_plot_arguments(sub) -> None:
    """``prb-swim plot sweep|wrench|path`` subcommands on argparse ``sub`` (re-plot saved results)."""
    s = sub.add_parser("sweep", help="heat map (or line) of a metric from a sweep's results CSV")
    s.add_argument("results", metavar="RESULTS.csv", help="results CSV of prb-swim sweep")
    s.add_argument("--x", required=True, help="axis column along x (a dotted spec key)")
    s.add_argument("--y", help="axis column along y (omit for a line plot against --x)")
    s.add_argument("--metric", required=True, help="metric column to colour by")
    s.add_argument("--facet", help="a third column: one panel per value")
    s.add_argument("--reduce", choices=tuple(plot.REDUCERS), default="mean",
                   help="how cells holding several points are combined (default mean)")
    w = sub.add_parser("wrench", help="base force and torque against time from a simulate CSV")
    w.add_argument("run", metavar="RUN.csv", help="trajectory CSV of prb-swim simulate")
    w.add_argument("--frequency", type=float, help="actuation frequency [Hz]: draw whole-cycle means")
    w.add_argument("--start", type=float, help="start of the cycle means [s] (default: half the run)")
    p = sub.add_parser("path", help="paths of the head, tip and base in a plane from a simulate CSV")
    p.add_argument("run", metavar="RUN.csv", help="trajectory CSV of prb-swim simulate")
    p.add_argument("--points", default="head,tip", help="which of head, tip, base (comma-separated; default head,tip)")
    p.add_argument("--plane", default="xy", choices=("xy", "xz", "yz"), help="world plane (default xy)")
    for q in (s, w, p):
        q.add_argument("--out", required=True, metavar="PNG", help="PNG to write")
        common.add_quiet(q)


def run_plot(args) -> int:
    """``prb-swim plot sweep|wrench|path``: read the CSV, write the PNG, print one line."""
    cmd = getattr(args, "plot_command", None)
    common.check_outputs(args.out)
    if cmd == "sweep":
        rows = plot.read_sweep_csv(args.results)
        if args.y:
            plot.sweep_heatmap(rows, args.x, args.y, args.metric, args.out, facet=args.facet, reduce=args.reduce,
                               title=f"{args.metric} ({args.results})")
        else:
            if args.facet:
                raise InputError("--facet: needs --y (a heat map)")
            plot.check_rows(rows, (args.x, args.metric), args.results)
            plot.sweep_plot(rows, [args.x], args.metric, args.out, title=f"{args.metric} ({args.results})")
    elif cmd == "wrench":
        require_positive("frequency", args.frequency)
        cols = read_csv(args.run)
        names = [f"base_{q}{c}" for q in "ft" for c in "xyz"]
        miss = [n for n in ["t", *names] if n not in cols]
        if miss:
            raise InputError(f"{args.run}: no column {miss[0]!r} (not a prb-swim simulate trajectory?)")
        t = cols["t"]
        start = args.start if args.start is not None else (float(t[0] + t[-1]) / 2 if args.frequency else None)
        plot.wrench_timeseries(t, np.column_stack([cols[n] for n in names[:3]]),
                               np.column_stack([cols[n] for n in names[3:]]), args.out, frequency=args.frequency,
                               start=start, title=f"base wrench ({args.run})")
    elif cmd == "path":
        cols = read_csv(args.run)
        a, b = args.plane
        paths = []
        for name in [s.strip() for s in args.points.split(",") if s.strip()]:
            if name not in ("head", "tip", "base"):
                raise InputError(f"--points: {name!r} is not one of head, tip, base")
            miss = [f"{name}_{c}" for c in (a, b) if f"{name}_{c}" not in cols]
            if miss:
                raise InputError(f"{args.run}: no column {miss[0]!r}")
            paths.append((name, np.column_stack([cols[f"{name}_{a}"], cols[f"{name}_{b}"]])))
        if not paths:
            raise InputError("--points: name at least one of head, tip, base")
        plot.trajectory_plane(paths, args.out, xlabel=f"{a} [m]", ylabel=f"{b} [m]", title=f"paths ({args.run})")
    else:
        raise InputError(f"unknown plot command {cmd!r}")
    common.say(args, f"wrote {args.out}")
    return 0
