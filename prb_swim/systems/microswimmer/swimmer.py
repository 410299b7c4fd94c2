"""The one-point-actuated microswimmer of 002: an ellipsoidal head, a DC motor with a compensator, and a
passive EcoFlex 00-30 tail of 11 rigid elements and 10 viscoelastic joints in silicone oil.

A swimmer spec (TOML, ``models/microswimmer.toml``; every table and key optional, defaults below) is
turned into a rod spec for the engine (:func:`rod_spec`), simulated twice per design point (head
clamped: thrust; head on a slide along x: speed and power; :func:`run_point`), and reduced to 002's
performance indices averaged over whole cycles in the steady regime (:func:`indices`):

- ``vx`` [m/s]: forward (head-first, -x) speed of the head on the slide;
- ``fx`` [N]: thrust, the cycle-mean force the tail pushes the clamped head forward with;
- ``efficiency`` [-]: mean mechanical power the motor shaft delivers into the flagellum over the
  mean electrical power ``V i`` (slide run);
- ``cot_m`` [J/m]: mean electrical power over the distance travelled per unit time (``P_el / vx``;
  002 prints the unit as W/m); ``inf`` when the swimmer does not move forward.

Our reading of 002 (every figure the paper lacks is marked *assumed*):

- **Tail mass.** 002 gives 0.202 g with lengths of 4.3 / 6.6 / 5.5 mm and a uniform joint stiffness
  ``k = E I / l`` in [1e-9, 1e-8] N m. These three figures are inconsistent in grams: 0.202 g in a
  4.3 mm EcoFlex cylinder needs a radius of 3.75 mm (a stub 7.5 mm wide and 4.3 mm long, not a
  flagellum) whose E I / l is ~1e-2 N m, a million times the stated range, and which no Stokes drag
  at 90 Hz bends by more than 0.1 deg. In **milligrams** they agree: 0.202 mg gives a 0.118 mm
  radius and ``E I / L`` (eq. 2 with l the tail length) = 4.5e-9 N m (cylinder), 2.0e-9 (conical),
  2.4e-9 (conical with sphere), 1.2e-9 (flat): the paper's range. We therefore take
  ``tail.mass = 2.02e-7`` kg (the key is there to test the other reading). The joint stiffness that
  beam theory gives this tail is ten times that (see Stiffness).
- **Geometries** (equal mass): cylindrical (4.3 mm) and flat (4.3 mm, rectangular section of aspect
  width/thickness = 4, *assumed*); conical (6.6 mm, a linear taper to a tip diameter of 0.1 x the base,
  *assumed*: a sharp tip has no section); conical with a spherical tip mass (5.5 mm): the same base and
  tip diameters as the conical tail, shortened to 5.5 mm; the mass that saves (1/6 of the total) is the
  EcoFlex sphere centred at the tip (our reading of "the length has been adjusted ... to accommodate the
  same amount of mass").
- **Stiffness.** The reference ``k_ref = E I_mean / l`` with ``l`` the joint spacing L/joints (beam
  theory for our joint rule: the chain is a beam of bending stiffness B = E I at any joint count; rule
  ``"element"``, the default). This breaks 002's stated k range [1e-9, 1e-8] N m (l.135) by its own
  factor of 10: 002's eq. 2 takes l as the whole flagellum length (l.89, l.211), which at its 10 joints
  is a tail ten times softer than the EcoFlex beam. ``tail.stiffness_rule = "paper"`` is that reading:
  002's k = E I / L at 10 joints, held as the fixed bending stiffness B = E I / 10 (so k = E I joints /
  (10 L) at other joint counts). The five segments (breaks at 24.44/40.08/58.50/76.74 % of L) are mapped
  onto the 10 joints by the joint's position (:func:`segment_of_joints`: two joints per segment).
  Distributions over the five segments, each starting from ``k_ref`` at the base as 002 says group 1
  does: uniform; ascending/descending linear to ``contrast`` x / 1/``contrast`` x (contrast 10,
  *assumed*); ascending/descending logarithmic (geometric) over the same range; exponential
  ``k_i = k_(i-1) exp(-a (l_i + 0.2))`` with ``l_i`` the segment's length as a fraction of L (*our
  reading*: in mm the a = 3 tail would span 5 decades); and ``beam``, the as-cast tail's own beam
  theory (uniform for the prismatic tails, r^4 for the cones): 002 counts 144 = 4 x 4 x 9 simulations
  but names eight distributions; ``beam`` is our ninth. Joint damping ``1e-6 sqrt(4 k m)`` with k in
  N m/rad and m the element mass M/11 in kg, evaluated in SI as printed (the rule is not
  dimensionally consistent).
- **Drag.** ``drag = "rft"`` (the default): resistive-force theory (Lighthill/Gray-Hancock slender body
  coefficients per unit length), which converges with the joint count. ``"stokes"``: 002's eq. 3 read
  literally, ``6 pi mu R v`` per element acting perpendicular to the element (its dampers are placed
  perpendicular to each segment), none along it: its drag per unit length grows with the joint count
  (the speed of the default tail at 90 Hz goes 6.1 / 7.5 / 9.9 mm/s at 10 / 20 / 40 joints).
  ``"sphere"``: 6 pi mu R isotropic (a control: it cannot propel). Head: a sphere of the head's volume
  (6 pi mu r, 8 pi mu r^3).
- **Head** (*assumed*: Fig. 3's dimensions are not in our text): a prolate ellipsoid 1.0 mm x 0.5 mm
  of EcoFlex. **Motor**: :class:`prb_swim.engine.dcmotor.DCMotor` (assumed figures, documented there), lead
  compensator designed for the motor with the rigid tail as load (60 deg / 500 Hz targets;
  ``compensator.bandwidth_hz = 90`` is 002 l.85's "30 to 90 Hz" read literally: 0.71 of the stroke at 90 Hz).
  **Drive**: ``theta_ref = A sin(2 pi f t)``, A = 30 deg (*assumed*).

Units: the tail's link inertias (~1e-16 kg m^2) are below MuJoCo's smallest admissible inertia
(mjMINVAL = 1e-15), so the MuJoCo model is built in **millimetres and milligrams** (seconds unchanged):
1 length unit = 1e-3 m, 1 mass unit = 1e-6 kg, so 1 force unit = 1e-9 N, 1 torque unit = 1e-12 N m.
Every input and output of this module is SI; the scaling stays inside :func:`rod_spec` and
:func:`run_point` (all the engine's laws are dimensionally homogeneous).
"""
from __future__ import annotations

import bisect
import copy
import dataclasses
import functools
import json
import math
import os
import threading
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged, SpecError
from prb_swim.core.io import REPO_DIR
from prb_swim.engine import dcmotor, native
from prb_swim.engine.build import RodModel, build
from prb_swim.engine.hydro import FluidForces
from prb_swim.engine.metrics import cycle_mean
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import Table, apply_overrides, overrides_for, read_toml

__all__ = [
    "GEOMETRIES", "DISTRIBUTIONS", "SEGMENT_BREAKS", "METRICS", "SwimmerSpec", "load_swimmer",
    "parse_swimmer", "tail_geometry", "segment_of_joints", "segment_factors", "joint_stiffness",
    "rod_spec", "Run", "run_point", "indices", "evaluate", "evaluate_runs", "on_cycle_grid", "EXTRAPOLATED",
    "evaluate_point", "build_model",
    "is_swimmer_spec", "STUDY", "STUDY_STOKES", "STUDY_BW90", "UL", "UM", "UF", "UT",
]

GEOMETRIES = ("cylindrical", "conical", "conical_with_sphere", "flat")
DISTRIBUTIONS = ("uniform", "ascending linear", "descending linear", "ascending logarithmic",
                 "descending logarithmic", "exponential a=1", "exponential a=2", "exponential a=3", "beam")
#: 002's stiffness-segment breaks as fractions of the tail length (five segments).
SEGMENT_BREAKS = (0.2444, 0.4008, 0.5850, 0.7674)
#: 002's tail lengths [m].
LENGTHS = {"cylindrical": 4.3e-3, "flat": 4.3e-3, "conical": 6.6e-3, "conical_with_sphere": 5.5e-3}
DRAG_LAWS = ("stokes", "rft", "sphere")
STIFFNESS_RULES = ("element", "paper")
#: 002's joint count (Sec. 3.1 note 3: 11 rigid elements, 10 joints): the rule "paper" holds k = E I / L there
PAPER_JOINTS = 10
#: model units of the MuJoCo model (see module doc): metres and kilograms per unit
UL, UM = 1e-3, 1e-6
UF = UM * UL            # force unit [N] (seconds unchanged)
UT = UM * UL * UL       # torque / energy unit [N m]
#: The swimmer's motor: :class:`prb_swim.engine.dcmotor.DCMotor`'s assumed 6 mm coreless figures with the rotor
#: inertia and friction scaled to the 0.2 mg tail (*assumed*): the 6 mm rotor (1e-9 kg m^2) is a thousand
#: times the tail's inertia and would turn 99.9 % of the electrical power into copper losses spent
#: swinging itself, which would make efficiency and CoT measure the rotor, not the tail.
MOTOR_DEFAULTS = {"rotor_inertia": 1e-12, "viscous_friction": 5e-12}
#: The compensator's design targets (above 002's minimum of 45 deg and a bandwidth covering 90 Hz;
#: see :func:`prb_swim.engine.dcmotor.default_design`).
COMPENSATOR_DEFAULTS = {"kind": "lead", "bandwidth_hz": 500.0, "phase_margin_deg": 60.0}
#: The shipped 144-point design study (4 geometries x 4 frequencies x 9 distributions) under the
#: defaults, the same under 002's literal per-element Stokes drag, and with a 90 Hz compensator.
STUDY = os.path.join(REPO_DIR, "models", "microswimmer_study.toml")
STUDY_STOKES = os.path.join(REPO_DIR, "models", "microswimmer_study_stokes.toml")
STUDY_BW90 = os.path.join(REPO_DIR, "models", "microswimmer_study_bw90.toml")
#: The indices :func:`evaluate_point` (and :func:`indices` with both runs) returns, in its order (SI):
#: fx [N], p_elec_clamped [W], vx [m/s], vx_drift [-], p_elec / p_mech / p_copper [W], efficiency [-],
#: cot_m [J/m], tracking_ratio [-], tip_amplitude [m].
METRICS = ("fx", "p_elec_clamped", "vx", "vx_drift", "p_elec", "p_mech", "p_copper", "efficiency", "cot_m",
           "tracking_ratio", "tip_amplitude")


@dataclass(frozen=True)
class SwimmerSpec:
    """A validated swimmer spec (SI). See the module doc and README for each key's meaning."""

    name: str = "microswimmer"
    geometry: str = "cylindrical"
    distribution: str = "uniform"
    frequency: float = 50.0                  # [Hz]
    amplitude_deg: float = 30.0
    drag: str = "rft"
    contrast: float = 10.0
    stiffness_rule: str = "element"
    stiffness_scale: float = 1.0             # multiplies every joint stiffness (a design knob)
    tail_mass: float = 2.02e-7               # [kg]
    youngs_modulus: float = 1.25e5           # [Pa]
    density: float = 1065.02                 # [kg/m^3]
    joints: int = 10
    flat_aspect: float = 4.0                 # width / thickness of the flat tail
    taper: float = 0.1                       # tip / base diameter of the conical tails
    length: float | None = None              # [m] overrides 002's length for the geometry
    head_length: float = 1.0e-3              # [m]
    head_diameter: float = 0.5e-3            # [m]
    head_density: float = 1065.02            # [kg/m^3]
    viscosity: float = 0.0964                # [Pa s]
    fluid_density: float = 864.0             # [kg/m^3]
    added_mass: bool = True
    implicit_drag: bool = True               # [fluid] implicit: the engine's implicit linear-drag step
                                             # (engine.implicit), stable at any step (the explicit path
                                             # needs dt < 1.7e-5 s for the conical tail); off: explicit
    implicit_scheme: str = "midpoint"        # [fluid] implicit_scheme: second order (engine.implicit)
    cycles: int = 10                         # simulated drive cycles
    settle_cycles: int = 4                   # of which the first are the transient
    timestep: float | None = None            # [s] the step; None: 1 / (frequency steps_per_cycle)
    steps_per_cycle: int = 200               # steps a drive cycle when timestep is not given
    extrapolate: bool = False                # Richardson: indices 2 I(dt) - I(2 dt) (evaluate)
    samples_per_cycle: int = 50
    motor: dict = field(default_factory=lambda: dict(MOTOR_DEFAULTS))  # DCMotor fields (SI)
    compensator: dict = field(default_factory=lambda: dict(COMPENSATOR_DEFAULTS))  # design targets

    @property
    def tail_length(self) -> float:
        return self.length if self.length is not None else LENGTHS[self.geometry]


def parse_swimmer(data: dict, *, source: str = "") -> SwimmerSpec:
    """Validate a swimmer spec given as nested dicts (as from TOML). Raises SpecError naming the key."""
    top = Table(copy.deepcopy(data), "")
    name = top.raw("name", os.path.splitext(os.path.basename(source))[0] if source else "microswimmer")
    if not isinstance(name, str) or not name:
        raise SpecError("name", "must be a non-empty string")
    d = SwimmerSpec()
    sw = top.table("swimmer")
    tail = top.table("tail")
    head = top.table("head")
    fl = top.table("fluid")
    sim = top.table("simulation")
    kw = dict(
        name=name,
        geometry=sw.choice("geometry", GEOMETRIES, d.geometry),
        distribution=sw.choice("distribution", DISTRIBUTIONS, d.distribution),
        frequency=sw.number("frequency", d.frequency, positive=True),
        amplitude_deg=sw.number("amplitude_deg", d.amplitude_deg, positive=True),
        drag=sw.choice("drag", DRAG_LAWS, d.drag),
        contrast=sw.number("contrast", d.contrast, positive=True),
        stiffness_rule=tail.choice("stiffness_rule", STIFFNESS_RULES, d.stiffness_rule),
        stiffness_scale=tail.number("stiffness_scale", d.stiffness_scale, positive=True),
        tail_mass=tail.number("mass", d.tail_mass, positive=True),
        youngs_modulus=tail.number("youngs_modulus", d.youngs_modulus, positive=True),
        density=tail.number("density", d.density, positive=True),
        joints=tail.integer("joints", d.joints, minimum=2),
        flat_aspect=tail.number("flat_aspect", d.flat_aspect, positive=True),
        taper=tail.number("taper", d.taper, positive=True),
        length=tail.number("length", None, positive=True),
        head_length=head.number("length", d.head_length, positive=True),
        head_diameter=head.number("diameter", d.head_diameter, positive=True),
        head_density=head.number("density", d.head_density, positive=True),
        viscosity=fl.number("viscosity", d.viscosity, positive=True),
        fluid_density=fl.number("density", d.fluid_density, nonnegative=True),
        added_mass=fl.boolean("added_mass", d.added_mass),
        implicit_drag=fl.boolean("implicit", d.implicit_drag),
        implicit_scheme=fl.choice("implicit_scheme", ("midpoint", "euler"), d.implicit_scheme),
        cycles=sim.integer("cycles", d.cycles, minimum=2),
        settle_cycles=sim.integer("settle_cycles", d.settle_cycles, minimum=0),
        timestep=sim.number("timestep", None, positive=True),
        steps_per_cycle=sim.integer("steps_per_cycle", d.steps_per_cycle, minimum=8),
        extrapolate=sim.boolean("extrapolate", d.extrapolate),
        samples_per_cycle=sim.integer("samples_per_cycle", d.samples_per_cycle, minimum=8),
    )
    if kw["taper"] > 1:
        raise SpecError("tail.taper", f"must be at most 1 (tip / base diameter), got {kw['taper']}")
    if kw["amplitude_deg"] >= 90:
        raise SpecError("swimmer.amplitude_deg", "must be below 90 deg")
    if kw["settle_cycles"] >= kw["cycles"]:
        raise SpecError("simulation.settle_cycles", f"must be below simulation.cycles ({kw['cycles']})")
    if kw["timestep"] is None:
        kw["timestep"] = 1.0 / (kw["frequency"] * kw["steps_per_cycle"])
    motor_fields = {f_.name for f_ in dcmotor.DCMotor.__dataclass_fields__.values()}
    mt = top.table("motor")
    mot = dict(MOTOR_DEFAULTS)
    for k in list(mt.data):
        if k not in motor_fields:
            raise SpecError(mt.key(k), f"unknown key (DCMotor fields: {', '.join(sorted(motor_fields))})")
        mot[k] = mt.number(k)
    ct = top.table("compensator")
    cd = COMPENSATOR_DEFAULTS
    comp = dict(kind=ct.choice("kind", ("lead", "pid"), cd["kind"]),
                bandwidth_hz=ct.number("bandwidth_hz", cd["bandwidth_hz"], positive=True),
                phase_margin_deg=ct.number("phase_margin_deg", cd["phase_margin_deg"], positive=True))
    for t in (sw, tail, head, fl, sim, mt, ct):
        t.finish()
    top.finish()
    if comp["phase_margin_deg"] < 45:
        raise SpecError("compensator.phase_margin_deg", "002 asks for at least 45 deg")
    try:
        dcmotor.DCMotor(**mot)
    except InputError as exc:
        raise SpecError("motor", str(exc)) from None
    return SwimmerSpec(**kw, motor=mot, compensator=comp)


def load_swimmer(path_or_data=None, overrides=()) -> SwimmerSpec:
    """A swimmer spec from a TOML path, a dict or None (the defaults), with ``KEY=VALUE`` overrides
    (strings) or a {dotted key: value} dict applied."""
    if isinstance(overrides, dict):
        overrides = overrides_for(overrides)
    if path_or_data is None:
        data, source = {}, ""
    elif isinstance(path_or_data, dict):
        data, source = path_or_data, ""
    else:
        source = os.fspath(path_or_data)
        data = _read_base(source)
    return parse_swimmer(apply_overrides(data, overrides), source=source)   # (overrides copy data)


#: parsed swimmer TOML files ((path, mtime, size) -> dict): a sweep reads its base once, not per point
_TOML: dict = {}


def _read_base(path: str) -> dict:
    """``read_toml(path)``, parsed once per version of the file (the dict is only read: copied before use)."""
    try:
        st = os.stat(path)
    except OSError:
        return read_toml(path)                  # its error names the file
    key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    data = _TOML.get(key)
    return data if data is not None else _remember(_TOML, key, read_toml(path), 8)


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TailGeometry:
    """The tail of one geometry (SI): ``length`` [m]; ``section`` the engine's section table;
    ``base_radius``/``tip_radius`` [m] (circles) or ``width``/``thickness`` [m] (flat); ``sphere_diameter``
    [m] and ``sphere_mass`` [kg] (0 without a tip sphere); ``mass`` [kg] the whole tail (sphere included);
    ``mean_I`` [m^4] the mean second moment about the bending axis."""

    geometry: str
    length: float
    section: dict
    mass: float
    mean_I: float
    base_radius: float = 0.0
    tip_radius: float = 0.0
    width: float = 0.0
    thickness: float = 0.0
    sphere_diameter: float = 0.0
    sphere_mass: float = 0.0


def tail_geometry(sw: SwimmerSpec) -> TailGeometry:
    """Dimensions of ``sw``'s tail at equal mass (see the module doc for the reading)."""
    M, rho, L = sw.tail_mass, sw.density, sw.tail_length
    g = sw.geometry
    if g == "cylindrical":
        r = math.sqrt(M / (rho * math.pi * L))
        return TailGeometry(g, L, {"shape": "circle", "diameter": 2 * r}, M, math.pi * r ** 4 / 4,
                            base_radius=r, tip_radius=r)
    if g == "flat":
        area = M / (rho * L)
        t = math.sqrt(area / sw.flat_aspect)
        w = sw.flat_aspect * t
        return TailGeometry(g, L, {"shape": "rectangle", "width": w, "thickness": t}, M, w * t ** 3 / 12,
                            width=w, thickness=t)
    q = sw.taper
    shape = (1 + q + q * q) / 3                        # frustum volume / (pi R0^2 L)
    mean_r4 = (1 - q ** 5) / (5 * (1 - q)) if q < 1 else 1.0  # mean of r^4 / R0^4 along a linear taper
    if g == "conical":
        r0 = math.sqrt(M / (rho * math.pi * L * shape))
        return TailGeometry(g, L, {"shape": "circle", "base_diameter": 2 * r0, "tip_diameter": 2 * q * r0}, M,
                            math.pi * r0 ** 4 / 4 * mean_r4, base_radius=r0, tip_radius=q * r0)
    # conical_with_sphere: the conical tail's end diameters, shortened; the saved mass is the sphere
    Lc = sw.length if sw.length is not None else LENGTHS["conical"]
    r0 = math.sqrt(M / (rho * math.pi * Lc * shape))
    m_cone = rho * math.pi * r0 * r0 * L * shape
    m_sphere = M - m_cone
    if m_sphere <= 0:
        raise SpecError("tail.length", "the cone alone already carries the whole tail mass")
    dia = (6 * m_sphere / (math.pi * rho)) ** (1 / 3)
    return TailGeometry(g, L, {"shape": "circle", "base_diameter": 2 * r0, "tip_diameter": 2 * q * r0}, M,
                        math.pi * r0 ** 4 / 4 * mean_r4, base_radius=r0, tip_radius=q * r0,
                        sphere_diameter=dia, sphere_mass=m_sphere)


def joint_positions(n: int) -> np.ndarray:
    """(n,) joint positions as fractions of the tail length: the engine's rule puts one joint at the
    centre of each of n equal elements, so n joints give n + 1 rigid elements (the half-element stub
    on the motor and the half-element tip included)."""
    return (np.arange(n) + 0.5) / n


def segment_of_joints(n: int = 10, breaks=SEGMENT_BREAKS) -> np.ndarray:
    """(n,) int: the stiffness segment (0-4 base to tip) of each joint, by the joint's position."""
    return np.array([bisect.bisect_right(list(breaks), u) for u in joint_positions(n)], int)


def segment_lengths(breaks=SEGMENT_BREAKS) -> np.ndarray:
    """(5,) segment lengths as fractions of the tail length."""
    edges = np.concatenate([[0.0], breaks, [1.0]])
    return np.diff(edges)


def segment_factors(distribution: str, contrast: float = 10.0) -> np.ndarray | None:
    """(5,) stiffness of each segment relative to ``k_ref`` (base segment = 1), or None for ``beam``."""
    s = np.arange(5) / 4.0
    c = float(contrast)
    if distribution == "uniform":
        return np.ones(5)
    if distribution == "descending linear":
        return 1 - (1 - 1 / c) * s
    if distribution == "ascending linear":
        return 1 + (c - 1) * s
    if distribution == "descending logarithmic":
        return c ** (-s)
    if distribution == "ascending logarithmic":
        return c ** s
    if distribution.startswith("exponential a="):
        a = float(distribution.split("=", 1)[1])
        lam = segment_lengths()
        f = np.ones(5)
        for i in range(1, 5):
            f[i] = f[i - 1] * math.exp(-a * (lam[i] + 0.2))
        return f
    if distribution == "beam":
        return None
    raise SpecError("swimmer.distribution", f"must be one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")


def bending_scale(sw: SwimmerSpec) -> float:
    """The tail's bending stiffness over the EcoFlex beam's E I [-]: 1 under rule "element" (beam
    theory), 1 / :data:`PAPER_JOINTS` under rule "paper" (002's joint k = E I / L at its 10 joints,
    held as the continuum stiffness B = k L / 10 = E I / 10, so the chain converges with the joints)."""
    return 1.0 if sw.stiffness_rule == "element" else 1.0 / PAPER_JOINTS


def reference_stiffness(sw: SwimmerSpec, tg: TailGeometry | None = None) -> float:
    """k_ref [N m/rad] = B / (L / joints), B = E I_mean x :func:`bending_scale`: rule "element" gives
    E I / l with l the joint spacing; rule "paper" gives 002's E I / L at 10 joints (scaled with the
    joint count so that the bending stiffness B stays fixed)."""
    tg = tg or tail_geometry(sw)
    return sw.youngs_modulus * tg.mean_I * bending_scale(sw) * sw.joints / tg.length


def bending_stiffness(sw: SwimmerSpec, tg: TailGeometry | None = None) -> float:
    """B [N m^2] of the reference (base) segment: k_ref times the joint spacing L / joints."""
    tg = tg or tail_geometry(sw)
    return reference_stiffness(sw, tg) * tg.length / sw.joints


def joint_stiffness(sw: SwimmerSpec, tg: TailGeometry | None = None) -> np.ndarray:
    """(joints,) bending stiffness of every joint [N m/rad], base first."""
    tg = tg or tail_geometry(sw)
    f = segment_factors(sw.distribution, sw.contrast)
    n = sw.joints
    if f is None:
        # the as-cast tail: beam theory of its own section, k = 1 / integral(ds / E I) over each element
        k = np.empty(n)
        xs, ws = np.polynomial.legendre.leggauss(8)
        for j in range(n):
            a, b = j / n, (j + 1) / n
            uu = 0.5 * (b - a) * xs + 0.5 * (a + b)
            I = _second_moment(tg, uu)
            k[j] = 1.0 / np.sum(0.5 * (b - a) * ws / (sw.youngs_modulus * I)) / tg.length
        return k * bending_scale(sw) * sw.stiffness_scale
    return reference_stiffness(sw, tg) * f[segment_of_joints(n)] * sw.stiffness_scale


def _second_moment(tg: TailGeometry, u) -> np.ndarray:
    u = np.asarray(u, float)
    if tg.geometry == "flat":
        return np.full_like(u, tg.width * tg.thickness ** 3 / 12)
    r = tg.base_radius + (tg.tip_radius - tg.base_radius) * u
    return math.pi * r ** 4 / 4


def element_mass(sw: SwimmerSpec) -> float:
    """[kg] the mass of one of the n + 1 rigid elements, M / (n + 1), in 002's damping rule."""
    return sw.tail_mass / (sw.joints + 1)


def joint_damping(sw: SwimmerSpec, k: np.ndarray) -> np.ndarray:
    """(joints,) 002's joint damping 1e-6 sqrt(4 k m) [N m s/rad], evaluated in SI as printed."""
    return 1e-6 * np.sqrt(4 * np.asarray(k, float) * element_mass(sw))


# --------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _design(motor_items: tuple, comp_items: tuple, tail_mass: float, length: float, viscosity: float):
    motor = dcmotor.DCMotor(**dict(motor_items))
    comp = dict(comp_items)
    tail = dcmotor.rigid_tail_load(mass=tail_mass, length=length, viscosity=viscosity)
    return dcmotor.default_design(comp["kind"], bandwidth_hz=comp["bandwidth_hz"],
                                  phase_margin_deg=comp["phase_margin_deg"], tail=tail, motor=motor)


def design(sw: SwimmerSpec):
    """(motor, tail load, compensator) for ``sw`` (cached: the design is deterministic)."""
    comp = {**COMPENSATOR_DEFAULTS, **sw.compensator}
    return _design(tuple(sorted(sw.motor.items())), tuple(sorted(comp.items())), sw.tail_mass,
                   sw.tail_length, sw.viscosity)


def _springs(sw: SwimmerSpec, tg: TailGeometry) -> tuple:
    """(joint stiffness, joint damping) of ``sw``, both (joints,) SI."""
    k = joint_stiffness(sw, tg)
    return k, joint_damping(sw, k)


def rod_spec(sw: SwimmerSpec, mount: str = "slider") -> dict:
    """The engine's rod spec (a dict, in model units mm / mg / s) of ``sw`` with the head ``"clamped"``
    (thrust) or on a ``"slider"`` along x (speed)."""
    if mount not in ("slider", "clamped"):
        raise ValueError("mount must be 'slider' or 'clamped'")
    tg = tail_geometry(sw)
    key = _spec_key(sw, "timestep", "samples_per_cycle")
    k, c = _SPRINGS.get(key) or _remember(_SPRINGS, key, _springs(sw, tg), 4)   # one per point, both mounts
    motor, _tail, _comp = design(sw)
    sec = {key: (v / UL if isinstance(v, float) else v) for key, v in tg.section.items()}
    preset = {"stokes": "element", "rft": "rft", "sphere": "sphere"}[sw.drag]
    spec = {
        "name": f"{sw.name}_{sw.geometry}",
        "rod": {
            "length": tg.length / UL, "links": sw.joints, "section": sec,
            "material": {"youngs_modulus": sw.youngs_modulus / (UM / UL),   # Pa -> mg / (mm s^2)
                         "density": sw.density / (UM / UL ** 3), "poisson_ratio": 0.49},
            "bending": "planar", "bending_axis": "y",
            "stiffness": [float(v / UT) for v in k], "joint_damping": [float(v / UT) for v in c],
        },
        "head": {"shape": "ellipsoid", "length": sw.head_length / UL, "diameter": sw.head_diameter / UL,
                 "density": sw.head_density / (UM / UL ** 3)},
        "mount": {"type": mount, "axis": [1.0, 0.0, 0.0]} if mount == "slider" else {"type": "clamped"},
        "motor": {"control": "torque", "armature": motor.reflected_inertia / UT,
                  "damping": motor.back_emf_damping / UT},       # the quasi-static armature's back-EMF
        "environment": {"gravity": [0.0, 0.0, 0.0],
                        "fluid": {"model": "stokes", "preset": preset,
                                  "viscosity": sw.viscosity / (UM / UL),          # Pa s -> mg / (mm s)
                                  "density": sw.fluid_density / (UM / UL ** 3),
                                  "added_mass": sw.added_mass, "implicit": sw.implicit_drag,
                                  "implicit_scheme": sw.implicit_scheme}},
        "simulation": {"timestep": sw.timestep, "integrator": "implicitfast",
                       "duration": sw.cycles / sw.frequency,
                       "sample_rate": sw.samples_per_cycle * sw.frequency},
    }
    if tg.sphere_mass > 0:
        spec["tip"] = {"diameter": tg.sphere_diameter / UL, "mass": tg.sphere_mass / UM}
    return spec


# --------------------------------------------------------------------------------------------------
@dataclass
class Run:
    """One simulation of a swimmer (SI): the engine's trajectory (model units inside) plus the motor log."""

    mount: str
    traj: object
    log: dict
    window: tuple            # (t0, t1) [s] the whole cycles averaged over
    fluid_x: np.ndarray | None = None   # (T,) x force of the fluid on the tail [model units] (clamped runs)


def _spec_key(sw: SwimmerSpec, *drop: str) -> tuple:
    """A hashable key of ``sw``'s fields (its dicts as sorted items), leaving out those named in ``drop``."""
    return tuple((f.name, tuple(sorted(v.items())) if isinstance(v, dict) else v)
                 for f in dataclasses.fields(sw) if f.name not in drop for v in (getattr(sw, f.name),))


def _remember(cache: dict, key, value, size: int):
    """``cache[key] = value``, dropping the oldest entries beyond ``size``; returns ``value`` (thread-safe:
    the batched executor runs points on threads)."""
    with _CACHE_LOCK:
        cache[key] = value
        while len(cache) > size:
            del cache[next(iter(cache))]
    return value


_CACHE_LOCK = threading.Lock()


#: built models: of the design points seen ((spec key, mount) -> RodModel), and of each tail shape
#: (a rod spec without its joint springs and duration -> RodModel), so that a sweep worker builds each
#: shape once and only re-sets the springs of the next distribution (:func:`_springs_built`)
_MODELS: dict = {}
_SHAPES: dict = {}
_SPRINGS: dict = {}     # (spec key) -> (joint stiffness, joint damping) [SI]


def _with_springs(base, spec: dict):
    """(spec, geometry) of ``base`` (a RodModel) with the rod spec ``spec``'s joint springs and
    duration, or (None, None) where the shortcut does not hold (build then validates ``spec``)."""
    bs = base.spec
    seg = bs.segments[0]
    rod, sim = spec["rod"], spec["simulation"]
    if (len(bs.segments) != 1 or seg.bending != "planar" or seg.bending_axis != "y" or seg.torsion
            or seg.torsion_damping is not None or seg.stiffness is None or seg.stiffness_distribution is not None
            or not isinstance(rod.get("stiffness"), list) or not isinstance(rod.get("joint_damping"), list)):
        return None, None
    k = tuple(float(v) for v in rod["stiffness"])
    c = tuple(float(v) for v in rod["joint_damping"])
    duration = float(sim["duration"])
    if (len(k) != len(seg.stiffness) or len(c) != len(seg.joint_damping) or not all(0 < v < math.inf for v in k)
            or not all(0 <= v < math.inf for v in c) or not 0 < duration < math.inf):
        return None, None
    rs = dataclasses.replace(bs, segments=type(bs.segments)([dataclasses.replace(seg, stiffness=k, joint_damping=c)]),
                             simulation=dataclasses.replace(bs.simulation, duration=duration), raw=spec)
    k_bend = np.array(base.geometry.k_bend)
    k_bend[:, 0] = np.array(k)
    k_bend[:, 1] = np.array(k)
    return rs, dataclasses.replace(base.geometry, k_bend=k_bend, damping=np.array(c, float),
                                   twist_damping=np.array(c, float))


def _springs_built(spec: dict):
    """``build(spec)`` (``spec`` a rod spec dict), from the model of the same shape built before with
    other rod joint springs or another duration, where there is one: the shape's spec and geometry with
    the new per-joint stiffness and damping (what :func:`~prb_swim.engine.spec.load_spec` and
    :func:`~prb_swim.engine.geometry.discretise` make of them: a one-segment planar rod whose
    stiffness overrides beam theory joint by joint), its MjSpec copied with the rod joints' springs
    set as :func:`~prb_swim.engine.build.build` sets them, and its compiled model copied with the same
    values in the joints' rows (the compiler derives nothing else from them): ~0.8 ms instead of
    ~8 ms, and the RodModel ``build`` gives, bit for bit (tests/test_startup.py compares the spec, the
    geometry and every model array with a fresh build)."""
    rod = spec["rod"]
    shape = json.dumps({**spec, "rod": {k: v for k, v in rod.items() if k not in ("stiffness", "joint_damping")},
                        "simulation": {k: v for k, v in spec["simulation"].items() if k != "duration"}},
                       sort_keys=True)
    base = _SHAPES.get(shape)
    if base is None:
        return _remember(_SHAPES, shape, build(spec), 8)
    rs, geo = _with_springs(base, spec)
    if rs is None:
        return build(spec)
    with _CACHE_LOCK:                                    # the shape's model is shared by threads
        ms = base.mjspec.copy()
        m = copy.deepcopy(base.model)
    for i, name in enumerate(base.joint_names):          # build's hinge_i: k_bend[i, 0], damping[i]
        j = ms.joint(name)
        for attr, value in (("stiffness", geo.k_bend[i, 0]), ("damping", geo.damping[i])):
            cur = getattr(j, attr)
            if np.ndim(cur):
                vec = np.zeros_like(np.asarray(cur, float))
                vec[0] = value
                value = vec
            setattr(j, attr, value if np.ndim(value) else float(value))
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        dof = int(m.jnt_dofadr[jid])
        k, c = np.atleast_1d(j.stiffness), np.atleast_1d(j.damping)
        m.jnt_stiffness[jid], m.dof_damping[dof] = k[0], c[0]
        if k.size > 1:
            m.jnt_stiffnesspoly[jid], m.dof_dampingpoly[dof] = k[1:], c[1:]
    return RodModel(**{**base.__dict__, "spec": rs, "geometry": geo, "model": m, "mjspec": ms})


def _model(sw: SwimmerSpec, mount: str):
    """The built model of ``sw`` on ``mount``, shared by runs that differ only in the step and the
    sample rate (the ``dt`` and ``2 dt`` runs of the extrapolation): :func:`simulate` retimes it."""
    key = (_spec_key(sw, "timestep", "samples_per_cycle"), mount)
    rm = _MODELS.get(key)
    if rm is None:
        spec = rod_spec(sw, mount)
        sim = spec["simulation"]
        sim.pop("timestep")
        sim.pop("sample_rate")
        rm = _remember(_MODELS, key, _springs_built(spec), 4)
    return rm


def run_point(sw: SwimmerSpec, mount: str = "slider") -> Run:
    """Simulate ``sw`` with the head clamped or on the slide; the DC motor and compensator track
    ``A sin(2 pi f t)`` at the motor hinge. Raises SimulationDiverged naming the time and a hint."""
    rm = _model(sw, mount)
    motor, _tail, comp = design(sw)
    try:
        ctl = dcmotor.MotorController(motor, comp, sw.timestep)
    except InputError as exc:
        raise SpecError("simulation.timestep", str(exc)) from None
    A, w = math.radians(sw.amplitude_deg), 2 * math.pi * sw.frequency
    hook = dcmotor.mujoco_external(ctl, native.Sinusoid(A, w), torque_scale=1.0 / UT, back_emf="implicit")
    traj = simulate(rm, external=hook, timestep=sw.timestep, sample_rate=sw.samples_per_cycle * sw.frequency)
    log = hook.arrays()
    t0 = sw.settle_cycles / sw.frequency
    t1 = sw.cycles / sw.frequency
    # the thrust's source: the kernel's x force on the tail, recorded in the run at each sample
    # (= tail_fluid_force_x(rm, traj) to rounding, without re-evaluating the sampled states)
    fluid_x = traj.fluid_force[:, 0].copy() if mount == "clamped" else None
    return Run(mount=mount, traj=traj, log=log, window=(t0, t1), fluid_x=fluid_x)


def tail_fluid_force_x(rm, traj) -> np.ndarray:
    """(T,) [model force units] the x force the fluid exerts on the whole tail at every sample,
    evaluated from the sampled state with the same compiled law as the run.

    Thrust is taken from this rather than from the base-force sensor: the tail's momentum is
    periodic, so over whole cycles the mean force the tail exerts on the head equals the mean fluid
    force on the tail, and this estimate carries no integrator bias. (MuJoCo's force sensor, fed by
    the implicitly integrated motor damping, is biased by O(dt): 14.2 / 8.5 / 5.6 uN at dt = 10 / 5 /
    2.5 us for a flat tail whose fluid-force thrust is 2.8 uN at all three.)"""
    m = rm.model
    ff = FluidForces(rm)
    d = mujoco.MjData(m)
    tail = np.array([rm.body_id(n) for n in rm.body_names])
    out = np.empty(len(traj.t))
    q = np.zeros(m.nv)
    for k in range(len(traj.t)):
        d.qpos[:] = traj.qpos[k]
        d.qvel[:] = traj.qvel[k]
        mujoco.mj_forward(m, d)
        q[:] = 0.0
        ff.apply(d, q)
        out[k] = ff.wrench[tail, 3].sum()
    return out


def _window_mean(t: np.ndarray, x: np.ndarray, t0: float, t1: float, dt: float) -> float:
    """Mean of a per-step series x (each value held over [t_k, t_k + dt)) over the steps starting in
    [t0, t1) (whole cycles to within one step when 1/f is not a multiple of dt)."""
    sel = (t >= t0 - 1e-12 * dt) & (t < t1 - 1e-12 * dt)
    if not np.any(sel):
        raise InputError("window: no samples in the averaging window")
    return float(np.mean(x[sel]))


def shaft_power(log: dict) -> np.ndarray:
    """(S,) [W] the power the motor shaft puts into the MuJoCo model at each step: the shaft torque
    times the speed at the end of the step (the hook's implicit back-EMF log records both at
    omega_(k+1), the speed MuJoCo's semi-implicit update advances the angle with, so this is the
    exact work of the step). With the speed at the start of the step the record would be biased by
    -J (d omega)^2 / (2 dt) per step, as large as a light tail's power at 90 Hz."""
    return log["torque"] * log["omega"]


def indices(sw: SwimmerSpec, clamped: Run | None, slide: Run | None) -> dict:
    """002's performance indices (SI) from the clamped run (thrust) and the slide run (speed, power),
    averaged over the whole cycles after ``settle_cycles``; also the powers, the motor's tracking and
    the steady-state check ``vx_drift`` (relative change of vx between the window's halves)."""
    out = {}
    f = sw.frequency
    if clamped is not None:
        tr = clamped.traj
        t0, t1 = clamped.window
        fx_model = cycle_mean(tr.t, -clamped.fluid_x, f, start=t0)
        out["fx"] = float(fx_model) * UF
        lg = clamped.log
        out["p_elec_clamped"] = _window_mean(lg["t"], lg["electrical"], t0, t1, sw.timestep)
    if slide is not None:
        tr = slide.traj
        t0, t1 = slide.window
        x = -tr.head_pos[:, 0] * UL                          # forward = head first = -x
        n_cyc = int(round((t1 - t0) * f))
        out["vx"] = float((np.interp(t1, tr.t, x) - np.interp(t0, tr.t, x)) / (t1 - t0))
        half = t0 + (n_cyc // 2) / f
        if n_cyc >= 2:
            v1 = (np.interp(half, tr.t, x) - np.interp(t0, tr.t, x)) / (half - t0)
            v2 = (np.interp(t1, tr.t, x) - np.interp(half, tr.t, x)) / (t1 - half)
            out["vx_drift"] = float(abs(v2 - v1) / max(abs(out["vx"]), 1e-300))
        lg = slide.log
        dt = sw.timestep
        p_el = _window_mean(lg["t"], lg["electrical"], t0, t1, dt)
        p_mech = _window_mean(lg["t"], shaft_power(lg), t0, t1, dt)
        p_cu = _window_mean(lg["t"], lg["copper"], t0, t1, dt)
        out.update(p_elec=p_el, p_mech=p_mech, p_copper=p_cu)
        _ratios(out)
        sel = (lg["t"] >= t0) & (lg["t"] < t1)
        th, ref = lg["theta"][sel], lg["theta_ref"][sel]
        out["tracking_ratio"] = float(np.ptp(th) / np.ptp(ref)) if np.ptp(ref) > 0 else math.nan
        tip = tr.tip_pos * UL
        tsel = tr.t >= t0
        out["tip_amplitude"] = float(0.5 * np.ptp(tip[tsel, 2]))
    for k, v in out.items():
        if isinstance(v, float) and math.isnan(v):
            raise SimulationDiverged(t1, f"index {k} is NaN", "try a smaller simulation.timestep")
    return out


#: indices Richardson extrapolation acts on: the quantities each run measures. The ratios
#: (efficiency = p_mech / p_elec, cot_m = p_elec / vx) are formed from the extrapolated ones: a ratio
#: of two quantities with first-order errors is not first order itself (extrapolated directly, cot_m
#: was off by up to 4.5 % where vx and p_elec were within 0.6 %; issue 18's step study).
EXTRAPOLATED = ("vx", "fx", "p_elec", "p_mech", "p_copper", "p_elec_clamped", "tracking_ratio", "tip_amplitude")


def on_cycle_grid(sw: SwimmerSpec) -> SwimmerSpec:
    """``sw`` with its step set to a whole number of steps per drive cycle and its samples to a whole
    number of steps apart, both even so that the ``2 dt`` run of the extrapolation keeps the grid.

    The step is the nearest ``1 / (f n)`` to ``timestep`` with n a multiple of twice the steps per
    sample (``~ n / samples_per_cycle``); the samples per cycle become ``n / (steps per sample)``.
    On that grid the averaging window's ends are steps and samples, so no index interpolates between
    samples across the head's within-cycle oscillation (off the grid, vx moved by up to 3 % between
    steps of 1.25 and 2.5 us, a sampling artefact, not the dynamics)."""
    f = sw.frequency
    n = max(2, round(1.0 / (f * sw.timestep)))
    k = max(1, round(n / sw.samples_per_cycle))
    n = max(2 * k, 2 * k * round(n / (2 * k)))
    return dataclasses.replace(sw, timestep=1.0 / (f * n), samples_per_cycle=n // k)


def _coarse(sw: SwimmerSpec) -> SwimmerSpec:
    """The ``2 dt`` run of a spec on the grid of :func:`on_cycle_grid` (same grid, steps doubled)."""
    n = round(1.0 / (sw.frequency * sw.timestep))
    k = n // sw.samples_per_cycle
    spc = sw.samples_per_cycle if k % 2 == 0 else sw.samples_per_cycle // 2
    return dataclasses.replace(sw, timestep=2 * sw.timestep, samples_per_cycle=spc)


def _ratios(out: dict) -> None:
    """Set ``efficiency`` = p_mech / p_elec (0 without electrical power) and ``cot_m`` = p_elec / vx
    [J/m] (inf when the swimmer does not move forward) in ``out`` from its powers and speed."""
    out["efficiency"] = out["p_mech"] / out["p_elec"] if out["p_elec"] > 0 else 0.0
    out["cot_m"] = out["p_elec"] / out["vx"] if out["vx"] > 0 else math.inf


def evaluate(sw: SwimmerSpec, runs=("clamped", "slider")) -> dict:
    """Run the design point ``sw`` (both rigs by default) and return its indices.

    With ``sw.extrapolate`` (``[simulation] extrapolate``) the measured indices
    (:data:`EXTRAPOLATED`) are Richardson-extrapolated from runs at ``timestep`` and twice it,
    ``2 I(dt) - I(2 dt)``: the step's first-order error (the implicit step's,
    :mod:`prb_swim.engine.implicit`, and the compensator's sampling) cancels, for 1.5x the cost of
    the ``dt`` run. ``efficiency`` and ``cot_m`` are then formed from the extrapolated powers and
    speed; ``vx_drift`` and non-finite indices are the ``dt`` run's. The step is first moved onto
    the drive cycle's grid (:func:`on_cycle_grid`)."""
    return evaluate_runs(sw, runs)[0]


def evaluate_runs(sw: SwimmerSpec, runs=("clamped", "slider")):
    """:func:`evaluate`, returning also the ``dt`` runs and the spec on the cycle grid:
    (indices, clamped :class:`Run` or None, slide :class:`Run` or None, spec)."""
    sw = on_cycle_grid(sw)
    clamped, slide = _runs(sw, runs)
    fine = indices(sw, clamped, slide)
    if not sw.extrapolate:
        return fine, clamped, slide, sw
    coarse_sw = _coarse(sw)
    coarse = indices(coarse_sw, *_runs(coarse_sw, runs))
    out = dict(fine)
    for k in EXTRAPOLATED:
        if k in fine and math.isfinite(fine[k]) and math.isfinite(coarse.get(k, math.nan)):
            out[k] = 2 * fine[k] - coarse[k]
    if "p_elec" in out:
        _ratios(out)
    return out, clamped, slide, sw


def _runs(sw: SwimmerSpec, runs):
    """(clamped Run or None, slide Run or None) of ``sw`` for the mounts named in ``runs``."""
    return (run_point(sw, "clamped") if "clamped" in runs else None,
            run_point(sw, "slider") if "slider" in runs else None)


def evaluate_point(base: str, values: dict) -> dict:
    """The sweep evaluator (``system = "microswimmer"``): the swimmer spec ``base`` with the dotted
    ``values`` applied; returns the indices (SI)."""
    sw = load_swimmer(base, values)
    return evaluate(sw)


def is_swimmer_spec(path) -> bool:
    """True if the TOML file at ``path`` is a swimmer spec (it has a ``[swimmer]`` table and no ``[rod]``)."""
    try:
        data = read_toml(os.fspath(path))
    except SpecError:
        return False
    return isinstance(data, dict) and "swimmer" in data and "rod" not in data


def build_model(path_or_spec=None, overrides=(), mount: str = "slider"):
    """The engine's :class:`~prb_swim.engine.build.RodModel` of a swimmer spec (model units: mm, mg, s)."""
    sw = path_or_spec if isinstance(path_or_spec, SwimmerSpec) else load_swimmer(path_or_spec, overrides)
    return build(rod_spec(sw, mount))

