"""Domain ``strip``: the flapping fiberglass strip of ``models/flapping_strip.toml`` on its servo.

Task ``thrust``: the action is the servo's angle command [rad] (clipped to +-1 rad); the reward is
the thrust, ``-base_force()[0]`` [N], the x force the strip pushes its clamp with (fluid loads
included), each control step; its sum over whole flap cycles is the cycle thrust. Drag fluid with
added mass (our callback), 6 links, 1e-4 s physics steps, 10 ms control steps.
"""
from __future__ import annotations

import os

from dm_control.utils import containers

from prb_swim.core.io import REPO_DIR
from prb_swim.envs.base import SwimPhysics, SwimTask, make_environment
from prb_swim.systems import registry

__all__ = ["SUITE", "SPEC", "OVERRIDES", "Physics", "Thrust", "thrust"]

SUITE = containers.TaggedTasks()
SPEC = os.path.join(REPO_DIR, "models", "flapping_strip.toml")
OVERRIDES = ("rod.links=6",)
CONTROL_TIMESTEP = 0.01       # s
TIME_LIMIT = 3.0              # s


class Physics(SwimPhysics):
    """The strip's physics: :meth:`thrust` [N] besides the shared queries."""

    def thrust(self) -> float:
        return float(-self.base_force()[0])


def physics(overrides=()) -> Physics:
    rm = registry.system_of(SPEC).build(SPEC, list(OVERRIDES) + list(overrides))
    return Physics.from_rod_model(rm)


class Thrust(SwimTask):
    """Flap for thrust. Episodes start from rest, every rod joint perturbed by U(-0.01, 0.01) rad."""

    def __init__(self, random=None):
        super().__init__(-1.0, 1.0, random=random)

    def initialize_episode(self, physics):
        qadr = physics.rod_model.joint_qpos()
        physics.data.qpos[qadr] = self.random.uniform(-0.01, 0.01, len(qadr))
        super().initialize_episode(physics)

    def extra_observations(self, physics):
        return {"tip_position": physics.tip_position(), "base_force": physics.base_force()}

    def get_reward(self, physics):
        return physics.thrust()


@SUITE.add("benchmarking")
def thrust(time_limit=TIME_LIMIT, random=None, environment_kwargs=None, overrides=()):
    """The strip/thrust environment; ``overrides`` are extra spec ``KEY=VALUE`` settings."""
    return make_environment(physics(overrides), Thrust(random=random), time_limit, CONTROL_TIMESTEP,
                            environment_kwargs)
