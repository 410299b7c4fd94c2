"""Domain ``flagellum``: 001's untethered four-flagella vehicle (``models/flagellum_vehicle.toml``).

Task ``vehicle-heading``: the action is the four motor speed commands [rad/s] (the modules' velocity
servos, in the spec's module order, each clipped to +-omega_max = 51 r/min); a target heading is
drawn per episode, U(-90, 90) deg from the start's nose (world +x) in the horizontal plane, and the
target position lies :data:`TARGET_DISTANCE` (0.7 m, 001's run) from the start along it. The reward is
the shell's progress toward the target position: its horizontal velocity along the direction from the
shell to the target [m/s] (so heading toward the target pays, and swimming past it does not). The
observations carry the target heading, the heading error and the target's offset from the shell. Filaments
of 6 links, 1e-4 s physics steps, 20 ms control steps.

The fluid forces are the vehicle's own (:func:`prb_swim.systems.flagellum.vehicle.prepare_run` in the
``straight`` mode at omega_max): the filaments' C_D and C_L are 001 Table II's at full speed, with
C_L's sign following each module's spec direction. Slower or reversed commands keep those
coefficients (an approximation: Table II covers 0.75-1.0 of omega_max in one sense).
"""
from __future__ import annotations

import collections
import math
import os

import mujoco
import numpy as np
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from prb_swim.core.io import REPO_DIR
from prb_swim.envs.base import FluidPhysics, make_environment
from prb_swim.systems import registry
from prb_swim.systems.flagellum import vehicle
from prb_swim.systems.flagellum.module import OMEGA_MAX

__all__ = ["SUITE", "SPEC", "OVERRIDES", "Physics", "VehicleHeading", "vehicle_heading"]

SUITE = containers.TaggedTasks()
SPEC = os.path.join(REPO_DIR, "models", "flagellum_vehicle.toml")
OVERRIDES = ("filament_links=6",)
CONTROL_TIMESTEP = 0.02       # s
TIME_LIMIT = 10.0             # s


class Physics(FluidPhysics):
    """The vehicle's physics. Queries (world frame, SI): :meth:`shell_pose` (7,), :meth:`shell_velocity`
    (6,) linear then angular, :meth:`heading` [rad] the nose's yaw, :meth:`motor_angles`,
    :meth:`motor_speeds` (4,) [rad, rad/s], :meth:`joint_angles`/:meth:`joint_velocities` (every
    joint but the shell's free joint)."""

    @classmethod
    def from_vehicle(cls, vm) -> "Physics":
        m, forces, q0, _running, targets, _bal = vehicle.prepare_run(vm, "straight", 1.0)
        p = cls.from_forces(m, forces)
        p.vm = vm
        p.root = int(m.joint("root").qposadr[0])
        p.root_dof = int(m.joint("root").dofadr[0])
        p.motor_qadr = np.array([mod.motor_qadr for mod in vm.modules])
        p.motor_dof = np.array([mod.motor_dof for mod in vm.modules])
        p.actuators = np.array([mod.actuator for mod in vm.modules])
        p.q0 = np.asarray(q0, float)
        return p

    def shell_pose(self) -> np.ndarray:
        return self.data.qpos[self.root:self.root + 7].copy()

    def shell_velocity(self) -> np.ndarray:
        v = np.zeros(6)
        mujoco.mj_objectVelocity(self.model.ptr, self.data.ptr, mujoco.mjtObj.mjOBJ_BODY, self.vm.shell_id, v, 0)
        return np.concatenate([v[3:], v[:3]])

    def heading(self) -> float:
        R = self.data.xmat[self.vm.shell_id].reshape(3, 3)
        return math.atan2(R[1, 0], R[0, 0])

    def motor_angles(self) -> np.ndarray:
        return self.data.qpos[self.motor_qadr].copy()

    def motor_speeds(self) -> np.ndarray:
        return self.data.qvel[self.motor_dof].copy()

    def joint_angles(self) -> np.ndarray:
        keep = np.ones(self.model.nq, bool)
        keep[self.root:self.root + 7] = False
        return self.data.qpos[keep].copy()

    def joint_velocities(self) -> np.ndarray:
        keep = np.ones(self.model.nv, bool)
        keep[self.root_dof:self.root_dof + 6] = False
        return self.data.qvel[keep].copy()


def physics(overrides=()) -> Physics:
    vm = registry.system_of(SPEC).build(SPEC, list(OVERRIDES) + list(overrides))
    return Physics.from_vehicle(vm)


def wrap(angle: float) -> float:
    """``angle`` [rad] wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


#: Distance of the target position from the start [m] (001's vehicle covered 0.70 m).
TARGET_DISTANCE = 0.7


class VehicleHeading(base.Task):
    """Swim toward a heading and a position drawn per episode (both in the observations)."""

    def __init__(self, random=None):
        super().__init__(random=random)
        self.target = 0.0
        self.goal = np.zeros(2)

    def initialize_episode(self, physics):
        self.target = float(self.random.uniform(-0.5 * math.pi, 0.5 * math.pi))
        physics.data.qpos[physics.motor_qadr] = physics.q0
        physics.data.ctrl[:] = 0.0
        super().initialize_episode(physics)
        start = physics.shell_pose()[:2]
        self.goal = start + TARGET_DISTANCE * np.array([math.cos(self.target), math.sin(self.target)])

    def action_spec(self, physics):
        n = len(physics.actuators)
        return specs.BoundedArray((n,), np.float64, np.full(n, -OMEGA_MAX), np.full(n, OMEGA_MAX),
                                  name="motor_speeds")

    def before_step(self, action, physics):
        physics.data.ctrl[physics.actuators] = np.clip(np.asarray(action, float), -OMEGA_MAX, OMEGA_MAX)

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        obs["joint_angles"] = physics.joint_angles()
        obs["joint_velocities"] = physics.joint_velocities()
        obs["head_pose"] = physics.shell_pose()
        obs["head_velocity"] = physics.shell_velocity()
        obs["motor"] = np.concatenate([physics.motor_angles(), physics.motor_speeds(),
                                       physics.data.actuator_force[physics.actuators]])
        offset = self.goal - physics.shell_pose()[:2]
        obs["target"] = np.array([math.cos(self.target), math.sin(self.target),
                                  wrap(physics.heading() - self.target), offset[0], offset[1]])
        return obs

    def get_reward(self, physics):
        offset = self.goal - physics.shell_pose()[:2]
        dist = float(np.linalg.norm(offset))
        toward = offset / dist if dist > 1e-9 else np.array([math.cos(self.target), math.sin(self.target)])
        return float(physics.shell_velocity()[:2] @ toward)


def vehicle_heading(time_limit=TIME_LIMIT, random=None, environment_kwargs=None, overrides=()):
    """The flagellum/vehicle-heading environment; ``overrides`` are extra spec ``KEY=VALUE`` settings."""
    return make_environment(physics(overrides), VehicleHeading(random=random), time_limit, CONTROL_TIMESTEP,
                            environment_kwargs)


vehicle_heading.__name__ = "vehicle-heading"      # the suite's task name
SUITE.add("benchmarking")(vehicle_heading)
