"""The registry of systems: how sweeps, rendering and the CLI find a system's builder and evaluator.

A spec file belongs to the first system whose ``detect`` accepts its parsed TOML (the plain rod is
the fallback). Instead of a chain of ``is_*_spec`` checks, callers ask :func:`system_of` (by spec) or
:func:`get` (by name, as a sweep file's ``system`` names it).

Each :class:`System` gives

* ``build(path_or_data, overrides) -> model``: an object with ``.model`` (``mujoco.MjModel``) and
  ``.to_xml()`` (the MJCF);
* ``evaluate(base, values) -> {metric: value}``: the sweep evaluator of one design point (``base``
  the spec path, ``values`` dotted overrides as Python values), or None if the system has none;
* ``metrics``: the names ``evaluate`` returns;
* ``batchable``: whether the batched executor may step its designs together (rod specs only);
* ``unbatched``: for a system that is not, why (the batched executor says so);
* ``threaded``: its evaluator steps in compiled code without the GIL (:mod:`prb_swim.engine.native`),
  so the batched executor runs its designs together on threads of one process;
* ``units``: a note on model units when they are not SI (the microswimmer runs in mm, mg, s).

Besides the built-in systems, an installed package may register systems under the entry-point group
:data:`ENTRY_POINT_GROUP` (``prb_swim.systems``): each entry point's name is the system's name and
its object a :class:`System` (or a function returning one). Installed packages are trusted like any
installed code; a sweep file naming arbitrary ``"module:function"`` code is not (``--allow-code``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import metadata
from typing import Callable

from prb_swim.core.errors import SpecError
from prb_swim.engine.build import build as build_rod
from prb_swim.engine.spec import read_toml
from prb_swim.systems import rod, spine
from prb_swim.systems.flagellum import vehicle
from prb_swim.systems.microswimmer import swimmer
from prb_swim.systems.spine.model import build_with_home as build_spine

__all__ = ["System", "SYSTEMS", "ENTRY_POINT_GROUP", "get", "names", "known", "system_of", "detect_data", "plugins"]

#: The entry-point group installed packages register systems under.
ENTRY_POINT_GROUP = "prb_swim.systems"


@dataclass(frozen=True)
class System:
    name: str
    description: str
    detect: Callable[[dict], bool]
    build: Callable
    evaluate: Callable | None = None
    metrics: tuple = ()
    batchable: bool = False
    units: str = ""
    unbatched: str = ""
    threaded: bool = False


def _is_vehicle(data: dict) -> bool:
    return "shell" in data and "modules" in data


def _is_swimmer(data: dict) -> bool:
    return "swimmer" in data and "rod" not in data


#: Every built-in system, by the name a sweep file's ``system`` uses; the rod is the fallback.
SYSTEMS: dict[str, System] = {s.name: s for s in (
    System("vehicle", "the four-flagella vehicle of 001 (a [shell] and [[modules]])", _is_vehicle,
           vehicle.build_vehicle),
    System("microswimmer", "the one-point-actuated microswimmer of 002 (a [swimmer] table)", _is_swimmer,
           swimmer.build_model, evaluate=swimmer.evaluate_point, metrics=tuple(swimmer.METRICS), units="MuJoCo units are mm, mg and s",
           unbatched="each design, its DC motor and compensator included, steps in compiled code "
                     "(engine.native), where MuJoCo's own step is most of the cost: lockstep would share "
                     "nothing per step (docs/performance.md)", threaded=True),
    System("spine", "the bistable spine of 003 (a rod with a [length_constraint])",
           lambda data: "rod" in data and "length_constraint" in data, build_spine, evaluate=spine.evaluate_point,
           metrics=tuple(spine.METRICS)),
    System("rod", "any rod spec ([rod]): strips, spines, flagellum modules", lambda data: True,
           build_rod, evaluate=rod.evaluate_rod, metrics=rod.METRICS, batchable=True),
)}


def plugins() -> dict:
    """The systems installed packages register (entry points of :data:`ENTRY_POINT_GROUP`), by name
    (a built-in name is never shadowed); not loaded until :func:`get` asks for one."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name not in SYSTEMS}


def names() -> list[str]:
    """The built-in systems, then the installed ones."""
    return list(SYSTEMS) + sorted(plugins())


def known(name) -> bool:
    """Whether ``name`` is a system (a built-in one is answered without scanning the installed
    packages' entry points, which reads their metadata files: ~5 ms, once per sweep point before)."""
    return isinstance(name, str) and (name in SYSTEMS or name in plugins())


def get(name: str) -> System:
    """The system called ``name`` (built-in, else an installed entry point); :class:`SpecError` on
    ``sweep.system`` otherwise."""
    if isinstance(name, str) and name in SYSTEMS:
        return SYSTEMS[name]
    ep = plugins().get(name) if isinstance(name, str) else None
    if ep is None:
        raise SpecError("sweep.system", f"unknown system {name!r} (one of {', '.join(names())})")
    obj = ep.load()
    system = obj if isinstance(obj, System) else obj() if callable(obj) else None
    if not isinstance(system, System):
        raise SpecError("sweep.system", f"the entry point {ep.value} of system {name!r} gives no System")
    return system


def detect_data(data: dict) -> System:
    """The system a parsed spec (TOML as a dict) belongs to."""
    for s in SYSTEMS.values():
        if isinstance(data, dict) and s.detect(data):
            return s
    return SYSTEMS["rod"]


def system_of(path) -> System:
    """The system the spec file at ``path`` belongs to (read errors name the file)."""
    return detect_data(read_toml(os.fspath(path)))
