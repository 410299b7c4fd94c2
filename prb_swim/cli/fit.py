"""``prb-swim fit deflection``: joint stiffness and damping from a released-strip trace.

::

    prb-swim fit deflection SPEC TRACE --out fits/NAME.json [--plot PNG] [--truncate F] [--starts N]
                            [--set KEY=VALUE ...] [--workers N] [--quiet]

``SPEC`` is the clamped strip's spec (TOML), ``TRACE`` the tracked tip (CSV: t [s], x, y[, z] [m]).
The old spellings still work for one release, with a deprecation line: ``fit deflection TRACE --spec
SPEC`` and ``--threads N`` (now ``--workers N``).
"""
from __future__ import annotations

from prb_swim.cli import common
from prb_swim.core.errors import InputError
from prb_swim.core.records import provenance, save_record
from prb_swim.engine.spec import load_spec
from prb_swim.fitting import deflection
from prb_swim.fitting.fitter import FitResult, Parameter
from prb_swim.fitting.traces import deflection_signal, read_trace
from prb_swim.media.deflection_plots import plot_fit

__all__ = ["register", "run_deflection", "report_lines"]


def register(sub, parents) -> None:
    fsub = parents["fit"]
    fd = fsub.add_parser("deflection", help="joint stiffness and damping from a released-strip tip trace")
    common.add_spec(fd, help="spec of the clamped strip (TOML)")
    fd.add_argument("trace", nargs="?", default=None, metavar="TRACE",
                    help="CSV: t [s], x, y[, z] [m] tip coordinates (see README)")
    common.add_set(fd)
    common.add_out(fd, "fit record to write (fits/NAME.json)", required=True)
    common.add_plot(fd, "PNG of the measured against the fitted trace")
    fd.add_argument("--truncate", type=float, default=0.8,
                    help="fit until the oscillation amplitude has fallen to this fraction (default 0.8)")
    fd.add_argument("--starts", type=int, default=4, help="multistart count (default 4)")
    common.add_workers(fd, "N > 1: evaluate each residual with its Jacobian points in one batched rollout "
                           "on N threads (same fit, faster; default 1: one simulation at a time)")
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
    common.check_outputs(args.out, args.plot)
    defl = deflection_signal(read_trace(trace_path))
    spec = load_spec(spec_path, args.set)
    threads = args.workers if args.workers > 1 else None
    res = deflection.fit_deflection(defl, spec, truncate=frac, starts=args.starts, threads=threads)
    if not res.success:
        raise InputError(f"{trace_path}: the fit did not converge ({res.message})")
    argv = ["prb-swim", "fit", "deflection", spec_path, trace_path, "--out", args.out]
    argv += (["--plot", args.plot] if args.plot else []) + ["--truncate", repr(frac), "--starts", str(args.starts)]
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
        flag = "  (at a bound)" if p.name in res.at_bound else ""
        lines.append(f"  {p.name:<19} {body:<24} {cis}{flag}")
    lines.append(f"  model first mode: f_d {mode['f_damped']:.4g} Hz, zeta {mode['zeta']:.4g}, "
                 f"decay {mode['decay_rate']:.4g} 1/s")
    a0 = meas["initial_deflection_m"]
    lines.append(f"  RMSE {res.rmse * 1e3:.4g} mm ({res.rmse / a0 * 100:.3g} % of the initial deflection); "
                 f"nfev {res.nfev}, {ex['simulations']} simulations (dt {ex['timestep_s']:.3g} s), "
                 f"{len(res.starts)} starts (best: {res.best_start}), wall time {res.wall_time:.2f} s")
    return lines
