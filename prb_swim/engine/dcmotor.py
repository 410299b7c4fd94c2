"""The DC motor that drives the one-point-actuated microswimmer of 002, and its compensator.

002 (Sec. 3.1) joins head and tail with a DC motor "modeled as an electromechanical converter" and a
compensator designed for a phase margin of at least 45 deg and a closed-loop bandwidth covering the
30-90 Hz drive. The paper refers to a Table 1 for the motor's figures, but the table is not in our
text, so every motor figure below is *assumed* (see :class:`DCMotor`).

Pieces, in the order of the data flow:

- :class:`DCMotor`: armature resistance, inductance, torque and back-EMF constants, rotor inertia,
  viscous friction, gear ratio and supply voltage (SI).
- :func:`plant`: the linear plant from terminal voltage [V] to output-shaft angle [rad] with the
  load (the tail) lumped as an extra inertia and viscous damping, as a ``scipy.signal`` state space
  (states ``[theta, omega, i]``); :func:`plant_tf` gives its transfer function.
- :func:`rigid_tail_load`: that lumped inertia and damping for a rigid tail under the paper's per-element
  Stokes drag (the stiffest case: a flexible tail moves less fluid and less mass with the shaft).
- :func:`design_compensator`: a lead (or PID = PI x lead) compensator from the loop shape at a
  crossover found so that the closed-loop -3 dB bandwidth meets the target; returns a
  :class:`Compensator` holding the coefficients, the :class:`LoopMargins` measured from the frequency
  response, and the tracking of ``A sin(2 pi f t)``.
- :class:`MotorController`: the discrete-time (step ``dt``) compensator + armature circuit for use
  inside a MuJoCo run, with voltage saturation, anti-windup and per-step power bookkeeping;
  :func:`mujoco_external` wraps it as the ``external=`` hook of :func:`prb_swim.engine.simulate.simulate`.

Sign conventions: positive voltage drives positive current and positive torque about the motor axis;
``torque`` is what the output shaft applies to what it drives (rotor inertia excluded: put
:attr:`DCMotor.reflected_inertia` on the MuJoCo joint as armature).
"""
from __future__ import annotations

import array
import functools
import importlib
import math
import warnings
from dataclasses import dataclass, field, fields

import mujoco
import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.engine import lti
from prb_swim.engine.lti import LoopMargins, loop_margins

__all__ = ["DCMotor", "plant", "plant_tf", "plant_poly", "rigid_tail_load", "TailLoad", "LoopMargins", "loop_margins",
           "Compensator", "design_compensator", "MotorController", "StepPower", "mujoco_external",
           "default_design", "report_lines", "DRIVE_FREQUENCIES", "MotorHook"]


def _scipy(name: str):  # scipy.<name> (signal: ~1 s), imported at first use, not with the package
    return importlib.import_module(f"scipy.{name}")


@functools.lru_cache(maxsize=64)
def _tustin(num: tuple, den: tuple, dt: float):   # (ad, bd, cd, dd, dt) of C(s) = num / den at dt: Tustin
    return lti.bilinear(lti.tf2ss(num, den), dt)


#: 002's drive frequencies [Hz] (Sec. 4.1, item 2).
DRIVE_FREQUENCIES = (30.0, 50.0, 70.0, 90.0)


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name}: must be finite, got {v}")
    if v < 0 or (v == 0 and not allow_zero):
        raise InputError(f"{name}: must be {'non-negative' if allow_zero else 'positive'}, got {v}")
    return v


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DCMotor:
    """A brushed (coreless) DC motor, SI units.

    The defaults are **assumed**: 002 gives no motor figures in our text (its Table 1 is missing).
    They are typical of the 6 mm coreless, precious-metal-commutated class (e.g. a 0615-size
    micromotor, 0.1-0.2 mN m continuous torque), chosen to be mutually consistent rather than copied
    from one datasheet:

    resistance 10 ohm (terminal resistance, assumed);
    inductance 30e-6 H (coreless windings: tens of uH, assumed; L/R = 3 us, far below any MuJoCo step);
    torque_constant 1.5e-3 N m/A (assumed; no-load speed at 4.5 V about 3000 rad/s = 29 krpm);
    back_emf_constant 1.5e-3 V s/rad (equal to the torque constant in SI, by energy conservation);
    rotor_inertia 1.0e-9 kg m^2 (0.01 g cm^2, assumed; mechanical time constant R J/kt^2 = 4.4 ms);
    viscous_friction 5e-9 N m s/rad (assumed: about 15 uN m of friction near no-load speed);
    gear_ratio 1 (direct drive: the tail's inertia, ~1e-9 kg m^2, already matches the rotor's,
    so a gearhead would only add reflected rotor inertia N^2 J);
    voltage_limit 4.5 V (supply / driver limit, assumed).

    ``gear_ratio`` N = motor speed / output speed; the output sees torque N kt i, back-EMF N ke omega,
    inertia N^2 J and friction N^2 b (an ideal, lossless, backlash-free gear).
    """

    resistance: float = 10.0
    inductance: float = 30e-6
    torque_constant: float = 1.5e-3
    back_emf_constant: float = 1.5e-3
    rotor_inertia: float = 1.0e-9
    viscous_friction: float = 5e-9
    gear_ratio: float = 1.0
    voltage_limit: float = 4.5

    def __post_init__(self):
        for f in fields(self):
            _positive(f.name, getattr(self, f.name),
                      allow_zero=f.name in ("inductance", "rotor_inertia", "viscous_friction"))
        kt, ke = self.torque_constant, self.back_emf_constant
        # In SI the two are the same flux linkage; a mismatch would create or destroy energy.
        if abs(kt - ke) > 0.05 * max(kt, ke):
            raise InputError(f"back_emf_constant: {ke} V s/rad differs from torque_constant {kt} N m/A "
                             "by more than 5 %; in SI units they are equal")

    @property
    def R(self) -> float:
        return self.resistance

    @property
    def L(self) -> float:
        return self.inductance

    @property
    def kt(self) -> float:
        return self.torque_constant

    @property
    def ke(self) -> float:
        return self.back_emf_constant

    @property
    def J(self) -> float:
        return self.rotor_inertia

    @property
    def b(self) -> float:
        return self.viscous_friction

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the output shaft, N^2 J [kg m^2] (MuJoCo joint armature)."""
        return self.gear_ratio ** 2 * self.rotor_inertia

    @property
    def reflected_friction(self) -> float:
        """Rotor viscous friction seen at the output shaft, N^2 b [N m s/rad]."""
        return self.gear_ratio ** 2 * self.viscous_friction

    @property
    def back_emf_damping(self) -> float:
        """N^2 (kt ke / R + b) [N m s/rad]: the shaft damping of the quasi-static armature (L -> 0) plus
        the rotor friction; what :func:`mujoco_external` with ``back_emf="implicit"`` puts on the joint."""
        return self.gear_ratio ** 2 * (self.kt * self.ke / self.R + self.viscous_friction)

    @property
    def electrical_time_constant(self) -> float:
        """L / R [s]."""
        return self.inductance / self.resistance

    @property
    def stall_torque(self) -> float:
        """Output torque at the voltage limit and zero speed, N kt V / R [N m]."""
        return self.gear_ratio * self.torque_constant * self.voltage_limit / self.resistance

    @property
    def no_load_speed(self) -> float:
        """Output speed at the voltage limit without friction or load, V / (N ke) [rad/s]."""
        return self.voltage_limit / (self.gear_ratio * self.back_emf_constant)


def _load(load_inertia, load_damping) -> tuple[float, float]:
    return (_positive("load_inertia", load_inertia, allow_zero=True),
            _positive("load_damping", load_damping, allow_zero=True))


def plant(motor: DCMotor, load_inertia: float = 0.0, load_damping: float = 0.0):
    """Linear plant (a ``scipy.signal.StateSpace``), terminal voltage V [V] -> output-shaft angle theta [rad].

    States ``[theta, omega, i]`` (rad, rad/s, A) with J_t = N^2 J + load_inertia, b_t = N^2 b +
    load_damping::

        theta' = omega
        J_t omega' = N kt i - b_t omega
        L i' = V - R i - N ke omega

    With ``inductance == 0`` the current is quasi-static and the states are ``[theta, omega]``.
    """
    a, b, c = _plant_matrices(motor, load_inertia, load_damping)
    return _scipy("signal").StateSpace(np.array(a), np.array(b), np.array(c), np.zeros((1, 1)))


def _plant_matrices(motor, load_inertia, load_damping) -> tuple[list, list, list]:
    """(A, B, C) of :func:`plant` (nested lists), its arguments validated."""
    if not isinstance(motor, DCMotor):
        raise InputError(f"motor: expected a DCMotor, got {type(motor).__name__}")
    jl, bl = _load(load_inertia, load_damping)
    n = motor.gear_ratio
    jt = motor.reflected_inertia + jl
    bt = motor.reflected_friction + bl
    if jt <= 0:
        raise InputError("load_inertia: rotor plus load inertia must be positive")
    ktau, keps, r, ind = n * motor.kt, n * motor.ke, motor.R, motor.L
    if ind > 0:
        a = [[0.0, 1.0, 0.0], [0.0, -bt / jt, ktau / jt], [0.0, -keps / ind, -r / ind]]
        b = [[0.0], [0.0], [1.0 / ind]]
        c = [[1.0, 0.0, 0.0]]
    else:
        a = [[0.0, 1.0], [0.0, -(bt + ktau * keps / r) / jt]]
        b = [[0.0], [ktau / (r * jt)]]
        c = [[1.0, 0.0]]
    return a, b, c


def plant_tf(motor: DCMotor, load_inertia: float = 0.0, load_damping: float = 0.0):
    """The ``scipy.signal.TransferFunction`` of :func:`plant_poly`."""
    return _scipy("signal").TransferFunction(*plant_poly(motor, load_inertia, load_damping))


def plant_poly(motor: DCMotor, load_inertia: float = 0.0,
               load_damping: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(num, den), theta(s)/V(s) = N kt / (s [(L s + R)(J_t s + b_t) + N^2 kt ke]) normalised to a monic
    denominator (highest power first; what :func:`plant_tf` holds, without importing scipy.signal)."""
    _plant_matrices(motor, load_inertia, load_damping)  # validates
    jl, bl = _load(load_inertia, load_damping)
    n = motor.gear_ratio
    jt = motor.reflected_inertia + jl
    bt = motor.reflected_friction + bl
    emf = n * n * motor.kt * motor.ke
    inner = np.polyadd(np.polymul([motor.L, motor.R], [jt, bt]), [emf])  # (L s + R)(J_t s + b_t) + N^2 kt ke
    den = np.trim_zeros(np.polymul(inner, [1.0, 0.0]), "f")  # drops the s^3 term when L = 0
    num = np.array([n * motor.kt])
    return lti.normalize(num / den[0], den / den[0])


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TailLoad:
    """A rigid tail lumped at the motor shaft.

    inertia [kg m^2] = m L^2 / 3 (slender rod about its end); damping [N m s/rad] = sum over the
    elements of 6 pi mu R s_i^2 (002 eq. (3), each element at its centre s_i moving at omega s_i);
    radius [m] the cylinder radius used in the drag; mass [kg], length [m], viscosity [Pa s], elements.
    """

    inertia: float
    damping: float
    radius: float
    mass: float
    length: float
    viscosity: float
    elements: int


def rigid_tail_load(mass: float = 2.02e-4, length: float = 4.3e-3, *, viscosity: float = 0.0964,
                    radius: float | None = None, density: float = 1065.02, elements: int = 11) -> TailLoad:
    """Inertia and viscous damping of a rigid cylindrical tail turned about its base.

    Defaults: 002's tail mass 0.202 g, the cylindrical length 4.3 mm, silicone oil 0.0964 Pa s,
    EcoFlex 00-30 at 1065.02 kg/m^3, 11 rigid elements. Without ``radius`` the cylinder radius follows
    from mass, length and density (m = rho pi R^2 L). Uses 002's Stokes law F = 6 pi R mu v per
    element with both signs (the linearisation; the paper keeps only the "repulsive" half).
    """
    m = _positive("mass", mass)
    ln = _positive("length", length)
    mu = _positive("viscosity", viscosity, allow_zero=True)
    if isinstance(elements, bool) or int(elements) != elements or elements < 1:
        raise InputError(f"elements: must be a positive integer, got {elements!r}")
    elements = int(elements)
    if radius is None:
        rho = _positive("density", density)
        rad = math.sqrt(m / (rho * math.pi * ln))
    else:
        rad = _positive("radius", radius)
    s = (np.arange(elements) + 0.5) * ln / elements
    damping = float(np.sum(6 * math.pi * mu * rad * s ** 2))
    return TailLoad(inertia=m * ln ** 2 / 3.0, damping=damping, radius=rad, mass=m, length=ln,
                    viscosity=mu, elements=elements)


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Compensator:
    """A continuous compensator C(s) = num(s)/den(s) (V per rad of angle error), designed for a plant.

    num, den: polynomial coefficients, highest power of s first; kind "lead" or "pid"; params: the
    design figures (gain, zero/pole frequencies [rad/s], and for "pid" the parallel gains kp [V/rad],
    ki [V/(rad s)], kd [V s/rad] with derivative filter time constant tf [s]); plant_num/plant_den:
    the plant theta/V used; margins: :class:`LoopMargins` measured from the frequency response;
    tracking: {f [Hz]: (amplitude ratio |T|, phase lag [deg])} of the closed loop at the drive
    frequencies.
    """

    num: np.ndarray
    den: np.ndarray
    kind: str
    params: dict
    plant_num: np.ndarray
    plant_den: np.ndarray
    margins: LoopMargins
    tracking: dict = field(default_factory=dict)

    @property
    def loop(self) -> tuple[np.ndarray, np.ndarray]:
        """Loop gain C P as (num, den)."""
        return np.polymul(self.num, self.plant_num), np.polymul(self.den, self.plant_den)

    @property
    def closed_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """theta/theta_ref = C P / (1 + C P) as (num, den)."""
        ln, ld = self.loop
        return ln, np.polyadd(ld, ln)

    def tracking_at(self, frequency) -> tuple[np.ndarray, np.ndarray]:
        """(amplitude ratio, phase lag [deg]) of theta/theta_ref at ``frequency`` [Hz] (scalar or (K,))."""
        f = np.atleast_1d(np.asarray(frequency, float))
        num, den = self.closed_loop
        _, h = lti.freqs(num, den, 2 * math.pi * f)
        return np.abs(h), -np.degrees(np.angle(h))


def _phase_deg(num, den, w: float) -> float:
    """Continuous phase of num/den at s = jw [deg], from its roots (no wrapping)."""
    s = 1j * w
    ph = sum(np.angle(s - z) for z in np.roots(num)) if len(num) > 1 else 0.0
    ph -= sum(np.angle(s - p) for p in np.roots(den))
    ph += 0.0 if (num[0] / den[0]) > 0 else math.pi
    return math.degrees(ph)


def _lead_at(pn, pd, wc: float, pm_deg: float, kind: str, integral_ratio: float):
    """Lead (x PI) with max phase at wc and |C P (j wc)| = 1 giving phase margin ``pm_deg``."""
    plant_phase = _phase_deg(pn, pd, wc)
    pi_lag = math.degrees(math.atan(1.0 / integral_ratio)) if kind == "pid" else 0.0
    phi = pm_deg - 180.0 - plant_phase + pi_lag
    phi = min(max(phi, 0.0), 89.0)  # clamped while searching; the caller rejects > max_lead_deg
    sphi = math.sin(math.radians(phi))
    alpha = (1 + sphi) / (1 - sphi)
    wz, wp = wc / math.sqrt(alpha), wc * math.sqrt(alpha)
    lead_num, lead_den = np.array([1.0 / wz, 1.0]), np.array([1.0 / wp, 1.0])
    if kind == "pid":
        wi = wc / integral_ratio
        shape_num = np.polymul([1.0, wi], lead_num)
        shape_den = np.polymul([1.0, 0.0], lead_den)
    else:
        wi = 0.0
        shape_num, shape_den = lead_num, lead_den
    _, h = lti.freqs(np.polymul(shape_num, pn), np.polymul(shape_den, pd), [wc])
    gain = 1.0 / abs(h[0])
    return gain * shape_num, shape_den, dict(gain=gain, lead_phase_deg=phi, alpha=alpha, zero=wz, pole=wp,
                                            integral_zero=wi, crossover_design_hz=wc / (2 * math.pi))


def design_compensator(motor: DCMotor, load_inertia: float = 0.0, load_damping: float = 0.0, *,
                       bandwidth_hz: float = 200.0, phase_margin_deg: float = 45.0, kind: str = "lead",
                       margin_reserve_deg: float = 3.0, integral_ratio: float = 10.0,
                       max_lead_deg: float = 70.0, tracking_frequencies=DRIVE_FREQUENCIES) -> Compensator:
    """Loop-shaping design of a position compensator for :func:`plant` (voltage in, angle out).

    The crossover w_c is searched (Brent, in log w) so that the closed-loop -3 dB bandwidth equals
    ``bandwidth_hz``; at each trial w_c a single lead puts its maximum phase at w_c, sized to give
    ``phase_margin_deg + margin_reserve_deg`` (the reserve covers the sampling delay of the discrete
    implementation, about w_c dt / 2), and the gain sets |C P (j w_c)| = 1.

    kind "lead": C = K (s/w_z + 1)/(s/w_p + 1). kind "pid": C = K (1 + w_i/s)(s/w_z + 1)/(s/w_p + 1)
    with w_i = w_c / ``integral_ratio`` (a PID with filtered derivative, which also rejects a constant
    load torque, such as a tail's mean elastic torque), reported as parallel gains too.

    Returns a :class:`Compensator` whose margins are re-measured from the frequency response by
    :func:`loop_margins`. Raises InputError when an argument is invalid or the bandwidth needs more
    phase than one lead of ``max_lead_deg`` gives.
    """
    bw = _positive("bandwidth_hz", bandwidth_hz)
    pm = _positive("phase_margin_deg", phase_margin_deg)
    if pm >= 90:
        raise InputError(f"phase_margin_deg: must be below 90, got {pm}")
    _positive("margin_reserve_deg", margin_reserve_deg, allow_zero=True)
    _positive("integral_ratio", integral_ratio)
    if kind not in ("lead", "pid"):
        raise InputError(f"kind: must be 'lead' or 'pid', got {kind!r}")
    pn, pd = (np.asarray(v, float).ravel() for v in plant_poly(motor, load_inertia, load_damping))
    target = pm + margin_reserve_deg
    wb = 2 * math.pi * bw

    def achieved_bw(lwc: float) -> float:
        num, den, _ = _lead_at(pn, pd, 10 ** lwc, target, kind, integral_ratio)
        mg = loop_margins(np.polymul(num, pn), np.polymul(den, pd), w=np.logspace(lwc - 3, lwc + 3, 6000))
        return mg.bandwidth_hz if math.isfinite(mg.bandwidth_hz) else 0.0

    lo, hi = math.log10(wb) - 1.0, math.log10(wb) + 0.5
    f_lo, f_hi = achieved_bw(lo) - bw, achieved_bw(hi) - bw
    if not (f_lo < 0 < f_hi):
        raise InputError(f"bandwidth_hz: could not bracket a crossover for {bw} Hz "
                         f"(bandwidths {f_lo + bw:.4g} to {f_hi + bw:.4g} Hz)")
    lwc = lti.brentq(lambda x: achieved_bw(x) - bw * 1.002, lo, hi, xtol=1e-6)
    num, den, params = _lead_at(pn, pd, 10 ** lwc, target, kind, integral_ratio)
    if params["lead_phase_deg"] > max_lead_deg:
        raise InputError(f"bandwidth_hz: {bw} Hz needs {params['lead_phase_deg']:.1f} deg of lead at the "
                         f"crossover, more than one stage's {max_lead_deg} deg; lower it or the load")
    if kind == "pid":
        tf_ = 1.0 / params["pole"]
        # num = n2 s^2 + n1 s + n0 over den = tf s^2 + s  <=>  kp + ki/s + kd s/(tf s + 1)
        n2, n1, n0 = num / den[-2]
        tfn = den[0] / den[-2]
        ki = n0
        kp = n1 - ki * tfn
        kd = n2 - kp * tfn
        params.update(kp=float(kp), ki=float(ki), kd=float(kd), tf=float(tf_))
    ln_, ld_ = np.polymul(num, pn), np.polymul(den, pd)
    mg = loop_margins(ln_, ld_)
    if not mg.stable:
        raise InputError("bandwidth_hz: the designed loop is unstable")  # pragma: no cover (defensive)
    comp = Compensator(num=np.asarray(num, float), den=np.asarray(den, float), kind=kind, params=params,
                       plant_num=pn, plant_den=pd, margins=mg)
    freqs = [float(_positive("tracking_frequencies", f)) for f in tracking_frequencies]
    if freqs:
        ratio, lag = comp.tracking_at(freqs)
        comp.tracking.update({f: (float(r), float(g)) for f, r, g in zip(freqs, ratio, lag)})
    return comp


# --------------------------------------------------------------------------------------------------
@dataclass
class StepPower:
    """Mean powers over one controller step [W].

    electrical V i; copper R i^2; magnetic d/dt (L i^2 / 2); conversion N ke omega i (electrical
    power turned mechanical); friction N^2 b omega^2 (rotor viscous loss); mechanical torque omega
    (delivered by the output shaft; equals conversion - friction in SI); load -load_torque omega when a
    load torque was passed (else nan). Exactly, for the held voltage and speed:
    electrical = copper + magnetic + conversion, and conversion = mechanical + friction.
    """

    electrical: float = 0.0
    copper: float = 0.0
    magnetic: float = 0.0
    conversion: float = 0.0
    friction: float = 0.0
    mechanical: float = 0.0
    load: float = math.nan


class MotorController:
    """Discrete compensator + armature circuit, stepped once per simulation step ``dt`` [s].

    Each :meth:`step` samples the angle error, computes the compensator voltage (Tustin
    discretisation of ``compensator``), clips it to +-``voltage_limit`` (anti-windup: the state is
    driven by the error that would have produced the clipped voltage, the observer form for a
    biproper compensator with stable zeros; ``anti_windup=False`` integrates the raw error), holds
    it over the step, and integrates the armature
    circuit L di/dt = V - R i - N ke omega exactly for the held V and omega (exponential update; valid for
    any dt / (L/R), and quasi-static when L = 0). The returned torque uses the step-mean current, so
    the impulse and the energy of the step are exact for the held inputs.

    Attributes: ``current`` [A] (end of the last step), ``last`` (:class:`StepPower` of the last
    step), ``energy`` (dict of the integrals of the StepPower fields [J] since the start, plus
    ``magnetic_stored`` = L i^2 / 2), ``steps``.
    """

    def __init__(self, motor: DCMotor, compensator: Compensator, dt: float, *, current: float = 0.0,
                 anti_windup: bool = True):
        if not isinstance(motor, DCMotor):
            raise InputError(f"motor: expected a DCMotor, got {type(motor).__name__}")
        if not isinstance(compensator, Compensator):
            raise InputError(f"compensator: expected a Compensator, got {type(compensator).__name__}")
        self.dt = _positive("dt", dt)
        self.motor = motor
        self.compensator = compensator
        wc = 2 * math.pi * compensator.margins.crossover_hz
        #: estimated phase margin of the sampled loop: the hold and sampling delay cost about w_c dt / 2
        self.sampled_phase_margin_deg = compensator.margins.phase_margin_deg - math.degrees(wc * self.dt / 2)
        if self.sampled_phase_margin_deg < 0.5 * compensator.margins.phase_margin_deg:
            raise InputError(f"dt: {self.dt:g} s is too long for a {compensator.margins.crossover_hz:.4g} Hz "
                             f"crossover (sampled phase margin {self.sampled_phase_margin_deg:.1f} deg)")
        ad, bd, cd, dd, _ = _tustin(tuple(compensator.num), tuple(compensator.den), self.dt)   # (cached)
        self._A = [list(map(float, row)) for row in ad]
        self._B = [float(v) for v in np.ravel(bd)]
        self._C = [float(v) for v in np.ravel(cd)]
        self._D = float(np.ravel(dd)[0]) if np.size(dd) else 0.0
        self._n = len(self._B)
        # Anti-windup in observer form needs D != 0 and stable zeros (eig of A - B C / D inside |z| < 1).
        self._observer_aw = False
        if self._D != 0 and self._n:
            az = ad - np.outer(np.ravel(bd), np.ravel(cd)) / self._D
            self._observer_aw = bool(np.all(np.abs(np.linalg.eigvals(az)) < 1.0))
        self.anti_windup = bool(anti_windup)
        self._x = [0.0] * self._n
        m = motor
        self._vmax, self._r, self._bf, self._ind = m.voltage_limit, m.R, m.reflected_friction, m.L
        self._ktau, self._keps = m.gear_ratio * m.kt, m.gear_ratio * m.ke
        if m.L > 0:
            x = self.dt * m.R / m.L
            self._a = math.exp(-x)
            self._g1 = -math.expm1(-x) / x            # mean of exp(-t/tau) over the step
            self._g2 = -math.expm1(-2 * x) / (2 * x)  # mean of exp(-2 t/tau)
        else:
            self._a, self._g1, self._g2 = 0.0, 0.0, 0.0
        self.current, self.steps, self.last = float(current), 0, StepPower()
        self.energy = dict(electrical=0.0, copper=0.0, magnetic=0.0, conversion=0.0, friction=0.0,
                           mechanical=0.0, load=0.0, magnetic_stored=0.5 * m.L * self.current ** 2)

    def reset(self, current: float = 0.0) -> None:
        """Zero the compensator state, set the current [A] and clear the energy integrals."""
        self._x = [0.0] * self._n
        self.current = float(current)
        self.steps = 0
        self.last = StepPower()
        for k in self.energy:
            self.energy[k] = 0.0
        self.energy["magnetic_stored"] = 0.5 * self._ind * self.current ** 2

    def step(self, theta_ref: float, theta: float, omega: float, load_torque: float | None = None):
        """Advance one step from output angle ``theta`` [rad] and speed ``omega`` [rad/s] (measured at
        the start of the step) toward ``theta_ref`` [rad].

        Returns (voltage [V], current [A], torque [N m]): the held terminal voltage, the step-mean
        current, and the output-shaft torque N kt i_mean - N^2 b omega to apply over the step.
        ``load_torque`` [N m] (optional) is the torque the load applies to the shaft; it only feeds
        the ``load`` power record.
        """
        v = self.compensate(theta_ref, theta)
        # Armature circuit, exact for held v and omega.
        return self._circuit(v, omega, load_torque)

    def compensate(self, theta_ref: float, theta: float) -> float:
        """Advance the compensator one step on the error ``theta_ref - theta`` [rad] and return the
        held terminal voltage [V] (clipped to the supply, with anti-windup)."""
        e = theta_ref - theta
        x, n = self._x, self._n
        cx = 0.0
        for k in range(n):
            cx += self._C[k] * x[k]
        u = cx + self._D * e
        v = u
        if v > self._vmax:
            v = self._vmax
        elif v < -self._vmax:
            v = -self._vmax
        if v != u and self.anti_windup:
            if self._observer_aw:
                e = (v - cx) / self._D
            else:
                e = 0.0  # freeze the integrating states while saturated
        if n:
            nx = [0.0] * n
            for r in range(n):
                row = self._A[r]
                acc = self._B[r] * e
                for k in range(n):
                    acc += row[k] * x[k]
                nx[r] = acc
            self._x = nx
        return v

    def drive_torque(self, v: float) -> float:
        """N kt V / R [N m]: the quasi-static armature's torque at standstill for the held voltage
        ``v`` [V]; the rest, -N^2 (kt ke / R + b) omega, is :attr:`DCMotor.back_emf_damping`."""
        return self._ktau * v / self._r

    def settle_quasi_static(self, v: float, omega: float) -> tuple[float, float]:
        """Close a step of the quasi-static armature (L -> 0) held at ``v`` [V], now that the speed it
        moved the shaft with, ``omega`` [rad/s], is known: returns (current [A], shaft torque [N m]) and
        books the step's powers, so electrical = copper + mechanical + friction exactly."""
        i = (v - self._keps * omega) / self._r
        tau = self._ktau * i - self._bf * omega
        p = self.last
        p.electrical, p.copper, p.magnetic = v * i, self._r * i * i, 0.0
        p.conversion, p.friction, p.mechanical, p.load = (self._keps * omega * i, self._bf * omega * omega,
                                                          tau * omega, math.nan)
        en, dt = self.energy, self.dt
        for k in ("electrical", "copper", "conversion", "friction", "mechanical"):
            en[k] += getattr(p, k) * dt
        self.current = i
        self.steps += 1
        return i, tau

    def _circuit(self, v: float, omega: float, load_torque):
        i0 = self.current
        iss = (v - self._keps * omega) / self._r
        d0 = i0 - iss
        i1 = iss + d0 * self._a
        imean = iss + d0 * self._g1
        isq = iss * iss + 2 * iss * d0 * self._g1 + d0 * d0 * self._g2
        self.current = i1
        torque = self._ktau * imean - self._bf * omega
        dt = self.dt
        p = self.last
        p.electrical = v * imean
        p.copper = self._r * isq
        p.magnetic = 0.5 * self._ind * (i1 * i1 - i0 * i0) / dt
        p.conversion = self._keps * omega * imean
        p.friction = self._bf * omega * omega
        p.mechanical = torque * omega
        p.load = -load_torque * omega if load_torque is not None else math.nan
        en = self.energy
        en["electrical"] += p.electrical * dt
        en["copper"] += p.copper * dt
        en["magnetic"] += p.magnetic * dt
        en["conversion"] += p.conversion * dt
        en["friction"] += p.friction * dt
        en["mechanical"] += p.mechanical * dt
        if load_torque is not None:
            en["load"] += p.load * dt
        en["magnetic_stored"] = 0.5 * self._ind * i1 * i1
        self.steps += 1
        return v, imean, torque


# --------------------------------------------------------------------------------------------------
class MotorHook:
    """``external(model, data)`` for :func:`prb_swim.engine.simulate.simulate`; see :func:`mujoco_external`."""

    def __init__(self, controller: MotorController, reference, joint: str, actuator: str,
                 torque_scale: float = 1.0, back_emf: str = "explicit"):
        self.controller = controller
        self.torque_scale = float(torque_scale)
        if back_emf not in ("explicit", "implicit"):
            raise InputError(f"back_emf: must be 'explicit' or 'implicit', got {back_emf!r}")
        self.back_emf = back_emf
        self._pending = None
        #: w of the step's speed w omega_(k+1) + (1 - w) omega_k (1: semi-implicit Euler; simulate sets it)
        self.speed_weight = 1.0
        self.reference = reference
        self.joint = joint
        self.actuator = actuator
        self._ids = None
        self._t_last = None
        self._torque = 0.0
        self.log = {k: array.array("d") for k in ("t", "theta_ref", "theta", "omega", "voltage", "current",
                                                   "torque", "electrical", "copper", "mechanical")}  # float64

    def _resolve(self, m):
        try:
            j = m.joint(self.joint)
            a = m.actuator(self.actuator)
        except KeyError as exc:
            raise InputError(f"joint/actuator: the model has no {exc}") from None
        if abs(m.opt.timestep - self.controller.dt) > 1e-12 * self.controller.dt:
            raise InputError(f"dt: the controller steps {self.controller.dt:g} s but the model "
                             f"{m.opt.timestep:g} s")
        plain = (int(m.actuator_gaintype[a.id]) == int(mujoco.mjtGain.mjGAIN_FIXED)
                 and float(m.actuator_gainprm[a.id, 0]) == 1.0
                 and int(m.actuator_biastype[a.id]) == int(mujoco.mjtBias.mjBIAS_NONE)
                 and int(m.actuator_dyntype[a.id]) == int(mujoco.mjtDyn.mjDYN_NONE)
                 and float(m.actuator_gear[a.id, 0]) == 1.0)
        if not plain:
            raise InputError(f"actuator {self.actuator!r}: must be a plain torque motor (gain 1, no bias, "
                             "gear 1) for the DC-motor controller; build the motor with control = \"torque\"")
        if m.actuator_ctrllimited[a.id]:
            lo, hi = m.actuator_ctrlrange[a.id]
            if self.controller.motor.stall_torque > min(-lo, hi):
                warnings.warn(f"actuator {self.actuator!r}: ctrlrange [{lo}, {hi}] clips the motor torque")
        arm = float(m.dof_armature[j.dofadr[0]]) / self.torque_scale
        if self.back_emf == "implicit":
            want = self.controller.motor.back_emf_damping
            have = float(m.dof_damping[j.dofadr[0]]) / self.torque_scale
            if abs(have - want) > 1e-6 * want:
                raise InputError(f"joint {self.joint!r}: damping {have:g} N m s/rad must equal the motor's "
                                 f"back-EMF damping {want:g} for back_emf='implicit'")
        if arm < 0.99 * self.controller.motor.reflected_inertia:
            warnings.warn(f"joint {self.joint!r}: armature {arm:g} kg m^2 is below the rotor's reflected "
                          f"inertia {self.controller.motor.reflected_inertia:g}")
        self._ids = (int(j.qposadr[0]), int(j.dofadr[0]), int(a.id))

    def __call__(self, m, d):
        if self._ids is None:
            self._resolve(m)
        qa, va, aid = self._ids
        t = float(d.time)
        if self._t_last is not None and t == self._t_last:
            d.ctrl[aid] = self._torque * self.torque_scale  # called again without a step (final sample)
            if self._pending is not None:
                self._settle(float(d.qvel[va]))
            return
        theta, omega = float(d.qpos[qa]), float(d.qvel[va])
        ref = float(self.reference(t))
        if self.back_emf == "implicit":
            self._implicit(d, aid, t, ref, theta, omega)
            return
        v, i, tau = self.controller.step(ref, theta, omega)
        d.ctrl[aid] = tau * self.torque_scale
        self._torque, self._t_last = tau, t
        self._record(t, ref, theta, omega, v, i, tau)

    def _record(self, t, ref, theta, omega, v, i, tau) -> None:
        lg, p = self.log, self.controller.last
        for k, val in (("t", t), ("theta_ref", ref), ("theta", theta), ("omega", omega), ("voltage", v),
                       ("current", i), ("torque", tau), ("electrical", p.electrical), ("copper", p.copper),
                       ("mechanical", p.mechanical)):
            lg[k].append(val)

    def _implicit(self, d, aid, t, ref, theta, omega):
        # Quasi-static armature (L -> 0): shaft torque N kt (V - N ke w) / R - N^2 b w. The term in w sits
        # on the joint as damping, which MuJoCo's implicit integrators treat implicitly at w_(k+1);
        # the drive N kt V / R is the control. The step's current and powers follow once w_(k+1) is
        # known (next call), so electrical = copper + mechanical + friction holds exactly per step.
        if self._pending is not None:
            self._settle(omega)
        c = self.controller
        v = c.compensate(ref, theta)
        drive = c.drive_torque(v)
        d.ctrl[aid] = drive * self.torque_scale
        self._torque, self._t_last = drive, t
        self._pending = (t, ref, theta, v, omega)

    def _settle(self, omega_next: float) -> None:
        t, ref, theta, v, omega = self._pending
        self._pending = None
        w = self.speed_weight
        om = omega_next if w == 1.0 else w * omega_next + (1.0 - w) * omega
        i, tau = self.controller.settle_quasi_static(v, om)
        self._record(t, ref, theta, om, v, i, tau)

    # ---- the native path (prb_swim.engine.native runs this hook's implicit mode in compiled code)
    def native_parameters(self, m) -> dict | None:
        """The compensator and motor constants (SI; ``C``/``B``/``A`` the discrete compensator) and the
        joint/actuator ids, validated against ``m`` as the first call would; None unless implicit."""
        if self.back_emf != "implicit":
            return None
        if self._ids is None:
            self._resolve(m)
        c = self.controller
        qa, va, aid = self._ids
        return dict(D=c._D, vmax=c._vmax, ktau=c._ktau, keps=c._keps, r=c._r,
                    bf=c._bf, dt=c.dt, torque_scale=self.torque_scale, anti_windup=float(c.anti_windup),
                    observer_aw=float(c._observer_aw), speed_weight=float(self.speed_weight), C=list(c._C), B=list(c._B), A=[list(row) for row in c._A],
                    qadr=qa, dofadr=va, actuator=aid)

    _POWERS = ("electrical", "copper", "conversion", "friction", "mechanical")

    def native_state(self) -> dict:
        """The hook's and controller's running state (see :meth:`native_restore`)."""
        c = self.controller
        pend = self._pending if self._pending is not None else (0.0, 0.0, 0.0, 0.0, 0.0)
        out = dict(has_t_last=float(self._t_last is not None), t_last=self._t_last or 0.0, torque=self._torque,
                   pending=float(self._pending is not None), p_t=pend[0], p_ref=pend[1], p_theta=pend[2],
                   p_v=pend[3], p_omega=pend[4], current=c.current, steps=float(c.steps), x=list(c._x))
        out.update({"en_" + k: c.energy[k] for k in self._POWERS})
        out.update({"last_" + k: getattr(c.last, k) for k in self._POWERS})
        return out

    def native_restore(self, state: dict, log: dict) -> None:
        """Take back the running state after a native run (``state`` as :meth:`native_state`) and
        append its per-step ``log`` (column -> (S,) array) to this hook's log."""
        c = self.controller
        self._t_last = float(state["t_last"]) if state["has_t_last"] else None
        self._torque = float(state["torque"])
        pend = tuple(float(state[k]) for k in ("p_t", "p_ref", "p_theta", "p_v", "p_omega"))
        self._pending = pend if state["pending"] else None
        c.current, c.steps, c._x = float(state["current"]), int(state["steps"]), [float(v) for v in state["x"]]
        for k in self._POWERS:
            c.energy[k] = float(state["en_" + k])
            if c.steps > 0:
                setattr(c.last, k, float(state["last_" + k]))
        if c.steps > 0:
            c.last.magnetic, c.last.load = 0.0, math.nan
        for k, col in log.items():
            self.log[k].frombytes(np.ascontiguousarray(col, np.float64).tobytes())   # a copy, not a list

    def arrays(self) -> dict:
        """The per-step log as (S,) arrays: t [s], theta_ref/theta [rad], omega [rad/s], voltage [V],
        current [A] (step mean), torque [N m], electrical/copper/mechanical [W] (step means)."""
        return {k: np.array(v, float) for k, v in self.log.items()}   # copies (the log may grow)


def mujoco_external(controller: MotorController, reference, *, joint: str = "motor",
                    actuator: str = "motor", torque_scale: float = 1.0,
                    back_emf: str = "explicit") -> MotorHook:
    """An ``external(model, data)`` callable for :func:`prb_swim.engine.simulate.simulate` that runs
    ``controller`` once per MuJoCo step.

    ``reference(t)`` gives theta_ref [rad] at time t [s] (e.g. ``lambda t: A * sin(2 pi f t)``). The
    hook reads the hinge ``joint``'s angle and speed, steps the controller, and writes the torque to
    ``data.ctrl`` of ``actuator``, which must be a plain torque motor (``set_to_motor``, gear 1).
    The joint should carry the rotor inertia as armature (:attr:`DCMotor.reflected_inertia`). The
    hook keeps a per-step log (``.arrays()``) for the electrical power of the performance indices.

    ``torque_scale`` converts the SI torque [N m] to the model's torque unit (a model built in mm and
    mg has 1e12 units per N m; its armature and damping are then in the same unit); the log stays SI.

    ``back_emf="implicit"``: the armature is quasi-static (L -> 0, valid when L/R is far below the
    step) and its back-EMF damping N^2 (kt ke / R + b) sits on the joint as MuJoCo damping (set the
    joint's damping to :attr:`DCMotor.back_emf_damping`), which the implicit integrators treat
    implicitly. Needed when that damping is stiff for the step (R J / kt^2 below dt: a light rotor),
    where the explicit back-EMF is unstable or off by O(dt). In this mode the log's ``omega`` is the
    speed at the end of each step (the one MuJoCo advanced the angle with) and every step's
    electrical = copper + mechanical + friction exactly.
    Implicit with a :class:`prb_swim.engine.native.Sinusoid` reference, ``simulate`` runs it natively.
    """
    if not callable(reference):
        raise InputError("reference: must be a callable t -> theta_ref [rad]")
    return MotorHook(controller, reference, joint, actuator, torque_scale, back_emf)


# --------------------------------------------------------------------------------------------------
def default_design(kind: str = "lead", *, bandwidth_hz: float = 500.0, phase_margin_deg: float = 60.0,
                   tail: TailLoad | None = None, motor: DCMotor | None = None):
    """The default motor, the rigid cylindrical tail of 002 and the compensator designed for them:
    returns (motor, tail, compensator).

    The recommended targets (500 Hz, 60 deg) sit above 002's minimum (45 deg, bandwidth covering
    90 Hz) because a 45 deg loop with a 200 Hz bandwidth peaks by about 2 dB: it follows a 90 Hz
    reference with a 24 % amplitude excess and a 40 deg lag. At 500 Hz / 60 deg the 90 Hz excess is
    under 8 % and the lag about 12 deg, for the same peak voltage (set by the plant inverse)."""
    motor = DCMotor() if motor is None else motor
    tail = rigid_tail_load() if tail is None else tail
    comp = design_compensator(motor, tail.inertia, tail.damping, bandwidth_hz=bandwidth_hz,
                              phase_margin_deg=phase_margin_deg, kind=kind)
    return motor, tail, comp


def report_lines(comp: Compensator) -> list[str]:
    """Human-readable lines of a design: margins, bandwidth, tracking."""
    mg = comp.margins
    out = [f"{comp.kind}: PM {mg.phase_margin_deg:.2f} deg at {mg.crossover_hz:.2f} Hz, "
           f"GM {mg.gain_margin_db:.2f} dB at {mg.phase_crossover_hz:.1f} Hz, "
           f"closed-loop -3 dB bandwidth {mg.bandwidth_hz:.2f} Hz, peak {mg.peak_db:.2f} dB"]
    pr = comp.params
    out.append("  C(s) num " + " ".join(f"{v:.6g}" for v in comp.num) + " | den "
               + " ".join(f"{v:.6g}" for v in comp.den)
               + f"  (zero {pr['zero']:.4g}, pole {pr['pole']:.4g} rad/s, lead {pr['lead_phase_deg']:.1f} deg)")
    if comp.kind == "pid":
        out.append(f"  kp {pr['kp']:.6g} V/rad, ki {pr['ki']:.6g} V/(rad s), kd {pr['kd']:.6g} V s/rad, "
                   f"tf {pr['tf']:.4g} s")
    for f, (r, lag) in comp.tracking.items():
        out.append(f"  {f:5.1f} Hz: amplitude ratio {r:.4f}, phase lag {lag:.2f} deg")
    return out

