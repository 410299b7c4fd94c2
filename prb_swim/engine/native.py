"""The native stepping path: the passive callback, the DC motor and the implicit step with no Python
per step.

A Python ``mjcb_passive`` costs MuJoCo a round trip into the interpreter on every step (~2-4 us with
the packed kernel), and the DC-motor hook of :mod:`prb_swim.engine.dcmotor` another ~15 us of pure
Python. This module moves both into one compiled C callback:

- :func:`passive_callback`: a numba ``cfunc`` ``void(const mjModel*, mjData*)``, compiled once per
  process (its only constant is the address of the slot table below) and installed with
  ``mujoco.set_mjcb_passive(cfunc.ctypes)``. Called with an ``mjData``, it looks the data's address
  up in the module's **slot table** (:data:`SLOTS` rows of int64: the mjData address, the address of
  the fluid's packed kernel argument (:meth:`prb_swim.engine.hydro.FluidForces.packed_for`, 0 for
  none), the address of a motor descriptor (:func:`motor_descriptor`, 0 for none)) and runs
  :func:`prb_swim.engine.hydro.kernel_packed` and then :func:`motor_kernel` for it. **An mjData that
  is not in the table gets nothing** (no fluid force, no motor): while the native callback is
  installed, only the registered data are driven, and other callbacks are not chained.
- :func:`motor_kernel`: :class:`prb_swim.engine.dcmotor.MotorController`'s compensator (discrete state
  space, clipping, observer anti-windup) and quasi-static armature (``back_emf="implicit"``: the drive
  torque ``N kt V / R`` into ``ctrl``, the back-EMF on the joint damping), with the hook's
  bookkeeping (:meth:`~prb_swim.engine.dcmotor.MotorController.settle_quasi_static` at the next
  call, with omega_(k+1)) and its per-step log written into preallocated arrays. It runs in
  ``mj_forward`` after the passive forces and before actuation, so the ``ctrl`` it writes is used by
  the same step, exactly as the Python hook called before ``mj_step``; the results are identical to
  the hook's (same floating-point operations in the same order; ``tests/test_native.py``).
- :class:`ImplicitLoop`: ``k`` steps of :class:`prb_swim.engine.implicit.ImplicitDrag` (``mj_checkPos``,
  ``mj_checkVel``, ``mj_forward``, ``mj_fullM``, the compiled solve, ``mj_checkAcc``, ``mj_Euler``)
  in one compiled loop that calls libmujoco's functions through their addresses (the library the
  bindings loaded, :func:`libmujoco`).
- :class:`SampledRun`: :func:`prb_swim.engine.simulate.simulate`'s whole chunked loop (steps, saved
  states, kinematics buffers, the base wrench and the divergence rule at each sample) in one compiled
  call; the caller's :class:`~prb_swim.engine.stepping.Guard` still raises, naming the time.

Library functions are called by address through small numba intrinsics, and every array by its
data address packed in an int64 vector (the pattern of :func:`prb_swim.engine.hydro.kernel_packed`),
so all compiled pieces are cached on disk; only the callback's 3-line wrapper is compiled per
process (~0.03 s), because the slot table's address is its constant.

:func:`installed` registers one ``(MjData, fluid, motor)`` and installs the callback for a ``with``
block, restoring the previous callback after it (as :func:`prb_swim.engine.hydro.installed`); it
falls back to the Python callback where the fluid cannot be packed (the axial added-mass correction,
no numba) and under a Python per-step hook (which may step other data or models and expects today's
chaining). ``USE_NATIVE = False`` (module flag) forces the Python path everywhere.
"""
from __future__ import annotations

import contextlib
import ctypes
import math
import os
import threading
from dataclasses import dataclass

import mujoco
import numpy as np

from prb_swim.engine import hydro, implicit
from prb_swim.engine.build import SAFE_CALLBACKS
from prb_swim.engine.mjstruct import flags_offset, time_offset

try:
    import numba
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover
    numba = None

__all__ = ["Sinusoid", "USE_NATIVE", "SLOTS", "available", "passive_callback", "installed", "Native", "motor_descriptor",
           "motor_kernel", "time_offset", "libmujoco", "ImplicitLoop", "MOTOR_PARAMS", "MOTOR_STATE",
           "LOG_COLUMNS", "SampledRun", "SKIP_SENSORS", "flags_offset", "NotNative", "strict"]

#: Module switch: False forces the Python callback and hook paths (the tests compare the two).
USE_NATIVE = True
#: Skip the sensors on the steps between samples in :class:`SampledRun` (False: every step).
SKIP_SENSORS = True
_SENSOR_BIT = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
#: Rows of the slot table: MjData driven natively at the same time (nested runs, threads).
SLOTS = 64
_WIDTH = 4
_TABLE = np.zeros((SLOTS, _WIDTH), np.int64)     # (data address, packed fluid, motor descriptor, unused)
_LOCK = threading.Lock()
_PACKED_LEN = 26                                  # hydro.kernel_packed's argument length

#: The motor log's columns, in order (as :meth:`prb_swim.engine.dcmotor` hook's ``arrays()``).
LOG_COLUMNS = ("t", "theta_ref", "theta", "omega", "voltage", "current", "torque", "electrical", "copper",
               "mechanical")
#: Motor parameter vector (float64): the reference offset + A sin(w t + phase), the compensator's
#: D, the supply limit, N kt, N ke, R, N^2 b, dt, the torque scale, the anti-windup flags, then
#: C (n), B (n) and A (n, n) row-major.
MOTOR_PARAMS = ("amplitude", "omega", "phase", "offset", "D", "vmax", "ktau", "keps", "r", "bf", "dt",
                "torque_scale", "anti_windup", "observer_aw", "speed_weight")
#: Motor state vector (float64): then x (n) and a scratch row (n).
MOTOR_STATE = ("has_t_last", "t_last", "torque", "pending", "p_t", "p_ref", "p_theta", "p_v", "current",
               "steps", "en_electrical", "en_copper", "en_conversion", "en_friction", "en_mechanical",
               "last_electrical", "last_copper", "last_conversion", "last_friction", "last_mechanical", "p_omega")
_NP, _NS = len(MOTOR_PARAMS), len(MOTOR_STATE)
# The motor descriptor (int64): time byte offset in mjData, addresses of theta, omega, ctrl (elements),
# params, state, log (cap, 10), the log capacity, the log count (written), the compensator order.
_MD_LEN = 10


@dataclass(frozen=True)
class Sinusoid:
    """The motor reference ``offset + amplitude sin(omega t + phase)`` [rad] at time t [s] (omega in
    rad/s). A DC-motor hook whose reference is a Sinusoid runs natively, where a general callable
    cannot; with phase and offset 0 it is exactly ``amplitude * math.sin(omega * t)``."""

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(self.omega * t + self.phase)


_LOADABLE = None


def available() -> bool:
    """Whether the native path can run here (numba present, libmujoco found next to the bindings and
    :data:`USE_NATIVE` on)."""
    global _LOADABLE
    if numba is None or not USE_NATIVE:
        return False
    if _LOADABLE is None:
        try:
            libmujoco()
            _LOADABLE = True
        except OSError:  # pragma: no cover
            _LOADABLE = False
    return _LOADABLE


_LIB = None


def libmujoco() -> ctypes.CDLL:
    """The libmujoco shared library the bindings use (the file in the mujoco package directory;
    dlopen returns the already loaded image, so its globals are the bindings')."""
    global _LIB
    if _LIB is None:
        folder = os.path.dirname(mujoco.__file__)
        names = sorted(f for f in os.listdir(folder)
                       if f.startswith("libmujoco.so") or (f.startswith("libmujoco") and f.endswith(".dylib"))
                       or f == "mujoco.dll")
        if not names:  # pragma: no cover
            raise OSError(f"no libmujoco.so in {folder}")
        _LIB = ctypes.CDLL(os.path.join(folder, names[0]))
    return _LIB


def _function_addresses() -> np.ndarray:
    lib = libmujoco()
    return np.array([ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in
                     ("mj_checkPos", "mj_checkVel", "mj_forward", "mj_fullM", "mj_checkAcc", "mj_Euler",
                      "mj_rnePostConstraint", "mj_sensorAcc", "mj_step", "mj_integratePos", "mj_kinematics",
                      "mj_comPos", "mj_comVel")], np.int64)


# --------------------------------------------------------------------------------------------------
# Compiled pieces

def _reference(P, t):
    return P[3] + P[0] * math.sin(P[1] * t + P[2])


def _settle(P, S, L, md, n, omega):
    """settle_quasi_static of the pending step with the speed omega [rad/s] it ended with (weighted
    with the speed it started with, S[20], by speed_weight P[14]), and its log row."""
    w = P[14]
    if w != 1.0:
        omega = w * omega + (1.0 - w) * S[20]
    v = S[7]
    i = (v - P[7] * omega) / P[8]
    tau = P[6] * i - P[9] * omega
    el, cu = v * i, P[8] * i * i
    conv, fr, mech = P[7] * omega * i, P[9] * omega * omega, tau * omega
    dt = P[10]
    S[10] += el * dt
    S[11] += cu * dt
    S[12] += conv * dt
    S[13] += fr * dt
    S[14] += mech * dt
    S[15], S[16], S[17], S[18], S[19] = el, cu, conv, fr, mech
    S[8] = i
    S[9] += 1.0
    S[3] = 0.0
    k = md[8]
    if k < md[7]:
        L[k, 0], L[k, 1], L[k, 2], L[k, 3], L[k, 4] = S[4], S[5], S[6], omega, v
        L[k, 5], L[k, 6], L[k, 7], L[k, 8], L[k, 9] = i, tau, el, cu, mech
    md[8] = k + 1


def _compensate(P, S, n, ref, theta):
    """MotorController.compensate: the held voltage [V]; advances x (S[_NS:_NS+n])."""
    e = ref - theta
    cx = 0.0
    for k in range(n):
        cx += P[_NP + k] * S[_NS + k]
    D = P[4]
    u = cx + D * e
    v = u
    vmax = P[5]
    if v > vmax:
        v = vmax
    elif v < -vmax:
        v = -vmax
    if v != u and P[12] != 0.0:
        if P[13] != 0.0:
            e = (v - cx) / D
        else:
            e = 0.0
    for r in range(n):
        acc = P[_NP + n + r] * e
        for k in range(n):
            acc += P[_NP + 2 * n + r * n + k] * S[_NS + k]
        S[_NS + n + r] = acc
    for r in range(n):
        S[_NS + r] = S[_NS + n + r]
    return v


def _motor_step(P, S, L, md, n, t, theta, omega):
    """One call of the hook's implicit mode at time t: returns the ctrl value (model units)."""
    if S[0] != 0.0 and t == S[1]:              # again without a step (the final sample)
        if S[3] != 0.0:
            _settle(P, S, L, md, n, omega)
        return S[2] * P[11]
    ref = _reference(P, t)
    if S[3] != 0.0:
        _settle(P, S, L, md, n, omega)
    v = _compensate(P, S, n, ref, theta)
    drive = P[6] * v / P[8]
    S[0], S[1], S[2] = 1.0, t, drive
    S[3], S[4], S[5], S[6], S[7] = 1.0, t, ref, theta, v
    S[20] = omega
    return drive * P[11]


if numba is not None:
    _ptr = hydro.address_as_pointer
    _reference = numba.njit(cache=True, inline="always")(_reference)
    _settle = numba.njit(cache=True)(_settle)
    _compensate = numba.njit(cache=True)(_compensate)
    _motor_step = numba.njit(cache=True)(_motor_step)

    @intrinsic
    def _pointer_as_address(typingctx, ptr):
        """A raw pointer -> its int64 address."""
        if not isinstance(ptr, (types.CPointer, types.RawPointer)):
            return None

        def codegen(context, builder, signature, args):
            return builder.ptrtoint(args[0], ir.IntType(64))

        return types.int64(ptr), codegen

    @intrinsic
    def _call2(typingctx, fn, a, b):
        """Call ``void f(void*, void*)`` at the int64 address ``fn`` with the addresses a, b."""
        def codegen(context, builder, signature, args):
            fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], cgutils.voidptr_t),
                             builder.inttoptr(args[2], cgutils.voidptr_t)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @intrinsic
    def _call3(typingctx, fn, a, b, c):
        """Call ``void f(void*, void*, void*)`` at the int64 address ``fn``."""
        def codegen(context, builder, signature, args):
            vp = cgutils.voidptr_t
            fnty = ir.FunctionType(ir.VoidType(), [vp, vp, vp])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                             builder.inttoptr(args[3], vp)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, types.int64), codegen

    @intrinsic
    def _call3d(typingctx, fn, a, b, c, x):
        """Call ``void f(void*, void*, void*, double)`` at the int64 address ``fn``."""
        def codegen(context, builder, signature, args):
            vp = cgutils.voidptr_t
            fnty = ir.FunctionType(ir.VoidType(), [vp, vp, vp, ir.DoubleType()])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                             builder.inttoptr(args[3], vp), args[4]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, types.int64, types.float64), codegen

    @intrinsic
    def _call_i3(typingctx, fn, a, b, c):
        """Call ``void f(int64, int64, int64)`` at the int64 address ``fn``."""
        def codegen(context, builder, signature, args):
            i64 = ir.IntType(64)
            f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [i64, i64, i64]).as_pointer())
            builder.call(f, [args[1], args[2], args[3]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, types.int64), codegen

    @numba.njit(cache=True)
    def motor_kernel(md, d_addr):
        """Run the motor of descriptor ``md`` (int64, see the module's layout) on the mjData at
        ``d_addr``: read time, angle and speed, write ctrl."""
        f8 = np.float64
        n = md[9]
        t = numba.carray(_ptr(d_addr + md[0]), (1,), f8)[0]
        theta = numba.carray(_ptr(md[1]), (1,), f8)[0]
        omega = numba.carray(_ptr(md[2]), (1,), f8)[0]
        ctrl = numba.carray(_ptr(md[3]), (1,), f8)
        P = numba.carray(_ptr(md[4]), (_NP + 2 * n + n * n,), f8)
        S = numba.carray(_ptr(md[5]), (_NS + 2 * n,), f8)
        L = numba.carray(_ptr(md[6]), (max(md[7], 1), 10), f8)
        ctrl[0] = _motor_step(P, S, L, md, n, t, theta, omega)

    def _dispatch(table_addr, nslots, d_addr):   # a cfunc, made by passive_callback (not at import)
        table = numba.carray(_ptr(table_addr), (nslots, _WIDTH), np.int64)
        for s in range(nslots):
            if table[s, 0] == d_addr:
                if table[s, 1] != 0:
                    hydro.kernel_packed(numba.carray(_ptr(table[s, 1]), (_PACKED_LEN,), np.int64))
                if table[s, 2] != 0:
                    motor_kernel(numba.carray(_ptr(table[s, 2]), (_MD_LEN,), np.int64), d_addr)
                return

    @numba.njit(cache=True)
    def _implicit_step(fn, p, refresh):
        """One ImplicitDrag.step on the arrays packed in p (see ImplicitLoop); ``refresh``: its
        step_sampled (the acceleration-stage sensors recomputed before the advance)."""
        f8, i8 = np.float64, np.int64
        m_addr, d_addr = p[0], p[1]
        nb, nv, ne = p[2], p[3], p[5]
        xpos = numba.carray(_ptr(p[6]), (nb, 3), f8)
        xmat = numba.carray(_ptr(p[7]), (nb, 9), f8)
        subtree_com = numba.carray(_ptr(p[8]), (nb, 3), f8)
        cdof = numba.carray(_ptr(p[9]), (nv, 6), f8)
        qvel = numba.carray(_ptr(p[10]), (nv,), f8)
        qfrc_smooth = numba.carray(_ptr(p[11]), (nv,), f8)
        qfrc_constraint = numba.carray(_ptr(p[12]), (nv,), f8)
        qacc = numba.carray(_ptr(p[13]), (nv,), f8)
        rootid = numba.carray(_ptr(p[15]), (nb,), i8)
        parentid = numba.carray(_ptr(p[16]), (nb,), i8)
        dof_bodyid = numba.carray(_ptr(p[17]), (nv,), i8)
        dof_parentid = numba.carray(_ptr(p[18]), (nv,), i8)
        e_body = numba.carray(_ptr(p[19]), (ne,), i8)
        e_pos = numba.carray(_ptr(p[20]), (ne, 3), f8)
        e_lin = numba.carray(_ptr(p[21]), (ne, 3), f8)
        e_rlin = numba.carray(_ptr(p[22]), (ne, 3), f8)
        body6 = numba.carray(_ptr(p[23]), (nb, 6, 6), f8)
        work = numba.carray(_ptr(p[24]), (5, 3, 6), f8)
        C = numba.carray(_ptr(p[25]), (nv, nv), f8)
        M = numba.carray(_ptr(p[26]), (nv, nv), f8)
        damp = numba.carray(_ptr(p[27]), (nv,), f8)
        stiff = numba.carray(_ptr(p[28]), (nv,), f8)
        rhs = numba.carray(_ptr(p[29]), (nv,), f8)
        qacc_out = numba.carray(_ptr(p[30]), (nv,), f8)
        dt = numba.carray(_ptr(p[35]), (1,), f8)[0]
        mid = p[37] != 0
        nq = p[4]
        qpos = numba.carray(_ptr(p[14]), (nq,), f8)
        time = numba.carray(_ptr(d_addr + p[34]), (1,), f8)
        q0 = numba.carray(_ptr(p[38]), (nq,), f8)
        v0 = numba.carray(_ptr(p[39]), (nv,), f8)
        v1 = numba.carray(_ptr(p[40]), (nv,), f8)
        q1 = numba.carray(_ptr(p[41]), (nq,), f8)
        t0 = time[0]
        if mid:                                         # forces at the predicted midpoint
            for i in range(nq):
                q0[i] = qpos[i]
            for i in range(nv):
                v0[i] = qvel[i]
            _call3d(fn[9], m_addr, p[14], p[10], 0.5 * dt)   # mj_integratePos(m, qpos, qvel, dt/2)
        cd, ck, cv = implicit.coefficients_kernel(mid, dt)
        _call2(fn[0], m_addr, d_addr)                   # mj_checkPos
        _call2(fn[1], m_addr, d_addr)                   # mj_checkVel
        _call2(fn[2], m_addr, d_addr)                   # mj_forward
        _call3(fn[3], m_addr, d_addr, p[26])            # mj_fullM(m, d, M)
        ok = implicit.update_kernel(xpos, xmat, subtree_com, cdof, rootid, parentid, dof_bodyid,
                                    dof_parentid, e_body, e_pos, e_lin, e_rlin, body6, work, C, M, cd, ck,
                                    cv, damp, stiff, qvel, qfrc_smooth, qfrc_constraint, rhs, qacc_out)
        for i in range(nv):
            qacc[i] = qacc_out[i] if ok else np.nan
        _call2(fn[4], m_addr, d_addr)                   # mj_checkAcc
        if refresh and p[36]:
            _call2(fn[6], m_addr, d_addr)               # mj_rnePostConstraint
            _call2(fn[7], m_addr, d_addr)               # mj_sensorAcc
        if not mid:
            _call2(fn[5], m_addr, d_addr)               # mj_Euler
            return
        implicit.advance_kernel(v0, qacc, dt, v1, qvel)   # v1 = v_(n+1), qvel = the step's mean
        for i in range(nq):
            qpos[i] = q0[i]
        _call3d(fn[9], m_addr, p[14], p[10], dt)        # mj_integratePos(m, qpos, mean qvel, dt)
        if refresh:                                     # the start state's kinematics and fluid wrench
            for i in range(nq):
                q1[i] = qpos[i]
                qpos[i] = q0[i]
            for i in range(nv):
                qvel[i] = v0[i]
            _call2(fn[10], m_addr, d_addr)              # mj_kinematics
            _call2(fn[11], m_addr, d_addr)              # mj_comPos
            _call2(fn[12], m_addr, d_addr)              # mj_comVel
            if p[42] != 0:
                hydro.kernel_packed(numba.carray(_ptr(p[42]), (_PACKED_LEN,), np.int64))
            for i in range(nq):
                qpos[i] = q1[i]
        for i in range(nv):
            qvel[i] = v1[i]
        for i in range(nq):
            q0[i] = qpos[i]                             # the angles a native motor reads
        time[0] = t0 + dt

    @numba.njit(cache=True, nogil=True)
    def _implicit_loop(fn, p, n, sample_last):
        """n steps of ImplicitDrag.step (see ImplicitLoop); with sample_last the last one is its
        step_sampled, after saving the state it starts from."""
        f8 = np.float64
        nv, nq = p[3], p[4]
        qvel = numba.carray(_ptr(p[10]), (nv,), f8)
        qpos = numba.carray(_ptr(p[14]), (nq,), f8)
        saved_q = numba.carray(_ptr(p[31]), (nq,), f8)
        saved_v = numba.carray(_ptr(p[32]), (nv,), f8)
        saved_t = numba.carray(_ptr(p[33]), (1,), f8)
        time = numba.carray(_ptr(p[1] + p[34]), (1,), f8)
        for s in range(n):
            sampled = sample_last and s == n - 1
            if sampled:
                saved_t[0] = time[0]
                for i in range(nq):
                    saved_q[i] = qpos[i]
                for i in range(nv):
                    saved_v[i] = qvel[i]
            _implicit_step(fn, p, sampled)

    @numba.njit(cache=True)
    def _one_step(fn, p, ip, refresh):
        if ip.shape[0] > 1:
            _implicit_step(fn, ip, refresh)
        else:
            _call2(fn[8], p[0], p[1])                   # mj_step

    @numba.njit(cache=True, nogil=True)
    def _sampled_loop(fn, p, ip, f, st):
        """The chunked loop of simulate with the samples recorded here (see SampledRun): from step
        st[0] and sample st[1]; returns in st[2] 0 (done), 1 (the guard's rule failed after the
        sampled step; st[1] the sample), 2 (MuJoCo reset the state in a step that started at f[2])."""
        f8, i4 = np.float64, np.int32
        d_addr = p[1]
        nq, nv, nb, ns = p[3], p[4], p[5], p[6]
        time = numba.carray(_ptr(d_addr + p[2]), (1,), f8)
        qpos = numba.carray(_ptr(p[7]), (nq,), f8)
        qvel = numba.carray(_ptr(p[8]), (nv,), f8)
        xpos = numba.carray(_ptr(p[9]), (nb * 3,), f8)
        xquat = numba.carray(_ptr(p[10]), (nb * 4,), f8)
        site_xpos = numba.carray(_ptr(p[11]), (ns * 3,), f8)
        site_xmat = numba.carray(_ptr(p[12]), (ns, 9), f8)
        sensordata = numba.carray(_ptr(p[13]), (p[32],), f8)
        subtree_com = numba.carray(_ptr(p[14]), (nb, 3), f8)
        numbers = numba.carray(_ptr(p[16]), (2 * 16,), i4)
        every, n_steps, n_samples = p[17], p[18], p[19]
        cap = max(n_samples, 1)
        r_t = numba.carray(_ptr(p[20]), (cap,), f8)
        r_xpos = numba.carray(_ptr(p[21]), (cap, nb * 3), f8)
        r_xquat = numba.carray(_ptr(p[22]), (cap, nb * 4), f8)
        r_site = numba.carray(_ptr(p[23]), (cap, ns * 3), f8)
        r_bf = numba.carray(_ptr(p[24]), (cap, 3), f8)
        r_bt = numba.carray(_ptr(p[25]), (cap, 3), f8)
        r_mt = numba.carray(_ptr(p[26]), (cap,), f8)
        r_q = numba.carray(_ptr(p[27]), (cap, nq), f8)
        r_v = numba.carray(_ptr(p[28]), (cap, nv), f8)
        r_ff = numba.carray(_ptr(p[43]), (cap, 3), f8)
        site, fadr, tadr, root = p[29], p[30], p[31], p[33]
        has_motor, w_addr, sub0, subn = p[34], p[35], p[36], p[37]
        counts0 = numba.carray(_ptr(p[38]), (p[40],), np.int64)
        widx = numba.carray(_ptr(p[39]), (p[40],), np.int64)
        max_speed = f[0]
        # the sensors are computed on the sampled steps only (they do not act on the dynamics)
        flags = numba.carray(_ptr(p[0] + p[41]), (1,), i4)
        original = flags[0]
        plain = original | p[42]
        step, k = st[0], st[1]
        while step < n_steps:
            nxt = min(k * every, n_steps) if k < n_samples else n_steps
            flags[0] = plain
            for _ in range(step, nxt):
                t_before = time[0]
                _one_step(fn, p, ip, False)
                if time[0] < t_before:
                    flags[0] = original
                    f[2] = t_before
                    st[0], st[1], st[2] = step, k, 2
                    return
            flags[0] = original
            if nxt >= n_steps:
                break
            r_t[k] = time[0]
            for i in range(nq):
                r_q[k, i] = qpos[i]
            for i in range(nv):
                r_v[k, i] = qvel[i]
            t_before = time[0]
            _one_step(fn, p, ip, True)
            if time[0] < t_before:
                f[2] = t_before
                st[0], st[1], st[2] = nxt, k, 2
                return
            bad = False
            for j in range(widx.shape[0]):
                if numbers[2 * widx[j]] > counts0[j]:
                    bad = True
            sq = 0.0
            for i in range(nq):
                sq += qpos[i]
            sv = 0.0
            vmax = 0.0
            for i in range(nv):
                sv += qvel[i]
                vmax = max(vmax, abs(qvel[i]))
            if not math.isfinite(sq + sv) or (nv > 0 and vmax > max_speed):
                bad = True
            if bad:
                st[0], st[1], st[2] = nxt + 1, k, 1
                return
            for i in range(nb * 3):
                r_xpos[k, i] = xpos[i]
            for i in range(nb * 4):
                r_xquat[k, i] = xquat[i]
            for i in range(ns * 3):
                r_site[k, i] = site_xpos[i]
            # Probe.wrench: the sensor's force/torque rotated to world, the fluid wrench of the rod
            # subtree added back (the sensor misses forces applied through qfrc_passive)
            R = site_xmat[site]
            hf0, hf1, hf2, ht0, ht1, ht2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            if w_addr != 0:
                W = numba.carray(_ptr(w_addr), (nb, 6), f8)
                w = np.zeros(6)
                for b in range(sub0, sub0 + subn):
                    for j in range(6):
                        w[j] += W[b, j]
                c0 = subtree_com[root, 0] - site_xpos[3 * site]
                c1 = subtree_com[root, 1] - site_xpos[3 * site + 1]
                c2 = subtree_com[root, 2] - site_xpos[3 * site + 2]
                hf0, hf1, hf2 = hf0 + w[3], hf1 + w[4], hf2 + w[5]
                r_ff[k, 0], r_ff[k, 1], r_ff[k, 2] = w[3], w[4], w[5]
                ht0 += w[0] + (c1 * w[5] - c2 * w[4])
                ht1 += w[1] + (c2 * w[3] - c0 * w[5])
                ht2 += w[2] + (c0 * w[4] - c1 * w[3])
            for i in range(3):
                fi = R[3 * i] * sensordata[fadr] + R[3 * i + 1] * sensordata[fadr + 1] + R[3 * i + 2] * sensordata[fadr + 2]
                ti = R[3 * i] * sensordata[tadr] + R[3 * i + 1] * sensordata[tadr + 1] + R[3 * i + 2] * sensordata[tadr + 2]
                r_bf[k, i] = (hf0, hf1, hf2)[i] - fi
                r_bt[k, i] = (ht0, ht1, ht2)[i] - ti
            if has_motor:
                r_mt[k] = numba.carray(_ptr(p[15]), (1,), f8)[0]
            k += 1
            step = nxt + 1
        st[0], st[1], st[2] = n_steps, k, 0
else:  # pragma: no cover
    motor_kernel = None


_CFUNC = None
_DISPATCH = None     # the dispatcher's cfunc, kept alive while the callback calls its address
_CB_LOCK = threading.Lock()
_INSTALLS = {"count": 0, "base": None}          # native installs alive (all threads), the callback before
_LOCAL = threading.local()                       # this thread's native installs alive (.depth)


def _enter_callback():
    """Install the native callback for one :func:`installed` block; returns the callback it replaced.

    Thread-safe and counted: MuJoCo's passive callback is one global, so while any thread's block is
    alive it stays the native one (which drives only the registered data); the callback from before
    the first block comes back when the last one ends. A block nested in the same thread inside a
    Python callback's block (:func:`prb_swim.engine.hydro.installed`) gives that callback back at its
    end, as before."""
    native_cb = passive_callback().ctypes
    with _CB_LOCK:
        previous = mujoco.get_mjcb_passive()
        if _INSTALLS["count"] == 0:
            _INSTALLS["base"] = previous
        if previous is not native_cb:
            mujoco.set_mjcb_passive(native_cb)
        _INSTALLS["count"] += 1
        _LOCAL.depth = getattr(_LOCAL, "depth", 0) + 1
    return previous


def _exit_callback(previous) -> None:
    with _CB_LOCK:
        _INSTALLS["count"] -= 1
        _LOCAL.depth -= 1
        if _INSTALLS["count"] == 0:
            mujoco.set_mjcb_passive(_INSTALLS["base"])
            _INSTALLS["base"] = None
        elif _LOCAL.depth > 0 and previous is not passive_callback().ctypes:
            mujoco.set_mjcb_passive(previous)    # nested in this thread inside a Python callback's block


def passive_callback():
    """The native passive callback (a numba cfunc; compiled on first use, once per process)."""
    with _CB_LOCK if _CFUNC is None else contextlib.nullcontext():
        return _passive_callback()


def _passive_callback():
    global _CFUNC, _DISPATCH
    if _CFUNC is None:
        table_addr, nslots = int(_TABLE.ctypes.data), SLOTS

        # compiled (loaded from numba's cache) here, not at import: loading the first compiled
        # function brings up numba's target context (~0.3-0.7 s), which a process that never
        # steps natively (the CLI's parent, a report) should not pay
        _DISPATCH = numba.cfunc(types.void(types.int64, types.int64, types.int64), cache=True)(_dispatch)
        dispatch = int(_DISPATCH.address)

        @numba.cfunc(types.void(types.CPointer(types.uint8), types.CPointer(types.uint8)))
        def passive(m, d):
            # through the cached dispatcher's address: this wrapper then compiles in ~0.1 s
            _call_i3(dispatch, table_addr, nslots, _pointer_as_address(d))

        SAFE_CALLBACKS.append(passive.ctypes)
        _CFUNC = passive
    return _CFUNC


# --------------------------------------------------------------------------------------------------
# The motor descriptor and the slot table

def motor_descriptor(hook, m: mujoco.MjModel, d: mujoco.MjData, capacity: int, angles=None):
    """(descriptor (int64), arrays it addresses) of the motor hook ``hook`` (a
    :class:`prb_swim.engine.dcmotor.MotorHook`) on ``d``, with room for ``capacity`` log rows; None when
    the hook cannot run natively (explicit back-EMF, a reference other than :class:`Sinusoid`, see its
    ``native_parameters``) or the integrator is RK4 (which calls
    the callback four times a step; the hook runs once)."""
    if motor_kernel is None or not hasattr(hook, "native_parameters"):
        return None
    if int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
        return None
    ref = getattr(hook, "reference", None)
    prm = hook.native_parameters(m) if isinstance(ref, Sinusoid) else None
    if prm is None:
        return None
    prm.update(amplitude=float(ref.amplitude), omega=float(ref.omega), phase=float(ref.phase),
               offset=float(ref.offset))
    n = len(prm["B"])
    P = np.array([prm[k] for k in MOTOR_PARAMS] + list(prm["C"]) + list(prm["B"])
                 + [v for row in prm["A"] for v in row], np.float64)
    st = hook.native_state()
    S = np.array([st[k] for k in MOTOR_STATE] + list(st["x"]) + [0.0] * n, np.float64)
    cap = max(int(capacity), 1)
    L = np.zeros((cap, len(LOG_COLUMNS)), np.float64)
    md = np.zeros(_MD_LEN, np.int64)
    md[0] = time_offset()
    md[1] = (d.qpos if angles is None else angles).ctypes.data + 8 * prm["qadr"]
    md[2] = d.qvel.ctypes.data + 8 * prm["dofadr"]
    md[3] = d.ctrl.ctypes.data + 8 * prm["actuator"]
    md[4], md[5], md[6] = P.ctypes.data, S.ctypes.data, L.ctypes.data
    md[7], md[8], md[9] = cap, 0, n
    return md, (P, S, L, d), prm["actuator"]


def _motor_restore(hook, md, keep) -> None:
    P, S, L, _d = keep
    n = int(md[9])
    state = {k: float(S[i]) for i, k in enumerate(MOTOR_STATE)}
    state["x"] = [float(v) for v in S[_NS:_NS + n]]
    count = int(md[8])
    if count > md[7]:
        raise RuntimeError(f"native motor log overflow: {count} rows for a capacity of {int(md[7])}")
    hook.native_restore(state, {k: L[:count, j].copy() for j, k in enumerate(LOG_COLUMNS)})


class NotNative(RuntimeError):
    """Raised by :func:`installed` inside a :func:`strict` block where the Python callback would run."""


_STRICT = threading.local()


@contextlib.contextmanager
def strict():
    """In this thread, :func:`installed` raises :class:`NotNative` instead of falling back to the
    Python callback: the Python callback is a process-wide global, which would take the forces away
    from simulations stepping natively in other threads (the threaded sweep executor runs its points
    so, and re-runs a point that raises alone)."""
    before = getattr(_STRICT, "on", False)
    _STRICT.on = True
    try:
        yield
    finally:
        _STRICT.on = before


def _python_path_refused() -> None:
    if getattr(_STRICT, "on", False):
        raise NotNative("this simulation needs the Python passive callback")


class Native:
    """What :func:`installed` set up: ``active`` (the native callback is installed for the data),
    ``fluid`` (the fluid runs natively), ``motor`` (the motor hook runs natively: do not call it per
    step), ``motor_ctrl`` (the ctrl index the native motor writes, -1 for none)."""

    def __init__(self):
        self.active = self.fluid = self.motor = False
        self.motor_ctrl = -1


def _claim(row) -> int:
    with _LOCK:
        free = np.flatnonzero(_TABLE[:, 0] == 0)
        if not free.size:
            return -1
        s = int(free[0])
        _TABLE[s, 1:] = row[1:]
        _TABLE[s, 0] = row[0]
        return s


def _release(s: int) -> None:
    with _LOCK:
        _TABLE[s, :] = 0


@contextlib.contextmanager
def installed(forces, d: mujoco.MjData, *, motor=None, capacity: int = 0, model=None, angles=None):
    """Drive ``d`` natively in the block: the fluid of ``forces`` (a
    :class:`~prb_swim.engine.hydro.FluidForces`, or None) and, when given and possible, the motor hook
    ``motor`` (log room ``capacity`` rows; ``model`` the MjModel stepped; ``angles``: the (nq,) array
    the motor reads its angle from, default ``d.qpos``; the midpoint step passes the start state it
    keeps, see :class:`prb_swim.engine.implicit.ImplicitDrag`). Yields a :class:`Native`.

    The previous passive callback is restored after the block, even when it raises, and a native
    motor's state and log are handed back to its hook. Where the fluid cannot be packed (no numba,
    :data:`USE_NATIVE` off, the axial added-mass correction), or a ``motor`` is given that cannot run
    natively (any other Python hook), the Python callback of :func:`prb_swim.engine.hydro.installed`
    runs instead and the motor stays with its hook."""
    nat = Native()
    packed = forces.packed_for(d) if (forces is not None and available()) else None
    desc = None
    if available() and motor is not None:
        desc = motor_descriptor(motor, d.model if model is None else model, d, capacity, angles)
    if not available() or (forces is not None and packed is None) or (motor is not None and desc is None):
        # the Python callback; also under a Python per-step hook, which may step other data or
        # models and expects them forced or chained to the previous callback as before
        _python_path_refused()
        with hydro.installed(forces):
            yield nat
        return
    if packed is None and desc is None:        # nothing to drive: no callback at all
        nat.active = True
        yield nat
        return
    row = (d._address, 0 if packed is None else packed.ctypes.data, 0 if desc is None else desc[0].ctypes.data, 0)
    slot = _claim(row)
    if slot < 0:                                # table full: the Python path
        _python_path_refused()
        with hydro.installed(forces):
            yield nat
        return
    nat.active, nat.fluid, nat.motor = True, packed is not None, desc is not None
    nat.motor_ctrl = -1 if desc is None else int(desc[2])
    keep = (forces, packed, d, desc)
    previous = _enter_callback()
    try:
        yield nat
    finally:
        _exit_callback(previous)
        _release(slot)
        if desc is not None:
            _motor_restore(motor, desc[0], desc[1])
        del keep


class ImplicitLoop:
    """Steps of ``stepper`` (an :class:`~prb_swim.engine.implicit.ImplicitDrag`) on ``d`` in one compiled
    loop: :meth:`run` ``(n)`` is ``n`` calls of ``stepper.step``, :meth:`run` ``(n, sample_last=True)``
    the same with the last one ``stepper.step_sampled``, the state it starts from saved in
    :attr:`saved_q`, :attr:`saved_v`, :attr:`saved_t` first. Identical results (same functions, same
    order). The passive callback must be the native one for ``d`` (or none): the loop holds no
    Python callback's interpreter state."""

    def __init__(self, stepper, m: mujoco.MjModel, d: mujoco.MjData):
        s = stepper
        self.saved_q, self.saved_v, self._t = np.zeros(m.nq), np.zeros(m.nv), np.zeros(1)
        self._dt = np.array([m.opt.timestep], float)
        arrays = (d.xpos, d.xmat, d.subtree_com, d.cdof, d.qvel, d.qfrc_smooth, d.qfrc_constraint, d.qacc,
                  d.qpos, s.rootid, s.parentid, s.dof_bodyid, s.dof_parentid, s.e_body, s.e_pos, s.e_lin,
                  s.e_rlin, s.body6, s.work, s.C, s.M, s.damp, s.stiff, s.rhs, s.qacc, self.saved_q,
                  self.saved_v, self._t)
        for a in arrays:
            if not (isinstance(a, np.ndarray) and a.flags.c_contiguous and a.dtype in (np.float64, np.int64)):
                raise ValueError("ImplicitLoop: arrays must be C-contiguous float64/int64")
        mid = getattr(s, "midpoint", False)
        packed = s.forces.packed_for(d) if mid else None
        if mid and packed is None:
            raise ValueError("ImplicitLoop: the midpoint scheme needs the packed fluid kernel")
        extra = (s.q0, s.v0, s.v1, s.q1)
        self._keep = (stepper, m, d, arrays, extra, packed)
        self._p = np.array([m._address, d._address, m.nbody, m.nv, m.nq, len(s.e_body)]
                           + [a.ctypes.data for a in arrays]
                           + [time_offset(), self._dt.ctypes.data, int(s.has_acc_sensors), int(mid)]
                           + [a.ctypes.data for a in extra] + [0 if packed is None else packed.ctypes.data],
                           np.int64)
        self._fn = _function_addresses()

    @property
    def saved_t(self) -> float:
        return float(self._t[0])

    def run(self, n: int, sample_last: bool = False) -> None:
        if n > 0:
            _implicit_loop(self._fn, self._p, int(n), bool(sample_last))


class SampledRun:
    """:func:`prb_swim.engine.simulate.simulate`'s chunked loop with the samples recorded in compiled
    code: the steps (``mj_step``, or ``loop``'s implicit step), the saved state, the kinematics
    buffers, the base wrench (:class:`prb_swim.engine.simulate`'s probe, without gravcomp loads) and
    the guard's rule (the warnings counted from ``counts0``, a non-finite state, a speed above
    ``max_speed``, a reset) after every sampled step, and the rod's kernel force (``rec["ff"]``).
    With :data:`SKIP_SENSORS` the model's sensors are disabled (``mjDSBL_SENSOR``) on the steps
    between samples, where nothing reads them. ``rec``: simulate's record arrays; ``probe``:
    ``(site, fadr, tadr, root, has_motor, fluid wrench array or None, subtree slice)``.

    :meth:`run` returns ``(status, k, t_before)``: 0 done (k samples), 1 the rule failed after the
    sampled step k (the caller's guard names it), 2 MuJoCo reset the state in the step that started at
    ``t_before``. The wrench sums in another order than NumPy's (last-bit differences)."""

    def __init__(self, m, d, loop, rec: dict, probe: tuple, counts0, warn_idx, max_speed: float,
                 every: int, n_steps: int, n_samples: int):
        site, fadr, tadr, root, has_motor, wrench, sub = probe
        self._counts0 = np.array(counts0, np.int64)
        self._widx = np.array(warn_idx, np.int64)
        numbers = d.warning.number
        if numbers.dtype != np.int32 or numbers.strides != (8,) or not isinstance(sub, slice):
            raise ValueError("SampledRun: unexpected warning layout or a non-contiguous rod subtree")
        arrays = [rec[k] for k in ("t", "xpos", "xquat", "site", "bf", "bt", "mt", "qpos", "qvel")]
        for a in arrays + [rec["ff"], d.qpos, d.qvel, d.xpos, d.xquat, d.site_xpos, d.site_xmat, d.sensordata, d.subtree_com]:
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise ValueError("SampledRun: arrays must be C-contiguous float64")
        act = d.actuator_force
        self._keep = (m, d, loop, rec, wrench, arrays, numbers)
        self._p = np.array([m._address, d._address, time_offset(), m.nq, m.nv, m.nbody, m.nsite,
                            d.qpos.ctypes.data, d.qvel.ctypes.data, d.xpos.ctypes.data, d.xquat.ctypes.data,
                            d.site_xpos.ctypes.data, d.site_xmat.ctypes.data, d.sensordata.ctypes.data,
                            d.subtree_com.ctypes.data, act.ctypes.data if act.size else 0, numbers.ctypes.data,
                            every, n_steps, n_samples] + [a.ctypes.data for a in arrays]
                           + [site, fadr, tadr, d.sensordata.size, root, int(has_motor and act.size > 0),
                              0 if wrench is None else wrench.ctypes.data, sub.start, sub.stop - sub.start,
                              self._counts0.ctypes.data, self._widx.ctypes.data, len(self._widx),
                              flags_offset(), _SENSOR_BIT if SKIP_SENSORS else 0, rec["ff"].ctypes.data], np.int64)
        self._ip = loop._p if loop is not None else np.zeros(1, np.int64)
        self._f = np.array([max_speed, 0.0, 0.0])
        self._st = np.zeros(3, np.int64)
        self._fn = _function_addresses()

    def run(self, step: int = 0, k: int = 0):
        self._st[0], self._st[1] = step, k
        _sampled_loop(self._fn, self._p, self._ip, self._f, self._st)
        return int(self._st[2]), int(self._st[1]), float(self._f[2])
