"""The batched executor: a rod sweep's points of one model structure stepped together.

Points whose models share one structure (they differ in values only: stiffness, damping, friction,
fluid coefficients, the motor's amplitude and frequency...) are simulated together by
:func:`prb_swim.engine.batch.simulate_batch` and reduced by :func:`prb_swim.systems.rod.rod_metrics`
(the serial ``rod`` evaluator's reduction). Systems the registry does not mark ``batchable``, and
points whose structure no other point shares (or rk4), run on the process executor; systems whose
evaluator steps natively without the GIL (the microswimmer) run their points together on threads of
this process (:func:`prb_swim.scale.executors.run_threads`).

- :func:`plan`: group the points into batches of one structure.
- :func:`evaluate`: one batch of points -> one (metrics, error, wall time) per point.
- :func:`run_batch`: the executor (batches on the one process pool with ``workers`` > 1).
"""
from __future__ import annotations

import math

from prb_swim.core.errors import PrbSwimError, one_line
from prb_swim.core.pool import Pool
from prb_swim.engine import implicit
from prb_swim.engine.batch import simulate_batch, structure_key
from prb_swim.engine.build import build
from prb_swim.engine.spec import load_spec, overrides_for
from prb_swim.scale import evaluators
from prb_swim.scale.designs import point_values
from prb_swim.scale.executors import run_process
from prb_swim.systems.rod import rod_metrics

__all__ = ["plan", "evaluate", "run_batch"]


def plan(base: str, values_list: list):
    """Group the points of a ``system = "rod"`` sweep into batches (``executor = "batch"``).

    Args:
        base: the base spec path. values_list: each point's overrides (dotted key -> value).

    Returns:
        (groups, errors, built): ``groups`` lists of indices into ``values_list`` whose models share
        one :func:`~prb_swim.engine.batch.structure_key`, duration and sample rate (a point that
        cannot be batched, rk4 or the implicit linear drag of :mod:`prb_swim.engine.implicit`, is a
        group of its own); ``errors`` {index: one-line error} for points
        whose spec or model is bad (the sweep records them as failed, as the serial evaluator would);
        ``built`` {index: RodModel} the models built here (reused by :func:`evaluate` in this process).
    """
    by_key: dict = {}
    errors, built = {}, {}
    for i, values in enumerate(values_list):
        try:
            rm = build(load_spec(base, overrides_for(values)))
        except PrbSwimError as exc:
            errors[i] = one_line(exc)
            continue
        sim = rm.spec.simulation
        if sim.integrator == "rk4" or implicit.applies(rm.spec):   # simulate()'s own stepping: no batch
            key = ("single", i)
        else:
            key = (structure_key(rm), sim.duration, sim.sample_rate)
        by_key.setdefault(key, []).append(i)
        built[i] = rm
    return list(by_key.values()), errors, built


def evaluate(base: str, values_list: list, *, chunk: int = 1, backend: str = "auto", built=None,
             threads: int = 1) -> list:
    """The batched ``rod`` evaluator: the points' models stepped together by
    :func:`~prb_swim.engine.batch.simulate_batch` and reduced by :func:`~prb_swim.systems.rod.rod_metrics`.

    Args:
        values_list: the points' overrides, all of one structure (see :func:`plan`).
        chunk, backend: as :func:`~prb_swim.engine.batch.simulate_batch`.
        built: the points' RodModels when already built (or None entries), else they are built here.
        threads: MuJoCo threads stepping the batch.

    Returns:
        One (metrics or None, error or None, wall time [s]) per point, as
        :func:`~prb_swim.scale.evaluators.run_point`: the batch's wall time is shared equally among
        its points.
    """
    t0 = evaluators.clock()
    n = len(values_list)
    out: list = [None] * n
    rms, idx = [], []
    for i, values in enumerate(values_list):
        rm = built[i] if built is not None and built[i] is not None else None
        if rm is None:
            try:
                rm = build(load_spec(base, overrides_for(values)))
            except PrbSwimError as exc:
                out[i] = (None, one_line(exc))
                continue
        rms.append(rm)
        idx.append(i)
    if rms:
        for i, rm, tr in zip(idx, rms, simulate_batch(rms, chunk=chunk, backend=backend, threads=threads)):
            if isinstance(tr, PrbSwimError):
                out[i] = (None, one_line(tr))
                continue
            try:
                out[i] = (rod_metrics(rm.spec, tr), None)
            except PrbSwimError as exc:
                out[i] = (None, one_line(exc))
    wall = (evaluators.clock() - t0) / max(n, 1)
    return [(raw, err, wall) for raw, err in out]


def _batch_task(args):
    """One batch of points on a pool worker (the models are rebuilt there):
    ``args`` = (base, values_list, chunk, backend, threads)."""
    base, values_list, chunk, backend, threads = args
    return evaluate(base, values_list, chunk=chunk, backend=backend, threads=threads)


def run_batch(sweep, base: str, points: list, todo: list, workers: int, done, note, *, chunk: int = 1,
              backend: str = "auto", batch_size: int | None = None, threads: int = 1) -> None:
    """The batch executor: the points of ``todo`` of one model structure in batches, the rest on the
    process executor. ``note(text)`` reports what runs where (a line for the user)."""
    if not evaluators.batchable(sweep.system):
        why = evaluators.unbatched_reason(sweep.system)
        note(f"sweep {sweep.name}: note: system {sweep.system!r} has no batched evaluator"
             + (f" ({why})" if why else "") + "; running its points on the process pool, or together on "
             "threads of one process where it steps natively")
        return run_process(sweep, base, points, todo, workers, done, note)
    values = [point_values(sweep, points[i]) for i in todo]
    groups, errors, built = plan(base, values)
    for j in sorted(errors):
        done(todo[j], None, errors[j], 0.0)
    singles = sorted(todo[g[0]] for g in groups if len(g) == 1)
    batches = []
    for g in (g for g in groups if len(g) > 1):
        size = batch_size or max(2, math.ceil(len(g) / workers))
        batches += [g[a:a + size] for a in range(0, len(g), size)]
    batches.sort(key=lambda b: b[0])
    nb = sum(len(b) for b in batches)
    if batches:
        note(f"sweep {sweep.name}: batch: {nb} points in {len(batches)} batch(es) of one model structure "
             f"(chunk {chunk})" + (f", {min(workers, len(batches))} workers" if workers > 1 else ""))
    if singles:
        note(f"sweep {sweep.name}: note: {len(singles)} point(s) share their model structure with no other "
             "point (the axes change it, rk4, or the implicit stokes drag): running them on the process pool")
    if workers == 1 or len(batches) < 2:
        for b in batches:
            res = evaluate(base, [values[j] for j in b], chunk=chunk, backend=backend,
                           built=[built.get(j) for j in b], threads=threads)
            for j, r in zip(b, res):
                done(todo[j], *r)
    else:
        built.clear()
        tasks = [(base, [values[j] for j in b], chunk, backend, threads) for b in batches]
        with Pool(min(workers, len(batches))) as pool:
            for k, res in pool.as_completed(_batch_task, tasks):
                for j, r in zip(batches[k], res):
                    done(todo[j], *r)
    built.clear()
    run_process(sweep, base, points, singles, workers, done)
