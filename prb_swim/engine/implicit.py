"""Linearly implicit step for the linear (``stokes``) drag: a swimmer stepped at its drive's time scale.

At low Reynolds number the drag dominates the inertia, and an explicit drag force limits the step to
``dt < 2 m / c`` per mode; with the drag implicit but the joint springs explicit (MuJoCo's implicit
integrators treat damping, not stiffness, implicitly) the overdamped relaxation of the stiffest mode,
rate ``k / c``, limits it to ``dt < 2 c / k``. Both are far below the drive period of a stiff, nearly
inertia-free tail (1e-5 s for the Wiggins-Goldstein filament at 1 Hz). This module steps such models
with the linearised backward-Euler update

    (M + dt (C + B) + dt^2 K) qacc = qfrc_smooth + qfrc_constraint - dt K qvel

and then MuJoCo's own semi-implicit Euler advance (``mj_Euler`` with ``mjDSBL_EULERDAMP`` set, so
that it only integrates: ``qvel += dt qacc``, ``qpos += dt qvel``). Here

- ``M`` is MuJoCo's joint-space inertia (armature and folded-in added mass included);
- ``C = sum_i J_i^T D_i J_i`` is the drag's generalised damping matrix, assembled from the fluid
  elements of :mod:`prb_swim.engine.hydro` (their linear coefficients ``lin``/``rlin``, the same
  elements the force kernel uses) by the composite-rigid-body recursion: each body's 6x6 drag
  "inertia" about its tree's com, summed over subtrees, projected on MuJoCo's ``cdof``. It is the
  exact velocity Jacobian of the linear drag at the current configuration (tested by finite
  differences of the force kernel);
- ``B`` the dof damping (joint damping, the motor's back-EMF, ...) plus the velocity gains of
  joint actuators with an affine bias (a position servo's ``kv``), ``K`` the joint stiffness plus
  those actuators' position gains (``kp``).

The right-hand side is MuJoCo's own: ``mj_forward`` computes every force at the state the step starts
from (our passive callback adds the drag there, exactly as on the explicit path), and the constraint
forces. Nothing else changes: kinematics, actuation, sensors, the stepping loop and its divergence rule
are MuJoCo's and :mod:`prb_swim.engine.stepping`'s. For a linear system the update is unconditionally
stable (backward Euler); it is first order, like MuJoCo's Euler and implicitfast, and reduces to the
explicit path's result as ``dt -> 0`` (tested where both are stable). The position dependence of ``C``
and ``K`` (the drag's direction turning with the links) stays explicit, as the Coriolis terms do under
``implicitfast``.

Only the linear law is treated so: the quadratic ``drag`` model keeps the explicit callback path (its
regime is inertial, and its step is set by the joint stiffness, not by the drag). ``rk4`` models keep
the explicit path too. The switch is the spec's ``environment.fluid.implicit`` (default ``true``; it
applies to ``model = "stokes"`` only).

Cost: one ``mj_forward`` (with the callback), one ``mj_fullM`` and one compiled kernel (assembly and a
dense Cholesky solve of nv x nv, ~2-4 us at 20 links), one ``mj_Euler``: about 1.5-2x an explicit
callback step, at a step set by the drive instead of the drag (see ``scripts/bench_stokes.py``).
"""
from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from prb_swim.engine import hydro
from prb_swim.engine.stability import drag_step_limits, drive_timestep, joint_gains, stable_timestep

try:
    import numba
except ImportError:  # pragma: no cover
    numba = None

__all__ = ["applies", "ImplicitDrag", "SCHEMES", "coefficients", "scheme", "stepper", "step_limits"]

_EULERDAMP = int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
_RK4 = int(mujoco.mjtIntegrator.mjINT_RK4)


def applies(spec) -> bool:
    """Whether ``spec`` is stepped with the implicit linear drag (fluid ``stokes`` with ``implicit``
    on, and an integrator other than rk4)."""
    fl = spec.fluid
    return fl.model == "stokes" and getattr(fl, "implicit", True) and spec.simulation.integrator != "rk4"


def _damping_matrix_py(xpos, xmat, subtree_com, cdof, rootid, parentid, dof_bodyid, dof_parentid,
                       e_body, e_pos, e_lin, e_rlin, body6, work, C):
    """C (nv, nv) [N s/m ...] = sum_i J_i^T D_i J_i of the linear drag elements (see module doc).

    body6 (nbody, 6, 6) is work space (overwritten): each body's drag 'inertia' in MuJoCo's com-based
    motion coordinates [angular; linear at the tree's com], then its subtree's sum; work (5, 3, 6)
    more work space (no allocation in the kernel)."""
    nb = xpos.shape[0]
    nv = C.shape[0]
    for b in range(nb):
        for i in range(6):
            for j in range(6):
                body6[b, i, j] = 0.0
    for e in range(e_body.shape[0]):
        b = e_body[e]
        R = xmat[b]
        c = subtree_com[rootid[b]]
        px, py, pz = e_pos[e, 0], e_pos[e, 1], e_pos[e, 2]
        r0 = xpos[b, 0] + R[0] * px + R[1] * py + R[2] * pz - c[0]
        r1 = xpos[b, 1] + R[3] * px + R[4] * py + R[5] * pz - c[1]
        r2 = xpos[b, 2] + R[6] * px + R[7] * py + R[8] * pz - c[2]
        # world-frame element matrices Dw = R diag(lin) R^T, Dr = R diag(rlin) R^T (work[0], work[1])
        Dw = work[0]
        Dr = work[1]
        X = work[2]
        DX = work[3]
        for i in range(3):
            for j in range(3):
                s = 0.0
                sr = 0.0
                for k in range(3):
                    s += R[3 * i + k] * e_lin[e, k] * R[3 * j + k]
                    sr += R[3 * i + k] * e_rlin[e, k] * R[3 * j + k]
                Dw[i, j] = s
                Dr[i, j] = sr
        # S = [-[r]x | I] maps [w; v] to the element's velocity; X = [r]x
        X[0, 0], X[0, 1], X[0, 2] = 0.0, -r2, r1
        X[1, 0], X[1, 1], X[1, 2] = r2, 0.0, -r0
        X[2, 0], X[2, 1], X[2, 2] = -r1, r0, 0.0
        # blocks of S^T Dw S: ang-ang X^T Dw X, ang-lin -X^T Dw, lin-ang -Dw X, lin-lin Dw
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += Dw[i, k] * X[k, j]
                DX[i, j] = s
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += X[k, i] * DX[k, j]
                body6[b, i, j] += s + Dr[i, j]
                body6[b, i, 3 + j] -= DX[j, i]      # -(X^T Dw)_{ij} = -(Dw X)_{ji} (Dw symmetric)
                body6[b, 3 + i, j] -= DX[i, j]
                body6[b, 3 + i, 3 + j] += Dw[i, j]
    for b in range(nb - 1, 0, -1):
        p = parentid[b]
        if p > 0:
            for i in range(6):
                for j in range(6):
                    body6[p, i, j] += body6[b, i, j]
    for i in range(nv):
        for j in range(nv):
            C[i, j] = 0.0
    F = work[4, 0]
    for i in range(nv):
        b = dof_bodyid[i]
        for k in range(6):
            s = 0.0
            for m in range(6):
                s += body6[b, k, m] * cdof[i, m]
            F[k] = s
        j = i
        while j >= 0:
            s = 0.0
            for k in range(6):
                s += cdof[j, k] * F[k]
            C[i, j] = s
            C[j, i] = s
            j = dof_parentid[j]


def _solve_py(M, C, cd, ck, cv, damp, stiff, qvel, rhs, qacc):
    """qacc = (M + cd (C + diag damp) + ck diag stiff)^-1 (rhs - cv stiff qvel), a dense Cholesky
    solve (M is overwritten with the factor). Backward Euler: (cd, ck, cv) = (dt, dt^2, dt); the
    midpoint scheme: (dt / 2, dt^2 / 4, 0) (see :func:`coefficients`)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] += cd * C[i, j]
        M[i, i] += cd * damp[i] + ck * stiff[i]
        qacc[i] = rhs[i] - cv * stiff[i] * qvel[i]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        if s <= 0.0:
            return False
        s = math.sqrt(s)
        M[j, j] = s
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= M[i, k] * M[j, k]
            M[i, j] = t / s
    for i in range(n):
        t = qacc[i]
        for k in range(i):
            t -= M[i, k] * qacc[k]
        qacc[i] = t / M[i, i]
    for i in range(n - 1, -1, -1):
        t = qacc[i]
        for k in range(i + 1, n):
            t -= M[k, i] * qacc[k]
        qacc[i] = t / M[i, i]
    return True


def _update_py(xpos, xmat, subtree_com, cdof, rootid, parentid, dof_bodyid, dof_parentid, e_body, e_pos,
               e_lin, e_rlin, body6, work, C, M, cd, ck, cv, damp, stiff, qvel, qfrc_smooth, qfrc_constraint,
               rhs, qacc):
    """The whole correction after ``mj_forward``: assemble C, solve for qacc (written in place)."""
    _damping_matrix(xpos, xmat, subtree_com, cdof, rootid, parentid, dof_bodyid, dof_parentid,
                    e_body, e_pos, e_lin, e_rlin, body6, work, C)
    for i in range(rhs.shape[0]):
        rhs[i] = qfrc_smooth[i] + qfrc_constraint[i]
    return _solve(M, C, cd, ck, cv, damp, stiff, qvel, rhs, qacc)


if numba is not None:
    _damping_matrix = numba.njit(cache=True)(_damping_matrix_py)
    _solve = numba.njit(cache=True)(_solve_py)
    _update = numba.njit(cache=True)(_update_py)
else:  # pragma: no cover
    _damping_matrix, _solve, _update = _damping_matrix_py, _solve_py, _update_py

#: The compiled update after ``mj_forward`` (assemble C, solve for qacc), for native loops.
update_kernel = _update


SCHEMES = ("euler", "midpoint")


def _coefficients_py(midpoint: bool, dt: float):
    """(cd, ck, cv) of :func:`_solve_py` at step ``dt`` [s]: backward Euler about the start state
    ``(dt, dt^2, dt)``; the midpoint scheme, about the predicted midpoint (see :class:`ImplicitDrag`),
    ``(dt / 2, dt^2 / 4, 0)``."""
    if midpoint:
        return 0.5 * dt, 0.25 * dt * dt, 0.0
    return dt, dt * dt, dt


def coefficients(scheme: str, dt: float) -> tuple[float, float, float]:
    """(cd, ck, cv) of ``scheme`` (one of :data:`SCHEMES`) at step ``dt`` [s] (see :func:`_coefficients_py`)."""
    return _coefficients_py(scheme == "midpoint", dt)


class ImplicitDrag:
    """The implicit step of one model (see the module doc); :meth:`step` replaces ``mj_step``.

    ``forces``: the model's :class:`~prb_swim.engine.hydro.FluidForces` (its callback must be installed
    while stepping; it supplies the drag at the state the forces are evaluated at). ``model`` is
    modified: its ``mjDSBL_EULERDAMP`` flag is set (pass the runtime copy, not a model shared with
    other code). :meth:`refresh_sensors` recomputes the acceleration-stage sensors (force/torque) for
    the corrected acceleration.

    ``scheme``:

    - ``"euler"`` (default): the linearised backward Euler of the module doc, about the start state
      ``(q_n, v_n, t_n)``, then ``mj_Euler``. First order and L-stable: modes far stiffer than the
      step are damped out in one step.
    - ``"midpoint"``: the forces are evaluated at the predicted midpoint
      ``q~ = q_n + dt/2 v_n``, ``v_n`` (so the drag's and the springs' dependence on the
      configuration is taken mid-step; a sampled-data controller still reads ``t_n`` and the start
      state: ``mj_forward`` runs at ``d.time = t_n``, and a native motor reads its angle from
      :attr:`q0`, which holds the start state through the step), and the step is the implicit midpoint
      rule linearised about it: ``(M + dt/2 (C + B) + dt^2/4 K) a = f(q~, v_n, t_n + dt/2)``,
      ``v_(n+1) = v_n + dt a``, ``q_(n+1) = q_n + dt (v_n + v_(n+1)) / 2``. Second order in dt and
      A-stable (for the linear system it is the trapezoidal rule); one force evaluation a step, as
      Euler. Not L-stable: a mode of rate ``lam`` is multiplied by ``(1 - lam dt/2) / (1 + lam dt/2)``
      a step, so modes much stiffer than ``1/dt`` ring undamped (the Wiggins-Goldstein filament at
      1,000 steps a period: -5.1 % thrust against Euler's -1.2 %); use it where ``lam dt`` of the
      stiffest mode is a few at most (the microswimmer's default). On a sampled step the kinematics, the fluid wrench and the velocity-dependent buffers are
      then recomputed at the start state (without the passive callback), so a sample records the
      state it is stamped with, as on the Euler path; the acceleration-stage sensors (the base
      force/torque) are the midpoint's. Models with actuator activations (``na > 0``) keep Euler.
    """

    def __init__(self, model: mujoco.MjModel, forces: hydro.FluidForces, scheme: str = "euler"):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme: must be one of {SCHEMES}, got {scheme!r}")
        self.model = m = model
        self.forces = forces
        self.scheme = scheme if m.na == 0 else "euler"
        m.opt.disableflags |= _EULERDAMP
        fe = forces.fe
        self.e_body = np.ascontiguousarray(fe.body, np.int64)
        self.e_pos = np.ascontiguousarray(fe.pos, float)
        self.e_lin = np.ascontiguousarray(fe.lin, float)
        self.e_rlin = np.ascontiguousarray(fe.rlin, float)
        self.rootid = np.ascontiguousarray(m.body_rootid, np.int64)
        self.parentid = np.ascontiguousarray(m.body_parentid, np.int64)
        self.dof_bodyid = np.ascontiguousarray(m.dof_bodyid, np.int64)
        self.dof_parentid = np.ascontiguousarray(m.dof_parentid, np.int64)
        self.damp, self.stiff = joint_gains(m)
        nv = m.nv
        self.body6 = np.zeros((m.nbody, 6, 6))
        self.work = np.zeros((5, 3, 6))
        self.C = np.zeros((nv, nv))
        self.M = np.zeros((nv, nv))
        self.rhs = np.zeros(nv)
        self.qacc = np.zeros(nv)
        self.q0, self.v0, self.v1, self.q1 = np.zeros(m.nq), np.zeros(nv), np.zeros(nv), np.zeros(m.nq)
        self.has_acc_sensors = any(int(m.sensor_needstage[i]) == int(mujoco.mjtStage.mjSTAGE_ACC)
                                   for i in range(m.nsensor))

    @property
    def midpoint(self) -> bool:
        return self.scheme == "midpoint"

    def damping(self, d: mujoco.MjData) -> np.ndarray:
        """The drag's generalised damping matrix C (nv, nv) at ``d``'s configuration (forwarded)."""
        C = np.zeros((self.model.nv, self.model.nv))
        _damping_matrix(d.xpos, d.xmat, d.subtree_com, d.cdof, self.rootid, self.parentid, self.dof_bodyid,
                        self.dof_parentid, self.e_body, self.e_pos, self.e_lin, self.e_rlin, self.body6, self.work, C)
        return C

    def step(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """One step (with MuJoCo's checks): ``mj_forward``, the implicit acceleration, the advance."""
        self._step(m, d, False)

    def refresh_sensors(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """Recompute the acceleration-dependent quantities (cacc, cfrc_int, the force/torque sensors)
        for the corrected ``qacc``; call between :func:`mujoco.mj_forward`'s work and the advance, i.e.
        use :meth:`step_sampled` instead of :meth:`step` on a step whose sensors are recorded."""
        if self.has_acc_sensors:
            mujoco.mj_rnePostConstraint(m, d)
            mujoco.mj_sensorAcc(m, d)

    def step_sampled(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """:meth:`step`, with the sensors (and ``cacc``/``cfrc_int``) recomputed for the implicit
        acceleration before the advance (and, on the midpoint scheme, the start state's kinematics
        and fluid wrench after it)."""
        self._step(m, d, True)

    def _step(self, m, d, sampled: bool) -> None:
        dt = m.opt.timestep
        mid = self.midpoint
        if mid:
            t0 = d.time
            self.q0[:] = d.qpos
            self.v0[:] = d.qvel
            mujoco.mj_integratePos(m, d.qpos, d.qvel, 0.5 * dt)
        mujoco.mj_checkPos(m, d)
        mujoco.mj_checkVel(m, d)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self.M)
        cd, ck, cv = coefficients(self.scheme, dt)
        ok = _update(d.xpos, d.xmat, d.subtree_com, d.cdof, self.rootid, self.parentid, self.dof_bodyid,
                     self.dof_parentid, self.e_body, self.e_pos, self.e_lin, self.e_rlin, self.body6, self.work,
                     self.C, self.M, cd, ck, cv, self.damp, self.stiff, d.qvel, d.qfrc_smooth, d.qfrc_constraint,
                     self.rhs, self.qacc)
        # not positive definite (a broken state): NaN, which the guard sees
        d.qacc[:] = self.qacc if ok else np.nan
        mujoco.mj_checkAcc(m, d)
        if sampled:
            self.refresh_sensors(m, d)
        if not mid:
            mujoco.mj_Euler(m, d)
            return
        _advance_midpoint(self.v0, d.qacc, dt, self.v1, d.qvel)   # v1 = v_(n+1), qvel = the mean
        d.qpos[:] = self.q0
        mujoco.mj_integratePos(m, d.qpos, d.qvel, dt)
        if sampled:     # the start state's kinematics and fluid wrench for the sample (no callback)
            self.q1[:] = d.qpos
            d.qpos[:] = self.q0
            d.qvel[:] = self.v0
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            self.forces.apply(d)
            d.qpos[:] = self.q1
        d.qvel[:] = self.v1
        self.q0[:] = d.qpos          # the angles a motor hook reads (q0 is the step's start state)
        d.time = t0 + dt


def _advance_midpoint_py(v0, qacc, dt, v1, vmean):
    """v1 = v0 + dt qacc (the new velocity) and vmean = (v0 + v1) / 2 (the step's, the positions are
    advanced with), all (nv,)."""
    for i in range(v0.shape[0]):
        v1[i] = v0[i] + dt * qacc[i]
        vmean[i] = 0.5 * (v0[i] + v1[i])


if numba is not None:
    _advance_midpoint = numba.njit(cache=True)(_advance_midpoint_py)
    _coefficients = numba.njit(cache=True, inline="always")(_coefficients_py)
else:  # pragma: no cover
    _advance_midpoint, _coefficients = _advance_midpoint_py, _coefficients_py

#: The midpoint advance of the velocities and the schemes' solve coefficients, for native loops.
advance_kernel, coefficients_kernel = _advance_midpoint, _coefficients


def scheme(spec) -> str:
    """The implicit scheme of ``spec`` (``environment.fluid.implicit_scheme``, default euler)."""
    return spec.fluid.implicit_scheme


def stepper(rm, forces: hydro.FluidForces | None) -> ImplicitDrag | None:
    """The implicit stepper of the runtime model ``rm`` (from :func:`prb_swim.engine.hydro.runtime`),
    or None when its spec keeps the explicit path (see :func:`applies`)."""
    if forces is None or not applies(rm.spec):
        return None
    return ImplicitDrag(rm.model, forces, scheme(rm.spec))


def step_limits(rm) -> dict:
    """Stable steps [s] of the built model ``rm`` at rest under its linear drag (see
    :func:`prb_swim.engine.stability.drag_step_limits`): ``explicit`` (today's callback path),
    ``implicit`` (this module's), ``springs`` (the undamped spring bound), plus ``drive``
    (:func:`prb_swim.engine.stability.drive_timestep` of the spec's motor frequency) and ``path``:
    the path :func:`prb_swim.engine.simulate.simulate` takes ("implicit" or "explicit"). Models without
    a stokes fluid get only ``springs``, ``drive`` and ``path``."""
    spec = rm.spec
    motor = spec.motor
    out = {"springs": stable_timestep(rm.model, 1.0),
           "drive": drive_timestep(motor.frequency if motor is not None and motor.control == "position" else 0.0),
           "path": "implicit" if applies(spec) else "explicit"}
    if spec.fluid.model != "stokes":
        return out
    stepper_ = ImplicitDrag(copy.deepcopy(rm.model), hydro.FluidForces(rm))
    out.update(drag_step_limits(rm.model, stepper_.damping))
    return out
