"""Layer 4, envs: the swimmers as dm_control reinforcement-learning tasks (issue 16).

dm_control's suite conventions::

    >>> from prb_swim import envs
    >>> env = envs.load("spine", "swim", task_kwargs={"random": 0})
    >>> ts = env.reset()
    >>> ts = env.step([0.5])

:data:`ALL_TASKS` lists the ``(domain, task)`` pairs; :func:`load` returns a
:class:`dm_control.rl.control.Environment`. ``task_kwargs={"random": seed}`` seeds everything (the
episode's random start and the vehicle's target heading). Each physics is a
:class:`~prb_swim.envs.base.FluidPhysics` (:class:`~prb_swim.envs.base.SwimPhysics` for the rods) built from the
shipped spec with our fluid forces installed only while it steps (see docs/envs.md).
"""
from __future__ import annotations

from prb_swim.envs import flagellum, microswimmer, spine, strip
from prb_swim.envs.base import FluidPhysics, SwimPhysics, SwimTask

__all__ = ["ALL_TASKS", "DOMAINS", "load", "FluidPhysics", "SwimPhysics", "SwimTask"]

DOMAINS = {"strip": strip, "spine": spine, "microswimmer": microswimmer, "flagellum": flagellum}

#: Every (domain, task) pair.
ALL_TASKS = tuple((name, task) for name, mod in DOMAINS.items() for task in mod.SUITE)


def load(domain: str, task: str, task_kwargs=None, environment_kwargs=None):
    """The environment ``domain/task`` (``KeyError``-free: ``ValueError`` naming the known tasks).

    ``task_kwargs``: keyword arguments of the task's constructor (``random``: a seed or a
    ``numpy.random.RandomState``; ``time_limit`` [s]; ``overrides``: extra spec ``KEY=VALUE``).
    ``environment_kwargs``: passed to :class:`dm_control.rl.control.Environment`."""
    if (domain, task) not in ALL_TASKS:
        known = ", ".join(f"{d}/{t}" for d, t in ALL_TASKS)
        raise ValueError(f"unknown task {domain}/{task} (one of {known})")
    kwargs = dict(task_kwargs or {})
    if environment_kwargs is not None:
        kwargs["environment_kwargs"] = environment_kwargs
    return DOMAINS[domain].SUITE[task](**kwargs)
