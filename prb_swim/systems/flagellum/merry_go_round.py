"""The merry-go-round self-propulsion test of 001 Sec. V-A (Figs. 10-12, Table IV).

The canister of one flagellar module is clamped to a passive arm turning about a fixed vertical
stand (motion subspace B_b,2 of 001 eq. 26: one rotation, the canister on a circle of radius R_a).
With the motor turning at ``fraction x 51 r/min`` the module's mean thrust spins the arm up until the
drag of canister, module and arm balances it; the steady tangential speed of the canister is what
001 Table IV reports. Rig spec: ``models/flagellum_merry_go_round.toml`` (its comments give where
every rig figure came from: the paper gives none).

- :func:`arm_speed`: one case; the steady speed from a regression of the arm's angle over whole
  motor turns after the spin-up, signed + in the direction the soft modules push (canister first),
  with a steadiness check on the two halves of the window. The sign is never imposed: it is
  whatever direction the simulated thrust turns the arm.
- :class:`TurnMeanDrag`: the canister's along-track drag from its speed averaged over the last motor
  turn, as a torque on the arm (the default ``canister_drag="turn-mean"``; the arm's within-turn
  swing is too small and fast for the canister's wake to follow); ``"instantaneous"`` is the
  authors' form.
- :func:`run_cases`: many cases on a :class:`prb_swim.core.pool.Pool` (results in the order asked).
- :func:`reproduce_table_iv`: the 16 cases of Table IV against the paper's experiment and model.
- :func:`fit_speeds`: calibrate the rig (canister drag, arm damping) or the filament's C_D, C_L on
  measured speeds (a CSV: material, omega_fraction, speed_m_s), through :mod:`prb_swim.fitting.fitter`.

Units: SI (speeds in m/s, arm speeds in rad/s, times in s). ``fraction`` is the motor speed over
omega_max = 51 r/min; ``direction`` (+1/-1) the motor's turning sense.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged
from prb_swim.core.io import DATA_DIR
from prb_swim.core.pool import Pool
from prb_swim.core.records import FitRecord, Param, provenance
from prb_swim.core.tables import read_table, write_table
from prb_swim.engine import metrics
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec
from prb_swim.fitting.fitter import Parameter
from prb_swim.fitting.fitter import fit as lsq
from prb_swim.systems.flagellum import module as flagellum

__all__ = ["SPEC_PATH", "PACKAGE_SPEC", "RIGID_LINKS", "STEADY_TOLERANCE", "STEADY_FLOOR", "KIND_RIG",
           "CANISTER_DRAG", "CANISTER_DRAG_MODES", "TurnMeanDrag", "canister_drag_constant",
           "KIND_COEFFICIENTS", "SPEED_COLUMNS", "default_spec", "load_rig_spec", "ArmResult", "soft_sign",
           "case_overrides", "arm_speed", "run_case", "CasePool", "run_cases", "TableIVRow", "TableIV",
           "table_iv_cases", "reproduce_table_iv", "rig_setting", "table_iv_columns", "SpeedData",
           "read_speeds", "write_speeds", "RIG_PARAMETERS", "DEFAULT_RIG", "CD_BOUNDS", "CL_BOUNDS",
           "COEFFICIENT_MODES", "rig_overrides", "model_speeds", "SpeedsFit", "fit_speeds", "load_rig",
           "fit_record"]

#: the repo's rig spec, relative to the working directory (the CLI default)
SPEC_PATH = os.path.join("models", "flagellum_merry_go_round.toml")
#: the copy shipped with the package (identical; used when SPEC_PATH is not there)
PACKAGE_SPEC = os.path.join(DATA_DIR, "flagellum_merry_go_round.toml")
#: filament links of the rigid ABS module (as models/flagellum_abs.toml: it barely bends, and its
#: stable step shrinks as 1/links^2, so 16 rigid links would cost ~16x more for nothing)
RIGID_LINKS = 4
#: the steadiness check: the speeds over the two halves of the window may differ by this fraction
STEADY_TOLERANCE = 0.05
#: ... or by at most this much [m/s] (speeds near zero)
STEADY_FLOOR = 5e-4
#: how the canister's along-track drag sees the arm's within-turn swing (:class:`TurnMeanDrag`):
#: "turn-mean" (default) from the canister's speed averaged over the last motor turn; "instantaneous"
#: on its instantaneous velocity, as the authors' block does (001 eq. 22, F = -D |v| eta)
CANISTER_DRAG_MODES = ("turn-mean", "instantaneous")
CANISTER_DRAG = "turn-mean"
KIND_RIG = "merry_go_round_rig"
KIND_COEFFICIENTS = "merry_go_round_coefficients"
SPEED_COLUMNS = ("material", "omega_fraction", "speed_m_s")


def default_spec() -> str:
    """``models/flagellum_merry_go_round.toml`` if it exists under the working directory, else the
    package's copy."""
    return SPEC_PATH if os.path.exists(SPEC_PATH) else PACKAGE_SPEC


def load_rig_spec(spec, overrides=()):
    """The rig spec ``spec`` (path, dict or Spec; None: :func:`default_spec`) with ``overrides``,
    checked to be a merry-go-round (an arm mount and the canister as its [head]); InputError if not."""
    s = load_spec(default_spec() if spec is None else spec, list(overrides))
    if s.mount.type != "arm":
        raise InputError("mount.type: the merry-go-round needs an arm mount (models/flagellum_merry_go_round.toml)")
    if s.head is None:
        raise InputError("head: the merry-go-round needs the canister as the spec's [head]")
    return s



class TurnMeanDrag:
    """The canister's along-track drag as a torque on the arm, from the arm rate averaged over the
    last motor turn (a boxcar of ``samples`` steps): ``tau = -k |w_m| w_m``, ``w_m`` the mean of the
    last ``samples`` arm rates [rad/s] (``initial`` before the run has that many), ``k`` [N m s^2]
    from :func:`canister_drag_constant`.

    Why: on the merry-go-round the rigid module's lateral torque swings the arm once per motor turn;
    at omega_max on the 0.22 kg m^2 arm the canister's along-track speed swings by ~0.03 m/s RMS about
    a mean of ~0.03 m/s, reversing within every turn. A quadratic law on the instantaneous velocity
    rectifies that swing into extra mean drag (its mean of |v| v exceeds |v_m| v_m by ~1.8x there).
    That needs a wake that follows the swing, which this one cannot: the swing's displacement is
    ~7.5 mm on the 70 mm canister (Keulegan-Carpenter number 2 pi a / D ~ 0.7) and the reduced
    velocity v_m / (f D) ~ 0.5 (the wake's convection time D / v_m ~ 2.5 s against a 1.2 s turn), far
    below the quasi-steady range (reduced velocity >~ 10). So, as in the "independent flow fields"
    form used for structures oscillating in a current at low reduced velocity, the form drag follows
    the mean flow and the oscillation meets the fluid's inertia (the canister's added mass, in the
    model); the oscillation's own viscous damping in still water at that KC is small and left out.
    One turn is the window because the swing is periodic with the turn (a boxcar over a period
    removes it and its harmonics exactly). No figure is chosen: C, A_fr, rho and R_a are the spec's.
    """

    def __init__(self, k: float, samples: int, initial: float = 0.0):
        if not (k >= 0 and math.isfinite(k)):
            raise InputError(f"canister drag constant: must be finite and >= 0, got {k}")
        self.k = float(k)
        self.n = max(int(samples), 1)
        self.buf = np.full(self.n, float(initial))
        self.sum = float(initial) * self.n
        self.i = 0

    def __call__(self, w: float) -> float:
        """Record the arm rate ``w`` [rad/s] of this step; the drag torque [N m] about the stand."""
        self.sum += w - self.buf[self.i]
        self.buf[self.i] = w
        self.i += 1
        if self.i == self.n:            # wrap: re-add exactly, so rounding cannot accumulate
            self.i = 0
            self.sum = float(np.sum(self.buf))
        wm = self.sum / self.n
        return -self.k * abs(wm) * wm


def canister_drag_constant(spec) -> float:
    """``k = R_a^3 0.5 rho C A_fr`` [N m s^2] of the canister's along-track drag on the arm (``spec``:
    a rig Spec): the torque at arm rate w is ``-k |w| w`` (the canister's axial entry of the authors'
    block, ``0.5 rho C A_fr |u| u`` at ``u = R_a w``, times the lever R_a)."""
    h = spec.head
    return float(spec.mount.radius ** 3 * 0.5 * spec.fluid.density * h.cd[0] * h.frontal_areas[0])


@dataclass
class ArmResult:
    """One merry-go-round run.

    speed [m/s]: steady tangential speed of the canister centre (arm speed x R_a), + when the
    canister runs ahead of its module (the soft modules' way), - when the module pulls it
    (the rigid one's); stderr [m/s]: the regression's standard error (ripple within turns makes it
    a lower bound). arm_speed [rad/s]: the steady arm rate about +z. radius [m]: R_a.
    window (t0, t1) [s] and turns: the whole motor turns regressed. half_speeds [m/s]: the speeds
    over the first and second half of those turns; steady: they agree within ``tolerance``
    (relative to the larger); warning: why not, else "". initial_speed [m/s]: the tangential speed
    the arm started at (a guess that shortens the spin-up; the result must not depend on it).
    t (T,) [s], tangential (T,) [m/s]: the canister's tangential speed over the run (signed as
    ``speed``). cd, cl: the filament's coefficients used (cl for this direction).
    """

    material: str
    fraction: float
    direction: int
    links: int
    cd: float
    cl: float
    speed: float
    stderr: float
    arm_speed: float
    radius: float
    window: tuple
    turns: int
    half_speeds: tuple
    steady: bool
    warning: str
    initial_speed: float
    timestep: float
    wall_time: float
    t: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    tangential: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    overrides: tuple = ()

    def row(self) -> dict:
        return {"material": self.material, "omega_fraction": self.fraction, "direction": self.direction,
                "links": self.links, "cd": self.cd, "cl": self.cl, "speed_m_s": self.speed,
                "stderr_m_s": self.stderr, "arm_speed_rad_s": self.arm_speed, "turns": self.turns,
                "window_start_s": self.window[0], "window_end_s": self.window[1],
                "first_half_m_s": self.half_speeds[0], "second_half_m_s": self.half_speeds[1],
                "steady": self.steady, "warning": self.warning}


def soft_sign(rm) -> float:
    """+1 if a positive arm rotation (about world +z) moves the canister towards its motor side
    (against the module axis: the soft modules' thrust direction), -1 if the other way.

    Raises InputError when the module axis is not tangent to the circle (it must be, for its thrust
    to turn the arm)."""
    d = mujoco.MjData(rm.model)
    mujoco.mj_kinematics(rm.model, d)
    head = d.xpos[rm.body_id("head")]
    r = head - np.asarray(rm.spec.mount.pos, float)
    r[2] = 0.0
    tangent = np.cross([0.0, 0.0, 1.0], r)
    n = np.linalg.norm(tangent)
    if n < 1e-9:
        raise InputError("mount.radius: the canister sits on the stand's axis")
    tangent /= n
    c = float(-flagellum.module_axis(rm) @ tangent)
    if abs(c) < 0.99:
        raise InputError(f"mount.euler_deg: the module axis must be tangent to the arm's circle "
                         f"(cosine with the tangent {abs(c):.3f})")
    return 1.0 if c > 0 else -1.0


def case_overrides(spec, material, fraction, direction=1, links=None, coefficients_from="table-ii",
                   overrides=(), rigid_links=RIGID_LINKS, sections=None) -> list:
    """Spec overrides for one case: :func:`prb_swim.systems.flagellum.module.module_overrides`. ``links`` sets the
    filament links of the soft (silicone) modules (default: the spec's), ``rigid_links`` those of
    the rigid ABS one (default :data:`RIGID_LINKS`; None: the spec's); ``sections``: the soft
    filaments' constant-strain sections (None: the spec's; the rigid module's chain stays free)."""
    s = load_rig_spec(spec)
    mat = flagellum.canonical_material(material) if material else flagellum.filament_material(s)
    if mat == "ABS":
        links = rigid_links
        sections = 0 if sections is not None else None
    return flagellum.module_overrides(s, material=mat, fraction=fraction, direction=direction, links=links,
                                      coefficients_from=coefficients_from, extra=list(overrides),
                                      sections=sections)


def arm_speed(spec=None, material=None, fraction=None, direction=1, links=None, coefficients_from="table-ii",
              duration=None, overrides=(), *, initial_speed: float = 0.0, settle: float | None = None,
              tolerance: float = STEADY_TOLERANCE, sample_rate: float = 200.0,
              arm_torque: float = 0.0, rigid_links: int | None = RIGID_LINKS,
              canister_drag: str = CANISTER_DRAG, sections: int | None = None) -> ArmResult:
    """Run the merry-go-round with one module and return its steady speed.

    Args:
        spec: the rig spec (path, dict or Spec; default :func:`default_spec`).
        material, fraction, direction, coefficients_from: the case, as
            :func:`prb_swim.systems.flagellum.module.module_overrides` (material/fraction default to the spec's).
        links, rigid_links, sections: filament links of a soft module (default: the spec's) and of the
            rigid ABS one (default :data:`RIGID_LINKS`), and the soft filament's constant-strain
            sections (default: the spec's), see :func:`case_overrides`.
        duration: simulated time [s] (default: the spec's ``simulation.duration``).
        overrides: further spec overrides (e.g. ``"head.cd.0=1.5"``, ``"mount.damping=1e-3"``).
        initial_speed: tangential speed [m/s] (signed as the result) the arm starts at: a guess of
            the answer shortens the spin-up; the rod starts in its rest shape moving with the arm.
        settle: spin-up time [s] left out of the regression (default: a third of the duration).
        tolerance: the steadiness check's relative tolerance between the window's two halves.
        sample_rate: samples per second [Hz] of the recorded arm angle.
        arm_torque: a constant torque [N m] on the arm, signed like the speed (a known load, e.g.
            to tow the rig; 0 in 001's test). With the motor still (``"motor.speed=0"`` in
            ``overrides``) the window is cut into 1 s "turns".
        canister_drag: "turn-mean" (default): the canister's along-track drag (its axial entry,
            ``head.cd.0`` on A_fr) from its speed averaged over the last motor turn, applied as a
            torque on the arm (:class:`TurnMeanDrag`; the engine's block then runs with
            ``head.cd.0 = 0``); "instantaneous": the authors' form, the engine's block as it stands.

    Returns:
        :class:`ArmResult`. Raises SimulationDiverged if the run blows up, InputError on a bad case.
    """
    t_wall = time.perf_counter()
    if canister_drag not in CANISTER_DRAG_MODES:
        raise InputError(f"canister_drag: one of {', '.join(CANISTER_DRAG_MODES)}, got {canister_drag!r}")
    s = load_rig_spec(spec)
    ov = case_overrides(s, material, fraction, direction, links, coefficients_from, overrides, rigid_links, sections)
    k_drag = 0.0
    if canister_drag == "turn-mean":
        k_drag = canister_drag_constant(load_spec(s, ov))
        ov = ov + ["head.cd.0=0.0"]          # the block's axial entry comes back as the arm torque
    rm = flagellum.prepare(s, ov)
    sp = rm.spec
    duration = sp.simulation.duration if duration is None else float(duration)
    if not (duration > 0 and math.isfinite(duration)):
        raise InputError(f"duration: must be positive, got {duration}")
    if not math.isfinite(initial_speed):
        raise InputError(f"initial_speed: must be finite, got {initial_speed}")
    radius = float(sp.mount.radius)
    sign = soft_sign(rm)
    dof = int(rm.model.joint("arm").dofadr[0])
    qadr = int(rm.model.joint("arm").qposadr[0])
    if not math.isfinite(arm_torque):
        raise InputError(f"arm_torque: must be finite, got {arm_torque}")
    omega0 = sign * initial_speed / radius
    started = [False]
    freq = abs(sp.motor.speed) / (2 * math.pi) or 1.0
    drag = (TurnMeanDrag(k_drag, round(1.0 / (freq * rm.model.opt.timestep)), omega0)
            if canister_drag == "turn-mean" else None)

    def external(m, d):
        if not started[0]:          # the guess: the arm (and the rod with it) starts turning
            d.qvel[dof] = omega0
            started[0] = True
        tau = sign * arm_torque
        if drag is not None:
            tau += drag(float(d.qvel[dof]))
        d.qfrc_applied[dof] = tau

    start = duration / 3.0 if settle is None else float(settle)
    if not 0 <= start < duration or (duration - start) * freq < 1.0 - 1e-9:
        raise InputError(f"duration: {duration:g} s leaves no whole motor turn ({1 / freq:.3g} s) after the "
                         f"{start:g} s spin-up (settle)")
    tr = simulate(rm, duration, sample_rate=sample_rate,
                  external=external if (omega0 != 0.0 or arm_torque or drag is not None) else None)
    x = sign * radius * tr.qpos[:, qadr]          # arc length run by the canister [m]
    t0, t1, n = metrics.cycle_window(tr.t, freq, start)
    # Stroboscopic samples, one per motor turn at the same phase: the arm's within-turn ripple
    # (large for the rigid module, whose lateral force swings the arm) drops out of the regression,
    # which over the raw samples would weight the turns' phases unevenly.
    tk = t0 + np.arange(n + 1) / freq
    xk = np.interp(tk, tr.t, x)
    fit = metrics.mean_speed(tk, xk)
    half = max(n // 2, 1)
    if n >= 2:
        v1 = float((xk[half] - xk[0]) * freq / half)
        v2 = float((xk[n] - xk[n - half]) * freq / half)
    else:
        v1 = v2 = float("nan")
    v = float(fit.velocity[0])
    scale = max(abs(v1), abs(v2))
    steady = bool(n >= 2 and abs(v2 - v1) <= max(tolerance * scale, STEADY_FLOOR))
    warning = ""
    if n < 2:
        warning = f"only {n} whole motor turn after the {start:g} s spin-up: no steadiness check (run longer)"
    elif not steady:
        warning = (f"not steady: {v1:+.4g} m/s over the first {half} turns, {v2:+.4g} m/s over the last "
                   f"{half} (differ by more than {tolerance:.0%} and {STEADY_FLOOR * 1e3:g} mm/s); run longer or "
                   "start nearer the answer")
    k = flagellum.filament_index(sp)
    return ArmResult(material=flagellum.filament_material(sp),
                     fraction=round(abs(sp.motor.speed) / flagellum.OMEGA_MAX, 9),
                     direction=int(direction), links=sp.segments[k].links, cd=sp.fluid.cd, cl=sp.fluid.cl,
                     speed=v, stderr=float(fit.stderr[0]), arm_speed=sign * v / radius, radius=radius,
                     window=(float(t0), float(t1)), turns=int(n), half_speeds=(float(v1), float(v2)),
                     steady=steady, warning=warning, initial_speed=float(initial_speed),
                     timestep=float(rm.model.opt.timestep), wall_time=time.perf_counter() - t_wall,
                     t=tr.t, tangential=sign * radius * tr.qvel[:, dof], overrides=tuple(ov))


# ------------------------------------------------------------------------------------- many cases
def run_case(kwargs: dict) -> ArmResult:
    """One case, :func:`arm_speed` ``(**kwargs)`` (module level, so a spawned worker can unpickle it)."""
    return arm_speed(**kwargs)


class CasePool:
    """Runs :func:`arm_speed` cases on ``workers`` processes (inline when ``workers`` <= 1).

    A thin use of :class:`prb_swim.core.pool.Pool` (spawned workers that exit with their parent,
    cancelled on an error or interrupt): results come back in the order of the cases asked for,
    whatever order the workers finish in. The workers live for the pool's ``with`` block, so a fit
    pays their start-up once. The cases (dicts of :func:`arm_speed` keyword arguments) must pickle.
    """

    def __init__(self, workers: int = 2):
        self.pool = Pool(workers)
        self.workers = self.pool.workers

    def __enter__(self):
        self.pool.__enter__()
        return self

    def __exit__(self, *exc):
        return self.pool.__exit__(*exc)

    def map(self, cases: list, progress=None) -> list:
        """:func:`arm_speed` of each case, in order; ``progress(done, total, note)`` after each."""
        cases = list(cases)
        out = [None] * len(cases)
        for n, (i, r) in enumerate(self.pool.as_completed(run_case, cases), start=1):
            out[i] = r
            if progress is not None:
                progress(n, len(cases), f"{r.material} {r.fraction:.2f}")
        return out


def run_cases(cases: list, workers: int = 2, progress=None) -> list:
    """:func:`arm_speed` for each dict of keyword arguments in ``cases``, on a pool of ``workers``
    processes; results in the order of ``cases``. ``progress(done, total, note)``: optional."""
    with CasePool(workers) as pool:
        return pool.map(cases, progress)


# -------------------------------------------------------------------------------------- Table IV
@dataclass
class TableIVRow:
    """One case of 001 Table IV: ours against the paper's experiment and model [m/s].
    error = ours - experiment [m/s]; error_pct: relative to |experiment| [%]."""

    material: str
    fraction: float
    speed: float
    paper_exp: float
    paper_model: float
    error: float
    error_pct: float
    steady: bool
    warning: str
    result: ArmResult = field(repr=False, default=None)


@dataclass
class TableIV:
    """:func:`reproduce_table_iv`'s output. mean_abs_error [m/s] and mean_abs_error_pct [%] over
    the rows, against the experiment (and, for reference, the paper's model against it);
    signs_match: every case turns the arm the way the experiment did; wall_time [s]."""

    rows: list
    mean_abs_error: float
    mean_abs_error_pct: float
    paper_model_mean_abs_error: float
    signs_match: bool
    workers: int
    wall_time: float
    setting: dict


def table_iv_cases(spec=None, links=None, duration=None, overrides=(), direction=1, rigid_links=RIGID_LINKS,
                   canister_drag=CANISTER_DRAG, sections=None) -> list:
    """The 16 cases of Table IV (its order) as :func:`arm_speed` keyword dicts."""
    s = load_rig_spec(spec, overrides)
    return [dict(spec=s, material=mat, fraction=fr, direction=direction, links=links, duration=duration,
                 rigid_links=rigid_links, canister_drag=canister_drag, sections=sections)
            for mat, fr, _, _ in flagellum.table_iv()]


def reproduce_table_iv(spec=None, workers: int = 2, links=None, duration=None, overrides=(),
                       direction: int = 1, rigid_links=RIGID_LINKS, progress=None,
                       canister_drag=CANISTER_DRAG, sections=None) -> TableIV:
    """Run the 16 Table IV cases (Table II coefficients, the rig of ``spec``) and compare.
    ``links``/``rigid_links``: filament links of the soft/rigid modules, ``sections`` the soft
    filaments' constant-strain sections (:func:`case_overrides`);
    ``canister_drag``: as :func:`arm_speed`; ``progress(done, total, note)``: told of every finished
    case (optional)."""
    t0 = time.perf_counter()
    paper = flagellum.table_iv()
    results = run_cases(table_iv_cases(spec, links, duration, overrides, direction, rigid_links, canister_drag,
                                       sections), workers, progress)
    rows = []
    for (mat, fr, exp, model), r in zip(paper, results):
        err = r.speed - exp
        rows.append(TableIVRow(material=mat, fraction=fr, speed=r.speed, paper_exp=exp, paper_model=model,
                               error=err, error_pct=100.0 * err / abs(exp), steady=r.steady, warning=r.warning,
                               result=r))
    s = load_rig_spec(spec, overrides)
    setting = rig_setting(s, canister_drag)
    if sections is not None:
        setting["filament_sections"] = sections
    return TableIV(rows=rows, mean_abs_error=float(np.mean([abs(x.error) for x in rows])),
                   mean_abs_error_pct=float(np.mean([abs(x.error_pct) for x in rows])),
                   paper_model_mean_abs_error=float(np.mean([abs(x.paper_model - x.paper_exp) for x in rows])),
                   signs_match=all(np.sign(x.speed) == np.sign(x.paper_exp) for x in rows), workers=workers,
                   wall_time=time.perf_counter() - t0, setting=setting)


def rig_setting(spec, canister_drag=CANISTER_DRAG) -> dict:
    """The rig figures a result depends on (for printing and records)."""
    s = load_rig_spec(spec)
    return {"spec": s.name, "radius_m": s.mount.radius, "arm_inertia_kg_m2": s.mount.inertia,
            "canister_drag": canister_drag,
            "arm_damping_N_m_s_rad": s.mount.damping, "arm_frictionloss_N_m": s.mount.frictionloss,
            "canister_cd": list(s.head.cd), "canister_mass_kg": s.head.mass, "canister_cr": s.head.cr,
            "filament_links": s.segments[flagellum.filament_index(s)].links,
            "filament_sections": s.segments[flagellum.filament_index(s)].sections,
            "timestep_s": s.simulation.timestep, "duration_s": s.simulation.duration}


def table_iv_columns(res: TableIV) -> dict:
    """The table as columns {name: (16,) values} (speeds [m/s], error_pct [%], steady 0/1), for
    :func:`prb_swim.core.tables.write_table`."""
    rows = res.rows
    return {"material": [x.material for x in rows], "omega_fraction": [x.fraction for x in rows],
            "links": [x.result.links for x in rows], "speed_m_s": [x.speed for x in rows],
            "paper_exp_m_s": [x.paper_exp for x in rows], "paper_model_m_s": [x.paper_model for x in rows],
            "error_m_s": [x.error for x in rows], "error_pct": [x.error_pct for x in rows],
            "stderr_m_s": [x.result.stderr for x in rows],
            "first_half_m_s": [x.result.half_speeds[0] for x in rows],
            "second_half_m_s": [x.result.half_speeds[1] for x in rows],
            "steady": [int(x.steady) for x in rows]}


# ------------------------------------------------------------------------------- measured speeds
@dataclass(frozen=True)
class SpeedData:
    """Measured speeds: rows of (material, fraction, speed [m/s]) in file order; ``path``."""

    path: str
    material: tuple
    fraction: tuple
    speed: tuple

    def __len__(self):
        return len(self.speed)

    def materials(self) -> list:
        return [m for m in flagellum.MATERIALS if m in self.material]


def read_speeds(path, column: str = "speed_m_s") -> SpeedData:
    """Read measured merry-go-round speeds: a CSV (``#`` lines are comments) whose header names
    ``material``, ``omega_fraction`` and ``column`` (default ``speed_m_s`` [m/s], + canister first;
    ``speed_exp_m_s`` reads 001 Table IV's experiment from prb_swim/data/flagellum_merry_go_round_speeds.csv).
    Column names are case-insensitive; other columns are ignored; repeated cases are separate runs.

    Read by :func:`prb_swim.core.tables.read_table`. Raises InputError naming the file and row on a
    missing file or column, an unknown material, a fraction outside Table II's 0.75-1.00, or a
    non-numeric or non-finite value."""
    path = os.fspath(path)
    table = read_table(path, what="speeds file")
    names = {n.lower(): n for n in table.names}
    for c in ("material", "omega_fraction", column.lower()):
        if c not in names:
            raise InputError(f"{path}: missing column {c!r} (header: {', '.join(names)})")
    mats, frs, vs = [], [], []
    for n, r in enumerate(table.rows, start=1):
        m = r[names["material"]]
        try:
            mat = flagellum.canonical_material(m)
        except InputError:
            raise InputError(f"{path}: data row {n}: unknown material {m!r} "
                             f"(one of {', '.join(flagellum.MATERIALS)})") from None
        try:
            fr, v = float(r[names["omega_fraction"]]), float(r[names[column.lower()]])
        except ValueError:
            raise InputError(f"{path}: data row {n}: non-numeric omega_fraction or {column}") from None
        if not (math.isfinite(fr) and math.isfinite(v)):
            raise InputError(f"{path}: data row {n}: NaN or infinite value")
        if not flagellum.FRACTIONS[0] - 1e-9 <= fr <= flagellum.FRACTIONS[-1] + 1e-9:
            raise InputError(f"{path}: data row {n}: omega_fraction {fr:g} outside Table II's "
                             f"{flagellum.FRACTIONS[0]}-{flagellum.FRACTIONS[-1]}")
        mats.append(mat), frs.append(fr), vs.append(v)
    return SpeedData(path=path, material=tuple(mats), fraction=tuple(frs), speed=tuple(vs))


def write_speeds(path, data: SpeedData, header: str = "") -> None:
    """Write speeds in :func:`read_speeds`'s format (``header``: comment lines), atomically
    (:func:`prb_swim.core.tables.write_table`; fractions to 2 decimals, speeds to 6 digits)."""
    write_table(os.fspath(path), {"material": list(data.material),
                                  "omega_fraction": [f"{f:.2f}" for f in data.fraction],
                                  "speed_m_s": [f"{v:.6g}" for v in data.speed]},
                comments=header.splitlines())


# ------------------------------------------------------------------------------------------ fits
#: the rig's unknowns `--fit rig` can calibrate: name -> (spec override key, unit, lower, upper, log)
RIG_PARAMETERS = {
    "canister_cd": ("head.cd.0", "1", 0.05, 20.0, False),
    "arm_damping": ("mount.damping", "N m s/rad", 0.0, 0.5, False),
    "arm_friction": ("mount.frictionloss", "N m", 0.0, 0.05, False),
    "arm_inertia": ("mount.inertia", "kg m^2", 0.01, 2.0, True),
}
DEFAULT_RIG = ("canister_cd", "arm_damping")
#: least-squares settings for simulated residuals: finite-difference steps well above the runs'
#: numerical noise, and tolerances at the level the speeds can be computed to
_LSQ = dict(diff_step=1e-3, ftol=1e-5, xtol=1e-3, gtol=1e-8)
CD_BOUNDS = (0.1, 4.0)
#: coefficients fits: "lift" (default) one constant C_L per material with C_D held at Table II's mean
#: for the material: the one combination the speeds determine (a free constant pair per material
#: lies along a valley, README); "per-material" a free constant pair per material; "shared" one
#: pair for every case
COEFFICIENT_MODES = ("lift", "per-material", "shared")
CL_BOUNDS = (-2.0, 1.0)


def _rig_value(spec, name):
    s = load_rig_spec(spec)
    return {"canister_cd": s.head.cd[0], "arm_damping": s.mount.damping,
            "arm_friction": s.mount.frictionloss, "arm_inertia": s.mount.inertia}[name]


def rig_overrides(values: dict) -> list:
    """Spec overrides setting the rig parameters ``values`` ({name: value}, names of RIG_PARAMETERS)."""
    out = []
    for k, v in values.items():
        if k not in RIG_PARAMETERS:
            raise InputError(f"rig parameter {k!r}: one of {', '.join(RIG_PARAMETERS)}")
        out.append(f"{RIG_PARAMETERS[k][0]}={float(v)!r}")
    return out


def model_speeds(spec, data: SpeedData, pool: CasePool, *, rig: dict | None = None, coefficients=None,
                 links=None, rigid_links=RIGID_LINKS, duration=None, settle=None, guess=None) -> list:
    """Simulated speeds [m/s] (list of ArmResult) of ``data``'s cases: the rig of ``spec`` with
    ``rig`` overrides, and ``coefficients`` {(material, fraction) or material: (cd, cl)} (Table II
    where absent).
    ``guess``: the arms' starting speeds [m/s], one per case (default: the measured speeds)."""
    s = load_rig_spec(spec)
    extra = rig_overrides(rig or {})
    coefficients = coefficients or {}
    guess = data.speed if guess is None else guess
    cases = [dict(spec=s, material=m, fraction=f, links=links, rigid_links=rigid_links, duration=duration,
                  settle=settle, overrides=tuple(extra),
                  coefficients_from=coefficients.get((m, f), coefficients.get(m, "table-ii")), initial_speed=float(g))
             for m, f, g in zip(data.material, data.fraction, guess)]
    return pool.map(cases)


@dataclass
class SpeedsFit:
    """A speeds fit: ``mode`` "rig" or "coefficients"; ``fits``: {group: FitResult} (one group "rig"
    or "shared", or one per material); ``simulated``: the cases' ArmResults at the optimum; the
    data; ``table_ii``: {material: (mean C_D, mean C_L) of Table II over the data's fractions}."""

    mode: str
    data: SpeedData
    fits: dict
    simulated: list
    table_ii: dict
    setting: dict
    simulations: int
    wall_time: float
    coefficients_mode: str = ""

    @property
    def residuals(self) -> np.ndarray:
        return np.array([r.speed for r in self.simulated]) - np.array(self.data.speed)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.residuals ** 2)))


class _Counter:
    def __init__(self):
        self.n = 0


def _rows_of(data: SpeedData, group: str) -> list:
    return [i for i, m in enumerate(data.material) if group in ("shared", m)]


def _subset(data: SpeedData, group: str) -> SpeedData:
    """The rows of one material (or all of them for "shared")."""
    idx = _rows_of(data, group)
    return SpeedData(path=data.path, material=tuple(data.material[i] for i in idx),
                     fraction=tuple(data.fraction[i] for i in idx), speed=tuple(data.speed[i] for i in idx))


def _group_coefficients(mode: str, sub: SpeedData, values: dict, cd_fixed: dict | None = None) -> dict:
    """{(material, fraction): (cd, cl)} of a coefficients fit's group at ``values``: "lift" holds
    C_D at ``cd_fixed[material]`` (Table II's mean over the data's speeds) under the fitted C_L; the
    pairs use the fitted C_D too."""
    if mode == "lift":
        return {(m, f): (cd_fixed[m], values["cl"]) for m, f in zip(sub.material, sub.fraction)}
    return {(m, f): (values["cd"], values["cl"]) for m, f in zip(sub.material, sub.fraction)}


def fit_speeds(data, spec=None, *, fit: str = "rig", parameters=DEFAULT_RIG, coefficients: str = "lift",
               workers: int = 2, links=None, rigid_links=RIGID_LINKS, duration=None, settle=None,
               starts: int = 2, seed: int = 0,
               overrides=(), max_nfev: int | None = 15, log=None) -> SpeedsFit:
    """Fit merry-go-round speeds.

    ``fit="rig"``: the rig ``parameters`` (names of :data:`RIG_PARAMETERS`; default the canister's
    axial drag coefficient and the arm's linear damping), shared by every case, with the filament
    coefficients of Table II. ``fit="coefficients"``: the filament's coefficients (C_L for the
    positive motor direction; the lift's sign follows the direction) with the rig as in ``spec``:
    ``coefficients="lift"`` one constant C_L per material, C_D held at Table II's mean for the
    material (over the data's speeds);
    ``"per-material"`` one constant (C_D, C_L) pair per material; ``"shared"`` one pair for every
    case. Each material is a separate fit of its own cases (one fit of all of them for "shared").

    Every residual evaluation simulates the cases (on ``workers`` processes), each arm starting at
    its measured speed (a fixed guess, so the residual is a deterministic, smooth function of the
    parameters; the result does not depend on it). Residuals: simulated - measured [m/s].
    ``duration``, ``settle`` [s]: each run's length and spin-up (default: the spec's duration and a
    third of it); ``links``, ``rigid_links``: filament links of the soft and rigid modules
    (:func:`case_overrides`). ``max_nfev``: per start, scipy's count (finite-difference
    evaluations come on top). ``log``: optional ``f(str)`` told of every residual evaluation.
    """
    t_wall = time.perf_counter()
    meas = read_speeds(data) if isinstance(data, (str, os.PathLike)) else data
    s = load_rig_spec(spec, overrides)
    if fit not in ("rig", "coefficients"):
        raise InputError(f"--fit: must be 'rig' or 'coefficients', got {fit!r}")
    if starts < 1:
        raise InputError(f"starts: must be at least 1, got {starts}")
    counter = _Counter()
    cache = {}

    def memo(key, run):
        if key not in cache:
            cache[key] = run()
            counter.n += len(cache[key])
            if log is not None:
                r = np.array([x.speed for x in cache[key]])
                vals = ", ".join(f"{k} {v:.6g}" for k, v in key[1:])
                log(f"  [{key[0]} evaluation {sum(1 for c in cache if c[0] == key[0])}: {vals}; speeds "
                    f"{', '.join(f'{v:+.4f}' for v in r)}; {counter.n} simulations, "
                    f"{time.perf_counter() - t_wall:.0f} s]")
        return cache[key]

    fits = {}
    tab = {}
    for mat in meas.materials():
        frs = sorted({f for m, f in zip(meas.material, meas.fraction) if m == mat})
        cc = [flagellum.coefficients(mat, f) for f in frs]
        tab[mat] = (float(np.mean([c[0] for c in cc])), float(np.mean([c[1] for c in cc])))
    cd_fixed = {m: c[0] for m, c in tab.items()}
    run = dict(links=links, rigid_links=rigid_links, duration=duration, settle=settle)
    with CasePool(workers) as pool:
        if fit == "rig":
            names = list(parameters)
            if not names:
                raise InputError("--parameters: name at least one rig parameter")
            params = []
            for nm in names:
                if nm not in RIG_PARAMETERS:
                    raise InputError(f"--parameters: unknown rig parameter {nm!r} (one of {', '.join(RIG_PARAMETERS)})")
                _, unit, lo, hi, is_log = RIG_PARAMETERS[nm]
                x0 = min(max(_rig_value(s, nm), lo), hi)
                params.append(Parameter(nm, unit, lo, hi, x0=x0, log=is_log))
            if len(meas) <= len(params):
                raise InputError(f"{meas.path}: {len(meas)} speeds cannot determine {len(params)} rig parameters")

            def residual(v):
                res = memo(("rig",) + tuple(sorted(v.items())),
                           lambda: model_speeds(s, meas, pool, rig=v, **run))
                return np.array([r.speed for r in res]) - np.array(meas.speed)

            fits["rig"] = lsq(residual, params, starts=starts, seed=seed, max_nfev=max_nfev,
                              skip_errors=(SimulationDiverged,), **_LSQ)
            best_rig = fits["rig"].values
        else:
            if coefficients not in COEFFICIENT_MODES:
                raise InputError(f"--coefficients: must be one of {', '.join(COEFFICIENT_MODES)}, got {coefficients!r}")
            for g in (meas.materials() if coefficients != "shared" else ["shared"]):
                sub = _subset(meas, g)
                need = 2 if coefficients == "lift" else 3
                if len(sub) < need:
                    raise InputError(f"{meas.path}: {g}: {len(sub)} speeds cannot determine "
                                     f"{'C_L' if coefficients == 'lift' else 'C_D and C_L'} (needs {need} or more)")
                mats = list(tab) if g == "shared" else [g]
                cd0 = float(np.mean([tab[m][0] for m in mats]))
                cl0 = float(np.mean([tab[m][1] for m in mats]))
                params = [Parameter("cl", "1", *CL_BOUNDS, x0=min(max(cl0, CL_BOUNDS[0]), CL_BOUNDS[1]))]
                if coefficients != "lift":
                    params.insert(0, Parameter("cd", "1", *CD_BOUNDS, x0=min(max(cd0, CD_BOUNDS[0]), CD_BOUNDS[1])))

                def residual(v, sub=sub, g=g):
                    co = _group_coefficients(coefficients, sub, v, cd_fixed)
                    res = memo((g,) + tuple(sorted(v.items())),
                               lambda: model_speeds(s, sub, pool, coefficients=co, **run))
                    return np.array([r.speed for r in res]) - np.array(sub.speed)

                fits[g] = lsq(residual, params, starts=starts, seed=seed, max_nfev=max_nfev,
                              skip_errors=(SimulationDiverged,), **_LSQ)
            best_rig = {}
        # the cases at the optimum: every group's optimum was one of its evaluations
        if fit == "rig":
            simulated = memo(("rig",) + tuple(sorted(best_rig.items())),
                             lambda: model_speeds(s, meas, pool, rig=best_rig, **run))
        else:
            simulated = [None] * len(meas)
            for g, f in fits.items():
                sub = _subset(meas, g)
                co = _group_coefficients(coefficients, sub, f.values, cd_fixed)
                res = memo((g,) + tuple(sorted(f.values.items())),
                           lambda: model_speeds(s, sub, pool, coefficients=co, **run))
                for i, r in zip(_rows_of(meas, g), res):
                    simulated[i] = r
    setting = rig_setting(load_rig(s, best_rig))
    setting["links_override"] = links
    setting["rigid_links"] = rigid_links
    return SpeedsFit(mode=fit, data=meas, fits=fits, simulated=simulated, table_ii=tab, setting=setting,
                    simulations=counter.n, wall_time=time.perf_counter() - t_wall,
                    coefficients_mode=coefficients if fit == "coefficients" else "")


def load_rig(spec, rig: dict):
    """``spec`` with the rig parameters ``rig`` applied."""
    return load_rig_spec(spec, rig_overrides(rig))


def fit_record(res: SpeedsFit, data_path=None, spec_path=None, spec_data=None, argv=None):
    """The fit as a :class:`~prb_swim.core.records.FitRecord` (kind merry_go_round_rig or
    merry_go_round_coefficients). Coefficient parameters are named ``cd``/``cl`` (shared) or
    ``cd_<material>``/``cl_<material>``; the statistics are of the whole data set."""
    params = {}
    groups = {}
    for g, f in res.fits.items():
        for p in f.params:
            name = p.name if g in ("rig", "shared") else f"{p.name}_{flagellum.slug(g)}"
            params[name] = Param(name=name, value=f.values[p.name], unit=p.unit, bounds=(p.lower, p.upper),
                                 ci95=f.ci95[p.name], stderr=f.stderr[p.name], interval=f.method.get(p.name),
                                 flags=f.flags.get(p.name, ()))
        groups[g] = f.statistics()
    r = res.residuals
    nparam = len(params)
    first = next(iter(res.fits.values()))
    stats = {"cost": float(0.5 * r @ r), "rmse": res.rmse, "nfev": int(sum(f.nfev for f in res.fits.values())),
             "status": int(min(f.status for f in res.fits.values())),
             "message": first.message if len(res.fits) == 1 else
             "; ".join(f"{g}: {f.message}" for g, f in res.fits.items()),
             "n_data": len(r), "dof": len(r) - nparam, "simulations": res.simulations,
             "at_bound": [f"{p}" if g in ("rig", "shared") else f"{p}_{flagellum.slug(g)}"
                          for g, f in res.fits.items() for p in f.at_bound],
             "wall_time_s": res.wall_time}
    if res.mode == "rig":
        spec_keys = {p: RIG_PARAMETERS[p][0] for p in res.fits["rig"].values}
        method = ("rig parameters shared by every case, fitted by multistart bounded least squares on "
                  "simulated - measured speeds (prb_swim.fitting.fitter); filament coefficients from 001 Table II")
    else:
        spec_keys = {"cd": "environment.fluid.cd", "cl": "environment.fluid.cl (for motor direction +1)"}
        what = {"lift": "one constant C_L per material, C_D held at Table II's mean for the material",
                "per-material": "one constant (C_D, C_L) pair per material",
                "shared": "one (C_D, C_L) pair for every case"}[res.coefficients_mode]
        method = (f"filament coefficients ({res.coefficients_mode}: {what}; each material a separate fit of its "
                  "own cases) by multistart bounded least squares on simulated - measured speeds; rig as in the spec")
    extra = {"mode": res.mode, "coefficients_mode": res.coefficients_mode or None, "method": method,
             "spec_keys": spec_keys, "groups": groups,
             "cases": [{"material": m, "omega_fraction": f, "measured_m_s": v, "simulated_m_s": x.speed,
                        "residual_m_s": x.speed - v, "steady": x.steady, "warning": x.warning,
                        "cd": x.cd, "cl": x.cl}
                       for m, f, v, x in zip(res.data.material, res.data.fraction, res.data.speed, res.simulated)],
             "table_ii_mean": {m: {"cd": c[0], "cl": c[1]} for m, c in res.table_ii.items()},
             "setting": res.setting}
    kind = KIND_RIG if res.mode == "rig" else KIND_COEFFICIENTS
    return FitRecord(kind=kind, parameters=params, statistics=stats,
                     provenance=provenance(data_path=data_path, spec_path=spec_path, argv=argv, spec_data=spec_data),
                     extra=extra)
