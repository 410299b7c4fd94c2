"""``prb-swim build | simulate | demo | info``: one spec through the engine.

::

    prb-swim build SPEC --out MODEL.xml [--set KEY=VALUE ...]
    prb-swim simulate SPEC --out RUN.csv [--plot PNG] [--summary JSON] [--duration S] [--timestep S]
                           [--sample-rate HZ] [--set KEY=VALUE ...]
    prb-swim info SPEC [--set KEY=VALUE ...]
    prb-swim demo [--out-dir DIR] [--duration S] [--set KEY=VALUE ...]
    prb-swim view SPEC [--set KEY=VALUE ...] [--duration S] [--speed X]

``view`` opens MuJoCo's passive viewer on any system's model (registry build) from its ``home`` key,
with the fluid forces on (:func:`prb_swim.engine.fluid.fluid`) and the motor driven by the spec's
waveform; it needs a display (DISPLAY or WAYLAND_DISPLAY), else it says so and exits 2.

``build`` writes the MJCF of any system's spec (rod, vehicle, microswimmer: the systems registry picks
the builder); ``simulate``, ``info`` and ``demo`` run rod specs.
"""
from __future__ import annotations

import math
import os
import time

import mujoco

from prb_swim.cli import common
from prb_swim.core.errors import InputError, require_positive
from prb_swim.core.io import DATA_DIR
from prb_swim.engine import implicit, limits, metrics
from prb_swim.engine.build import RodModel, build
from prb_swim.engine.fluid import fluid
from prb_swim.engine.simulate import simulate
from prb_swim.engine.stability import stable_timestep
from prb_swim.engine.stepping import guarded
from prb_swim.media.plot import plot_run
from prb_swim.systems import registry
from prb_swim.systems.rod import motor_frequency

__all__ = ["register", "run_build", "run_simulate", "run_demo", "run_info", "run_view", "view_loop", "info_lines",
           "DEMO_SPEC"]

#: The built-in demo: a flapping fiberglass strip in water.
DEMO_SPEC = os.path.join(DATA_DIR, "demo.toml")


def register(sub, parents) -> None:
    b = sub.add_parser("build", help="write the generated MJCF of a spec")
    common.add_common(b, out="output MJCF file (.xml)", out_required=True)
    b.set_defaults(func=run_build)

    s = sub.add_parser("simulate", help="simulate a spec and write its trajectory as CSV")
    common.add_common(s, out="output CSV (t first, SI units)", out_required=True,
                      plot="also write a PNG plot of the run",
                      summary="also write a JSON summary (speeds, mean force, power)")
    s.add_argument("--duration", type=float, help="simulated time [s] (default: simulation.duration)")
    s.add_argument("--timestep", type=float, help="integration step [s] (default: simulation.timestep)")
    s.add_argument("--sample-rate", type=float, help="output samples per second [Hz]")
    s.set_defaults(func=run_simulate)

    d = sub.add_parser("demo", help="run the built-in demo (a flapping fiberglass strip in water)")
    d.add_argument("--out-dir", default="prb_swim_demo", help="directory for demo.csv, demo.png, demo.json")
    d.add_argument("--duration", type=float, help="simulated time [s]")
    common.add_set(d)
    common.add_quiet(d)
    d.set_defaults(func=run_demo)

    i = sub.add_parser("info", help="print the discretised rod: joints, stiffness, masses")
    common.add_common(i)
    i.set_defaults(func=run_info)

    v = sub.add_parser("view", help="open MuJoCo's passive viewer on a spec, fluid forces on (needs a display)")
    common.add_common(v)
    v.add_argument("--duration", type=float, help="close after this much simulated time [s] (default: "
                   "when the window closes)")
    v.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall-clock second (default 1)")
    v.set_defaults(func=run_view)


def _run(spec_path, overrides, out_csv, plot, summary_path, *, duration=None, timestep=None, sample_rate=None):
    """Simulate a rod spec; write the trajectory CSV and optionally the plot and the JSON summary.

    Returns (rod model, trajectory, summary dict)."""
    require_positive("duration", duration)
    require_positive("timestep", timestep)
    require_positive("sample-rate", sample_rate)
    common.check_outputs(out_csv, plot, summary_path)
    rm = build(spec_path, overrides)
    sim = rm.spec.simulation
    limits.check_run(duration or sim.duration, timestep or sim.timestep, sample_rate or sim.sample_rate,
                     columns=9 * rm.spec.n_links + 40,
                     keys=tuple(f"--{flag}" if v else f"simulation.{key}" for flag, key, v in (
                         ("duration", "duration", duration), ("timestep", "timestep", timestep),
                         ("sample-rate", "sample_rate", sample_rate))))
    traj = simulate(rm, duration, timestep=timestep, sample_rate=sample_rate)
    freq = motor_frequency(rm.spec)
    # the summary only when it is written (its window needs a few samples a plain run may not have)
    summ = {}
    if summary_path:
        try:
            summ = metrics.summary(traj, freq, start=float(traj.t[-1]) / 2 if freq else None)
        except InputError as exc:
            raise InputError(f"{summary_path}: cannot summarise the run of {len(traj.t)} samples ({exc}); "
                             "raise simulation.duration or simulation.sample_rate") from None
    traj.to_csv(out_csv)
    if plot:
        plot_run(traj, plot, title=rm.spec.name)
    if summary_path:
        common.write_output(summary_path, summ)
    return rm, traj, summ


def info_lines(rm) -> list[str]:
    """The discretised rod of a built :class:`~prb_swim.engine.build.RodModel`, as table lines."""
    g = rm.geometry
    lines = [f"{rm.spec.name}: {rm.spec.n_links} links, length {g.length:.6g} m, nq {rm.model.nq}",
             f"timestep {rm.model.opt.timestep:.3g} s; stiffest undamped mode needs dt < "
             f"{stable_timestep(rm.model, 1.0):.3g} s",
             *step_lines(rm),
             f"{'joint':>12} {'s [m]':>10} {'k_y [Nm/rad]':>13} {'k_z [Nm/rad]':>13} {'k_x [Nm/rad]':>13}"
             f" {'link mass [kg]':>15}"]
    for i, s in enumerate(g.s_joint):
        lines.append(f"{i:>12d} {s:>10.5f} {g.k_bend[i, 0]:>13.5g} {g.k_bend[i, 1]:>13.5g} {g.k_twist[i]:>13.5g}"
                     f" {rm.inertias[i + 1].mass:>15.5g}")
    return lines


def step_lines(rm) -> list[str]:
    """The steps the drive and the fluid path need (:func:`prb_swim.engine.implicit.step_limits`)."""
    lim = implicit.step_limits(rm)
    lines = []
    if math.isfinite(lim["drive"]):
        lines.append(f"the drive needs dt <= {lim['drive']:.3g} s (1000 steps a period: ~1 % on a thrust at first order)")
    if "explicit" in lim:
        imp = "any dt" if math.isinf(lim["implicit"]) else f"dt < {lim['implicit']:.3g} s"
        lines.append(f"linear drag: the explicit path needs dt < {lim['explicit']:.3g} s, the implicit path "
                     f"is stable at {imp}; this spec steps {lim['path']} "
                     f"(environment.fluid.implicit)")
    return lines


def run_build(args) -> int:
    spec = common.spec_of(args)
    common.check_outputs(args.out)
    system = registry.system_of(spec)
    model = system.build(spec, args.set)
    common.write_output(args.out, model.to_xml())
    if system.units:
        common.say(args, f"  (a {system.name} model: {system.units})")
    common.say(args, f"wrote {args.out}: {model.model.nbody - 1} bodies, {model.model.njnt} joints")
    return 0


def run_simulate(args) -> int:
    _, traj, _ = _run(common.spec_of(args), args.set, args.out, args.plot, args.summary,
                      duration=args.duration, timestep=args.timestep, sample_rate=args.sample_rate)
    common.say(args, f"wrote {args.out}: {len(traj.t)} samples, t = 0..{traj.t[-1]:.6g} s")
    return 0


def run_demo(args) -> int:
    os.makedirs(args.out_dir, exist_ok=True)
    csv_path = os.path.join(args.out_dir, "demo.csv")
    png = os.path.join(args.out_dir, "demo.png")
    js = os.path.join(args.out_dir, "demo.json")
    _, traj, summ = _run(DEMO_SPEC, args.set, csv_path, png, js, duration=args.duration)
    lines = [f"demo: flapping fiberglass strip in water, {len(traj.t)} samples over {traj.t[-1]:.3g} s"]
    if "mean_base_force" in summ:
        fx = summ["mean_base_force"][0]
        lines.append(f"  cycle-mean force on the mount along x: {fx:+.4g} N;"
                     f" mean motor power {summ['mean_power']:.4g} W")
    lines.append(f"  wrote {csv_path}, {png}, {js}")
    common.say(args, *lines)
    return 0


def run_info(args) -> int:
    spec = common.spec_of(args)
    system = registry.system_of(spec)
    for line in info_lines(system.build(spec, args.set)):
        print(line)
    if system.units:
        print(f"  (a {system.name} model: {system.units}; steps in seconds)")
    return 0


def view_loop(m, d, viewer, control=None, duration=None, speed=1.0, clock=time.monotonic, sleep=time.sleep) -> float:
    """Step ``(m, d)`` in (scaled) real time while ``viewer`` (a ``launch_passive`` handle) runs, or
    until ``duration`` simulated seconds; ``control(t) -> ctrl`` sets the commands before each step.
    Divergence is checked every frame (:func:`prb_swim.engine.stepping.guarded`). Returns the time
    reached [s]."""
    t0, wall0 = d.time, clock()
    frame = 1.0 / 60.0
    with guarded(m, d) as guard:
        while viewer.is_running() and (duration is None or d.time - t0 < duration):
            goal = t0 + (clock() - wall0 + frame) * speed
            if duration is not None:
                goal = min(goal, t0 + duration)
            while d.time < goal:
                if control is not None:
                    d.ctrl[:] = control(d.time)
                t_before = d.time
                mujoco.mj_step(m, d)
                guard.reset_seen(t_before)
            guard.check()
            viewer.sync()
            lag = wall0 + (d.time - t0) / speed - clock()
            if lag > 0:
                sleep(lag)
    return d.time


def has_display(environ=os.environ) -> bool:
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def run_view(args) -> int:
    require_positive("duration", args.duration)
    require_positive("speed", args.speed)
    spec = common.spec_of(args)
    if not has_display():
        raise InputError("view: no display (DISPLAY and WAYLAND_DISPLAY are unset): MuJoCo's viewer needs one; "
                         "write the model with prb-swim build, or render a video with prb-swim render")
    import mujoco.viewer  # lazy: the GUI stack (GLFW) only when viewing

    system = registry.system_of(spec)
    built = system.build(spec, args.set)
    control = None
    if isinstance(built, RodModel) and built.spec.motor is not None and built.spec.motor.control != "torque":
        motor = built.spec.motor

        def control(t):
            return float(motor.target(t))
    with fluid(built) as m:
        d = mujoco.MjData(m)
        if m.nkey:
            mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        mujoco.mj_forward(m, d)
        with mujoco.viewer.launch_passive(m, d) as viewer:
            t = view_loop(m, d, viewer, control, args.duration, args.speed)
    common.say(args, f"viewed {system.name} model {built.spec.name}: {t:.3g} s simulated")
    return 0
