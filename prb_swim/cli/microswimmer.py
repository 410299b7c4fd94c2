"""``prb-swim microswimmer run | motor`` and ``prb-swim reproduce microswimmer-guidelines`` (002).

::

    prb-swim microswimmer run [SPEC] [--set KEY=VALUE ...] [--summary JSON] [--plot PNG] [--quiet]
    prb-swim microswimmer motor [SPEC] [--set KEY=VALUE ...] [--summary JSON] [--quiet]
    prb-swim reproduce microswimmer-guidelines [[LAW=]RESULTS.csv ...] [--out REPORT.md|TABLE3.csv]
                                               [--plot FIG8.png] [--workers N] [--quiet]

``SPEC`` is a swimmer spec (TOML; default: the built-in defaults, which ``models/microswimmer.toml``
spells out). Old spellings still work with a deprecation line: ``run --json X`` (now ``--summary X``),
``reproduce microswimmer-guidelines --results X`` (now the positional ``X``) and ``--csv X`` (now
``--out X.csv``). The motor design of another tail or target: ``microswimmer motor --set
compensator.kind='"pid"' --set compensator.bandwidth_hz=300 --set tail.mass=1e-7``.
"""
from __future__ import annotations

import argparse
import os
import sys

from prb_swim.cli import common
from prb_swim.core.errors import InputError
from prb_swim.engine import dcmotor
from prb_swim.media import microswimmer_plots
from prb_swim.scale import run_sweep
from prb_swim.systems.microswimmer import report, swimmer, theory

__all__ = ["register", "run", "motor", "reproduce_guidelines", "run_study", "DEFAULT_RESULTS"]

#: Where ``reproduce microswimmer-guidelines`` without RESULTS runs the shipped study (resumed if it exists).
DEFAULT_RESULTS = "microswimmer_results.csv"

_SPEC_HELP = "swimmer spec (TOML; default: the built-in defaults)"
#: the suffixes ``reproduce microswimmer-guidelines --out`` writes
_OUT_FORMATS = (".md", ".txt", ".csv")


def register(sub, parents) -> None:
    mw = sub.add_parser("microswimmer", help="the one-point-actuated microswimmer of 002")
    mw.set_defaults(_group_parser=mw)
    msub = mw.add_subparsers(dest="microswimmer_command", metavar="WHAT")

    r = msub.add_parser("run", help="simulate one design point (clamped thrust + slide speed runs); print the indices")
    common.add_spec(r, help=_SPEC_HELP)
    common.add_set(r)
    common.add_plot(r, "PNG: tracked motor angle, the tail's thrust and the head's path against time")
    common.add_summary(r, "write the indices (SI) as JSON")
    common.alias(r, "--json", "summary", "--summary JSON")
    common.add_quiet(r)
    r.set_defaults(func=run)

    m = msub.add_parser("motor", help="the DC motor and compensator design: margins, bandwidth, tracking")
    common.add_spec(m, help=_SPEC_HELP)
    common.add_set(m)
    common.add_summary(m, "write the motor, the rigid-tail load and the compensator (SI) as JSON")
    common.add_quiet(m)
    m.set_defaults(func=motor)

    g = parents["reproduce"].add_parser(
        "microswimmer-guidelines",
        help="002 Table 3: stiffness-distribution guidelines and the paper's trends from a microswimmer sweep")
    g.add_argument("results", nargs="*", metavar="[LAW=]RESULTS.csv",
                   help="results CSV of the microswimmer sweep (default: run the shipped study into "
                        f"{DEFAULT_RESULTS} first, resuming it); several as LAW=PATH (e.g. stokes=a.csv "
                        "rft=b.csv) compare the drag laws")
    g.add_argument("--results", dest="_results_option", action=_DeprecatedAppend, default=None,
                   new="the results file(s) as positional arguments", help=argparse.SUPPRESS)
    common.add_out(g, "also write the report (.md, .txt: markdown) or our Table 3 beside the paper's (.csv)",
                   formats=", ".join(_OUT_FORMATS))
    common.alias(g, "--csv", "_csv_out", "--out TABLE3.csv")
    common.add_plot(g, "PNG of 002 Fig. 8 from our results (the first drag law if there are several)")
    common.add_workers(g, "processes for the shipped study when no RESULTS is given (default 1: serial)")
    common.add_quiet(g)
    g.set_defaults(func=reproduce_guidelines)


class _DeprecatedAppend(argparse.Action):
    """An old repeatable option (``--results X --results Y``): appends, with a deprecation line."""

    def __init__(self, option_strings, dest, new: str = "", **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        common.deprecated(option_string, self.new)
        setattr(namespace, self.dest, (getattr(namespace, self.dest, None) or []) + [values])


def _note(args, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text, file=sys.stderr)


# ---------------------------------------------------------------------------------------------- run
def run(args) -> int:
    """``microswimmer run``: both runs of one design point, the indices printed (and --summary, --plot)."""
    common.check_outputs(args.summary, args.plot)
    sw = swimmer.load_swimmer(common.spec_of(args, required=False), args.set)
    tg = swimmer.tail_geometry(sw)
    k = swimmer.joint_stiffness(sw, tg)
    common.say(args, f"{sw.geometry} tail, {tg.length * 1e3:.3g} mm, {sw.tail_mass * 1e6:.4g} mg, {sw.distribution} k "
                     f"({k.min():.3g}..{k.max():.3g} N m/rad), {sw.drag} drag, {sw.frequency:g} Hz, "
                     f"A = {sw.amplitude_deg:g} deg")
    idx, clamped, slide, sw = swimmer.evaluate_runs(sw)   # on the cycle grid, extrapolated if asked
    common.say(args, f"  step {sw.timestep:.4g} s ({round(1 / (sw.frequency * sw.timestep))} a cycle), "
                     f"{f'implicit ({sw.implicit_scheme})' if sw.implicit_drag else 'explicit'} drag"
                     + (f"; indices extrapolated over {sw.timestep:.4g} / {2 * sw.timestep:.4g} s" if sw.extrapolate else ""))
    if args.plot:
        microswimmer_plots.plot_point(sw, clamped, slide, idx, args.plot)
        common.say(args, f"  wrote {args.plot}")
    lines = [f"  vx {idx['vx'] * 1e3:.5g} mm/s, fx {idx['fx'] * 1e6:.5g} uN, efficiency {idx['efficiency']:.5g}, "
             f"CoT_m {idx['cot_m']:.5g} J/m",
             f"  P_el {idx['p_elec'] * 1e6:.5g} uW, P_mech {idx['p_mech'] * 1e6:.5g} uW, "
             f"copper {idx['p_copper'] * 1e6:.5g} uW, tracking {idx['tracking_ratio']:.4f}, "
             f"tip amplitude {idx['tip_amplitude'] * 1e6:.4g} um"
             + (f", vx drift {idx['vx_drift']:.2g}" if "vx_drift" in idx else "")]
    common.say(args, *lines)
    if args.summary:
        common.write_output(args.summary, {"spec": sw.name, "geometry": sw.geometry, "distribution": sw.distribution,
                                           "frequency": sw.frequency, "drag": sw.drag, **idx})
        common.say(args, f"  wrote {args.summary}")
    return 0


# -------------------------------------------------------------------------------------------- motor
def motor(args) -> int:
    """``microswimmer motor``: the swimmer's motor, its rigid-tail load and the compensator designed for them."""
    common.check_outputs(args.summary)
    sw = swimmer.load_swimmer(common.spec_of(args, required=False), args.set)
    mot, tail, comp = swimmer.design(sw)
    common.say(args,
               f"motor: R {mot.R:g} ohm, L {mot.L:g} H, kt {mot.kt:g} N m/A, ke {mot.ke:g} V s/rad, "
               f"J {mot.J:g} kg m^2, b {mot.b:g} N m s/rad, V_max {mot.voltage_limit:g} V",
               f"load (rigid {sw.geometry} tail): J {tail.inertia:.4g} kg m^2, Stokes damping {tail.damping:.4g} N m s/rad",
               *dcmotor.report_lines(comp))
    if args.summary:
        common.write_output(args.summary, {"spec": sw.name, "motor": mot, "load": tail, "compensator": comp})
        common.say(args, f"  wrote {args.summary}")
    return 0


# ---------------------------------------------------------------------------------------- reproduce
def run_study(out: str = DEFAULT_RESULTS, workers: int = 1, args=None) -> str:
    """Run (or resume) the shipped 144-point study (:data:`prb_swim.systems.microswimmer.swimmer.STUDY`)
    into ``out`` on ``workers`` processes, a progress bar on stderr (none with ``--quiet``); returns
    ``out``."""
    with common.Progress(args, "microswimmer study", unit="point") as bar:
        def progress(done: int, total: int, note: str = "") -> None:
            if note:
                bar.note(note)
            bar(done, total)

        run_sweep(swimmer.STUDY, out, workers=workers, progress=progress)
    return out


def _sperm(rows) -> list:
    """The sperm numbers of the results' tails (the default swimmer under each drag law the results
    name, else the default law) at the results' frequencies."""
    ok = [r for r in rows if not r.get("error")]
    laws = report.drag_laws(ok) or [swimmer.SwimmerSpec().drag]
    geos = [g for g in swimmer.GEOMETRIES if any(r.get(report.GEOMETRY) == g for r in ok)]
    freqs = sorted({float(r[report.FREQUENCY]) for r in ok})
    rows = theory.sperm_numbers(None, drags=laws, geometries=geos, frequencies=freqs)
    if freqs:                                   # the distributions' linear theory at the extreme frequencies
        ends = (freqs[0], freqs[-1])
        dists = [d for d in report.CANDIDATES if any(r.get(report.DISTRIBUTION) == d for r in ok)]
        for r in rows:
            if r["frequency"] in ends:
                r["thrust"] = theory.distribution_thrust(r["sp"], dists)
    return rows


def reproduce_guidelines(args) -> int:
    """``reproduce microswimmer-guidelines``: prints the report; --out writes it (.md/.txt) or our
    Table 3 (.csv); --plot draws Fig. 8. Without RESULTS runs the shipped study first (:func:`run_study`)."""
    results = list(args.results or []) + list(args._results_option or [])
    out, csv_out = args.out, getattr(args, "_csv_out", None)
    suffix = os.path.splitext(out or "")[1].lower()
    if out and suffix not in _OUT_FORMATS:
        raise InputError(f"--out {out}: writes the report as markdown (.md, .txt) or our Table 3 as CSV (.csv), "
                         f"not {suffix or 'a file without a suffix'}")
    common.check_outputs(out, csv_out, args.plot)          # fail before a long sweep, not after
    if not results:
        results = [run_study(DEFAULT_RESULTS, workers=args.workers, args=args)]
    rep = report.reproduce(results)
    rep.text = report.report_text(rep.rows, sperm=_sperm(rep.rows), optimum=theory.optimum_sperm())
    if args.plot:
        microswimmer_plots.fig8(rep.rows, args.plot, drag=rep.drag)
    if out:
        common.write_output(out, rep.csv if suffix == ".csv" else rep.text)
    if csv_out:                                            # the deprecated --csv: our Table 3 whatever the suffix
        common.write_output(csv_out, rep.csv)
    common.say(args, rep.text)
    written = [p for p in (out, csv_out, args.plot) if p]
    if written:
        _note(args, f"wrote {' and '.join(written)}")
    return 0
