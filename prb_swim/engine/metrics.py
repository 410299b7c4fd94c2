"""Metrics shared by every system: regression speed, cycle means, mechanical power.

All inputs are SI; times in s, positions in m, forces in N, torques in N m, power in W.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prb_swim.core.errors import InputError


def _series(name: str, x, ndim=(1, 2)) -> np.ndarray:
    a = np.asarray(x, float)
    if a.ndim not in ndim or a.shape[0] < 2:
        raise InputError(f"{name}: needs at least 2 samples, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: contains NaN or infinite values")
    return a


def _window(t: np.ndarray, window) -> np.ndarray:
    if window is None:
        return np.ones(len(t), bool)
    t0, t1 = window
    mask = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    if mask.sum() < 2:
        raise InputError(f"window: [{t0}, {t1}] s holds fewer than 2 samples")
    return mask


@dataclass(frozen=True)
class SpeedFit:
    """Least-squares fit of position against time.

    speed [m/s]: norm of ``velocity``; velocity (D,) [m/s] slope per coordinate; stderr (D,) [m/s]
    standard error of each slope; window (t0, t1) [s].
    """

    speed: float
    velocity: np.ndarray
    stderr: np.ndarray
    window: tuple


def mean_speed(t, pos, window=None) -> SpeedFit:
    """Mean velocity by linear regression of ``pos`` (T,) or (T, D) on ``t`` (T,) over ``window``.

    Regression rather than end-point differences, so oscillation within the window (a swimmer's
    stroke) does not bias the result as much as where the window happens to end.
    """
    t = _series("t", t, (1,))
    p = _series("pos", pos)
    if p.shape[0] != t.shape[0]:
        raise InputError(f"pos: {p.shape[0]} samples but t has {t.shape[0]}")
    p2 = p.reshape(len(t), -1)
    mask = _window(t, window)
    tw, pw = t[mask], p2[mask]
    tc = tw - tw.mean()
    sxx = float(tc @ tc)
    if sxx <= 0:
        raise InputError("t: all sample times in the window are equal")
    slope = tc @ (pw - pw.mean(axis=0)) / sxx
    resid = pw - pw.mean(axis=0) - np.outer(tc, slope)
    dof = max(len(tw) - 2, 1)
    stderr = np.sqrt((resid ** 2).sum(axis=0) / dof / sxx)
    return SpeedFit(speed=float(np.linalg.norm(slope)), velocity=slope, stderr=stderr,
                    window=(float(tw[0]), float(tw[-1])))


def forward_speed(t, pos, forward=(-1.0, 0.0, 0.0), window=None) -> tuple[float, float]:
    """THE swimming-speed metric: (speed, stderr) [m/s] of ``pos`` along ``forward``.

    ``pos`` (T, 3) [m] is the head's (or carriage's) position at times ``t`` (T,) [s]; ``forward`` (3,)
    the unit direction the swimmer is heading (a rod's nose points along -x of its rest axis, so the
    default is -x); ``window`` (t0, t1) [s] the regression window (default: the whole run). The speed is
    the least-squares slope (:func:`mean_speed`) projected on ``forward``, its standard error
    likewise. Every command that reports a swimming speed uses this function.
    """
    f = np.asarray(forward, float).reshape(-1)
    n = float(np.linalg.norm(f))
    if not (n > 0 and np.isfinite(n)):
        raise InputError(f"forward: must be a non-zero finite direction, got {forward!r}")
    fit = mean_speed(t, pos, window)
    v = np.asarray(fit.velocity, float).reshape(-1)
    if v.shape != f.shape:
        raise InputError(f"forward: {f.size} components but pos has {v.size}")
    f = f / n
    return float(v @ f), float(np.sqrt(np.sum((np.asarray(fit.stderr, float).reshape(-1) * f) ** 2)))


def cycle_window(t, frequency: float, start: float | None = None) -> tuple[float, float, int]:
    """The longest span of whole actuation cycles in ``t``, starting at ``start`` [s].

    Returns (t0, t1, n_cycles). Raises InputError if not even one cycle fits.
    """
    t = _series("t", t, (1,))
    if not (frequency > 0 and math.isfinite(frequency)):
        raise InputError(f"frequency: must be positive, got {frequency}")
    t0 = float(t[0]) if start is None else float(start)
    n = int(math.floor((float(t[-1]) - t0) * frequency + 1e-9))
    if n < 1:
        raise InputError(f"t: less than one whole cycle of {frequency:g} Hz after t = {t0:g} s")
    return t0, t0 + n / frequency, n


def cycle_mean(t, x, frequency: float, start: float | None = None) -> np.ndarray:
    """Time mean of ``x`` (T,) or (T, D) over whole cycles of ``frequency`` [Hz] from ``start`` [s].

    Trapezoidal integral over [t0, t0 + n/f] (samples interpolated at the ends) divided by n/f.
    """
    t = _series("t", t, (1,))
    x = _series("x", x)
    if x.shape[0] != t.shape[0]:
        raise InputError(f"x: {x.shape[0]} samples but t has {t.shape[0]}")
    t0, t1, _ = cycle_window(t, frequency, start)
    x2 = x.reshape(len(t), -1)
    inside = (t > t0) & (t < t1)
    tt = np.concatenate([[t0], t[inside], [t1]])
    xs = np.column_stack([np.interp(tt, t, x2[:, k]) for k in range(x2.shape[1])])
    mean = np.trapezoid(xs, tt, axis=0) / (t1 - t0)
    return mean.reshape(x.shape[1:]) if x.ndim > 1 else float(mean[0])


def mean_power(traj, frequency: float, start: float | None = None) -> float:
    """Mean mechanical motor power [W] of a :class:`~prb_swim.engine.simulate.Trajectory` over whole cycles."""
    return cycle_mean(traj.t, traj.motor_power, frequency, start)


def summary(traj, frequency: float | None = None, start: float | None = None) -> dict:
    """Headline numbers of a run: the forward speed, cycle-mean base force/torque and power.

    ``speed`` [m/s] is :func:`forward_speed` of the head along -x over ``[start, end]`` (the whole run
    without ``start``), ``speed_stderr`` its standard error: the same metric and window the ``rod``
    sweep evaluator reports (second half of the run), so a run gives one speed whichever command
    reports it."""
    t = traj.t
    out = {"duration": float(t[-1] - t[0]), "samples": int(len(t)),
           "tip_final": [float(v) for v in traj.tip_pos[-1]]}
    out["speed"], out["speed_stderr"] = forward_speed(t, traj.head_pos, window=None if start is None
                                                      else (start, float(t[-1])))
    if frequency and frequency > 0:
        try:
            out["mean_base_force"] = [float(v) for v in cycle_mean(t, traj.base_force, frequency, start)]
            out["mean_base_torque"] = [float(v) for v in cycle_mean(t, traj.base_torque, frequency, start)]
            out["mean_power"] = float(cycle_mean(t, traj.motor_power, frequency, start))
        except InputError:
            pass
    return out
