"""prb_swim.envs: dm_env conformance for every task, seeded reproducibility, and fluids kept apart."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import unittest  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from dm_env import test_utils  # noqa: E402

from prb_swim import envs  # noqa: E402
from prb_swim.core.errors import SimulationDiverged  # noqa: E402
from prb_swim.engine.simulate import simulate  # noqa: E402
from prb_swim.envs import strip  # noqa: E402
from prb_swim.systems import registry  # noqa: E402

# Short episodes: ten control steps each (three for the vehicle).
LIMITS = {("strip", "thrust"): 0.1, ("spine", "swim"): 0.2, ("microswimmer", "swim"): 0.002,
          ("flagellum", "vehicle-heading"): 0.06}


def short(domain, task, seed=0, **extra):
    return envs.load(domain, task, task_kwargs={"random": seed, "time_limit": LIMITS[(domain, task)], **extra})


def test_all_tasks_listed():
    assert len(envs.ALL_TASKS) >= 4
    assert len({d for d, _ in envs.ALL_TASKS}) >= 3
    assert set(LIMITS) == set(envs.ALL_TASKS)
    with pytest.raises(ValueError, match="unknown task"):
        envs.load("strip", "nope")


class StripConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return short("strip", "thrust")


class SpineConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return short("spine", "swim")


class VehicleConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return short("flagellum", "vehicle-heading")


class MicroswimmerConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return short("microswimmer", "swim")


def rollout(env, n=None, seed=1):
    """Observations and rewards of one episode under a fixed random action sequence."""
    rng = np.random.RandomState(seed)
    spec = env.action_spec()
    ts = env.reset()
    obs, rew = [np.concatenate([v.ravel() for v in ts.observation.values()])], []
    while not ts.last() and (n is None or len(rew) < n):
        ts = env.step(rng.uniform(spec.minimum, spec.maximum))
        obs.append(np.concatenate([v.ravel() for v in ts.observation.values()]))
        rew.append(ts.reward)
    return np.array(obs), np.array(rew)


@pytest.mark.parametrize("domain,task", sorted(LIMITS))
def test_seeded_reproducible(domain, task):
    o1, r1 = rollout(short(domain, task, seed=3))
    o2, r2 = rollout(short(domain, task, seed=3))
    assert np.all(np.isfinite(o1)) and np.all(np.isfinite(r1))
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    o3, _ = rollout(short(domain, task, seed=4))
    if domain != "spine" or not np.array_equal(o1[0], o3[0]):   # the spine's seed picks one of two sides
        assert not np.array_equal(o1, o3)


def interleaved(makers, n=8):
    """Episodes of the environments ``makers`` build, stepped in turn, and each alone."""
    alone = [rollout(make(), n=n)[0] for make in makers]
    envs_ = [make() for make in makers]
    rngs = [np.random.RandomState(1) for _ in envs_]
    out = [[np.concatenate([v.ravel() for v in e.reset().observation.values()])] for e in envs_]
    for _ in range(n):
        for k, env in enumerate(envs_):
            spec = env.action_spec()
            ts = env.step(rngs[k].uniform(spec.minimum, spec.maximum))
            out[k].append(np.concatenate([v.ravel() for v in ts.observation.values()]))
    return [np.array(o) for o in out], alone


def test_fluids_kept_apart():
    """Two strips, in water and with the drag coefficient doubled, stepped in turn, each follow
    exactly the trajectory they follow alone; and the fluids do differ."""
    together, alone = interleaved([lambda: short("strip", "thrust"),
                                   lambda: short("strip", "thrust", overrides=("environment.fluid.cd=2.2",))])
    for k in (0, 1):
        assert np.array_equal(together[k], alone[k])
    assert not np.array_equal(alone[0], alone[1])


def test_domains_kept_apart():
    """Every domain with a fluid callback (strip, microswimmer, vehicle) stepped in turn."""
    together, alone = interleaved([lambda: short("strip", "thrust"), lambda: short("microswimmer", "swim"),
                                   lambda: short("flagellum", "vehicle-heading")], n=3)
    for a, b in zip(together, alone):
        assert np.array_equal(a, b)

def test_named_queries():
    env = short("strip", "thrust")
    env.reset()
    p = env.physics
    assert p.tip_position().shape == (3,) and p.head_pose().shape == (7,)
    assert np.isfinite(p.head_speed()) and np.isfinite(p.thrust())



def test_strip_steps_like_simulate():
    """The environment's physics (its fluid forces, its sub-steps) follows prb_swim.simulate given
    the same start and the same piecewise-constant servo command: the fluid is really on."""
    env = short("strip", "thrust", seed=5)
    ts = env.reset()
    q0 = ts.observation["joint_angles"]
    n_sub, dt = env._n_sub_steps, env.physics.timestep()
    actions = np.linspace(-0.6, 0.6, 10)
    tips = [ts.observation["tip_position"]]
    for a in actions:
        tips.append(env.step([a]).observation["tip_position"])
    rm = registry.system_of(strip.SPEC).build(strip.SPEC, list(strip.OVERRIDES))
    traj = simulate(rm, len(actions) * n_sub * dt, initial_joint_angles=q0, sample_rate=1.0 / (n_sub * dt),
                    control=lambda t: [actions[min(int(round(t / dt)) // n_sub, len(actions) - 1)]])
    np.testing.assert_allclose(traj.tip_pos, np.array(tips), rtol=0, atol=1e-12)


def test_divergence_is_raised_by_the_guard():
    env = envs.load("strip", "thrust", task_kwargs={"random": 0, "overrides": ("simulation.timestep=5e-3",)})
    env.reset()
    with pytest.raises(SimulationDiverged, match="smaller timestep"):
        for k in range(100):
            env.step([1.0 if k % 2 else -1.0])
