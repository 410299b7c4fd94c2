"""The shared pieces of the swimmer tasks: a dm_control ``Physics`` with our fluid forces and the
divergence rule, and a ``Task`` base with the common observations.

:class:`SwimPhysics` is built from a :class:`~prb_swim.engine.build.RodModel` (the registry's builder
output). Its fluid forces (:func:`prb_swim.engine.hydro.runtime`) are installed only while *this*
physics steps or runs forward (:func:`prb_swim.engine.hydro.installed`), and the callback only acts
on this physics' own ``MjModel``; so two environments with different fluids stepped in turn in one
process never see each other's forces. Each control step's sub-steps run through
:func:`prb_swim.engine.stepping.advance` under a :class:`~prb_swim.engine.stepping.Guard` (the one
divergence rule; raises :class:`~prb_swim.core.errors.SimulationDiverged`). :class:`FluidPhysics` is
the same for any model with its forces (the vehicle's).
"""
from __future__ import annotations

import collections

import mujoco
import numpy as np
from dm_control.mujoco import engine, wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from prb_swim.engine import hydro
from prb_swim.engine.build import RodModel
from prb_swim.engine.simulate import RodIds
from prb_swim.engine.stepping import Guard, advance, warnings_to

__all__ = ["FluidPhysics", "SwimPhysics", "SwimTask", "make_environment"]


class FluidPhysics(engine.Physics):
    """A dm_control physics whose fluid forces (a :class:`~prb_swim.engine.hydro.FluidForces` of its
    own ``MjModel``, or None) are on only while it steps or runs forward, with the divergence rule.
    Make it with :meth:`from_forces`."""

    forces = None
    guard = None

    @classmethod
    def from_forces(cls, model: mujoco.MjModel, forces) -> "FluidPhysics":
        """The physics of ``model`` (stepped as is: the very object ``forces`` was made for)."""
        physics = cls.from_model(wrapper.MjModel(model))
        physics.forces = forces
        return physics

    def _guard(self) -> Guard:
        if self.guard is None:
            self.guard = Guard(self.model.ptr, self.data.ptr)
        return self.guard

    def after_reset(self):
        self.guard = None                      # mj_resetData zeroed MuJoCo's warning counters
        super().after_reset()

    def forward(self):
        with hydro.installed(self.forces):
            mujoco.mj_forward(self.model.ptr, self.data.ptr)

    def step(self, nstep: int = 1) -> None:
        """``nstep`` MuJoCo steps with this physics' fluid forces (:func:`prb_swim.engine.stepping.advance`,
        the guard checking after the last: MuJoCo's warning counters and a reset are seen there even
        when they happened earlier); then a forward pass so positions, sensors and fluid wrenches
        describe the new state."""
        m, d = self.model.ptr, self.data.ptr
        guard = self._guard()
        with hydro.installed(self.forces), warnings_to(guard.messages.append):
            advance(m, d, nstep, guard=guard, check_every=nstep)
            mujoco.mj_forward(m, d)


class SwimPhysics(FluidPhysics):
    """A dm_control physics of one built rod model, with its fluid forces and the divergence rule.

    Make it with :meth:`from_rod_model`. Named queries (world frame, model units: SI, or mm / mg / s
    for the microswimmer): :meth:`joint_angles`, :meth:`joint_velocities` (N,) [rad, rad/s];
    :meth:`head_pose` (7,) position and quaternion (w, x, y, z); :meth:`head_velocity` (6,) linear
    then angular; :meth:`head_speed` along :attr:`forward_axis` [m/s]; :meth:`tip_position` (3,);
    :meth:`motor_state` (3,) angle [rad], speed [rad/s], torque [N m]; :meth:`base_force` (3,) [N] the
    force the rod exerts on its holder (fluid loads included).
    """

    @classmethod
    def from_rod_model(cls, rm: RodModel, forward=(1.0, 0.0, 0.0)) -> "SwimPhysics":
        rt, forces = hydro.runtime(rm)
        physics = cls.from_forces(rt.model, forces)
        physics.rod_model = rt
        physics.ids = RodIds(rt)
        physics.forward_axis = np.asarray(forward, float)
        return physics

    # ------------------------------------------------------------------------ named queries
    def joint_angles(self) -> np.ndarray:
        return self.data.qpos[self.rod_model.joint_qpos()].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.rod_model.joint_dof()].copy()

    def head_pose(self) -> np.ndarray:
        c = self.ids.carrier
        return np.concatenate([self.data.xpos[c], self.data.xquat[c]])

    def head_velocity(self) -> np.ndarray:
        """(6,) linear [m/s] then angular [rad/s] velocity of the head, world frame."""
        v = np.zeros(6)
        mujoco.mj_objectVelocity(self.model.ptr, self.data.ptr, mujoco.mjtObj.mjOBJ_BODY, self.ids.carrier,
                                 v, 0)
        return np.concatenate([v[3:], v[:3]])

    def head_speed(self) -> float:
        return float(self.head_velocity()[:3] @ self.forward_axis)

    def tip_position(self) -> np.ndarray:
        return self.named.data.site_xpos["site_tip"].copy()

    def motor_state(self) -> np.ndarray:
        ids = self.ids
        if not ids.has_motor:
            return np.zeros(3)
        d = self.data
        return np.array([d.qpos[ids.mq], d.qvel[ids.mv], d.actuator_force[0]])

    def motor_power(self) -> float:
        """Shaft power [W] = torque * speed."""
        _, w, tau = self.motor_state()
        return float(tau * w)

    def base_force(self) -> np.ndarray:
        """(3,) force the rod exerts on its holder, world frame (as the Trajectory's base_force)."""
        ids, d, m = self.ids, self.data, self.model.ptr
        R = d.site_xmat[ids.site].reshape(3, 3)
        f_int = R @ d.sensordata[ids.fadr:ids.fadr + 3]
        hf = np.zeros(3)
        gc = m.body_gravcomp[ids.subtree] * m.body_mass[ids.subtree]
        if np.any(gc):
            hf += -np.outer(gc, m.opt.gravity).sum(axis=0)
        if self.forces is not None:
            hf += self.forces.wrench[ids.subtree].sum(axis=0)[3:]
        return hf - f_int


class SwimTask(base.Task):
    """A task on a :class:`SwimPhysics`: the action is the actuator command, clipped to
    ``[lower, upper]``; observations joint angles and velocities, head pose and velocity, motor
    state (and :meth:`extra_observations`)."""

    def __init__(self, lower: float, upper: float, random=None):
        self.lower, self.upper = float(lower), float(upper)
        super().__init__(random=random)

    def action_spec(self, physics):
        return specs.BoundedArray((1,), np.float64, [self.lower], [self.upper], name="command")

    def command(self, action) -> np.ndarray:
        return np.clip(np.asarray(action, float), self.lower, self.upper)

    def before_step(self, action, physics):
        physics.data.ctrl[:] = self.actuator(self.command(action), physics)

    def actuator(self, command, physics):
        """The ``ctrl`` for a command (default: the command itself)."""
        return command

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        obs["joint_angles"] = physics.joint_angles()
        obs["joint_velocities"] = physics.joint_velocities()
        obs["head_pose"] = physics.head_pose()
        obs["head_velocity"] = physics.head_velocity()
        obs["motor"] = physics.motor_state()
        obs.update(self.extra_observations(physics))
        return obs

    def extra_observations(self, physics) -> dict:
        return {}


def make_environment(physics, task, time_limit, control_timestep, environment_kwargs=None):
    """A :class:`dm_control.rl.control.Environment` stepping ``control_timestep`` [s] per action."""
    n_sub = max(1, int(round(control_timestep / physics.timestep())))
    kwargs = dict(environment_kwargs or {})
    kwargs.setdefault("time_limit", time_limit)
    kwargs.setdefault("n_sub_steps", n_sub)
    return control.Environment(physics, task, **kwargs)
