"""The gantry calibration of the spine (003 Sec. 3): measured mean speeds -> the slides' friction.

003 calibrated "the x and y-axis friction constants of the simulated gantry" to the measured mean
speeds at several constraint lengths and reports the average. Here each length is one bounded
least-squares fit (:func:`prb_swim.fitting.fitter.fit`, the generic fitter every identification
uses) of the slides' ``frictionloss`` [N] (or ``damping`` [N s/m]): residuals = the simulated mean
speed (:func:`~.dynamics.speed`) minus each measured run's speed, so the fit matches the runs' mean
and its 95 % interval is the fitter's (t quantile with runs - 1 degrees of freedom, from the
Jacobian: d speed / d friction). The speed need not be monotone in the friction (in the complete
setting it rises before it falls), so each fit starts at the crossing of the measured mean that a
bracketing search from the spec's value finds (as 003's per-length root finds did). The calibrated value is the average over the lengths; its interval
mean +- t(0.975, n-1) spread / sqrt(n) over the n lengths.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.records import FitRecord, Param, provenance
from prb_swim.core.tables import read_table
from prb_swim.engine.build import build
from prb_swim.fitting.fitter import Parameter, fit, t_quantile
from prb_swim.systems.spine.dynamics import Counter, speed
from prb_swim.systems.spine.statics import load, setting_of

__all__ = ["SPEED_COLUMNS", "read_speeds", "LengthFit", "GantryFit", "fit_gantry", "gantry_record",
           "synthesize_speeds"]

SPEED_COLUMNS = ("constraint_length", "speed")


def read_speeds(path) -> dict:
    """Measured mean speeds: a CSV (:func:`prb_swim.core.tables.read_table`) with a header holding
    ``constraint_length`` [m] and ``speed`` [m/s] (one row per run; other columns are ignored; ``#``
    lines are comments; the column names are matched without regard to case).

    Returns {constraint_length: (n,) speeds}, lengths in ascending order. Raises InputError naming
    the problem (missing file or column, non-numeric, NaN, non-positive values, fewer than two
    lengths)."""
    path = os.fspath(path)
    t = read_table(path, what="speed table")
    names = {n.lower(): n for n in t.names}
    for c in SPEED_COLUMNS:
        if c not in names:
            raise InputError(f"{path}: missing column {c!r} (header: {', '.join(t.names)})")
    lengths, speeds = t[names["constraint_length"]], t[names["speed"]]
    out: dict = {}
    for n, (L, v) in enumerate(zip(lengths, speeds), start=1):
        if L <= 0:
            raise InputError(f"{path}: data row {n}: constraint_length must be positive [m], got {L:g}")
        if v <= 0:
            raise InputError(f"{path}: data row {n}: speed must be positive [m/s] (forward), got {v:g}")
        out.setdefault(round(float(L), 9), []).append(float(v))
    if len(out) < 2:
        raise InputError(f"{path}: needs speeds at two or more constraint lengths (got {len(out)}); "
                         "the calibration fits each length and averages")
    return {L: np.array(out[L]) for L in sorted(out)}


@dataclass
class LengthFit:
    constraint_length: float
    runs: int
    measured_mean: float
    measured_std: float      # run-to-run (ddof 1; nan for one run)
    value: float             # the friction reproducing the measured mean
    ci95: tuple | None       # the fitter's 95 % interval (None for one run: no degrees of freedom)
    slope: float             # d speed / d friction at the fit [m/s per unit] (the fitter's Jacobian)
    simulations: int
    stderr: float | None = None  # the fitter's standard error of ``value``


@dataclass
class GantryFit:
    parameter: str           # "frictionloss" [N] or "damping" [N s/m] of the gantry slides
    unit: str
    value: float             # the average over lengths (003's calibrated value)
    spread: float            # standard deviation of the per-length values (ddof 1)
    ci95: tuple              # mean +- t(0.975, n-1) spread / sqrt(n)
    per_length: list         # LengthFit
    simulated_at_value: dict # length -> simulated speed at the averaged value
    rmse: float              # measured runs against the simulation at the averaged value [m/s]
    cost: float
    simulations: int
    bounds: tuple
    setting: dict = field(default_factory=dict)


def _bracket(model_speed, f0: float, lo: float, hi: float, target: float, L: float, unit: str) -> tuple:
    """(a, b) in [lo, hi] with model_speed(a) > target >= model_speed(b), searched from ``f0`` (more
    friction while too fast, less while too slow). The speed need not be monotone in the friction
    (the complete setting's rises before it falls), so the fit starts at the crossing found here,
    the one nearest the spec's value, rather than in whatever basin a least-squares step finds."""
    def g(f):
        return model_speed(f) - target

    a = min(max(f0, lo), hi)
    if g(a) > 0:                                   # too fast: more friction
        b = a
        while g(b) > 0:
            if b >= hi:
                raise InputError(f"constraint length {L:g} m: the model is faster than the measured "
                                 f"{target:.4g} m/s for every friction up to {hi:g} {unit}")
            a, b = b, min(hi, max(2.0 * b, b + 0.02 * (hi - lo)))
    else:                                          # too slow: less friction
        b = a
        while g(a) <= 0:
            if a <= lo:
                raise InputError(f"constraint length {L:g} m: the measured {target:.4g} m/s exceeds the "
                                 f"model's speed with no friction ({model_speed(lo):.4g} m/s)")
            b, a = a, (lo if a < 0.05 * (hi - lo) + lo else 0.5 * a)
    return a, b


def _fit_length(base, L: float, runs: np.ndarray, parameter: str, unit: str, f0: float, lo: float, hi: float,
                rtol: float, counter: Counter) -> LengthFit:
    """One constraint length: the friction whose simulated speed best matches the runs (least squares
    from the secant point of the bracket of the crossing, within the bounds [lo, hi])."""
    n0 = counter.n
    cache: dict = {}

    def model_speed(f: float) -> float:
        f = float(f)
        if f not in cache:
            cache[f] = speed(base, length=L, counter=counter, **{parameter: f}).speed
        return cache[f]

    def residual(v):
        return model_speed(v[parameter]) - runs

    target = float(np.mean(runs))
    a, b = _bracket(model_speed, f0, lo, hi, target, L, unit)
    ga, gb = model_speed(a) - target, model_speed(b) - target
    x0 = a + (b - a) * ga / (ga - gb)              # the secant estimate of the crossing
    res = fit(residual, [Parameter(parameter, unit, lo, hi, x0=min(max(x0, lo), hi))], starts=1,
              merge_radius=None, xtol=rtol, ftol=1e-8, gtol=1e-12, diff_step=1e-3 * (hi - lo))
    value = float(res.values[parameter])
    gap = model_speed(value) - target
    if parameter in res.at_bound and abs(gap) > 1e-3 * abs(target):
        raise InputError(f"constraint length {L:g} m: the fit of {parameter} ended on its bound {value:g} {unit} "
                         f"with the model {gap * 1e3:+.3g} mm/s off the measured {target:.4g} m/s")
    n = len(runs)
    ci = res.ci95[parameter]
    return LengthFit(constraint_length=L, runs=n, measured_mean=target,
                     measured_std=float(np.std(runs, ddof=1)) if n > 1 else float("nan"), value=value,
                     ci95=None if ci is None else (float(ci[0]), float(ci[1])), slope=float(res.jac[0, 0]),
                     simulations=counter.n - n0, stderr=res.stderr[parameter])


def fit_gantry(data, spec=None, overrides=(), parameter: str = "frictionloss", bounds=(0.0, 2.0),
               rtol: float = 1e-3, validate: bool = True, progress=None) -> GantryFit:
    """Calibrate the gantry friction to measured mean speeds (003 Sec. 3).

    For each constraint length, a bounded one-parameter least-squares fit
    (:func:`prb_swim.fitting.fitter.fit`, started at the crossing bracketed from the spec's value)
    of the slides' ``parameter``
    ("frictionloss" [N], the default, or "damping" [N s/m]) makes the simulated mean speed
    (:func:`~.dynamics.speed`) match the measured runs (their mean); the calibrated value is the
    average over the lengths, its spread their standard deviation. ``data``: a CSV path
    (:func:`read_speeds`) or {length [m]: (n,) speeds [m/s]}. ``rtol``: the fit's relative step
    tolerance. ``progress(done, total, note)`` is called after each length."""
    if parameter not in ("frictionloss", "damping"):
        raise InputError(f"parameter must be 'frictionloss' or 'damping', got {parameter!r}")
    unit = "N" if parameter == "frictionloss" else "N s/m"
    meas = read_speeds(data) if isinstance(data, (str, os.PathLike)) else {float(k): np.asarray(v, float)
                                                                          for k, v in data.items()}
    if len(meas) < 2:
        raise InputError("the gantry fit needs measured speeds at two or more constraint lengths")
    base = load(spec, overrides)
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo < hi:
        raise InputError(f"friction bounds: need LO < HI, got {lo:g} {hi:g}")
    for L in meas:
        if not 0 < L < base.length:
            raise InputError(f"constraint length {L:g} m must lie in (0, {base.length:g}) m")
    f_spec = getattr(base.mount, parameter)
    f0 = f_spec if lo < f_spec < hi else lo + 0.05 * (hi - lo)
    counter = Counter()
    per = []
    for i, (L, runs) in enumerate(meas.items()):
        per.append(_fit_length(base, L, np.asarray(runs, float), parameter, unit, f0, lo, hi, rtol, counter))
        if progress is not None:
            progress(i + 1, len(meas), f"{L * 1e3:g} mm: {per[-1].value:.4g} {unit}")
    vals = np.array([p.value for p in per])
    mean = float(vals.mean())
    spread = float(vals.std(ddof=1))
    half = float(t_quantile(0.975, len(vals) - 1) * spread / math.sqrt(len(vals)))
    sim, resid = {}, []
    if validate:
        for L, runs in meas.items():
            sim[L] = speed(base, length=L, counter=counter, **{parameter: mean}).speed
            resid.extend(list(runs - sim[L]))
    resid = np.array(resid)
    rmse = float(np.sqrt(np.mean(resid ** 2))) if resid.size else float("nan")
    return GantryFit(parameter=parameter, unit=unit, value=mean, spread=spread, ci95=(mean - half, mean + half),
                     per_length=per, simulated_at_value=sim, rmse=rmse,
                     cost=float(0.5 * np.sum(resid ** 2)) if resid.size else float("nan"),
                     simulations=counter.n, bounds=(lo, hi), setting=setting_of(build(base)))


def gantry_record(fit: GantryFit, data_path=None, spec_path=None, spec_data=None, argv=None) -> FitRecord:
    """The fit as a :class:`prb_swim.core.records.FitRecord` (kind "gantry")."""
    n = len(fit.per_length)
    p = Param(name=fit.parameter, value=fit.value, unit=fit.unit, bounds=fit.bounds, ci95=fit.ci95,
              stderr=fit.spread / math.sqrt(n))
    stats = {"cost": fit.cost, "rmse": fit.rmse, "nfev": fit.simulations, "status": 1,
             "message": f"per-length least-squares fits (prb_swim.fitting.fitter.fit) averaged over {n} lengths",
             "n_data": int(sum(x.runs for x in fit.per_length)), "n_lengths": n, "spread": fit.spread}
    extra = {"spec_key": f"mount.{fit.parameter}",
             "method": "003 Sec. 3: per constraint length, a bounded least-squares fit (prb_swim.fitting.fitter.fit) "
                       "of the simulated mean speed to the measured runs (their mean); the calibrated value is "
                       "the average over lengths; ci95 = mean +- t(0.975, n-1) spread / sqrt(n)",
             "per_length": [{"constraint_length": x.constraint_length, "runs": x.runs,
                             "measured_mean": x.measured_mean, "measured_std": x.measured_std,
                             "value": x.value, "ci95": None if x.ci95 is None else list(x.ci95),
                             "stderr": x.stderr, "slope": x.slope, "simulations": x.simulations,
                             "simulated_at_value": fit.simulated_at_value.get(x.constraint_length)}
                            for x in fit.per_length],
             "setting": fit.setting}
    return FitRecord(kind="gantry", parameters={fit.parameter: p}, statistics=stats,
                     provenance=provenance(data_path=data_path, spec_path=spec_path, argv=argv, spec_data=spec_data),
                     extra=extra)


def synthesize_speeds(spec=None, overrides=(), lengths=(0.18, 0.20, 0.22, 0.24, 0.26), runs: int = 4,
                      frictionloss: float = 0.06, noise: float = 0.05, seed: int = 0) -> dict:
    """Synthetic 'measured' speeds: the model's mean speed at each length [m] with the gantry friction
    ``frictionloss`` [N], times (1 + noise * N(0, 1)) per run (seeded). Returns {length: (runs,) speeds}."""
    base = load(spec, overrides)
    rng = np.random.default_rng(seed)
    out = {}
    for L in lengths:
        v = speed(base, length=L, frictionloss=frictionloss).speed
        out[float(L)] = v * (1.0 + noise * rng.standard_normal(runs))
    return out
