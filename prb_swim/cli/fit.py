"""``prb-swim fit deflection``: joint stiffness and damping from a released-strip trace.

::

    prb-swim fit deflection SPEC TRACE --out fits/NAME.json [--plot PNG] [--report FIT.html] [--video MP4]
                            [--truncate F] [--starts N] [--independent] [--set KEY=VALUE ...]
                            [--workers N] [--quiet]

``SPEC`` is the clamped strip's spec (TOML), ``TRACE`` the tracked tip (CSV: t [s], x, y[, z] [m]).
The old spellings still work for one release, with a deprecation line: ``fit deflection TRACE --spec
SPEC`` and ``--threads N`` (now ``--workers N``).

``--report FIT.html`` (on every ``fit`` command: :func:`add_report`, :func:`write_report`) writes the
self-contained HTML report of :mod:`prb_swim.media.fit_report`.
"""
from __future__ import annotations

import os

from prb_swim.cli import common
from prb_swim.core.errors import InputError
from prb_swim.core.records import provenance, save_record
from prb_swim.engine.spec import load_spec
from prb_swim.core.io import scratch_dir
from prb_swim.fitting import deflection
from prb_swim.fitting.fitter import FitResult, Parameter
from prb_swim.fitting.traces import deflection_signal, read_trace
from prb_swim.media.deflection_plots import plot_fit
from prb_swim.media.fit_report import write_fit_report

__all__ = ["register", "run_deflection", "report_lines", "add_report", "write_report", "check_report"]


def add_report(p, video: bool = True) -> None:
    """``--report FIT.html`` (and ``--video MP4``) of a ``fit`` command."""
    p.add_argument("--report", metavar="HTML", help="write a self-contained HTML report of the fit (data and fit, "
                                                    "residuals and their autocorrelation, parameters with bounds, "
                                                    "intervals and flags, correlations, starts, provenance)")
    if video:
        p.add_argument("--video", metavar="MP4", help="an H.264 MP4 (e.g. the tracked or side-by-side video) to "
                                                      "embed in the report")


def check_report(args) -> None:
    """Before any work: the report's video exists (the outputs' directories are checked with --out)."""
    video = getattr(args, "video", None)
    if video and not getattr(args, "report", None):
        raise InputError("--video: needs --report FIT.html (the video goes into the report)")
    if video and not os.path.isfile(video):
        raise InputError(f"--video: {video}: no such file")


def write_report(args, record, result=None, plot=None, title: str = "") -> None:
    """Write ``--report`` if asked: the record, the result, and the command's figure (``--plot``'s PNG,
    or ``plot(path)`` drawn into a temporary file)."""
    path = getattr(args, "report", None)
    if not path:
        return
    video = getattr(args, "video", None)
    if getattr(args, "plot", None) or plot is None:
        figs = [("data and fit (the command's --plot figure)", args.plot)] if getattr(args, "plot", None) else []
        write_fit_report(path, record, result, figures=figs, video=video, title=title)
    else:
        with scratch_dir(prefix="prb_report_") as tmp:
            png = os.path.join(tmp, "fit.png")
            plot(png)
            write_fit_report(path, record, result, figures=[("data and fit", png)], video=video, title=title)
    common.say(args, f"  wrote {path}")


def register(sub, parents) -> None:
    fsub = parents["fit"]
    fd = fsub.add_parser("deflection", help="joint stiffness and damping from a released-strip tip trace")
    common.add_spec(fd, help="spec of the clamped strip (TOML)")
    fd.add_argument("trace", nargs="?", default=None, metavar="TRACE",
                    help="CSV: t [s], x, y[, z] [m] tip coordinates (see README)")
    common.add_set(fd)
    common.add_out(fd, "fit record to write (fits/NAME.json)", required=True)
    common.add_plot(fd, "PNG of the measured against the fitted trace")
    add_report(fd)
    fd.add_argument("--truncate", type=float, default=0.8,
                    help="fit until the oscillation amplitude has fallen to this fraction (default 0.8)")
    fd.add_argument("--starts", type=int, default=4, help="multistart count (default 4)")
    fd.add_argument("--independent", action="store_true",
                    help="treat the residuals as independent (default: a time series; the intervals account "
                         "for their autocorrelation)")
    common.add_workers(fd, "N > 1: evaluate each Jacobian's simulations in one batched rollout on N threads "
                           "(the same fit; default 1: one simulation at a time)")
    common.alias(fd, "--threads", "workers", "--workers N", type=int)
    common.add_quiet(fd)
    fd.set_defaults(func=run_deflection)


def _spec_and_trace(args) -> tuple[str, str]:
    """(SPEC, TRACE) from ``SPEC TRACE`` or the deprecated ``TRACE --spec SPEC``."""
    pos, opt = args.spec, getattr(args, "_spec_option", None)
    if args.trace is None:
        if pos is None or opt is None:
            raise InputError("fit deflection: needs SPEC and TRACE (prb-swim fit deflection SPEC TRACE --out REC.json)")
        return opt, pos            # the old form: the one positional is the trace
    if opt is not None:
        raise InputError(f"two specs given: {pos} and --spec {opt}")
    return pos, args.trace


def run_deflection(args) -> int:
    """Fit, print the summary, write the record (and plot) only when all succeeded."""
    spec_path, trace_path = _spec_and_trace(args)
    frac = args.truncate
    if not (frac is not None and 0.0 < frac < 1.0):
        raise InputError(f"--truncate: must lie strictly between 0 and 1, got {frac}")
    if args.starts is None or args.starts < 1:
        raise InputError(f"--starts: must be at least 1, got {args.starts}")
    if args.workers is None or args.workers < 1:
        raise InputError(f"--workers: must be at least 1, got {args.workers}")
    common.check_outputs(args.out, args.plot, args.report)
    check_report(args)
    defl = deflection_signal(read_trace(trace_path))
    spec = load_spec(spec_path, args.set)
    threads = args.workers if args.workers > 1 else None
    res = deflection.fit_deflection(defl, spec, truncate=frac, starts=args.starts, threads=threads,
                                    correlated=not args.independent)
    if not res.success:
        raise InputError(f"{trace_path}: the fit did not converge ({res.message})")
    argv = ["prb-swim", "fit", "deflection", spec_path, trace_path, "--out", args.out]
    argv += (["--plot", args.plot] if args.plot else []) + ["--truncate", repr(frac), "--starts", str(args.starts)]
    argv += (["--report", args.report] if args.report else []) + (["--video", args.video] if args.video else [])
    argv += ["--independent"] if args.independent else []
    for item in args.set:
        argv += ["--set", item]
    prov = provenance(data_path=trace_path, spec_path=spec_path, argv=argv, spec_data=spec.raw)
    prov["overrides"] = list(args.set)
    record = res.to_record(deflection.KIND, prov)
    common.say(args, f"fit deflection: {trace_path} with {spec.name} ({spec.n_links} links, "
                     f"{spec.length * 1e3:.4g} mm)", *report_lines(res))
    if args.plot:
        plot_fit(res, args.plot)
    save_record(record, args.out)
    common.say(args, f"  wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    write_report(args, record, res, plot=lambda p: plot_fit(res, p),
                 title=f"fit deflection: {os.path.basename(trace_path)} with {spec.name}")
    return 0


def _fmt_ci(p: Parameter, res: FitResult) -> str:
    ci = res.ci95[p.name]
    if ci is None:
        return "95% CI not estimable"
    return f"95% CI [{ci[0]:.5g}, {ci[1]:.5g}]"


def report_lines(res: FitResult) -> list:
    """The CLI's summary of a deflection fit (values in mm and ms where that reads better)."""
    ex = res.extra
    meas, mode = ex["measured"], ex["model_first_mode"]
    lines = [f"  trace: {ex['trace_rows']} rows at {ex['trace_sample_rate_hz']:.4g} Hz; initial deflection "
             f"{meas['initial_deflection_m'] * 1e3:.4g} mm; measured f_d {meas['f_damped_hz']:.4g} Hz, "
             f"envelope decay {meas['decay_rate_per_s']:.4g} 1/s, {meas['periods']:.1f} periods",
             f"  window: t <= {ex['truncation_time_s'] * 1e3:.4g} ms (amplitude down to {ex['truncate_fraction']:g}), "
             f"{ex['window_samples']} samples x {1 if ex['components'] == 'transverse' else 2} components"]
    for p in res.params:
        val = res.values[p.name]
        unit = p.unit
        if p.name in ("initial_deflection",):
            body = f"{val * 1e3:.5g} mm"
            ci = res.ci95[p.name]
            cis = "" if ci is None else f"95% CI [{ci[0] * 1e3:.5g}, {ci[1] * 1e3:.5g}] mm"
        elif p.name == "rest_offset":
            body = f"{val * 1e3:+.4g} mm"
            ci = res.ci95[p.name]
            cis = "" if ci is None else f"95% CI [{ci[0] * 1e3:+.4g}, {ci[1] * 1e3:+.4g}] mm"
        elif p.name == "release_time":
            body = f"{val * 1e3:+.4g} ms"
            ci = res.ci95[p.name]
            cis = "" if ci is None else f"95% CI [{ci[0] * 1e3:+.4g}, {ci[1] * 1e3:+.4g}] ms"
        else:
            body = f"{val:.5g} {unit}"
            cis = _fmt_ci(p, res)
        flags = res.flags.get(p.name, ())
        flag = f"  [{', '.join(flags)}]" if flags else ""
        lines.append(f"  {p.name:<19} {body:<24} {cis}{flag}")
    lines.append(f"  model first mode: f_d {mode['f_damped']:.4g} Hz, zeta {mode['zeta']:.4g}, "
                 f"decay {mode['decay_rate']:.4g} 1/s")
    a0 = meas["initial_deflection_m"]
    lines.append(f"  RMSE {res.rmse * 1e3:.4g} mm ({res.rmse / a0 * 100:.3g} % of the initial deflection); "
                 f"nfev {res.nfev}, {ex['simulations']} simulations (dt {ex['timestep_s']:.3g} s), "
                 f"{len(res.starts)} starts (best: {res.best_start}), wall time {res.wall_time:.2f} s")
    info = res.interval_info or {}
    if info.get("method") == "wald-hac":
        lines.append(f"  intervals: residuals correlated over {info['bandwidth_samples']} frames (AR(1) "
                     f"{info['ar1_coefficient']:.2f}), {info['effective_samples']:.0f} effective of {res.n_data} "
                     f"residuals")
    for w in res.warnings:
        lines.append(f"  warning: {w}")
    return lines
