"""Domain ``spine``: the bistable spine of ``models/bistable_spine.toml`` on its gantry.

Task ``swim``: the action is the servo's angle command [rad] (clipped to +-2.2 rad; the paper's gait
is 115 deg at 0.5 Hz); the reward is the head's forward speed [m/s] (the nose points along world
-x; the gantry has no yaw). The paper's setting (MuJoCo's native fluid), 6 links with the spec's
joint constants scaled by 6/10 (the same continuum), 1e-4 s physics steps, 20 ms control steps.
Episodes start at rest in the buckled equilibrium (:func:`prb_swim.systems.spine.equilibrium`) on a
random side, the servo where that shape holds it.
"""
from __future__ import annotations

import os

from dm_control.utils import containers

from prb_swim.core.io import REPO_DIR
from prb_swim.envs.base import SwimPhysics, SwimTask, make_environment
from prb_swim.systems import registry
from prb_swim.systems.spine import equilibrium

__all__ = ["SUITE", "SPEC", "OVERRIDES", "Physics", "Swim", "swim"]

SUITE = containers.TaggedTasks()
SPEC = os.path.join(REPO_DIR, "models", "bistable_spine.toml")
LINKS = 6
OVERRIDES = (f"rod.links={LINKS}", f"rod.stiffness={0.8764 * LINKS / 10!r}",
             f"rod.joint_damping={0.0004511 * LINKS / 10!r}",
             f"simulation.initial_joint_angles=[{', '.join(['0.0'] * LINKS)}]")
CONTROL_TIMESTEP = 0.02       # s
TIME_LIMIT = 6.0              # s


class Physics(SwimPhysics):
    """The spine's physics (forward = world -x)."""


def physics(overrides=()) -> Physics:
    rm = registry.system_of(SPEC).build(SPEC, list(OVERRIDES) + list(overrides))
    return Physics.from_rod_model(rm, forward=(-1.0, 0.0, 0.0))


class Swim(SwimTask):
    """Swim forward. The two rest shapes are computed once per task (they depend on the model only)."""

    def __init__(self, random=None):
        super().__init__(-2.2, 2.2, random=random)
        self._rest = {}

    def initialize_episode(self, physics):
        side = 1 if self.random.uniform() < 0.5 else -1
        if side not in self._rest:
            self._rest[side] = equilibrium(physics.rod_model, side)
        eq = self._rest[side]
        physics.data.qpos[physics.rod_model.joint_qpos()] = eq.joint_angles
        physics.data.qpos[physics.ids.mq] = eq.motor_angle
        physics.data.ctrl[:] = eq.motor_angle
        super().initialize_episode(physics)

    def extra_observations(self, physics):
        return {"tip_position": physics.tip_position()}

    def get_reward(self, physics):
        return physics.head_speed()


@SUITE.add("benchmarking")
def swim(time_limit=TIME_LIMIT, random=None, environment_kwargs=None, overrides=()):
    """The spine/swim environment; ``overrides`` are extra spec ``KEY=VALUE`` settings."""
    return make_environment(physics(overrides), Swim(random=random), time_limit, CONTROL_TIMESTEP,
                            environment_kwargs)
