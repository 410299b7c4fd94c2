"""Command-line interface: ``prb-swim build | simulate | demo | info``.

Bad input (a bad spec, a missing file, a broken TOML) prints one line naming the key or file and
exits with status 2; a diverging simulation exits with status 3. No traceback, no partial output.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

from prb_swim.core.errors import PrbSwimError, SimulationDiverged, require_positive
from prb_swim.core.io import check_output_dirs
from prb_swim.core.io import DATA_DIR

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3


def _demo_spec_path() -> str:
    return os.path.join(DATA_DIR, "demo.toml")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="prb-swim",
        description="Pseudo-rigid-body simulator for elastic swimmers (MuJoCo). All units SI.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add_set(sp):
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a spec value by its dotted key, e.g. rod.links=40 (repeatable)")

    b = sub.add_parser("build", help="write the generated MJCF of a spec")
    b.add_argument("spec", help="model spec (TOML)")
    b.add_argument("--out", required=True, help="output MJCF file (.xml)")
    add_set(b)

    s = sub.add_parser("simulate", help="simulate a spec and write its trajectory as CSV")
    s.add_argument("spec", help="model spec (TOML)")
    s.add_argument("--duration", type=float, help="simulated time [s] (default: simulation.duration)")
    s.add_argument("--timestep", type=float, help="integration step [s] (default: simulation.timestep)")
    s.add_argument("--sample-rate", type=float, help="output samples per second [Hz]")
    s.add_argument("--out", required=True, help="output CSV (t first, SI units)")
    s.add_argument("--plot", help="also write a PNG plot of the run")
    s.add_argument("--summary", help="also write a JSON summary (speeds, mean force, power)")
    add_set(s)

    d = sub.add_parser("demo", help="run the built-in demo (a flapping fiberglass strip in water)")
    d.add_argument("--out-dir", default="prb_swim_demo", help="directory for demo.csv, demo.png, demo.json")
    d.add_argument("--duration", type=float, help="simulated time [s]")
    add_set(d)

    i = sub.add_parser("info", help="print the discretised rod: joints, stiffness, masses")
    i.add_argument("spec", help="model spec (TOML)")
    add_set(i)

    # --- fitting (prb_swim.fitting.deflection, prb_swim.systems.spine.spine) -----------------------------------------
    f = sub.add_parser("fit", help="identify parameters from measured data; writes a fit record")
    fsub = f.add_subparsers(dest="fit_command", metavar="WHAT")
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
    fg = fsub.add_parser("gantry", help="gantry friction from measured mean speeds at several constraint lengths")
    fg.add_argument("speeds", help="CSV: constraint_length [m], speed [m/s] (one row per run)")
    fg.add_argument("--spec", required=True, help="spine spec (TOML)")
    fg.add_argument("--out", required=True, help="fit record to write (fits/NAME.json)")
    fg.add_argument("--plot", help="PNG of measured and simulated speeds")
    add_set(fg)
    fdl = fsub.add_parser("drag-lift", help="flagellum C_D and C_L from tracked marker positions in the static test")
    from prb_swim.systems.flagellum.drag_lift import add_drag_lift_arguments

    add_drag_lift_arguments(fdl)          # adds its own --set
    from prb_swim.systems.flagellum import merry_go_round as _mgr

    _mgr.add_fit_speeds_arguments(fsub.add_parser(
        "speeds", help="merry-go-round rig unknowns or filament C_D, C_L from measured arm speeds (001 Table IV)"))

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
    # --- the flagellum propeller (prb_swim.systems.flagellum.module) ------------------------------------------
    fl = sub.add_parser("flagellum", help="the soft flagellum propeller of 000/001: rigs and studies")
    flsub = fl.add_subparsers(dest="flagellum_command", metavar="WHAT")
    from prb_swim.systems.flagellum import module as _flagellum

    _flagellum.add_arguments(flsub)
    from prb_swim.systems.flagellum import vehicle as _vehicle

    _vehicle.add_vehicle_arguments(flsub.add_parser(
        "vehicle", help="the four-flagella vehicle of 001 Sec. VI: straight, steer or hold"))
    from prb_swim.systems.microswimmer import swimmer as _micro
    from prb_swim.scale import sweep as _sweep

    mw = sub.add_parser("microswimmer", help="the one-point-actuated microswimmer of 002")
    _micro.add_arguments(mw.add_subparsers(dest="microswimmer_command", metavar="WHAT"))
    _sweep.add_sweep_arguments(sub.add_parser(
        "sweep", help="run (or resume) a design sweep over a base spec; results CSV"))
    rp = sub.add_parser("reproduce", help="reproduce a paper's table")
    rsub = rp.add_subparsers(dest="reproduce_command", metavar="WHAT")
    _mgr.add_reproduce_arguments(rsub.add_parser(
        "table-iv", help="001 Table IV: merry-go-round speeds of the four modules at four motor speeds"))
    from prb_swim.systems.microswimmer import report as _msr

    _msr.add_reproduce_arguments(rsub.add_parser(
        "microswimmer-guidelines",
        help="002 Table 3: stiffness-distribution guidelines and the paper's trends from a microswimmer sweep"))
    op = sub.add_parser("optimize", help="design optimisation")
    osub = op.add_subparsers(dest="optimize_command", metavar="WHAT")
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
    from prb_swim.media import render as _render
    from prb_swim.media import track as _track

    _render.add_render_arguments(sub.add_parser(
        "render", help="render a run offscreen to an MP4 (simulates SPEC, or --run RUN.csv --spec SPEC)"))
    _track.add_track_arguments(sub.add_parser(
        "track", help="track coloured markers in a video into a trace that prb-swim fit reads"))
    from prb_swim.media import plot as _plot

    pl = sub.add_parser("plot", help="re-plot saved results: sweep heat maps, base wrench, paths")
    _plot.add_arguments(pl.add_subparsers(dest="plot_command", metavar="WHAT"))
    return p


def _run(spec_path, args, out_csv, plot, summary_path):
    from prb_swim.engine import metrics
    from prb_swim.engine.build import build
    from prb_swim.engine.simulate import simulate

    require_positive("duration", args.duration)
    require_positive("timestep", getattr(args, "timestep", None))
    require_positive("sample-rate", getattr(args, "sample_rate", None))
    check_output_dirs(out_csv, plot, summary_path)
    rm = build(spec_path, args.set)
    traj = simulate(rm, args.duration, timestep=getattr(args, "timestep", None),
                    sample_rate=getattr(args, "sample_rate", None))
    freq = None
    if rm.spec.motor is not None:
        mot = rm.spec.motor
        freq = mot.frequency if mot.control == "position" else abs(mot.speed) / (2 * math.pi)
    summ = metrics.summary(traj, freq, start=float(traj.t[-1]) / 2 if freq else None)
    # Write everything to temporaries first, so a failure leaves no partial set of outputs.
    traj.to_csv(out_csv)
    if plot:
        from prb_swim.media.plot import plot_run

        plot_run(traj, plot, title=rm.spec.name)
    if summary_path:
        from prb_swim.core.io import atomic_write_text

        atomic_write_text(summary_path, json.dumps(summ, indent=2) + "\n")
    return rm, traj, summ


def _info(spec_path, overrides):
    from prb_swim.engine.build import build

    rm = build(spec_path, overrides)
    g = rm.geometry
    from prb_swim.engine.stability import stable_timestep

    print(f"{rm.spec.name}: {rm.spec.n_links} links, length {g.length:.6g} m, nq {rm.model.nq}")
    print(f"timestep {rm.model.opt.timestep:.3g} s; stiffest undamped mode needs dt < "
          f"{stable_timestep(rm.model, 1.0):.3g} s")
    print(f"{'joint':>12} {'s [m]':>10} {'k_y [Nm/rad]':>13} {'k_z [Nm/rad]':>13} {'k_x [Nm/rad]':>13}"
          f" {'link mass [kg]':>15}")
    for i, s in enumerate(g.s_joint):
        print(f"{i:>12d} {s:>10.5f} {g.k_bend[i, 0]:>13.5g} {g.k_bend[i, 1]:>13.5g} {g.k_twist[i]:>13.5g}"
              f" {rm.inertias[i + 1].mass:>15.5g}")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:
        _parser().print_help()
        return 0
    try:
        if args.command == "build":
            from prb_swim.systems.flagellum import vehicle
            from prb_swim.engine.build import write_xml

            from prb_swim.systems.microswimmer import swimmer as microswimmer

            if vehicle.is_vehicle_spec(args.spec):
                from prb_swim.core.io import atomic_write_text

                rm = vehicle.build_vehicle(args.spec, args.set)
                atomic_write_text(args.out, rm.to_xml())
            elif microswimmer.is_swimmer_spec(args.spec):
                from prb_swim.core.io import atomic_write_text

                rm = microswimmer.build_model(args.spec, args.set)
                atomic_write_text(args.out, rm.to_xml())
                print("  (a microswimmer model: MuJoCo units are mm, mg and s)")
            else:
                rm = write_xml(args.spec, args.out, args.set)
            print(f"wrote {args.out}: {rm.model.nbody - 1} bodies, {rm.model.njnt} joints")
        elif args.command == "simulate":
            _, traj, summ = _run(args.spec, args, args.out, args.plot, args.summary)
            print(f"wrote {args.out}: {len(traj.t)} samples, t = 0..{traj.t[-1]:.6g} s")
        elif args.command == "demo":
            os.makedirs(args.out_dir, exist_ok=True)
            args.timestep, args.sample_rate = None, None
            csv_path = os.path.join(args.out_dir, "demo.csv")
            png = os.path.join(args.out_dir, "demo.png")
            js = os.path.join(args.out_dir, "demo.json")
            _, traj, summ = _run(_demo_spec_path(), args, csv_path, png, js)
            print(f"demo: flapping fiberglass strip in water, {len(traj.t)} samples over {traj.t[-1]:.3g} s")
            if "mean_base_force" in summ:
                fx = summ["mean_base_force"][0]
                print(f"  cycle-mean force on the mount along x: {fx:+.4g} N;"
                      f" mean motor power {summ['mean_power']:.4g} W")
            print(f"  wrote {csv_path}, {png}, {js}")
        elif args.command == "info":
            _info(args.spec, args.set)
        elif args.command == "fit":
            if args.fit_command == "deflection":
                from prb_swim.fitting import deflection

                return deflection.run_cli(args)
            if args.fit_command == "drag-lift":
                from prb_swim.systems.flagellum import drag_lift as shape_fit

                return shape_fit.run_cli(args)
            if args.fit_command == "speeds":
                from prb_swim.systems.flagellum import merry_go_round

                return merry_go_round.run_fit_speeds_cli(args)
            if args.fit_command == "gantry":
                from prb_swim.systems.spine import spine

                return spine.run_fit_gantry_cli(args)
            _parser().parse_args(["fit", "--help"])
        elif args.command == "spine":
            from prb_swim.systems.spine import spine

            if args.spine_command is None:
                _parser().parse_args(["spine", "--help"])
            return spine.run_cli(args)
        elif args.command == "flagellum":
            from prb_swim.systems.flagellum import module as flagellum

            if args.flagellum_command is None:
                _parser().parse_args(["flagellum", "--help"])
            if args.flagellum_command == "vehicle":
                from prb_swim.systems.flagellum import vehicle

                return vehicle.run_vehicle_cli(args)
            return flagellum.run_cli(args)
        elif args.command == "microswimmer":
            from prb_swim.systems.microswimmer import swimmer as microswimmer

            if args.microswimmer_command is None:
                _parser().parse_args(["microswimmer", "--help"])
            return microswimmer.run_cli(args)
        elif args.command == "render":
            from prb_swim.media import render

            return render.render_cli(args)
        elif args.command == "track":
            from prb_swim.media import track

            return track.track_cli(args)
        elif args.command == "plot":
            from prb_swim.media import plot

            if args.plot_command is None:
                _parser().parse_args(["plot", "--help"])
            return plot.run_cli(args)
        elif args.command == "sweep":
            from prb_swim.scale import sweep

            return sweep.run_cli(args)
        elif args.command == "reproduce":
            if args.reproduce_command is None:
                _parser().parse_args(["reproduce", "--help"])
            if args.reproduce_command == "microswimmer-guidelines":
                from prb_swim.systems.microswimmer import report as microswimmer_report

                return microswimmer_report.run_reproduce_cli(args)
            from prb_swim.systems.flagellum import merry_go_round

            return merry_go_round.run_reproduce_cli(args)
        elif args.command == "optimize":
            from prb_swim.systems.spine import spine

            if args.optimize_command is None:
                _parser().parse_args(["optimize", "--help"])
            return spine.run_optimize_cli(args)
    except SimulationDiverged as exc:
        print(f"prb-swim: error: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except BrokenPipeError:  # e.g. `prb-swim info SPEC | head`
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except (PrbSwimError, OSError) as exc:
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.filename}: {exc.strerror}"
        print(f"prb-swim: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("prb-swim: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
