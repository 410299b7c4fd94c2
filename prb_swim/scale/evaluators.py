"""The evaluator of a sweep's points: a system of :mod:`prb_swim.systems.registry`, or an import string.

A sweep file's ``system`` names a registered system (``get(name).evaluate``) or, for now, a
``"module:function"`` import string (:func:`import_evaluator`, the one place that imports one). An
evaluator is ``evaluate(base: str, values: dict) -> dict[str, float]``: ``base`` the absolute
base-spec path, ``values`` the dotted keys (fixed, then the point's axes) -> Python values; it
returns named metrics.

- :func:`resolve_system`: the evaluator function of a ``system``.
- :func:`batchable`: whether the batched executor may step a system's points together.
- :func:`run_point`: one point evaluated (in a worker process or in-process), timed by :data:`clock`.
"""
from __future__ import annotations

import importlib
import time
from collections.abc import Mapping

from prb_swim.core.errors import PrbSwimError, SpecError, one_line
from prb_swim.systems import registry

__all__ = ["is_import_string", "import_evaluator", "resolve_system", "batchable", "threaded", "unbatched_reason", "run_point", "clock",
           "system_names"]

#: the clock timing each point's evaluation [s]: a module attribute, read at every call, so tests
#: can replace it with a deterministic one (``monkeypatch.setattr(evaluators, "clock", ...)``)
clock = time.perf_counter


def system_names() -> list[str]:
    """The registered systems that have a sweep evaluator."""
    return [n for n in registry.names() if registry.get(n).evaluate is not None]


def is_import_string(s) -> bool:
    """Whether ``s`` looks like ``"package.module:function"``."""
    if not isinstance(s, str):
        return False
    mod, sep, fn = s.partition(":")
    return bool(sep and fn and all(p.isidentifier() for p in mod.split(".")) and fn.isidentifier())


def import_evaluator(target: str):
    """The function a ``"module:function"`` import string names (:class:`SpecError` on
    ``sweep.system`` otherwise). The one place a sweep imports code by name."""
    mod, _, fn = target.partition(":")
    try:
        f = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise SpecError("sweep.system", f"cannot load the evaluator {target}: {exc}") from None
    if not callable(f):
        raise SpecError("sweep.system", f"{target} is not a function")
    return f


def resolve_system(system: str):
    """The evaluator function of ``system``: a registered system's ``evaluate``, or the function of a
    ``"module:function"`` import string. :class:`SpecError` on ``sweep.system`` otherwise."""
    if registry.known(system):
        f = registry.get(system).evaluate
        if f is None:
            raise SpecError("sweep.system", f"system {system!r} has no sweep evaluator (one of "
                                            f"{', '.join(system_names())} or a \"module:function\" import string)")
        return f
    if not is_import_string(system):
        raise SpecError("sweep.system", f"{system!r} names no evaluator (one of {', '.join(system_names())} "
                                        "or a \"module:function\" import string)")
    return import_evaluator(system)


def batchable(system: str) -> bool:
    """Whether the batched executor may step ``system``'s points together (registered rod systems)."""
    return registry.known(system) and registry.get(system).batchable


def threaded(system: str) -> bool:
    """Whether ``system``'s evaluator steps in compiled code without the GIL (registry ``threaded``),
    so that its points may run together on threads of one process."""
    return registry.known(system) and registry.get(system).threaded


def unbatched_reason(system: str) -> str:
    """Why the batched executor does not step ``system``'s points together ('' if it has no reason)."""
    if registry.known(system):
        return registry.get(system).unbatched
    return ""


def run_point(system: str, base: str, values: dict):
    """Evaluate one point: (metrics or None, error or None, wall time [s]).

    prb_swim errors become the one-line error message; anything else (a bug) propagates."""
    try:
        f = resolve_system(system)
    except SpecError as exc:     # (SpecError does not unpickle: send a plain one to the parent)
        raise RuntimeError(str(exc)) from None
    t0 = clock()
    try:
        out = f(base, dict(values))
    except PrbSwimError as exc:
        return None, one_line(exc), clock() - t0
    if isinstance(out, Mapping):
        out = dict(out)
    return out, None, clock() - t0
