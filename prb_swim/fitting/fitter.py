"""Generic bounded nonlinear least squares with multistart and confidence intervals.

Every identification in prb_swim (joint stiffness and damping from a deflection trace, gantry
friction, drag coefficients...) is the same problem: parameters with units and bounds, a residual
vector, and the values that minimise its sum of squares, with their uncertainty. A new fit names
its parameters and writes a residual; this module does the rest::

    >>> from prb_swim.fitting.fitter import Parameter, fit

    >>> params = [Parameter("a", "m", 0.0, 1.0, x0=0.5),
    ...           Parameter("b", "1/s", 1e-3, 1e3, x0=1.0, log=True)]
    >>> res = fit(lambda v: v["a"] * np.exp(-v["b"] * t) - y, params, starts=4, seed=0)
    >>> res.values["b"], res.ci95["b"], res.rmse
    >>> record = res.to_record("decay", provenance(...))

Method
------
* ``scipy.optimize.least_squares`` (trust-region reflective, bounds, ``x_scale``), on internal
  coordinates z: z = ln(value) for ``log=True`` parameters (positive, scale-free; bounds must be
  positive), z = value otherwise. Linear parameters are scaled by their bound span.
* Several deterministic starts: start 0 is each parameter's ``x0``; the others are a seeded Latin
  hypercube inside the bounds (in z), for the parameters with ``scatter=True``. The start with the
  lowest cost wins; all are reported.
* Confidence intervals from the Jacobian J (in z) at the optimum: cov_z = s^2 (J^T J)^-1 with
  s^2 = sum(r^2) / (m - n), the 95 % interval z +- t_{0.975, m-n} sqrt(cov_z), mapped back
  (exp for log parameters, which makes those intervals asymmetric and always positive). The
  standard error of a log parameter is the delta-method value * sd(z). A rank-deficient J gives
  None for the parameters it cannot determine.
* Residuals correlated in time (``time_index`` given: the sample of each residual element): the
  sandwich covariance with the residuals' own autocorrelation and the effective degrees of freedom
  (:mod:`prb_swim.fitting.intervals`, "wald-hac").
* Bounds (``intervals="auto"``): a parameter whose linearised interval leaves its bounds, or that
  ends on a bound, gets a profile-likelihood interval inside the bounds (one-sided on a bound);
  ``intervals="profile"`` profiles every parameter, ``"wald"`` none (ends clipped to the bounds).
  Every interval lies inside the bounds; ``flags`` say where one was cut or is one-sided, and
  ``warnings`` name poorly determined or strongly correlated parameters.

Batched evaluations
-------------------
The forward-difference Jacobian needs n residuals at once (one per parameter), and the screening
of starts (``refine``) one per start. Given an ``evaluate_many(list of values) -> list of residual
arrays`` hook (``fit(..., evaluate_many=f)``, or a residual that has an ``evaluate_many``
attribute, or a bound method whose object has one), or ``workers=N`` (a process pool mapping a
picklable residual), those points are evaluated in one call instead of one at a time: SciPy's own
finite-difference rule builds the points (``least_squares(workers=...)``, SciPy >= 1.16), so the
Jacobian, the iterates and the result are the serial fit's. With ``speculative=True`` every
residual evaluation also evaluates the Jacobian points at that point in the same call (one round
instead of two when the workers outnumber the parameters; the points of a rejected step are wasted
and counted in ``nfev``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from prb_swim.core.pool import Pool, check_workers
from prb_swim.core.records import FitRecord, Param, at_bound
from prb_swim.fitting import intervals as ivl


#: a start whose next Gauss-Newton step lands this many standard errors (every coordinate) from an
#: optimum already found, at a higher cost, is merged into it (see ``merge_radius``)
LANDING_RADIUS = 3.0
#: a local solve whose Gauss-Newton step left is below this many standard errors takes that step with
#: one residual and stops (the Jacobian it keeps for the intervals is the one before the step);
#: the point it reaches is off the optimum by the step's quadratic error, under 1 % of a standard
#: error in a problem this close to linear
TAKE_STEP = 0.5
#: at most this many chord steps (one residual each, the best optimum's Jacobian) test whether a later
#: start lies in a basin already found, before its own local solve
CHORD_STEPS = 3


@dataclass(frozen=True)
class Parameter:
    """A parameter to identify.

    Attributes:
        name: key in the values dict passed to the residual. unit: SI unit string (for records).
        lower, upper: bounds (``-inf``/``inf`` allowed for linear parameters; log parameters need
            0 < lower < upper < inf).
        x0: the first start.
        log: fit ln(value) instead of value (for positive, scale-like quantities).
        scatter: include this parameter in the multistart Latin hypercube (False: every start
            uses ``x0``; for nuisance parameters whose start is known well).
    """

    name: str
    unit: str
    lower: float
    upper: float
    x0: float
    log: bool = False
    scatter: bool = True

    def __post_init__(self):
        if not self.lower < self.upper:
            raise ValueError(f"parameter {self.name}: lower bound {self.lower} must be below upper {self.upper}")
        if self.log and not (self.lower > 0 and math.isfinite(self.upper)):
            raise ValueError(f"parameter {self.name}: a log parameter needs 0 < lower < upper < inf")
        if not self.lower <= self.x0 <= self.upper:
            raise ValueError(f"parameter {self.name}: x0 = {self.x0} lies outside [{self.lower}, {self.upper}]")

    def to_internal(self, v: float) -> float:
        return math.log(v) if self.log else float(v)

    def from_internal(self, z: float) -> float:
        return math.exp(z) if self.log else float(z)

    @property
    def internal_bounds(self) -> tuple:
        if self.log:
            return math.log(self.lower), math.log(self.upper)
        return float(self.lower), float(self.upper)


@dataclass
class StartResult:
    """One local solve of the multistart: where it began and ended."""

    x0: dict
    values: dict
    cost: float
    nfev: int
    status: int
    message: str
    failed: str = ""


@dataclass
class FitResult:
    """The outcome of :func:`fit`.

    Attributes:
        params: the :class:`Parameter` list. values, stderr, ci95: dicts by name (stderr and ci95
            entries are None where the Jacobian cannot determine a parameter).
        cost: 0.5 * sum(r^2) at the optimum. rmse: sqrt(mean(r^2)). n_data: len(r). dof: m - n.
        nfev: residual evaluations over all starts. status, message: the best start's scipy result.
        residuals: r at the optimum. jac: J (m, n) in internal coordinates. cov: cov_z (n, n).
        corr: correlation matrix of the internal coordinates. starts: every start's StartResult.
        best_start: its index. at_bound: names of parameters ending on a bound. wall_time [s].
        extra: free-form details a caller attaches (e.g. simulations used).
        method: {name: how its interval was made ("wald-iid", "wald-hac", "profile")}.
        flags: {name: tuple of :data:`prb_swim.core.records.FLAGS`}. warnings: one-line
        identifiability warnings. interval_info: the covariance's details (bandwidth, effective
        samples, variance inflation, residual autocorrelation; see :mod:`prb_swim.fitting.intervals`).
        cov_iid: s^2 (J^T J)^-1 (the textbook covariance, for comparison). time_index: as given.
    """

    params: list
    values: dict
    stderr: dict
    ci95: dict
    cost: float
    rmse: float
    nfev: int
    status: int
    message: str
    n_data: int
    dof: int
    residuals: np.ndarray
    jac: np.ndarray
    cov: np.ndarray
    corr: np.ndarray
    starts: list
    best_start: int
    at_bound: list
    wall_time: float
    extra: dict = field(default_factory=dict)
    method: dict = field(default_factory=dict)
    flags: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    interval_info: dict = field(default_factory=dict)
    cov_iid: np.ndarray | None = None
    time_index: np.ndarray | None = None

    @property
    def success(self) -> bool:
        return self.status > 0

    def statistics(self) -> dict:
        """The record's statistics block."""
        names = [p.name for p in self.params]
        return {
            "cost": self.cost, "rmse": self.rmse, "nfev": self.nfev, "status": self.status,
            "message": self.message, "n_data": self.n_data, "dof": self.dof,
            "starts": len(self.starts), "best_start": self.best_start,
            "start_costs": [s.cost for s in self.starts], "at_bound": list(self.at_bound),
            "correlation": {"names": names, "matrix": np.round(self.corr, 12).tolist()},
            "wall_time_s": self.wall_time, "warnings": list(self.warnings), "intervals": dict(self.interval_info),
        }

    def to_record(self, kind: str, provenance: dict, extra: dict | None = None) -> FitRecord:
        """A :class:`~prb_swim.core.records.FitRecord` of this fit (``extra`` is merged over ``self.extra``)."""
        params = {p.name: Param(name=p.name, value=self.values[p.name], unit=p.unit,
                                bounds=(p.lower, p.upper), ci95=self.ci95[p.name],
                                stderr=self.stderr[p.name], interval=self.method.get(p.name),
                                flags=self.flags.get(p.name, ())) for p in self.params}
        return FitRecord(kind=kind, parameters=params, statistics=self.statistics(),
                         provenance=dict(provenance), extra={**self.extra, **(extra or {})})


def t_quantile(p: float, dof: float) -> float:
    """Student's t quantile at probability ``p`` with ``dof`` (> 0, real) degrees of freedom: the value
    of ``scipy.stats.t.ppf(p, dof)`` (which is ``scipy.special.stdtrit(dof, p)``) without importing
    scipy.stats (~0.6 s)."""
    from scipy.special import stdtrit   # scipy.special: imported when used

    return float(stdtrit(dof, p))


def latin_hypercube(params, n: int, seed: int) -> list:
    """``n`` starting points (dicts) in the bounds: a seeded Latin hypercube over the scattered
    parameters (in internal coordinates; infinite bounds are replaced by x0 +- 10 |x0| or +-1)."""
    scat = [p for p in params if p.scatter]
    if n <= 0:
        return []
    pts = []
    if scat:
        from scipy.stats import qmc

        sample = qmc.LatinHypercube(d=len(scat), seed=seed).random(n)
    for i in range(n):
        v = {p.name: p.x0 for p in params}
        for j, p in enumerate(scat):
            lo, hi = p.internal_bounds
            z0 = p.to_internal(p.x0)
            span = 10.0 * max(abs(z0), 1.0)
            lo = lo if math.isfinite(lo) else z0 - span
            hi = hi if math.isfinite(hi) else z0 + span
            v[p.name] = p.from_internal(lo + (hi - lo) * sample[i, j])
        pts.append(v)
    return pts


def _interval(params, z, cov, dof):
    n = len(params)
    stderr, ci = {}, {}
    tq = t_quantile(0.975, dof) if dof > 0 else math.inf
    if not math.isfinite(tq):
        return {p.name: None for p in params}, {p.name: None for p in params}
    for i, p in enumerate(params):
        var = cov[i, i] if cov is not None else math.nan
        if not (np.isfinite(var) and var >= 0) or not math.isfinite(tq):
            stderr[p.name], ci[p.name] = None, None
            continue
        sd = math.sqrt(var)
        val = p.from_internal(z[i])
        if p.log:
            stderr[p.name] = val * sd
            ci[p.name] = (math.exp(z[i] - tq * sd), math.exp(z[i] + tq * sd))
        else:
            stderr[p.name] = sd
            ci[p.name] = (z[i] - tq * sd, z[i] + tq * sd)
    del n
    return stderr, ci


def covariance(jac: np.ndarray, residuals: np.ndarray, rcond: float = 1e-12):
    """(cov, corr, dof) from a Jacobian and residuals: s^2 (J^T J)^-1 via the SVD of J.

    Directions with singular values below ``rcond`` * the largest are undetermined: any parameter
    with a non-negligible component along them gets an infinite variance.
    """
    m, n = jac.shape
    dof = m - n
    if dof <= 0:
        return np.full((n, n), np.inf), np.full((n, n), np.nan), dof
    s2 = float(residuals @ residuals) / dof
    U, sv, Vt = np.linalg.svd(jac, full_matrices=False)
    good = sv > rcond * (sv[0] if sv.size else 0.0)
    inv = (Vt[good].T / sv[good] ** 2) @ Vt[good]
    cov = s2 * inv
    bad = ~good
    if bad.any():
        weight = np.sum(Vt[bad] ** 2, axis=0) > 1e-12
        cov[weight, :] = np.inf
        cov[:, weight] = np.inf
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    return cov, corr, dof


def fit(residual: Callable[[dict], np.ndarray], params, *, starts: int = 4, seed: int = 0,
        max_nfev: int | None = None, ftol: float = 1e-10, xtol: float = 1e-10, gtol: float = 1e-10,
        diff_step: float | None = None, loss: str = "linear", skip_errors=(),
        start_points: list | None = None, merge_radius: float | None = 0.5,
        refine: int | None = None, evaluate_many: Callable | None = None, workers: int | None = None,
        speculative: bool = False, time_index=None, intervals: str = "auto",
        profile_max_nfev: int | None = None, warm_nuisance: bool = True, stat_tol: float | None = 0.01) -> FitResult:
    """Minimise 0.5 * sum(residual(values)^2) over bounded parameters from several starts.

    Args:
        residual: ``f(values: dict[name, float]) -> 1-D array`` (fixed length).
        params: sequence of :class:`Parameter`.
        starts: number of starts (>= 1): ``x0`` and ``starts - 1`` Latin-hypercube points.
        seed: seeds the Latin hypercube (results are deterministic for a given seed).
        max_nfev: per-start evaluation limit (scipy's default when None).
        ftol, xtol, gtol, diff_step, loss: passed to ``scipy.optimize.least_squares``
            (``loss`` other than "linear" makes the intervals approximate).
        skip_errors: exception types that abandon a start instead of the whole fit (e.g.
            :class:`~prb_swim.core.errors.SimulationDiverged`); if every start fails the last error is raised.
        start_points: explicit extra starts (dicts; missing names take ``x0``), tried after x0
            and before the Latin hypercube.
        merge_radius: a later start is stopped as soon as it evaluates a point within this many
            standard errors (in every internal coordinate) of an optimum already found with a lower
            cost: it has entered that basin, and finishing it would only repeat the work (None:
            run every start to convergence). Stopped starts are reported as merged.
        refine: screen the starts first (one residual each) and run the local solver only from x0
            and the ``refine - 1`` other starts with the lowest initial cost (None: from all). The
            others are reported as screened out.
        evaluate_many: ``f(list of values dicts) -> list of residual arrays`` (same order): the
            Jacobian's columns and the screened starts are evaluated in one call (see "Batched
            evaluations"). Default: ``residual.evaluate_many`` or, for a bound method, its object's
            ``evaluate_many`` if there is one; else, with ``workers``, a process pool.
        workers: processes evaluating the points of the default ``evaluate_many`` (the residual
            must pickle: a module-level function or a picklable object). None or 1: no pool.
        speculative: also evaluate the Jacobian's points with every residual (needs a hook).
        time_index: (m,) integers, the sample (e.g. video frame) of each residual element, for
            residuals that are a time series: the intervals then account for their autocorrelation
            (sandwich covariance, effective degrees of freedom; see :mod:`prb_swim.fitting.intervals`).
            None: the residuals are taken as independent.
        intervals: "auto" (linearised; profile likelihood for parameters on a bound or whose
            linearised interval leaves the bounds), "profile" (every parameter), "wald" (no
            profiles; ends clipped to the bounds and flagged).
        profile_max_nfev: residual evaluations one profile (one side of one parameter) may use;
            past it the linearised end is clipped to the bounds and flagged ``profile_failed``.
            Default 300, and all profiles together may take as long as the fit itself took (at least
            1 s), shared out over the profiles wanted, so profiles at most double a fit's cost.
        stat_tol: stop a local solve once the Gauss-Newton step left is below this many standard
            errors in every parameter (the Jacobian's own, s^2 (J^T J)^-1; None: SciPy's tolerances
            only); below :data:`TAKE_STEP` standard errors the step is taken with one residual and
            the solve stops there. The last iterations of a tight ``ftol``/``xtol``/``gtol`` move the answer by
            less than 1 % of its uncertainty and cost a Jacobian each.
        warm_nuisance: later local solves start their ``scatter=False`` parameters (left at x0)
            where the best solve so far ended (they are nuisances whose value the first solve has
            found; a start that would re-find them costs iterations and rarely merges early).

    Returns:
        :class:`FitResult` (the best start; ``starts`` lists all of them).
    """
    import scipy.optimize  # here, not at import: the CLI rejects bad input without loading SciPy

    params = list(params)
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ValueError("parameter names must be unique")
    if starts < 1:
        raise ValueError("starts must be at least 1")
    if intervals not in ("auto", "profile", "wald"):
        raise ValueError("intervals must be 'auto', 'profile' or 'wald'")
    lo = np.array([p.internal_bounds[0] for p in params])
    hi = np.array([p.internal_bounds[1] for p in params])
    scale = np.array([1.0 if p.log else
                      ((p.upper - p.lower) / 10.0 if math.isfinite(p.upper - p.lower)
                       else max(abs(p.x0), 1.0)) for p in params])
    nfev = [0]
    optima = []   # (z, sd_z, cost, start index) of converged starts

    class _Merged(Exception):
        def __init__(self, into):
            self.into = into

    def values_of(z):
        return {p.name: p.from_internal(zi) for p, zi in zip(params, z)}

    def checked(z, r):
        r = np.asarray(r, float).ravel()
        if not np.all(np.isfinite(r)):
            raise FloatingPointError("the residual returned NaN or inf")
        if merge_radius is not None and optima:
            c = 0.5 * float(r @ r)
            for zo, sdo, co, io in optima:
                if c >= co and np.all(np.abs(z - zo) <= merge_radius * sdo):
                    raise _Merged(io)
        return r

    many = _evaluate_many_of(residual, evaluate_many, workers)
    if speculative and many is None:
        raise ValueError("speculative needs evaluate_many (or workers)")
    ahead: dict = {}          # z.tobytes() -> residual evaluated ahead (speculative Jacobian points)

    def evaluate(zs):
        """Residuals at the internal points ``zs`` in order, in one batch (cached ones reused)."""
        need = list({z.tobytes(): z for z in zs if z.tobytes() not in ahead}.values())
        if need:
            got = list(many([values_of(z) for z in need]))
            if len(got) != len(need):
                raise ValueError(f"evaluate_many returned {len(got)} residuals for {len(need)} points")
            nfev[0] += len(need)
            for z, r in zip(need, got):
                ahead[z.tobytes()] = r
        out = [checked(z, ahead[z.tobytes()]) for z in zs]
        for z in zs:
            ahead.pop(z.tobytes(), None)
        return out

    def fun(z):
        if many is None:
            nfev[0] += 1
            return checked(z, residual(values_of(z)))
        if not speculative:
            return evaluate([np.asarray(z, float)])[0]
        pts = [np.asarray(z, float)] + _fd_points(z, diff_step, lo, hi)
        fresh = list({p.tobytes(): p for p in pts if p.tobytes() not in ahead}.values())
        if fresh:
            got = list(many([values_of(p) for p in fresh]))
            if len(got) != len(fresh):
                raise ValueError(f"evaluate_many returned {len(got)} residuals for {len(fresh)} points")
            nfev[0] += len(fresh)
            for p, r in zip(fresh, got):
                ahead[p.tobytes()] = r
        return checked(pts[0], ahead.pop(pts[0].tobytes()))

    # Our own forward-difference Jacobian (SciPy's 2-point rule, :func:`_fd_points`): its points go
    # through the batch hook in one call when there is one, and the callback below sees the Jacobian.
    last: dict = {}
    jac_seen: dict = {}
    plain_fun = fun

    def fun(z):  # noqa: F811 (keeps the last residual for jac, and reuses it for the same point)
        key = np.asarray(z, float).tobytes()
        if key in last:
            return last[key]
        r = plain_fun(z)
        last.clear()
        last[key] = r
        return r

    def jac(z, *args):
        z = np.asarray(z, float)
        f0 = last.get(z.tobytes())
        if f0 is None:
            f0 = fun(z)
        pts = _fd_points(z, diff_step, lo, hi)
        rs = evaluate(pts) if many is not None else [plain_fun(p) for p in pts]
        J = np.column_stack([(r - f0) / (p[i] - z[i]) for i, (p, r) in enumerate(zip(pts, rs))])
        jac_seen.clear()
        jac_seen[z.tobytes()] = J
        return J

    def converged(intermediate_result):
        """Stop once the Gauss-Newton step left is below ``stat_tol`` standard errors in every
        coordinate (in the bounds): further iterations would not move the answer measurably."""
        if stat_tol is None:
            return
        z = np.asarray(intermediate_result.x, float)
        J = jac_seen.get(z.tobytes())
        f = np.asarray(intermediate_result.fun, float)
        m_, n_ = J.shape if J is not None else (0, 0)
        if J is None or m_ <= n_:
            return
        U, sv, Vt = np.linalg.svd(J, full_matrices=False)
        if sv[-1] <= 1e-12 * sv[0]:
            return
        step = -(Vt.T @ ((U.T @ f) / sv))
        step = np.clip(z + step, lo, hi) - z
        se = np.sqrt(float(f @ f) / (m_ - n_) * np.sum((Vt.T / sv) ** 2, axis=1))
        if merge_radius is not None and optima:
            # where this start's next Gauss-Newton step lands: within LANDING_RADIUS standard errors
            # of an optimum found already (with a lower cost), it is in that basin
            c = 0.5 * float(f @ f)
            for zo, sdo, co, io in optima:
                if c >= co and np.all(np.abs(z + step - zo) <= max(merge_radius, LANDING_RADIUS) * sdo):
                    raise _Merged(io)
        if np.all(np.abs(step) <= stat_tol * se):
            stopped[0] = True
            raise StopIteration
        if np.all(np.abs(step) <= TAKE_STEP * se):
            # the step left is small: take it with one residual, no new Jacobian (below)
            stopped[0] = True
            take[0] = step
            raise StopIteration

    stopped = [False]
    take = [None]
    solver_kw = {"jac": jac, "callback": converged} if _least_squares_has_callback() else {"jac": jac}

    points = [{p.name: p.x0 for p in params}]
    for sp in start_points or ():
        v = {p.name: p.x0 for p in params}
        v.update({k: float(x) for k, x in sp.items() if k in v})
        points.append(v)
    points += latin_hypercube(params, max(0, starts - len(points)), seed)
    points = points[:max(starts, 1 + len(start_points or ()))]

    try:
        t_start = time.perf_counter()
        found, best, best_res = {}, None, None
        last_error = None
        order = list(range(len(points)))
        screened = {}
        refined = set(order)
        if refine is not None and refine < len(points):
            zs = {i: np.clip(np.array([p.to_internal(points[i][p.name]) for p in params]), lo, hi) for i in order[1:]}
            batch = None
            if many is not None and len(zs) > 1:
                try:
                    batch = dict(zip(zs, evaluate(list(zs.values()))))
                except tuple(skip_errors):
                    batch = None          # find which start failed: one at a time
            for i in order[1:]:
                try:
                    if batch is not None:
                        r0 = batch[i]
                    else:
                        r0 = fun(zs[i]) if many is None else evaluate([zs[i]])[0]
                    screened[i] = 0.5 * float(r0 @ r0)
                except tuple(skip_errors):
                    screened[i] = math.inf
            keep = [0] + sorted(order[1:], key=lambda i: screened[i])[:max(refine, 1) - 1]
            refined = set(keep)
            order = sorted(keep) + [i for i in order if i not in keep]
        for i in order:
            v0 = points[i]
            if i not in refined:
                found[i] = StartResult(x0=dict(v0), values=dict(v0), cost=screened[i], nfev=1, status=0,
                                       message="screened out (initial cost above the refined starts')",
                                       failed="screened")
                continue
            z0 = np.clip(np.array([p.to_internal(v0[p.name]) for p in params]), lo, hi)
            z_raw = z0.copy()
            stopped[0] = False
            if warm_nuisance and best_res is not None:
                # nuisance parameters (scatter=False) start where the best solve so far put them
                for j, p in enumerate(params):
                    if not p.scatter and v0[p.name] == p.x0:
                        z0[j] = best_res.x[j]
            n0 = nfev[0]
            ahead.clear()
            try:
                if merge_radius is not None and optima and best_res is not None:
                    # one residual, then the best optimum's own Jacobian: a Gauss-Newton step from
                    # here that lands within LANDING_RADIUS standard errors of it means its basin
                    # (chord iterations, one residual each, while they approach it; from the start
                    # as screened, whose residual a caching problem has already)
                    zc, dist = z_raw, math.inf
                    for _ in range(CHORD_STEPS):
                        landed, zn, dn = _landing(zc, fun(zc), best_res, lo, hi, optima,
                                                  max(merge_radius, LANDING_RADIUS))
                        if landed is not None:
                            raise _Merged(landed)
                        if not dn < 0.5 * dist:
                            break
                        zc, dist = zn, dn
                res = scipy.optimize.least_squares(fun, z0, bounds=(lo, hi), x_scale=scale, method="trf",
                                                   ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=max_nfev,
                                                   diff_step=diff_step, loss=loss, **solver_kw)
            except _Merged as mg:
                zo, _, co, io = next(o for o in optima if o[3] == mg.into)
                found[i] = StartResult(x0=dict(v0), values=values_of(zo), cost=co, nfev=nfev[0] - n0 + (i in screened),
                                       status=0, message=f"merged into start {io} (entered its basin)",
                                       failed="merged")
                continue
            except tuple(skip_errors) as exc:  # a start that wandered into trouble
                last_error = exc
                found[i] = StartResult(x0=dict(v0), values={}, cost=math.inf, nfev=nfev[0] - n0 + (i in screened),
                                       status=-1, message=str(exc), failed=type(exc).__name__)
                continue
            if stopped[0] and res.status == -2:
                res.status = 5
                res.message = (f"the Gauss-Newton step left is below {stat_tol:g} standard errors in every "
                               f"parameter")
                if take[0] is not None:
                    z_new = np.clip(res.x + take[0], lo, hi)
                    f_new = fun(z_new)
                    c_new = 0.5 * float(f_new @ f_new)
                    if c_new <= res.cost:
                        res.x, res.fun, res.cost = z_new, f_new, c_new
                        res.message = (f"the last Gauss-Newton step (below {TAKE_STEP:g} standard errors) taken "
                                       f"without a new Jacobian")
                    else:
                        res.message = "stopped: the last Gauss-Newton step did not lower the cost"
            stopped[0] = False
            take[0] = None
            found[i] = StartResult(x0=dict(v0), values=values_of(res.x), cost=float(res.cost),
                                   nfev=nfev[0] - n0 + (i in screened), status=int(res.status),
                                   message=str(res.message))
            if merge_radius is not None:
                cov_i, _, _ = covariance(np.asarray(res.jac, float), res.fun)
                sd = np.sqrt(np.abs(np.diag(cov_i)))
                if np.all(np.isfinite(sd)) and np.all(sd > 0):
                    optima.append((res.x.copy(), sd, float(res.cost), i))
            if best is None or res.cost < best_res.cost:
                best, best_res = i, res
        results = [found[i] for i in range(len(points))]
        if best_res is None:
            raise last_error
        z = best_res.x
        r = best_res.fun
        J = np.asarray(best_res.jac, float)
        cov_iid, corr, dof = covariance(J, r)
        cov, dof_t, info = cov_iid, dof, {"method": "wald-iid"}
        if time_index is not None and dof > 0:
            cov, hac = ivl.hac_covariance(J, r, time_index)
            dof_t = hac.effective_samples - len(params)
            info = hac.to_json(names)
            d = np.sqrt(np.abs(np.diag(cov)))
            with np.errstate(invalid="ignore", divide="ignore"):
                corr = cov / np.outer(d, d)
        stderr, ci = _interval(params, z, cov, dof_t)
        optima.clear()              # profiles evaluate near the optimum: no start merging from here
        ahead.clear()
        method, flags = _bounded_intervals(params, z, float(best_res.cost), r, cov, cov_iid, dof, dof_t, ci, stderr,
                                           lo, hi, scale, fun, diff_step, intervals,
                                           profile_max_nfev if profile_max_nfev is not None else 300,
                                           max(time.perf_counter() - t_start, 1.0),
                                           "wald-hac" if time_index is not None else "wald-iid")
        info["effective_dof"] = float(dof_t)
        vals = values_of(z)
        at_bound = [p.name for p in params if at_bound_flags(vals[p.name], p)]
        m = r.size
        return FitResult(params=params, values=vals, stderr=stderr, ci95=ci, cost=float(best_res.cost),
                         rmse=float(math.sqrt(float(r @ r) / m)), nfev=nfev[0], status=int(best_res.status),
                         message=str(best_res.message), n_data=int(m), dof=int(dof), residuals=r, jac=J, cov=cov,
                         corr=corr, starts=results, best_start=int(best), at_bound=at_bound,
                         wall_time=time.perf_counter() - t_start, method=method, flags=flags,
                         warnings=ivl.identifiability_warnings(params, vals, ci, corr, flags),
                         interval_info=info, cov_iid=cov_iid,
                         time_index=None if time_index is None else np.asarray(time_index))

    finally:
        close = getattr(many, "close", None)
        if close is not None and many is not evaluate_many:
            close()


def at_bound_flags(value: float, p: Parameter) -> tuple:
    """``at_lower_bound``/``at_upper_bound`` of ``value`` for parameter ``p`` (tested in the fit's
    internal coordinates, where the solver works)."""
    a, b = p.internal_bounds
    return at_bound(p.to_internal(value), a, b)


class _ProfileBudget(Exception):
    pass


def _bounded_intervals(params, z, cost, r, cov, cov_iid, dof, dof_t, ci, stderr, lo, hi, scale, fun, diff_step,
                       mode, max_nfev, time_budget, wald_name):
    """Make every interval respect the bounds (module docstring); update ``ci`` in place and return
    ({name: method}, {name: flags})."""
    import scipy.optimize

    n = len(params)
    method = {p.name: wald_name for p in params}
    flags = {p.name: [] for p in params}
    if dof <= 0 or dof_t <= 0:
        for p in params:
            flags[p.name].append("not_estimable")
        return method, {k: tuple(v) for k, v in flags.items()}
    s2 = float(r @ r) / dof
    q2 = t_quantile(0.975, dof_t) ** 2
    q1 = t_quantile(0.95, dof_t) ** 2

    def profile_of(i, budget):
        others = [j for j in range(n) if j != i]
        lo_o, hi_o = lo[others], hi[others]
        slope = np.zeros(n)
        if np.isfinite(cov[i, i]) and cov[i, i] > 0 and np.all(np.isfinite(cov[:, i])):
            slope = cov[:, i] / cov[i, i]

        def prof(zi):
            zf = z.copy()
            zf[i] = zi
            if not others:
                if budget[0] >= max_nfev or time.perf_counter() - budget[1] > side_time:
                    raise _ProfileBudget()
                rr = fun(zf)
                budget[0] += 1
                return 0.5 * float(rr @ rr) - cost
            z0 = np.clip(z[others] + slope[others] * (zi - z[i]), lo_o, hi_o)

            def f(zo):
                if budget[0] >= max_nfev or time.perf_counter() - budget[1] > side_time:
                    raise _ProfileBudget()
                budget[0] += 1
                zf[others] = zo
                return fun(zf.copy())

            res = scipy.optimize.least_squares(f, z0, bounds=(lo_o, hi_o), x_scale=scale[others], method="trf",
                                               ftol=1e-8, xtol=1e-8, gtol=1e-10, diff_step=diff_step)
            return float(res.cost) - cost
        return prof

    def wanted(i, p):
        fl = at_bound_flags(p.from_internal(z[i]), p)
        c = ci.get(p.name)
        if mode == "wald":
            return False
        if fl or mode == "profile" or c is None:
            return True
        zc = (p.to_internal(c[0]) if c[0] > 0 or not p.log else -math.inf, p.to_internal(c[1]))
        return zc[0] < lo[i] or zc[1] > hi[i]

    n_want = sum(wanted(i, p) for i, p in enumerate(params))
    side_time = time_budget / max(2 * n_want, 1)      # [s] each side of each profile may take
    for i, p in enumerate(params):
        name = p.name
        fl = at_bound_flags(p.from_internal(z[i]), p)
        sd = math.sqrt(cov[i, i]) if np.isfinite(cov[i, i]) and cov[i, i] >= 0 else math.nan
        lam = cov[i, i] / cov_iid[i, i] if (np.isfinite(cov_iid[i, i]) and cov_iid[i, i] > 0
                                            and np.isfinite(cov[i, i])) else 1.0
        want = wanted(i, p)
        ends = None
        if want:
            ends = []
            ok = True
            for direction, bound in ((-1, lo[i]), (+1, hi[i])):
                on_this = ("at_lower_bound" in fl and direction < 0) or ("at_upper_bound" in fl and direction > 0)
                if on_this:
                    ends.append((bound, True))
                    continue
                q = q1 if fl else q2
                delta = 0.5 * s2 * q * lam
                h0 = math.sqrt(q) * sd if math.isfinite(sd) and sd > 0 else 0.1 * (hi[i] - lo[i] if
                                                                                    math.isfinite(hi[i] - lo[i]) else 1.0)
                budget = [0, time.perf_counter()]
                try:
                    zend, hit, _ = ivl.profile_side(profile_of(i, budget), z[i], delta, direction, h0, bound)
                except (_ProfileBudget, FloatingPointError, ValueError, ArithmeticError):
                    ok = False
                    break
                except Exception:   # a simulation that failed far out in the profile (e.g. divergence)
                    ok = False
                    break
                ends.append((zend, hit))
            if ok:
                (za, ha), (zb, hb) = ends
                ci[name] = (p.from_internal(za), p.from_internal(zb))
                method[name] = "profile"
                if ha and "at_lower_bound" not in fl:
                    flags[name].append("clipped_lower")
                if hb and "at_upper_bound" not in fl:
                    flags[name].append("clipped_upper")
            else:
                flags[name].append("profile_failed")
                ends = None
        if ends is None:
            c = ci.get(name)
            if c is None:
                flags[name].append("not_estimable")
            else:
                a, b = c
                if a < p.lower:
                    a = p.lower
                    flags[name].append("clipped_lower")
                if b > p.upper:
                    b = p.upper
                    flags[name].append("clipped_upper")
                ci[name] = (a, b)
        flags[name] += list(fl)
        if fl:
            flags[name].append("one_sided")
    return method, {k: tuple(dict.fromkeys(v)) for k, v in flags.items()}


def _landing(z, f, best_res, lo, hi, optima, radius):
    """A Gauss-Newton (chord) step from ``z`` (residual ``f``) with the best optimum's Jacobian:
    (index of the optimum in ``optima`` (z, sd, cost, index) it lands within ``radius`` standard
    errors of, at a cost no lower than that optimum's, or None; the landing point; its distance from
    the best optimum in standard errors, max over the coordinates)."""
    J = np.asarray(best_res.jac, float)
    c = 0.5 * float(f @ f)
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    if not sv.size or sv[-1] <= 1e-12 * sv[0]:
        return None, z, math.inf
    land = np.clip(z - Vt.T @ ((U.T @ f) / sv), lo, hi)
    dist = math.inf
    for zo, sdo, co, io in optima:
        d = float(np.max(np.abs(land - zo) / sdo))
        if np.array_equal(zo, best_res.x):
            dist = d
        if c >= co and d <= radius:
            return io, land, d
    return None, land, dist


def _least_squares_has_callback() -> bool:
    import inspect

    import scipy.optimize

    return "callback" in inspect.signature(scipy.optimize.least_squares).parameters


def _least_squares_has_workers() -> bool:
    import inspect

    import scipy.optimize

    return "workers" in inspect.signature(scipy.optimize.least_squares).parameters


def _fd_points(z, diff_step, lo, hi) -> list:
    """The forward-difference points of ``least_squares``' 2-point Jacobian at ``z``, built by SciPy's
    documented rule so the points evaluated ahead are exactly the ones it asks for:

    * the step is ``diff_step * sign(z) * |z|`` (``sign(0) = +1``), or, without ``diff_step`` or
      where that step vanishes in floating point, ``sqrt(eps) * sign(z) * max(1, |z|)``;
    * near a bound, a step that would leave the bounds is turned around if it fits on the other
      side, else replaced by the distance to the farther bound.
    """
    z = np.asarray(z, float)
    lo = np.broadcast_to(np.asarray(lo, float), z.shape)
    hi = np.broadcast_to(np.asarray(hi, float), z.shape)
    sign = (z >= 0).astype(float) * 2 - 1
    rstep = np.finfo(float).eps ** 0.5
    default = rstep * sign * np.maximum(1.0, np.abs(z))
    if diff_step is None:
        h = default
    else:
        h = diff_step * sign * np.abs(z)
        h = np.where((z + h) - z == 0, default, h)
    if not np.all((lo == -np.inf) & (hi == np.inf)):
        h = h.copy()
        below, above = z - lo, hi - z
        x = z + h
        violated = (x < lo) | (x > hi)
        fitting = np.abs(h) <= np.maximum(below, above)
        h[violated & fitting] *= -1
        forward = (above >= below) & ~fitting
        h[forward] = above[forward]
        backward = (above < below) & ~fitting
        h[backward] = -below[backward]
    pts = []
    for i in range(z.size):
        x1 = np.copy(z)
        x1[i] = z[i] + h[i]
        pts.append(x1)
    return pts


class _PoolMap:
    """``evaluate_many`` over a :class:`prb_swim.core.pool.Pool` of ``workers`` processes mapping
    ``residual`` (started on the first call, kept for the fit, stopped by :meth:`close`)."""

    def __init__(self, residual, workers: int):
        self.residual, self.workers, self._pool = residual, workers, None

    def __call__(self, values_list):
        if self._pool is None:
            self._pool = Pool(self.workers)
        return self._pool.map(self.residual, values_list)

    def close(self):
        if self._pool is not None:
            self._pool.close()
            self._pool = None


def _evaluate_many_of(residual, evaluate_many, workers):
    """The batch hook of a fit: the argument, the residual's own, its object's, a pool, or None."""
    if evaluate_many is not None:
        if not callable(evaluate_many):
            raise TypeError("evaluate_many must be callable")
        return evaluate_many
    for owner in (residual, getattr(residual, "__self__", None)):
        hook = getattr(owner, "evaluate_many", None)
        if callable(hook):
            return hook
    if workers is not None:
        if check_workers(workers) > 1:
            return _PoolMap(residual, workers)
    return None
