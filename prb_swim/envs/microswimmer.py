"""Domain ``microswimmer``: 002's one-point-actuated microswimmer (``models/microswimmer.toml``).

Task ``swim``: the action is the DC motor's voltage [V] (clipped to the spec's voltage limit); the
motor's torque is ``k_t V / R`` with its back-EMF damping ``k_t k_e / R`` in the hinge (the
quasi-static armature of :func:`prb_swim.systems.microswimmer.swimmer.rod_spec`). The reward is the
forward speed per power: ``v / (1 + P / P_REF)`` with ``v`` the head's speed along world -x
[mm/s] and ``P`` the electrical power ``V i`` [W] (``P_REF`` = 1 mW), so speed bought with less
power scores higher. The head slides along x; 6 tail joints; model units mm, mg, s; 1e-5 s physics
steps, 0.2 ms control steps (100 per 50 Hz cycle).
"""
from __future__ import annotations

import os

import numpy as np
from dm_control.utils import containers

from prb_swim.core.io import REPO_DIR
from prb_swim.envs.base import SwimPhysics, SwimTask, make_environment
from prb_swim.systems import registry
from prb_swim.systems.microswimmer import swimmer

__all__ = ["SUITE", "SPEC", "OVERRIDES", "P_REF", "Physics", "Swim", "swim"]

SUITE = containers.TaggedTasks()
SPEC = os.path.join(REPO_DIR, "models", "microswimmer.toml")
OVERRIDES = ("tail.joints=6",)
CONTROL_TIMESTEP = 2e-4       # s
TIME_LIMIT = 0.1              # s (5 cycles at 50 Hz)
P_REF = 1e-3                  # W


class Physics(SwimPhysics):
    """The microswimmer's physics; :attr:`motor` is its :class:`~prb_swim.engine.dcmotor.DCMotor`."""

    voltage = 0.0

    def current(self) -> float:
        """Armature current [A] (quasi-static: the inductance's time constant is 3 us)."""
        mot = self.motor
        return (self.voltage - mot.back_emf_constant * float(self.data.qvel[self.ids.mv])) / mot.resistance

    def electrical_power(self) -> float:
        return self.voltage * self.current()


def physics(overrides=()) -> Physics:
    sw = swimmer.load_swimmer(SPEC, list(OVERRIDES) + list(overrides))
    p = Physics.from_rod_model(registry.system_of(SPEC).build(sw), forward=(-1.0, 0.0, 0.0))
    p.motor = swimmer.design(sw)[0]
    return p


class Swim(SwimTask):
    """Swim efficiently. Episodes start straight at rest, rod joints perturbed by U(-0.01, 0.01) rad."""

    def __init__(self, voltage_limit: float, random=None):
        super().__init__(-voltage_limit, voltage_limit, random=random)

    def initialize_episode(self, physics):
        qadr = physics.rod_model.joint_qpos()
        physics.data.qpos[qadr] = self.random.uniform(-0.01, 0.01, len(qadr))
        physics.voltage = 0.0
        super().initialize_episode(physics)

    def actuator(self, command, physics):
        physics.voltage = float(command[0])
        mot = physics.motor
        return np.array([mot.torque_constant * physics.voltage / mot.resistance / swimmer.UT])

    def extra_observations(self, physics):
        return {"motor_electric": np.array([physics.voltage, physics.current()])}

    def get_reward(self, physics):
        return physics.head_speed() / (1.0 + max(physics.electrical_power(), 0.0) / P_REF)


@SUITE.add("benchmarking")
def swim(time_limit=TIME_LIMIT, random=None, environment_kwargs=None, overrides=()):
    """The microswimmer/swim environment; ``overrides`` are extra spec ``KEY=VALUE`` settings."""
    p = physics(overrides)
    return make_environment(p, Swim(p.motor.voltage_limit, random=random), time_limit, CONTROL_TIMESTEP,
                            environment_kwargs)
