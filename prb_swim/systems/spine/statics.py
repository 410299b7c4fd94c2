"""The spine's model set-up and planar statics: the spec, the chain's geometry, rest shapes, the fold.

Frames. All shapes are reported in the *body frame*: the rod's frame at zero servo angle (the head or
gantry carriage frame), projected on the bending plane: ``x`` along the strip from the servo towards
the tail, ``y`` to the side a positive joint angle bends it ("left"). The head's nose points along
``-x`` (away from the tail).

Definitions
-----------
* State side: the sign of the mid-point deflection ``w``, the signed distance of the strip's
  mid-length point from the bar (positive on the body-frame +y side).
* Equilibrium (:func:`equilibrium`): the rest shape with the servo at its target, found by
  minimising the chain's spring energy (joint springs + the servo's position gain) subject to the
  bar, with SciPy (independent of the MuJoCo dynamics, used to start runs at rest).
* Static fold (:func:`static_fold`): the servo command beyond which a side has no rest shape the
  servo can hold (quasi-static snap-through, no dynamics).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from prb_swim.core.errors import SpecError
from prb_swim.core.io import DATA_DIR
from prb_swim.engine.build import RodModel, buckled_curvature
from prb_swim.engine.spec import Spec, apply_overrides, load_spec, parse_spec, read_toml

__all__ = ["SPEC_PATH", "PAPER", "COMPLETE", "SETTINGS", "load", "check_spine", "with_values", "chain",
           "chain_points", "mid_deflection_points", "nodes", "Equilibrium", "constraint_fun", "equilibrium",
           "project_arc", "static_fold", "setting_of", "format_setting", "gait_side"]

#: The package copy of ``models/bistable_spine.toml``: the default spec of every spine analysis.
SPEC_PATH = os.path.join(DATA_DIR, "bistable_spine.toml")

#: Override sets for the two hydrodynamic settings (see the package docstring).
PAPER: tuple = ()
COMPLETE: tuple = ('environment.fluid.model="drag"', "environment.fluid.added_mass=true",
                   "simulation.timestep=2.5e-4")
SETTINGS = {"paper": PAPER, "complete": COMPLETE}


# ------------------------------------------------------------------------------------ model set-up
def load(spec=None, overrides=()) -> Spec:
    """The spine spec (default: the package copy of ``models/bistable_spine.toml``) with overrides.

    The spec's ``simulation.initial_joint_angles`` / ``initial_curvature`` (a start for a plain
    ``prb-swim simulate``) are dropped: every analysis here starts from states it computes, and
    they would pin the link count."""
    src = SPEC_PATH if spec is None else spec
    if isinstance(src, Spec):
        data, source = src.raw, src.source
    elif isinstance(src, dict):
        data, source = src, ""
    else:
        data, source = read_toml(os.fspath(src)), os.fspath(src)
    data = apply_overrides(data, list(overrides or ()))
    sim = data.get("simulation")
    if isinstance(sim, dict):
        sim.pop("initial_joint_angles", None)
        sim.pop("initial_curvature", None)
    s = parse_spec(data, source=source)
    check_spine(s)
    return s


def check_spine(s: Spec) -> None:
    """:class:`SpecError` naming the key unless ``s`` is a spine: a bar, a position servo turning
    about the bending axis, a straight planar rod."""
    if s.length_constraint is None:
        raise SpecError("length_constraint", "the spine needs a [length_constraint]")
    if s.motor is None or s.motor.control != "position":
        raise SpecError("motor", "the spine needs a position-controlled [motor]")
    ax = np.asarray(s.motor.axis, float)
    if not np.allclose(ax / np.linalg.norm(ax), [0.0, 1.0, 0.0]):
        raise SpecError("motor.axis", "the spine analyses need the servo to turn about the rod's bending axis (0, 1, 0)")
    for seg in s.segments:
        if seg.bending != "planar" or seg.bending_axis != "y" or seg.torsion:
            raise SpecError("rod.bending", "the spine analyses need a planar rod bending about local y, no torsion")
        if any(abs(k) > 0 for k in seg.rest_curvature):
            raise SpecError("rod.rest_curvature", "the spine analyses assume a straight stress-free strip")


def with_values(spec: Spec, *, length=None, amplitude_deg=None, frequency=None, frictionloss=None,
                damping=None, extra=()) -> Spec:
    """``spec`` with the design/calibration values replaced (None keeps the spec's): constraint
    ``length`` [m], servo ``amplitude_deg`` [deg] and ``frequency`` [Hz], the gantry slides'
    ``frictionloss`` [N] and ``damping`` [N s/m]; ``extra``: more ``KEY=VALUE`` overrides."""
    ov = []
    if length is not None:
        ov.append(f"length_constraint.length={float(length)!r}")
    if amplitude_deg is not None:
        ov.append(f"motor.amplitude_deg={float(amplitude_deg)!r}")
    if frequency is not None:
        ov.append(f"motor.frequency={float(frequency)!r}")
    if frictionloss is not None:
        ov.append(f"mount.frictionloss={float(frictionloss)!r}")
    if damping is not None:
        ov.append(f"mount.damping={float(damping)!r}")
    ov.extend(extra)
    return load_spec(spec, ov) if ov else spec


def setting_of(rm: RodModel) -> dict:
    """The hydrodynamic and design setting of a built spine, as reported with every result."""
    f = rm.spec.fluid
    return {"fluid": f.model, "added_mass": bool(f.added_mass), "timestep": float(rm.model.opt.timestep),
            "links": rm.spec.n_links, "joint_placement": rm.spec.joint_placement,
            "constraint_length": rm.spec.length_constraint.length,
            "frictionloss": rm.spec.mount.frictionloss, "damping": rm.spec.mount.damping}


def format_setting(st: dict) -> str:
    """A :func:`setting_of` dict as one line: "fluid mujoco (no added mass), dt 0.0001 s, 10 links,
    joints at element centres"."""
    am = "with added mass" if st.get("added_mass") else "no added mass"
    joints = ("joints at link ends (003's chain)" if st.get("joint_placement") == "link_ends"
              else "joints at element centres")
    return f"fluid {st.get('fluid')} ({am}), dt {st.get('timestep'):g} s, {st.get('links')} links, {joints}"


def gait_side(spec: Spec) -> int:
    """The state the servo's first half-wave snaps (the speed runs start at rest in it)."""
    m = spec.motor
    first = float(m.target(0.25 / m.frequency)) - m.offset if m.frequency > 0 else 0.0
    return -1 if first >= 0 else 1


# ---------------------------------------------------------------------------------- planar statics
def chain(rm: RodModel):
    """(s_joint (N,) [m], segment lengths (N,) [m], joint bending stiffness (N,) [N m/rad])."""
    g = rm.geometry
    sj = np.asarray(g.s_joint, float)
    seg = np.diff(np.concatenate([sj, [g.length]]))
    k = np.asarray(g.k_bend[:, 0], float)
    return sj, seg, k


def chain_points(rm: RodModel, motor_angle: float, joint_angles) -> np.ndarray:
    """Body-frame planar points (N + 2, 2) [m] of the chain: base, the N joints, the tip."""
    sj, seg, _ = chain(rm)
    psi = motor_angle + np.concatenate([[0.0], np.cumsum(joint_angles)])
    lengths = np.concatenate([[sj[0]], seg])
    steps = np.column_stack([lengths * np.cos(psi), lengths * np.sin(psi)])
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def mid_deflection_points(points: np.ndarray, s_nodes: np.ndarray, length: float) -> np.ndarray:
    """Mid-point deflection w [m] of planar chains ``points`` (..., K, 2) with node arc lengths
    ``s_nodes`` (K,): signed distance of the point at s = L/2 from the bar (base -> tip)."""
    j = int(np.searchsorted(s_nodes, 0.5 * length))
    a = (0.5 * length - s_nodes[j - 1]) / (s_nodes[j] - s_nodes[j - 1])
    mid = points[..., j - 1, :] * (1 - a) + points[..., j, :] * a
    base, tip = points[..., 0, :], points[..., -1, :]
    u = tip - base
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    m = mid - base
    return u[..., 0] * m[..., 1] - u[..., 1] * m[..., 0]


def nodes(rm: RodModel) -> np.ndarray:
    """Arc lengths (N + 2,) [m] of the chain points: base, joints, tip."""
    sj, _, _ = chain(rm)
    return np.concatenate([[0.0], sj, [rm.geometry.length]])


@dataclass
class Equilibrium:
    """A rest shape. side: +1/-1; joint_angles (N,) [rad]; motor_angle [rad]; points (N+2, 2) [m]
    body frame; energy [J] stored in the joint springs and the servo gain; motor_torque [N m];
    w [m] mid-point deflection."""

    side: int
    joint_angles: np.ndarray
    motor_angle: float
    points: np.ndarray
    energy: float
    motor_torque: float
    w: float


def constraint_fun(rm: RodModel):
    """(c(x), dc/dx) of the bar for x = [motor angle, joint angles]: the tip at the bar's end
    (anchor "holder", 2 equations) or at the bar's length from the base (anchor "base", 1)."""
    lc = rm.spec.length_constraint
    sj, seg, _ = chain(rm)
    lengths = np.concatenate([[sj[0]], seg])

    def tip_and_jac(x):
        psi = x[0] + np.concatenate([[0.0], np.cumsum(x[1:])])
        steps = np.column_stack([lengths * np.cos(psi), lengths * np.sin(psi)])
        tip = steps.sum(axis=0)
        # d tip / d x_j: the pieces after angle j turn: sum_{k >= j} l_k (-sin psi_k, cos psi_k)
        rot = np.column_stack([-steps[:, 1], steps[:, 0]])
        tail = np.cumsum(rot[::-1], axis=0)[::-1]          # tail[j] = sum_{k >= j} rot[k]
        return tip, tail.T                                 # (2,), (2, N + 1)

    if lc.anchor == "holder":
        target = np.array([lc.length, 0.0])
        return (lambda x: tip_and_jac(x)[0] - target), (lambda x: tip_and_jac(x)[1])

    def c(x):
        return np.array([np.linalg.norm(tip_and_jac(x)[0]) - lc.length])

    def jac(x):
        tip, J = tip_and_jac(x)
        return (tip / np.linalg.norm(tip))[None, :] @ J
    return c, jac


def equilibrium(rm: RodModel, side: int = 1, motor_target: float | None = None,
                guess: "Equilibrium | None" = None) -> Equilibrium:
    """The rest shape on ``side`` with the servo commanded to ``motor_target`` [rad] (default: its
    offset): minimum of 1/2 sum k_i q_i^2 + 1/2 kp (phi - target)^2 under the bar (SLSQP, several
    starts, or only ``guess`` when given, for continuation; the lowest-energy solution on that
    side wins). Raises SpecError if there is none (beyond the snap-through fold)."""
    import scipy.optimize   # imported when used (heavy)
    sj, seg, k = chain(rm)
    mot = rm.spec.motor
    target = mot.offset if motor_target is None else motor_target
    kp = mot.kp
    cons, cons_jac = constraint_fun(rm)
    L = rm.geometry.length
    s_nodes = nodes(rm)

    def energy(x):
        return 0.5 * kp * (x[0] - target) ** 2 + 0.5 * float(np.sum(k * x[1:] ** 2))

    def jac(x):
        return np.concatenate([[kp * (x[0] - target)], k * x[1:]])

    c = cons

    # Starts: the bar-satisfying shapes nearest to uniform arcs bulging to `side` (a positive
    # curvature bulges to -y: its chord lies on its left).
    kappa = buckled_curvature(L, rm.spec.length_constraint.length)
    if guess is not None:
        guesses = [np.concatenate([[guess.motor_angle], guess.joint_angles])]
    else:
        guesses = [np.concatenate([[target], project_arc(rm, -side * kappa * f, phi=target)])
                   for f in (1.0, 0.5, 1.5)]
    best = None
    for x0 in guesses:
        r = scipy.optimize.minimize(energy, x0, jac=jac, method="SLSQP",
                                    constraints=[{"type": "eq", "fun": c, "jac": cons_jac}],
                                    options={"ftol": 1e-14, "maxiter": 2000})
        pts = chain_points(rm, r.x[0], r.x[1:])
        w = float(mid_deflection_points(pts, s_nodes, L))
        if not r.success or np.max(np.abs(c(r.x))) > 1e-9 or np.sign(w) != side:
            continue
        if best is None or r.fun < best[0]:
            best = (float(r.fun), r.x, pts, w)
    if best is None:
        raise SpecError("length_constraint.length", f"no rest shape found on side {side:+d}")
    e, x, pts, w = best
    torque = kp * (target - x[0])
    if mot.torque_limit > 0 and abs(torque) > mot.torque_limit:
        raise SpecError("motor.torque_limit", f"the servo cannot hold the rest shape ({abs(torque):.3g} N m needed)")
    return Equilibrium(side=int(side), joint_angles=x[1:].copy(), motor_angle=float(x[0]), points=pts,
                       energy=e, motor_torque=float(torque), w=w)


def project_arc(rm: RodModel, curvature: float, phi: float | None = None) -> np.ndarray:
    """Joint angles (N,) of the shape nearest (in joint angles) to the uniform arc of ``curvature``
    [1/m] that satisfies the bar, with the servo at ``phi`` [rad] (default its offset): a start
    that is bent but not at rest. A positive curvature bulges to -y (body frame)."""
    import scipy.optimize   # imported when used (heavy)
    sj, seg, _ = chain(rm)
    q_arc = np.full(len(sj), curvature * seg.mean())
    cons, cons_jac = constraint_fun(rm)
    phi = rm.spec.motor.offset if phi is None else phi
    r = scipy.optimize.minimize(lambda q: float(np.sum((q - q_arc) ** 2)), q_arc,
                                jac=lambda q: 2 * (q - q_arc), method="SLSQP",
                                constraints=[{"type": "eq", "fun": lambda q: cons(np.concatenate([[phi], q])),
                                              "jac": lambda q: cons_jac(np.concatenate([[phi], q]))[:, 1:]}],
                                options={"ftol": 1e-14, "maxiter": 2000})
    return r.x


def static_fold(rm: RodModel, side: int = 1, step_deg: float = 2.0, tol_deg: float = 0.05) -> float:
    """Quasi-static snap-through angle [deg]: the servo command (turning against the bulge, from
    the rest shape on ``side``) beyond which that side has no rest shape the servo can hold
    (continuation of :func:`equilibrium` in the command, then bisection to ``tol_deg``). No
    dynamics involved."""
    e = equilibrium(rm, side)
    off = rm.spec.motor.offset
    good, a = 0.0, 0.0
    bad = None
    while a < 180.0:
        a = good + step_deg
        try:
            e = equilibrium(rm, side, motor_target=off - side * math.radians(a), guess=e)
            good = a
        except SpecError:
            bad = a
            break
    if bad is None:
        return float("inf")
    while bad - good > tol_deg:
        mid = 0.5 * (good + bad)
        try:
            e = equilibrium(rm, side, motor_target=off - side * math.radians(mid), guess=e)
            good = mid
        except SpecError:
            bad = mid
    return 0.5 * (good + bad)
