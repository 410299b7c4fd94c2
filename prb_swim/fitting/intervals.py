"""Confidence intervals that mean what they say: correlated residuals, bounds, identifiability.

The textbook interval of a least-squares fit, cov = s^2 (J^T J)^-1, assumes independent residuals of
one variance, a model that is linear over the interval, and no bounds. A tracked trace breaks the
first (the tracker's error and any model error are correlated from frame to frame), a weakly
determined parameter breaks the second and third. This module holds the three remedies the fitter
(:func:`prb_swim.fitting.fitter.fit`) applies; docs/fitting.md says why these and not others.

Correlated residuals: a sandwich covariance with the residuals' own autocorrelation
-------------------------------------------------------------------------------------
When the fit says which sample each residual belongs to (``time_index``: an integer per residual
element, e.g. the video frame; elements of one sample, such as the two tip coordinates, share it),
the residuals are laid out as a series r_a(t) (sample t, component a; dropped frames are holes) and

    cov = B^-1 Omega B^-1 * m / (m - n),    B = J^T J,
    Omega = sum_{l=-M..M} w(l) sum_t J(t)^T Gamma(l) J(t + l),

with Gamma(l)_ab the sample cross-covariance of components a and b at lag l (over the pairs present)
and w the flat-top (trapezoidal) lag window of Politis & Romano: w = 1 up to lag m_hat, falling
linearly to 0 at 2 m_hat. m_hat is chosen from the data by Politis' rule (2003): the smallest lag
after which the pooled residual autocorrelation stays inside +-2 sqrt(log10(T) / T) for
K = max(5, sqrt(log10 T)) lags. For independent residuals m_hat = 0 and the sandwich is the
textbook covariance (made robust to unequal variances between components). Where the window makes
the estimate indefinite, its negative eigenvalues are set to zero.

With few samples (a 20 % decay filmed at 240 fps is 15-40 frames) the window cannot see the
errors' correlation in the residuals, which the fit has partly whitened; so the covariance is also
computed under an AR(1) error model fitted to the residuals *as a fit leaves them*
(:func:`ar1_sandwich`), and each parameter's variance is the largest of the two and the textbook one.

The quantile is Student's t with the *effective* degrees of freedom n_eff - n, where
n_eff = m / (1 + 2 sum_{l >= 1} w(l) rho(l)) is the effective sample size of the residual series.

Bounds: profile likelihood
--------------------------
An interval whose linearised end leaves the bounds, and every parameter that ends on a bound, gets
a profile-likelihood interval (the behaviour of lmfit's ``conf_interval``): the parameter is fixed
at trial values and the others re-fitted, until the cost has risen by

    Delta = 0.5 s^2 q^2 lambda_i,   lambda_i = cov_ii / cov_iid_ii,

q the t quantile (two-sided 97.5 %; one-sided 95 % for a parameter on a bound, where the
likelihood-ratio statistic is a 50:50 mixture of 0 and chi^2_1) and lambda_i the inflation of the
variance by the residuals' correlation (1 for independent residuals), so that for a linear model the
profile interval is exactly the sandwich interval. The search never leaves the bounds: a profile
that does not rise by Delta before a bound ends the interval on that bound (flagged ``clipped_*``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SeriesLayout", "series_layout", "autocovariance", "pooled_autocorrelation", "flat_top_bandwidth",
           "flat_top_weights", "hac_covariance", "HacInfo", "profile_side", "identifiability_warnings",
           "REL_WIDTH_WARN", "CORR_WARN", "SPAN_WARN"]

REL_WIDTH_WARN = 0.5    # warn when a 95 % interval's half width exceeds 50 % of the value
CORR_WARN = 0.95        # warn when two parameters correlate beyond this
SPAN_WARN = 0.5         # warn when an interval covers more than half of its bounds (internal coordinates)


@dataclass
class SeriesLayout:
    """Where each residual element sits in the sample series: ``frame`` (m,) the sample (0..T-1),
    ``comp`` (m,) its component (0..C-1, in order of appearance within the sample), T, C."""

    frame: np.ndarray
    comp: np.ndarray
    T: int
    C: int


def series_layout(time_index, m: int) -> SeriesLayout:
    """The :class:`SeriesLayout` of ``time_index`` (m integers, any order; equal ones share a sample)."""
    idx = np.asarray(time_index).ravel()
    if idx.size != m:
        raise ValueError(f"time_index has {idx.size} entries for {m} residuals")
    if not np.all(np.isfinite(idx)) or np.any(idx != np.round(idx)):
        raise ValueError("time_index must hold integers (the sample of each residual)")
    idx = idx.astype(np.int64)
    frame = idx - idx.min()
    order = np.argsort(frame, kind="stable")
    comp = np.empty(m, np.int64)
    f_sorted = frame[order]
    start = np.r_[0, np.flatnonzero(np.diff(f_sorted)) + 1]
    run = np.arange(m) - np.repeat(start, np.diff(np.r_[start, m]))
    comp[order] = run
    return SeriesLayout(frame=frame, comp=comp, T=int(frame.max()) + 1, C=int(comp.max()) + 1)


def _dense(values: np.ndarray, lay: SeriesLayout) -> tuple:
    """(X (T, C, ...), present (T, C)) with zeros in the holes."""
    shape = (lay.T, lay.C) + values.shape[1:]
    X = np.zeros(shape)
    X[lay.frame, lay.comp] = values
    P = np.zeros((lay.T, lay.C))
    P[lay.frame, lay.comp] = 1.0
    return X, P


def autocovariance(residuals, lay: SeriesLayout, max_lag: int) -> np.ndarray:
    """Gamma (max_lag + 1, C, C): Gamma[l, a, b] = mean over the present pairs of r_a(t) r_b(t + l)."""
    R, P = _dense(np.asarray(residuals, float), lay)
    T = lay.T
    out = np.zeros((max_lag + 1, lay.C, lay.C))
    for lag in range(max_lag + 1):
        num = R[:T - lag].T @ R[lag:]
        cnt = P[:T - lag].T @ P[lag:]
        out[lag] = np.where(cnt > 0, num / np.maximum(cnt, 1.0), 0.0)
    return out


def pooled_autocorrelation(gamma: np.ndarray) -> np.ndarray:
    """rho (L + 1,): the autocorrelation of the residual series pooled over its components
    (trace Gamma(l) / trace Gamma(0))."""
    tr = np.trace(gamma, axis1=1, axis2=2)
    return tr / tr[0] if tr[0] > 0 else np.zeros_like(tr)


def flat_top_bandwidth(rho: np.ndarray, T: int) -> int:
    """Politis' (2003) empirical rule: the smallest lag m_hat after which |rho| stays below
    2 sqrt(log10(T) / T) for K = max(5, ceil(sqrt(log10 T))) consecutive lags."""
    T = max(int(T), 2)
    c = 2.0 * math.sqrt(math.log10(T) / T)
    K = max(5, int(math.ceil(math.sqrt(math.log10(T)))))
    small = np.abs(rho) < c
    L = len(rho) - 1
    for mh in range(0, max(L - K, 0) + 1):
        if np.all(small[mh + 1: mh + 1 + K]):
            return mh
    return max(L - K, 0)


def flat_top_weights(m_hat: int) -> np.ndarray:
    """w (2 m_hat + 1,) for lags 0..2 m_hat: 1 up to m_hat, then linearly down to 0 at 2 m_hat."""
    lags = np.arange(2 * m_hat + 1, dtype=float)
    if m_hat == 0:
        return np.ones(1)
    return np.clip(2.0 * (1.0 - lags / (2.0 * m_hat)), 0.0, 1.0)


@dataclass
class HacInfo:
    """How a sandwich covariance was made: ``bandwidth`` m_hat [samples], ``samples`` T, ``components`` C,
    ``effective_samples`` n_eff (over all elements), ``acf`` the pooled autocorrelation (lags 0..),
    ``inflation`` (n,) cov_ii / cov_iid_ii."""

    bandwidth: int
    samples: int
    components: int
    effective_samples: float
    acf: np.ndarray
    inflation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ar1: float = 0.0

    def to_json(self, names) -> dict:
        return {"method": "wald-hac", "window": "flat-top (Politis)", "bandwidth_samples": self.bandwidth,
                "samples": self.samples, "components": self.components, "ar1_coefficient": self.ar1,
                "effective_samples": self.effective_samples,
                "variance_inflation": {n: float(x) for n, x in zip(names, self.inflation)},
                "acf": [float(x) for x in self.acf[:min(len(self.acf), 4 * self.bandwidth + 11)]]}


def _pinv_normal(jac: np.ndarray, rcond: float):
    """(B^-1 via the SVD of J, mask of the parameters along undetermined directions)."""
    U, sv, Vt = np.linalg.svd(jac, full_matrices=False)
    good = sv > rcond * (sv[0] if sv.size else 0.0)
    inv = (Vt[good].T / sv[good] ** 2) @ Vt[good]
    bad = ~good
    weight = np.sum(Vt[bad] ** 2, axis=0) > 1e-12 if bad.any() else np.zeros(jac.shape[1], bool)
    return inv, weight


MAX_EXACT = 1500        # residual elements up to which the AR(1) model is fitted with m x m matrices


def ar1_sandwich(jac, r, lay: SeriesLayout, inv):
    """(phi, cov): the least-squares covariance under AR(1) errors, each component its own variance,
    Corr(e_i, e_j) = phi^|t_i - t_j| within a component (dropped frames keep their gaps).

    The residuals r = M e (M = I - H, H = J B^-1 J^T) are not the errors: a fit with n parameters over
    few correlated samples whitens them. phi is therefore the value whose *expected* residual lag-1
    autocorrelation, tr(L1 M R M) / tr(M R M), equals the observed one (L1: the lag-1 pairs), and the
    variance scale sigma^2 = r^T r / tr(M R) (E r^T r = sigma^2 tr(M R M) = sigma^2 tr(M R)); then
    cov = sigma^2 B^-1 J^T R J B^-1. Above :data:`MAX_EXACT` elements (long series, where the
    residuals' autocorrelation is the errors') phi is the observed one with Kendall's (1 + 3 phi) / T."""
    m, n = jac.shape
    f, c = lay.frame, lay.comp
    var_c = np.array([np.mean(r[c == k] ** 2) if np.any(c == k) else 0.0 for k in range(lay.C)])
    scale_c = np.sqrt(var_c / max(float(np.mean(r ** 2)), 1e-300))
    sc = scale_c[c]
    if m > MAX_EXACT:
        gam = autocovariance(r, lay, 1)
        ph = float(pooled_autocorrelation(gam)[1])
        phi = float(np.clip(ph + (1.0 + 3.0 * ph) / max(lay.T, 1), 0.0, 0.98)) if ph > 0 else 0.0
        L = int(min(lay.T - 1, math.ceil(math.log(1e-4) / math.log(phi)))) if phi > 0 else 0
        Jd, _ = _dense(jac * sc[:, None], lay)
        T = lay.T
        omega = np.einsum("tan,tak->nk", Jd, Jd)
        for lag in range(1, L + 1):
            A = np.einsum("tan,tak->nk", Jd[:T - lag], Jd[lag:]) * phi ** lag
            omega += A + A.T
        s2 = float(r @ r) / max(m - n, 1)
        return phi, s2 * inv @ omega @ inv
    D = np.abs(f[:, None] - f[None, :]).astype(float)
    same = c[:, None] == c[None, :]
    U, sv, _ = np.linalg.svd(jac, full_matrices=False)
    Q = U[:, sv > 1e-12 * (sv[0] if sv.size else 0.0)]          # H = Q Q^T
    L1 = (same & (D == 1)).astype(float)
    S = np.outer(sc, sc) * same
    B = L1 @ Q
    den = float(r @ r)
    target = float(r @ L1 @ r) / den if den > 0 else 0.0

    def R_of(phi):
        return S * np.power(phi, D) if phi > 0 else S * (D == 0)

    def traces(phi):
        """(tr(L1 M R M), tr(M R M) = tr(M R)) through Q: O(m^2 n), no m x m products."""
        R = R_of(phi)
        A = R @ Q
        C2 = Q.T @ A
        num = float(np.sum(L1 * R)) - 2.0 * float(np.sum(A * B)) + float(np.trace((Q.T @ B) @ C2))
        return num, float(np.trace(R)) - float(np.trace(C2))

    def expected(phi):
        num, tr = traces(phi)
        return num / max(tr, 1e-300)

    lo_, hi_ = 0.0, 0.98
    if target <= expected(lo_):
        phi = 0.0
    elif target >= expected(hi_):
        phi = hi_
    else:
        for _ in range(20):
            mid = 0.5 * (lo_ + hi_)
            if expected(mid) < target:
                lo_ = mid
            else:
                hi_ = mid
            if hi_ - lo_ < 1e-4:
                break
        phi = 0.5 * (lo_ + hi_)
    R = R_of(phi)
    s2 = den / max(traces(phi)[1], 1e-300)
    return phi, s2 * inv @ (jac.T @ R @ jac) @ inv


def hac_covariance(jac, residuals, time_index, rcond: float = 1e-12, max_lag: int | None = None):
    """(cov (n, n), HacInfo): the sandwich covariance of the module docstring.

    ``jac`` (m, n) and ``residuals`` (m,) at the optimum; ``time_index`` (m,) the sample of each
    residual element. Parameters the Jacobian cannot determine get infinite variances."""
    jac = np.asarray(jac, float)
    r = np.asarray(residuals, float).ravel()
    m, n = jac.shape
    lay = series_layout(time_index, m)
    L = int(max_lag if max_lag is not None else max(1, min(lay.T // 2, 400)))
    gamma = autocovariance(r, lay, L)
    rho = pooled_autocorrelation(gamma)
    mh = min(flat_top_bandwidth(rho, lay.T), L // 2)
    w = flat_top_weights(mh)
    Jd, _ = _dense(jac, lay)                     # (T, C, n)
    T = lay.T
    inv, weight = _pinv_normal(jac, rcond)
    dof = max(m - n, 1)

    def sandwich(gam_of, lags, factor=m / dof):
        omega = np.einsum("tan,ab,tbk->nk", Jd, gam_of(0), Jd)
        for lag in lags:
            A = np.einsum("tan,ab,tbk->nk", Jd[:T - lag], gam_of(lag), Jd[lag:])
            omega += A + A.T
        cov = inv @ omega @ inv * factor
        cov = 0.5 * (cov + cov.T)
        ev, V = np.linalg.eigh(cov)
        if ev.min() < 0:
            cov = (V * np.clip(ev, 0.0, None)) @ V.T
        return cov

    # nonparametric: flat-top window over the sample autocovariances
    cov_np = sandwich(lambda lag: gamma[lag] * w[lag], [lag for lag in range(1, len(w)) if lag < T and w[lag] > 0])
    # parametric: AR(1) per component, fitted to the residuals *as a fit leaves them*
    # (:func:`ar1_residual_model`), the small-sample case where the sample autocorrelation of the
    # residuals understates the errors' (the fit absorbs part of a correlated error)
    phi, cov_ar = ar1_sandwich(jac, r, lay, inv)
    s2 = float(r @ r) / dof
    var_iid = s2 * np.diag(inv)
    # the larger of the two (and never below the textbook variance), per parameter; correlations
    # from the one that gives the larger total variance
    base = cov_ar if np.trace(cov_ar) >= np.trace(cov_np) else cov_np
    sd_base = np.sqrt(np.maximum(np.diag(base), 1e-300))
    sd = np.sqrt(np.maximum.reduce([np.diag(cov_np), np.diag(cov_ar), var_iid]))
    cov = base / np.outer(sd_base, sd_base) * np.outer(sd, sd)
    if weight.any():
        cov[weight, :] = np.inf
        cov[:, weight] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        infl = np.where(var_iid > 0, np.diag(cov) / var_iid, 1.0)
    tau_np = 1.0 + 2.0 * float(np.sum(w[1:] * rho[1:len(w)])) if len(w) > 1 else 1.0
    tau_ar = (1.0 + phi) / (1.0 - phi)
    tau = max(tau_np, tau_ar, 1.0)
    n_eff = float(min(max(m / tau, n + 1.0), m))
    return cov, HacInfo(bandwidth=int(mh), samples=T, components=lay.C, effective_samples=n_eff, acf=rho,
                        inflation=infl, ar1=phi)


def profile_side(profile, z_hat: float, delta: float, direction: int, h0: float, bound: float,
                 max_evals: int = 12, rtol: float = 0.02):
    """Where the profile cost first rises by ``delta`` going from ``z_hat`` in ``direction`` (+-1),
    not beyond ``bound``.

    ``profile(z)`` is the minimum cost over the other parameters with this one fixed at z, minus the
    optimum's cost. Works on g(z) = sqrt(2 profile(z)) - sqrt(2 delta), nearly linear in z: steps
    out (secant extrapolation, starting at ``h0``) until g >= 0 or the bound, then regula falsi to
    ``rtol`` of the distance. Returns (z_end, reached_bound, evaluations)."""
    target = math.sqrt(2.0 * delta)

    def g(z):
        return math.sqrt(2.0 * max(profile(z), 0.0)) - target

    a, ga = z_hat, -target
    span = abs(bound - z_hat) if math.isfinite(bound) else math.inf
    if span == 0.0:
        return z_hat, True, 0
    step = min(abs(h0), span) if h0 > 0 else min(1.0, span)
    evals = 0
    while True:
        b = z_hat + direction * step
        hit = direction * (b - bound) >= 0
        if hit:
            b = bound
        gb = g(b)
        evals += 1
        if gb >= 0:
            break
        if hit or evals >= max_evals:
            return b, bool(hit), evals
        # secant extrapolation from (a, ga) to (b, gb), then a little beyond
        slope = (gb - ga) / (b - a) if b != a else 0.0
        guess = b - gb / slope if slope * direction > 0 else z_hat + direction * 2.0 * step
        step = max(abs(guess - z_hat) * 1.1, 1.2 * step)
        a, ga = b, gb
    lo, glo, hi, ghi = a, ga, b, gb
    side = 0
    for _ in range(max_evals):
        if abs(hi - lo) <= rtol * abs(hi - z_hat):
            break
        c = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        gc = g(c)
        evals += 1
        if gc >= 0:
            hi, ghi = c, gc
            if side == 1:
                glo *= 0.5
            side = 1
        else:
            lo, glo = c, gc
            if side == -1:
                ghi *= 0.5
            side = -1
        if abs(gc) <= 1e-3 * target:
            return c, False, evals
    return (hi - ghi * (hi - lo) / (ghi - glo)) if ghi != glo else hi, False, evals


def identifiability_warnings(params, values: dict, ci: dict, corr: np.ndarray, flags: dict) -> list:
    """One-line warnings: a parameter on a bound, without an interval, with an interval wider than
    +-50 % of its value (where the bounds give it a sign and so a scale), or covering more than half
    of its bounds (in the fit's coordinates: the data hardly constrain it); two parameters
    correlated beyond 0.95."""
    out = []
    for p in params:
        name, v, c, fl = p.name, values[p.name], ci.get(p.name), flags.get(p.name, ())
        if "at_lower_bound" in fl or "at_upper_bound" in fl:
            side = "lower" if "at_lower_bound" in fl else "upper"
            b = p.lower if side == "lower" else p.upper
            out.append(f"{name} = {v:.4g} {p.unit} sits on its {side} bound {b:.4g}: its interval is one-sided; "
                       f"the data may want it beyond (widen the bound or fix the model)")
        if c is None:
            out.append(f"{name}: no interval (the data do not determine it: rank-deficient Jacobian)")
            continue
        signed = p.lower >= 0 or p.upper <= 0
        half = 0.5 * (c[1] - c[0])
        if signed and v != 0 and half / abs(v) > REL_WIDTH_WARN:
            out.append(f"{name}: its 95 % interval [{c[0]:.4g}, {c[1]:.4g}] is +-{half / abs(v) * 100:.0f} % of "
                       f"the value (> {REL_WIDTH_WARN * 100:.0f} %): poorly determined")
        lo, hi = p.internal_bounds
        if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
            zc = [p.to_internal(max(x, p.lower if p.log else -math.inf)) for x in c] if not p.log or c[0] > 0 else None
            if zc is not None:
                frac = (zc[1] - zc[0]) / (hi - lo)
                if frac > SPAN_WARN:
                    out.append(f"{name}: the data hardly constrain it: its 95 % interval covers {frac * 100:.0f} % "
                               f"of its bounds [{p.lower:.4g}, {p.upper:.4g}]")
    names = [p.name for p in params]
    if corr is not None and np.ndim(corr) == 2:
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                cij = corr[i, j]
                if np.isfinite(cij) and abs(cij) > CORR_WARN:
                    out.append(f"{names[i]} and {names[j]} correlate at {cij:+.3f} (|r| > {CORR_WARN}): the data "
                               f"determine a combination of them, not each")
    return out
