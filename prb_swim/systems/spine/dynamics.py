"""The spine's simulations: the two mirror states, snap-through, its threshold, the swimming speed.

Every run starts from a state computed by :mod:`.statics` (a rest shape, or the shape nearest a
buckled arc) and is simulated by :func:`prb_swim.engine.simulate.simulate` (the one stepping loop).

Definitions
-----------
* Snap (:func:`snaps`): starting at rest on side s, one half-wave of the servo towards -s, then
  held at zero; the strip snapped if ``w`` changed sign and stayed on side -s for the whole final
  ``check`` window, ending at least half-way into the other well.
* Mean speed (:func:`speed`): :func:`prb_swim.engine.metrics.forward_speed` (the one speed metric:
  the least-squares slope of the head position, projected on the nose) over the run's first
  ``window`` seconds (default the whole run, 4.5 s in the shipped spec, where 003 truncates its tank
  runs), starting at rest in the state that the servo's first half-wave snaps.
* :func:`evaluate_point` is the spine's sweep evaluator (``system = "spine"``): the same speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SpecError
from prb_swim.engine import metrics
from prb_swim.engine.build import RodModel, buckled_curvature, build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import overrides_for
from prb_swim.engine.stability import highest_frequency
from prb_swim.systems.spine.statics import (Equilibrium, check_spine, equilibrium, gait_side, load,
                                            mid_deflection_points, nodes, project_arc, setting_of,
                                            static_fold, with_values)

__all__ = ["BudgetSpent", "Counter", "check_timestep", "Run", "simulate_run", "holder_rotation", "body_points", "forward_axis",
           "rod_speed", "State", "StatesResult", "states", "half_wave", "SnapTrial", "snaps", "ThresholdResult",
           "threshold", "SpeedResult", "speed", "METRICS", "evaluate_point"]


class BudgetSpent(Exception):
    """The simulation budget of a :class:`Counter` is spent."""


class Counter:
    """Counts simulations; raises :class:`BudgetSpent` at the next one once ``budget`` are done."""

    def __init__(self, budget=None):
        self.n = 0
        self.budget = budget

    def tick(self):
        if self.budget is not None and self.n >= self.budget:
            raise BudgetSpent()
        self.n += 1


# ------------------------------------------------------------------------------------ simulations
def check_timestep(rm: RodModel) -> float:
    """The stable step [s] of ``rm`` (2 / omega_max, :func:`prb_swim.engine.stability.highest_frequency`:
    MuJoCo integrates joint stiffness explicitly); :class:`InputError` naming ``simulation.timestep``
    and the step needed when the model's timestep exceeds it.

    Refused, not adapted: beyond it the stiffest mode grows without bound, and MuJoCo's warnings do not
    always catch it (a first joint of k = 500 N m/rad at dt = 1e-4 s returned a threshold of 153.9 deg
    against a static fold of 72.2 deg). An automatic step would silently change a result that
    converges in dt only as O(dt) through the bar and the gantry's dry friction (module docstring)."""
    w = highest_frequency(rm.model)
    limit = float("inf") if w == 0 else 2.0 / w
    dt = float(rm.model.opt.timestep)
    if dt > limit:
        raise InputError(f"simulation.timestep = {dt:g} s is above the stable step {limit:.3g} s of the "
                         f"stiffest joint mode (2 / omega_max, omega_max = {w:.4g} rad/s): set "
                         f"--set simulation.timestep={0.5 * limit:.2g} or smaller")
    return limit


def holder_rotation(rm: RodModel, traj) -> np.ndarray:
    """(T, 3, 3) world rotation of the rod's frame at zero servo angle."""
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
    R = holder_rotation(rm, traj)
    pts = np.concatenate([traj.link_pos, traj.tip_pos[:, None, :]], axis=1) - traj.base_pos[:, None, :]
    loc = np.einsum("tji,tkj->tki", R, pts)               # R^T p: rod-frame coordinates
    return np.stack([loc[..., 0], -loc[..., 2]], axis=-1)  # y_body = -z_local (positive bend side)


def forward_axis(rm: RodModel, traj) -> np.ndarray:
    """(T, 3) world direction of the nose (the rod frame's -x)."""
    return -holder_rotation(rm, traj)[:, :, 0]


@dataclass
class Run:
    """A simulated run: traj (:class:`~prb_swim.engine.simulate.Trajectory`); points (T, N + 2, 2)
    [m] the body-frame chain; w (T,) [m] the mid-point deflection."""

    traj: object
    points: np.ndarray
    w: np.ndarray


def simulate_run(rm: RodModel, duration: float, start: Equilibrium | None = None, joint_angles=None,
                 control=None, counter: Counter | None = None, sample_rate=None) -> Run:
    """Simulate ``duration`` [s] from the rest shape ``start`` (the servo placed where it holds it)
    or from ``joint_angles`` (N,) [rad], with the servo command ``control(t) -> [rad]``."""
    check_timestep(rm)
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
    w = mid_deflection_points(pts, nodes(rm), rm.geometry.length)
    return Run(traj=traj, points=pts, w=w)


def rod_speed(rm: RodModel, traj) -> float:
    """Largest rod joint speed [rad/s] at the end of ``traj``."""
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
    s = with_values(base, amplitude_deg=0.0)
    rm = build(s)
    L = rm.geometry.length
    s_nodes = nodes(rm)
    out, finals = {}, {}
    kappa = buckled_curvature(L, rm.spec.length_constraint.length)
    n_sims = 0
    used = settle_time
    for side in (1, -1):
        q0 = project_arc(rm, -side * kappa)     # initial_curvature = -side * kappa bulges to `side`
        T = used
        while True:
            run = simulate_run(rm, T, joint_angles=q0)
            n_sims += 1
            if rod_speed(rm, run.traj) <= settled_speed or 2 * T > max_settle_time:
                break
            T *= 2
        used = max(used, T)
        p = run.points[-1]
        finals[side] = p
        eq = equilibrium(rm, int(np.sign(run.w[-1])) or side)
        j = int(np.searchsorted(s_nodes, 0.5 * L))
        a = (0.5 * L - s_nodes[j - 1]) / (s_nodes[j] - s_nodes[j - 1])
        mid = p[j - 1] * (1 - a) + p[j] * a
        clen = float(np.linalg.norm(run.traj.tip_pos[-1] - run.traj.base_pos[-1]))
        out[side] = State(side=int(np.sign(run.w[-1])), tip=tuple(map(float, p[-1])), mid=tuple(map(float, mid)),
                          w=float(run.w[-1]), max_deflection=float(np.max(np.abs(p[:, 1]))),
                          rod_speed=rod_speed(rm, run.traj),
                          equilibrium_error=float(np.max(np.linalg.norm(p - eq.points, axis=1))),
                          constraint_error=abs(clen - rm.spec.length_constraint.length))
    mirror = np.array([1.0, -1.0])
    tip_err = float(np.linalg.norm(np.array(out[1].tip) - np.array(out[-1].tip) * mirror))
    shape_err = float(np.max(np.linalg.norm(finals[1] - finals[-1] * mirror, axis=1)))
    return StatesResult(plus=out[1], minus=out[-1], tip_mirror_error=tip_err, shape_mirror_error=shape_err,
                        settle_time=used, simulations=n_sims, setting=setting_of(rm))


# ------------------------------------------------------------------------------------ 2. threshold
def half_wave(offset: float, amplitude: float, frequency: float, sign: float):
    """Servo command [rad]: one half-wave offset + sign * A sin(2 pi f t) for t < 1/(2f), then offset."""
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
          check: float = 0.5, start: Equilibrium | None = None, counter: Counter | None = None) -> SnapTrial:
    """Does one servo half-wave of ``amplitude_deg`` at ``frequency`` snap the spine from ``side``?

    From rest on ``side`` the servo turns towards the other side (offset - side A sin(2 pi f t)
    for half a period), then holds its offset for ``hold`` [s]. Snapped: the mid-point deflection w
    changed sign, stayed on the other side throughout the last ``check`` [s], and ends at least
    half the rest deflection deep into the other well."""
    if not 0.0 < check <= hold:
        raise InputError("snap check window must lie within the hold time")
    eq = start or equilibrium(rm, side)
    half = 0.5 / frequency
    ctl = half_wave(rm.spec.motor.offset, math.radians(amplitude_deg), frequency, -side)
    run = simulate_run(rm, half + hold, start=eq, control=ctl, counter=counter,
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
        s = with_values(s, frequency=frequency)
    f = s.motor.frequency
    if not f > 0:
        raise SpecError("motor.frequency", "the threshold needs a positive servo frequency")
    rm = build(s)
    eq = equilibrium(rm, side)
    counter = Counter()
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
                           setting=setting_of(rm))


# ---------------------------------------------------------------------------------------- 3. speed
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
          damping=None, window=None, counter: Counter | None = None, keep_run: bool = False) -> SpeedResult:
    """Mean forward swimming speed [m/s]: :func:`prb_swim.engine.metrics.forward_speed` of the head.

    The run starts at rest (:func:`~.statics.equilibrium`) in the state the first half-wave snaps,
    lasts ``simulation.duration`` (4.5 s in the shipped spec) and is regressed over ``window``
    (t0, t1) [s] (default: the whole run, 003's 4.5 s truncation). Forward is the nose direction
    (body -x) at the start; the gantry keeps it fixed. ``lateral`` is the same regression along
    the body +y."""
    s = with_values(load(spec, overrides), length=length, amplitude_deg=amplitude_deg, frequency=frequency,
                    frictionloss=frictionloss, damping=damping)
    check_spine(s)
    rm = build(s)
    dur = s.simulation.duration
    win = None if window is None else (float(window[0]), float(window[1]))
    if win is not None and not (0.0 <= win[0] < win[1] <= dur + 1e-9):
        raise InputError(f"speed window {win} must lie within the run [0, {dur:g}] s")
    eq = equilibrium(rm, gait_side(s))
    run = simulate_run(rm, dur, start=eq, counter=counter)
    tr = run.traj
    fwd = forward_axis(rm, tr)[0]
    lat = holder_rotation(rm, tr)[0] @ np.array([0.0, 0.0, -1.0])   # body +y in world
    v, se = metrics.forward_speed(tr.t, tr.head_pos, fwd, win)
    v_lat, _ = metrics.forward_speed(tr.t, tr.head_pos, lat, win)
    t = np.asarray(tr.t, float)
    inside = t if win is None else t[(t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)]
    snaps_n = int(np.sum(np.diff(np.sign(run.w)) != 0))
    return SpeedResult(speed=v, lateral=v_lat, stderr=se, window=(float(inside[0]), float(inside[-1])),
                       snaps=snaps_n, constraint_length=s.length_constraint.length,
                       amplitude_deg=math.degrees(s.motor.amplitude), frequency=s.motor.frequency,
                       frictionloss=s.mount.frictionloss, damping=s.mount.damping, setting=setting_of(rm),
                       run=run if keep_run else None)


# -------------------------------------------------------------------------------- sweep evaluator
#: What :func:`evaluate_point` returns.
METRICS = ("speed", "lateral", "stderr", "snaps", "power", "mid_amplitude")


def evaluate_point(base, values: dict) -> dict:
    """The spine's sweep evaluator (``system = "spine"``): ``base`` the spec path, ``values`` dotted
    overrides as Python values. One :func:`speed` run (from the computed rest shape, regressed over
    the whole run) reduced to:

    - ``speed`` [m/s], ``lateral`` [m/s], ``stderr`` [m/s], ``snaps`` [-]: as :class:`SpeedResult`;
    - ``power`` [W]: mean motor power over the whole servo cycles from the start
      (:func:`prb_swim.engine.metrics.cycle_mean`; the plain time mean of the run without a
      frequency or when it is shorter than one cycle);
    - ``mid_amplitude`` [m]: half the peak-to-peak excursion of the mid-point deflection w.

    Raises SpecError (a bad override, no rest shape), InputError, SimulationDiverged: a sweep records these as the point's error."""
    r = speed(base, overrides_for(values), keep_run=True)
    tr = r.run.traj
    t = np.asarray(tr.t, float)
    if r.frequency > 0 and (t[-1] - t[0]) * r.frequency >= 1.0 - 1e-9:
        power = float(metrics.cycle_mean(t, tr.motor_power, r.frequency, float(t[0])))
    else:                                   # no drive, or less than one cycle: the plain time mean
        power = float(np.trapezoid(tr.motor_power, t) / (t[-1] - t[0]))
    return {"speed": r.speed, "lateral": r.lateral, "stderr": r.stderr, "snaps": r.snaps, "power": power,
            "mid_amplitude": 0.5 * float(np.ptp(r.run.w))}

