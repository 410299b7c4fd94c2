"""prb_swim: pseudo-rigid-body (PRB) simulation and fitting of elastic swimmers on MuJoCo.

Typical use::

    from prb_swim import build, simulate
    traj = simulate("models/flapping_strip.toml", duration=2.0)

Units are SI throughout.
"""
from .build import RodModel, build
from .errors import InputError, PrbSwimError, SimulationDiverged, SpecError
from .metrics import cycle_mean, mean_power, mean_speed
from .simulate import Trajectory, simulate
from .spec import Spec, load_spec

__all__ = ["RodModel", "Spec", "Trajectory", "build", "simulate", "load_spec", "mean_speed",
           "cycle_mean", "mean_power", "SpecError", "InputError", "PrbSwimError", "SimulationDiverged"]
__version__ = "0.1.0"
