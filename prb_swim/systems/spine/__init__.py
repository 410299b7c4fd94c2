"""The bistable fiberglass spine of 003: mirror states, snap-through threshold, speed, design, gantry fit.

The device (``models/bistable_spine.toml``): a 400 x 40 mm strip of 0.254 mm fiberglass standing on
its edge, clamped to a position servo at its head; a rigid bar (the *length constraint*, shorter than
the strip) runs from the servo axis along the head's axis and is pinned to the strip's tail, so the
strip buckles into one of two mirror-image C shapes. Turning the servo far enough bends the strip's
root against the bar until it snaps through to the other C; a sinusoidal servo angle snaps it back
and forth and the travelling bend swims the head, which rides on a planar gantry (x-y slides with
friction).

Settings (:data:`SETTINGS`). ``paper`` is the spec as shipped: MuJoCo's native fluid (density 1000,
viscosity 0.0009), no added mass, dt = 1e-4 s (the stiffest undamped mode needs dt < 2.2e-4 s).
``complete`` switches to the drag callback with added mass (about 100x the strip's own mass). That
makes steps up to 2.2e-3 s stable, but the bar and the gantry's dry friction are MuJoCo constraints
with a time constant of 2 dt, and the mean speed converges only as O(dt): -18 % at 2e-3 s, -9 % at
1e-3, -2 % at 2.5e-4 against 1e-4 s. The complete setting therefore uses 2.5e-4 s (the paper
setting is within 0.3 % of its 2.5e-5 s value at 1e-4 s)::

    prb-swim spine threshold --set environment.fluid.model='"drag"' --set simulation.timestep=2.5e-4

Each analysis takes ``spec`` (a path, dict or Spec; default the package copy of the shipped spec,
:data:`SPEC_PATH`) and dotted ``overrides`` and returns a small dataclass; ``prb-swim spine ...``,
``prb-swim optimize spine`` and ``prb-swim fit gantry`` (:mod:`prb_swim.cli.spine`) call them.

The modules, by job:

* :mod:`.statics`: the spec (:func:`load`), the chain's geometry, rest shapes (:func:`equilibrium`),
  the quasi-static fold (:func:`static_fold`); no MuJoCo dynamics.
* :mod:`.dynamics`: simulations: :func:`states`, :func:`snaps`, :func:`threshold`, :func:`speed`
  (:func:`prb_swim.engine.metrics.forward_speed`, the one speed metric) and the sweep evaluator
  :func:`evaluate_point` (``system = "spine"``: the same speed).
* :mod:`.studies`: :func:`optimize`, :func:`length_trend`, :func:`compare_settings`.
* :mod:`.gantry`: measured speeds (:func:`read_speeds`) and the friction fit (:func:`fit_gantry`, on
  :func:`prb_swim.fitting.fitter.fit`) with its fit record (:func:`gantry_record`).
"""
from prb_swim.systems.spine.dynamics import (METRICS, BudgetSpent, Counter, Run, SnapTrial, SpeedResult, State,
                                             StatesResult, check_timestep, ThresholdResult, body_points, evaluate_point,
                                             forward_axis, half_wave, holder_rotation, rod_speed, simulate_run,
                                             snaps, speed, states, threshold)
from prb_swim.systems.spine.gantry import (SPEED_COLUMNS, GantryFit, LengthFit, fit_gantry, gantry_record,
                                           read_speeds, synthesize_speeds)
from prb_swim.systems.spine.statics import (COMPLETE, PAPER, SETTINGS, SPEC_PATH, Equilibrium, chain,
                                            chain_points, check_spine, constraint_fun, equilibrium, format_setting,
                                            gait_side,
                                            load, mid_deflection_points, nodes, project_arc, setting_of,
                                            static_fold, with_values)
from prb_swim.systems.spine.studies import (DEFAULT_LENGTHS, LengthTrend, OptimizeResult, check_lengths,
                                            compare_placements, compare_settings, format_comparison, format_placements,
                                            length_trend, optimize, placement_overrides)

__all__ = [
    # statics
    "SPEC_PATH", "PAPER", "COMPLETE", "SETTINGS", "load", "check_spine", "with_values", "chain", "chain_points",
    "mid_deflection_points", "nodes", "Equilibrium", "constraint_fun", "equilibrium", "project_arc",
    "static_fold", "setting_of", "format_setting", "gait_side",
    # dynamics
    "BudgetSpent", "Counter", "check_timestep", "Run", "simulate_run", "holder_rotation", "body_points", "forward_axis",
    "rod_speed", "State", "StatesResult", "states", "half_wave", "SnapTrial", "snaps", "ThresholdResult",
    "threshold", "SpeedResult", "speed", "METRICS", "evaluate_point",
    # studies
    "OptimizeResult", "optimize", "LengthTrend", "check_lengths", "length_trend", "compare_settings",
    "format_comparison", "DEFAULT_LENGTHS", "placement_overrides", "compare_placements", "format_placements",
    # gantry
    "SPEED_COLUMNS", "read_speeds", "LengthFit", "GantryFit", "fit_gantry", "gantry_record", "synthesize_speeds",
]
