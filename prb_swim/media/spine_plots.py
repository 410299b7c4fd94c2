"""Figures of the bistable spine (003): the ``--plot`` of ``prb-swim spine ...``, ``optimize spine``
and ``fit gantry``. Each writes one PNG through :func:`prb_swim.media.figures.save_figure` (atomic).

Lengths are drawn in mm, speeds in mm/s, angles in degrees; the results are those of
:mod:`prb_swim.systems.spine` (SI).
"""
from __future__ import annotations

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.engine.build import build
from prb_swim.media.figures import plt, save_figure
from prb_swim.media.plot import draw_trajectory
from prb_swim.systems.spine import (GantryFit, LengthTrend, OptimizeResult, SpeedResult, StatesResult,
                                    ThresholdResult, equilibrium, format_setting, forward_axis, load, with_values)

__all__ = ["plot_sweep", "plot_gantry", "plot_states", "plot_threshold", "plot_speed", "plot_optimize"]


def plot_sweep(lengths, speeds, path, *, stderr=None, trend: LengthTrend | None = None, title: str = "") -> None:
    """Speed against constraint length: ``lengths`` (n,) [m], ``speeds`` (n,) [m/s] with their
    standard errors ``stderr`` (n,) [m/s] as error bars; the title gives the trend's slope."""
    L = np.asarray(lengths, float) * 1e3
    v = np.asarray(speeds, float) * 1e3
    se = None if stderr is None else np.asarray(stderr, float) * 1e3
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    ax.errorbar(L, v, yerr=se, fmt="o-", capsize=3, label="simulated (regression, +- s.e.)")
    ax.set_xlabel("constraint length [mm]")
    ax.set_ylabel("mean forward speed [mm/s]")
    slope = "" if trend is None else f" (slope {trend.slope:.3g} mm/s per mm)"
    ax.set_title(title or f"speed vs constraint length{slope}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_gantry(fit: GantryFit, meas: dict, path) -> None:
    """The gantry fit: measured runs and their means against the simulation at the averaged value
    (left), the per-length values with their 95 % intervals and the average (right)."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for L, runs in meas.items():
        ax[0].plot(np.full(len(runs), L * 1e3), np.asarray(runs) * 1e3, "o", color="tab:red", alpha=0.6)
    Ls = np.array([x.constraint_length for x in fit.per_length])
    ax[0].plot(Ls * 1e3, [x.measured_mean * 1e3 for x in fit.per_length], "-", color="tab:red", label="measured mean")
    if fit.simulated_at_value:
        ax[0].plot(Ls * 1e3, [fit.simulated_at_value[L] * 1e3 for L in Ls], "s--", color="tab:blue",
                   label=f"simulated, {fit.parameter} = {fit.value:.4g} {fit.unit}")
    ax[0].set_xlabel("constraint length [mm]")
    ax[0].set_ylabel("mean forward speed [mm/s]")
    ax[0].legend(fontsize=8)
    vals = [x.value for x in fit.per_length]
    err = [[x.value - x.ci95[0] if x.ci95 else 0 for x in fit.per_length],
           [x.ci95[1] - x.value if x.ci95 else 0 for x in fit.per_length]]
    ax[1].errorbar(Ls * 1e3, vals, yerr=err, fmt="o", capsize=3, label="per-length fit (95 % CI)")
    ax[1].axhline(fit.value, color="k", label=f"average {fit.value:.4g} {fit.unit}")
    ax[1].axhspan(fit.ci95[0], fit.ci95[1], color="k", alpha=0.1, label="95 % CI of the average")
    ax[1].set_xlabel("constraint length [mm]")
    ax[1].set_ylabel(f"gantry {fit.parameter} [{fit.unit}]")
    ax[1].legend(fontsize=8)
    save_figure(fig, path)


def plot_states(r: StatesResult, path, spec=None, overrides=()) -> None:
    """The two mirror C states, body frame [mm]: the static rest shapes of the chain
    (:func:`~prb_swim.systems.spine.equilibrium`, servo at zero; the settled runs lie within
    ``equilibrium_error`` of them), the bar, and the settled runs' tip and mid-length points."""
    rm = build(with_values(load(spec, overrides), amplitude_deg=0.0))
    lc = rm.spec.length_constraint.length
    fig, ax = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
    ax.plot([0.0, lc * 1e3], [0.0, 0.0], "-", color="0.3", lw=3, alpha=0.5, label=f"bar ({lc * 1e3:g} mm)")
    for st, c, name in ((r.plus, "tab:blue", "+ (left)"), (r.minus, "tab:orange", "- (right)")):
        eq = equilibrium(rm, st.side or (1 if st is r.plus else -1))
        p = eq.points * 1e3
        ax.plot(p[:, 0], p[:, 1], "-o", ms=3, lw=1.2, color=c, label=f"state {name}: static rest shape")
        ax.plot(*(np.array(st.mid) * 1e3), "D", ms=8, mfc="none", mew=1.5, color=c,
                label=f"state {name}: settled mid-length point, w = {st.w * 1e3:+.1f} mm")
        ax.plot(*(np.array(st.tip) * 1e3), "s", ms=8, mfc="none", mew=1.5, color=c,
                label="settled tips (both states)" if st is r.plus else None)
    ax.plot(0.0, 0.0, "k^", ms=9, label="servo axis (base)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("body x, servo -> tail [mm]")
    ax.set_ylabel("body y (left) [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"bistable states, servo at zero; mirror error {r.shape_mirror_error:.2g} m\n"
                 f"{format_setting(r.setting)}", fontsize=9)
    save_figure(fig, path)


def plot_threshold(r: ThresholdResult, path) -> None:
    """The bisection's trials: each trial's final mid-point deflection over its rest deflection
    (+1: stayed, -1: snapped fully) against the servo amplitude [deg], in trial order, the
    threshold, its bracket and the quasi-static fold."""
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.axvspan(*r.bracket_deg, color="0.9", label=f"bracket {r.bracket_deg[0]:.2f}..{r.bracket_deg[1]:.2f} deg")
    for snapped, c, m, lab in ((True, "tab:green", "o", "snapped"), (False, "tab:red", "x", "did not snap")):
        tr = [(i, x) for i, x in enumerate(r.trials) if x.snapped == snapped]
        if tr:
            ax.plot([x.amplitude_deg for _, x in tr], [x.w_end / abs(x.w_rest) for _, x in tr], m, ms=8, mew=2,
                    color=c, label=lab)
            for i, x in tr:
                ax.annotate(str(i + 1), (x.amplitude_deg, x.w_end / abs(x.w_rest)), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
    ax.axvline(r.amplitude_deg, color="k", lw=1.2, label=f"threshold {r.amplitude_deg:.2f} deg")
    ax.axvline(r.static_fold_deg, color="tab:purple", ls="--", lw=1,
               label=f"quasi-static fold {r.static_fold_deg:.2f} deg")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylim(-1.3, 1.3)
    ax.set_xlabel("servo amplitude [deg]")
    ax.set_ylabel("final / rest mid-point deflection [-]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left")
    ax.set_title(f"snap-through threshold at {r.frequency:g} Hz (numbers: trial order)\n"
                 f"{format_setting(r.setting)}", fontsize=9)
    save_figure(fig, path)


def plot_speed(r: SpeedResult, path, spec=None, overrides=()) -> None:
    """One speed run (``r`` from ``speed(..., keep_run=True)``): the head's forward displacement
    [mm] against time with the regression line whose slope is the speed, and the head's path in the
    horizontal plane [mm] with the strip's shape at nine instants."""
    if r.run is None:
        raise InputError("plot_speed: the speed result has no run (call speed(..., keep_run=True))")
    tr = r.run.traj
    fwd = forward_axis(build(load(spec, overrides)), tr)[0]
    x = (tr.head_pos - tr.head_pos[0]) @ fwd
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    ax[0].plot(tr.t, x * 1e3, "-", lw=1, label="head, along the nose")
    t0, t1 = r.window
    sel = (tr.t >= t0 - 1e-12) & (tr.t <= t1 + 1e-12)
    icpt = float(np.mean(x[sel]) - r.speed * np.mean(tr.t[sel]))
    ax[0].plot([t0, t1], [(icpt + r.speed * t0) * 1e3, (icpt + r.speed * t1) * 1e3], "--", color="k",
               label=f"regression: {r.speed * 1e3:.2f} +- {r.stderr * 1e3:.2g} mm/s")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("forward displacement [mm]")
    ax[0].grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"{r.constraint_length * 1e3:g} mm bar, {r.amplitude_deg:g} deg, {r.frequency:g} Hz, "
                    f"{r.snaps} snaps", fontsize=9)
    for i in np.unique(np.linspace(0, len(tr.t) - 1, 9).astype(int)):
        pts = np.vstack([tr.link_pos[i], tr.tip_pos[i][None]])[:, :2] * 1e3
        ax[1].plot(pts[:, 0], pts[:, 1], "-", lw=0.8, alpha=0.6, color=plt.cm.viridis(tr.t[i] / max(tr.t[-1], 1e-12)))
    ax[1].plot([], [], "-", color=plt.cm.viridis(0.5), label="strip (colour = time)")
    draw_trajectory(ax[1], [("head", tr.head_pos[:, :2])], scale=1e3)
    ax[1].set_xlabel("world x [mm]")
    ax[1].set_ylabel("world y [mm]")
    ax[1].set_title(f"top view; lateral drift {r.lateral * 1e3:+.2f} mm/s", fontsize=9)
    fig.suptitle(f"spine speed ({format_setting(r.setting)})", fontsize=10)
    save_figure(fig, path)


def plot_optimize(r: OptimizeResult, path) -> None:
    """The optimiser's evaluations: constraint length [mm] x servo amplitude [deg], coloured by mean
    speed [mm/s], numbered in order, the optimum starred, the bounds boxed; points that are not
    designs (no rest shape the servo holds) marked x."""
    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    (l0, l1), (a0, a1) = r.bounds["length"], r.bounds["amplitude_deg"]
    ax.add_patch(plt.Rectangle((l0 * 1e3, a0), (l1 - l0) * 1e3, a1 - a0, fill=False, ls=":", color="0.4"))
    h = np.array([(L, A, v) for L, A, v in r.history], float).reshape(-1, 3)
    ok = h[:, 2] != -1.0            # -1: the objective's mark of a point that is not a design
    if ok.any():
        sc = ax.scatter(h[ok, 0] * 1e3, h[ok, 1], c=h[ok, 2] * 1e3, cmap="viridis", s=45, edgecolors="k", zorder=3)
        fig.colorbar(sc, ax=ax, label="mean forward speed [mm/s]")
    if (~ok).any():
        ax.plot(h[~ok, 0] * 1e3, h[~ok, 1], "x", color="tab:red", ms=8, mew=2, label="not a design", zorder=3)
    ax.plot(h[:, 0] * 1e3, h[:, 1], "-", color="0.6", lw=0.6, zorder=2)
    for i, (L, A, _) in enumerate(h):
        ax.annotate(str(i + 1), (L * 1e3, A), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.plot(r.length * 1e3, r.amplitude_deg, "*", ms=22, mfc="none", mec="tab:orange", mew=1.5, zorder=4,
            label=f"best: {r.length * 1e3:.1f} mm, {r.amplitude_deg:.1f} deg, {r.speed * 1e3:.2f} mm/s")
    ax.set_xlabel("constraint length [mm]")
    ax.set_ylabel("servo amplitude [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"spine optimisation: {r.simulations} simulations (budget {r.budget}); numbers: order", fontsize=9)
    save_figure(fig, path)
