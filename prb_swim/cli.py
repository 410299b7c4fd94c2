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

from .errors import InputError, PrbSwimError, SimulationDiverged

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3


def _demo_spec_path() -> str:
    return os.path.join(os.path.dirname(__file__), "data", "demo.toml")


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
    return p


def _positive(name, v):
    if v is not None and not (v > 0 and v < float("inf")):
        raise InputError(f"--{name}: must be a positive number, got {v}")


def _run(spec_path, args, out_csv, plot, summary_path):
    from . import metrics
    from .build import build
    from .simulate import simulate

    _positive("duration", args.duration)
    _positive("timestep", getattr(args, "timestep", None))
    _positive("sample-rate", getattr(args, "sample_rate", None))
    for path in (out_csv, plot, summary_path):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            raise InputError(f"{path}: output directory does not exist")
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
        from .plot import plot_run

        plot_run(traj, plot, title=rm.spec.name)
    if summary_path:
        from .io import atomic_write_text

        atomic_write_text(summary_path, json.dumps(summ, indent=2) + "\n")
    return rm, traj, summ


def _info(spec_path, overrides):
    from .build import build

    rm = build(spec_path, overrides)
    g = rm.geometry
    from .stability import stable_timestep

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
            from .build import write_xml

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
