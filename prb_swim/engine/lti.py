"""The few single-input single-output LTI operations the DC motor's compensator needs, without
importing ``scipy.signal``.

``scipy.signal`` takes ~1 s to import (it imports ``scipy.stats``), which every spawned sweep worker
would pay before its first design point. These functions do the same floating-point operations, in
the same order, as the SciPy functions named (SciPy 1.17), so their results are identical to SciPy's
bit for bit (``tests/test_startup.py`` compares them on the motor's designs and on random systems):

- :func:`freqs`: ``scipy.signal.freqs(b, a, worN=w)``, the analog frequency response;
- :func:`normalize`: ``scipy.signal.normalize`` for one numerator (leading zeros trimmed, monic
  denominator);
- :func:`tf2ss`: ``scipy.signal.tf2ss``, the controller canonical state space;
- :func:`bilinear`: ``scipy.signal.cont2discrete(..., method="bilinear")`` of a state space (Tustin).

and :func:`loop_margins` (:class:`LoopMargins`), the stability margins and bandwidth of a unity
feedback loop from its frequency response (:mod:`prb_swim.engine.dcmotor` designs with it), and
:func:`brentq`, SciPy's Brent root finder (``scipy.optimize.brentq``, its C loop transcribed: the
same iterates), which spares the design the ~0.3 s import of ``scipy.optimize``.

Polynomials are in s, highest power first; arrays are float64.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["freqs", "normalize", "tf2ss", "bilinear", "brentq", "LoopMargins", "loop_margins"]

_RTOL = 4 * float(np.finfo(float).eps)   # scipy.optimize.brentq's default rtol


def freqs(b, a, w) -> tuple[np.ndarray, np.ndarray]:
    """(w, h): the response h = b(jw) / a(jw) of the analog filter ``b / a`` at the angular
    frequencies ``w`` [rad/s] ((K,) complex), as ``scipy.signal.freqs(b, a, worN=w)``."""
    w = np.atleast_1d(np.asarray(w))
    s = 1j * w
    return w, _polyval(b, s) / _polyval(a, s)


def _polyval(p, x):
    p = np.asarray(p)
    y = np.zeros_like(x)
    for j in range(p.shape[0]):
        y = y * x + p[j, ...]
    return y


def normalize(b, a) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of ``b / a`` with the denominator's leading zeros trimmed and ``den[0] = 1``; a
    numerator's leading coefficients below 1e-14 are trimmed with a warning (as SciPy's)."""
    den = np.atleast_1d(np.asarray(a))
    num = np.atleast_2d(np.asarray(b))
    if den.ndim != 1 or num.ndim != 2 or num.shape[0] != 1:
        raise ValueError("normalize: one numerator and a rank-1 denominator")
    if np.all(den == 0):
        raise ValueError("Denominator must have at least on nonzero element.")
    first = 0
    for v in den:
        if v != 0.0:
            break
        first += 1
    den = den[first:]
    num, den = num / den[0], den / den[0]
    lead = 0
    for j in range(num.shape[-1]):
        if np.all(np.abs(num[:, j]) <= 1e-14):
            lead += 1
        else:
            break
    if lead > 0:
        warnings.warn("Badly conditioned filter coefficients (numerator): the results may be meaningless",
                      stacklevel=2)
        num = num[:, min(lead, num.shape[1] - 1):]
    return num[0, :], den


def tf2ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of ``num / den`` in controller canonical form (as ``scipy.signal.tf2ss``)."""
    num, den = normalize(num, den)
    num = np.asarray([num], num.dtype)
    M, K = num.shape[1], len(den)
    if M > K:
        raise ValueError("Improper transfer function. `num` is longer than `den`.")
    if M == 0 or K == 0:
        return np.array([], float), np.array([], float), np.array([], float), np.array([], float)
    num = np.hstack((np.zeros((num.shape[0], K - M), dtype=num.dtype), num))
    D = np.atleast_2d(num[:, 0]) if num.shape[-1] > 0 else np.array([[0]], float)
    if K == 1:
        D = D.reshape(num.shape)
        return np.zeros((1, 1)), np.zeros((1, D.shape[1])), np.zeros((D.shape[0], 1)), D
    A = np.r_[-np.array([den[1:]]), np.eye(K - 2, K - 1)]
    B = np.eye(K - 1, 1)
    C = num[:, 1:] - np.outer(num[:, 0], den[1:])
    return A, B, C, D.reshape((C.shape[0], B.shape[1]))


def bilinear(system, dt: float, alpha: float = 0.5):
    """(ad, bd, cd, dd, dt): the state space ``system`` = (A, B, C, D) discretised at step ``dt`` [s]
    by the generalised bilinear transform (``alpha`` 0.5: Tustin), as ``scipy.signal.cont2discrete``."""
    import scipy.linalg   # the solves SciPy's uses (numba's BLAS check has loaded it in a stepping process)

    a, b, c, d = system
    ima = np.eye(a.shape[0]) - alpha * dt * a
    ad = scipy.linalg.solve(ima, np.eye(a.shape[0]) + (1.0 - alpha) * dt * a)
    bd = scipy.linalg.solve(ima, dt * b)
    cd = scipy.linalg.solve(ima.transpose(), c.transpose()).transpose()
    dd = d + alpha * np.dot(c, bd)
    return ad, bd, cd, dd, dt


def brentq(f, a: float, b: float, xtol: float = 2e-12, rtol: float = _RTOL, maxiter: int = 100) -> float:
    """A root of ``f`` in [a, b] (``f(a)``, ``f(b)`` of opposite signs) by Brent's method: the value
    ``scipy.optimize.brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter)`` returns (the same
    operations in the same order as SciPy's C implementation, ``Zeros/brentq.c``). Raises ValueError
    without a sign change, a NaN value or convergence (as SciPy's)."""
    def call(x):
        v = float(f(x))
        if math.isnan(v):
            raise ValueError(f"The function value at x={x} is NaN; solver cannot continue.")
        return v

    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = call(xpre), call(xcur)
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:                      # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:                                 # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry           # good short step
            else:
                spre = scur = sbis                # bisect
        else:
            spre = scur = sbis                    # bisect
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = call(xcur)
    raise RuntimeError(f"brentq: failed to converge after {maxiter} iterations, value is {xcur}")


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopMargins:
    """Stability margins and bandwidth from the loop gain L(jw) = C(jw) P(jw).

    phase_margin_deg: 180 + angle L at the (lowest-margin) gain crossover; gain_margin_db: -20 log10 |L|
    at the phase crossover (angle L = -180 deg mod 360) with the smallest margin (inf if none);
    crossover_hz, phase_crossover_hz [Hz]; bandwidth_hz [Hz]: first frequency where the closed loop
    |T| = |L / (1 + L)| falls below 1/sqrt(2); peak_db: max |T| [dB]; stable: closed-loop poles in
    the open left half-plane.
    """

    phase_margin_deg: float
    gain_margin_db: float
    crossover_hz: float
    phase_crossover_hz: float
    bandwidth_hz: float
    peak_db: float
    stable: bool


def _crossings(x: np.ndarray, level: float) -> np.ndarray:
    """Indices k with x[k] - level and x[k+1] - level of opposite sign (or x[k+1] on the level)."""
    y = x - level
    return np.nonzero((y[:-1] > 0) & (y[1:] <= 0) | (y[:-1] < 0) & (y[1:] >= 0))[0]


def _interp_at(lw: np.ndarray, y: np.ndarray, k: int, level: float) -> float:
    """log-frequency where y crosses ``level`` between samples k and k+1 (linear in log w)."""
    y0, y1 = y[k], y[k + 1]
    if y1 == y0:
        return float(lw[k])
    return float(lw[k] + (level - y0) * (lw[k + 1] - lw[k]) / (y1 - y0))


def _grid(num, den, points: int = 20000) -> np.ndarray:
    roots = np.concatenate([np.roots(num), np.roots(den)]) if len(num) > 1 else np.roots(den)
    mags = np.abs(roots[np.abs(roots) > 0])
    lo = mags.min() if mags.size else 1.0
    hi = mags.max() if mags.size else 1.0
    return np.logspace(math.log10(lo) - 3, math.log10(hi) + 3, points)


def loop_margins(loop_num, loop_den, w=None) -> LoopMargins:
    """Margins of the unity-feedback loop with loop gain ``loop_num / loop_den`` (polynomials in s,
    highest power first), from its frequency response on the grid ``w`` [rad/s] (default: log grid
    of 20000 points spanning the roots by 3 decades each way). Crossings are interpolated linearly
    in log frequency (in dB for gain, in degrees for the unwrapped phase)."""
    num = np.atleast_1d(np.asarray(loop_num, float))
    den = np.atleast_1d(np.asarray(loop_den, float))
    w = _grid(num, den) if w is None else np.asarray(w, float)
    _, h = freqs(num, den, w)
    lw = np.log10(w)
    mag_db = 20 * np.log10(np.abs(h))
    phase = np.degrees(np.unwrap(np.angle(h)))
    # Phase margin at each gain crossover; keep the worst.
    pm, wc = math.inf, math.nan
    for k in _crossings(mag_db, 0.0):
        lx = _interp_at(lw, mag_db, k, 0.0)
        ph = float(np.interp(lx, lw[k:k + 2], phase[k:k + 2]))
        m = (ph + 180.0) % 360.0
        m = m - 360.0 if m > 180.0 else m
        if m < pm:
            pm, wc = m, 10 ** lx
    # Gain margin at each phase crossover (-180 - 360 n); keep the worst.
    gm, wp = math.inf, math.nan
    for n in range(int(math.floor((phase.min() + 180) / 360)), int(math.ceil((phase.max() + 180) / 360)) + 1):
        level = -180.0 + 360.0 * n
        for k in _crossings(phase, level):
            lx = _interp_at(lw, phase, k, level)
            g = -float(np.interp(lx, lw[k:k + 2], mag_db[k:k + 2]))
            if g < gm:
                gm, wp = g, 10 ** lx
    t = h / (1 + h)
    tdb = 20 * np.log10(np.abs(t))
    below = np.nonzero(tdb < -3.0103)[0]
    if below.size and below[0] > 0:
        k = below[0] - 1
        bw = 10 ** _interp_at(lw, tdb, k, -3.0103)
    else:
        bw = math.nan
    cl_den = np.polyadd(den, num)
    stable = bool(np.all(np.roots(cl_den).real < 0))
    return LoopMargins(phase_margin_deg=float(pm), gain_margin_db=float(gm), crossover_hz=wc / (2 * math.pi),
                       phase_crossover_hz=wp / (2 * math.pi), bandwidth_hz=bw / (2 * math.pi),
                       peak_db=float(tdb.max()), stable=stable)
