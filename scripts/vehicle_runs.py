"""Measure the four-flagella vehicle of 001 Sec. VI (prb_swim.systems.flagellum.vehicle): straight speed and steering.

Runs one simulation at a time in this process (the default 16-link modules: ~0.45 ms per step, so a
20 s run takes ~1.5 min of wall time) and prints each run's metrics and wall time.

    python scripts/vehicle_runs.py                         # straight + steer, 20 s each, 16 links
    python scripts/vehicle_runs.py --cases steer-flipped   # the running pair turning the other way
    python scripts/vehicle_runs.py --links 6 --duration 10 --out-dir /tmp/veh --cases all

Cases: straight, steer (the spec as it is); steer-flipped (every module's direction reversed);
straight-low-com / steer-low-com (vehicle com 5 mm below its centre of buoyancy instead of on it);
straight-equal-phases (all four hooks straight at rest: symmetric under the half turn and the mirror);
static (one module on the static rig: its mean thrust and torque, and the yaw torques they predict
for the steering pair: the motors' reactions against the thrusts' moment about the com).
With --out-dir each run also writes NAME.csv and NAME.png there.
"""
from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from prb_swim.media.flagellum_plots import plot_trajectory
from prb_swim.systems.flagellum import module as fl
from prb_swim.systems.flagellum import vehicle as V

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "flagellum_vehicle.toml")
CASES = {
    "straight": ("straight", []),
    "steer": ("steer", []),
    "steer-flipped": ("steer", "flip"),
    "straight-low-com": ("straight", ["shell.com_offset=[0.0, 0.0, -0.005]"]),
    "steer-low-com": ("steer", ["shell.com_offset=[0.0, 0.0, -0.005]"]),
    "straight-equal-phases": ("straight", ["modules.1.phase_deg=0.0", "modules.3.phase_deg=0.0"]),
}


def report(name, vm, r):
    print(f"[{name}] {r.mode}, {r.meta['links']} links, dt {r.meta['timestep']:g} s: {r.t[-1]:g} s simulated"
          f" in {r.wall_time:.1f} s wall ({r.wall_time / r.t[-1]:.2f} s per simulated s)")
    print(f"  steady window {r.window[0]:.2f}-{r.window[1]:.2f} s ({r.turns} turns): speed"
          f" {r.speed * 100:.3f} cm/s (+- {r.speed_stderr * 100:.3f}); forward {r.forward_speed * 100:+.3f},"
          f" lateral {r.lateral_speed * 100:+.3f}, vertical {r.vertical_speed * 100:+.3f} cm/s")
    i13 = np.searchsorted(r.t, 13.0)
    if r.mode == "straight" and i13 < len(r.t):
        d13 = float(np.linalg.norm(r.pos[i13, :2] - r.pos[0, :2]))
        print(f"  distance after 13 s {d13 * 100:.1f} cm = {d13 / 13 * 100:.2f} cm/s"
              " (001 Sec. VI-A: 70 cm, 5.38 cm/s)")
    print(f"  whole run: distance / time {r.average_speed * 100:.3f} cm/s, path {r.path_length * 100:.1f} cm")
    mask = r.t >= r.window[0]
    roll, pitch = np.degrees(r.roll[mask]), np.degrees(r.pitch[mask])
    print(f"  attitude after settling: roll {roll.mean():+.1f} +- {roll.std():.1f}"
          f" deg, pitch {pitch.mean():+.1f} +- {pitch.std():.1f} deg;"
          f" rates roll {math.degrees(r.roll_rate):+.2f}, pitch {math.degrees(r.pitch_rate):+.2f},"
          f" yaw {math.degrees(r.turn_rate):+.3f} deg/s")
    print(f"  mean motor torques {np.round(r.motor_torque[mask].mean(axis=0), 5)} N m; reaction on the shell"
          f" {np.round(r.mean_reaction_torque, 5)} N m (shell frame)")
    if r.mode == "steer":
        side = sum(m.position[1] for m, on in zip(vm.modules, r.running) if on)
        towards = "towards" if np.sign(r.turn_rate) == np.sign(side) else "away from"
        fit = "n/a" if math.isnan(r.turn_radius_fit) else f"{r.turn_radius_fit * 100:.1f} cm"
        print(f"  turn rate {math.degrees(r.turn_rate):+.3f} deg/s ({towards} the running modules), radius"
              f" {r.turn_radius * 100:.1f} cm (circle fit {fit}); held motors within"
              f" {math.degrees(r.hold_error):.3f} deg")


def static_prediction(links, duration):
    """One module's static test and the steering pair's yaw torques it predicts (no simulation of
    the vehicle): reactions -Q a_i against thrust moments (p_i - c) x (-T a_i), z components."""
    spec = os.path.join(ROOT, "models", "flagellum_mold_star_30.toml")
    t0 = time.perf_counter()
    res = fl.static_test(spec, links=links, duration=duration)
    wall = time.perf_counter() - t0
    vm = V.build_vehicle(SPEC, [f"filament_links={links}"])
    c = vm.balance["vehicle_com"]
    react = thrust = 0.0
    for m in vm.modules:
        if not m.mount.steer:
            continue
        a = m.frame[:, 0]
        q = res.axial_torque * m.mount.direction      # what the module exerts on its holder, about a
        react += (q * a)[2]
        thrust += np.cross(m.position - c, -res.thrust * a)[2]
    print(f"[static] Mold Star 30 module, {links} links, {duration:g} s in {wall:.1f} s wall:"
          f" thrust {res.thrust:+.4f} N, axial torque {res.axial_torque:+.5f} N m")
    print(f"  steering pair, predicted yaw torques: motor reactions {react:+.5f} N m, thrust moments about"
          f" the vehicle com {thrust:+.5f} N m")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default="straight,steer", help=f"comma-separated: {', '.join(CASES)}, static, all")
    p.add_argument("--duration", type=float, default=20.0, help="simulated time per run [s]")
    p.add_argument("--links", type=int, default=None, help="filament links (default: the module spec's, 16)")
    p.add_argument("--settle", type=float, default=None, help="start-up left out of the metrics [s]")
    p.add_argument("--out-dir", default=None, help="write NAME.csv and NAME.png here")
    args = p.parse_args(argv)
    names = list(CASES) + ["static"] if args.cases == "all" else [c.strip() for c in args.cases.split(",")]
    base = [f"filament_links={args.links}"] if args.links else []
    for name in names:
        if name == "static":
            static_prediction(args.links or 16, 8.0)
            continue
        mode, extra = CASES[name]
        ov = list(base)
        if extra == "flip":
            vs = V.load_vehicle(SPEC)
            ov += [f"modules.{k}.direction={-m.direction}" for k, m in enumerate(vs.modules)]
        else:
            ov += extra
        vm = V.build_vehicle(SPEC, ov)
        r = V.run(vm, mode, args.duration, settle=args.settle)
        report(name, vm, r)
        if args.out_dir:
            os.makedirs(args.out_dir, exist_ok=True)
            r.to_csv(os.path.join(args.out_dir, f"{name}.csv"))
            plot_trajectory([r], os.path.join(args.out_dir, f"{name}.png"), title=f"{vm.spec.name}: {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
