"""The bistable fiberglass spine of 003: mirror states, snap-through threshold, speed, design, gantry fit.

The device (``models/bistable_spine.toml``): a 400 x 40 mm strip of 0.254 mm fiberglass standing on
its edge, clamped to a position servo at its head; a rigid bar (the *length constraint*, shorter than
the strip) runs from the servo axis along the head's axis and is pinned to the strip's tail, so the
strip buckles into one of two mirror-image C shapes. Turning the servo far enough bends the strip's
root against the bar until it snaps through to the other C; a sinusoidal servo angle snaps it back
and forth and the travelling bend swims the head, which rides on a planar gantry (x-y slides with
friction).

Frames. All shapes are reported in the *body frame*: the rod's frame at zero servo angle (the head or
gantry carriage frame), projected on the bending plane: ``x`` along the strip from the servo towards
the tail, ``y`` to the side a positive joint angle bends it ("left"). The head's nose points along
``-x`` (away from the tail): the forward speed is the head velocity along ``-x``.

Settings (:data:`SETTINGS`). ``paper`` is the spec as shipped: MuJoCo's native fluid (density 1000,
viscosity 0.0009), no added mass, dt = 1e-4 s (the stiffest undamped mode needs dt < 2.2e-4 s).
``complete`` switches to the drag callback with added mass (about 100x the strip's own mass). That
makes steps up to 2.2e-3 s stable, but the bar and the gantry's dry friction are MuJoCo constraints
with a time constant of 2 dt, and the mean speed converges only as O(dt): -18 % at 2e-3 s, -9 % at
1e-3, -2 % at 2.5e-4 against 1e-4 s. The complete setting therefore uses 2.5e-4 s (the paper
setting is within 0.3 % of its 2.5e-5 s value at 1e-4 s)::

    prb-swim spine threshold --set environment.fluid.model='"drag"' --set simulation.timestep=2.5e-4

Each analysis takes ``spec`` (a path, dict or Spec; default the package copy of the shipped spec)
and dotted ``overrides`` and returns a small dataclass; the ``run_*cli`` functions are what
``prb-swim spine|optimize spine|fit gantry`` call.

Definitions
-----------
* State side: the sign of the mid-point deflection ``w``, the signed distance of the strip's
  mid-length point from the bar (positive on the body-frame +y side).
* Equilibrium (:func:`equilibrium`): the rest shape with the servo at its target, found by
  minimising the chain's spring energy (joint springs + the servo's position gain) subject to the
  bar, with SciPy (independent of the MuJoCo dynamics, used to start runs at rest).
* Snap (:func:`snaps`): starting at rest on side s, one half-wave of the servo towards -s, then
  held at zero; the strip snapped if ``w`` changed sign and stayed on side -s for the whole final
  ``check`` window, ending at least half-way into the other well.
* Mean speed (:func:`speed`): linear regression of the head position on time over the run's first
  ``window`` seconds (default 4.5 s, where 003 truncates its tank runs), starting at rest in the
  state that the servo's first half-wave snaps; forward = along the nose.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field

import numpy as np

from prb_swim.engine.build import RodModel, build, buckled_curvature
from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.io import check_output_dirs
from prb_swim.engine.spec import Spec, load_spec
from prb_swim.core.io import DATA_DIR, REPO_DIR

SPEC_PATH = os.path.join(DATA_DIR, "bistable_spine.toml")

#: Override sets for the two hydrodynamic settings (see the module docstring).
PAPER: tuple = ()
COMPLETE: tuple = ('environment.fluid.model="drag"', "environment.fluid.added_mass=true",
                   "simulation.timestep=2.5e-4")
SETTINGS = {"paper": PAPER, "complete": COMPLETE}


class _Budget(Exception):
    """The simulation budget is spent."""


# ------------------------------------------------------------------------------------ model set-up
def load(spec=None, overrides=()) -> Spec:
    """The spine spec (default: the package copy of ``models/bistable_spine.toml``) with overrides.

    The spec's ``simulation.initial_joint_angles`` / ``initial_curvature`` (a start for a plain
    ``prb-swim simulate``) are dropped: every analysis here starts from states it computes, and
    they would pin the link count."""
    from prb_swim.engine.spec import apply_overrides, parse_spec, read_toml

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
    _check_spine(s)
    return s


def _check_spine(s: Spec) -> None:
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


def _with(spec: Spec, *, length=None, amplitude_deg=None, frequency=None, frictionloss=None,
          damping=None, extra=()) -> Spec:
    """``spec`` with the design/calibration values replaced (None keeps the spec's)."""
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


# ---------------------------------------------------------------------------------- planar statics
def _chain(rm: RodModel):
    g = rm.geometry
    sj = np.asarray(g.s_joint, float)
    seg = np.diff(np.concatenate([sj, [g.length]]))
    k = np.asarray(g.k_bend[:, 0], float)
    return sj, seg, k


def chain_points(rm: RodModel, motor_angle: float, joint_angles) -> np.ndarray:
    """Body-frame planar points (N + 2, 2) [m] of the chain: base, the N joints, the tip."""
    sj, seg, _ = _chain(rm)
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


def _nodes(rm: RodModel) -> np.ndarray:
    sj, _, _ = _chain(rm)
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


def _constraint_fun(rm: RodModel):
    """(c(x), dc/dx) of the bar for x = [motor angle, joint angles]: the tip at the bar's end
    (anchor "holder", 2 equations) or at the bar's length from the base (anchor "base", 1)."""
    lc = rm.spec.length_constraint
    sj, seg, _ = _chain(rm)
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
    import scipy.optimize

    sj, seg, k = _chain(rm)
    mot = rm.spec.motor
    target = mot.offset if motor_target is None else motor_target
    kp = mot.kp
    cons, cons_jac = _constraint_fun(rm)
    L = rm.geometry.length
    nodes = _nodes(rm)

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
        guesses = [np.concatenate([[target], _project_arc(rm, -side * kappa * f, phi=target)])
                   for f in (1.0, 0.5, 1.5)]
    best = None
    for x0 in guesses:
        r = scipy.optimize.minimize(energy, x0, jac=jac, method="SLSQP",
                                    constraints=[{"type": "eq", "fun": c, "jac": cons_jac}],
                                    options={"ftol": 1e-14, "maxiter": 2000})
        pts = chain_points(rm, r.x[0], r.x[1:])
        w = float(mid_deflection_points(pts, nodes, L))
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


def _project_arc(rm: RodModel, curvature: float, phi: float | None = None) -> np.ndarray:
    """Joint angles (N,) of the shape nearest (in joint angles) to the uniform arc of ``curvature``
    [1/m] that satisfies the bar, with the servo at ``phi`` [rad] (default its offset): a start
    that is bent but not at rest. A positive curvature bulges to -y (body frame)."""
    import scipy.optimize

    sj, seg, _ = _chain(rm)
    q_arc = np.full(len(sj), curvature * seg.mean())
    cons, cons_jac = _constraint_fun(rm)
    phi = rm.spec.motor.offset if phi is None else phi
    r = scipy.optimize.minimize(lambda q: float(np.sum((q - q_arc) ** 2)), q_arc,
                                jac=lambda q: 2 * (q - q_arc), method="SLSQP",
                                constraints=[{"type": "eq", "fun": lambda q: cons(np.concatenate([[phi], q])),
                                              "jac": lambda q: cons_jac(np.concatenate([[phi], q]))[:, 1:]}],
                                options={"ftol": 1e-14, "maxiter": 2000})
    return r.x


# ------------------------------------------------------------------------------------ simulations
def _holder_rotation(rm: RodModel, traj) -> np.ndarray:
    """(T, 3, 3) world rotation of the rod's frame at zero servo angle."""
    import mujoco

    spec = rm.spec
    if spec.head is not None or spec.mount.type in ("slider", "gantry", "free"):
        R = np.empty((len(traj.t), 3, 3))
        out = np.zeros(9)
        for i, q in enumerate(traj.head_quat):
            mujoco.mju_quat2Mat(out, q)
            R[i] = out.reshape(3, 3)
        return R
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.radians(np.asarray(spec.mount.euler_deg, float)), "xyz")
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return np.broadcast_to(out.reshape(3, 3), (len(traj.t), 3, 3))


def body_points(rm: RodModel, traj) -> np.ndarray:
    """(T, N + 2, 2) body-frame planar chain points [m] (base, joints, tip) relative to the base."""
    R = _holder_rotation(rm, traj)
    pts = np.concatenate([traj.link_pos, traj.tip_pos[:, None, :]], axis=1) - traj.base_pos[:, None, :]
    loc = np.einsum("tji,tkj->tki", R, pts)               # R^T p: rod-frame coordinates
    return np.stack([loc[..., 0], -loc[..., 2]], axis=-1)  # y_body = -z_local (positive bend side)


def forward_axis(rm: RodModel, traj) -> np.ndarray:
    """(T, 3) world direction of the nose (the rod frame's -x)."""
    return -_holder_rotation(rm, traj)[:, :, 0]


@dataclass
class Run:
    traj: object
    points: np.ndarray     # (T, N + 2, 2) body-frame chain
    w: np.ndarray          # (T,) mid-point deflection [m]


class _Counter:
    def __init__(self, budget=None):
        self.n = 0
        self.budget = budget

    def tick(self):
        if self.budget is not None and self.n >= self.budget:
            raise _Budget()
        self.n += 1


def _simulate(rm: RodModel, duration: float, start: Equilibrium | None = None, joint_angles=None,
              control=None, counter: _Counter | None = None, sample_rate=None) -> Run:
    from prb_swim.engine.simulate import simulate

    if counter is not None:
        counter.tick()
    ini = joint_angles
    ext = None
    if start is not None:
        ini = start.joint_angles
        madr = int(rm.model.joint("motor").qposadr[0])
        phi = start.motor_angle
        done = [False]

        def ext(model, data):   # the servo starts where the rest shape holds it
            if not done[0]:
                data.qpos[madr] = phi
                done[0] = True
    traj = simulate(rm, duration, initial_joint_angles=ini, control=control, external=ext,
                    sample_rate=sample_rate)
    pts = body_points(rm, traj)
    w = mid_deflection_points(pts, _nodes(rm), rm.geometry.length)
    return Run(traj=traj, points=pts, w=w)


def _rod_speed(rm: RodModel, traj) -> float:
    return float(np.max(np.abs(traj.qvel[-1, rm.joint_dof()])))


# --------------------------------------------------------------------------------------- 1. states
@dataclass
class State:
    side: int
    tip: tuple            # body frame, relative to the base [m]
    mid: tuple            # the mid-length point [m]
    w: float              # mid-point deflection [m]
    max_deflection: float # largest |y| of the chain [m]
    rod_speed: float      # largest rod joint speed at the end [rad/s]
    equilibrium_error: float  # largest distance of a chain point from the static rest shape [m]
    constraint_error: float   # |constraint_length - length| at the end [m]


@dataclass
class StatesResult:
    plus: State
    minus: State
    tip_mirror_error: float     # |tip+ - mirror(tip-)| [m]
    shape_mirror_error: float   # largest |p+ - mirror(p-)| over the chain points [m]
    settle_time: float
    simulations: int
    setting: dict = field(default_factory=dict)


def states(spec=None, overrides=(), settle_time: float = 4.0, settled_speed: float = 1e-3,
           max_settle_time: float = 16.0) -> StatesResult:
    """Hold the servo at zero and let the spine settle from a bend to either side.

    Each run starts at rest from the shape nearest the uniform buckled arc (curvature
    ``buckled_curvature(L, Lc)``, bent to either side) that satisfies the bar, and runs
    ``settle_time`` [s]; if a rod joint still moves faster than ``settled_speed`` [rad/s] at the
    end, the run is repeated with twice the time, up to ``max_settle_time`` (added mass settles
    slowly: ~8 s)."""
    base = load(spec, overrides)
    s = _with(base, amplitude_deg=0.0)
    rm = build(s)
    L = rm.geometry.length
    nodes = _nodes(rm)
    out, finals = {}, {}
    kappa = buckled_curvature(L, rm.spec.length_constraint.length)
    n_sims = 0
    used = settle_time
    for side in (1, -1):
        q0 = _project_arc(rm, -side * kappa)     # initial_curvature = -side * kappa bulges to `side`
        T = used
        while True:
            run = _simulate(rm, T, joint_angles=q0)
            n_sims += 1
            if _rod_speed(rm, run.traj) <= settled_speed or 2 * T > max_settle_time:
                break
            T *= 2
        used = max(used, T)
        p = run.points[-1]
        finals[side] = p
        eq = equilibrium(rm, int(np.sign(run.w[-1])) or side)
        j = int(np.searchsorted(nodes, 0.5 * L))
        a = (0.5 * L - nodes[j - 1]) / (nodes[j] - nodes[j - 1])
        mid = p[j - 1] * (1 - a) + p[j] * a
        clen = float(np.linalg.norm(run.traj.tip_pos[-1] - run.traj.base_pos[-1]))
        out[side] = State(side=int(np.sign(run.w[-1])), tip=tuple(map(float, p[-1])), mid=tuple(map(float, mid)),
                          w=float(run.w[-1]), max_deflection=float(np.max(np.abs(p[:, 1]))),
                          rod_speed=_rod_speed(rm, run.traj),
                          equilibrium_error=float(np.max(np.linalg.norm(p - eq.points, axis=1))),
                          constraint_error=abs(clen - rm.spec.length_constraint.length))
    mirror = np.array([1.0, -1.0])
    tip_err = float(np.linalg.norm(np.array(out[1].tip) - np.array(out[-1].tip) * mirror))
    shape_err = float(np.max(np.linalg.norm(finals[1] - finals[-1] * mirror, axis=1)))
    return StatesResult(plus=out[1], minus=out[-1], tip_mirror_error=tip_err, shape_mirror_error=shape_err,
                        settle_time=used, simulations=n_sims, setting=_setting(rm))


def _setting(rm: RodModel) -> dict:
    f = rm.spec.fluid
    return {"fluid": f.model, "added_mass": bool(f.added_mass), "timestep": float(rm.model.opt.timestep),
            "links": rm.spec.n_links, "constraint_length": rm.spec.length_constraint.length,
            "frictionloss": rm.spec.mount.frictionloss, "damping": rm.spec.mount.damping}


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


# ------------------------------------------------------------------------------------ 2. threshold
def _half_wave(offset: float, amplitude: float, frequency: float, sign: float):
    """Servo command: one half-wave offset + sign * A sin(2 pi f t) for t < 1/(2f), then offset."""
    half = 0.5 / frequency
    w = 2.0 * math.pi * frequency

    def control(t):
        return [offset + sign * amplitude * math.sin(w * t) if t < half else offset]
    return control


@dataclass
class SnapTrial:
    amplitude_deg: float
    snapped: bool
    crossed: bool          # w changed sign at some time
    w_end: float           # mid-point deflection at the end [m]
    w_rest: float          # the rest shape's (starting) deflection [m]


def snaps(rm: RodModel, amplitude_deg: float, frequency: float, side: int = 1, hold: float = 1.0,
          check: float = 0.5, start: Equilibrium | None = None, counter: _Counter | None = None) -> SnapTrial:
    """Does one servo half-wave of ``amplitude_deg`` at ``frequency`` snap the spine from ``side``?

    From rest on ``side`` the servo turns towards the other side (offset - side A sin(2 pi f t)
    for half a period), then holds its offset for ``hold`` [s]. Snapped: the mid-point deflection w
    changed sign, stayed on the other side throughout the last ``check`` [s], and ends at least
    half the rest deflection deep into the other well."""
    if not 0.0 < check <= hold:
        raise InputError("snap check window must lie within the hold time")
    eq = start or equilibrium(rm, side)
    half = 0.5 / frequency
    ctl = _half_wave(rm.spec.motor.offset, math.radians(amplitude_deg), frequency, -side)
    run = _simulate(rm, half + hold, start=eq, control=ctl, counter=counter,
                    sample_rate=max(200.0, 40 * frequency))
    t, w = run.traj.t, run.w * side          # > 0 on the starting side
    crossed = bool(np.any(w < 0))
    tail = t >= t[-1] - check - 1e-12
    snapped = crossed and bool(np.all(w[tail] < 0)) and w[-1] < -0.5 * abs(eq.w)
    return SnapTrial(amplitude_deg=float(amplitude_deg), snapped=bool(snapped), crossed=crossed,
                     w_end=float(run.w[-1]), w_rest=float(eq.w))


@dataclass
class ThresholdResult:
    amplitude_deg: float        # the smallest amplitude found to snap (upper end of the bracket)
    bracket_deg: tuple          # (largest that did not snap, smallest that did)
    frequency: float
    tolerance_deg: float
    simulations: int
    trials: list
    static_fold_deg: float      # quasi-static snap angle (no dynamics), for comparison
    setting: dict = field(default_factory=dict)


def threshold(spec=None, overrides=(), frequency: float | None = None, tolerance_deg: float = 1.0,
              lo_deg: float = 0.0, hi_deg: float | None = None, side: int = 1, hold: float = 1.0,
              check: float = 0.5) -> ThresholdResult:
    """Smallest servo amplitude [deg] that snaps the spine through at ``frequency`` (bisection).

    The bracket starts at [lo_deg, hi_deg] (default [0, the spec's amplitude]; 0 needs no
    simulation: a servo at rest cannot snap it); ``hi_deg`` is raised by 25 % steps up to 180 deg
    until it snaps. Bisection stops when the bracket is at most ``tolerance_deg`` wide."""
    if not (tolerance_deg > 0 and math.isfinite(tolerance_deg)):
        raise InputError(f"--tolerance-deg: must be a positive number, got {tolerance_deg}")
    s = load(spec, overrides)
    if frequency is not None:
        if not (frequency > 0 and math.isfinite(frequency)):
            raise InputError(f"--frequency: must be a positive number [Hz], got {frequency}")
        s = _with(s, frequency=frequency)
    f = s.motor.frequency
    if not f > 0:
        raise SpecError("motor.frequency", "the threshold needs a positive servo frequency")
    rm = build(s)
    eq = equilibrium(rm, side)
    counter = _Counter()
    trials = []

    def trial(a):
        r = snaps(rm, a, f, side, hold=hold, check=check, start=eq, counter=counter)
        trials.append(r)
        return r.snapped

    lo = float(lo_deg)
    hi = float(hi_deg) if hi_deg is not None else max(math.degrees(abs(s.motor.amplitude)), lo + tolerance_deg)
    if not 0.0 <= lo < hi <= 180.0:
        raise InputError(f"threshold bracket [{lo:g}, {hi:g}] deg must satisfy 0 <= lo < hi <= 180")
    if lo > 0 and trial(lo):
        raise InputError(f"the spine already snaps at the lower bracket end {lo:g} deg")
    while not trial(hi):
        if hi >= 180.0:
            raise InputError(f"the spine does not snap at {f:g} Hz for any amplitude up to 180 deg")
        lo, hi = hi, min(180.0, hi * 1.25)
    while hi - lo > tolerance_deg:
        mid = 0.5 * (lo + hi)
        if trial(mid):
            hi = mid
        else:
            lo = mid
    return ThresholdResult(amplitude_deg=hi, bracket_deg=(lo, hi), frequency=f, tolerance_deg=tolerance_deg,
                           simulations=counter.n, trials=trials, static_fold_deg=static_fold(rm, side),
                           setting=_setting(rm))


# ---------------------------------------------------------------------------------------- 3. speed
def gait_side(spec: Spec) -> int:
    """The state the servo's first half-wave snaps (the runs start at rest in it)."""
    m = spec.motor
    first = float(m.target(0.25 / m.frequency)) - m.offset if m.frequency > 0 else 0.0
    return -1 if first >= 0 else 1


@dataclass
class SpeedResult:
    speed: float            # mean forward speed along the nose [m/s]
    lateral: float          # mean speed along the body +y [m/s]
    stderr: float           # standard error of the forward slope [m/s]
    window: tuple           # regression window [s]
    snaps: int              # times the mid-point deflection changed sign
    constraint_length: float
    amplitude_deg: float
    frequency: float
    frictionloss: float
    damping: float
    setting: dict = field(default_factory=dict)
    run: object = field(default=None, repr=False, compare=False)


def speed(spec=None, overrides=(), *, length=None, amplitude_deg=None, frequency=None, frictionloss=None,
          damping=None, window=None, counter: _Counter | None = None, keep_run: bool = False) -> SpeedResult:
    """Mean forward swimming speed [m/s] by linear regression of the head position.

    The run starts at rest (:func:`equilibrium`) in the state the first half-wave snaps, lasts
    ``simulation.duration`` (4.5 s in the shipped spec) and is regressed over ``window`` (default:
    the whole run, 003's 4.5 s truncation). Forward is the nose direction (body -x); the gantry
    keeps it fixed."""
    from prb_swim.engine import metrics

    s = _with(load(spec, overrides), length=length, amplitude_deg=amplitude_deg, frequency=frequency,
              frictionloss=frictionloss, damping=damping)
    _check_spine(s)
    rm = build(s)
    dur = s.simulation.duration
    win = None if window is None else (float(window[0]), float(window[1]))
    if win is not None and not (0.0 <= win[0] < win[1] <= dur + 1e-9):
        raise InputError(f"speed window {win} must lie within the run [0, {dur:g}] s")
    eq = equilibrium(rm, gait_side(s))
    run = _simulate(rm, dur, start=eq, counter=counter)
    tr = run.traj
    fit = metrics.mean_speed(tr.t, tr.head_pos, win)
    fwd = forward_axis(rm, tr)[0]
    lat = _holder_rotation(rm, tr)[0] @ np.array([0.0, 0.0, -1.0])   # body +y in world
    v = np.asarray(fit.velocity, float)
    se = float(np.sqrt(np.sum((np.asarray(fit.stderr) * fwd) ** 2)))
    snaps_n = int(np.sum(np.diff(np.sign(run.w)) != 0))
    return SpeedResult(speed=float(v @ fwd), lateral=float(v @ lat), stderr=se, window=fit.window, snaps=snaps_n,
                       constraint_length=s.length_constraint.length,
                       amplitude_deg=math.degrees(s.motor.amplitude), frequency=s.motor.frequency,
                       frictionloss=s.mount.frictionloss, damping=s.mount.damping, setting=_setting(rm),
                       run=run if keep_run else None)


# ---------------------------------------------------------------------------------------- 4. sweep
@dataclass
class SweepResult:
    rows: list               # SpeedResult per length, in the given order
    slope: float             # d(speed)/d(length) by least squares [m/s per m]
    shorter_is_faster: bool  # the least-squares slope is negative (003's trend)
    monotone: bool           # every shorter length is faster than every longer one
    ratio: float             # speed at the shortest / at the longest length
    simulations: int


def sweep(spec=None, overrides=(), lengths=(0.18, 0.20, 0.22, 0.24, 0.26), **kw) -> SweepResult:
    """Mean forward speed against constraint length (one run per length)."""
    lengths = [float(x) for x in lengths]
    if len(lengths) < 2:
        raise InputError("--lengths: give at least two constraint lengths")
    base = load(spec, overrides)
    for x in lengths:
        if not (x > 0 and math.isfinite(x) and x < base.length):
            raise InputError(f"--lengths: {x!r} is not a constraint length in (0, {base.length:g}) m")
    rows = [speed(base, length=x, **kw) for x in lengths]
    L = np.array(lengths)
    v = np.array([r.speed for r in rows])
    slope = float(np.polyfit(L, v, 1)[0])
    i_short, i_long = int(np.argmin(L)), int(np.argmax(L))
    ratio = float(v[i_short] / v[i_long]) if v[i_long] != 0 else float("inf")
    order = np.argsort(L)
    monotone = bool(np.all(np.diff(v[order]) < 0))
    return SweepResult(rows=rows, slope=slope, shorter_is_faster=bool(slope < 0), monotone=monotone, ratio=ratio,
                       simulations=len(rows))


def sweep_csv(result: SweepResult) -> str:
    lines = ["constraint_length,speed,lateral_speed,speed_stderr,snaps,amplitude_deg,frequency,frictionloss"]
    for r in result.rows:
        lines.append(f"{r.constraint_length:.6g},{r.speed:.6g},{r.lateral:.6g},{r.stderr:.3g},{r.snaps},"
                     f"{r.amplitude_deg:.6g},{r.frequency:.6g},{r.frictionloss:.6g}")
    return "\n".join(lines) + "\n"


def plot_sweep(result: SweepResult, path: str, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from prb_swim.core.io import atomic_path

    L = np.array([r.constraint_length for r in result.rows]) * 1e3
    v = np.array([r.speed for r in result.rows]) * 1e3
    se = np.array([r.stderr for r in result.rows]) * 1e3
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    ax.errorbar(L, v, yerr=se, fmt="o-", capsize=3, label="simulated (regression, +- s.e.)")
    ax.set_xlabel("constraint length [mm]")
    ax.set_ylabel("mean forward speed [mm/s]")
    ax.set_title(title or f"speed vs constraint length (slope {result.slope:.3g} mm/s per mm)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


# ------------------------------------------------------------------------------------- 5. optimize
@dataclass
class OptimizeResult:
    length: float
    amplitude_deg: float
    speed: float
    simulations: int
    budget: int
    method: str
    history: list            # (length, amplitude_deg, speed) per simulation, in order
    bounds: dict = field(default_factory=dict)
    message: str = ""


def optimize(spec=None, overrides=(), length_bounds=(0.18, 0.26), amplitude_bounds_deg=(80.0, 130.0),
             max_simulations: int = 40, grid: int | None = None, snap_aware: bool = True) -> OptimizeResult:
    """Maximise the mean forward speed over (constraint length, servo amplitude) within bounds.

    The speed has a cliff: below the snap-through threshold, which falls as the constraint
    lengthens (97 deg at 180 mm, 74 deg at 260 mm, quasi-statically), the spine does not snap and
    hardly moves, and the fastest gaits lie just above it. With ``snap_aware`` (default) the
    amplitude is therefore searched as a fraction u of [max(lo, fold(L)), hi], where fold(L) is the
    quasi-static snap angle of that length (:func:`static_fold`, statics only, no simulation), so
    the cliff lies along an edge of the search box instead of across it.

    A coarse grid (``grid`` x ``grid``; default 3 x 3 when the budget allows, 2 x 2 below 15
    simulations) on scaled coordinates locates the basin; SciPy's bounded Nelder-Mead (derivative-
    free, tolerant of the non-smooth objective) refines from the best point, restarted with a halved
    simplex while it improves and budget remains (tolerances: 0.5 % of each range, 0.1 mm/s).
    Every simulation counts against ``max_simulations``; repeated points are not re-simulated."""
    import scipy.optimize

    lb = tuple(float(x) for x in length_bounds)
    ab = tuple(float(x) for x in amplitude_bounds_deg)
    base = load(spec, overrides)
    if isinstance(max_simulations, bool) or not (isinstance(max_simulations, int) and max_simulations >= 1):
        raise InputError(f"--max-simulations: must be a positive integer, got {max_simulations}")
    if not (all(math.isfinite(x) for x in lb + ab) and 0 < lb[0] < lb[1] < base.length):
        raise InputError(f"--length-bounds: need 0 < LO < HI < {base.length:g} m, got {lb[0]:g} {lb[1]:g}")
    if not 0 < ab[0] < ab[1] <= 180:
        raise InputError(f"--amplitude-bounds-deg: need 0 < LO < HI <= 180, got {ab[0]:g} {ab[1]:g}")
    counter = _Counter(max_simulations)
    history = []
    cache = {}
    folds = {}

    def fold(L):
        key = round(L, 6)
        if key not in folds:
            try:
                folds[key] = static_fold(build(_with(base, length=L)), gait_side(base), step_deg=5.0, tol_deg=0.25)
            except SpecError:
                folds[key] = ab[0]
        return folds[key]

    def to_phys(z):
        z = np.clip(np.asarray(z, float), 0.0, 1.0)
        L = lb[0] + z[0] * (lb[1] - lb[0])
        a0 = min(max(ab[0], fold(L)), ab[1]) if snap_aware else ab[0]
        return L, a0 + z[1] * (ab[1] - a0)

    def objective(z):
        L, A = to_phys(z)
        key = (round(L, 9), round(A, 7))
        if key not in cache:
            try:
                r = speed(base, length=L, amplitude_deg=A, counter=counter)
                v = r.speed
            except SpecError:            # no rest shape the servo can hold: not a design
                counter.tick()
                v = -1.0
            cache[key] = v
            history.append((L, A, v))
        return -cache[key]

    if grid is None:
        grid = 3 if max_simulations >= 15 else (2 if max_simulations >= 6 else 1)
    ticks = [0.5] if grid == 1 else list(np.linspace(0.0, 1.0, grid))
    uticks = [0.5] if grid == 1 else list(np.linspace(1.0 / (2 * grid), 1.0 - 1.0 / (2 * grid), grid))
    pts = [np.array([a, b]) for a in ticks for b in uticks]
    message = ""
    restarts = 0
    try:
        for z in pts:
            objective(z)
        zb = min(pts, key=lambda z: objective(z))
        step = 0.5 / max(grid - 1, 1)
        best = objective(zb)
        while True:
            simplex = np.array([zb, zb + [step if zb[0] < 0.5 else -step, 0.0],
                                zb + [0.0, step if zb[1] < 0.5 else -step]])
            r = scipy.optimize.minimize(objective, zb, method="Nelder-Mead", bounds=[(0, 1), (0, 1)],
                                        options={"initial_simplex": simplex, "xatol": 5e-3, "fatol": 1e-4,
                                                 "maxfev": 10 * max_simulations})
            message = f"Nelder-Mead: {r.message}"
            if r.fun >= best - 1e-4 or restarts >= 3:
                break
            best, zb, step = r.fun, np.clip(r.x, 0, 1), step / 2
            restarts += 1
    except _Budget:
        message = f"stopped at the budget of {max_simulations} simulations"
    L, A, v = max(history, key=lambda h: h[2])
    how = "amplitude above the quasi-static snap angle, " if snap_aware else ""
    return OptimizeResult(length=L, amplitude_deg=A, speed=v, simulations=counter.n, budget=max_simulations,
                          method=f"{how}{grid}x{grid} grid + bounded Nelder-Mead (scipy), {restarts} restarts",
                          history=history, bounds={"length": lb, "amplitude_deg": ab}, message=message)


# ----------------------------------------------------------------------------------- 6. fit gantry
SPEED_COLUMNS = ("constraint_length", "speed")


def read_speeds(path: str) -> dict:
    """Measured mean speeds: a CSV with a header holding ``constraint_length`` [m] and ``speed``
    [m/s] (one row per run; other columns are ignored; ``#`` lines are comments).

    Returns {constraint_length: (n,) speeds}, lengths in ascending order. Raises InputError naming
    the problem (missing file or column, non-numeric, NaN, non-positive values, fewer than two
    lengths)."""
    from prb_swim.core.io import read_text

    text = read_text(path, "file")
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)
            and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{path}: empty (needs a header with {', '.join(SPEED_COLUMNS)} and data rows)")
    head = [h.strip().lower() for h in rows[0]]
    for c in SPEED_COLUMNS:
        if c not in head:
            raise InputError(f"{path}: missing column {c!r} (header: {', '.join(head)})")
    if len(rows) < 2:
        raise InputError(f"{path}: no data rows")
    il, iv = head.index("constraint_length"), head.index("speed")
    out: dict = {}
    for n, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise InputError(f"{path}: data row {n - 1} has {len(r)} fields, the header {len(head)}")
        try:
            L, v = float(r[il]), float(r[iv])
        except ValueError:
            raise InputError(f"{path}: data row {n - 1}: non-numeric value") from None
        if not (math.isfinite(L) and math.isfinite(v)):
            raise InputError(f"{path}: data row {n - 1}: NaN or infinite value")
        if L <= 0:
            raise InputError(f"{path}: data row {n - 1}: constraint_length must be positive [m], got {L:g}")
        if v <= 0:
            raise InputError(f"{path}: data row {n - 1}: speed must be positive [m/s] (forward), got {v:g}")
        out.setdefault(round(L, 9), []).append(v)
    if len(out) < 2:
        raise InputError(f"{path}: needs speeds at two or more constraint lengths (got {len(out)}); "
                         "the calibration fits each length and averages")
    return {L: np.array(out[L]) for L in sorted(out)}


@dataclass
class LengthFit:
    constraint_length: float
    runs: int
    measured_mean: float
    measured_std: float      # run-to-run (ddof 1; nan for one run)
    value: float             # the friction reproducing the measured mean
    ci95: tuple | None       # from the measured mean's 95 % interval through the local slope
    slope: float             # d speed / d friction at the root [m/s per unit]
    simulations: int


@dataclass
class GantryFit:
    parameter: str           # "frictionloss" [N] or "damping" [N s/m] of the gantry slides
    unit: str
    value: float             # the average over lengths (003's calibrated value)
    spread: float            # standard deviation of the per-length values (ddof 1)
    ci95: tuple              # mean +- t(0.975, n-1) spread / sqrt(n)
    per_length: list         # LengthFit
    simulated_at_value: dict # length -> simulated speed at the averaged value
    rmse: float              # measured runs against the simulation at the averaged value [m/s]
    cost: float
    simulations: int
    bounds: tuple
    setting: dict = field(default_factory=dict)


def _root(fun, f0: float, lo: float, hi: float, target: float, L: float, unit: str, rtol: float):
    """Friction f in [lo, hi] with fun(f) = target (speed falls with friction), from f0."""
    import scipy.optimize

    cache = {}

    def g(f):
        f = float(f)
        if f not in cache:
            cache[f] = fun(f)
        return cache[f] - target

    a = min(max(f0, lo), hi)
    if g(a) > 0:                                   # too fast: more friction
        b = a
        while g(b) > 0:
            if b >= hi:
                raise InputError(f"constraint length {L:g} m: the model is faster than the measured "
                                 f"{target:.4g} m/s for every friction up to {hi:g} {unit}")
            a, b = b, min(hi, max(2.0 * b, b + 0.02 * (hi - lo)))
    else:                                          # too slow: less friction
        b = a
        while g(a) <= 0:
            if a <= lo:
                raise InputError(f"constraint length {L:g} m: the measured {target:.4g} m/s exceeds the "
                                 f"model's speed with no friction ({cache[lo] + target:.4g} m/s)")
            b, a = a, (lo if a < 0.05 * (hi - lo) + lo else 0.5 * a)
    root = scipy.optimize.brentq(g, a, b, xtol=max(1e-6, 1e-4 * (hi - lo)), rtol=rtol, maxiter=40)
    pts = sorted(cache)
    # local slope from the two evaluations bracketing the root most tightly
    below = max([p for p in pts if p <= root], default=pts[0])
    above = min([p for p in pts if p > root], default=pts[-1])
    if above == below:
        above = max(p for p in pts if p != below)
    slope = (cache[above] - cache[below]) / (above - below)
    return root, slope, len(cache)


def fit_gantry(data, spec=None, overrides=(), parameter: str = "frictionloss", bounds=(0.0, 2.0),
               rtol: float = 1e-3, validate: bool = True) -> GantryFit:
    """Calibrate the gantry friction to measured mean speeds (003 Sec. 3).

    For each constraint length, a 1-D root find (Brent, after bracketing from the spec's value)
    on the slides' ``parameter`` ("frictionloss" [N], the default, or "damping" [N s/m]) makes
    the simulated mean speed (:func:`speed`) equal the mean of the measured runs; the calibrated
    value is the average over the lengths, its spread their standard deviation. ``data``: a CSV
    path (:func:`read_speeds`) or {length: speeds}."""
    import scipy.stats

    if parameter not in ("frictionloss", "damping"):
        raise InputError(f"parameter must be 'frictionloss' or 'damping', got {parameter!r}")
    unit = "N" if parameter == "frictionloss" else "N s/m"
    meas = read_speeds(data) if isinstance(data, (str, os.PathLike)) else {float(k): np.asarray(v, float)
                                                                          for k, v in data.items()}
    if len(meas) < 2:
        raise InputError("the gantry fit needs measured speeds at two or more constraint lengths")
    base = load(spec, overrides)
    lo, hi = float(bounds[0]), float(bounds[1])
    for L in meas:
        if not 0 < L < base.length:
            raise InputError(f"constraint length {L:g} m must lie in (0, {base.length:g}) m")
    f_spec = getattr(base.mount, parameter)
    f0 = f_spec if lo < f_spec < hi else lo + 0.05 * (hi - lo)
    counter = _Counter()
    per = []
    for L, runs in meas.items():
        n0 = counter.n

        def fun(f, L=L):
            return speed(base, length=L, counter=counter, **{parameter: f}).speed

        target = float(np.mean(runs))
        root, slope, _ = _root(fun, f0, lo, hi, target, L, unit, rtol)
        n = len(runs)
        std = float(np.std(runs, ddof=1)) if n > 1 else float("nan")
        ci = None
        if n > 1 and slope != 0:
            half = float(scipy.stats.t.ppf(0.975, n - 1) * std / math.sqrt(n) / abs(slope))
            ci = (float(root - half), float(root + half))
        per.append(LengthFit(constraint_length=L, runs=n, measured_mean=target, measured_std=std, value=float(root),
                             ci95=ci, slope=slope, simulations=counter.n - n0))
    vals = np.array([p.value for p in per])
    mean = float(vals.mean())
    spread = float(vals.std(ddof=1))
    half = float(scipy.stats.t.ppf(0.975, len(vals) - 1) * spread / math.sqrt(len(vals)))
    sim, resid = {}, []
    if validate:
        for L, runs in meas.items():
            sim[L] = speed(base, length=L, counter=counter, **{parameter: mean}).speed
            resid.extend(list(runs - sim[L]))
    resid = np.array(resid)
    rmse = float(np.sqrt(np.mean(resid ** 2))) if resid.size else float("nan")
    rm_setting = build(base)
    return GantryFit(parameter=parameter, unit=unit, value=mean, spread=spread, ci95=(mean - half, mean + half),
                     per_length=per, simulated_at_value=sim, rmse=rmse,
                     cost=float(0.5 * np.sum(resid ** 2)) if resid.size else float("nan"),
                     simulations=counter.n, bounds=(lo, hi), setting=_setting(rm_setting))


def gantry_record(fit: GantryFit, data_path=None, spec_path=None, spec_data=None, argv=None):
    """The fit as a :class:`prb_swim.core.records.FitRecord` (kind "gantry")."""
    from prb_swim.core.records import FitRecord, Param, provenance

    n = len(fit.per_length)
    p = Param(name=fit.parameter, value=fit.value, unit=fit.unit, bounds=fit.bounds, ci95=fit.ci95,
              stderr=fit.spread / math.sqrt(n))
    stats = {"cost": fit.cost, "rmse": fit.rmse, "nfev": fit.simulations, "status": 1,
             "message": f"per-length Brent root finds averaged over {n} lengths",
             "n_data": int(sum(x.runs for x in fit.per_length)), "n_lengths": n, "spread": fit.spread}
    extra = {"spec_key": f"mount.{fit.parameter}",
             "method": "003 Sec. 3: per constraint length, a 1-D root find (Brent) of the simulated mean "
                       "speed against the mean measured speed; the calibrated value is the average over "
                       "lengths; ci95 = mean +- t(0.975, n-1) spread / sqrt(n)",
             "per_length": [{"constraint_length": x.constraint_length, "runs": x.runs,
                             "measured_mean": x.measured_mean, "measured_std": x.measured_std,
                             "value": x.value, "ci95": None if x.ci95 is None else list(x.ci95),
                             "slope": x.slope, "simulations": x.simulations,
                             "simulated_at_value": fit.simulated_at_value.get(x.constraint_length)}
                            for x in fit.per_length],
             "setting": fit.setting}
    return FitRecord(kind="gantry", parameters={fit.parameter: p}, statistics=stats,
                     provenance=provenance(data_path=data_path, spec_path=spec_path, argv=argv, spec_data=spec_data),
                     extra=extra)


def synthesize_speeds(spec=None, overrides=(), lengths=(0.18, 0.20, 0.22, 0.24, 0.26), runs: int = 4,
                      frictionloss: float = 0.06, noise: float = 0.05, seed: int = 0) -> dict:
    """Synthetic 'measured' speeds: the model's mean speed at each length with the gantry friction
    ``frictionloss`` [N], times (1 + noise * N(0, 1)) per run (seeded). Returns {length: speeds}."""
    base = load(spec, overrides)
    rng = np.random.default_rng(seed)
    out = {}
    for L in lengths:
        v = speed(base, length=L, frictionloss=frictionloss).speed
        out[float(L)] = v * (1.0 + noise * rng.standard_normal(runs))
    return out


def plot_gantry(fit: GantryFit, meas: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from prb_swim.core.io import atomic_path

    fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for L, runs in meas.items():
        ax[0].plot(np.full(len(runs), L * 1e3), np.asarray(runs) * 1e3, "o", color="tab:red", alpha=0.6)
    Ls = np.array([x.constraint_length for x in fit.per_length])
    ax[0].plot(Ls * 1e3, [x.measured_mean * 1e3 for x in fit.per_length], "-", color="tab:red", label="measured mean")
    if fit.simulated_at_value:
        ax[0].plot(Ls * 1e3, [fit.simulated_at_value[L] * 1e3 for L in Ls], "s--", color="tab:blue",
                   label=f"simulated, {fit.parameter} = {fit.value:.4g} {fit.unit}")
    ax[0].set_xlabel("constraint length [mm]")
    ax[0].set_ylabel("mean forward speed [mm/s]")
    ax[0].legend(fontsize=8)
    vals = [x.value for x in fit.per_length]
    err = [[x.value - x.ci95[0] if x.ci95 else 0 for x in fit.per_length],
           [x.ci95[1] - x.value if x.ci95 else 0 for x in fit.per_length]]
    ax[1].errorbar(Ls * 1e3, vals, yerr=err, fmt="o", capsize=3, label="per-length fit (95 % CI)")
    ax[1].axhline(fit.value, color="k", label=f"average {fit.value:.4g} {fit.unit}")
    ax[1].axhspan(fit.ci95[0], fit.ci95[1], color="k", alpha=0.1, label="95 % CI of the average")
    ax[1].set_xlabel("constraint length [mm]")
    ax[1].set_ylabel(f"gantry {fit.parameter} [{fit.unit}]")
    ax[1].legend(fontsize=8)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


# ---------------------------------------------------------------------------------------- CLI plots
def plot_states(r: StatesResult, path: str, spec=None, overrides=()) -> None:
    """The two mirror C states (PNG, atomic), body frame [mm]: the static rest shapes of the chain
    (:func:`equilibrium`, servo at zero; the settled runs lie within ``equilibrium_error`` of
    them), the bar, and the settled runs' tip and mid-length points."""
    from prb_swim.media.plot import _save, plt

    rm = build(_with(load(spec, overrides), amplitude_deg=0.0))
    lc = rm.spec.length_constraint.length
    fig, ax = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
    ax.plot([0.0, lc * 1e3], [0.0, 0.0], "-", color="0.3", lw=3, alpha=0.5, label=f"bar ({lc * 1e3:g} mm)")
    for st, c, name in ((r.plus, "tab:blue", "+ (left)"), (r.minus, "tab:orange", "- (right)")):
        eq = equilibrium(rm, st.side or (1 if st is r.plus else -1))
        p = eq.points * 1e3
        ax.plot(p[:, 0], p[:, 1], "-o", ms=3, lw=1.2, color=c, label=f"state {name}: static rest shape")
        ax.plot(*(np.array(st.mid) * 1e3), "D", ms=8, mfc="none", mew=1.5, color=c,
                label=f"state {name}: settled mid-length point, w = {st.w * 1e3:+.1f} mm")
        ax.plot(*(np.array(st.tip) * 1e3), "s", ms=8, mfc="none", mew=1.5, color=c,
                label="settled tips (both states)" if st is r.plus else None)
    ax.plot(0.0, 0.0, "k^", ms=9, label="servo axis (base)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("body x, servo -> tail [mm]")
    ax.set_ylabel("body y (left) [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"bistable states, servo at zero; mirror error {r.shape_mirror_error:.2g} m\n"
                 f"{_fmt_setting(r.setting)}", fontsize=9)
    _save(fig, path)


def plot_threshold(r: ThresholdResult, path: str) -> None:
    """The bisection's trials (PNG, atomic): each trial's final mid-point deflection over its rest
    deflection (+1: stayed, -1: snapped fully) against the servo amplitude [deg], in trial order,
    the threshold, its bracket and the quasi-static fold."""
    from prb_swim.media.plot import _save, plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.axvspan(*r.bracket_deg, color="0.9", label=f"bracket {r.bracket_deg[0]:.2f}..{r.bracket_deg[1]:.2f} deg")
    for snapped, c, m, lab in ((True, "tab:green", "o", "snapped"), (False, "tab:red", "x", "did not snap")):
        tr = [(i, x) for i, x in enumerate(r.trials) if x.snapped == snapped]
        if tr:
            ax.plot([x.amplitude_deg for _, x in tr], [x.w_end / abs(x.w_rest) for _, x in tr], m, ms=8, mew=2,
                    color=c, label=lab)
            for i, x in tr:
                ax.annotate(str(i + 1), (x.amplitude_deg, x.w_end / abs(x.w_rest)), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
    ax.axvline(r.amplitude_deg, color="k", lw=1.2, label=f"threshold {r.amplitude_deg:.2f} deg")
    ax.axvline(r.static_fold_deg, color="tab:purple", ls="--", lw=1,
               label=f"quasi-static fold {r.static_fold_deg:.2f} deg")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylim(-1.3, 1.3)
    ax.set_xlabel("servo amplitude [deg]")
    ax.set_ylabel("final / rest mid-point deflection [-]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left")
    ax.set_title(f"snap-through threshold at {r.frequency:g} Hz (numbers: trial order)\n"
                 f"{_fmt_setting(r.setting)}", fontsize=9)
    _save(fig, path)


def plot_speed(r: SpeedResult, path: str, spec=None, overrides=()) -> None:
    """One speed run (PNG, atomic; ``r`` from ``speed(..., keep_run=True)``): the head's forward
    displacement [mm] against time with the regression line whose slope is the speed, and the
    head's path in the horizontal plane [mm] with the strip's shape at nine instants."""
    from prb_swim.media.plot import _save, draw_trajectory, plt

    if r.run is None:
        raise InputError("plot_speed: the speed result has no run (call speed(..., keep_run=True))")
    tr = r.run.traj
    fwd = forward_axis(build(load(spec, overrides)), tr)[0]
    x = (tr.head_pos - tr.head_pos[0]) @ fwd
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    ax[0].plot(tr.t, x * 1e3, "-", lw=1, label="head, along the nose")
    t0, t1 = r.window
    sel = (tr.t >= t0 - 1e-12) & (tr.t <= t1 + 1e-12)
    icpt = float(np.mean(x[sel]) - r.speed * np.mean(tr.t[sel]))
    ax[0].plot([t0, t1], [(icpt + r.speed * t0) * 1e3, (icpt + r.speed * t1) * 1e3], "--", color="k",
               label=f"regression: {r.speed * 1e3:.2f} +- {r.stderr * 1e3:.2g} mm/s")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("forward displacement [mm]")
    ax[0].grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"{r.constraint_length * 1e3:g} mm bar, {r.amplitude_deg:g} deg, {r.frequency:g} Hz, "
                    f"{r.snaps} snaps", fontsize=9)
    for i in np.unique(np.linspace(0, len(tr.t) - 1, 9).astype(int)):
        pts = np.vstack([tr.link_pos[i], tr.tip_pos[i][None]])[:, :2] * 1e3
        ax[1].plot(pts[:, 0], pts[:, 1], "-", lw=0.8, alpha=0.6, color=plt.cm.viridis(tr.t[i] / max(tr.t[-1], 1e-12)))
    ax[1].plot([], [], "-", color=plt.cm.viridis(0.5), label="strip (colour = time)")
    draw_trajectory(ax[1], [("head", tr.head_pos[:, :2])], scale=1e3)
    ax[1].set_xlabel("world x [mm]")
    ax[1].set_ylabel("world y [mm]")
    ax[1].set_title(f"top view; lateral drift {r.lateral * 1e3:+.2f} mm/s", fontsize=9)
    fig.suptitle(f"spine speed ({_fmt_setting(r.setting)})", fontsize=10)
    _save(fig, path)


def plot_optimize(r: OptimizeResult, path: str) -> None:
    """The optimiser's evaluations (PNG, atomic): constraint length [mm] x servo amplitude [deg],
    coloured by mean speed [mm/s], numbered in order, the optimum starred, the bounds boxed; points
    that are not designs (no rest shape the servo holds) marked x."""
    from prb_swim.media.plot import _save, plt

    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    (l0, l1), (a0, a1) = r.bounds["length"], r.bounds["amplitude_deg"]
    ax.add_patch(plt.Rectangle((l0 * 1e3, a0), (l1 - l0) * 1e3, a1 - a0, fill=False, ls=":", color="0.4"))
    h = np.array([(L, A, v) for L, A, v in r.history], float).reshape(-1, 3)
    ok = h[:, 2] != -1.0            # -1: the objective's mark of a point that is not a design
    if ok.any():
        sc = ax.scatter(h[ok, 0] * 1e3, h[ok, 1], c=h[ok, 2] * 1e3, cmap="viridis", s=45, edgecolors="k", zorder=3)
        fig.colorbar(sc, ax=ax, label="mean forward speed [mm/s]")
    if (~ok).any():
        ax.plot(h[~ok, 0] * 1e3, h[~ok, 1], "x", color="tab:red", ms=8, mew=2, label="not a design", zorder=3)
    ax.plot(h[:, 0] * 1e3, h[:, 1], "-", color="0.6", lw=0.6, zorder=2)
    for i, (L, A, _) in enumerate(h):
        ax.annotate(str(i + 1), (L * 1e3, A), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.plot(r.length * 1e3, r.amplitude_deg, "*", ms=22, mfc="none", mec="tab:orange", mew=1.5, zorder=4,
            label=f"best: {r.length * 1e3:.1f} mm, {r.amplitude_deg:.1f} deg, {r.speed * 1e3:.2f} mm/s")
    ax.set_xlabel("constraint length [mm]")
    ax.set_ylabel("servo amplitude [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"spine optimisation: {r.simulations} simulations (budget {r.budget}); numbers: order", fontsize=9)
    _save(fig, path)


# ---------------------------------------------------------------------------------------------- CLI
def _spec_arg(args) -> str:
    return args.spec if getattr(args, "spec", None) else SPEC_PATH


def _jsonable(obj):
    """Results (dataclasses, arrays, numpy scalars) as plain JSON; leaves as in fit records."""
    from prb_swim.core.records import _jsonable as leaf

    if hasattr(obj, "__dataclass_fields__"):
        return {k: _jsonable(v) for k, v in asdict(obj).items() if k != "run"}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return leaf(obj)


def _write_json(path, obj) -> None:
    from prb_swim.core.io import atomic_write_text

    atomic_write_text(path, json.dumps(_jsonable(obj), indent=2) + "\n")


def _fmt_setting(st: dict) -> str:
    am = "with added mass" if st.get("added_mass") else "no added mass"
    return f"fluid {st.get('fluid')} ({am}), dt {st.get('timestep'):g} s, {st.get('links')} links"


def run_cli(args) -> int:
    """``prb-swim spine states|threshold|speed|sweep [--out FILE] [--plot PNG]``: every command takes
    ``--plot`` (read as ``args.plot`` when the parser has it): states -> :func:`plot_states`,
    threshold -> :func:`plot_threshold`, speed -> :func:`plot_speed`, sweep -> :func:`plot_sweep`."""
    cmd = args.spine_command
    spec = _spec_arg(args)
    ov = list(args.set or ())
    out = getattr(args, "out", None)
    plot = getattr(args, "plot", None)
    if cmd == "states":
        check_output_dirs(out, plot)
        r = states(spec, ov)
        print(f"bistable spine, servo held at zero ({_fmt_setting(r.setting)}; settled {r.settle_time:g} s)")
        print("body frame: x from the servo towards the tail, y to the side; positions relative to the base [mm];")
        print("the tip is pinned at the bar's end, the mid-length point shows the side")
        for name, st in (("+ (left) ", r.plus), ("- (right)", r.minus)):
            print(f"  state {name}: tip ({st.tip[0] * 1e3:8.3f}, {st.tip[1] * 1e3:8.3f})  mid-length point "
                  f"({st.mid[0] * 1e3:8.3f}, {st.mid[1] * 1e3:8.3f})  max |y| {st.max_deflection * 1e3:.2f}  "
                  f"residual joint speed {st.rod_speed:.2g} rad/s")
            print(f"                 bar length error {st.constraint_error * 1e3:.4f} mm; "
                  f"off the static rest shape by {st.equilibrium_error * 1e3:.4f} mm")
        print(f"  mirror error: tip {r.tip_mirror_error:.3g} m, whole shape {r.shape_mirror_error:.3g} m; "
              f"{r.simulations} simulations")
        if plot:                                # the riskier output first: no JSON without its plot
            plot_states(r, plot, spec, ov)
        if out:
            _write_json(out, r)
        return 0
    if cmd == "threshold":
        check_output_dirs(out, plot)
        r = threshold(spec, ov, frequency=args.frequency, tolerance_deg=args.tolerance_deg)
        print(f"snap-through threshold at {r.frequency:g} Hz ({_fmt_setting(r.setting)}): "
              f"{r.amplitude_deg:.2f} deg (bracket {r.bracket_deg[0]:.2f} .. {r.bracket_deg[1]:.2f} deg, "
              f"tolerance {r.tolerance_deg:g} deg)")
        print("  trials: " + ", ".join(f"{t.amplitude_deg:.2f}{'*' if t.snapped else ''}" for t in r.trials)
              + "  (* = snapped)")
        print(f"  quasi-static fold (no dynamics): {r.static_fold_deg:.2f} deg; 003 reports 80 deg in simulation")
        print(f"  {r.simulations} simulations")
        if plot:
            plot_threshold(r, plot)
        if out:
            _write_json(out, r)
        return 0
    if cmd == "speed":
        check_output_dirs(out, plot)
        r = speed(spec, ov, keep_run=bool(plot))
        print(f"mean forward speed {r.speed * 1e3:.3f} mm/s (+- {r.stderr * 1e3:.2g} s.e.), lateral drift "
              f"{r.lateral * 1e3:.3f} mm/s; regression over {r.window[0]:g}..{r.window[1]:.4g} s")
        print(f"  constraint {r.constraint_length * 1e3:g} mm, amplitude {r.amplitude_deg:g} deg, "
              f"{r.frequency:g} Hz, gantry frictionloss {r.frictionloss:g} N, damping {r.damping:g} N s/m; "
              f"{r.snaps} snaps; {_fmt_setting(r.setting)}; 1 simulation")
        if plot:
            plot_speed(r, plot, spec, ov)
        if out:
            _write_json(out, r)
        return 0
    if cmd == "sweep":
        check_output_dirs(out, plot)
        try:
            lengths = [float(x) for x in str(args.lengths).split(",") if x.strip()]
        except ValueError:
            raise InputError(f"--lengths: not a comma-separated list of numbers: {args.lengths!r}") from None
        r = sweep(spec, ov, lengths)
        print(f"speed against constraint length ({_fmt_setting(r.rows[0].setting)}):")
        print(f"  {'length [mm]':>11} {'speed [mm/s]':>12} {'s.e.':>6} {'lateral [mm/s]':>14} {'snaps':>5}")
        for x in r.rows:
            print(f"  {x.constraint_length * 1e3:11.1f} {x.speed * 1e3:12.3f} {x.stderr * 1e3:6.2f} "
                  f"{x.lateral * 1e3:14.3f} {x.snaps:5d}")
        if r.shorter_is_faster:
            trend = "shorter constraints swim faster (as in 003)" + ("" if r.monotone else
                                                                       ", on the whole but not monotonically")
        else:
            trend = "shorter constraints do NOT swim faster (003 found they do)"
        print(f"  least-squares slope {r.slope * 1e3:.4g} mm/s per m ({r.slope:.4g} mm/s per mm); "
              f"speed at the shortest / longest = {r.ratio:.3f}: {trend}")
        print(f"  {r.simulations} simulations")
        if out:
            from prb_swim.core.io import atomic_write_text

            atomic_write_text(out, sweep_csv(r))
        if plot:
            plot_sweep(r, plot)
        return 0
    raise InputError(f"unknown spine command {cmd!r}")


def run_optimize_cli(args) -> int:
    """``prb-swim optimize spine [--out JSON] [--plot PNG]`` (the plot: :func:`plot_optimize`)."""
    out = getattr(args, "out", None)
    plot = getattr(args, "plot", None)
    check_output_dirs(out, plot)
    r = optimize(_spec_arg(args), list(args.set or ()), tuple(args.length_bounds), tuple(args.amplitude_bounds_deg),
                 args.max_simulations)
    print(f"optimum: constraint length {r.length * 1e3:.2f} mm, amplitude {r.amplitude_deg:.2f} deg -> "
          f"{r.speed * 1e3:.3f} mm/s")
    print(f"  bounds: length {r.bounds['length'][0] * 1e3:g}..{r.bounds['length'][1] * 1e3:g} mm, amplitude "
          f"{r.bounds['amplitude_deg'][0]:g}..{r.bounds['amplitude_deg'][1]:g} deg; {r.method}")
    print(f"  {r.simulations} simulations (budget {r.budget}); {r.message}")
    if plot:
        plot_optimize(r, plot)
    if out:
        _write_json(out, r)
    return 0


def run_fit_gantry_cli(args) -> int:
    """``prb-swim fit gantry SPEEDS --spec SPEC --out REC.json [--plot PNG]``."""
    plot = getattr(args, "plot", None)
    check_output_dirs(args.out, plot)
    meas = read_speeds(args.speeds)             # bad data fails here, before any simulation
    spec_path = _spec_arg(args)
    base = load(spec_path, list(args.set or ()))
    fit = fit_gantry(meas, base)
    rec = gantry_record(fit, data_path=args.speeds, spec_path=spec_path, spec_data=base.raw,
                        argv=["prb-swim"] + sys.argv[1:])
    print(f"gantry {fit.parameter} calibration ({_fmt_setting(fit.setting)}):")
    print(f"  {'length [mm]':>11} {'runs':>4} {'measured [mm/s]':>16} {fit.parameter + ' [' + fit.unit + ']':>18} "
          f"{'95 % CI':>19} {'sims':>4}")
    for x in fit.per_length:
        ci = f"{x.ci95[0]:.4f}..{x.ci95[1]:.4f}" if x.ci95 else "-"
        print(f"  {x.constraint_length * 1e3:11.1f} {x.runs:4d} {x.measured_mean * 1e3:9.3f} +- "
              f"{x.measured_std * 1e3:4.2f} {x.value:18.5f} {ci:>19} {x.simulations:4d}")
    print(f"  average {fit.value:.5f} {fit.unit}, spread (s.d. over lengths) {fit.spread:.5f}, 95 % CI "
          f"{fit.ci95[0]:.5f}..{fit.ci95[1]:.5f}; rmse of the runs at the average {fit.rmse * 1e3:.3f} mm/s")
    print(f"  {fit.simulations} simulations; 003's calibrated value: 0.090685951")
    from prb_swim.core.records import save_record

    if plot:                                    # outputs last, once everything has succeeded
        plot_gantry(fit, meas, plot)
    save_record(rec, args.out)
    print(f"  wrote {args.out}")
    return 0


# ------------------------------------------------------------------------ paper vs complete setting
def compare_settings(spec=None, data_path=None, lengths=(0.18, 0.20, 0.22, 0.24, 0.26), settings=None,
                     tolerance_deg: float = 0.25, friction_bounds=(0.0, 10.0), frequencies=(0.5, 1.0, 2.0),
                     log=None) -> dict:
    """Threshold, speeds (default design and a length sweep) and the fitted gantry friction (on
    ``data_path``, default ``models/data/spine_speeds.csv`` next to the shipped spec) under each
    setting of :data:`SETTINGS` (or ``settings``: name -> overrides). Returns name -> dict."""
    import time

    from prb_swim.engine.stability import stable_timestep

    settings = SETTINGS if settings is None else settings
    if data_path is None:
        data_path = os.path.join(os.path.dirname(os.path.abspath(SPEC_PATH if spec is None else spec)),
                                 "data", "spine_speeds.csv")
        if not os.path.exists(data_path):
            data_path = os.path.join(REPO_DIR,
                                     "models", "data", "spine_speeds.csv")
    meas = read_speeds(data_path)
    out = {}
    for name, ov in settings.items():
        t0 = time.time()
        s = load(spec, ov)
        rm = build(s)
        row = {"overrides": list(ov), "timestep": rm.model.opt.timestep,
               "stable_timestep": stable_timestep(rm.model, 1.0),
               "strip_mass": float(sum(b.structural_mass for b in rm.inertias)),
               "strip_added_mass": float(sum(b.added_mass for b in rm.inertias))}
        st = states(s)
        row["mirror_error"] = st.shape_mirror_error
        row["state_mid"] = st.plus.mid
        row["thresholds"] = {}
        for fq in frequencies:
            try:
                th = threshold(s, frequency=fq, tolerance_deg=tolerance_deg)
                row["thresholds"][fq] = (th.amplitude_deg, th.bracket_deg, th.simulations)
                row["static_fold_deg"] = th.static_fold_deg
            except InputError:             # e.g. the servo is too slow to reach the fold at all
                row["thresholds"][fq] = None
        sp = speed(s)
        row.update(speed=sp.speed, lateral=sp.lateral)
        sw = sweep(s, lengths=lengths)
        row.update(sweep={r.constraint_length: r.speed for r in sw.rows}, sweep_slope=sw.slope,
                   sweep_ratio=sw.ratio, shorter_is_faster=sw.shorter_is_faster)
        try:
            fit = fit_gantry(meas, s, bounds=friction_bounds)
            row.update(friction=fit.value, friction_spread=fit.spread, friction_ci95=fit.ci95,
                       friction_per_length={x.constraint_length: x.value for x in fit.per_length},
                       friction_rmse=fit.rmse, fit_simulations=fit.simulations, fit_error=None)
        except InputError as exc:
            row.update(friction=None, fit_error=str(exc))
        row["wall_time"] = time.time() - t0
        out[name] = row
        if log:
            log(f"{name}: done in {row['wall_time']:.0f} s")
    return out


def format_comparison(res: dict) -> str:
    names = list(res)
    rows = []

    def line(label, fn):
        vals = []
        for n in names:
            try:
                vals.append(fn(res[n]))
            except Exception:  # a missing entry (e.g. a failed fit) prints as a dash
                vals.append("-")
        rows.append(f"| {label} | " + " | ".join(vals) + " |")

    rows.append("| quantity | " + " | ".join(names) + " |")
    rows.append("|---|" + "---|" * len(names))
    line("fluid path / added mass", lambda r: " ".join(r["overrides"]) or "native (spec as shipped)")
    line("timestep used / stable limit [s]", lambda r: f"{r['timestep']:.3g} / {r['stable_timestep']:.3g}")
    line("strip mass / added mass [g]", lambda r: f"{r['strip_mass'] * 1e3:.2f} / {r['strip_added_mass'] * 1e3:.1f}")
    line("mirror error of the two states [m]", lambda r: f"{r['mirror_error']:.2g}")
    for fq in next(iter(res.values()))["thresholds"]:
        line(f"snap threshold at {fq:g} Hz [deg] (bracket, sims)",
             lambda r, fq=fq: "no snap up to 180 deg" if r["thresholds"][fq] is None else
             f"{r['thresholds'][fq][0]:.2f} ({r['thresholds'][fq][1][0]:.2f}..{r['thresholds'][fq][1][1]:.2f}, "
             f"{r['thresholds'][fq][2]})")
    line("quasi-static fold [deg]", lambda r: f"{r['static_fold_deg']:.2f}")
    line("speed, 200 mm, 115 deg, 0.0907 N [mm/s]", lambda r: f"{r['speed'] * 1e3:.2f}")
    for L in next(iter(res.values()))["sweep"]:
        line(f"speed at {L * 1e3:.0f} mm [mm/s]", lambda r, L=L: f"{r['sweep'][L] * 1e3:.2f}")
    line("sweep slope [mm/s per m]; v(short)/v(long)",
         lambda r: f"{r['sweep_slope'] * 1e3:.1f}; {r['sweep_ratio']:.3f}")
    line("shorter swims faster (003)?", lambda r: "yes" if r["shorter_is_faster"] else "no")
    line("fitted gantry frictionloss [N] (mean, s.d.)",
         lambda r: f"{r['friction']:.4f} +- {r['friction_spread']:.4f}" if r["friction"] is not None
         else f"no fit: {r['fit_error']}")
    line("per-length friction [N]", lambda r: ", ".join(f"{v:.4f}" for v in r["friction_per_length"].values()))
    line("fit rmse [mm/s] / simulations", lambda r: f"{r['friction_rmse'] * 1e3:.2f} / {r['fit_simulations']}")
    line("wall time [s]", lambda r: f"{r['wall_time']:.0f}")
    return "\n".join(rows)
