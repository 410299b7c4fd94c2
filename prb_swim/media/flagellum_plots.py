"""Figures of the flagellum propeller (000/001): static test, rigs, Table IV, fits, the vehicle's path.

Every figure is a PNG written by :func:`prb_swim.media.figures.save_figure` (atomic, always closed).
Inputs are the results of :mod:`prb_swim.systems.flagellum` (SI units; plotted in the units the
axis labels name).
"""
from __future__ import annotations

import math

import numpy as np

from prb_swim.media.figures import plt, save_figure
from prb_swim.systems.flagellum.drag_lift import ShapeProblem
from prb_swim.systems.flagellum.module import MATERIALS, module_frame
from prb_swim.systems.flagellum.vehicle import VehicleRun

__all__ = ["COLOURS", "plot_static", "plot_swim", "plot_convergence", "plot_table_iv", "plot_speeds_fit",
           "plot_drag_lift_fit", "plot_trajectory"]

#: one colour per filament material
COLOURS = {"Dragon Skin 30": "tab:blue", "Mold Star 30": "tab:orange", "Smooth-Sil 940": "tab:green",
           "ABS": "tab:red"}


# --------------------------------------------------------------------------------------------------
# module rigs (prb_swim.systems.flagellum.module)
def plot_static(results, path: str) -> None:
    """Fig. 9-style plot of :class:`~prb_swim.systems.flagellum.module.StaticResult` s: base forces
    and torques against time, one colour per module, whole-turn means dashed. Components in the
    module frame (two lateral, then axial = the module axis, motor -> filament)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True, constrained_layout=True)
    names = ("lateral 1", "lateral 2", "axial")
    for k, r in enumerate(results):
        E = module_frame(r.axis)
        c = plt.cm.tab10(k)
        for row, (series, mean, unit) in enumerate(((r.force, r.mean_force, "N"), (r.torque, r.mean_torque, "N m"))):
            local = series @ E
            mloc = mean @ E
            for j in range(3):
                a = ax[row, j]
                a.plot(r.t, local[:, j], color=c, lw=0.8,
                       label=f"{r.material} ({r.fraction:.2f} omega_max)" if row == j == 0 else None)
                a.hlines(mloc[j], r.window[0], r.window[1], colors=[c], linestyles="--", lw=1.4)
                a.set_title(f"{'force' if row == 0 else 'torque'} {names[j]} [{unit}]", fontsize=9)
    for row in range(2):
        for j in range(3):
            # scale to the running regime, not the start-up spike (motor spinning up from rest)
            vals = np.concatenate([((r.force if row == 0 else r.torque)[r.t > 0.1 * r.t[-1]]
                                    @ module_frame(r.axis))[:, j] for r in results])
            if vals.size:
                lo, hi = float(vals.min()), float(vals.max())
                pad = 0.1 * max(hi - lo, 1e-9)
                ax[row, j].set_ylim(lo - pad, hi + pad)
    for a in ax[1]:
        a.set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle("Static test: wrench the module exerts on the held canister (dashed: whole-turn means)",
                 fontsize=10)
    save_figure(fig, path)


def plot_swim(results, path: str) -> None:
    """Canister position along the forward direction against time (one line per
    :class:`~prb_swim.systems.flagellum.module.SwimResult`), the fitted steady speed over its window
    dashed; for a hull (``meta["mount"] == "hull"``) also the top-view path."""
    hull = any(r.traj is not None and r.meta.get("mount") == "hull" for r in results)
    fig, ax = plt.subplots(1, 2 if hull else 1, figsize=(12 if hull else 7, 4.5), constrained_layout=True,
                           squeeze=False)
    for k, r in enumerate(results):
        tr = r.traj
        c = plt.cm.tab10(k % 10)
        x = (tr.head_pos - tr.head_pos[0]) @ r.forward
        ax[0, 0].plot(tr.t, x, color=c, lw=1, label=f"{r.material} {r.fraction:.2f}: {r.speed * 100:.2f} cm/s")
        t0, t1 = r.window
        xm = np.interp(t0, tr.t, x)
        ax[0, 0].plot([t0, t1], [xm, xm + r.speed * (t1 - t0)], "--", color=c, lw=1.5)
        if hull:
            ax[0, 1].plot(tr.head_pos[:, 0], tr.head_pos[:, 1], color=c, lw=1)
    ax[0, 0].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("canister displacement, forward [m]")
    ax[0, 0].legend(fontsize=8)
    if hull:
        ax[0, 1].set_aspect("equal", adjustable="datalim")
        ax[0, 1].set_xlabel("x [m]")
        ax[0, 1].set_ylabel("y [m]")
        ax[0, 1].set_title("top view", fontsize=9)
    save_figure(fig, path)


def plot_convergence(result: dict, path: str) -> None:
    """Steady slide speed against the filament link count (the dict of
    :func:`prb_swim.systems.flagellum.module.convergence`)."""
    rows = result["rows"]
    n = [r["links"] for r in rows]
    v = [r["speed"] * 100 for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    ax.plot(n, v, "o-")
    if result["converged_from"] is not None:
        ax.axvline(result["converged_from"], ls="--", color="gray",
                   label=f"changes < {result['tolerance'] * 100:.0f} % from {result['converged_from']} links")
        ax.legend(fontsize=8)
    ax.set_xlabel("filament links")
    ax.set_ylabel("steady speed [cm/s]")
    save_figure(fig, path)


# --------------------------------------------------------------------------------------------------
# merry-go-round (prb_swim.systems.flagellum.merry_go_round)
def plot_table_iv(res, path: str) -> None:
    """Speeds against motor speed (ours, the paper's experiment and model) and the arm's spin-up at
    omega_max (cf. 001 Fig. 12), from a :class:`~prb_swim.systems.flagellum.merry_go_round.TableIV`."""
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    col = COLOURS
    for mat in MATERIALS:
        rows = [x for x in res.rows if x.material == mat]
        if not rows:
            continue
        fr = [x.fraction for x in rows]
        ax[0].plot(fr, [x.speed * 1e3 for x in rows], "o-", color=col[mat], label=f"{mat}: ours")
        ax[0].plot(fr, [x.paper_exp * 1e3 for x in rows], "s--", mfc="none", color=col[mat], label="001 exp.")
        ax[0].plot(fr, [x.paper_model * 1e3 for x in rows], "x:", color=col[mat], label="001 model")
        top = max(rows, key=lambda x: x.fraction).result
        ax[1].plot(top.t, top.tangential * 1e3, color=col[mat], lw=0.8,
                   label=f"{mat}, {top.fraction:.2f} omega_max")
        ax[1].axhline(top.speed * 1e3, color=col[mat], ls="--", lw=0.8)
    ax[0].axhline(0, color="k", lw=0.5)
    ax[0].set_xlabel("motor speed / omega_max")
    ax[0].set_ylabel("canister speed [mm/s] (+ canister first)")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("tangential speed [mm/s]")
    ax[1].set_title("arm spin-up (dashed: steady speed)", fontsize=9)
    ax[1].legend(fontsize=7)
    save_figure(fig, path)


def plot_speeds_fit(res, path: str) -> None:
    """Measured and fitted speeds against motor speed, per material, of a
    :class:`~prb_swim.systems.flagellum.merry_go_round.SpeedsFit`."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    col = COLOURS
    for mat in res.data.materials():
        idx = [i for i, m in enumerate(res.data.material) if m == mat]
        fr = [res.data.fraction[i] for i in idx]
        ax.plot(fr, [res.data.speed[i] * 1e3 for i in idx], "s", mfc="none", color=col[mat],
                label=f"{mat}: measured")
        order = np.argsort(fr)
        ax.plot(np.array(fr)[order], np.array([res.simulated[i].speed * 1e3 for i in idx])[order], "o-",
                color=col[mat], label="fitted model")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("motor speed / omega_max")
    ax.set_ylabel("canister speed [mm/s]")
    ax.set_title(f"merry-go-round fit ({res.mode}), rmse {res.rmse * 1e3:.3g} mm/s", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, path)


# --------------------------------------------------------------------------------------------------
# drag-lift fit (prb_swim.systems.flagellum.drag_lift)
def plot_drag_lift_fit(res, path: str, title: str = "") -> None:
    """Measured (dots) against fitted (lines) marker paths, top and side view, and the residual
    distance of every marker over time, for the FitResult of
    :func:`prb_swim.systems.flagellum.drag_lift.fit_drag_lift` (its ``problem`` attribute)."""
    prob: ShapeProblem = res.problem
    md = prob.markers
    pred = prob.predict(res.values)
    meas = md.pos
    ax_ = prob.axis
    # side view: radial distance from the axis against the depth along it
    rel_m, rel_p = meas - prob.base, pred - prob.base
    ax_m, ax_p = rel_m @ ax_, rel_p @ ax_
    r_m = np.linalg.norm(rel_m - ax_m[..., None] * ax_, axis=-1)
    r_p = np.linalg.norm(rel_p - ax_p[..., None] * ax_, axis=-1)
    dist = np.linalg.norm(pred - meas, axis=2)
    K = md.n_markers
    colors = plt.cm.viridis(np.linspace(0, 0.9, K))
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.6), constrained_layout=True)
    for k in range(K):
        lab = f"m{k + 1} (s = {prob.arc_lengths[k] * 1e3:.0f} mm)"
        ax[0].plot(meas[:, k, 0] * 1e3, meas[:, k, 1] * 1e3, ".", ms=3, color=colors[k])
        ax[0].plot(pred[:, k, 0] * 1e3, pred[:, k, 1] * 1e3, "-", lw=1, color=colors[k], label=lab)
        ax[1].plot(r_m[:, k] * 1e3, -ax_m[:, k] * 1e3, ".", ms=3, color=colors[k])
        ax[1].plot(r_p[:, k] * 1e3, -ax_p[:, k] * 1e3, "o", ms=7, mfc="none", mew=1.2, color="k", zorder=3)
        ax[2].plot(md.t, dist[:, k] * 1e3, "-", lw=1, color=colors[k], label=lab)
    ax[1].plot(np.r_[0.0, r_p.mean(0)] * 1e3, np.r_[0.0, -ax_p.mean(0)] * 1e3, "-", color="0.5", lw=1, zorder=2,
               label="fitted shape (turn mean)")
    ax[1].legend(fontsize=7)
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_xlabel("x [mm]")
    ax[0].set_ylabel("y [mm]")
    ax[0].set_title("top view: measured (dots), fitted (lines)", fontsize=9)
    ax[0].legend(fontsize=7)
    ax[1].set_xlabel("distance from the module axis [mm]")
    ax[1].set_ylabel("along the axis from the base (negative: towards the tip) [mm]")
    ax[1].set_title("side view (radius, axial): measured dots, fitted black circles", fontsize=9)
    ax[2].set_xlabel("t [s] since the motor started")
    ax[2].set_ylabel("|simulated - measured| [mm]")
    ax[2].set_title("residual distance per marker", fontsize=9)
    e = res.extra["errors_at_fit"]
    v = res.values
    fig.suptitle(title or f"drag-lift fit ({res.extra['material']}, {res.extra['fraction']:.3g} omega_max): "
                          f"C_D = {v['cd']:.3g}, C_L = {v['cl']:.3g}; mean error {e['mean_error_pct']:.2g} %, "
                          f"tip {e['tip_error_pct']:.2g} % of the module length", fontsize=10)
    save_figure(fig, path)


# --------------------------------------------------------------------------------------------------
# vehicle (prb_swim.systems.flagellum.vehicle)
def plot_trajectory(runs, path: str, title: str = "") -> None:
    """Top view (world x-y, cm) of the shell's path for one or more
    :class:`~prb_swim.systems.flagellum.vehicle.VehicleRun` s, with heading arrows."""
    if isinstance(runs, VehicleRun):
        runs = [runs]
    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    for i, r in enumerate(runs):
        c = plt.cm.tab10(i % 10)
        lab = f"{r.mode} ({r.fraction:g} x omega_max): {r.speed * 100:.2f} cm/s"
        if r.mode == "steer":
            lab += f", {math.degrees(r.turn_rate):+.2f} deg/s"
        ax.plot(r.pos[:, 0] * 100, r.pos[:, 1] * 100, "-", color=c, lw=1.2, label=lab)
        n_arrows = 12
        idx = np.unique(np.linspace(0, len(r.t) - 1, n_arrows).astype(int))
        span = max(np.ptp(r.pos[:, 0]), np.ptp(r.pos[:, 1]), 0.05) * 100
        L = 0.06 * span
        ax.quiver(r.pos[idx, 0] * 100, r.pos[idx, 1] * 100, L * np.cos(r.yaw[idx]), L * np.sin(r.yaw[idx]),
                  color=c, angles="xy", scale_units="xy", scale=1, width=0.004)
        ax.plot(r.pos[0, 0] * 100, r.pos[0, 1] * 100, "o", color=c, ms=5)
        tp = r.meta.get("protocol_time")
        if r.mode == "straight" and tp is not None and r.t[-1] >= tp - 1e-9:
            px, py = np.interp(tp, r.t, r.pos[:, 0]) * 100, np.interp(tp, r.t, r.pos[:, 1]) * 100
            ax.plot(px, py, "s", color=c, ms=6,
                    label=f"after {tp:g} s of running (001's protocol): {r.meta['protocol_distance'] * 100:.1f} cm")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "vehicle path (top view; arrows: heading)", fontsize=10)
    save_figure(fig, path)
