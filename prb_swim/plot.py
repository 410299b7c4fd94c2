"""Plots of a run (matplotlib, Agg backend; no display needed)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import atomic_path  # noqa: E402


def plot_run(traj, path: str, title: str = "") -> None:
    """Tip trace, joint angles and rod shapes of a trajectory, written atomically to ``path`` (PNG)."""
    fig, ax = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    t = traj.t
    for k, lab in enumerate("xyz"):
        ax[0].plot(t, (traj.tip_pos[:, k] - traj.base_pos[:, k]) * 1e3, label=f"tip {lab} - base {lab}")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("tip relative to base [mm]")
    ax[0].legend(fontsize=8)
    n = traj.joint_angles.shape[1]
    for j in np.unique(np.linspace(0, n - 1, min(n, 5)).astype(int)):
        ax[1].plot(t, np.degrees(traj.joint_angles[:, j]), label=traj.joint_names[j])
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("joint angle [deg]")
    ax[1].legend(fontsize=8)
    # Show the shape in the world plane it moves in most.
    span = np.ptp(np.concatenate([traj.link_pos.reshape(-1, 3), traj.tip_pos]), axis=0)
    a, b = sorted(np.argsort(span)[-2:])
    for i in np.unique(np.linspace(0, len(t) - 1, 9).astype(int)):
        pts = np.vstack([traj.link_pos[i], traj.tip_pos[i][None]])
        c = plt.cm.viridis(t[i] / max(t[-1], 1e-12))
        ax[2].plot(pts[:, a] * 1e3, pts[:, b] * 1e3, "-o", ms=2, color=c)
    ax[2].set_aspect("equal", adjustable="datalim")
    ax[2].set_xlabel(f"{'xyz'[a]} [mm]")
    ax[2].set_ylabel(f"{'xyz'[b]} [mm]")
    ax[2].set_title("shape (colour = time)", fontsize=9)
    if title:
        fig.suptitle(title)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
