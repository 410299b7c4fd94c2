"""``prb-swim build | simulate | demo | info``: one spec through the engine."""
from __future__ import annotations

import json
import math
import os

from prb_swim.core.errors import require_positive
from prb_swim.core.io import DATA_DIR, check_output_dirs


def _demo_spec_path() -> str:
    return os.path.join(DATA_DIR, "demo.toml")


def register(sub, parents) -> None:
    def add_set(sp):  # noqa: E306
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

    b.set_defaults(func=run_build)
    s.set_defaults(func=run_simulate)
    d.set_defaults(func=run_demo)
    i.set_defaults(func=run_info)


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




def run_build(args) -> int:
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
    return 0


def run_simulate(args) -> int:
    _, traj, summ = _run(args.spec, args, args.out, args.plot, args.summary)
    print(f"wrote {args.out}: {len(traj.t)} samples, t = 0..{traj.t[-1]:.6g} s")
    return 0


def run_demo(args) -> int:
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
    return 0


def run_info(args) -> int:
    _info(args.spec, args.set)
    return 0
