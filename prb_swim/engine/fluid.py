"""Fluid forces for anyone's loop: ``with prb_swim.fluid(rm) as m: ...``.

A built model's MJCF holds everything but the fluid forces of the "drag" and "stokes" fluid models:
those are prb_swim's passive-force callback (:class:`prb_swim.engine.hydro.FluidForces`), which
:func:`prb_swim.simulate` installs around its own loop. :func:`fluid` installs it for code that steps
the model itself: a plain ``mujoco.mj_step`` loop, a dm_control ``Physics``, or
``mujoco.viewer.launch_passive``::

    import mujoco, prb_swim
    rm = prb_swim.build("models/flapping_strip.toml")
    with prb_swim.fluid(rm) as m:          # m: the MjModel to step (not always rm.model, see below)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        for step in range(10000):
            d.ctrl[0] = rm.spec.motor.target(d.time)
            mujoco.mj_step(m, d)

The yielded model is the *runtime* model (:func:`prb_swim.engine.hydro.runtime`): where the built
model has MuJoCo gravity compensation (buoyancy, the weight of added mass), it is a copy with
``body_gravcomp = 0`` whose loads the callback applies instead (faster, the same forces); step that
copy, not ``rm.model``, or the buoyancy counts twice. To step a model of your own instead (one
dm_control compiled from the MJCF, with its gravcomp), pass it as ``model=``: the callback then
leaves its gravcomp to MuJoCo and that model is yielded.

The callback dispatches on the model pointer it is called with: other models go to the callback that
was installed before (so two ``fluid`` blocks, nested, keep two models' forces apart), and on exit
the previous callback is restored (also when the block raises). A model without callback forces
(fluid "mujoco", MuJoCo's own, or "none") is yielded unchanged and nothing is installed.
"""
from __future__ import annotations

import contextlib
import os

import mujoco
import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.engine import hydro
from prb_swim.engine.build import RodModel, build
from prb_swim.engine.spec import Spec

__all__ = ["fluid", "runtime_of"]

_STRUCTURE = ("body_parentid", "body_rootid", "body_dofadr", "body_dofnum", "dof_bodyid")


def _same_structure(a: mujoco.MjModel, b: mujoco.MjModel) -> bool:
    return (a.nbody == b.nbody and a.nv == b.nv and a.nq == b.nq
            and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in _STRUCTURE))


def runtime_of(source, model: mujoco.MjModel | None = None):
    """(MjModel to step, :class:`~prb_swim.engine.hydro.FluidForces` or None) for :func:`fluid`.

    ``source``: a :class:`RodModel` (what :func:`prb_swim.build` returns), a spec (path, dict,
    :class:`Spec`: built here), or an object with a ``fluid_runtime()`` method returning that pair
    (the flagellum vehicle's model). ``model``: an MjModel of the same structure to step instead
    (RodModel sources only); its gravity compensation stays with MuJoCo.
    """
    if isinstance(source, mujoco.MjModel):
        raise InputError("fluid: a bare MjModel does not say its fluid; pass the RodModel prb_swim.build "
                         "returned (and your MjModel as model=)")
    if isinstance(source, (str, os.PathLike, dict, Spec)):
        source = build(source)
    if isinstance(source, RodModel):
        if model is None:
            rt, forces = hydro.runtime(source)
            return rt.model, forces
        if not _same_structure(source.model, model):
            raise InputError("fluid: model= is not a model of this spec (bodies or dofs differ)")
        forces = hydro.forces_for(source)
        if forces is not None:
            forces.model = model
        return model, forces
    if hasattr(source, "fluid_runtime"):
        if model is not None:
            raise InputError("fluid: model= takes a RodModel source only")
        return source.fluid_runtime()
    raise InputError(f"fluid: cannot take the fluid forces of a {type(source).__name__}")


@contextlib.contextmanager
def fluid(source, model: mujoco.MjModel | None = None):
    """Install the fluid forces of ``source`` for a ``with`` block and yield the MjModel to step.

    See the module doc: ``source`` as :func:`runtime_of` takes it; ``model`` an MjModel of yours to
    step instead of the runtime model. The previous passive callback is restored on exit; models
    other than the yielded one are passed on to it.
    """
    m, forces = runtime_of(source, model)
    with hydro.installed(forces):
        yield m
