"""Layer 1, engine: spec -> MJCF model -> one stepping loop -> trajectory -> metrics; hydrodynamics and actuators.

* :mod:`~prb_swim.engine.spec`: TOML specs -> validated dataclasses (:func:`load_spec`); overrides and
  TOML reading in :mod:`~prb_swim.engine.overrides`; :mod:`~prb_swim.engine.materials` the material table;
* :mod:`~prb_swim.engine.geometry`: the rod's discretisation (joints, stiffness, link inertia);
* :mod:`~prb_swim.engine.build`: spec -> ``mujoco.MjModel`` (:func:`build` -> :class:`RodModel`);
* :mod:`~prb_swim.engine.hydro`: the fluid forces (compiled kernel, MuJoCo passive callback);
* :mod:`~prb_swim.engine.simulate`: a run sampled as a :class:`Trajectory` (:func:`simulate`), its CSV;
* :mod:`~prb_swim.engine.stepping`: the one stepping loop's divergence guard;
* :mod:`~prb_swim.engine.metrics`: speed, cycle means, power; :mod:`~prb_swim.engine.stability`: stable timesteps;
* :mod:`~prb_swim.engine.batch`: many designs stepped together; :mod:`~prb_swim.engine.dcmotor`: the DC motor;
* :mod:`~prb_swim.engine.native`: the passive callback, the DC motor, the implicit step and the sampled
  loop in compiled code (no Python per step).

The engine imports only core.
"""
from prb_swim.engine.build import RodModel, bend_angles, build, retimed, write_xml
from prb_swim.engine.geometry import RodGeometry, discretise
from prb_swim.engine.materials import Material
from prb_swim.engine.metrics import (SpeedFit, cycle_mean, cycle_window, forward_speed, mean_power, mean_speed,
                                     summary)
from prb_swim.engine.overrides import apply_overrides, overrides_for, parse_value, read_toml, toml_literal
from prb_swim.engine.simulate import Trajectory, read_csv, simulate
from prb_swim.engine.spec import Spec, load_spec, parse_spec
from prb_swim.engine.stability import highest_frequency, stable_timestep

__all__ = ["RodModel", "build", "write_xml", "retimed", "bend_angles", "RodGeometry", "discretise", "Material",
           "SpeedFit", "mean_speed", "forward_speed", "cycle_mean", "cycle_window", "mean_power", "summary",
           "apply_overrides", "overrides_for", "parse_value", "read_toml", "toml_literal", "Trajectory",
           "simulate", "read_csv", "Spec", "load_spec", "parse_spec", "highest_frequency", "stable_timestep"]
