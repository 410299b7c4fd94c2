"""Layer 3, systems: the swimmers, each built on the engine (and the fitter where it identifies something).

* :mod:`~prb_swim.systems.rod`: any rod spec as a sweepable system (speed, thrust, power, tip amplitude);
* :mod:`~prb_swim.systems.spine`: the bistable fiberglass spine (003);
* :mod:`~prb_swim.systems.flagellum`: the soft flagellum propeller, its rigs and the four-flagella vehicle
  (000/001), with the identifications that need their simulators (drag-lift, rig speeds);
* :mod:`~prb_swim.systems.microswimmer`: the one-point-actuated microswimmer and its design study (002);
* :mod:`~prb_swim.systems.registry`: how sweeps, rendering and the CLI find a spec's system, builder and
  evaluator.
"""
from prb_swim.systems.registry import SYSTEMS, System, get, names, system_of

__all__ = ["SYSTEMS", "System", "get", "names", "system_of"]
