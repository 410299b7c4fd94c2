"""What a video replays: a :class:`Motion` (times and full ``qpos``) from a trajectory, a run CSV or a spec.

Videos are rendered from a recorded trajectory, never inside the simulation loop: every video frame
sets ``qpos`` from the motion at the frame's time (:func:`qpos_at`: the sample itself when one falls
on it, else linear interpolation with quaternions renormalised).

Where a motion comes from:

* a :class:`~prb_swim.engine.simulate.Trajectory` (:func:`as_motion`);
* a ``prb-swim simulate`` CSV replayed on the rebuilt model (:func:`motion_from_run`);
* a spec (:func:`motion_of_spec`): its system is found through :mod:`prb_swim.systems.registry` and
  built by the registry's builder; a rod is simulated (:func:`prb_swim.engine.simulate.simulate`), the
  four-flagella vehicle run with its full state sampled (:func:`vehicle_motion`: the vehicle's own
  loop on :mod:`prb_swim.engine.stepping`), a microswimmer run on its slide
  (:func:`prb_swim.systems.microswimmer.swimmer.run_point`; MuJoCo units mm, mg, s).

Units: SI (times in s, positions in m), except the microswimmer's model units.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.engine.simulate import read_csv, simulate
from prb_swim.media.camera import track_body
from prb_swim.systems import registry
from prb_swim.systems.flagellum.vehicle import run_states
from prb_swim.systems.microswimmer.swimmer import load_swimmer, run_point

__all__ = ["Motion", "frame_times", "quat_blocks", "qpos_at", "as_motion", "tip_positions", "motion_from_run",
           "vehicle_motion", "SpecMotion", "motion_of_spec"]


@dataclass
class Motion:
    """What a video replays: ``t`` (T,) [s] and ``qpos`` (T, nq) of the model rendered."""

    t: np.ndarray
    qpos: np.ndarray
    notes: list = field(default_factory=list)


def frame_times(t, fps: float, *, duration=None, start: float = 0.0, slowdown: float = 1.0) -> np.ndarray:
    """Simulated times [s] of the video frames: from ``t[0] + start`` every 1 / (fps x slowdown) s
    to the end of the record (or ``duration`` s of simulated time)."""
    t = np.asarray(t, float)
    t0 = float(t[0]) + float(start)
    t_end = float(t[-1]) if duration is None else min(float(t[-1]), t0 + float(duration))
    if t_end < t0 - 1e-12:
        raise InputError(f"--start: {start:g} s lies beyond the end of the record ({t[-1] - t[0]:g} s)")
    step = 1.0 / (fps * slowdown)
    n = int(math.floor((t_end - t0) / step + 1e-6)) + 1
    return t0 + np.arange(n) * step


def quat_blocks(model: mujoco.MjModel) -> list:
    """Slices of ``qpos`` holding a quaternion (free joints' attitude, ball joints), to renormalise."""
    out = []
    for j in range(model.njnt):
        a = int(model.jnt_qposadr[j])
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            out.append(slice(a + 3, a + 7))
        elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            out.append(slice(a, a + 4))
    return out


def qpos_at(model: mujoco.MjModel, t, qpos, tk: float, quats=None) -> np.ndarray:
    """qpos at time ``tk`` [s]: the sample at ``tk`` if there is one (within 1e-9 s), else linear
    interpolation between the neighbours with quaternions renormalised (clamped at the ends)."""
    i = int(np.searchsorted(t, tk))
    if i < len(t) and abs(t[i] - tk) <= 1e-9:
        return np.array(qpos[i], float)
    if i > 0 and abs(t[i - 1] - tk) <= 1e-9:
        return np.array(qpos[i - 1], float)
    if i <= 0:
        return np.array(qpos[0], float)
    if i >= len(t):
        return np.array(qpos[-1], float)
    w = (tk - t[i - 1]) / (t[i] - t[i - 1])
    q = (1.0 - w) * qpos[i - 1] + w * qpos[i]
    for sl in (quats if quats is not None else quat_blocks(model)):
        q[sl] /= np.linalg.norm(q[sl])
    return q



def as_motion(traj) -> Motion:
    """``traj`` (anything with ``t`` (T,) [s] and ``qpos`` (T, nq)) as a :class:`Motion`."""
    if isinstance(traj, Motion):
        return traj
    t = np.asarray(traj.t, float)
    q = np.asarray(traj.qpos, float)
    if q.ndim != 2 or len(q) != len(t) or len(t) < 1:
        raise InputError("trajectory: needs t (T,) and qpos (T, nq)")
    return Motion(t=t, qpos=q)



def motion_from_run(rm, path: str) -> Motion:
    """The :class:`Motion` of a ``prb-swim simulate`` CSV replayed on ``rm`` (rebuilt from the spec
    and overrides the run was made with).

    The rod joints and the motor come from their columns. Mount joints are recovered from the
    recorded head (carriage) and base positions: slides from the head's displacement along their
    axes, the arm's angle and a hull's heading from the turn of the head (resp. of base - head) about
    the vertical, a free joint's position from the head and its attitude as the smallest turn taking
    the initial base - head direction to the recorded one (its roll about that line is not recorded).
    The recovered tip is checked against the ``tip_*`` columns.
    """
    cols = read_csv(path)
    if "t" not in cols:
        raise InputError(f"{path}: no 't' column (a prb-swim simulate CSV starts with t)")
    t = cols["t"]
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise InputError(f"{path}: column 't' must increase strictly")
    m = rm.model
    missing = [n for n in rm.joint_names if n not in cols]
    if missing:
        raise InputError(f"{path}: no column {missing[0]!r} for the model's joint (was the run made with this spec "
                         f"and the same --set overrides? the model has {len(rm.joint_names)} rod joints)")
    T = len(t)
    q = np.tile(m.qpos0, (T, 1))
    for n in rm.joint_names:
        q[:, m.joint(n).qposadr[0]] = cols[n]
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    notes = []
    exact = True

    def jid(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    if jid("motor") >= 0:
        if "motor_angle" not in cols:
            raise InputError(f"{path}: no column 'motor_angle' (the model has a motor)")
        q[:, m.joint("motor").qposadr[0]] = cols["motor_angle"]
    need_head = any(jid(n) >= 0 for n in ("slide", "slide_x", "slide_y", "yaw", "arm", "root"))
    if need_head:
        for c in ("head_x", "head_y", "head_z", "base_x", "base_y", "base_z"):
            if c not in cols:
                raise InputError(f"{path}: no column {c!r} (needed to place the moving mount)")
        head = np.column_stack([cols["head_x"], cols["head_y"], cols["head_z"]])
        base = np.column_stack([cols["base_x"], cols["base_y"], cols["base_z"]])
        hb = track_body(m)
        head0 = d.xpos[hb].copy()
        base0 = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_base")].copy()
        for n in ("slide", "slide_x", "slide_y"):
            j = jid(n)
            if j >= 0:
                q[:, m.jnt_qposadr[j]] = (head - head0) @ d.xaxis[j]
        j = jid("arm")
        if j >= 0:
            pivot = d.xanchor[j]
            q[:, m.jnt_qposadr[j]] = _turn_about_z(head0 - pivot, head - pivot)
        v0 = base0 - head0
        v = base - head
        j = jid("yaw")
        if j >= 0:
            if np.linalg.norm(v0[:2]) > 1e-9:
                q[:, m.jnt_qposadr[j]] = _turn_about_z(v0, v)
            else:
                notes.append("the hull's heading is not recorded (no head): shown at its initial heading")
                exact = False
        j = jid("root")
        if j >= 0:
            a = m.jnt_qposadr[j]
            q[:, a:a + 3] = head
            if np.linalg.norm(v0) > 1e-9:
                q0 = m.qpos0[a + 3:a + 7]
                for i in range(T):
                    q[i, a + 3:a + 7] = _quat_mul(_min_turn(v0, v[i]), q0)
            notes.append("free mount: the roll about the head-base line is not recorded (smallest turn shown)")
            exact = False
    # check the replay against the recorded tip
    if all(c in cols for c in ("tip_x", "tip_y", "tip_z")):
        st = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
        tip = np.column_stack([cols["tip_x"], cols["tip_y"], cols["tip_z"]])
        worst = 0.0
        for i in np.unique(np.linspace(0, T - 1, min(T, 50)).astype(int)):
            d.qpos[:] = q[i]
            mujoco.mj_kinematics(m, d)
            worst = max(worst, float(np.linalg.norm(d.site_xpos[st] - tip[i])))
        tol = 1e-4 * float(rm.geometry.length) + 1e-7
        if worst > tol:
            msg = (f"{path}: the replayed tip is {worst * 1e3:.3g} mm off the recorded one (was the run made with "
                   f"this spec and the same --set overrides?)")
            if exact:
                raise InputError(msg)
            notes.append(msg)
    return Motion(t=t, qpos=q, notes=notes)


def _turn_about_z(r0, r) -> np.ndarray:
    r = np.atleast_2d(r)
    ang = np.arctan2(r0[0] * r[:, 1] - r0[1] * r[:, 0], r0[0] * r[:, 0] + r0[1] * r[:, 1])
    return np.unwrap(ang)


def _min_turn(a, b) -> np.ndarray:
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = np.cross(a, b)
    w = 1.0 + float(a @ b)
    if w < 1e-12:
        perp = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        q = np.concatenate([[0.0], perp / np.linalg.norm(perp)])
    else:
        q = np.concatenate([[w], c])
    return q / np.linalg.norm(q)


def _quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def vehicle_motion(vm, *, mode: str = "straight", duration: float = 2.0, fraction: float = 1.0,
                   sample_rate: float = 30.0) -> tuple:
    """(model, :class:`Motion`) of the four-flagella vehicle (:mod:`prb_swim.systems.flagellum.vehicle`) run in
    ``mode`` for ``duration`` s at ``fraction`` of the motors' full speed, with the full state sampled at
    ``sample_rate`` Hz (the vehicle's own run records the shell and the motors only).

    Stepped by the vehicle's own loop (:func:`prb_swim.systems.flagellum.vehicle.run_states`, on
    :mod:`prb_swim.engine.stepping`): a divergence raises :class:`~prb_swim.core.errors.SimulationDiverged`
    naming the time and the warning."""
    m, t, q = run_states(vm, mode, duration, fraction, sample_rate)
    return m, Motion(t=np.asarray(t, float), qpos=np.asarray(q, float))


def tip_positions(model: mujoco.MjModel, motion: Motion) -> np.ndarray:
    """(T, 3) [m] world position of ``site_tip`` at each sample of ``motion`` (kinematics only)."""
    d = mujoco.MjData(model)
    st = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
    if st < 0:
        raise InputError("the model has no site_tip")
    tips = []
    for qk in motion.qpos:
        d.qpos[:] = qk
        mujoco.mj_kinematics(model, d)
        tips.append(d.site_xpos[st].copy())
    return np.array(tips).reshape(-1, 3)


@dataclass
class SpecMotion:
    """What :func:`motion_of_spec` made: ``model`` (the system's built model: a RodModel, or a
    VehicleModel whose ``model`` is the one stepped), its ``motion``, and the ``system`` name."""

    model: object
    motion: Motion
    system: str


def _rod_motion(system, spec_path, overrides, *, run, duration, start, sample_rate, mode):
    rm = system.build(spec_path, overrides)
    if run:
        return SpecMotion(rm, motion_from_run(rm, run), system.name)
    duration = duration if duration is not None else rm.spec.simulation.duration
    traj = simulate(rm, start + duration, sample_rate=sample_rate)
    return SpecMotion(rm, as_motion(traj), system.name)


def _vehicle_motion(system, spec_path, overrides, *, run, duration, start, sample_rate, mode):
    if run:
        raise InputError("--run: vehicle runs record the shell and motors only; render the spec instead")
    vm = system.build(spec_path, overrides)
    model, motion = vehicle_motion(vm, mode=mode, duration=duration or 2.0, sample_rate=sample_rate)
    return SpecMotion(dataclasses.replace(vm, model=model), motion, system.name)


def _swimmer_motion(system, spec_path, overrides, *, run, duration, start, sample_rate, mode):
    if run:
        raise InputError("--run: render a microswimmer from its spec")
    result = run_point(load_swimmer(spec_path, overrides), "slider")
    rm = system.build(spec_path, overrides)             # the slider model the run was made on
    motion = as_motion(result.traj)
    motion.notes.append(f"microswimmer: {system.units or 'MuJoCo units are mm, mg and s'}")
    return SpecMotion(rm, motion, system.name)


#: How a video's motion is made for each system of :mod:`prb_swim.systems.registry` (by name); a
#: system not named here is treated as a rod.
MOTIONS = {"rod": _rod_motion, "vehicle": _vehicle_motion, "microswimmer": _swimmer_motion}


def motion_of_spec(spec_path, overrides=(), *, run=None, duration=None, start: float = 0.0,
                   sample_rate: float = 30.0, mode: str = "straight") -> SpecMotion:
    """The model and motion a video of the spec at ``spec_path`` shows (module docstring).

    Args:
        overrides: dotted ``KEY=VALUE`` overrides of the spec.
        run: a ``prb-swim simulate`` CSV to replay instead of simulating (rod specs only).
        duration: simulated seconds after ``start`` [s] (default: the spec's; 2 s for a vehicle).
        sample_rate: samples per simulated second [Hz] (the video's fps x slowdown).
        mode: the vehicle's run mode (straight, steer or hold).
    """
    system = registry.system_of(spec_path)
    make = MOTIONS.get(system.name, _rod_motion)
    return make(system, spec_path, overrides, run=run, duration=duration, start=start, sample_rate=sample_rate,
                mode=mode)
