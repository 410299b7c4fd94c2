"""The soft flagellum propeller of 000/001: the module, its rigs and the papers' tables.

A module is a motor hinge, a pre-curved torsion-locked hook and a conical filament (specs
``models/flagellum_<material>.toml``; rigs ``models/flagellum_{slide,merry_go_round,free}.toml``).
This module adds what is specific to the flagellum on top of the engine:

- 001 Table II (drag and lift coefficients by material and motor speed) and Table IV (merry-go-round
  speeds), read from ``prb_swim/data/flagellum_*.csv``;
- :func:`module_overrides`: the spec overrides that run a module of a given material at
  ``omega = fraction x 51 r/min`` in either direction, with Table II's C_D and C_L. The lift's sign
  follows the turning direction (001 eq. 30: C_L < 0 for a positive motor speed), so turning the
  other way is the exact mirror image of the first (tests/test_flagellum.py);
- :func:`prepare`: build the model, choosing a stable timestep if the spec's is too long for the
  chosen material and link count (a rigid ABS filament is ~30x stiffer than silicone);
- :func:`static_test` (001 Sec. IV-B, Fig. 9): the base wrench of a module spun with its canister
  held, its whole-turn means, and the thrust left after taking out the module's apparent weight;
- :func:`swim` (slide, merry-go-round arm, surface hull): the steady speed of the canister;
- :func:`convergence` (000 Sec. III-A): steady slide speed against the filament's link count.

Units: SI throughout (speeds in rad/s and m/s, forces in N, torques in N m); ``fraction`` is the
motor speed over omega_max = 51 r/min, ``direction`` is +1 or -1.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import DATA_DIR
from prb_swim.core.tables import read_table
from prb_swim.engine import metrics
from prb_swim.engine.build import RodModel, build, retimed
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec
from prb_swim.engine.stability import stable_timestep

__all__ = ["OMEGA_MAX", "FRACTIONS", "MATERIALS", "table_ii", "table_iv", "slug", "canonical_material",
           "coefficients", "motor_speed", "filament_index", "filament_material", "module_overrides",
           "nice_floor", "prepare", "module_axis", "module_frame", "apparent_weight", "StaticResult",
           "static_test", "SwimResult", "swim", "convergence", "hull_damping_for_speed"]

OMEGA_MAX = 51.0 * 2.0 * math.pi / 60.0          # rad/s: MX28-AT at 11.1 V (001 Sec. IV-B)
FRACTIONS = (0.75, 0.85, 0.95, 1.00)
MATERIALS = ("Dragon Skin 30", "Mold Star 30", "Smooth-Sil 940", "ABS")


def _rows(name: str) -> list[dict]:
    """The rows ({column: text}) of the package's paper table ``prb_swim/data/<name>``."""
    return read_table(os.path.join(DATA_DIR, name), what="paper table").rows


def table_ii() -> dict:
    """001 Table II: {(material, fraction): (cd, cl)} with cl as used in eq. 23 (negative)."""
    return {(r["material"], float(r["omega_fraction"])): (float(r["cd"]), -float(r["minus_cl"]))
            for r in _rows("flagellum_drag_lift.csv")}


def table_iv() -> list[tuple]:
    """001 Table IV: [(material, fraction, speed_exp [m/s], speed_model [m/s])], in table order."""
    return [(r["material"], float(r["omega_fraction"]), float(r["speed_exp_m_s"]), float(r["speed_model_m_s"]))
            for r in _rows("flagellum_merry_go_round_speeds.csv")]


def slug(material: str) -> str:
    """File-name form of a material: "Smooth-Sil 940" -> "smooth_sil_940"."""
    return "".join(c if c.isalnum() else "_" for c in material.lower()).strip("_").replace("__", "_")


def canonical_material(name: str) -> str:
    """The Table I/II spelling of ``name`` (case, spaces, dashes and underscores ignored)."""
    for m in MATERIALS:
        if slug(m) == slug(name):
            return m
    raise InputError(f"material: {name!r} is not one of the flagellum materials {', '.join(MATERIALS)}")


def coefficients(material: str, fraction: float) -> tuple[float, float]:
    """(C_D, C_L) for ``material`` at ``fraction`` of omega_max (001 Table II, C_L < 0).

    Between the tabulated speeds (0.75-1.00) the coefficients are interpolated linearly; outside
    them InputError (the paper identified nothing there).
    """
    material = canonical_material(material)
    if not (math.isfinite(fraction) and FRACTIONS[0] - 1e-6 <= fraction <= FRACTIONS[-1] + 1e-6):
        raise InputError(f"fraction: Table II covers {FRACTIONS[0]}-{FRACTIONS[-1]} of omega_max, got {fraction}")
    tab = table_ii()
    fr = np.array(FRACTIONS)
    cd = float(np.interp(fraction, fr, [tab[(material, f)][0] for f in FRACTIONS]))
    cl = float(np.interp(fraction, fr, [tab[(material, f)][1] for f in FRACTIONS]))
    return cd, cl


def motor_speed(fraction: float, direction: int = 1) -> float:
    """Motor speed [rad/s] for ``fraction`` of omega_max turning in ``direction`` (+1 or -1)."""
    if direction not in (1, -1):
        raise InputError(f"direction: must be +1 or -1, got {direction}")
    if not (fraction > 0 and math.isfinite(fraction)):
        raise InputError(f"fraction: must be positive, got {fraction}")
    return direction * fraction * OMEGA_MAX


def filament_index(spec) -> int:
    """Index of the filament segment (the one named "filament", else the last)."""
    for k, sg in enumerate(spec.segments):
        if sg.name == "filament":
            return k
    return len(spec.segments) - 1


def filament_material(spec) -> str:
    """Table I name of the spec's filament material (InputError if it is not one of them)."""
    name = spec.segments[filament_index(spec)].material.name
    if not name:
        raise InputError(f"rod.segments.{filament_index(spec)}.material: not one of the flagellum materials")
    return canonical_material(name)


def module_overrides(spec, *, material: str | None = None, fraction: float | None = None,
                     direction: int = 1, links: int | None = None, coefficients_from="table-ii",
                     extra=(), sections: int | None = None) -> list[str]:
    """Spec overrides running ``spec``'s module with ``material`` at ``fraction`` in ``direction``.

    ``material`` sets the filament's and the hook's (a segment named "hook": cast in one mould with
    the filament, its ABS backbone only locking its torsion, 001 Sec. II-A).
    ``links``: the filament's link count; ``sections``: its constant-strain sections (the authors'
    discretisation is 3, 001 Sec. III-B: e.g. 15 links in 3 sections; 0 = every joint free;
    :class:`prb_swim.engine.spec.Segment`); None keeps the spec's.

    ``coefficients_from``: "table-ii" (Table II for the material and speed), "spec" (the spec's own
    cd and cl), or a pair (cd, cl) given for the positive direction. In every case the lift's sign
    follows the motor direction: C_L(-omega) = -C_L(omega) (the circulation reverses with the
    rotation, 001 eq. 30), which makes the two directions mirror images.
    """
    spec = load_spec(spec)
    k = filament_index(spec)
    out = []
    mat = canonical_material(material) if material else None
    if mat:
        out.append(f'rod.segments.{k}.material="{mat}"')
        for h, sg in enumerate(spec.segments):
            if sg.name == "hook":           # cast in the same mould: the hook is the module's material (001 Sec. II-A)
                out.append(f'rod.segments.{h}.material="{mat}"')
    if direction not in (1, -1):
        raise InputError(f"direction: must be +1 or -1, got {direction}")
    if spec.motor is None or spec.motor.control != "velocity":
        raise InputError("motor: the flagellum rigs need a velocity (wheel-mode) [motor]")
    spec_dir = 1 if spec.motor.speed >= 0 else -1
    frac = round(abs(spec.motor.speed) / OMEGA_MAX, 6) if fraction is None else fraction
    out.append(f"motor.speed={motor_speed(frac, direction)!r}")
    if isinstance(coefficients_from, str) and coefficients_from == "table-ii":
        cd, cl = coefficients(mat or filament_material(spec), frac)
    elif isinstance(coefficients_from, str) and coefficients_from == "spec":
        cd, cl = spec.fluid.cd, spec.fluid.cl * spec_dir      # the spec's cl is for its own direction
    elif isinstance(coefficients_from, str):
        raise InputError(f"coefficients: {coefficients_from!r} is not 'table-ii', 'spec' or a pair")
    else:
        cd, cl = (float(v) for v in coefficients_from)
    out += [f"environment.fluid.cd={cd!r}", f"environment.fluid.cl={direction * cl!r}"]
    if links is not None:
        if int(links) < 1:
            raise InputError(f"links: must be at least 1, got {links}")
        out.append(f"rod.segments.{k}.links={int(links)}")
    if sections is not None:
        if isinstance(sections, bool) or not isinstance(sections, int) or sections < 0:
            raise InputError(f"sections: must be a whole number of at least 0, got {sections}")
        out.append(f"rod.segments.{k}.sections={sections}")
    return out + list(extra)


def nice_floor(x: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``x``."""
    e = math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** e <= x * (1 + 1e-12):
            return m * 10 ** e
    return 10 ** e


def prepare(spec, overrides=()):
    """Build ``spec`` with ``overrides``; if its timestep exceeds 0.8 of the stiffest mode's limit
    (2 / omega_max), step it at a 1-2-5 value at or below half that limit instead.

    Returns the :class:`~prb_swim.engine.build.RodModel` (retimed if needed).
    """
    rm = build(spec, overrides)
    limit = stable_timestep(rm.model, 1.0)
    dt = rm.model.opt.timestep
    if math.isfinite(limit) and dt > 0.8 * limit:
        m = retimed(rm.model, rm.spec, nice_floor(0.5 * limit))
        rm = RodModel(**{**rm.__dict__, "model": m})
    return rm


def module_axis(rm) -> np.ndarray:
    """World direction (3,) of the module axis (motor -> filament) at t = 0."""
    d = mujoco.MjData(rm.model)
    mujoco.mj_kinematics(rm.model, d)
    bid = rm.body_id("rod_base")
    R = d.xmat[bid].reshape(3, 3)
    ax = np.asarray(rm.spec.motor.axis, float)
    return R @ (ax / np.linalg.norm(ax))


def apparent_weight(rm) -> np.ndarray:
    """Weight minus buoyancy (3,) [N] of the module (hook + filament), world frame."""
    g = np.asarray(rm.spec.gravity, float)
    rho = rm.spec.fluid.density if rm.spec.fluid.model != "none" else 0.0
    net = sum(bi.mass - bi.added_mass - rho * bi.volume for bi in rm.inertias)
    return net * g


def _run_module(spec, material, fraction, direction, links, coefficients_from, duration, settle, overrides):
    """Build and run a module rig; returns (rm, trajectory, motor frequency [Hz], settle time [s],
    (t0, t1, n): the whole motor turns after it)."""
    ov = module_overrides(spec, material=material, fraction=fraction, direction=direction, links=links,
                          coefficients_from=coefficients_from, extra=overrides)
    rm = prepare(spec, ov)
    tr = simulate(rm, duration)
    freq = abs(rm.spec.motor.speed) / (2 * math.pi)
    start = float(tr.t[-1]) / 2 if settle is None else settle
    return rm, tr, freq, start, metrics.cycle_window(tr.t, freq, start)


@dataclass
class StaticResult:
    """Static test (canister held) of one module.

    t (T,) [s]; force, torque (T, 3) [N, N m]: the wrench the module exerts on the canister, world
    frame, torque about the module's base. mean_force, mean_torque (3,): their means over
    ``turns`` whole motor turns in ``window`` [s]. axis (3,): module axis (motor -> filament).
    weight (3,) [N]: the module's apparent weight. thrust [N]: the mean force along -axis (towards
    the motor) minus the weight's share: > 0 pushes the module towards its motor, < 0 pulls.
    axial_force [N], axial_torque [N m]: the means along the axis; lateral_force [N],
    lateral_torque [N m]: the norms of the means across it; lateral_force_rms [N]: the RMS of the
    lateral force over the window (what the lateral mean is small against).
    """

    material: str
    fraction: float
    direction: int
    t: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    window: tuple
    turns: int
    axis: np.ndarray
    weight: np.ndarray
    mean_force: np.ndarray
    mean_torque: np.ndarray
    thrust: float
    axial_force: float
    axial_torque: float
    lateral_force: float
    lateral_torque: float
    lateral_force_rms: float
    cd: float = float("nan")
    cl: float = float("nan")
    links: int = 0
    meta: dict = field(default_factory=dict)

    def row(self) -> dict:
        return {"material": self.material, "fraction": self.fraction, "direction": self.direction,
                "links": self.links, "cd": self.cd, "cl": self.cl, "turns": self.turns,
                "mean_fx": self.mean_force[0], "mean_fy": self.mean_force[1], "mean_fz": self.mean_force[2],
                "mean_tx": self.mean_torque[0], "mean_ty": self.mean_torque[1], "mean_tz": self.mean_torque[2],
                "axial_force": self.axial_force, "axial_torque": self.axial_torque,
                "lateral_force": self.lateral_force, "lateral_torque": self.lateral_torque,
                "lateral_force_rms": self.lateral_force_rms, "weight_axial": float(self.weight @ self.axis),
                "thrust": self.thrust}


def _perp(v, axis):
    return v - np.outer(v @ axis, axis) if v.ndim == 2 else v - (v @ axis) * axis


def static_test(spec, *, material=None, fraction=None, direction=1, links=None, coefficients_from="table-ii",
                duration=None, settle=None, overrides=()) -> StaticResult:
    """Spin a module with its canister held (001 Sec. IV-B) and average its base wrench.

    ``settle`` [s]: the transient left out of the means (default: half the duration); the means
    are over the whole motor turns after it. Other arguments as :func:`module_overrides`.
    """
    spec = load_spec(spec)
    if spec.mount.type not in ("clamped",):
        raise InputError("mount.type: the static test needs a clamped canister (a flagellum_<material>.toml spec)")
    rm, tr, freq, start, (t0, t1, n) = _run_module(spec, material, fraction, direction, links, coefficients_from,
                                                   duration, settle, overrides)
    mf = np.asarray(metrics.cycle_mean(tr.t, tr.base_force, freq, start))
    mt = np.asarray(metrics.cycle_mean(tr.t, tr.base_torque, freq, start))
    ax = module_axis(rm)
    w = apparent_weight(rm)
    mask = (tr.t >= t0) & (tr.t <= t1)
    lat = _perp(tr.base_force[mask], ax)
    return StaticResult(material=filament_material(rm.spec), fraction=abs(rm.spec.motor.speed) / OMEGA_MAX,
                        direction=direction, t=tr.t, force=tr.base_force, torque=tr.base_torque, window=(t0, t1),
                        turns=n, axis=ax, weight=w, mean_force=mf, mean_torque=mt,
                        thrust=float(-(mf - w) @ ax), axial_force=float(mf @ ax), axial_torque=float(mt @ ax),
                        lateral_force=float(np.linalg.norm(_perp(mf, ax))),
                        lateral_torque=float(np.linalg.norm(_perp(mt, ax))),
                        lateral_force_rms=float(np.sqrt(np.mean(np.sum(lat ** 2, axis=1)))),
                        cd=rm.spec.fluid.cd, cl=rm.spec.fluid.cl, links=rm.spec.segments[filament_index(rm.spec)].links,
                        meta={"timestep": rm.model.opt.timestep, "spec": rm.spec.name})


@dataclass
class SwimResult:
    """Steady swimming of a module on a slide or a hull.

    speed [m/s]: mean canister velocity along the initial forward direction (``forward`` (3,), the
    module axis reversed: > 0 is the soft modules' way) by regression over ``turns`` whole motor
    turns in ``window`` [s]; stderr [m/s] its standard error; lateral_speed [m/s]: the mean velocity
    across it; speed_first_half / speed_second_half [m/s]: the same regression on each half of the
    window (they agree when the speed has settled); yaw_rate [rad/s]: mean heading rate (hull only).
    """

    material: str
    fraction: float
    direction: int
    links: int
    speed: float
    stderr: float
    lateral_speed: float
    speed_first_half: float
    speed_second_half: float
    window: tuple
    turns: int
    forward: np.ndarray
    yaw_rate: float
    traj: object = None
    meta: dict = field(default_factory=dict)

    @property
    def settled(self) -> float:
        """Relative change of the speed between the window's halves."""
        return abs(self.speed_second_half - self.speed_first_half) / max(abs(self.speed), 1e-12)

    def row(self) -> dict:
        return {"material": self.material, "fraction": self.fraction, "direction": self.direction,
                "links": self.links, "speed": self.speed, "stderr": self.stderr,
                "lateral_speed": self.lateral_speed, "speed_first_half": self.speed_first_half,
                "speed_second_half": self.speed_second_half, "yaw_rate": self.yaw_rate,
                "turns": self.turns, "t0": self.window[0], "t1": self.window[1],
                "timestep": self.meta.get("timestep")}


def swim(spec, *, material=None, fraction=None, direction=1, links=None, coefficients_from="table-ii",
         duration=None, settle=None, overrides=()) -> SwimResult:
    """Run a module on its rig (``slider`` or ``hull`` mount) and measure the steady speed.

    ``settle`` [s]: the transient left out (default: half the duration). Other arguments as
    :func:`module_overrides`.
    """
    spec = load_spec(spec)
    if spec.mount.type not in ("slider", "hull"):
        raise InputError(f"mount.type: swimming needs a slider or hull mount, got {spec.mount.type!r}"
                         " (the merry-go-round arm: prb-swim reproduce table-iv)")
    rm, tr, freq, start, (t0, t1, n) = _run_module(spec, material, fraction, direction, links, coefficients_from,
                                                   duration, settle, overrides)
    fwd = -module_axis(rm)
    fwd[2] = 0.0
    fwd /= np.linalg.norm(fwd)
    fit = metrics.mean_speed(tr.t, tr.head_pos, (t0, t1))
    speed, _ = metrics.forward_speed(tr.t, tr.head_pos, fwd, (t0, t1))   # the one speed metric
    tm = 0.5 * (t0 + t1)
    h1 = metrics.mean_speed(tr.t, tr.head_pos, (t0, tm)).velocity @ fwd
    h2 = metrics.mean_speed(tr.t, tr.head_pos, (tm, t1)).velocity @ fwd
    yaw_rate = 0.0
    if rm.spec.mount.type == "hull":
        qa = rm.model.joint("yaw").qposadr[0]
        yaw_rate = float(metrics.mean_speed(tr.t, tr.qpos[:, qa], (t0, t1)).velocity[0])
    v = fit.velocity
    return SwimResult(material=filament_material(rm.spec), fraction=abs(rm.spec.motor.speed) / OMEGA_MAX,
                      direction=direction, links=rm.spec.segments[filament_index(rm.spec)].links,
                      speed=speed, stderr=float(np.linalg.norm(fit.stderr)),
                      lateral_speed=float(np.linalg.norm(v - (v @ fwd) * fwd)), speed_first_half=float(h1),
                      speed_second_half=float(h2), window=(t0, t1), turns=n, forward=fwd, yaw_rate=yaw_rate,
                      traj=tr, meta={"timestep": rm.model.opt.timestep, "spec": rm.spec.name})


def convergence(spec, links=(2, 3, 4, 6, 8, 12, 16, 24), *, tolerance=0.02, **kwargs) -> dict:
    """Steady slide speed against the filament's link count (000 Sec. III-A's coarseness study).

    Returns {"rows": [SwimResult.row() + "change" (relative to the previous count) + "error_vs_finest"
    (relative to the largest count)], "converged_from":
    the smallest count from which every further refinement changes the speed by less than
    ``tolerance`` (None if none), "tolerance"}. ``kwargs`` go to :func:`swim`.
    """
    counts = sorted({int(n) for n in links})
    if not counts or counts[0] < 1:
        raise InputError("links: give link counts of at least 1")
    rows = []
    for n in counts:
        r = swim(spec, links=n, **kwargs)
        row = r.row()
        row["change"] = float("nan") if not rows else abs(r.speed - rows[-1]["speed"]) / max(abs(r.speed), 1e-12)
        rows.append(row)
    for row in rows:
        row["error_vs_finest"] = (row["speed"] - rows[-1]["speed"]) / max(abs(rows[-1]["speed"]), 1e-12)
    conv = None
    for i in range(len(rows) - 1):
        if all(rows[j]["change"] < tolerance for j in range(i + 1, len(rows))):
            conv = rows[i]["links"]
            break
    return {"rows": rows, "converged_from": conv, "tolerance": tolerance}


def module_frame(axis) -> np.ndarray:
    """(3, 3): two unit vectors across ``axis`` (3,) and the axis itself, as columns (lateral 1,
    lateral 2, axial): the frame the static test's wrench is plotted in."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = ref - (ref @ a) * a
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(a, e1), a])


def hull_damping_for_speed(spec, target: float, *, rtol: float = 0.01, max_simulations: int = 12, **kwargs) -> dict:
    """The hull's linear drag ``mount.damping`` [N s/m] at which the hull rig swims at ``target``
    [m/s] (the free-swimming prototype's hull structures, whose drag the paper does not give).

    The steady speed falls monotonically with the damping; the root is bracketed from 0 upwards and
    found by Brent's method on the speed error. Returns {"damping", "speed", "hull_drag" [N] = damping
    x speed, "speed_without_hull", "simulations"}. ``kwargs`` go to :func:`swim`.
    """
    import scipy.optimize   # imported when used (heavy)
    if not (target > 0 and math.isfinite(target)):
        raise InputError(f"--match-speed: must be a positive speed [m/s], got {target}")
    extra = list(kwargs.pop("overrides", ()))
    runs = {}

    def speed(c):
        if c not in runs:
            if len(runs) >= max_simulations:
                raise InputError(f"--match-speed: no match within {max_simulations} simulations")
            runs[c] = swim(spec, overrides=extra + [f"mount.damping={c!r}"], **kwargs).speed
        return runs[c]

    v0 = speed(0.0)
    if v0 <= target:
        raise InputError(f"--match-speed: the rig swims at {v0:.4g} m/s without hull drag, not faster than {target:g}")
    hi = 0.5
    while speed(hi) > target:
        hi *= 4.0
    c = scipy.optimize.brentq(lambda c: speed(c) - target, 0.0 if hi == 0.5 else hi / 4.0, hi,
                              rtol=rtol, xtol=1e-4)
    v = speed(c)
    return {"damping": float(c), "speed": float(v), "hull_drag": float(c * v), "speed_without_hull": float(v0),
            "simulations": len(runs)}
