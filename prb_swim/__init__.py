"""prb_swim: pseudo-rigid-body (PRB) simulation and fitting of elastic swimmers on MuJoCo.

Typical use::

    >>> from prb_swim import build, simulate
    >>> traj = simulate("models/flapping_strip.toml", duration=2.0)

Units are SI throughout.
"""
import ctypes.util as _cu
import os as _os

# Offscreen rendering (prb-swim render) needs a GL backend chosen before mujoco is imported: EGL
# (Mesa, CPU) where libEGL exists, else OSMesa; never GLFW (no display). A user's MUJOCO_GL wins.
if "MUJOCO_GL" not in _os.environ:
    if _cu.find_library("EGL"):
        _os.environ["MUJOCO_GL"] = "egl"
    elif _cu.find_library("OSMesa"):
        _os.environ["MUJOCO_GL"] = "osmesa"

from prb_swim.engine.build import RodModel, build  # noqa: E402
from prb_swim.core.errors import InputError, PrbSwimError, SimulationDiverged, SpecError  # noqa: E402
from prb_swim.engine.metrics import cycle_mean, mean_power, mean_speed  # noqa: E402
from prb_swim.engine.simulate import Trajectory, simulate  # noqa: E402
from prb_swim.engine.fluid import fluid  # noqa: E402
from prb_swim.engine.spec import Spec, load_spec  # noqa: E402
from prb_swim.scale.sweep import sweep  # noqa: E402
from prb_swim.core.version import __version__  # noqa: E402  (prb_swim.sweep(spec, grid, metrics, executor=...))

__all__ = ["RodModel", "Spec", "Trajectory", "build", "simulate", "load_spec", "mean_speed",
           "cycle_mean", "mean_power", "SpecError", "InputError", "PrbSwimError", "SimulationDiverged", "sweep", "fluid",
           "__version__"]
