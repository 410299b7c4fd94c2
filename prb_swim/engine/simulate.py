"""Run a model and record its trajectory.

:func:`simulate` steps MuJoCo with the spec's fluid path (our callback, MuJoCo's native model, or
none), drives the motor from the spec's waveform, checks every step for divergence, and samples a
:class:`Trajectory` at ``sample_rate``. A ``stokes`` fluid is stepped with the implicit linear drag of
:mod:`prb_swim.engine.implicit` (``environment.fluid.implicit``, default true), any other with
``mj_step``.

Where no Python has to run per step (no ``external`` hook other than a native DC motor, no
``control``, no per-step spec targets), the fluid and the motor run in the native passive callback
of :mod:`prb_swim.engine.native` and the steps between two samples are taken in one call
(``mj_step(m, d, k)``, or the compiled loop of the implicit step): the same operations in the same
order, so the same results as the per-step loop. ``CHUNKED = False`` forces the per-step loop and
``native.USE_NATIVE = False`` the Python callback.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import SimulationDiverged
from prb_swim.core.tables import read_table, write_table
from prb_swim.engine import hydro, implicit, limits, native
from prb_swim.engine.build import RodModel, bend_angles, build, retimed
from prb_swim.engine.stepping import MAX_SPEED, WARNINGS, guarded

#: Step between samples in one call where no Python runs per step (see :func:`simulate`); False
#: forces the per-step loop (the tests compare the two).
CHUNKED = True
#: In chunked runs, record the samples and apply the divergence rule in compiled code
#: (:class:`prb_swim.engine.native.SampledRun`); False keeps them in Python.
RECORD_NATIVE = True
WARN_INDEX = [int(getattr(mujoco.mjtWarning, w)) for w in WARNINGS]

@dataclass
class Trajectory:
    """A sampled run. T samples; N rod joints; B = N + 1 rod bodies (``rod_base`` first).

    Attributes (SI):
        t (T,) [s]; joint_names (N,); joint_angles (T, N) [rad] (0 = rest shape);
        body_names (B,); link_pos (T, B, 3) [m] body-frame origins (the joints) in world;
        link_quat (T, B, 4) world orientation (w, x, y, z);
        tip_pos (T, 3), base_pos (T, 3) [m] (``site_tip``, ``site_base``);
        head_pos (T, 3) [m], head_quat (T, 4): the head or carriage (the base when there is none);
        base_force (T, 3) [N], base_torque (T, 3) [N m]: the wrench the rod exerts on what holds it
            (mount or head), world frame, torque about ``site_base``; fluid and buoyancy forces on the
            rod are included in the balance (MuJoCo's own sensor would miss them);
        motor_angle (T,) [rad], motor_speed (T,) [rad/s], motor_torque (T,) [N m] (actuator force),
        motor_power (T,) [W] = torque * speed (zeros without a motor);
        fluid_force (T, 3) [N]: the force our passive kernel applies to the rod (the subtree of
            ``rod_base``: its fluid force, plus the buoyancy loads it carries when it took over
            gravcomp), world frame, at the sampled state (zeros without a callback);
        qpos (T, nq), qvel (T, nv): the full state.
    """

    t: np.ndarray
    joint_names: list
    joint_angles: np.ndarray
    body_names: list
    link_pos: np.ndarray
    link_quat: np.ndarray
    tip_pos: np.ndarray
    base_pos: np.ndarray
    head_pos: np.ndarray
    head_quat: np.ndarray
    base_force: np.ndarray
    base_torque: np.ndarray
    motor_angle: np.ndarray
    motor_speed: np.ndarray
    motor_torque: np.ndarray
    motor_power: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    timestep: float = 0.0
    meta: dict = field(default_factory=dict)
    fluid_force: np.ndarray | None = None

    def columns(self) -> dict:
        """The CSV columns, in order: name -> (T,) array."""
        cols = {"t": self.t}
        for k, ax in enumerate("xyz"):
            cols[f"tip_{ax}"] = self.tip_pos[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"base_{ax}"] = self.base_pos[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"head_{ax}"] = self.head_pos[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"base_f{ax}"] = self.base_force[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"base_t{ax}"] = self.base_torque[:, k]
        cols["motor_angle"] = self.motor_angle
        cols["motor_speed"] = self.motor_speed
        cols["motor_torque"] = self.motor_torque
        cols["motor_power"] = self.motor_power
        for j, name in enumerate(self.joint_names):
            cols[name] = self.joint_angles[:, j]
        return cols

    def to_csv(self, path: str) -> None:
        """Write the trajectory as CSV (header row, SI units, ``t`` first), atomically."""
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        if not np.all(np.isfinite(data)):
            raise SimulationDiverged(float(self.t[np.argmax(~np.all(np.isfinite(data), axis=1))]),
                                     "non-finite values in the trajectory", "try a smaller timestep")
        write_table(path, cols)


def read_csv(path: str) -> dict:
    """Read a trajectory CSV back as name -> (T,) float arrays, in the file's column order.

    Read by :func:`prb_swim.core.tables.read_table` (``#`` comments, a UTF-8 BOM accepted); errors
    name the file and the column: a missing file, no data row, a ragged row, a non-numeric or
    non-finite value."""
    table = read_table(path, what="trajectory")
    return {name: table[name] for name in table.names}


def curvature_angles(rm: RodModel, kappa: float) -> np.ndarray:
    """Rod joint angles [rad] bending ``rm``'s rod uniformly by ``kappa`` [1/m] (see
    :func:`prb_swim.engine.build.bend_angles`)."""
    return bend_angles(rm.spec, rm.geometry, rm.joint_names, kappa)


def _cross(a, b) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs ~30x more for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class RodIds:
    """The ids and addresses a trajectory is read with, resolved once per model: rod bodies, the
    carrier (head or carriage, else ``rod_base``), the tip and base sites, the base force/torque
    sensor addresses, the rod subtree (``rod_base`` and every descendant) and its root, the rod's
    joint qpos addresses and the motor's qpos/dof addresses (-1 without a motor)."""

    def __init__(self, rm: RodModel):
        m = rm.model
        self.qadr = rm.joint_qpos()
        self.bodies = np.array([rm.body_id(n) for n in rm.body_names])
        self.base = rm.body_id("rod_base")
        carrier = "head" if rm.spec.head is not None else "carriage"
        cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, carrier)
        self.carrier = cid if cid >= 0 else self.base
        self.tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_base")
        self.fadr = int(m.sensor("base_force").adr[0])
        self.tadr = int(m.sensor("base_torque").adr[0])
        sub = [self.base]
        for b in range(self.base + 1, m.nbody):
            if m.body_parentid[b] in sub:
                sub.append(b)
        self.subtree = np.array(sub)
        self.root = int(m.body_rootid[self.base])
        self.has_motor = rm.spec.motor is not None
        self.mq = self.mv = -1
        if self.has_motor:
            j = m.joint("motor")
            self.mq, self.mv = int(j.qposadr[0]), int(j.dofadr[0])


class _Probe(RodIds):
    """Reads what a Trajectory needs from an MjData (the state MuJoCo's sensors saw)."""

    def __init__(self, rm: RodModel, forces: hydro.FluidForces | None):
        super().__init__(rm)
        m = rm.model
        self.rm, self.m, self.forces = rm, m, forces
        self.gc = m.body_gravcomp[self.subtree] * m.body_mass[self.subtree]
        self.any_gc = bool(np.any(self.gc))
        s0 = int(self.subtree[0])
        contiguous = np.array_equal(self.subtree, np.arange(s0, s0 + len(self.subtree)))
        self.sub = slice(s0, s0 + len(self.subtree)) if contiguous else self.subtree
        self._bound = None

    def wrench(self, d):
        """(force, torque about site_base) the rod exerts on its holder, world frame."""
        if d is not self._bound:            # views of d's fixed buffers, taken once per MjData
            self._bound = d
            self._views = (d.site_xmat[self.site].reshape(3, 3), d.site_xpos[self.site],
                           d.sensordata[self.fadr:self.fadr + 3], d.sensordata[self.tadr:self.tadr + 3],
                           d.subtree_com[self.root])
        R, ps, sf, st, c = self._views
        f_int = R @ sf
        t_int = R @ st
        # MuJoCo's sensor balances the subtree without forces applied through qfrc_passive
        # (gravity compensation, our fluid callback); take them out to get the true interaction.
        hf = np.zeros(3)
        ht = np.zeros(3)
        if self.any_gc:
            fb = -np.outer(self.gc, self.m.opt.gravity)      # (S, 3) gravcomp force on each body
            hf += fb.sum(axis=0)
            ht += np.cross(d.xipos[self.subtree] - ps, fb).sum(axis=0)
        if self.forces is not None:
            w = self.forces.wrench[self.sub].sum(axis=0)
            self.fluid = w[3:]
            hf += w[3:]
            ht += w[:3] + _cross(c - ps, w[3:])
        # Sensor = force on the rod from its parent + hidden forces; report the reaction on the parent.
        return hf - f_int, ht - t_int


def simulate(model, duration: float | None = None, *, timestep: float | None = None, overrides=(),
             sample_rate: float | None = None, initial_joint_angles=None, control=None,
             external=None) -> Trajectory:
    """Simulate a spec (path, dict, :class:`~prb_swim.engine.spec.Spec`) or a built :class:`RodModel`.

    Args:
        duration: simulated time [s] (default: the spec's ``simulation.duration``).
        timestep: integration step [s] (default: the spec's).
        overrides: dotted ``KEY=VALUE`` spec overrides (only when ``model`` is not yet built).
        sample_rate: trajectory samples per second [Hz] (default: the spec's); the first sample is t=0.
        initial_joint_angles: (N,) rod joint angles [rad] at t = 0 (default: the spec's, else rest).
        control: optional ``f(t) -> ctrl`` overriding the motor waveform (t in s).
        external: optional ``f(model, data)`` called before every step (e.g. to set ``xfrc_applied``);
            a :class:`prb_swim.engine.dcmotor.MotorHook` in implicit mode with a
            :class:`prb_swim.engine.native.Sinusoid` reference runs natively instead (same results).

    Raises:
        SimulationDiverged: on NaN, a MuJoCo warning, a reset or runaway speeds, naming the time.
    """
    rm = model if isinstance(model, RodModel) else build(model, overrides)
    spec = rm.spec
    m = rm.model
    # the run's size, before anything is allocated (keys name the argument given, else the spec's)
    limits.check_run(spec.simulation.duration if duration is None else duration,
                     m.opt.timestep if timestep is None else timestep,
                     spec.simulation.sample_rate if sample_rate is None else sample_rate,
                     columns=7 * m.nbody + m.nq + m.nv + 20,
                     keys=tuple(f"simulation.{k}" if v is None else k for k, v in (("duration", duration), ("timestep", timestep),
                                             ("sample_rate", sample_rate))))
    own = timestep is not None and timestep != m.opt.timestep    # rm.model is then this run's copy
    if own:
        m = retimed(m, spec, timestep)
        rm = RodModel(**{**rm.__dict__, "model": m})
    dt = m.opt.timestep
    duration = spec.simulation.duration if duration is None else duration
    sample_rate = spec.simulation.sample_rate if sample_rate is None else sample_rate
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError("duration must be positive and finite [s]")
    n_steps = int(round(duration / dt))
    every = max(1, int(round(1.0 / (sample_rate * dt))))
    n_samples = n_steps // every + 1

    if implicit.applies(spec) and not own:  # the implicit stepper sets a flag on the model it steps
        rm = RodModel(**{**rm.__dict__, "model": copy.deepcopy(rm.model)})
        own = True
    rm, forces = hydro.runtime(rm, own=own)  # gravcomp moves into our kernel when there is one
    m = rm.model
    stepper = implicit.stepper(rm, forces)  # linear drag stepped implicitly (None: mj_step)
    # the midpoint scheme evaluates the forces mid-step: position targets there; a motor hook (a
    # sampled-data controller) still reads the step's start, and books the step's mean speed
    mid = stepper is not None and stepper.midpoint
    if hasattr(external, "speed_weight"):
        external.speed_weight = 0.5 if mid else 1.0
    d = mujoco.MjData(m)
    qadr = rm.joint_qpos()
    ini = initial_joint_angles if initial_joint_angles is not None else spec.simulation.initial_joint_angles
    if ini is None and spec.simulation.initial_curvature is not None:
        ini = curvature_angles(rm, spec.simulation.initial_curvature)
    if ini is not None:
        ini = np.asarray(ini, float)
        if ini.shape != (len(qadr),):
            raise ValueError(f"initial_joint_angles needs {len(qadr)} values")
        d.qpos[qadr] = ini
    probe = _Probe(rm, forces)
    # per sample: whole kinematics buffers (one copy each); the trajectory's columns are cut from
    # them after the run
    rec = {k: np.zeros(s) for k, s in dict(
        t=(n_samples,), xpos=(n_samples, m.nbody, 3), xquat=(n_samples, m.nbody, 4),
        site=(n_samples, m.nsite, 3), bf=(n_samples, 3), bt=(n_samples, 3), mt=(n_samples,), ff=(n_samples, 3),
        qpos=(n_samples, m.nq), qvel=(n_samples, m.nv)).items()}

    if control is not None:
        ctrl_at = control
        targets = None
    elif spec.motor is not None:
        t_cmd = np.arange(n_steps + 1) * dt
        if mid:
            t_cmd[:-1] += 0.5 * dt
        targets = spec.motor.target(t_cmd)
        ctrl_at = None
    else:
        targets, ctrl_at = None, None
    # Views of MjData's fixed buffers, taken once (attribute access costs more than the copy).
    qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
    xpos, xquat, site_xpos, act_force = d.xpos, d.xquat, d.site_xpos, d.actuator_force
    saved_q, saved_v = np.zeros(m.nq), np.zeros(m.nv)
    r_t, r_xpos, r_xquat, r_site = rec["t"], rec["xpos"], rec["xquat"], rec["site"]
    r_bf, r_bt, r_mt, r_q, r_v, r_ff = rec["bf"], rec["bt"], rec["mt"], rec["qpos"], rec["qvel"], rec["ff"]
    has_motor = probe.has_motor

    def record(i, t_state, q, v):
        """Sample i: time, state and the kinematics/sensors MuJoCo computed for that state."""
        r_t[i] = t_state
        r_xpos[i] = xpos
        r_xquat[i] = xquat
        r_site[i] = site_xpos
        r_bf[i], r_bt[i] = probe.wrench(d)
        if forces is not None:
            r_ff[i] = probe.fluid
        if has_motor:
            r_mt[i] = act_force[0]
        r_q[i] = q
        r_v[i] = v

    def command(step):
        if targets is not None:
            ctrl[0] = targets[step]
        elif ctrl_at is not None:
            ctrl[:] = ctrl_at(d.time + (0.5 * dt if mid and step < n_steps else 0.0))

    k = 0
    if mid:
        stepper.q0[:] = d.qpos                  # a native motor reads its angle there (ImplicitDrag)
    with native.installed(forces, d, motor=external, capacity=n_steps + 2, model=m,
                          angles=stepper.q0 if mid else None) as nat, \
            guarded(m, d) as guard:
        if nat.motor:
            external = None                     # the motor runs in the native callback
            if targets is not None and nat.motor_ctrl == 0 and m.nu == 1:
                targets = None                  # the spec's target would be overwritten every step
        check = guard.check
        check(0.0)
        # Chunked: no Python work between samples, so MuJoCo (or the native implicit loop) takes
        # the steps up to the next sampled one, and that one, at once; identical to the per-step loop.
        chunked = CHUNKED and nat.active and external is None and ctrl_at is None and targets is None
        loop = native.ImplicitLoop(stepper, m, d) if chunked and stepper is not None else None
        step = 0
        if chunked and RECORD_NATIVE and not probe.any_gc and isinstance(probe.sub, slice):
            # the whole loop, samples and the guard's rule included, in compiled code
            run = native.SampledRun(m, d, loop, rec, (probe.site, probe.fadr, probe.tadr, probe.root,
                                                      probe.has_motor, None if forces is None else forces.wrench,
                                                      probe.sub),
                                    guard.counts0, WARN_INDEX, MAX_SPEED, every, n_steps, n_samples)
            status, k, t_before = run.run()
            if status == 1:
                check(d.time)
            elif status == 2:
                guard.reset_seen(t_before)
            if status:  # pragma: no cover - the compiled rule is the guard's
                raise SimulationDiverged(d.time, "the native guard stopped the run", guard.hint())
            step = n_steps
        while step < n_steps:
            if chunked:
                nxt = min(k * every, n_steps) if k < n_samples else n_steps   # the next sampled step
                sampled = nxt < n_steps
                t_before = d.time
                if loop is not None:
                    loop.run(nxt - step + sampled, sample_last=sampled)
                    t_state, q_state, v_state = loop.saved_t, loop.saved_q, loop.saved_v
                else:
                    if nxt > step:
                        mujoco.mj_step(m, d, nxt - step)
                    if sampled:
                        t_state = d.time
                        saved_q[:] = qpos
                        saved_v[:] = qvel
                        q_state, v_state = saved_q, saved_v
                        mujoco.mj_step(m, d)
                guard.reset_seen(t_before, nxt - step + sampled)
                if sampled:
                    check(d.time)
                    record(k, t_state, q_state, v_state)
                    k += 1
                step = nxt + sampled
                continue
            sample = step % every == 0 and k < n_samples
            command(step)
            if external is not None:
                external(m, d)
            if sample:
                t_state = d.time
                saved_q[:] = qpos
                saved_v[:] = qvel
            t_before = d.time
            if stepper is None:
                mujoco.mj_step(m, d)
            elif sample:
                stepper.step_sampled(m, d)
            else:
                stepper.step(m, d)
            guard.reset_seen(t_before)  # MuJoCo reset the state after a failure
            if sample:
                # mj_step computed kinematics, sensors and our wrench for the state it started
                # from, then integrated: record that snapshot with the saved state and time.
                check(d.time)
                record(k, t_state, saved_q, saved_v)
                k += 1
            step += 1
        if n_steps % every == 0 and k < n_samples:
            command(n_steps)
            if external is not None:
                external(m, d)
            mujoco.mj_forward(m, d)
            check(d.time)
            record(k, d.time, qpos, qvel)
            k += 1
    return _trajectory(rm, probe, rec, k, dt)


def _trajectory(rm: RodModel, probe: _Probe, rec: dict, k: int, dt: float) -> Trajectory:
    """The :class:`Trajectory` of the first ``k`` samples recorded in ``rec`` (see :func:`simulate`)."""
    spec = rm.spec
    qp, qv, xp, xq, site = rec["qpos"][:k], rec["qvel"][:k], rec["xpos"][:k], rec["xquat"][:k], rec["site"][:k]
    bodies = probe.bodies
    b0, b1 = int(bodies[0]), int(bodies[-1]) + 1
    if np.array_equal(bodies, np.arange(b0, b1)):
        lp, lq = xp[:, b0:b1].copy(), xq[:, b0:b1].copy()
    else:
        lp, lq = xp[:, bodies], xq[:, bodies]
    if probe.has_motor:
        ma, ms, mt = qp[:, probe.mq].copy(), qv[:, probe.mv].copy(), rec["mt"][:k]
        mp = mt * ms
    else:
        ma, ms, mt, mp = (np.zeros(k) for _ in range(4))
    return Trajectory(t=rec["t"][:k], joint_names=list(rm.joint_names), joint_angles=qp[:, probe.qadr],
                      body_names=list(rm.body_names), link_pos=lp, link_quat=lq,
                      tip_pos=site[:, probe.tip].copy(), base_pos=site[:, probe.site].copy(),
                      head_pos=xp[:, probe.carrier].copy(), head_quat=xq[:, probe.carrier].copy(),
                      base_force=rec["bf"][:k], base_torque=rec["bt"][:k], fluid_force=rec["ff"][:k],
                      motor_angle=ma, motor_speed=ms, motor_torque=mt,
                      motor_power=mp, qpos=qp, qvel=qv, timestep=dt,
                      meta={"spec": spec.name, "links": spec.n_links, "fluid": spec.fluid.model})
