"""Tracked tip traces of a released strip: reading, validation, the deflection signal, truncation.

Trace format (CSV, see README "Deflection traces")
--------------------------------------------------
* Lines starting with ``#`` are comments (anywhere). The first other line is the header.
* Columns (case-insensitive, any order, extra columns ignored): ``t`` [s], ``x`` and ``y`` [m],
  optionally ``z`` [m]: the tracked tip position in any fixed (tracker) frame. Units must be SI.
* ``t`` strictly increasing; the first row is the instant of release (the strip still at rest in
  its initial deflection; trim earlier rows). The sample rate need not be uniform (360 fps in 003).
* The trace should run until the oscillation has (nearly) died out, so its final value gives the
  rest position.

Every problem raises :class:`~prb_swim.core.errors.InputError` with a one-line message naming the file.

The deflection signal
---------------------
The tip moves (to first order) along one line through its rest position, and a little towards the
clamp as it deflects (foreshortening, second order). :func:`deflection_signal` finds that frame
from the data alone: the rest position r0 (mean of the final, settled part of the trace, else the
mean of the whole trace), the transverse unit vector e_u (principal direction of the motion,
turned so that the fitted path w = a + b u + c u^2 has no linear term, signed so that the initial
deflection is positive) and the axial unit vector e_w (in the plane of motion, pointing away from
the clamp: foreshortening makes w < 0). The signal is u = (p - r0).e_u, w = (p - r0).e_w. When the
trace has not settled, the axial rest is the fitted path's vertex (w at u = 0), not the mean.

Truncation (003 Sec. 2.2): the fit uses the trace only until the oscillation amplitude, the peak
envelope of |u| (one peak per half-cycle, refined by a parabola through the three samples around
it), has fallen to ``fraction`` (default 0.8) of the initial deflection, because the slow creep of
the viscoelastic sheet afterwards would read as extra damping. The cut is where an exponential
fitted to the envelope's first peaks (until the envelope falls below fraction^2) reaches
``fraction`` of its initial value: t_cut = ln(1/fraction) / sigma. Taking the first noisy peak below
the fraction instead made the cut jump by a factor of two between 3 %-noise draws.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.tables import read_table, write_table
from prb_swim.engine import limits

MIN_ROWS = 20          # fewer rows cannot hold two periods at any useful sampling
MIN_PERIODS = 2.0      # the whole trace must hold this many oscillation periods
HYSTERESIS = 0.1       # a half-cycle counts when |u| passes 10 % of the initial deflection
SETTLED_TAIL = 0.1     # the last 10 % of the trace gives the rest position when it has settled
SETTLED_LEVEL = 0.05   # ... i.e. when its half peak-to-peak is below 5 % of the initial deflection


@dataclass
class Trace:
    """A validated tip trace: ``t`` (T,) [s] and ``pos`` (T, d) [m] with d = 2 (x, y) or 3 (x, y, z)."""

    path: str
    t: np.ndarray
    pos: np.ndarray
    columns: list

    @property
    def dim(self) -> int:
        return self.pos.shape[1]

    @property
    def sample_rate(self) -> float:
        """Median sample rate [Hz]."""
        return float(1.0 / np.median(np.diff(self.t)))

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Deflection:
    """The deflection signal of a trace and what was measured from it (see module docstring).

    Attributes:
        trace: the source trace. t (T,) [s] (as in the file). u, w (T,) [m]: transverse and axial
        tip displacement from rest. rest (d,), e_u (d,), e_w (d,): the frame in trace coordinates.
        amplitude0 [m]: initial deflection u at the first row.
        crossings (K,) [s]: zero crossings of u (hysteresis-validated), periods >= 2 guaranteed.
        period [s], frequency [Hz]: damped oscillation from the crossings.
        peak_t, peak_a: half-cycle peaks of |u| (time [s], amplitude [m]), the envelope.
        decay_rate [1/s]: slope of -ln(envelope) over the peaks above 20 % of amplitude0.
        settled: whether the final part of the trace had come to rest (rest = its mean).
        notes: human-readable remarks (e.g. how the rest position was chosen).
    """

    trace: Trace
    t: np.ndarray
    u: np.ndarray
    w: np.ndarray
    rest: np.ndarray
    e_u: np.ndarray
    e_w: np.ndarray
    amplitude0: float
    crossings: np.ndarray
    period: float
    peak_t: np.ndarray
    peak_a: np.ndarray
    decay_rate: float
    settled: bool
    notes: list = field(default_factory=list)

    @property
    def frequency(self) -> float:
        return 1.0 / self.period

    @property
    def n_periods(self) -> float:
        return (len(self.crossings) - 1) / 2.0

    def envelope_fit(self, fraction: float = 0.8) -> tuple[float, float]:
        """(A, sigma): the exponential envelope A exp(-sigma (t - t_first)) fitted (least squares on
        ln|u|) to the initial deflection and the half-cycle peaks until the raw envelope first falls
        below ``fraction``^2 of the initial deflection (at least three peaks)."""
        ts = np.concatenate([[self.t[0]], self.peak_t]) - self.t[0]
        a = np.concatenate([[self.amplitude0], self.peak_a])
        low = np.flatnonzero(a < fraction * fraction * self.amplitude0)
        n = max(int(low[0]) + 1 if low.size else len(a), 4)
        ts, a = ts[:n], a[:n]
        if len(a) < 2:
            return self.amplitude0, 0.0
        slope, icpt = np.polyfit(ts, np.log(np.maximum(a, 1e-300)), 1)
        return float(math.exp(icpt)), float(-slope)

    def truncation_time(self, fraction: float = 0.8) -> float:
        """Time [s] at which the oscillation amplitude has fallen to ``fraction`` of its initial
        value: t_first + ln(1/fraction) / sigma with sigma from :meth:`envelope_fit` (the trace's end
        if it decays more slowly than that or not at all).

        A regression over the peaks, not the first peak found below ``fraction``: with 3 % noise the
        first-crossing rule moved the cut by a factor of two between noise draws (and biased the
        damping through that choice)."""
        if not (0.0 < fraction < 1.0):
            raise InputError(f"truncation fraction must lie strictly between 0 and 1, got {fraction:g}")
        _, sigma = self.envelope_fit(fraction)
        if sigma <= 0:
            return float(self.t[-1])
        return float(min(self.t[0] + math.log(1.0 / fraction) / sigma, self.t[-1]))

    def window(self, fraction: float = 0.8) -> np.ndarray:
        """Boolean mask of the samples used by a fit truncated at ``fraction`` (t <= cut)."""
        return self.t <= self.truncation_time(fraction) + 1e-12


def _fail(path: str, msg: str):
    raise InputError(f"{path}: {msg}")


def read_trace(path, *, min_rows: int = MIN_ROWS) -> Trace:
    """Read and validate a trace CSV (format in the module docstring), through
    :func:`prb_swim.core.tables.read_table` (``#`` comments, blank lines and a UTF-8 BOM accepted)."""
    path = os.fspath(path)
    table = read_table(path, min_rows=0, what="trace (needs a header t,x,y[,z] and data rows)")
    header = [h.lower() for h in table.names]
    missing = [c for c in ("t", "x", "y") if c not in header]
    if missing:
        _fail(path, f"missing column(s) {', '.join(missing)} (header must name t, x, y and optionally z; "
                    f"got {', '.join(table.names) or 'nothing'})")
    for c in ("t", "x", "y", "z"):
        if header.count(c) > 1:
            _fail(path, f"column {c!r} appears twice")
    cols = ["t", "x", "y"] + (["z"] if "z" in header else [])
    names = [table.names[header.index(c)] for c in cols]
    arr = np.column_stack([table.column(n, allow_nan=True) for n in names]).reshape(-1, len(cols))
    if len(arr) < min_rows:
        _fail(path, f"too few rows ({len(arr)}; need at least {min_rows})")
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        _fail(path, f"NaN or infinite value in column {cols[c]!r} (data row {r + 1})")
    big = np.abs(arr) > limits.MAX_MAGNITUDE          # the spec layer's bound (SI): squares stay finite
    if big.any():
        r, c = np.argwhere(big)[0]
        _fail(path, f"value {arr[r, c]:g} in column {cols[c]!r} (data row {r + 1}) is out of range (at most "
                    f"{limits.MAX_MAGNITUDE:g} in size, SI units)")
    dt = np.diff(arr[:, 0])
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0])
        _fail(path, f"time is not strictly increasing (data rows {r + 1}-{r + 2}: t = {arr[r, 0]:g}, "
                    f"{arr[r + 1, 0]:g} s)")
    return Trace(path=path, t=arr[:, 0].copy(), pos=arr[:, 1:].copy(), columns=cols)


def _principal(X: np.ndarray) -> np.ndarray:
    """Principal axes (rows, decreasing variance) of the rows of X (about the origin)."""
    _, _, vt = np.linalg.svd(X, full_matrices=False)
    return vt


def _crossings(t: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """Zero crossings of u with hysteresis h: times (linearly interpolated) at which u changes
    sign, counting only once it has gone beyond +-h on each side."""
    state = 0  # +1 above h, -1 below -h, 0 not yet decided
    out = []
    last_sign_change = None
    for i in range(len(u)):
        if i > 0 and (u[i - 1] > 0) != (u[i] > 0):
            last_sign_change = i
        if u[i] > h:
            s = 1
        elif u[i] < -h:
            s = -1
        else:
            continue
        if state != 0 and s != state and last_sign_change is not None:
            j = last_sign_change
            t0 = t[j - 1] + (t[j] - t[j - 1]) * (0.0 - u[j - 1]) / (u[j] - u[j - 1])
            out.append(t0)
        state = s
    return np.array(out)


def _peaks(t: np.ndarray, u: np.ndarray, cross: np.ndarray):
    """Half-cycle peaks of |u| between consecutive crossings (the first half-cycle, which starts
    at release, is excluded: its peak is the initial deflection). Parabolic refinement."""
    pt, pa = [], []
    bounds = list(cross) + [t[-1] + 1.0]
    for a, b in zip(bounds[:-1], bounds[1:]):
        m = np.flatnonzero((t > a) & (t < b))
        if m.size < 3:
            continue
        k = m[np.argmax(np.abs(u[m]))]
        if b > t[-1] and k == m[-1]:
            break  # the trace ends while |u| still rises: not a peak
        ya = abs(u[k])
        tk = t[k]
        if 0 < k < len(u) - 1:
            y0, y1, y2 = abs(u[k - 1]), abs(u[k]), abs(u[k + 1])
            den = y0 - 2 * y1 + y2
            h0, h1 = t[k] - t[k - 1], t[k + 1] - t[k]
            if den < 0 and abs(h0 - h1) < 1e-6 * (h0 + h1):
                off = 0.5 * (y0 - y2) / den
                if abs(off) <= 1.0:
                    ya = y1 - 0.25 * (y0 - y2) * off
                    tk = t[k] + off * h0
        pt.append(tk)
        pa.append(ya)
    return np.array(pt), np.array(pa)


def deflection_signal(trace: Trace, *, min_periods: float = MIN_PERIODS) -> Deflection:
    """The deflection signal of ``trace`` (module docstring). Raises InputError for a constant
    signal, fewer than ``min_periods`` oscillation periods, or a trace not starting at release."""
    path, t, p = trace.path, trace.t, trace.pos
    T = len(t)
    span = float(np.max(np.ptp(p, axis=0)))
    scale = max(float(np.max(np.abs(p))), 1e-3)
    if span <= 1e-9 * scale or span == 0.0:
        _fail(path, "the tip does not move (constant signal)")
    notes = []
    # Rest position: the final value if the trace has settled, else the mean.
    tail = slice(int(T * (1 - SETTLED_TAIL)), T)
    r_tail = p[tail].mean(axis=0)
    X = p - r_tail
    e = _principal(X)
    u_tmp = X @ e[0]
    a0 = abs(u_tmp[0]) if abs(u_tmp[0]) > 0 else float(np.max(np.abs(u_tmp)))
    tail_amp = 0.5 * float(np.ptp(u_tmp[tail]))
    settled = tail_amp <= SETTLED_LEVEL * max(a0, 1e-300)
    if settled:
        rest = r_tail
        notes.append("rest position: mean of the final 10 % of the trace (settled)")
    else:
        rest = p.mean(axis=0)
        notes.append("rest position: mean of the whole trace (the trace had not settled; "
                     "record it until the strip is at rest)")
    X = p - rest
    e = _principal(X)
    e_u = e[0].copy()
    if trace.dim == 2:
        e_w = np.array([-e_u[1], e_u[0]])
    else:
        e_w = e[1].copy()
    # Turn (e_u, e_w) so the path w(u) has no linear term (PCA tilts towards an asymmetric parabola).
    for _ in range(3):
        u, w = X @ e_u, X @ e_w
        A = np.column_stack([np.ones_like(u), u, u * u])
        coef, *_ = np.linalg.lstsq(A, w, rcond=None)
        phi = math.atan(coef[1])
        e_u, e_w = math.cos(phi) * e_u + math.sin(phi) * e_w, -math.sin(phi) * e_u + math.cos(phi) * e_w
    u, w = X @ e_u, X @ e_w
    A = np.column_stack([np.ones_like(u), u, u * u])
    coef, *_ = np.linalg.lstsq(A, w, rcond=None)
    # The axial rest is the path's vertex w(u = 0): a mean of w would sit towards the clamp by the
    # mean foreshortening whenever the trace has not settled.
    if not settled:
        rest = rest + coef[0] * e_w
        w = w - coef[0]
    if coef[2] > 0:          # foreshortening: the tip nears the clamp as it deflects, so w < 0
        e_w = -e_w
        w = -w
    if u[0] < 0:
        e_u, u = -e_u, -u
    amp0 = float(u[0])
    umax = float(np.max(np.abs(u)))
    if amp0 < 0.5 * umax:
        _fail(path, f"the trace must start at the release, with the tip at its largest deflection; "
                    f"its first row is at {amp0 / umax * 100:.0f} % of the largest (trim the rows before release)")
    cross = _crossings(t, u, HYSTERESIS * amp0)
    periods = (len(cross) - 1) / 2.0 if len(cross) else 0.0
    if len(cross) < 2 * min_periods + 1:
        _fail(path, f"fewer than {min_periods:g} oscillation periods ({max(periods, 0):.1f} found above "
                    f"{HYSTERESIS * 100:.0f} % of the initial deflection)")
    half = np.diff(cross)
    period = 2.0 * float(np.median(half))
    pt, pa = _peaks(t, u, cross)
    sel = pa >= 0.2 * amp0
    if np.count_nonzero(sel) >= 2:
        slope = np.polyfit(pt[sel], np.log(pa[sel]), 1)[0]
        decay = float(max(-slope, 0.0))
    else:
        decay = 0.0
    return Deflection(trace=trace, t=t, u=u, w=w, rest=rest, e_u=e_u, e_w=e_w, amplitude0=amp0,
                      crossings=cross, period=period, peak_t=pt, peak_a=pa, decay_rate=decay,
                      settled=bool(settled), notes=notes)


def write_trace(path, t, pos, comments=()) -> None:
    """Write a trace CSV (``#`` comment lines, header ``t,x,y[,z]``, 9 significant digits), atomically,
    through :func:`prb_swim.core.tables.write_table`."""
    pos = np.asarray(pos, float)
    cols = ["t", "x", "y", "z"][: 1 + pos.shape[1]]
    columns = {"t": np.asarray(t, float)}
    columns.update({c: pos[:, k] for k, c in enumerate(cols[1:])})
    write_table(os.fspath(path), columns, comments=comments)
