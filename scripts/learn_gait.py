"""Learn an open-loop gait for a prb_swim.envs task with the cross-entropy method (numpy only).

    python scripts/learn_gait.py [--task spine/swim] [--iterations 6] [--population 10] [--elite 3]
                                 [--seed 0] [--time-limit S]
    python scripts/learn_gait.py --bench [--bench-steps 200]     # control steps per second per task

The gait is ``command(t) = offset + amplitude * sin(2 pi frequency t)``, clipped to the action
bounds; its parameters are searched in a box per task (below). Each iteration samples
``--population`` gaits from a Gaussian, runs one episode each (the same seed for all, so gaits are
compared on the same start), and refits the Gaussian to the ``--elite`` best. It prints, per
iteration, the population's mean episode reward (mean reward per control step) and the best gait so
far. See docs/envs.md for a run.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from prb_swim import envs  # noqa: E402

#: task -> (names, lower bounds, upper bounds, initial mean) of the gait parameters
BOXES = {
    "spine/swim": (("amplitude [rad]", "frequency [Hz]", "offset [rad]"),
                   np.array([0.2, 0.1, -0.5]), np.array([2.2, 2.0, 0.5]), np.array([1.0, 1.0, 0.0])),
    "strip/thrust": (("amplitude [rad]", "frequency [Hz]", "offset [rad]"),
                     np.array([0.05, 0.2, -0.3]), np.array([1.0, 4.0, 0.3]), np.array([0.3, 1.0, 0.0])),
    "microswimmer/swim": (("amplitude [V]", "frequency [Hz]", "offset [V]"),
                          np.array([0.2, 5.0, -1.0]), np.array([4.5, 150.0, 1.0]), np.array([2.0, 50.0, 0.0])),
}


def episode(env, params) -> float:
    """Mean reward per control step of one episode of the gait ``params`` (amplitude, frequency, offset)."""
    amplitude, frequency, offset = params
    ts = env.reset()
    total, n = 0.0, 0
    while not ts.last():
        t = env.physics.data.time
        ts = env.step(np.array([offset + amplitude * np.sin(2 * np.pi * frequency * t)]))
        total += ts.reward
        n += 1
    return total / max(n, 1)


def cem(task: str, iterations: int, population: int, elite: int, seed: int, time_limit=None):
    domain, name = task.split("/")
    kwargs = {"random": seed}
    if time_limit is not None:
        kwargs["time_limit"] = time_limit
    env = envs.load(domain, name, task_kwargs=kwargs)
    names, lo, hi, mean = BOXES[task]
    std = 0.3 * (hi - lo)
    rng = np.random.default_rng(seed)
    best, best_r = mean.copy(), -np.inf
    print(f"CEM on {task}: {iterations} iterations x {population} episodes "
          f"({env._step_limit * env.control_timestep():g} s each), elite {elite}, seed {seed}")
    print(f"{'iter':>4} {'mean reward':>12} {'elite mean':>11} {'best':>11}   best gait ({', '.join(names)})")
    for it in range(iterations):
        pop = np.clip(rng.normal(mean, std, size=(population, len(mean))), lo, hi)
        if it == 0:
            pop[0] = mean                     # the starting gait is scored too
        rewards = np.array([episode(env, p) for p in pop])
        order = np.argsort(rewards)[::-1]
        el = pop[order[:elite]]
        mean, std = el.mean(axis=0), np.maximum(el.std(axis=0), 0.02 * (hi - lo))
        if rewards[order[0]] > best_r:
            best_r, best = float(rewards[order[0]]), pop[order[0]].copy()
        print(f"{it:>4} {rewards.mean():>12.5g} {rewards[order[:elite]].mean():>11.5g} {best_r:>11.5g}   "
              + ", ".join(f"{v:.3g}" for v in best), flush=True)
    return best, best_r


def bench(steps: int) -> None:
    """Control steps per second (wall) per task, sinusoidal actions, episodes restarted as needed."""
    print(f"{'task':<20} {'control dt [s]':>14} {'sub-steps':>9} {'steps/s':>9} {'sim s / wall s':>14}")
    for domain, task in envs.ALL_TASKS:
        env = envs.load(domain, task, task_kwargs={"random": 0})
        spec = env.action_spec()
        ts = env.reset()
        t0 = time.perf_counter()
        for k in range(steps):
            if ts.last():
                ts = env.reset()
            ts = env.step(0.5 * spec.maximum * np.sin(0.3 * k))
        wall = time.perf_counter() - t0
        dt = env.control_timestep()
        print(f"{domain + '/' + task:<20} {dt:>14.3g} {env._n_sub_steps:>9d} {steps / wall:>9.0f} "
              f"{steps * dt / wall:>14.3g}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="spine/swim", choices=sorted(BOXES))
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--population", type=int, default=10)
    ap.add_argument("--elite", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=None, help="episode length [s] (default: the task's)")
    ap.add_argument("--bench", action="store_true", help="measure control steps per second per task")
    ap.add_argument("--bench-steps", type=int, default=200)
    args = ap.parse_args(argv)
    if args.bench:
        bench(args.bench_steps)
        return 0
    cem(args.task, args.iterations, args.population, args.elite, args.seed, args.time_limit)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
