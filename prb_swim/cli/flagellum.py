"""``prb-swim flagellum ...``, ``fit drag-lift``, ``fit speeds``, ``reproduce table-iv`` (000/001).

The spec is the first positional argument of every command (``common.add_spec``)::

    prb-swim flagellum static|slide|free|convergence SPEC [--material M] [--fraction F] ...
    prb-swim flagellum vehicle [SPEC] [--mode straight|steer|hold] ...   (default models/flagellum_vehicle.toml)
    prb-swim reproduce table-iv [SPEC] [--workers N] ...                (default the merry-go-round rig)
    prb-swim fit drag-lift SPEC MARKERS.csv --out fits/NAME.json ...
    prb-swim fit speeds [SPEC] SPEEDS.csv --fit rig|coefficients --out fits/NAME.json ...

The old spellings (``fit drag-lift MARKERS --spec SPEC``, ``fit speeds SPEEDS --spec SPEC``,
``reproduce table-iv --spec SPEC``) still work with a deprecation line. ``--workers`` defaults to 1.
This module parses, prints and writes; the work is :mod:`prb_swim.systems.flagellum`'s, the figures
:mod:`prb_swim.media.flagellum_plots`'.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from prb_swim.cli import common
from prb_swim.cli import fit as cli_fit
from prb_swim.core.errors import InputError, require_positive
from prb_swim.core.io import DATA_DIR
from prb_swim.core.records import provenance, save_record
from prb_swim.core.tables import write_table
from prb_swim.engine.spec import load_spec
from prb_swim.media import flagellum_plots as plots
from prb_swim.systems.flagellum import calibration, drag_lift, merry_go_round, module, vehicle

__all__ = ["register", "run_module", "run_vehicle", "run_table_iv", "run_fit_speeds", "run_drag_lift",
           "table_iv_lines", "fit_speeds_lines", "drag_lift_lines", "cases_of"]


# --------------------------------------------------------------------------------------------------
# registration
def register(sub, parents) -> None:
    fsub, rsub = parents["fit"], parents["reproduce"]
    fdl = fsub.add_parser("drag-lift", help="flagellum C_D and C_L from tracked marker positions in the static test")
    add_drag_lift_arguments(fdl)
    fdl.set_defaults(func=run_drag_lift)
    fs = fsub.add_parser(
        "speeds", help="merry-go-round rig unknowns or filament C_D, C_L from measured arm speeds (001 Table IV)")
    add_fit_speeds_arguments(fs)
    fs.set_defaults(func=run_fit_speeds)
    fl = sub.add_parser("flagellum", help="the soft flagellum propeller of 000/001: rigs and studies")
    fl.set_defaults(_group_parser=fl)
    flsub = fl.add_subparsers(dest="flagellum_command", metavar="WHAT")
    add_module_arguments(flsub)
    v = flsub.add_parser("vehicle", help="the four-flagella vehicle of 001 Sec. VI: straight, steer or hold")
    add_vehicle_arguments(v)
    v.set_defaults(func=run_vehicle)
    t4 = rsub.add_parser(
        "table-iv", help="001 Table IV: merry-go-round speeds of the four modules at four motor speeds")
    add_reproduce_arguments(t4)
    t4.set_defaults(func=run_table_iv)


# --------------------------------------------------------------------------------------------------
# flagellum static | slide | free | convergence
def add_module_arguments(sub) -> None:
    """The ``flagellum`` module subcommands (static, slide, free, convergence) on argparse ``sub``."""
    def common_args(q):
        common.add_spec(q, help="module or rig spec (TOML), e.g. models/flagellum_dragon_skin_30.toml")
        common.add_set(q)
        q.add_argument("--material", action="append", default=None,
                       help="filament material (repeatable; 'all' = the four of Table I); default: the spec's")
        q.add_argument("--fraction", type=float, action="append", default=None,
                       help="motor speed / (51 r/min) (repeatable; default: the spec's)")
        q.add_argument("--direction", type=int, default=1, choices=(1, -1), help="turning direction")
        q.add_argument("--links", type=int, help="filament link count (default: the spec's)")
        q.add_argument("--coefficients", default="table-ii", choices=("table-ii", "spec"),
                       help="C_D, C_L from 001 Table II for the material and speed, or the spec's")
        q.add_argument("--duration", type=float, default=None, help="simulated time [s]")
        q.add_argument("--settle", type=float, help="transient left out of the means [s] (default: half)")
        common.add_out(q, "write the results (one row per run)")
        common.add_plot(q, "PNG plot")
        common.add_quiet(q)
        q.set_defaults(func=run_module)
        return q

    common_args(sub.add_parser("static", help="base wrench with the canister held (001 Sec. IV-B, Fig. 9)"))
    common_args(sub.add_parser("slide", help="steady speed on a 1-DOF slide (000 Sec. III-A)"))
    fr = common_args(sub.add_parser("free", help="free swimming on a surface hull (001 Sec. V-B)"))
    fr.add_argument("--match-speed", type=float, metavar="M_PER_S",
                    help="also find the hull drag (mount.damping [N s/m]) that gives this speed, e.g. 0.025")
    c = common_args(sub.add_parser("convergence", help="steady slide speed against the filament link count"))
    c.add_argument("--counts", default="2,3,4,6,8,12,16,24", help="link counts, comma-separated")
    c.add_argument("--tolerance", type=float, default=0.02, help="relative change called converged")


def cases_of(args) -> list:
    """The (material, fraction) cases of ``--material`` x ``--fraction`` (None: the spec's)."""
    mats = args.material or [None]
    if any(m and m.lower() == "all" for m in mats):
        mats = list(module.MATERIALS)
    fracs = args.fraction or [None]
    return [(m, f) for m in mats for f in fracs]


def _is_json(path: str) -> bool:
    return path.lower().endswith(".json")


def _write_rows(path: str, rows: list) -> None:
    """Result rows (dicts) to ``path`` by ``common.write_output``: JSON (a list of rows) if the name
    ends in .json, else a CSV table (one column per key)."""
    if _is_json(path):
        common.write_output(path, rows)
    else:
        write_table(path, {k: [r.get(k) for r in rows] for k in rows[0]})


def run_module(args) -> int:
    """``prb-swim flagellum static|slide|free|convergence SPEC``: print a table, optionally write/plot it."""
    spec = common.spec_of(args)
    common.check_outputs(args.out, args.plot)
    for name in ("duration", "settle"):
        require_positive(name, getattr(args, name))
    kw = dict(direction=args.direction, links=args.links, coefficients_from=args.coefficients,
              duration=args.duration, settle=args.settle, overrides=args.set)
    cmd = args.flagellum_command
    if cmd == "convergence":
        try:
            counts = [int(x) for x in args.counts.split(",") if x.strip()]
        except ValueError:
            raise InputError(f"--counts: not a comma-separated list of integers: {args.counts!r}") from None
        (m, f), = cases_of(args)[:1]
        kw.pop("links")
        res = module.convergence(spec, counts, tolerance=args.tolerance, material=m, fraction=f, **kw)
        common.say(args, f"{'links':>6} {'speed [cm/s]':>13} {'change':>8} {'vs finest':>10} {'settled':>8} "
                         f"{'dt [s]':>8}")
        for r in res["rows"]:
            ch = "" if r["change"] != r["change"] else f"{r['change'] * 100:.2f}%"
            st = abs(r["speed_second_half"] - r["speed_first_half"]) / max(abs(r["speed"]), 1e-12)
            common.say(args, f"{r['links']:>6d} {r['speed'] * 100:>13.4f} {ch:>8} {r['error_vs_finest'] * 100:>+9.2f}%"
                             f" {st * 100:>7.2f}% {r['timestep']:>8.2g}")
        common.say(args, f"speed changes by less than {args.tolerance * 100:g} % from {res['converged_from']} links on"
                         if res["converged_from"] else "not converged over these counts")
        if args.out:
            _write_rows(args.out, res["rows"])
        if args.plot:
            plots.plot_convergence(res, args.plot)
        return 0
    results = []
    for m, f in cases_of(args):
        if cmd == "static":
            r = module.static_test(spec, material=m, fraction=f, **kw)
            results.append(r)
            common.say(args, f"{r.material:>15} {r.fraction:.2f} dir {r.direction:+d}: axial force "
                             f"{r.axial_force:+.5f} N (weight {r.weight @ r.axis:+.5f} N, thrust {r.thrust:+.5f} N),"
                             f" axial torque {r.axial_torque:+.5f} N m; lateral means |F| {r.lateral_force:.2e} N"
                             f" (RMS {r.lateral_force_rms:.3g} N), |T| {r.lateral_torque:.2e} N m over {r.turns} turns")
        else:
            r = module.swim(spec, material=m, fraction=f, **kw)
            r.meta["mount"] = "hull" if cmd == "free" else "slider"
            results.append(r)
            extra = f", yaw rate {math.degrees(r.yaw_rate):+.3f} deg/s" if cmd == "free" else ""
            common.say(args, f"{r.material:>15} {r.fraction:.2f} dir {r.direction:+d}: speed {r.speed * 100:+.3f} cm/s"
                             f" (+- {r.stderr * 100:.3f}; halves {r.speed_first_half * 100:.3f} / "
                             f"{r.speed_second_half * 100:.3f}; lateral {r.lateral_speed * 100:.3f}){extra} over "
                             f"{r.turns} turns")
    if cmd == "free" and getattr(args, "match_speed", None) is not None:
        (m, f), = cases_of(args)[:1]
        h = module.hull_damping_for_speed(spec, args.match_speed, material=m, fraction=f, **kw)
        common.say(args, f"hull drag for {args.match_speed * 100:g} cm/s: damping {h['damping']:.4g} N s/m, i.e."
                         f" {h['hull_drag']:.4g} N at {h['speed'] * 100:.3f} cm/s ({h['simulations']} simulations;"
                         f" {h['speed_without_hull'] * 100:.3f} cm/s without it)")
        # the same drag as a bluff body's C A = 2 F / (rho v^2), against the canister's own (001 Sec. V-B:
        # two canoe hulls, beams, ballast and tethers: resistance 001 does not measure)
        sp = load_spec(spec, list(args.set))
        hd = sp.head
        ca_hull = 2.0 * h["hull_drag"] / (sp.fluid.density * h["speed"] ** 2)
        ca_can = hd.cd[0] * hd.frontal_areas[0]
        common.say(args, f"  as a bluff body: C A = 2 F / (rho v^2) = {ca_hull:.4g} m^2, {ca_hull / ca_can:.3g} x the "
                         f"canister's C A_fr ({ca_can:.3g} m^2)")
    if args.out:
        _write_rows(args.out, [r.row() for r in results])
    if args.plot:
        (plots.plot_static if cmd == "static" else plots.plot_swim)(results, args.plot)
    return 0


# --------------------------------------------------------------------------------------------------
# flagellum vehicle
def add_vehicle_arguments(parser) -> None:
    """Arguments of ``prb-swim flagellum vehicle [SPEC]``."""
    common.add_spec(parser, default=vehicle.default_spec(), help="vehicle spec (TOML)")
    common.add_set(parser)
    parser.add_argument("--mode", choices=vehicle.MODES, default="straight",
                        help="straight: all four motors; steer: the steer = true modules, the others held; "
                             "hold: every motor held")
    parser.add_argument("--duration", type=float, help="simulated time [s] (default: simulation.duration)")
    parser.add_argument("--fraction", type=float, default=1.0, help="motor speed / (51 r/min) (default 1.0)")
    parser.add_argument("--settle", type=float, help="start-up left out of the metrics [s] (default: the spec's)")
    common.add_out(parser, "write the run (CSV: t, shell position, attitude, motor angles and torques; "
                           "JSON: the metrics)")
    common.add_plot(parser, "PNG: top view of the path with heading arrows")
    common.add_quiet(parser)


def run_vehicle(args) -> int:
    """``prb-swim flagellum vehicle [SPEC]``: run, print the speed (and turn rate and radius), write outputs."""
    spec = common.spec_of(args)
    common.check_outputs(args.out, args.plot)
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError(f"--duration: must be a positive number of seconds, got {args.duration}")
    if args.settle is not None and not (args.settle >= 0 and math.isfinite(args.settle)):
        raise InputError(f"--settle: must be a non-negative number of seconds, got {args.settle}")
    vm = vehicle.build_vehicle(spec, args.set)
    with common.Progress(args, "vehicle", unit="step") as progress:
        r = vehicle.run(vm, args.mode, args.duration, args.fraction, settle=args.settle, progress=progress)
    common.say(args,
               f"{vm.spec.name}: {r.mode} at {r.fraction:g} x 51 r/min, {len(vm.modules)} modules x "
               f"{r.meta['links']} filament links, dt {r.meta['timestep']:g} s, {r.t[-1]:g} s simulated in "
               f"{r.wall_time:.1f} s",
               f"  mean speed {r.speed * 100:.3f} cm/s (+- {r.speed_stderr * 100:.3f};"
               f" forward {r.forward_speed * 100:+.3f},"
               f" lateral {r.lateral_speed * 100:+.3f}, vertical {r.vertical_speed * 100:+.3f}) over"
               f" {r.window[0]:.2f}-{r.window[1]:.2f} s; distance / time {r.average_speed * 100:.3f} cm/s;"
               f" path {r.path_length * 100:.1f} cm",
               f"  roll rate {math.degrees(r.roll_rate):+.3f} deg/s, pitch rate {math.degrees(r.pitch_rate):+.3f} "
               f"deg/s, max tilt {math.degrees(r.max_tilt):.2f} deg")
    pd = r.meta.get("protocol_distance", math.nan)
    if r.mode == "straight" and math.isfinite(pd):
        common.say(args, f"  001's protocol: {pd * 100:.1f} cm covered in the first {r.meta['protocol_time']:g} s of "
                         f"running from rest (001 Sec. VI-A: {vehicle.PROTOCOL_DISTANCE * 100:g} cm; "
                         f"{100 * (pd / vehicle.PROTOCOL_DISTANCE - 1):+.1f} %), beside the steady "
                         f"{r.forward_speed * 100:.2f} cm/s")
    elif r.mode == "straight":
        common.say(args, f"  001's protocol needs {vehicle.PROTOCOL_RUN:g} s of running: run --duration "
                         f"{vehicle.PROTOCOL_RUN:g} or more for the distance 001 measured")
    if r.mode == "steer":
        fit = "" if math.isnan(r.turn_radius_fit) else f" (circle fit {r.turn_radius_fit * 100:.1f} cm)"
        side = "left" if r.turn_rate > 0 else "right"
        run_side = "left" if sum(m.position[1] for m, on in zip(vm.modules, r.running) if on) > 0 else "right"
        common.say(args, f"  turn rate {math.degrees(r.turn_rate):+.3f} deg/s (turning {side}; the running modules"
                         f" are on the {run_side}), radius {r.turn_radius * 100:.1f} cm{fit}; held motors within"
                         f" {math.degrees(r.hold_error):.3g} deg")
    if args.out:
        if _is_json(args.out):
            common.write_output(args.out, r.summary())
        else:
            r.to_csv(args.out)           # CSV whatever the suffix (as before)
    if args.plot:
        plots.plot_trajectory([r], args.plot, title=f"{vm.spec.name}: {r.mode}")
    return 0


# --------------------------------------------------------------------------------------------------
# reproduce table-iv
def _positive_int(name, v):
    if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
        raise InputError(f"--{name}: must be a positive integer, got {v}")


def add_reproduce_arguments(parser) -> None:
    """Arguments of ``prb-swim reproduce table-iv [SPEC]``."""
    common.add_spec(parser, default=merry_go_round.default_spec(), help="merry-go-round rig spec (TOML)")
    common.add_set(parser)
    parser.add_argument("--links", type=int, default=None,
                        help="filament links of the soft modules (default: the spec's)")
    parser.add_argument("--rigid-links", type=int, default=merry_go_round.RIGID_LINKS,
                        help=f"filament links of the rigid ABS module (default {merry_go_round.RIGID_LINKS})")
    parser.add_argument("--sections", type=int, default=None,
                        help="constant-strain sections of the soft filaments (the authors' discretisation: "
                             "--links 15 --sections 3; default: the spec's, every joint free)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated time per case [s] (default: the spec's)")
    common.add_out(parser, "write the table (CSV)")
    common.add_plot(parser, "PNG of the speeds against motor speed and the arms' spin-up")
    common.add_workers(parser, "parallel simulations (default 1: serial)")
    parser.add_argument("--canister-drag", choices=merry_go_round.CANISTER_DRAG_MODES,
                        default=merry_go_round.CANISTER_DRAG,
                        help="the canister's along-track drag from its turn-averaged speed (turn-mean, default: "
                             "its wake cannot follow the arm's within-turn swing) or its instantaneous one "
                             "(the authors' form)")
    parser.add_argument("--cross-validate", action="store_true",
                        help="calibrate the rig unknowns on two materials and predict the other two, for every "
                             "split (response surface; the held-out speeds verified by simulation)")
    parser.add_argument("--design-cache", default=None, metavar="PATH",
                        help="--cross-validate: reuse (or write) the design runs here (JSON)")
    common.add_quiet(parser)


def cross_validation_lines(cv) -> list:
    """The printed form of a :class:`~prb_swim.systems.flagellum.calibration.CrossValidation`."""
    out = ["001 Table IV cross-validation: the rig unknowns calibrated on two materials, the other two predicted"]
    for sp in cv.splits:
        vals = ", ".join(f"{k} {v:.4g}" for k, v in sp["values"].items())
        ver = sp["verified_pct"]
        out.append(f"  train {' + '.join(sp['train'])} ({vals}; train error {sp['train_surrogate_pct']:.1f} %)")
        out.append(f"    held out {' + '.join(sp['test'])}: mean error "
                   + (f"{ver:.1f} % (simulated; surrogate {sp['surrogate_pct']:.1f} %)" if ver is not None
                      else f"{sp['surrogate_pct']:.1f} % (surrogate)"))
        d = cv.design.data
        for i, v in zip(sp["rows"], sp["verified"] or sp["surrogate"]):
            out.append(f"      {d.material[i]:<15} {d.fraction[i]:5.2f} {v:+8.4f} vs {d.speed[i]:+7.3f} "
                       f"({100 * (v - d.speed[i]) / abs(d.speed[i]):+6.1f} %)")
        if sp["degenerate"]:
            out.append("    near-degenerate: " + ", ".join(f"{a} ~ {b} ({r:+.3f})" for a, b, r in sp["degenerate"]))
    out.append(f"  worst held-out mean error {cv.worst_pct:.1f} %")
    return out


def table_iv_lines(res) -> list:
    """The printed form of a :class:`~prb_swim.systems.flagellum.merry_go_round.TableIV`."""
    st = res.setting
    out = [f"001 Table IV, merry-go-round speeds [m/s] (R_a {st['radius_m']:g} m, arm inertia "
           f"{st['arm_inertia_kg_m2']:g} kg m^2, canister cd {st['canister_cd'][0]:g} "
           f"({st.get('canister_drag', merry_go_round.CANISTER_DRAG)}), arm damping "
           f"{st['arm_damping_N_m_s_rad']:g} N m s/rad; Table II C_D, C_L"
           + (f"; soft filaments in {st['filament_sections']} constant-strain sections"
              if st.get("filament_sections") else "") + ")",
           f"  {'material':<15} {'omega':>5} {'links':>5} {'ours':>8} {'exp.':>7} {'model':>7} "
           f"{'ours-exp':>9} {'[%]':>7}  steady"]
    for x in res.rows:
        out.append(f"  {x.material:<15} {x.fraction:5.2f} {x.result.links:5d} {x.speed:+8.4f} {x.paper_exp:+7.3f} "
                   f"{x.paper_model:+7.3f} {x.error:+9.4f} {x.error_pct:+7.1f}  {'yes' if x.steady else 'NO'}")
    out.append(f"  mean |ours - exp.| {res.mean_abs_error:.4f} m/s ({res.mean_abs_error_pct:.1f} %); the paper's "
               f"model: {res.paper_model_mean_abs_error:.4f} m/s")
    soft = [x.speed for x in res.rows if x.material != "ABS"]
    rigid = [x.speed for x in res.rows if x.material == "ABS"]
    out.append(f"  signs: soft modules {'all positive' if min(soft) > 0 else 'NOT all positive'}, ABS "
               f"{'all negative' if max(rigid) < 0 else 'NOT all negative'} (the experiment: soft +, ABS -)")
    for x in res.rows:
        if x.warning:
            out.append(f"  warning: {x.material} {x.fraction:.2f}: {x.warning}")
    out.append(f"  16 simulations on {res.workers} worker(s), wall time {res.wall_time:.1f} s")
    return out


def run_table_iv(args) -> int:
    """``prb-swim reproduce table-iv [SPEC] [--workers N] [--out CSV] [--plot PNG] [--links N]``."""
    _positive_int("links", args.links)
    _positive_int("rigid-links", args.rigid_links)
    require_positive("duration", args.duration)
    common.check_outputs(args.out, args.plot)
    spec = common.spec_of(args)
    merry_go_round.load_rig_spec(spec, list(args.set))       # a bad spec fails before any simulation
    if args.sections is not None:
        if args.sections < 0:
            raise InputError(f"--sections: must be a whole number of at least 0, got {args.sections}")
        if args.cross_validate:
            raise InputError("--sections: --cross-validate runs the rig spec's filament only")
        load_spec(merry_go_round.load_rig_spec(spec),        # the soft filament's sections must fit its links
                  merry_go_round.case_overrides(spec, "Dragon Skin 30", 1.0, links=args.links,
                                                overrides=list(args.set), sections=args.sections))
    if args.cross_validate:
        if args.canister_drag != merry_go_round.CANISTER_DRAG:
            raise InputError(f"--canister-drag: --cross-validate runs the rig's default "
                             f"({merry_go_round.CANISTER_DRAG}) only")
        data = merry_go_round.read_speeds(os.path.join(DATA_DIR, "flagellum_merry_go_round_speeds.csv"),
                                          "speed_exp_m_s")
        with common.Progress(args, "table-iv design", unit="run") as progress, \
                merry_go_round.CasePool(args.workers) as pool:
            design = calibration.cached_design(args.design_cache, data, spec, pool=pool, progress=progress,
                                               links=args.links, rigid_links=args.rigid_links,
                                               duration=args.duration, overrides=list(args.set))
            cv = calibration.cross_validate(design, pool=pool)
        common.say(args, *cross_validation_lines(cv))
        return 0
    with common.Progress(args, "table-iv", unit="case") as progress:
        res = merry_go_round.reproduce_table_iv(spec, workers=args.workers, links=args.links,
                                                duration=args.duration, overrides=list(args.set),
                                                rigid_links=args.rigid_links, progress=progress,
                                                canister_drag=args.canister_drag, sections=args.sections)
    common.say(args, *table_iv_lines(res))
    if args.out:
        common.write_output(args.out, merry_go_round.table_iv_columns(res))
    if args.plot:
        plots.plot_table_iv(res, args.plot)
    written = [p for p in (args.out, args.plot) if p]
    if written:
        common.say(args, f"  wrote {' and '.join(written)}")
    return 0


# --------------------------------------------------------------------------------------------------
# fit speeds
def add_fit_speeds_arguments(parser) -> None:
    """Arguments of ``prb-swim fit speeds [SPEC] SPEEDS.csv``."""
    mg = merry_go_round
    common.add_spec(parser, default=mg.default_spec(), help="merry-go-round rig spec (TOML)")
    parser.add_argument("speeds", help="CSV: material, omega_fraction, speed_m_s [m/s] (one row per run)")
    common.add_set(parser)
    parser.add_argument("--fit", choices=("rig", "coefficients"), required=True,
                        help="rig: canister drag / arm damping shared by all cases; coefficients: filament C_D, C_L")
    parser.add_argument("--out", required=True, metavar="PATH", help="fit record to write (fits/NAME.json)")
    common.add_plot(parser, "PNG of measured and fitted speeds")
    cli_fit.add_report(parser, video=False)
    common.add_workers(parser, "parallel simulations (default 1: serial)")
    parser.add_argument("--parameters", default=",".join(mg.DEFAULT_RIG),
                        help=f"rig parameters to fit, comma-separated (of {', '.join(mg.RIG_PARAMETERS)}; "
                             f"default {','.join(mg.DEFAULT_RIG)})")
    parser.add_argument("--coefficients", choices=mg.COEFFICIENT_MODES, default="lift",
                        help="coefficients fit: lift (default): one C_L per material, C_D at Table II's mean; "
                             "per-material: one C_D, C_L pair per material; shared: one pair for all")
    parser.add_argument("--column", default="speed_m_s",
                        help="the speeds' column (default speed_m_s; speed_exp_m_s for 001 Table IV's CSV)")
    parser.add_argument("--links", type=int, default=None,
                        help="filament links of the soft modules (default: the spec's)")
    parser.add_argument("--rigid-links", type=int, default=mg.RIGID_LINKS,
                        help=f"filament links of the rigid ABS module (default {mg.RIGID_LINKS})")
    parser.add_argument("--duration", type=float, default=None, help="simulated time per case [s]")
    parser.add_argument("--starts", type=int, default=2, help="multistart count (default 2)")
    parser.add_argument("--method", choices=("direct", "surface"), default="direct",
                        help="rig fits: direct (simulate every case at every evaluation) or surface (a response "
                             "surface over a design of arm inertias and loads, fitted and then verified by "
                             "simulation; prb_swim.systems.flagellum.calibration; the parameters are then of "
                             f"{', '.join(calibration.UNKNOWNS)}, default all)")
    parser.add_argument("--design-cache", default=None, metavar="PATH",
                        help="surface method: reuse (or write) the design runs here (JSON; reused only when "
                             "the cases, spec and settings match)")
    common.add_quiet(parser)


def identifiability_lines(fit) -> list:
    """The correlation of the fitted unknowns and the near-degenerate pairs (|r| > 0.9)."""
    names = [p.name for p in fit.params]
    out = ["  identifiability (correlation of the fitted unknowns; |r| > 0.9 = near-degenerate):"]
    for i, a in enumerate(names):
        out.append("    " + f"{a:<14}" + " ".join(f"{fit.corr[i, j]:+7.3f}" for j in range(len(names))))
    pairs = calibration.near_degenerate(fit)
    out.append("    near-degenerate: " + (", ".join(f"{a} ~ {b} ({r:+.3f})" for a, b, r in pairs) if pairs else "none"))
    return out


def fit_speeds_lines(res) -> list:
    """The printed form of a :class:`~prb_swim.systems.flagellum.merry_go_round.SpeedsFit`."""
    st = res.setting
    out = [f"fit speeds ({res.mode}{', ' + res.coefficients_mode if res.coefficients_mode else ''}): "
           f"{len(res.data)} speeds from {res.data.path}; R_a {st['radius_m']:g} m, "
           f"{st['links_override'] or st['filament_links']} filament links (ABS {st['rigid_links']})"]
    for g, f in res.fits.items():
        label = "" if g in ("rig", "shared") else f"{g}: "
        for p in f.params:
            ci = f.ci95[p.name]
            cis = "CI not estimable" if ci is None else f"95% CI [{ci[0]:.4g}, {ci[1]:.4g}]"
            flag = "  (at a bound)" if p.name in f.at_bound else ""
            ref = ""
            if res.mode == "coefficients":
                mats = [g] if g != "shared" else list(res.table_ii)
                tv = np.mean([res.table_ii[m][0 if p.name == "cd" else 1] for m in mats])
                ref = f"  (Table II mean {tv:+.3g})" if p.name == "cl" else f"  (Table II mean {tv:.3g})"
            out.append(f"  {label}{p.name:<12} {f.values[p.name]:.5g} {p.unit:<10} {cis}{flag}{ref}")
        if len(f.params) == 2 and np.all(np.isfinite(f.corr)):
            out.append(f"  {label}correlation {f.corr[0, 1]:+.3f}; rmse {f.rmse * 1e3:.3g} mm/s; "
                       f"{len(f.starts)} starts, nfev {f.nfev}")
        else:
            out.append(f"  {label}rmse {f.rmse * 1e3:.3g} mm/s; {len(f.starts)} starts, nfev {f.nfev}")
    out.append(f"  {'material':<15} {'omega':>5} {'measured':>9} {'fitted':>9} {'resid.':>8}")
    for m, f, v, x in zip(res.data.material, res.data.fraction, res.data.speed, res.simulated):
        out.append(f"  {m:<15} {f:5.2f} {v:+9.4f} {x.speed:+9.4f} {x.speed - v:+8.4f}"
                   + ("" if x.steady else "  (not steady)"))
    out.append(f"  rmse {res.rmse * 1e3:.3g} mm/s over all cases; {res.simulations} simulations, "
               f"wall time {res.wall_time:.0f} s")
    return out


def run_fit_speeds(args) -> int:
    """``prb-swim fit speeds [SPEC] SPEEDS.csv --fit rig|coefficients --out fits/NAME.json [--plot PNG]
    [--workers N]``: fit, print, and write the record (and plot) only when all succeeded."""
    _positive_int("links", args.links)
    _positive_int("starts", args.starts)
    _positive_int("rigid-links", args.rigid_links)
    require_positive("duration", args.duration)
    common.check_outputs(args.out, args.plot, args.report)
    data = merry_go_round.read_speeds(args.speeds, args.column)  # bad data fails here, before any simulation
    spec_path = common.spec_of(args)
    spec = merry_go_round.load_rig_spec(spec_path, list(args.set))
    names = [x.strip() for x in str(args.parameters).split(",") if x.strip()]
    if args.method == "surface":
        if args.fit != "rig":
            raise InputError("--method surface: only for --fit rig")
        if args.parameters == ",".join(merry_go_round.DEFAULT_RIG):
            names = list(calibration.UNKNOWNS)
        for nm in names:
            if nm not in calibration.UNKNOWNS:
                raise InputError(f"--parameters: {nm!r} is not a surface unknown (one of {', '.join(calibration.UNKNOWNS)})")
    with common.Progress(args, "fit speeds") as progress:
        if args.method == "surface":
            res, cal = _surface_fit(args, data, spec, names, progress)
        else:
            cal = None
            res = merry_go_round.fit_speeds(data, spec, fit=args.fit, parameters=names, coefficients=args.coefficients,
                                            log=progress.note, workers=args.workers, links=args.links,
                                            rigid_links=args.rigid_links, duration=args.duration,
                                            starts=args.starts)
    argv = ["prb-swim", "fit", "speeds", spec_path, args.speeds, "--fit", args.fit, "--out", args.out,
            "--parameters", args.parameters, "--coefficients", args.coefficients, "--column", args.column,
            "--rigid-links", str(args.rigid_links), "--starts", str(args.starts), "--workers", str(args.workers)]
    argv += (["--links", str(args.links)] if args.links is not None else [])
    argv += (["--duration", repr(args.duration)] if args.duration is not None else [])
    argv += (["--plot", args.plot] if args.plot else [])
    argv += ["--method", args.method]
    for item in args.set:
        argv += ["--set", item]
    rec = merry_go_round.fit_record(res, data_path=args.speeds, spec_path=spec_path, spec_data=spec.raw, argv=argv)
    common.say(args, *fit_speeds_lines(res))
    if cal is not None:
        common.say(args, *identifiability_lines(cal.fit),
                   f"  mean |fitted - measured| / |measured|: {cal.verified_pct():.1f} % (full model at the optimum; "
                   f"surrogate {cal.surrogate_pct():.1f} %)")
    if args.plot:
        plots.plot_speeds_fit(res, args.plot)
    save_record(rec, args.out)
    common.say(args, f"  wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    one = next(iter(res.fits.values())) if len(res.fits) == 1 else None
    cli_fit.write_report(args, rec, one, plot=lambda p: plots.plot_speeds_fit(res, p),
                         title=f"fit speeds ({args.fit}): {args.speeds}")
    return 0


def _surface_fit(args, data, spec, names, progress):
    """(SpeedsFit, Calibration) of a surface rig fit (the design runs, the fit, the verification)."""
    t0 = time.perf_counter()
    with merry_go_round.CasePool(args.workers) as pool:
        design = calibration.cached_design(args.design_cache, data, spec, pool=pool, progress=progress,
                                           links=args.links, rigid_links=args.rigid_links, duration=args.duration)
        cal = calibration.calibrate(design, names, pool=pool, starts=max(args.starts, 1))
    return calibration.as_speeds_fit(cal, time.perf_counter() - t0), cal


# --------------------------------------------------------------------------------------------------
# fit drag-lift
def add_drag_lift_arguments(parser) -> None:
    """Arguments of ``prb-swim fit drag-lift SPEC MARKERS.csv``."""
    common.add_spec(parser, help="module spec of the static test (models/flagellum_<material>.toml)")
    parser.add_argument("markers", help="marker CSV: t [s], m1_x, m1_y, m1_z, ... [m] (see README)")
    common.add_set(parser)
    parser.add_argument("--out", required=True, metavar="PATH", help="fit record to write (fits/NAME.json)")
    common.add_plot(parser, "PNG of the measured against the fitted marker paths and residuals")
    cli_fit.add_report(parser)
    parser.add_argument("--fraction", type=float, default=None,
                        help="motor speed as a fraction of omega_max = 51 r/min (default: the spec's speed)")
    parser.add_argument("--direction", type=int, choices=(1, -1), default=None,
                        help="motor direction +1 or -1 (default: the sign of the spec's speed)")
    parser.add_argument("--links", type=int, default=None, help="filament links (default: the spec's)")
    parser.add_argument("--starts", type=int, default=3, help="multistart count (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="Latin-hypercube seed of the starts (default 0)")
    parser.add_argument("--fix-azimuth", action="store_true",
                        help="do not fit the heading about the module axis (the markers are registered to the model)")
    common.add_quiet(parser)


def _ci(res, name, scale=1.0, fmt=".4g"):
    ci = res.ci95.get(name)
    if ci is None:
        return "95% CI not estimable"
    return f"95% CI [{ci[0] * scale:{fmt}}, {ci[1] * scale:{fmt}}]"


def drag_lift_lines(res) -> list:
    """The printed summary of a drag-lift fit (the FitResult of
    :func:`prb_swim.systems.flagellum.drag_lift.fit_drag_lift`)."""
    ex = res.extra
    v = res.values
    lines = [f"  setting: {ex['material']} at {ex['fraction']:.4g} omega_max ({ex['motor_speed_rad_s']:+.4g} rad/s, "
             f"direction {ex['direction']:+d}), filament {ex['links']} links, dt {ex['timestep_s']:.3g} s",
             f"  markers: {ex['markers']} at s = " + ", ".join(f"{s * 1e3:.4g}" for s in ex["arc_lengths_m"])
             + f" mm; {ex['frames']} frames over t = {ex['window_s'][0]:.4g}..{ex['window_s'][1]:.4g} s "
               f"(turns {ex['window_turns'][0]:.2f}..{ex['window_turns'][1]:.2f})"]
    for p in res.params:
        flag = "  (at a bound)" if p.name in res.at_bound else ""
        if p.name == "azimuth":
            lines.append(f"  {'azimuth':<8} {math.degrees(v['azimuth']):+.4g} deg{'':<10} "
                         f"{_ci(res, 'azimuth', 180 / math.pi)} deg{flag}")
        else:
            lines.append(f"  {p.name:<8} {v[p.name]:+.4g}{'':<14} {_ci(res, p.name)}{flag}")
    e = ex["errors_at_fit"]
    tipname = "tip" if e["last_marker_is_tip"] else "last marker"
    lines.append(f"  Table III-style errors at the fit: mean {e['mean_error_pct']:.3g} %, {tipname} "
                 f"{e['tip_error_pct']:.3g} % of {e['length_m'] * 1e3:.4g} mm (per marker: "
                 + ", ".join(f"{x:.2g}" for x in e["per_marker_error_pct"]) + " %)")
    r = ex["errors_at_rigid_start"]
    lines.append(f"  at 001's rigid start (1.1, -0.1): mean {r['mean_error_pct']:.3g} %, {tipname} "
                 f"{r['tip_error_pct']:.3g} %")
    if "table_ii" in ex:
        tb = ex["table_ii"]
        lines.append(f"  at Table II ({tb['fraction']:.2f} omega_max: cd {tb['cd']:g}, cl {tb['cl']:g}): mean "
                     f"{tb['errors']['mean_error_pct']:.3g} %, {tipname} {tb['errors']['tip_error_pct']:.3g} %")
    lines.append(f"  RMSE {res.rmse * 1e3:.3g} mm per coordinate; correlation(cd, cl) {res.corr[0, 1]:+.2f}; "
                 f"nfev {res.nfev}, {ex['simulations']} simulations ({ex['simulation_wall_s']:.1f} s), "
                 f"{len(res.starts)} starts (best: {res.best_start}), wall time {res.wall_time:.1f} s")
    for n in ex.get("notes", []):
        lines.append(f"  note: {n}")
    return lines


def run_drag_lift(args) -> int:
    """``prb-swim fit drag-lift SPEC MARKERS --out REC.json [--plot PNG] [--fraction F] [--direction +-1]
    [--links N] [--starts N] [--seed S] [--fix-azimuth] [--set ...]``."""
    spec_path = common.spec_of(args)
    starts = args.starts
    if starts is None or starts < 1:
        raise InputError(f"--starts: must be at least 1, got {starts}")
    frac = args.fraction
    if frac is not None and not (math.isfinite(frac) and frac > 0):
        raise InputError(f"--fraction: must be a positive number, got {frac}")
    direction = args.direction
    links = args.links
    if links is not None and links < 1:
        raise InputError(f"--links: must be at least 1, got {links}")
    plot = args.plot
    common.check_outputs(args.out, plot, args.report)
    cli_fit.check_report(args)
    overrides = list(args.set)
    md = drag_lift.read_markers(args.markers)              # bad data fails here, before any simulation
    spec = load_spec(spec_path, overrides)
    fit_az = not args.fix_azimuth
    res = drag_lift.fit_drag_lift(md, spec, fraction=frac, direction=direction, links=links, starts=starts,
                                  seed=args.seed, fit_azimuth=fit_az)
    argv = ["prb-swim", "fit", "drag-lift", spec_path, args.markers, "--out", args.out]
    argv += (["--plot", plot] if plot else []) + (["--fraction", repr(frac)] if frac is not None else [])
    argv += (["--direction", str(direction)] if direction is not None else [])
    argv += (["--links", str(links)] if links is not None else [])
    argv += ["--starts", str(starts), "--seed", str(args.seed)]
    argv += ["--fix-azimuth"] if not fit_az else []
    for item in overrides:
        argv += ["--set", item]
    prob = res.problem
    prov = provenance(data_path=args.markers, spec_path=spec_path, argv=argv, spec_data=prob.spec.raw)
    prov["overrides"] = overrides
    record = res.to_record(drag_lift.KIND, prov)
    common.say(args, f"fit drag-lift: {args.markers} with {spec.name} (static test)", *drag_lift_lines(res))
    if not res.success:
        raise InputError(f"{args.markers}: the fit did not converge ({res.message})")
    if plot:
        plots.plot_drag_lift_fit(res, plot)
    save_record(record, args.out)
    common.say(args, f"  wrote {args.out}" + (f" and {plot}" if plot else ""))
    cli_fit.write_report(args, record, res, plot=lambda p: plots.plot_drag_lift_fit(res, p),
                         title=f"fit drag-lift: {args.markers} with {spec.name}")
    return 0
