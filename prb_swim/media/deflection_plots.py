"""Figures of the deflection fit (:mod:`prb_swim.fitting.deflection`): the measured against the fitted
tip trace (``prb-swim fit deflection --plot``)."""
from __future__ import annotations

import numpy as np

from prb_swim.fitting.deflection import DeflectionProblem
from prb_swim.fitting.fitter import FitResult
from prb_swim.media.figures import plt, save_figure

__all__ = ["plot_fit"]


def plot_fit(res: FitResult, path: str, title: str = "") -> None:
    """Measured against fitted tip trace (u and w), each with its residual (measured - fitted)
    below, the fitted window shaded, the cut marked."""
    prob: DeflectionProblem = res.problem
    defl = prob.defl
    tau_all = defl.t - defl.t[0]
    t_show = min(tau_all[-1], max(4.0 * prob.tau[-1], 6.0 * defl.period))
    sel = tau_all <= t_show
    dense = np.linspace(0.0, t_show, 4000)
    n_meas = int(sel.sum())
    # one extra simulation over the plotted range, at the measured times and a dense grid (last = latest)
    both = prob.curve(res.values, np.concatenate([tau_all[sel], dense]))
    at_meas, pred = both[:n_meas], both[n_meas:]
    ms = 1e3
    cut = prob.tau[-1] * ms
    fig, ax = plt.subplots(4, 1, figsize=(9, 8.5), sharex=True, height_ratios=(2.2, 1, 2.2, 1),
                           constrained_layout=True)
    for i, meas, k, lab in ((0, defl.u, 0, "transverse u"), (2, defl.w, 1, "axial w")):
        a, ar = ax[i], ax[i + 1]
        for x in (a, ar):
            x.axvspan(0, cut, color="0.9", label="fitted window" if x is a else None)
            x.axvline(cut, color="tab:red", lw=1, ls="--",
                      label=f"truncation (amplitude {prob.truncate:g} of initial)" if x is a else None)
        a.plot(tau_all[sel] * ms, meas[sel] * 1e3, ".", ms=3, color="k", label="measured")
        a.plot(dense * ms, pred[:, k] * 1e3, "-", lw=1.0, color="tab:blue", label="fitted model")
        a.set_ylabel(f"{lab} [mm]")
        r = meas[sel] - at_meas[:, k]
        win = tau_all[sel] <= prob.tau[-1] + 1e-12
        rms = float(np.sqrt(np.mean(r[win] ** 2))) if win.any() else float("nan")
        ar.plot(tau_all[sel] * ms, r * 1e3, ".-", ms=2, lw=0.5, color="k")
        ar.axhline(0.0, color="tab:blue", lw=0.8)
        ar.set_ylabel(f"{lab.split()[-1]} residual [mm]")
        ar.set_title(f"measured - fitted; RMS {rms * 1e3:.3g} mm in the fitted window", fontsize=8)
    pk = (defl.peak_t - defl.t[0]) <= t_show
    ax[0].plot((defl.peak_t[pk] - defl.t[0]) * ms, defl.peak_a[pk] * 1e3, "v", ms=4, color="tab:orange",
               label="|u| peaks (envelope)")
    amp, sig = defl.envelope_fit(prob.truncate)
    ax[0].plot(dense * ms, amp * np.exp(-sig * dense) * 1e3, ":", lw=1, color="tab:orange",
               label="envelope fit (sets the cut)")
    ax[0].legend(fontsize=7, ncol=3)
    ax[3].set_xlabel("time after the first sample [ms]")
    k, c = res.values["stiffness"], res.values["damping"]
    fig.suptitle(title or f"deflection fit: k = {k:.4g} N m/rad, c = {c:.4g} N m s/rad, "
                          f"RMSE {res.rmse * 1e3:.3g} mm", fontsize=10)
    save_figure(fig, path, dpi=110)
