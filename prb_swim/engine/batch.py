"""Batched simulation: many designs of one model structure stepped together.

Designs that share one model structure (the same bodies, joints, actuators, sensors and fluid
elements) and differ only in values (joint stiffness and damping, friction, masses, fluid
coefficients and density, gravity, the motor's amplitude and frequency) are stepped as one batch:
each design keeps its own ``MjModel`` copy (per-design values, nothing recompiled), MuJoCo steps
them all in C, and between steps the hydrodynamic kernel of :mod:`prb_swim.engine.hydro` (the same
elements and law as the callback path) is evaluated for all S designs at once, a compiled loop over
(S, ne) element arrays, and handed back to MuJoCo as applied generalised forces (``qfrc_applied``,
the kernel's own projection of the element forces). No Python callback runs inside a step.

- :func:`simulate_batch`: specs / :class:`~prb_swim.engine.build.RodModel` -> one
  :class:`~prb_swim.engine.simulate.Trajectory` (or the :class:`~prb_swim.core.errors.SimulationDiverged`) per
  design, sampled as :func:`prb_swim.engine.simulate.simulate` samples.
- :func:`structure_key`: designs with equal keys can share a batch.
  (The sweep's batched executor, :mod:`prb_swim.scale.batch_executor`, groups a sweep's points by it.)
- :func:`release_many`, :class:`DeflectionEvaluator`: the deflection fit's simulations of several
  (k, c, u0) at once (one ``mujoco.rollout`` call over per-job models, on MuJoCo's threads), the
  ``evaluate_many`` hook of :func:`prb_swim.fitting.fitter.fit`.

Backends (``backend=``): ``"batch"`` is ``mujoco.batch.Batch`` (persistent: one MjData per design,
kinematics at the new state computed in C by ``step(stage=mjSTAGE_VEL)``, bound as (S, ...)
arrays); ``"rollout"`` is ``mujoco.rollout.rollout`` over the list of per-design models, with the
forces and controls passed as per-step control vectors (``mjSTATE_CTRL | mjSTATE_QFRC_APPLIED``)
and the kinematics between chunks computed per design in Python (``mj_kinematics``, ``mj_comPos``,
``mj_comVel``: ~6 us a design, so it wants ``chunk`` of 10 or more); ``"auto"`` picks ``"batch"``
when ``mujoco.batch`` can be imported (MuJoCo 4). The two give the same trajectories (tested).

The substep assumption. In :func:`prb_swim.engine.simulate.simulate` the fluid force is a passive callback
evaluated inside ``mj_step`` at the state the step starts from; MuJoCo's implicit integrators do not
differentiate it (it is explicit in velocity). Here the force is evaluated at the same state and
*held* (the generalised force, constant) over a chunk of ``chunk`` steps. With ``chunk=1`` this is
the callback path exactly, up to round-off (the same generalised force reaches MuJoCo through
``qfrc_applied`` instead of ``qfrc_passive``): tested to 1e-9 relative on every metric. With
``chunk > 1`` the force lags the state inside the chunk: the error is first order in the chunk
length (measured in ``tests/test_batch.py``). The motor command is never held: it is set every
step. ``integrator = "rk4"`` evaluates a callback at four stages inside a step, so a held force is
not the callback path even at ``chunk=1``: such designs are refused (:class:`InputError`), and the
sweep runs them on the process pool; so are designs with the implicit linear drag of
:mod:`prb_swim.engine.implicit` (``stokes`` with ``environment.fluid.implicit``, the default), whose
step is not MuJoCo's ``mj_step`` (set ``implicit = false`` to batch them on the explicit path). Chunks never cross a sample, so every sampled quantity is that
of the state it is sampled at.

Base wrench: as :func:`prb_swim.engine.simulate.simulate` records it, MuJoCo's force/torque sensor
at ``site_base`` corrected for the loads it cannot see (the kernel's forces, through ``qfrc_applied``, and MuJoCo's
gravity compensation on models without the kernel). Sensors are computed only on the steps that
start at a sample (``mjDSBL_SENSOR`` is set on the designs' models in between, and cleared after):
they never change the dynamics, and the serial path pays for them every step.

Divergence: :mod:`prb_swim.engine.stepping`'s rule (its ``WARNINGS``, ``MAX_SPEED`` and ``hint``),
checked for all designs at once: a design whose state turns NaN, whose speed runs away, that MuJoCo
resets or warns about, is stopped and reported as a :class:`~prb_swim.core.errors.SimulationDiverged`; the others go on.
Every design's result is independent of the others in its batch (bit for bit: tested).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged
from prb_swim.engine import hydro, implicit
from prb_swim.engine.build import RodModel, build, retimed
from prb_swim.engine.simulate import RodIds, Trajectory, curvature_angles
from prb_swim.engine.stepping import MAX_SPEED, WARNINGS, hint

__all__ = ["BACKENDS", "batch_available", "BatchForces", "structure_key", "simulate_batch", "release_many",
           "DeflectionEvaluator"]

BACKENDS = ("auto", "batch", "rollout")
_FULL = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
_CTRL = int(mujoco.mjtState.mjSTATE_CTRL)
_CTRL_QFRC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)

try:
    import numba
except ImportError:  # pragma: no cover
    numba = None


def batch_available() -> bool:
    """Whether ``mujoco.batch`` (the ``"batch"`` backend) can be imported here."""
    try:
        import mujoco.batch  # noqa: F401
    except ImportError:
        return False
    return True


def _backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise InputError(f"backend: must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "batch" if batch_available() else "rollout"
    if backend == "batch" and not batch_available():
        raise InputError("backend: mujoco.batch is not available in this MuJoCo; use backend=\"rollout\"")
    return backend


# --------------------------------------------------------------------------------- the kernel
def _batch_kernel_py(kernel, xpos, xmat, cvel, subtree_com, cdof, rootid, parentid, dofadr, dofnum, gravity,
                     e_body, e_pos, e_quad, e_lin, e_rquad, e_rlin, c_body, c_arm, c_mass, qfrc, wrench, work):
    """:func:`prb_swim.engine.hydro.kernel_py` for each design s: qfrc[s] (nv,) is overwritten."""
    for s in range(xpos.shape[0]):
        for j in range(qfrc.shape[1]):
            qfrc[s, j] = 0.0
        kernel(xpos[s], xmat[s], cvel[s], subtree_com[s], cdof[s], rootid, parentid, dofadr, dofnum, gravity[s],
               e_body, e_pos[s], e_quad[s], e_lin[s], e_rquad[s], e_rlin[s], c_body, c_arm[s], c_mass[s], qfrc[s],
               wrench[s], work[s])


if numba is not None:
    _kernel_nb = hydro.kernel

    @numba.njit(cache=True)
    def _batch_kernel_nb(xpos, xmat, cvel, subtree_com, cdof, rootid, parentid, dofadr, dofnum, gravity,
                         e_body, e_pos, e_quad, e_lin, e_rquad, e_rlin, c_body, c_arm, c_mass, qfrc, wrench, work):
        for s in range(xpos.shape[0]):
            for j in range(qfrc.shape[1]):
                qfrc[s, j] = 0.0
            _kernel_nb(xpos[s], xmat[s], cvel[s], subtree_com[s], cdof[s], rootid, parentid, dofadr, dofnum,
                       gravity[s], e_body, e_pos[s], e_quad[s], e_lin[s], e_rquad[s], e_rlin[s], c_body, c_arm[s],
                       c_mass[s], qfrc[s], wrench[s], work[s])

    _batch_kernel = _batch_kernel_nb
else:  # pragma: no cover
    def _batch_kernel(*args):
        _batch_kernel_py(hydro.kernel_py, *args)


class BatchForces:
    """The fluid kernel of S designs of one structure: per-design element arrays stacked (S, ne, ...).

    :meth:`apply` reads the (S, ...) kinematics (``xpos`` (S, nb, 3), ``xmat`` (S, nb, 9), ``cvel``
    (S, nb, 6), ``subtree_com`` (S, nb, 3), ``cdof`` (S, nv, 6)) and overwrites ``qfrc`` (S, nv)
    [N or N m] with each design's fluid generalised force (and buoyancy, when the kernel carries
    MuJoCo's gravity compensation): :class:`prb_swim.engine.hydro.FluidForces`' law, element for element.
    :attr:`wrench` (S, nb, 6) keeps each body's own wrench [torque about its tree's com, force],
    world frame [N m, N].
    """

    def __init__(self, forces: list):
        f0 = forces[0]
        m = f0.model
        if any(getattr(f, "axial", None) is not None for f in forces):
            raise InputError("simulate_batch: the axial added-mass correction (environment.fluid.added_mass_axial = "
                             "false) needs the previous step's accelerations; run these designs with simulate()")
        for f in forces[1:]:
            if not (np.array_equal(f.fe.body, f0.fe.body) and np.array_equal(f.fe.couple_body, f0.fe.couple_body)):
                raise InputError("simulate_batch: the designs' fluid elements differ in structure")
        S = len(forces)
        self.S, self.nb, self.nv = S, m.nbody, m.nv

        def stack(name):
            return np.ascontiguousarray(np.stack([getattr(f.fe, name) for f in forces]), float)

        self.e_body = np.ascontiguousarray(f0.fe.body, np.int64)
        self.c_body = np.ascontiguousarray(f0.fe.couple_body, np.int64)
        self.e_pos, self.e_quad, self.e_lin = stack("pos"), stack("quad"), stack("lin")
        self.e_rquad, self.e_rlin = stack("rquad"), stack("rlin")
        self.c_arm, self.c_mass = stack("couple_arm"), stack("couple_mass")
        self.gravity = np.ascontiguousarray(np.stack([np.array(f.model.opt.gravity, float) for f in forces]))
        self.rootid = np.ascontiguousarray(m.body_rootid, np.int64)
        self.parentid = np.ascontiguousarray(m.body_parentid, np.int64)
        self.dofadr = np.ascontiguousarray(np.maximum(m.body_dofadr, 0), np.int64)
        self.dofnum = np.ascontiguousarray(m.body_dofnum, np.int64)
        self.wrench = np.zeros((S, self.nb, 6))
        self._work = np.zeros((S, self.nb, 6))

    def apply(self, xpos, xmat, cvel, subtree_com, cdof, qfrc) -> None:
        _batch_kernel(xpos, xmat, cvel, subtree_com, cdof, self.rootid, self.parentid, self.dofadr, self.dofnum,
                      self.gravity, self.e_body, self.e_pos, self.e_quad, self.e_lin, self.e_rquad, self.e_rlin,
                      self.c_body, self.c_arm, self.c_mass, qfrc, self.wrench, self._work)


# ------------------------------------------------------------------------------------ designs
def structure_key(rm: RodModel) -> tuple:
    """A hashable key: designs with equal keys share one model structure (every array size of
    MjModel, hence of MjData; the tree; the joint, sensor and actuator types; the names of bodies
    and joints; the fluid elements' bodies), timestep and integrator, so they can be stepped as one
    batch. Values (stiffness, damping, masses, coefficients, gravity, motor waveform) do not enter."""
    m = rm.model
    sizes = tuple((a, getattr(m, a)) for a in sorted(dir(m))
                  if a.startswith("n") and not a.startswith("name") and isinstance(getattr(m, a), int))
    fluid = None
    if rm.spec.fluid.has_callback:
        fe = hydro.elements(rm, take_gravcomp=True)
        fluid = (tuple(fe.body.tolist()), tuple(fe.couple_body.tolist()))
    return (sizes, tuple(m.body_parentid.tolist()), tuple(m.jnt_type.tolist()), tuple(m.jnt_bodyid.tolist()),
            tuple(m.sensor_type.tolist()), tuple(m.actuator_trntype.tolist()), tuple(rm.body_names),
            tuple(rm.joint_names), float(m.opt.timestep), int(m.opt.integrator), fluid, rm.spec.motor is not None)


@dataclass
class _Design:
    spec: object
    rm: RodModel                       # the runtime model (gravcomp carried by the kernel, if any)
    forces: object                     # hydro.FluidForces or None
    ini: np.ndarray | None             # initial rod joint angles or None


def _prepare(model, timestep=None) -> _Design:
    rm = model if isinstance(model, RodModel) else build(model)
    spec = rm.spec
    if spec.simulation.integrator == "rk4":
        raise InputError("simulation.integrator: the batched path holds forces over a step, which RK4's four "
                         "callback stages do not; run rk4 designs with simulate() (the sweep's process executor)")
    if implicit.applies(spec):
        raise InputError("environment.fluid.implicit: the batched path holds an explicit force over a step; "
                         "the implicit linear drag steps through simulate() (the sweep's process executor), "
                         "or set environment.fluid.implicit = false")
    if timestep is not None and timestep != rm.model.opt.timestep:
        rm = RodModel(**{**rm.__dict__, "model": retimed(rm.model, spec, timestep)})
    rt, forces = hydro.runtime(rm)
    ini = spec.simulation.initial_joint_angles
    if ini is None and spec.simulation.initial_curvature is not None:
        ini = curvature_angles(rt, spec.simulation.initial_curvature)
    if ini is not None:
        ini = np.asarray(ini, float)
        if ini.shape != (len(rt.joint_names),):
            raise InputError(f"simulation.initial_joint_angles: needs {len(rt.joint_names)} values")
    return _Design(spec=spec, rm=rt, forces=forces, ini=ini)


class _Layout(RodIds):
    """Ids and addresses shared by every design of a batch (equal by :func:`structure_key`)."""

    def __init__(self, rm: RodModel):
        super().__init__(rm)
        m = rm.model
        self.nq, self.nv, self.nu, self.nb = m.nq, m.nv, m.nu, m.nbody


# ---------------------------------------------------------------------------------- stepping
# A stepper holds S simulations. Its (S, ...) arrays: qpos, qvel, time (the state), ctrl,
# qfrc_applied (the inputs, written before advance), and the kinematics at the current state
# (xpos, xmat, xquat, xipos, cvel, cdof, subtree_com, site_xpos, site_xmat). advance(targets, n)
# takes n steps with per-step controls targets (S, n, nu) (or None) and the qfrc held, and returns
# (sensordata, actuator_force) (S, ...) of the state the chunk started from (computed by its first
# step); final(ctrl) computes them at the current state (mj_forward).

class _BatchStepper:
    """The mujoco.batch backend: a persistent Batch over the designs' models, kinematics bound."""

    def __init__(self, models, threads: int):
        from mujoco import batch as mjbatch

        self.b = b = mjbatch.Batch(models[0], nsim=len(models), nthread=threads, persistent=True)
        b.set_models(models)
        b.reset(stage=int(mujoco.mjtStage.mjSTAGE_NONE))
        self.qpos, self.qvel, self.time = b.bind("qpos"), b.bind("qvel"), b.bind("time")
        self.ctrl, self.qfrc_applied = b.bind("ctrl"), b.bind("qfrc_applied")
        for name in ("xpos", "xmat", "xquat", "xipos", "cvel", "cdof", "subtree_com", "site_xpos", "site_xmat",
                     "sensordata", "actuator_force"):
            setattr(self, name, b.bind(name))
        self.ids = None

    def start(self):
        self.b.forward(self.ids, stage=int(mujoco.mjtStage.mjSTAGE_VEL))

    def set_active(self, active):
        self.ids = None if active.all() else np.flatnonzero(active)

    def warnings(self):
        return self.b.warning[:, :, 1]

    def advance(self, targets, n):
        b = self.b
        if n == 1:
            if targets is not None:
                self.ctrl[:] = targets[:, 0]
            b.step(self.ids, nstep=1, stage=int(mujoco.mjtStage.mjSTAGE_VEL))
            # the VEL stage recomputes kinematics and position/velocity sensors at the new state;
            # acceleration-stage outputs (force sensors, actuator forces) still describe the step's start
            return self.sensordata, self.actuator_force
        ctrl = None
        if targets is not None:
            ctrl = targets if self.ids is None else targets[self.ids]
        out = b.rollout(n, control=ctrl, control_spec=_CTRL, record=("sensordata", "actuator_force"), ids=self.ids)
        b.forward(self.ids, stage=int(mujoco.mjtStage.mjSTAGE_VEL))
        sens, act = out["sensordata"][:, 0], out["actuator_force"][:, 0]
        if self.ids is not None:
            fs, fa = np.array(self.sensordata), np.array(self.actuator_force)
            fs[self.ids], fa[self.ids] = sens, act
            sens, act = fs, fa
        return sens, act

    def final(self, ctrl):
        if ctrl is not None:
            self.ctrl[:] = ctrl
        self.b.forward(self.ids, stage=int(mujoco.mjtStage.mjSTAGE_ACC))
        return self.sensordata, self.actuator_force

    def close(self):
        self.b = None


class _RolloutStepper:
    """The mujoco.rollout backend: the state rows (S, nstate) stepped by rollout over the designs'
    models; the kinematics between chunks computed per design on its own MjData."""

    def __init__(self, models, threads: int):
        import mujoco.rollout  # noqa: F401

        self.models = list(models)
        S = len(models)
        m = models[0]
        self.datas = [mujoco.MjData(mm) for mm in self.models]
        self.roll = [mujoco.MjData(m) for _ in range(threads)]
        self.nstate = mujoco.mj_stateSize(m, _FULL)
        self.nq, self.nv, self.nu, self.nb = m.nq, m.nv, m.nu, m.nbody
        self.state = np.zeros((S, self.nstate))
        for mm, d, row in zip(self.models, self.datas, self.state):
            mujoco.mj_getState(mm, d, row, _FULL)
        self.warm = np.zeros((S, self.nv))
        self.time = self.state[:, 0]
        self.qpos = self.state[:, 1:1 + self.nq]
        self.qvel = self.state[:, 1 + self.nq:1 + self.nq + self.nv]
        self.ctrl = np.zeros((S, self.nu))
        self.qfrc_applied = np.zeros((S, self.nv))
        z = np.zeros
        self.xpos, self.xmat, self.xquat = z((S, self.nb, 3)), z((S, self.nb, 9)), z((S, self.nb, 4))
        self.xipos, self.cvel, self.subtree_com = z((S, self.nb, 3)), z((S, self.nb, 6)), z((S, self.nb, 3))
        self.cdof = z((S, self.nv, 6))
        self.site_xpos, self.site_xmat = z((S, m.nsite, 3)), z((S, m.nsite, 9))
        self.sensordata, self.actuator_force = z((S, m.nsensordata)), z((S, self.nu))
        self.active = np.ones(S, bool)
        self._warn = np.zeros((S, int(mujoco.mjtWarning.mjNWARNING)), np.int64)
        self._buf = {}
        self.motor_sensor = None

    def set_active(self, active):
        self.active = active.copy()

    def warnings(self):
        return self._warn

    def _kinematics(self):
        for s in np.flatnonzero(self.active):
            mm, d = self.models[s], self.datas[s]
            mujoco.mj_setState(mm, d, self.state[s], _FULL)
            mujoco.mj_kinematics(mm, d)
            mujoco.mj_comPos(mm, d)
            mujoco.mj_comVel(mm, d)
            self.xpos[s], self.xmat[s], self.xquat[s], self.xipos[s] = d.xpos, d.xmat, d.xquat, d.xipos
            self.cvel[s], self.subtree_com[s], self.cdof[s] = d.cvel, d.subtree_com, d.cdof
            self.site_xpos[s], self.site_xmat[s] = d.site_xpos, d.site_xmat

    def start(self):
        self._kinematics()

    def advance(self, targets, n):
        import mujoco.rollout as ro

        S = len(self.models)
        if n not in self._buf:
            self._buf[n] = (np.zeros((S, n, self.nu + self.nv)), np.zeros((S, n, self.nstate)),
                            np.zeros((S, n, self.sensordata.shape[1])))
        control, state, sens = self._buf[n]
        if targets is not None:
            control[:, :, :self.nu] = targets
        control[:, :, self.nu:] = self.qfrc_applied[:, None, :]
        idx = np.flatnonzero(self.active)
        if idx.size == S:
            ro.rollout(self.models, self.roll, self.state, control, control_spec=_CTRL_QFRC, nstep=n,
                       initial_warmstart=self.warm, state=state, sensordata=sens, skip_checks=True)
        else:
            state, sens = state[:idx.size], sens[:idx.size]
            ro.rollout([self.models[i] for i in idx], self.roll, np.ascontiguousarray(self.state[idx]),
                       np.ascontiguousarray(control[idx]), control_spec=_CTRL_QFRC, nstep=n,
                       initial_warmstart=np.ascontiguousarray(self.warm[idx]), state=state, sensordata=sens,
                       skip_checks=True)
        first = np.array(self.sensordata)
        first[idx] = sens[:, 0]
        act = np.array(self.actuator_force)
        if self.motor_sensor is not None:
            act[idx, 0] = sens[:, 0, self.motor_sensor]
        # the solver's warm start for the next chunk: the last step's velocity change / dt (a
        # model without constraints never uses it)
        qv = slice(1 + self.nq, 1 + self.nq + self.nv)
        before = state[:, -2, qv] if n > 1 else self.state[idx, qv]
        dt = np.array([self.models[i].opt.timestep for i in idx])
        new = state[:, -1]
        self.warm[idx] = (new[:, qv] - before) / dt[:, None]
        # a MuJoCo warning stops a rollout: its remaining rows repeat, and its time stops
        t_exp = self.state[idx, 0] + n * dt
        stuck = np.abs(new[:, 0] - t_exp) > 0.5 * dt
        self._warn[idx[stuck], int(mujoco.mjtWarning.mjWARN_BADQACC)] += 1
        self.state[idx] = new
        self._kinematics()
        return first, act

    def final(self, ctrl):
        for s in np.flatnonzero(self.active):
            mm, d = self.models[s], self.datas[s]
            mujoco.mj_setState(mm, d, self.state[s], _FULL)
            if ctrl is not None:
                d.ctrl[:] = ctrl[s]
            d.qfrc_applied[:] = self.qfrc_applied[s]
            d.qacc_warmstart[:] = self.warm[s]
            mujoco.mj_forward(mm, d)
            self.sensordata[s] = d.sensordata
            self.actuator_force[s] = d.actuator_force
        return self.sensordata, self.actuator_force

    def close(self):
        self.datas = self.roll = None


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise InputError(f"{name}: must be a positive integer, got {v!r}")
    return int(v)


def simulate_batch(models, duration: float | None = None, *, chunk: int = 1, sample_rate: float | None = None,
                   timestep: float | None = None, backend: str = "auto", threads: int = 1) -> list:
    """Simulate designs of one model structure together (see the module docstring).

    Args:
        models: a sequence of S specs (path, dict, :class:`~prb_swim.engine.spec.Spec`) or built
            :class:`~prb_swim.engine.build.RodModel`; all must have equal :func:`structure_key` (same
            structure, timestep and integrator).
        duration: simulated time [s] (default: the specs' ``simulation.duration``, equal for all).
        chunk: steps a fluid force is held for (>= 1; 1 = the callback path up to round-off).
        sample_rate: samples per second [Hz] (default: the specs', equal for all).
        timestep: integration step [s] for every design (default: each spec's).
        backend: "auto", "batch" (mujoco.batch) or "rollout" (mujoco.rollout).
        threads: MuJoCo threads stepping the designs (1: the calling thread only).

    Returns:
        One entry per design, in order: its :class:`~prb_swim.engine.simulate.Trajectory`, sampled as
        :func:`prb_swim.engine.simulate.simulate` samples it (the same times, fields and units), or the
        :class:`~prb_swim.core.errors.SimulationDiverged` that stopped it.

    Raises:
        InputError: designs of different structures, durations or sampling; an rk4 integrator; a
            bad ``chunk``, ``backend`` or ``threads``. SpecError: a bad spec.
    """
    backend = _backend(backend)
    chunk = _positive_int("chunk", chunk)
    threads = _positive_int("threads", threads)
    designs = [_prepare(m, timestep) for m in models]
    if not designs:
        return []
    S = len(designs)
    rm0 = designs[0].rm
    dt = rm0.model.opt.timestep
    durations = {d.spec.simulation.duration for d in designs} if duration is None else {duration}
    rates = {d.spec.simulation.sample_rate for d in designs} if sample_rate is None else {sample_rate}
    if len(durations) != 1 or len(rates) != 1:
        raise InputError("simulate_batch: the designs' simulation.duration and sample_rate must be equal "
                         "(or give duration= and sample_rate=)")
    duration, rate = durations.pop(), rates.pop()
    if not (duration > 0 and math.isfinite(duration)):
        raise InputError(f"duration: must be positive and finite [s], got {duration}")
    n_steps = int(round(duration / dt))
    every = max(1, int(round(1.0 / (rate * dt))))
    n_samples = n_steps // every + 1
    key0 = structure_key(rm0)
    for i, d in enumerate(designs[1:], 1):
        if structure_key(d.rm) != key0:
            raise InputError(f"simulate_batch: design {i} does not share design 0's model structure, timestep "
                             "or integrator; batch only designs that differ in values")
    lay = _Layout(rm0)
    models_ = [d.rm.model for d in designs]
    kernel = BatchForces([d.forces for d in designs]) if designs[0].forces is not None else None
    targets = None
    if lay.has_motor:
        tt = np.arange(n_steps + 1) * dt
        targets = np.zeros((S, n_steps + 1, lay.nu))
        targets[:, :, 0] = np.stack([d.spec.motor.target(tt) for d in designs])
    flags = [int(m.opt.disableflags) for m in models_]
    stepper = (_BatchStepper if backend == "batch" else _RolloutStepper)(models_, threads)
    if backend == "rollout" and lay.has_motor:
        stepper.motor_sensor = int(rm0.model.sensor("motor_torque").adr[0])
    for s, d in enumerate(designs):
        if d.ini is not None:
            stepper.qpos[s, lay.qadr] = d.ini

    def sensors(on: bool):
        for m, f in zip(models_, flags):
            m.opt.disableflags = f if on else f | _NO_SENSORS

    B = len(lay.bodies)
    out = {k: np.zeros((S,) + shp) for k, shp in dict(
        t=(n_samples,), ja=(n_samples, len(lay.qadr)), lp=(n_samples, B, 3), lq=(n_samples, B, 4),
        tip=(n_samples, 3), base=(n_samples, 3), hp=(n_samples, 3), hq=(n_samples, 4), bf=(n_samples, 3),
        bt=(n_samples, 3), mt=(n_samples,), qpos=(n_samples, lay.nq), qvel=(n_samples, lay.nv)).items()}
    gc = np.stack([m.body_gravcomp[lay.subtree] * m.body_mass[lay.subtree] for m in models_])    # (S, ns) [kg]
    any_gc = bool(np.any(gc))
    grav = np.stack([np.array(m.opt.gravity, float) for m in models_])
    active = np.ones(S, bool)
    failed: dict = {}
    warn_idx = [int(getattr(mujoco.mjtWarning, w)) for w in WARNINGS]
    bodies = lay.bodies
    hidden = {}

    def record_kinematics(k):
        """Sample k: time, state and kinematics of the current state, and the part of the base
        wrench the sensor cannot see (the kernel's forces must be computed first)."""
        out["t"][:, k] = stepper.time
        q, v = stepper.qpos, stepper.qvel
        out["ja"][:, k] = q[:, lay.qadr]
        out["lp"][:, k] = stepper.xpos[:, bodies]
        out["lq"][:, k] = stepper.xquat[:, bodies]
        out["tip"][:, k] = stepper.site_xpos[:, lay.tip]
        out["base"][:, k] = stepper.site_xpos[:, lay.site]
        out["hp"][:, k] = stepper.xpos[:, lay.carrier]
        out["hq"][:, k] = stepper.xquat[:, lay.carrier]
        out["qpos"][:, k] = q
        out["qvel"][:, k] = v
        ps = stepper.site_xpos[:, lay.site]
        hf, ht = np.zeros((S, 3)), np.zeros((S, 3))
        if any_gc:
            fb = -gc[:, :, None] * grav[:, None, :]                                   # (S, ns, 3)
            hf += fb.sum(axis=1)
            ht += np.cross(stepper.xipos[:, lay.subtree] - ps[:, None, :], fb).sum(axis=1)
        if kernel is not None:
            w = kernel.wrench[:, lay.subtree].sum(axis=1)                             # (S, 6)
            c = stepper.subtree_com[:, lay.root]
            hf += w[:, 3:]
            ht += w[:, :3] + np.cross(c - ps, w[:, 3:])
        # the sensors of this state arrive after its step, when the kinematics have moved on
        hidden["R"] = stepper.site_xmat[:, lay.site].reshape(S, 3, 3).copy()
        hidden["f"], hidden["t"] = hf, ht

    def record_acceleration(k, sens, act):
        R = hidden["R"]
        f_int = np.einsum("sij,sj->si", R, sens[:, lay.fadr:lay.fadr + 3])
        t_int = np.einsum("sij,sj->si", R, sens[:, lay.tadr:lay.tadr + 3])
        out["bf"][:, k] = hidden["f"] - f_int
        out["bt"][:, k] = hidden["t"] - t_int
        if lay.has_motor:
            out["mt"][:, k] = act[:, 0]

    def check(t_now):
        """Stop the designs that diverged: NaN, a runaway speed, a MuJoCo warning or reset."""
        with np.errstate(invalid="ignore"):
            fin = np.isfinite(stepper.qpos).all(axis=1) & np.isfinite(stepper.qvel).all(axis=1)
            fast = ~(np.abs(stepper.qvel) <= MAX_SPEED).all(axis=1) if lay.nv else np.zeros(S, bool)
        warned = np.array(stepper.warnings())[:, warn_idx] > 0
        reset = np.abs(stepper.time - t_now) > 0.5 * dt
        bad = active & (~fin | fast | warned.any(axis=1) | reset)
        for s in np.flatnonzero(bad):
            if warned[s].any():
                why = mujoco.mjtWarning(warn_idx[int(np.argmax(warned[s]))]).name
            elif reset[s]:
                why = "MuJoCo reset the simulation"
            elif not fin[s]:
                why = "NaN in the state"
            else:
                why = f"speed above {MAX_SPEED:g} (energy blow-up)"
            failed[int(s)] = SimulationDiverged(t_now, why, hint(dt, models_[s]))
        if bad.any():
            active[bad] = False
            stepper.set_active(active)

    def forces():
        if kernel is not None:
            kernel.apply(stepper.xpos, stepper.xmat, stepper.cvel, stepper.subtree_com, stepper.cdof,
                         stepper.qfrc_applied)

    step, k = 0, 0
    try:
        sensors(False)
        stepper.start()
        check(0.0)
        while step < n_steps and active.any():
            sample = step % every == 0 and k < n_samples
            forces()
            n = min(chunk, every - step % every, n_steps - step)      # a chunk never crosses a sample
            tg = None if targets is None else targets[:, step:step + n]
            if sample:
                record_kinematics(k)
                sensors(True)
                sens, act = stepper.advance(tg, n)
                sensors(False)
                record_acceleration(k, sens, act)
                k += 1
            else:
                stepper.advance(tg, n)
            step += n
            if sample or step >= n_steps:      # (a reset between samples shows at the next one: time is off)
                check(step * dt)
        if n_steps % every == 0 and k < n_samples and active.any():
            forces()
            record_kinematics(k)
            sensors(True)
            sens, act = stepper.final(None if targets is None else targets[:, n_steps])
            record_acceleration(k, sens, act)
            check(n_steps * dt)
            k += 1
    finally:
        sensors(True)
        for m, f in zip(models_, flags):
            m.opt.disableflags = f
        stepper.close()
    results = []
    for s, d in enumerate(designs):
        if s in failed:
            results.append(failed[s])
            continue
        mt = out["mt"][s, :k]
        ms = out["qvel"][s, :k, lay.mv] if lay.has_motor else np.zeros(k)
        ma = out["qpos"][s, :k, lay.mq] if lay.has_motor else np.zeros(k)
        results.append(Trajectory(
            t=out["t"][s, :k], joint_names=list(d.rm.joint_names), joint_angles=out["ja"][s, :k],
            body_names=list(d.rm.body_names), link_pos=out["lp"][s, :k], link_quat=out["lq"][s, :k],
            tip_pos=out["tip"][s, :k], base_pos=out["base"][s, :k], head_pos=out["hp"][s, :k],
            head_quat=out["hq"][s, :k], base_force=out["bf"][s, :k], base_torque=out["bt"][s, :k],
            motor_angle=ma, motor_speed=ms, motor_torque=mt, motor_power=mt * ms,
            qpos=out["qpos"][s, :k], qvel=out["qvel"][s, :k], timestep=dt,
            meta={"spec": d.spec.name, "links": d.spec.n_links, "fluid": d.spec.fluid.model,
                  "batch": {"backend": backend, "chunk": chunk, "designs": S}}))
    return results


# ------------------------------------------------------------------ the deflection fit's releases
def release_many(model, jobs, duration: float, *, threads: int = 1) -> list:
    """:meth:`prb_swim.fitting.deflection.StripModel.release` of several (k, c, u0) ``jobs`` at once: one
    ``mujoco.rollout`` call over per-job model copies (per-job stiffness, damping and timestep),
    on ``threads`` threads (the rollout releases the GIL). Each job's (t, u, w) equals its serial
    release bit for bit (tested): the same model values, initial state and steps; a job whose
    timestep is smaller runs the longest job's step count and is cut back.

    A strip with a fluid callback cannot run in ``mujoco.rollout`` (a Python callback takes the GIL
    every step): its jobs are released one by one.

    Raises:
        SimulationDiverged: the first job (in order) whose strip blew up.
    """
    import mujoco.rollout as ro           # (a MuJoCo submodule, loaded when first used)

    threads = _positive_int("threads", threads)
    if model.callback or len(jobs) < 2:
        return [model.release(k, c, u0, duration) for k, c, u0 in jobs]
    models, states, meta = [], [], []
    d = mujoco.MjData(model.model)          # scratch data for the jobs' initial states
    for k, c, u0 in jobs:
        theta0, nstep, dt, tip_r, e_u, e_w = model.prepare_release(k, c, u0, duration)
        m = model.model
        mujoco.mj_resetData(m, d)
        d.qpos[model.qadr] = theta0
        st = np.zeros(mujoco.mj_stateSize(m, _FULL))
        mujoco.mj_getState(m, d, st, _FULL)
        models.append(copy.deepcopy(m))
        states.append(st)
        meta.append((k, c, dt, nstep, tip_r, e_u, e_w))
    model.simulations += len(jobs)
    nmax = max(x[3] for x in meta)
    datas = [mujoco.MjData(models[0]) for _ in range(threads)]
    state, sens = ro.rollout(models, datas, np.array(states), nstep=nmax)
    out = []
    for j, (k, c, dt, nstep, tip_r, e_u, e_w) in enumerate(meta):
        st, se = state[j, :nstep], sens[j, :nstep]
        tip = se[:, model.tip_adr:model.tip_adr + 3]
        t = np.arange(nstep) * dt
        times = st[:, 0]
        if not np.all(np.isfinite(st)) or not np.all(np.isfinite(tip)) or np.any(np.diff(times) <= 0):
            bad = np.flatnonzero(~np.isfinite(st).all(axis=1) | (np.r_[1.0, np.diff(times)] <= 0))
            t_bad = float(bad[0] * dt) if bad.size else float(nstep * dt)
            raise SimulationDiverged(t_bad, "the released strip blew up",
                                     f"k = {k:g} N m/rad, c = {c:g} N m s/rad, dt = {dt:.3g} s")
        rel = tip - tip_r
        out.append((t, rel @ e_u, rel @ e_w))
    return out


class DeflectionEvaluator:
    """The ``evaluate_many`` hook of a deflection fit (:class:`prb_swim.fitting.deflection.DeflectionProblem`):
    the simulations the points need that the problem's cache does not hold, released at once by
    :func:`release_many`, then each point's residual from the cache (release time and rest offset
    cost no simulation, as in the serial residual)::

        prob = DeflectionProblem(StripModel(spec), defl)
        fit(prob.residual, prob.parameters(), evaluate_many=DeflectionEvaluator(prob, threads=2))

    The residuals are the serial residual's, bit for bit.
    """

    def __init__(self, problem, threads: int = 1):
        self.problem = problem
        self.threads = _positive_int("threads", threads)
        self.batches = []               # the number of new simulations of each call

    def __call__(self, values_list) -> list:
        prob = self.problem
        vals = [{**prob.fixed, **v} for v in values_list]
        keys = prob.missing((v["stiffness"], v["damping"], v["initial_deflection"]) for v in vals)
        self.batches.append(len(keys))
        if keys:
            runs = release_many(prob.model, keys, prob.release_duration, threads=self.threads)
            for key, (t, u, w) in zip(keys, runs):
                prob.store(key, t, u, w)
        return [prob.residual(v) for v in values_list]
