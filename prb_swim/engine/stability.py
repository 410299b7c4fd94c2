"""Stable explicit timestep of a built model from its stiffest mode.

MuJoCo's implicit integrators treat damping implicitly but joint stiffness explicitly, so the step
must resolve the highest natural frequency of the chain: dt < 2 / omega_max (the symplectic-Euler
limit). omega_max^2 is the largest generalised eigenvalue of (K, M) at the rest pose, K the joint
stiffness diagonal and M MuJoCo's joint-space mass matrix (added mass included when folded in).
"""
from __future__ import annotations

import mujoco
import numpy as np
import scipy.linalg


def highest_frequency(model: mujoco.MjModel) -> float:
    """omega_max [rad/s] of the spring-loaded joints at qpos0 (0 if no joint has stiffness)."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)  # mujoco >= 4 takes d; see FACTS
    k = np.zeros(model.nv)
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            k[model.jnt_dofadr[j]] = np.ravel(model.jnt_stiffness[j])[0]
    idx = np.flatnonzero(k > 0)
    if idx.size == 0:
        return 0.0
    # Condense the unsprung dofs (mount, motor) out by treating them as free: the sprung block's
    # Schur complement is the effective mass the springs see.
    free = np.setdiff1d(np.arange(model.nv), idx)
    Ms = M[np.ix_(idx, idx)]
    if free.size:
        Mf = M[np.ix_(free, free)] + 1e-300 * np.eye(free.size)
        Ms = Ms - M[np.ix_(idx, free)] @ np.linalg.solve(Mf, M[np.ix_(free, idx)])
    w2 = scipy.linalg.eigh(np.diag(k[idx]), Ms, eigvals_only=True)
    return float(np.sqrt(max(w2.max(), 0.0)))


def stable_timestep(model: mujoco.MjModel, safety: float = 0.5) -> float:
    """A timestep [s] the chain's stiffest mode tolerates: ``safety * 2 / omega_max`` (inf if none)."""
    w = highest_frequency(model)
    return float("inf") if w == 0 else safety * 2.0 / w
