"""The soft flagellum propeller of 000/001: the module and its rigs, the merry-go-round, the vehicle, drag-lift fits.

- :mod:`.module`: 001 Tables II/IV, the module's spec overrides (material, motor speed, direction),
  the static test (base wrench, thrust), swimming on a slide or hull, link-count convergence;
- :mod:`.merry_go_round`: the self-propulsion test of 001 Sec. V-A (Table IV), its cases on
  :class:`prb_swim.core.pool.Pool`, and the fit of rig unknowns or filament coefficients to
  measured speeds (``fit speeds``);
- :mod:`.vehicle_spec`, :mod:`.vehicle`: the four-flagella vehicle of 001 Sec. VI (spec, model,
  balance, hydrodynamics, runs on :mod:`prb_swim.engine.stepping`);
- :mod:`.drag_lift`: C_D and C_L from tracked marker positions in the static test (``fit drag-lift``).

Figures: :mod:`prb_swim.media.flagellum_plots`; command line: :mod:`prb_swim.cli.flagellum`.
Units SI throughout.
"""
from . import drag_lift, merry_go_round, module, vehicle, vehicle_spec
from .drag_lift import Markers, ShapeProblem, fit_drag_lift, read_markers, synthesize, write_markers
from .merry_go_round import (
    ArmResult, CasePool, SpeedData, SpeedsFit, TableIV, arm_speed, fit_speeds, read_speeds, reproduce_table_iv,
    run_cases, write_speeds,
)
from .module import (
    FRACTIONS, MATERIALS, OMEGA_MAX, StaticResult, SwimResult, coefficients, convergence, module_overrides,
    prepare, static_test, swim, table_ii, table_iv,
)
from .vehicle import VehicleModel, VehicleRun, build_vehicle, run_states
from .vehicle import run as run_vehicle
from .vehicle_spec import VehicleSpec, is_vehicle_spec, load_vehicle

__all__ = [
    "drag_lift", "merry_go_round", "module", "vehicle", "vehicle_spec",
    "Markers", "ShapeProblem", "fit_drag_lift", "read_markers", "synthesize", "write_markers",
    "ArmResult", "CasePool", "SpeedData", "SpeedsFit", "TableIV", "arm_speed", "fit_speeds", "read_speeds",
    "reproduce_table_iv", "run_cases", "write_speeds",
    "FRACTIONS", "MATERIALS", "OMEGA_MAX", "StaticResult", "SwimResult", "coefficients", "convergence",
    "module_overrides", "prepare", "static_test", "swim", "table_ii", "table_iv",
    "VehicleModel", "VehicleRun", "build_vehicle", "run_vehicle", "run_states",
    "VehicleSpec", "is_vehicle_spec", "load_vehicle",
]
