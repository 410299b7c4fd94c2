"""``prb-swim spine ...``, ``optimize spine``, ``fit gantry``: the bistable spine (003).

The spec is the first positional argument, the built-in ``models/bistable_spine.toml`` by default::

    prb-swim spine states    [SPEC] [--set K=V] [--out R.json] [--plot P.png]
    prb-swim spine threshold [SPEC] [--frequency HZ] [--tolerance-deg DEG] [--out R.json] [--plot P.png]
    prb-swim spine speed     [SPEC] [--out R.json] [--plot P.png]
    prb-swim spine sweep     [SPEC] [--lengths 0.18,0.20,...] [--workers N] [--out S.csv] [--plot P.png]
    prb-swim optimize spine  [SPEC] [--length-bounds LO HI] [--amplitude-bounds-deg LO HI]
                             [--max-simulations N] [--out R.json] [--plot P.png]
    prb-swim fit gantry SPEC SPEEDS.csv --out fits/NAME.json [--plot P.png]

``--set rod.joint_placement='"link_ends"'`` runs 003's own chain (equal links, a joint between
neighbours, the first link rigid with the servo) instead of ours (joints at element centres). Every
simulation checks the stable step first: a ``simulation.timestep`` above it is refused (exit 2, naming
the step needed; :func:`prb_swim.systems.spine.check_timestep`), never run into a wrong threshold.

``--spec SPEC`` (and ``fit gantry SPEEDS.csv --spec SPEC``) still work, with a deprecation line.
``spine sweep`` runs the lengths through :func:`prb_swim.scale.sweep.sweep` with the spine's sweep
evaluator (system ``spine``), so it reports the speed a sweep file does.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys

from prb_swim.cli import common
from prb_swim.cli import fit as cli_fit
from prb_swim.core.errors import InputError
from prb_swim.core.records import save_record
from prb_swim.engine.build import build
from prb_swim.engine.spec import parse_value
from prb_swim.media import spine_plots
from prb_swim.scale.sweep import sweep as run_table_sweep
from prb_swim.systems import registry, spine

__all__ = ["register", "run_spine", "run_optimize", "run_fit_gantry", "sweep_system", "EVALUATOR"]

#: The spine's sweep evaluator as an import string: what ``spine sweep`` runs until the registry
#: names the system "spine" (then the name is used).
EVALUATOR = "prb_swim.systems.spine:evaluate_point"

_PLOT_HELP = {"states": "PNG of the two mirror C states",
              "threshold": "PNG of the bisection's trials against servo amplitude",
              "speed": "PNG of the head's forward displacement and top-view path",
              "sweep": "PNG of speed against constraint length"}
_OUT_HELP = {"states": "write the result (JSON)", "threshold": "write the result (JSON)", "speed": "write the result (JSON)",
             "sweep": "write the table of speeds (constraint_length, speed, ...; CSV or JSON)"}


def register(sub, parents) -> None:
    fg = parents["fit"].add_parser("gantry", help="gantry friction from measured mean speeds at several "
                                                  "constraint lengths")
    common.add_spec(fg, help="spine spec (TOML), e.g. models/bistable_spine.toml")
    fg.add_argument("speeds", metavar="SPEEDS.csv",
                    help="CSV: constraint_length [m], speed [m/s] (one row per run)")
    common.add_set(fg)
    fg.add_argument("--out", required=True, metavar="PATH", help="fit record to write (fits/NAME.json)")
    common.add_plot(fg, "PNG of measured and simulated speeds")
    cli_fit.add_report(fg, video=False)
    common.add_quiet(fg)
    fg.set_defaults(func=run_fit_gantry)

    sp = sub.add_parser("spine", help="the bistable fiberglass spine of 003")
    ssub = sp.add_subparsers(dest="spine_command", metavar="WHAT")
    for name, hlp in (("states", "the two mirror C states with the servo held at zero"),
                      ("threshold", "smallest servo amplitude that snaps the spine through (bisection)"),
                      ("speed", "mean forward swimming speed (regression over a window)"),
                      ("sweep", "swimming speed against constraint length (CSV + PNG)")):
        q = ssub.add_parser(name, help=hlp)
        common.add_common(q, spec=spine.SPEC_PATH, out=_OUT_HELP[name], plot=_PLOT_HELP[name],
                          workers=name == "sweep")
        if name == "threshold":
            q.add_argument("--frequency", type=float, help="servo frequency [Hz] (default: the spec's)")
            q.add_argument("--tolerance-deg", type=float, default=1.0, help="bisection tolerance [deg]")
        if name == "sweep":
            q.add_argument("--lengths", default=",".join(f"{x:g}" for x in spine.DEFAULT_LENGTHS),
                           help="constraint lengths [m], comma-separated")
        q.set_defaults(func=run_spine)
    sp.set_defaults(_group_parser=sp)

    os_ = parents["optimize"].add_parser("spine", help="maximise spine speed over constraint length and "
                                                       "servo amplitude")
    common.add_common(os_, spec=spine.SPEC_PATH, out="write the result (JSON)",
                      plot="PNG of the evaluated designs (length x amplitude, coloured by speed)")
    os_.add_argument("--length-bounds", type=float, nargs=2, default=(0.18, 0.26), metavar=("LO", "HI"),
                     help="constraint length bounds [m]")
    os_.add_argument("--amplitude-bounds-deg", type=float, nargs=2, default=(80.0, 130.0), metavar=("LO", "HI"),
                     help="servo amplitude bounds [deg]")
    os_.add_argument("--max-simulations", type=int, default=40, help="simulation budget")
    os_.set_defaults(func=run_optimize)


# ------------------------------------------------------------------------------------------ helpers
def _spec(args) -> str:
    return common.spec_of(args, required=False) or spine.SPEC_PATH


def _result(r):
    """A result dataclass without its kept run (the trajectory is not part of the JSON)."""
    if dataclasses.is_dataclass(r) and any(f.name == "run" for f in dataclasses.fields(r)):
        return dataclasses.replace(r, run=None)
    return r


def _write(args, r) -> None:
    if getattr(args, "out", None):
        result = dataclasses.asdict(_result(r))
        result.pop("run", None)
        common.write_output(args.out, result)


def _check_out(path, allowed=(".json",)) -> None:
    """``--out`` must name one of the formats this command writes (checked before any work)."""
    if path and os.path.splitext(os.fspath(path))[1].lower() not in allowed:
        raise InputError(f"--out {path}: this command writes {' or '.join(allowed)} (format from the suffix)")


def sweep_system() -> str:
    """The ``system`` ``spine sweep`` gives :func:`prb_swim.scale.sweep.sweep`: "spine" once the
    registry has it, else the evaluator's import string (the same function)."""
    return "spine" if "spine" in registry.names() else EVALUATOR


def _lengths(text: str) -> list:
    try:
        return [float(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--lengths: not a comma-separated list of numbers: {text!r}") from None


# ------------------------------------------------------------------------------------------ spine
def states_lines(r) -> list:
    out = [f"bistable spine, servo held at zero ({spine.format_setting(r.setting)}; settled {r.settle_time:g} s)",
           "body frame: x from the servo towards the tail, y to the side; positions relative to the base [mm];",
           "the tip is pinned at the bar's end, the mid-length point shows the side"]
    for name, st in (("+ (left) ", r.plus), ("- (right)", r.minus)):
        out.append(f"  state {name}: tip ({st.tip[0] * 1e3:8.3f}, {st.tip[1] * 1e3:8.3f})  mid-length point "
                   f"({st.mid[0] * 1e3:8.3f}, {st.mid[1] * 1e3:8.3f})  max |y| {st.max_deflection * 1e3:.2f}  "
                   f"residual joint speed {st.rod_speed:.2g} rad/s")
        out.append(f"                 bar length error {st.constraint_error * 1e3:.4f} mm; "
                   f"off the static rest shape by {st.equilibrium_error * 1e3:.4f} mm")
    out.append(f"  mirror error: tip {r.tip_mirror_error:.3g} m, whole shape {r.shape_mirror_error:.3g} m; "
               f"{r.simulations} simulations")
    return out


def threshold_lines(r) -> list:
    return [f"snap-through threshold at {r.frequency:g} Hz ({spine.format_setting(r.setting)}): "
            f"{r.amplitude_deg:.2f} deg (bracket {r.bracket_deg[0]:.2f} .. {r.bracket_deg[1]:.2f} deg, "
            f"tolerance {r.tolerance_deg:g} deg)",
            "  trials: " + ", ".join(f"{t.amplitude_deg:.2f}{'*' if t.snapped else ''}" for t in r.trials)
            + "  (* = snapped)",
            f"  quasi-static fold (no dynamics): {r.static_fold_deg:.2f} deg; 003 reports 80 deg in simulation",
            f"  {r.simulations} simulations"]


def speed_lines(r) -> list:
    return [f"mean forward speed {r.speed * 1e3:.3f} mm/s (+- {r.stderr * 1e3:.2g} s.e.), lateral drift "
            f"{r.lateral * 1e3:.3f} mm/s; regression over {r.window[0]:g}..{r.window[1]:.4g} s",
            f"  constraint {r.constraint_length * 1e3:g} mm, amplitude {r.amplitude_deg:g} deg, "
            f"{r.frequency:g} Hz, gantry frictionloss {r.frictionloss:g} N, damping {r.damping:g} N s/m; "
            f"{r.snaps} snaps; {spine.format_setting(r.setting)}; 1 simulation"]


def sweep_lines(setting: dict, cols: dict, trend) -> list:
    out = [f"speed against constraint length ({spine.format_setting(setting)}):",
           f"  {'length [mm]':>11} {'speed [mm/s]':>12} {'s.e.':>6} {'lateral [mm/s]':>14} {'snaps':>5}"]
    for L, v, se, lat, n in zip(cols["constraint_length"], cols["speed"], cols["speed_stderr"],
                                cols["lateral_speed"], cols["snaps"]):
        out.append(f"  {L * 1e3:11.1f} {v * 1e3:12.3f} {se * 1e3:6.2f} {lat * 1e3:14.3f} {int(n):5d}")
    if trend.shorter_is_faster:
        how = "shorter constraints swim faster (as in 003)" + ("" if trend.monotone else
                                                                ", on the whole but not monotonically")
    else:
        how = "shorter constraints do NOT swim faster (003 found they do)"
    out.append(f"  least-squares slope {trend.slope * 1e3:.4g} mm/s per m ({trend.slope:.4g} mm/s per mm); "
               f"speed at the shortest / longest = {trend.ratio:.3f}: {how}")
    out.append(f"  {len(cols['speed'])} simulations")
    return out


def spine_sweep(spec: str, overrides: list, lengths: list, workers: int = 1) -> tuple:
    """(setting, columns): the speeds at ``lengths`` [m] by :func:`prb_swim.scale.sweep.sweep` with
    the spine's evaluator, as the columns ``spine sweep --out`` writes (``--set`` overrides become
    the sweep's fixed values). A failed point raises InputError naming its length."""
    base = spine.load(spec, overrides)
    lengths = spine.check_lengths(base, lengths)
    fixed = {}
    for item in overrides:
        key, _, text = item.partition("=")
        fixed[key.strip()] = parse_value(text.strip())
    table = run_table_sweep(spec, {"length_constraint.length": lengths}, list(spine.METRICS),
                            system=sweep_system(), fixed=fixed or None, workers=workers, name="spine_sweep")
    for row in table.failed:
        raise InputError(f"constraint length {row['length_constraint.length']:g} m: {row['error']}")
    n = len(table)
    cols = {"constraint_length": [float(x) for x in table["length_constraint.length"]],
            "speed": [float(x) for x in table["speed"]], "lateral_speed": [float(x) for x in table["lateral"]],
            "speed_stderr": [float(x) for x in table["stderr"]], "snaps": [int(x) for x in table["snaps"]],
            "power": [float(x) for x in table["power"]],
            "amplitude_deg": [math.degrees(base.motor.amplitude)] * n, "frequency": [base.motor.frequency] * n,
            "frictionloss": [base.mount.frictionloss] * n}
    return spine.setting_of(build(base)), cols


def run_spine(args) -> int:
    """``prb-swim spine states|threshold|speed|sweep [SPEC] [--out FILE] [--plot PNG]``: states ->
    :func:`~prb_swim.media.spine_plots.plot_states`, threshold -> ``plot_threshold``, speed ->
    ``plot_speed``, sweep -> ``plot_sweep``. Outputs are written once everything has succeeded,
    the plot first (no result file without its plot)."""
    cmd = args.spine_command
    spec = _spec(args)
    ov = list(args.set or ())
    out, plot = getattr(args, "out", None), getattr(args, "plot", None)
    common.check_outputs(out, plot)
    _check_out(out, (".csv", ".json") if cmd == "sweep" else (".json",))
    if cmd == "states":
        r = spine.states(spec, ov)
        common.say(args, *states_lines(r))
        if plot:
            spine_plots.plot_states(r, plot, spec, ov)
        _write(args, r)
        return 0
    if cmd == "threshold":
        r = spine.threshold(spec, ov, frequency=args.frequency, tolerance_deg=args.tolerance_deg)
        common.say(args, *threshold_lines(r))
        if plot:
            spine_plots.plot_threshold(r, plot)
        _write(args, r)
        return 0
    if cmd == "speed":
        r = spine.speed(spec, ov, keep_run=bool(plot))
        common.say(args, *speed_lines(r))
        if plot:
            spine_plots.plot_speed(r, plot, spec, ov)
        _write(args, r)
        return 0
    if cmd == "sweep":
        setting, cols = spine_sweep(spec, ov, _lengths(args.lengths), workers=getattr(args, "workers", 1))
        trend = spine.length_trend(cols["constraint_length"], cols["speed"])
        common.say(args, *sweep_lines(setting, cols, trend))
        if plot:
            spine_plots.plot_sweep(cols["constraint_length"], cols["speed"], plot, stderr=cols["speed_stderr"],
                                   trend=trend)
        if out:
            common.write_output(out, cols)
        return 0
    raise InputError(f"unknown spine command {cmd!r}")


# ----------------------------------------------------------------------------------- optimize spine
def optimize_lines(r) -> list:
    return [f"optimum: constraint length {r.length * 1e3:.2f} mm, amplitude {r.amplitude_deg:.2f} deg -> "
            f"{r.speed * 1e3:.3f} mm/s",
            f"  bounds: length {r.bounds['length'][0] * 1e3:g}..{r.bounds['length'][1] * 1e3:g} mm, amplitude "
            f"{r.bounds['amplitude_deg'][0]:g}..{r.bounds['amplitude_deg'][1]:g} deg; {r.method}",
            f"  {r.simulations} simulations (budget {r.budget}); {r.message}"]


def run_optimize(args) -> int:
    """``prb-swim optimize spine [SPEC] [--out JSON] [--plot PNG]`` (the plot: ``plot_optimize``)."""
    out, plot = getattr(args, "out", None), getattr(args, "plot", None)
    common.check_outputs(out, plot)
    _check_out(out)
    with common.Progress(args, "optimize spine", unit="sim") as progress:
        r = spine.optimize(_spec(args), list(args.set or ()), tuple(args.length_bounds),
                           tuple(args.amplitude_bounds_deg), args.max_simulations, progress=progress)
    common.say(args, *optimize_lines(r))
    if plot:
        spine_plots.plot_optimize(r, plot)
    _write(args, r)
    return 0


# -------------------------------------------------------------------------------------- fit gantry
def gantry_lines(fit) -> list:
    out = [f"gantry {fit.parameter} calibration ({spine.format_setting(fit.setting)}):",
           f"  {'length [mm]':>11} {'runs':>4} {'measured [mm/s]':>16} {fit.parameter + ' [' + fit.unit + ']':>18} "
           f"{'95 % CI':>19} {'sims':>4}"]
    for x in fit.per_length:
        ci = f"{x.ci95[0]:.4f}..{x.ci95[1]:.4f}" if x.ci95 else "-"
        out.append(f"  {x.constraint_length * 1e3:11.1f} {x.runs:4d} {x.measured_mean * 1e3:9.3f} +- "
                   f"{x.measured_std * 1e3:4.2f} {x.value:18.5f} {ci:>19} {x.simulations:4d}")
    out.append(f"  average {fit.value:.5f} {fit.unit}, spread (s.d. over lengths) {fit.spread:.5f}, 95 % CI "
               f"{fit.ci95[0]:.5f}..{fit.ci95[1]:.5f}; rmse of the runs at the average {fit.rmse * 1e3:.3f} mm/s")
    out.append(f"  {fit.simulations} simulations; 003's calibrated value: 0.090685951")
    return out


def run_fit_gantry(args) -> int:
    """``prb-swim fit gantry SPEC SPEEDS.csv --out REC.json [--plot PNG]`` (old spelling
    ``fit gantry SPEEDS.csv --spec SPEC``): fit, print, then write the plot and the record."""
    common.check_outputs(args.out, args.plot, args.report)
    meas = spine.read_speeds(args.speeds)       # bad data fails here, before any simulation
    spec_path = common.spec_of(args)
    base = spine.load(spec_path, list(args.set or ()))
    with common.Progress(args, "fit gantry", unit="length") as progress:
        fit = spine.fit_gantry(meas, base, progress=progress)
    rec = spine.gantry_record(fit, data_path=args.speeds, spec_path=spec_path, spec_data=base.raw,
                              argv=["prb-swim"] + sys.argv[1:])
    common.say(args, *gantry_lines(fit))
    if args.plot:                               # outputs last, once everything has succeeded
        spine_plots.plot_gantry(fit, meas, args.plot)
    save_record(rec, args.out)
    common.say(args, f"  wrote {args.out}")
    cli_fit.write_report(args, rec, None, plot=lambda p: spine_plots.plot_gantry(fit, meas, p),
                         title=f"fit gantry: {args.speeds}")
    return 0
