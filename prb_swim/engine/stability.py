"""Stable timesteps of a built model: its stiffest spring mode, and the linear drag's limits.

MuJoCo's implicit integrators treat damping implicitly but joint stiffness explicitly, so the step
must resolve the highest natural frequency of the chain: dt < 2 / omega_max (the symplectic-Euler
limit). omega_max^2 is the largest generalised eigenvalue of (K, M) at the rest pose, K the joint
stiffness diagonal and M MuJoCo's joint-space mass matrix (added mass included when folded in).

With a linear (``stokes``) drag the drag itself limits an explicit step (a light link: dt < 2 m / c)
and, once the drag is implicit but the springs are not, the overdamped relaxation does
(dt^2 k < 4 m + 2 dt c, i.e. dt < 2 c / k when m -> 0). :func:`drag_step_limits` finds the largest
stable step of the linearised update by bisection on its spectral radius, for today's explicit
callback path and for :mod:`prb_swim.engine.implicit` (stable at every step for a linear system);
:func:`drive_timestep` is the step the drive needs for accuracy.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np


def highest_frequency(model: mujoco.MjModel) -> float:
    """omega_max [rad/s] of the spring-loaded joints at qpos0 (0 if no joint has stiffness)."""
    import scipy.linalg   # imported when used (heavy)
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


# --------------------------------------------------------------------------------------------------
# The step the fluid's force path allows (linear drag explicit or implicit; see engine.implicit).

def _step_matrix(M, K, B, C, h, implicit_drag):
    """One step's linear map of (q, v) (2n, 2n) at step h: MuJoCo's semi-implicit Euler with the dof
    damping B implicit, the spring K explicit and the drag C explicit (``implicit_drag`` False: the
    passive-callback path under implicitfast), or the linearly implicit update of
    :mod:`prb_swim.engine.implicit` (C, B and K implicit)."""
    n = M.shape[0]
    eye = np.eye(n)
    if implicit_drag:
        A = np.linalg.inv(M + h * (B + C) + h * h * K)
        Gv = eye - h * A @ (B + C) - h * h * A @ K
    else:
        A = np.linalg.inv(M + h * B)
        Gv = eye - h * A @ (B + C)
    Gq = -h * A @ K
    return np.block([[eye + h * Gq, h * Gv], [Gq, Gv]])


def _spectral_radius(G) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(G))))


def linear_stable_step(M, K, B, C, implicit_drag: bool = False, *, h_max: float = 10.0,
                       tol: float = 1e-9) -> float:
    """The largest step h [s] (up to ``h_max``) at which the linearised update of M a = -K q - (B + C) v
    is stable (spectral radius <= 1 + tol), found by bisection on log h; ``inf`` when ``h_max`` is.

    M, K, B, C (n, n): inertia, stiffness, the damping the integrator treats implicitly (dof damping,
    servo kv) and the drag damping (:meth:`prb_swim.engine.implicit.ImplicitDrag.damping`)."""
    def ok(h):
        return _spectral_radius(_step_matrix(M, K, B, C, h, implicit_drag)) <= 1.0 + tol
    if ok(h_max):
        return math.inf
    lo, hi = 1e-12, h_max
    if not ok(lo):
        return 0.0
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-4:
            break
    return lo


def drag_step_limits(model: mujoco.MjModel, damping_matrix) -> dict:
    """Stable steps [s] of ``model`` at qpos0 under its linear drag, explicit and implicit.

    ``damping_matrix(d) -> C (nv, nv)``: the drag's generalised damping at a forwarded ``d``
    (:meth:`prb_swim.engine.implicit.ImplicitDrag.damping`). Returns ``explicit`` (the passive-callback
    path: drag explicit, dof damping and servo kv implicit, springs explicit), ``implicit``
    (:mod:`prb_swim.engine.implicit`: ``inf`` when stable at every step up to 10 s) and ``springs``
    (:func:`stable_timestep` at safety 1, the undamped bound)."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    B, K = joint_gains(model)
    C = damping_matrix(d)
    return {"explicit": linear_stable_step(M, np.diag(K), np.diag(B), C, False),
            "implicit": linear_stable_step(M, np.diag(K), np.diag(B), C, True),
            "springs": stable_timestep(model, 1.0)}


def joint_gains(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(damping (nv,), stiffness (nv,)): dof damping and hinge / slide stiffness, plus the gains of
    joint actuators with a fixed gain and an affine bias (``force = g ctrl + b0 + b1 q + b2 qdot``:
    stiffness ``-b1 gear^2``, damping ``-b2 gear^2``, e.g. a position servo's kp and kv)."""
    damp = np.array(m.dof_damping, float).copy()
    stiff = np.zeros(m.nv)
    slide_hinge = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for j in range(m.njnt):
        if int(m.jnt_type[j]) in slide_hinge:
            stiff[m.jnt_dofadr[j]] += float(np.ravel(m.jnt_stiffness[j])[0])
    for a in range(m.nu):
        if (int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT)
                or int(m.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE)
                or int(m.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_AFFINE)):
            continue
        j = int(m.actuator_trnid[a, 0])
        if int(m.jnt_type[j]) not in slide_hinge:
            continue
        g = float(m.actuator_gear[a, 0])
        dof = int(m.jnt_dofadr[j])
        stiff[dof] += max(-float(m.actuator_biasprm[a, 1]), 0.0) * g * g
        damp[dof] += max(-float(m.actuator_biasprm[a, 2]), 0.0) * g * g
    return damp, stiff


def drive_timestep(frequency: float, steps_per_period: int = 1000) -> float:
    """The step [s] a periodic drive of ``frequency`` [Hz] needs for ~1 % accuracy with a first-order
    step: ``1 / (steps_per_period f)`` (``inf`` without a drive). Measured: the Wiggins-Goldstein
    filament's thrust is -1.2 % off at 1000 steps a period, the microswimmer's speed -1.1 % at 222
    (docs/physics.md); Richardson extrapolation over dt and 2 dt needs about 10x fewer."""
    return math.inf if not frequency > 0 else 1.0 / (steps_per_period * frequency)
