"""The spine's MJCF with its start: the built model carries the computed rest shape as keyframe ``home``.

A plain spine MJCF started from the straight strip would have to buckle against the bar in its first
steps (MuJoCo flags bad velocities within 12 steps). :func:`build_with_home` builds the spine, finds
its rest shape on the side the servo's first half-wave snaps (:func:`~.statics.equilibrium`, the
start of every speed run) and builds it again with that shape, servo angle included, as ``home``.
The systems registry's spine entry builds with it (``prb-swim build``).
"""
from __future__ import annotations

from prb_swim.core.errors import SpecError
from prb_swim.engine.build import RodModel, build
from prb_swim.engine.spec import load_spec
from prb_swim.systems.spine.statics import check_spine, equilibrium, gait_side, load

__all__ = ["build_with_home", "home_joints"]


def home_joints(rm: RodModel, side: int | None = None) -> dict:
    """{joint name: angle [rad]} of the rest shape on ``side`` (default: :func:`~.statics.gait_side`),
    the rod joints and the servo (``motor``), for ``build(..., home=...)``."""
    eq = equilibrium(rm, gait_side(rm.spec) if side is None else side)
    out = {name: float(a) for name, a in zip(rm.joint_names, eq.joint_angles)}
    out["motor"] = float(eq.motor_angle)
    return out


def build_with_home(path, overrides=()) -> RodModel:
    """Build a spine spec (path, dict or Spec) with dotted ``overrides``; keyframe ``home`` is its
    rest shape (:func:`home_joints`). A rod with a bar that the spine's statics do not cover (not a
    position servo about the bending axis, a curved or spatial rod) is built as the plain rod
    builder builds it (its spec's own start). Raises SpecError when the spine has no rest shape."""
    spec = load_spec(path, overrides)
    try:
        check_spine(spec)
    except SpecError:
        return build(spec)
    s = load(spec)                 # without the spec's initial angles (they pin the link count)
    return build(s, home=home_joints(build(s)))
