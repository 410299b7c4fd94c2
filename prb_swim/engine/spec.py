"""Model specs: TOML -> validated, immutable dataclasses.

A spec describes one body (a rod of one or more segments, an optional rigid head, how it is mounted
and driven) and its environment. Every key is documented in README.md; all values are SI.
Validation happens here, before MuJoCo is touched, and every error names the offending key.
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.records import load_record
from prb_swim.engine import limits
from prb_swim.engine import materials as _materials
from prb_swim.engine.materials import Material
# the override and TOML helpers live in overrides.py; spec re-exports them (callers import them from here)
from prb_swim.engine.overrides import (apply_overrides, overrides_for, parse_value, read_toml,  # noqa: F401
                                      toml_literal)

MOUNT_TYPES = ("clamped", "hinge", "slider", "gantry", "arm", "free", "hull")
FLUID_MODELS = ("none", "drag", "stokes", "mujoco")
HEAD_SHAPES = ("ellipsoid", "cylinder", "box", "sphere")
#: Where a rod's joints sit (docs/specs.md, "Joint rule"): one at each element's centre (ours, 1/N^2), or
#: 003's chain: equal links with a joint between neighbours, the first link rigid with the holder.
JOINT_PLACEMENTS = ("element_centres", "link_ends")
INTEGRATORS = {"euler": "mjINT_EULER", "rk4": "mjINT_RK4", "implicit": "mjINT_IMPLICIT",
               "implicitfast": "mjINT_IMPLICITFAST"}


class Table:
    """A TOML table being read: remembers which keys were consumed so unknown ones are errors."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise SpecError(path, f"must be a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = None) -> Any:
        self.used.add(name)
        return self.data.get(name, default)

    def number(self, name: str, default: float | None = None, *, positive: bool = False,
               nonnegative: bool = False, required: bool = False) -> float | None:
        self.used.add(name)
        if name not in self.data:
            if required:
                raise SpecError(self.key(name), "is required")
            return default
        return number(self.data[name], self.key(name), positive=positive, nonnegative=nonnegative)

    def integer(self, name: str, default: int | None = None, *, minimum: int | None = None,
                required: bool = False) -> int | None:
        self.used.add(name)
        if name not in self.data:
            if required:
                raise SpecError(self.key(name), "is required")
            return default
        v = self.data[name]
        if isinstance(v, bool) or not isinstance(v, int):
            raise SpecError(self.key(name), f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise SpecError(self.key(name), f"must be at least {minimum}, got {v}")
        return limits.check_integer(self.key(name), v)

    def boolean(self, name: str, default: bool) -> bool:
        self.used.add(name)
        v = self.data.get(name, default)
        if not isinstance(v, bool):
            raise SpecError(self.key(name), f"must be true or false, got {v!r}")
        return v

    def choice(self, name: str, options, default: str | None = None) -> str:
        self.used.add(name)
        v = self.data.get(name, default)
        if v is None:
            raise SpecError(self.key(name), f"is required (one of {', '.join(options)})")
        if not isinstance(v, str) or v not in options:
            raise SpecError(self.key(name), f"must be one of {', '.join(options)}, got {v!r}")
        return v

    def vector(self, name: str, n: int, default=None, *, positive: bool = False) -> tuple | None:
        self.used.add(name)
        if name not in self.data:
            return None if default is None else tuple(float(x) for x in default)
        v = self.data[name]
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise SpecError(self.key(name), f"must be a list of {n} numbers, got {v!r}")
        return tuple(number(x, self.key(name), positive=positive) for x in v)

    def table(self, name: str, default: dict | None = None) -> "Table":
        self.used.add(name)
        return Table(self.data.get(name, {} if default is None else default), self.key(name))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise SpecError(self.key(unknown[0]), "unknown key")


def number(v: Any, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(key, f"must be a number, got {v!r}")
    try:
        v = float(v)
    except OverflowError:                       # an integer beyond any float
        raise SpecError(key, f"an integer of {v.bit_length()} bits is out of range (SI units)") from None
    if not math.isfinite(v):
        raise SpecError(key, f"must be finite, got {v!r}")
    if positive and v <= 0.0:
        raise SpecError(key, f"must be positive, got {v:g}")
    if nonnegative and v < 0.0:
        raise SpecError(key, f"must be non-negative, got {v:g}")
    limits.check_size(key, v)
    if not positive and 0.0 < abs(v) < limits.MIN_MAGNITUDE:
        # Below every physical scale here: zero (a fitter's value that converged onto a bound of 0, such
        # as a friction of 2e-31 N m, must not be refused). A key that must be positive is refused.
        return 0.0
    return limits.check_magnitude(key, v)


# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Section:
    """A cross-section along a segment.

    ``shape`` is "circle" (diameters at the segment's base and tip; equal for a constant section) or
    "rectangle" (``width`` along the local y axis, ``thickness`` along z). Lengths in m.
    """

    shape: str
    base_diameter: float = 0.0
    tip_diameter: float = 0.0
    width: float = 0.0
    thickness: float = 0.0

    def diameter(self, u):
        """Diameter [m] at fraction ``u`` (array, 0 = segment base, 1 = tip) of a circle."""
        return self.base_diameter + (self.tip_diameter - self.base_diameter) * np.asarray(u, float)

    def area(self, u):
        """Cross-section area [m^2] at fraction ``u``."""
        if self.shape == "circle":
            return math.pi * self.diameter(u) ** 2 / 4.0
        return np.full_like(np.asarray(u, float), self.width * self.thickness)

    def second_moments(self, u):
        """(I_y, I_z, J) [m^4] at ``u``: bending about local y and z, and the torsion constant.

        Circle: I = pi d^4 / 64, J = 2 I. Rectangle (b = width along y, t = thickness along z):
        I_y = b t^3 / 12, I_z = t b^3 / 12, and Saint-Venant's J = a c^3 (1/3 - 0.21 (c/a)(1 - c^4/(12 a^4)))
        with a the longer and c the shorter side (Roark, Table 10.7).
        """
        u = np.asarray(u, float)
        if self.shape == "circle":
            i = math.pi * self.diameter(u) ** 4 / 64.0
            return i, i, 2.0 * i
        b, t = self.width, self.thickness
        a, c = max(b, t), min(b, t)
        j = a * c ** 3 * (1.0 / 3.0 - 0.21 * (c / a) * (1.0 - c ** 4 / (12.0 * a ** 4)))
        ones = np.ones_like(u)
        return b * t ** 3 / 12.0 * ones, t * b ** 3 / 12.0 * ones, j * ones

    def half_widths(self, u):
        """(h_y, h_z) [m]: half the extent the section presents to flow along local y and z.

        A circle presents its radius both ways. A rectangle presents half its thickness to flow along
        y (edge-on) and half its width to flow along z (broadside).
        """
        u = np.asarray(u, float)
        if self.shape == "circle":
            r = self.diameter(u) / 2.0
            return r, r
        ones = np.ones_like(u)
        return self.thickness / 2.0 * ones, self.width / 2.0 * ones


@dataclass(frozen=True)
class Segment:
    """One segment of a rod (see README, "[rod]").

    Attributes:
        name: segment name ("" for a one-segment rod).
        length: [m]. links: number of rigid links it is split into.
        section, material: see :class:`Section`, :class:`Material`.
        bending: "planar" (one hinge per joint about ``bending_axis``) or "spatial" (hinges about y and z).
        bending_axis: "y" or "z" (planar only).
        torsion: add a twist hinge about the local x axis at each joint.
        joint_damping: [N m s / rad], one value or one per joint.
        torsion_damping: [N m s / rad], for the twist hinges (defaults to ``joint_damping``).
        rest_curvature: (kappa_y, kappa_z) [1/m], the stress-free curvature about local y and z.
        stiffness: per-joint bending stiffness override [N m / rad], or None for beam theory.
        torsion_stiffness: per-joint twist stiffness override [N m / rad], or None.
        stiffness_distribution: a named distribution table (see README), or None.
        sections: 0 (every joint free) or S: S equal runs of joints sharing their angles, each bending
            and twisting at one constant strain (000/001's PCS model; see build.section_equalities).
    """

    name: str
    length: float
    links: int
    section: Section
    material: Material
    bending: str = "planar"
    bending_axis: str = "y"
    torsion: bool = False
    joint_damping: tuple = (0.0,)
    torsion_damping: tuple | None = None
    rest_curvature: tuple = (0.0, 0.0)
    stiffness: tuple | None = None
    torsion_stiffness: tuple | None = None
    stiffness_distribution: dict | None = None
    sections: int = 0


@dataclass(frozen=True)
class Head:
    """A rigid head (canister) between the mount and the rod, centred at -length/2 on the rod axis.

    Attributes:
        shape: "ellipsoid" | "cylinder" | "box" | "sphere" (axis along x).
        length, diameter: [m] along x and across (box: ``width`` along y, ``height`` along z).
        mass: [kg]. com: centre of mass offset from the geometric centre [m], head frame.
        inertia: diagonal inertia about the com [kg m^2], or None for a uniform solid of ``mass``.
        cd: drag coefficients (x, y, z) on the frontal areas; cr: rotational drag coefficient.
        rotational_drag: the speed that scales the rotational drag: "angular" (|w| w) or "linear"
            (|v| w, 001 eq. 22 and the authors' SoRoSim code: the whole twist times |v|).
        shaft: (length, diameter, cd lateral, ct axial) of the motor shaft between canister and hook,
            or None; disk: (diameter, thickness, cd) of the disk there, or None (001 Fig. 3c; fluid
            elements only, at the canister face: see :func:`prb_swim.engine.hydro.elements`).
    """

    shape: str
    length: float
    diameter: float
    width: float
    height: float
    mass: float
    com: tuple = (0.0, 0.0, 0.0)
    inertia: tuple | None = None
    cd: tuple = (1.0, 1.0, 1.0)
    cr: float = 0.0
    rotational_drag: str = "angular"
    shaft: tuple | None = None
    disk: tuple | None = None

    @property
    def semi_axes(self) -> tuple:
        """(a, b, c) [m]: half extents along x, y, z."""
        if self.shape == "box":
            return self.length / 2, self.width / 2, self.height / 2
        return self.length / 2, self.diameter / 2, self.diameter / 2

    @property
    def volume(self) -> float:
        """Displaced volume [m^3]."""
        a, b, c = self.semi_axes
        if self.shape in ("ellipsoid", "sphere"):
            return 4.0 / 3.0 * math.pi * a * b * c
        if self.shape == "cylinder":
            return math.pi * b * c * 2 * a
        return 8 * a * b * c

    @property
    def frontal_areas(self) -> tuple:
        """(A_x, A_y, A_z) [m^2]: projected areas normal to x, y, z."""
        a, b, c = self.semi_axes
        if self.shape == "box":
            return 4 * b * c, 4 * a * c, 4 * a * b
        if self.shape == "cylinder":
            return math.pi * b * c, 4 * a * c, 4 * a * b
        return math.pi * b * c, math.pi * a * c, math.pi * a * b


@dataclass(frozen=True)
class Motor:
    """The driven joint between head and rod (see README, "[motor]").

    control "position": a servo tracking ``offset + amplitude sin(2 pi f t + phase)`` with gain ``kp``
    [N m/rad], damping ``kv`` [N m s/rad] and torque limit [N m]. control "velocity": a wheel motor
    tracking ``speed`` [rad/s] with gain ``kv``. control "torque": a plain torque motor (ctrl = torque
    [N m]) driven from outside, e.g. by :class:`prb_swim.engine.dcmotor.MotorController` through
    ``simulate(..., external=dcmotor.mujoco_external(...))`` or ``simulate(..., control=f)``.
    """

    control: str
    axis: tuple
    kp: float
    kv: float
    torque_limit: float
    amplitude: float
    frequency: float
    offset: float
    phase: float
    speed: float
    armature: float
    damping: float

    def target(self, t):
        """Reference angle [rad] (position) or speed [rad/s] (velocity) at times ``t`` [s]."""
        t = np.asarray(t, float)
        if self.control == "velocity":
            return np.full_like(t, self.speed)
        if self.control == "torque":
            return np.zeros_like(t)
        return self.offset + self.amplitude * np.sin(2 * math.pi * self.frequency * t + self.phase)


@dataclass(frozen=True)
class Mount:
    """How the head meets the world. ``pos`` is the rod base [m]; ``euler_deg`` its orientation."""

    type: str
    pos: tuple = (0.0, 0.0, 0.0)
    euler_deg: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (1.0, 0.0, 0.0)
    damping: float = 0.0
    frictionloss: float = 0.0
    radius: float = 0.0
    inertia: float = 0.0
    mass: float = 1e-6


@dataclass(frozen=True)
class Fluid:
    """The fluid and the force path that models it (see README, "fluid")."""

    model: str = "none"
    density: float = 0.0
    viscosity: float = 0.0
    cd: float = 1.1
    cl: float = 0.0
    ct: float = 0.0
    added_mass: bool = False
    added_mass_coefficient: float | None = None
    added_mass_axial: bool = True
    shape: str = "inertia"
    preset: str = "rft"
    cn_linear: float = 0.0
    ct_linear: float = 0.0
    quadrature_points: int = 2
    implicit: bool = True            # stokes: the linear drag stepped implicitly (engine.implicit)
    implicit_scheme: str = "euler"   # its scheme: "euler" (L-stable, first order) or "midpoint" (second)

    @property
    def has_callback(self) -> bool:
        return self.model in ("drag", "stokes")


@dataclass(frozen=True)
class Simulation:
    timestep: float = 1e-4
    integrator: str = "implicitfast"
    duration: float = 1.0
    sample_rate: float = 1000.0
    initial_joint_angles: tuple | None = None
    initial_curvature: float | None = None


@dataclass(frozen=True)
class LengthConstraint:
    """A rigid, massless element pinned at the rod's base and tip (``site_base`` to ``site_tip``).

    ``length`` [m] (shorter than the rod, so it buckles: the bistable spine of 003);
    ``time_constant`` [s] of MuJoCo's constraint (0: twice the timestep, the stiffest stable).
    ``anchor``: "base" (default) pins the bar's root end at ``site_base``, free to turn there (a
    distance constraint between the two sites); "holder" makes the bar rigid with the body holding the
    rod (head, carriage or world), along its x axis: the tip is pinned to the point ``length`` along
    it (site ``constraint_anchor``, a connect equality), so turning the motor bends the rod against it.
    """

    length: float
    time_constant: float = 0.0
    anchor: str = "base"


@dataclass(frozen=True)
class TipMass:
    """A solid sphere welded to the rod's last link, centred at the tip (002's conical tail with a
    spherical tip mass). ``diameter`` [m], ``mass`` [kg]; volume and inertia are the sphere's."""

    diameter: float
    mass: float

    @property
    def radius(self) -> float:
        return self.diameter / 2

    @property
    def volume(self) -> float:
        return math.pi * self.diameter ** 3 / 6


@dataclass(frozen=True)
class Spec:
    """A validated model spec. ``raw`` is the (override-applied) TOML data it came from."""

    name: str
    segments: tuple
    head: Head | None
    mount: Mount
    motor: Motor | None
    gravity: tuple
    fluid: Fluid
    simulation: Simulation
    raw: dict = field(repr=False, compare=False, default_factory=dict)
    source: str = ""
    length_constraint: "LengthConstraint | None" = None
    tip: "TipMass | None" = None
    joint_placement: str = "element_centres"

    @property
    def length(self) -> float:
        """Total rod length [m]."""
        return sum(s.length for s in self.segments)

    @property
    def n_links(self) -> int:
        return sum(s.links for s in self.segments)

    @property
    def n_joints(self) -> int:
        """Rod joint positions: one per link, or one fewer under ``joint_placement = "link_ends"``."""
        return self.n_links - (1 if self.joint_placement == "link_ends" else 0)


# --------------------------------------------------------------------------------------------------
def _parse_section(t: Table) -> Section:
    shape = t.choice("shape", ("circle", "rectangle"))
    if shape == "circle":
        if t.has("diameter"):
            if t.has("base_diameter") or t.has("tip_diameter"):
                raise SpecError(t.key("diameter"), "give either diameter or base_diameter/tip_diameter")
            d = t.number("diameter", positive=True)
            sec = Section("circle", base_diameter=d, tip_diameter=d)
        else:
            d0 = t.number("base_diameter", positive=True, required=True)
            d1 = t.number("tip_diameter", positive=True, required=True)
            sec = Section("circle", base_diameter=d0, tip_diameter=d1)
    else:
        sec = Section("rectangle", width=t.number("width", positive=True, required=True),
                      thickness=t.number("thickness", positive=True, required=True))
    t.finish()
    return sec


def _parse_material(value: Any, key: str) -> Material:
    if isinstance(value, str):
        try:
            return _materials.lookup(value)
        except KeyError as exc:
            raise SpecError(key, exc.args[0]) from None
    t = Table(value, key)
    if t.has("name"):
        base = _parse_material(t.raw("name"), t.key("name"))
        e = t.number("youngs_modulus", base.youngs_modulus, positive=True)
        rho = t.number("density", base.density, positive=True)
        nu_default = base.youngs_modulus / (2 * base.shear_modulus) - 1
    else:
        e = t.number("youngs_modulus", positive=True, required=True)
        rho = t.number("density", positive=True, required=True)
        nu_default = 0.3
    if t.has("shear_modulus") and t.has("poisson_ratio"):
        raise SpecError(t.key("shear_modulus"), "give shear_modulus or poisson_ratio, not both")
    if t.has("shear_modulus"):
        g = t.number("shear_modulus", positive=True)
    else:
        nu = t.number("poisson_ratio", nu_default)
        if not -1.0 < nu < 0.5:
            raise SpecError(t.key("poisson_ratio"), f"must lie in (-1, 0.5), got {nu:g}")
        g = e / (2 * (1 + nu))
    t.finish()
    return Material(youngs_modulus=e, shear_modulus=g, density=rho)


def _per_joint(t: Table, name: str, n: int, *, nonnegative=True, positive=False):
    v = t.raw(name)
    if v is None:
        return None
    key = t.key(name)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (number(v, key, nonnegative=nonnegative, positive=positive),) * n
    if not isinstance(v, list) or len(v) != n:
        raise SpecError(key, f"must be a number or a list of {n} numbers (one per joint)")
    return tuple(number(x, key, nonnegative=nonnegative, positive=positive) for x in v)


RECORD_PARAMETERS = {"stiffness": ("stiffness", "N m/rad"), "joint_damping": ("damping", "N m s/rad")}
RECORD_TRANSFERS = ("per_joint", "per_length")


def _record_value(ref: Any, key: str, spec_key: str, base_dir: str, link_length: float) -> float:
    """A joint stiffness/damping read from a fit record (README, "Fit records").

    ``ref`` is a path string or a table ``{fit_record = PATH, parameter = NAME, transfer = ...}``;
    the path is relative to the spec file's directory. ``transfer = "per_joint"`` (default) uses the
    record's per-joint value as it is (what 003 did: Table 1's k on the 40 mm spine links was fitted
    on 17 mm links); ``"per_length"`` keeps the bending rigidity k l (and c l) of the fitted strip,
    scaling by l_fit / l with l_fit the record's ``extra.link_length_m``.
    """
    default_param, unit = RECORD_PARAMETERS[spec_key]
    if isinstance(ref, str):
        ref = {"fit_record": ref}
    t = Table(ref, key)
    path = t.raw("fit_record")
    if not isinstance(path, str) or not path:
        raise SpecError(t.key("fit_record"), "must be the path of a fit record (JSON)")
    pname = t.raw("parameter", default_param)
    if not isinstance(pname, str):
        raise SpecError(t.key("parameter"), "must be a parameter name")
    transfer = t.choice("transfer", RECORD_TRANSFERS, "per_joint")
    t.finish()
    full = path if os.path.isabs(path) else os.path.join(base_dir, path)
    try:
        rec = load_record(full)
    except InputError as exc:
        raise SpecError(key, str(exc)) from None
    if pname not in rec.parameters:
        raise SpecError(key, f"{full}: the record has no parameter {pname!r} "
                             f"(it has {', '.join(rec.parameters)})")
    par = rec.parameters[pname]
    if par.unit != unit:
        raise SpecError(key, f"{full}: parameter {pname!r} is in {par.unit!r}, {spec_key} needs {unit!r}")
    value = par.value
    if not (math.isfinite(value) and value > 0):
        raise SpecError(key, f"{full}: parameter {pname!r} = {value!r} is not a positive number")
    if transfer == "per_length":
        lfit = rec.extra.get("link_length_m")
        if not isinstance(lfit, (int, float)) or not lfit > 0:
            raise SpecError(t.key("transfer"), f"{full}: the record gives no link_length_m for a per_length transfer")
        value = value * float(lfit) / link_length
    return float(value)


def _parse_segment(t: Table, name: str, base_dir: str = "", placement: str = "element_centres") -> Segment:
    length = t.number("length", positive=True, required=True)
    links = t.integer("links", required=True)
    if links < 1:
        raise SpecError(t.key("links"), f"must be positive, got {links}")
    joints = links
    if placement == "link_ends":   # a joint between neighbours only: one fewer than the links
        if links < 2:
            raise SpecError(t.key("links"), f'joint_placement = "link_ends" needs at least 2 links, got {links}')
        joints = links - 1
    limits.check_links(t.key("links"), links)
    # Values read from fit records (the spec's raw data keeps the references).
    from_record = {}
    if t.has("fit_record"):
        # shorthand: stiffness and joint_damping both from one record
        for other in ("stiffness", "joint_damping", "stiffness_distribution"):
            if t.has(other):
                raise SpecError(t.key("fit_record"), f"give fit_record or {other}, not both")
        ref = t.raw("fit_record")
        if not isinstance(ref, str):
            raise SpecError(t.key("fit_record"), "must be the path of a fit record (JSON)")
        for spec_key in RECORD_PARAMETERS:
            from_record[spec_key] = _record_value(ref, t.key("fit_record"), spec_key, base_dir, length / links)
    for spec_key in RECORD_PARAMETERS:
        if isinstance(t.data.get(spec_key), dict):
            from_record[spec_key] = _record_value(t.raw(spec_key), t.key(spec_key), spec_key, base_dir,
                                                  length / links)
    if not t.has("section"):
        raise SpecError(t.key("section"), "is required")
    section = _parse_section(t.table("section"))
    if not t.has("material"):
        raise SpecError(t.key("material"), "is required")
    material = _parse_material(t.raw("material"), t.key("material"))
    bending = t.choice("bending", ("planar", "spatial"), "planar")
    axis = t.choice("bending_axis", ("y", "z"), "y")
    torsion = t.boolean("torsion", False)
    if "joint_damping" in from_record:
        t.used.add("joint_damping")
        damping = (from_record["joint_damping"],) * joints
    else:
        damping = _per_joint(t, "joint_damping", joints) or (0.0,) * joints
    tdamp = _per_joint(t, "torsion_damping", joints)
    rc = t.raw("rest_curvature", 0.0)
    if isinstance(rc, (int, float)) and not isinstance(rc, bool):
        k = number(rc, t.key("rest_curvature"))
        rest = (k, 0.0) if (bending == "spatial" or axis == "y") else (0.0, k)
    else:
        rest = t.vector("rest_curvature", 2)
    if "stiffness" in from_record:
        t.used.add("stiffness")
        stiff = (from_record["stiffness"],) * joints
    else:
        stiff = _per_joint(t, "stiffness", joints, positive=True)
    tstiff = _per_joint(t, "torsion_stiffness", joints, positive=True)
    dist = None
    if t.has("stiffness_distribution"):
        if stiff is not None:
            raise SpecError(t.key("stiffness_distribution"), "give stiffness or stiffness_distribution, not both")
        dist = _parse_distribution(t.table("stiffness_distribution"))
    sections = t.integer("sections", 0, minimum=0)
    if sections and joints % sections:
        raise SpecError(t.key("sections"), f"must divide the segment's {joints} joints into equal sections, got {sections}")
    t.finish()
    return Segment(name=name, length=length, links=links, section=section, material=material,
                   bending=bending, bending_axis=axis, torsion=torsion, joint_damping=damping,
                   torsion_damping=tdamp, rest_curvature=rest, stiffness=stiff,
                   torsion_stiffness=tstiff, stiffness_distribution=dist, sections=sections)


DISTRIBUTIONS = ("scale", "uniform", "linear", "logarithmic", "exponential")


def _parse_distribution(t: Table) -> dict:
    kind = t.choice("kind", DISTRIBUTIONS)
    out = {"kind": kind}
    if kind == "scale":
        out["factor"] = t.number("factor", positive=True, required=True)
    elif kind == "uniform":
        out["value"] = t.number("value", positive=True, required=True)
    elif kind in ("linear", "logarithmic"):
        out["base"] = t.number("base", positive=True, required=True)
        out["tip"] = t.number("tip", positive=True, required=True)
    else:
        out["base"] = t.number("base", positive=True, required=True)
        out["a"] = t.number("a", required=True)
    t.finish()
    return out


def distribution_values(dist: dict, s: np.ndarray, length: float) -> np.ndarray:
    """Joint stiffness [N m/rad] of a named distribution at joint arc lengths ``s`` [m] (shape (n,)).

    ``linear``: from ``base`` to ``tip`` linearly in s/L; ``logarithmic``: geometrically (linear in
    log k); ``exponential``: k_0 = base, k_i = k_(i-1) exp(-a (u_i + 0.2)) with u_i = s_i / L, the rule
    of 002 eq. (3) with lengths as fractions of the tail; ``uniform``: one value.
    """
    u = np.asarray(s, float) / length
    kind = dist["kind"]
    if kind == "uniform":
        return np.full_like(u, dist["value"])
    if kind == "linear":
        return dist["base"] + (dist["tip"] - dist["base"]) * u
    if kind == "logarithmic":
        return np.exp(np.log(dist["base"]) + (np.log(dist["tip"]) - np.log(dist["base"])) * u)
    if kind == "exponential":
        k = np.empty_like(u)
        k[0] = dist["base"]
        for i in range(1, len(u)):
            k[i] = k[i - 1] * math.exp(-dist["a"] * (u[i] + 0.2))
        return k
    raise SpecError("stiffness_distribution.kind", f"cannot evaluate {kind!r} here")


def _parse_head(t: Table) -> Head:
    shape = t.choice("shape", HEAD_SHAPES)
    length = t.number("length", positive=True, required=shape != "sphere")
    diameter = t.number("diameter", positive=True, required=shape != "box")
    if shape == "sphere":
        length = diameter if length is None else length
        if abs(length - diameter) > 1e-12:
            raise SpecError(t.key("length"), "a sphere's length must equal its diameter")
    width = t.number("width", positive=True, required=shape == "box") or 0.0
    height = t.number("height", positive=True, required=shape == "box") or 0.0
    mass = t.number("mass", positive=True)
    density = t.number("density", positive=True)
    com = t.vector("com", 3, (0.0, 0.0, 0.0))
    inertia = t.vector("inertia", 3, positive=True)
    cd = t.raw("cd", 1.0)
    if isinstance(cd, (int, float)) and not isinstance(cd, bool):
        cd = [cd] * 3
    if not isinstance(cd, list) or len(cd) != 3:
        raise SpecError(t.key("cd"), "must be a number or a list of 3 numbers")
    cdv = tuple(number(x, t.key("cd"), nonnegative=True) for x in cd)
    cr = t.number("cr", 0.0, nonnegative=True)
    rot = t.choice("rotational_drag", ("angular", "linear"), "angular")
    shaft = disk = None
    if t.has("shaft"):
        st = t.table("shaft")
        shaft = (st.number("length", required=True, positive=True), st.number("diameter", required=True, positive=True),
                 st.number("cd", 2.5, nonnegative=True), st.number("ct", 0.01, nonnegative=True))
        st.finish()
    if t.has("disk"):
        dt = t.table("disk")
        disk = (dt.number("diameter", required=True, positive=True), dt.number("thickness", required=True, positive=True),
                dt.number("cd", 2.5, nonnegative=True))
        dt.finish()
    t.finish()
    head = Head(shape=shape, length=length, diameter=diameter or 0.0, width=width, height=height,
                mass=1.0, com=com, inertia=inertia, cd=cdv, cr=cr, rotational_drag=rot, shaft=shaft, disk=disk)
    if mass is None and density is None:
        raise SpecError(t.key("mass"), "give the head's mass or density")
    if mass is not None and density is not None:
        raise SpecError(t.key("mass"), "give mass or density, not both")
    mass = mass if mass is not None else density * head.volume
    return Head(**{**head.__dict__, "mass": mass})


def _parse_mount(t: Table) -> Mount:
    kind = t.choice("type", MOUNT_TYPES)
    m = Mount(
        type=kind,
        pos=t.vector("pos", 3, (0.0, 0.0, 0.0)),
        euler_deg=t.vector("euler_deg", 3, (0.0, 0.0, 0.0)),
        axis=t.vector("axis", 3, (1.0, 0.0, 0.0)),
        damping=t.number("damping", 0.0, nonnegative=True),
        frictionloss=t.number("frictionloss", 0.0, nonnegative=True),
        radius=t.number("radius", 0.0, nonnegative=True),
        inertia=t.number("inertia", 0.0, nonnegative=True),
        mass=t.number("mass", 1e-6, positive=True),
    )
    if kind == "arm" and m.radius <= 0:
        raise SpecError(t.key("radius"), "an arm mount needs a positive radius")
    if np.linalg.norm(m.axis) == 0:
        raise SpecError(t.key("axis"), "must not be zero")
    t.finish()
    return m


def _parse_motor(t: Table, default_axis) -> Motor:
    control = t.choice("control", ("position", "velocity", "torque"), "position")
    axis = t.vector("axis", 3, default_axis)
    if np.linalg.norm(axis) == 0:
        raise SpecError(t.key("axis"), "must not be zero")
    m = Motor(
        control=control, axis=axis,
        kp=t.number("kp", 10.0, positive=True),
        kv=t.number("kv", 0.0 if control == "position" else 10.0, nonnegative=True),
        torque_limit=t.number("torque_limit", 0.0, nonnegative=True),
        amplitude=math.radians(t.number("amplitude_deg", 0.0)),
        frequency=t.number("frequency", 0.0, nonnegative=True),
        offset=math.radians(t.number("offset_deg", 0.0)),
        phase=math.radians(t.number("phase_deg", 0.0)),
        speed=t.number("speed", 0.0),
        armature=t.number("armature", 0.0, nonnegative=True),
        damping=t.number("damping", 0.0, nonnegative=True),
    )
    if control == "velocity" and m.kv <= 0:
        raise SpecError(t.key("kv"), "a velocity motor needs a positive kv")
    t.finish()
    return m


def _parse_fluid(t: Table) -> Fluid:
    model = t.choice("model", FLUID_MODELS, "none")
    if model == "none":
        t.finish()
        return Fluid()
    f = Fluid(
        model=model,
        density=t.number("density", 1000.0, nonnegative=True),
        viscosity=t.number("viscosity", 0.0009, nonnegative=True),
        cd=t.number("cd", 1.1, nonnegative=True),
        cl=t.number("cl", 0.0),
        ct=t.number("ct", 0.0, nonnegative=True),
        added_mass=t.boolean("added_mass", model != "mujoco"),
        added_mass_coefficient=t.number("added_mass_coefficient", None, nonnegative=True),
        added_mass_axial=t.boolean("added_mass_axial", True),
        shape=t.choice("shape", ("inertia", "ellipsoid"), "inertia"),
        preset=t.choice("preset", ("rft", "sphere", "element", "custom"), "rft"),
        cn_linear=t.number("cn", 0.0, nonnegative=True),
        ct_linear=t.number("ct_linear", 0.0, nonnegative=True),
        quadrature_points=t.integer("quadrature_points", 2, minimum=1),
        implicit=t.boolean("implicit", True),
        implicit_scheme=t.choice("implicit_scheme", ("euler", "midpoint"), "euler"),
    )
    if f.quadrature_points > 8:
        raise SpecError(t.key("quadrature_points"), "must be at most 8")
    if model == "stokes" and f.preset == "custom" and f.cn_linear <= 0:
        raise SpecError(t.key("cn"), "a custom stokes law needs cn > 0 [N s/m^2]")
    if model in ("stokes",) and f.viscosity <= 0 and f.preset != "custom":
        raise SpecError(t.key("viscosity"), "the stokes law needs a positive viscosity")
    t.finish()
    return f


def open_top(data: dict, source: str, default_name: str):
    """Start validating a spec file's top level: (a deep copy of ``data``, the directory relative
    paths are read from, the top :class:`Table`, the validated ``name`` (default: the file's stem,
    else ``default_name``))."""
    data = copy.deepcopy(data)
    base_dir = os.path.dirname(os.path.abspath(source)) if source else os.getcwd()
    top = Table(data, "")
    name = top.raw("name", os.path.splitext(os.path.basename(source))[0] if source else default_name)
    if not isinstance(name, str) or not name:
        raise SpecError("name", "must be a non-empty string")
    return data, base_dir, top, name


def parse_spec(data: dict, *, source: str = "") -> Spec:
    """Validate a spec given as nested dicts (as from TOML) and return a :class:`Spec`.

    Fit-record paths in the spec are relative to ``source``'s directory (the working directory
    when there is no source file).

    Raises:
        SpecError: naming the first bad key.
    """
    data, base_dir, top, name = open_top(data, source, "prb")
    if not top.has("rod"):
        raise SpecError("rod", "is required")
    rod = top.table("rod")
    placement = rod.choice("joint_placement", JOINT_PLACEMENTS, "element_centres")
    if rod.has("segments"):
        segs_raw = rod.raw("segments")
        rod.finish()
        if not isinstance(segs_raw, list) or not segs_raw:
            raise SpecError("rod.segments", "must be a non-empty list of tables")
        if placement != "element_centres":
            raise SpecError("rod.joint_placement", f'"{placement}" needs a one-segment rod (no [[rod.segments]])')
        segments = []
        for i, s in enumerate(segs_raw):
            st = Table(s, f"rod.segments.{i}")
            sname = st.raw("name", f"seg{i}")
            segments.append(_parse_segment(st, str(sname), base_dir))
    else:
        segments = [_parse_segment(rod, "", base_dir, placement)]
    limits.check_links("rod.segments", sum(s.links for s in segments))
    names = [s.name for s in segments]
    if len(set(names)) != len(names):
        raise SpecError("rod.segments", "segment names must be unique")

    head = _parse_head(top.table("head")) if top.has("head") else None
    mount = _parse_mount(top.table("mount", {"type": "clamped"}))
    s0 = segments[0]
    default_axis = (0.0, 1.0, 0.0) if (s0.bending == "spatial" or s0.bending_axis == "y") else (0.0, 0.0, 1.0)
    if s0.bending == "spatial":
        default_axis = (1.0, 0.0, 0.0)
    motor = _parse_motor(top.table("motor"), default_axis) if top.has("motor") else None
    if mount.type == "hinge" and motor is None:
        raise SpecError("motor", "a hinge mount needs a [motor] table")

    env = top.table("environment")
    gravity = env.vector("gravity", 3, (0.0, 0.0, -9.81))
    fluid = _parse_fluid(env.table("fluid"))
    env.finish()

    sim_t = top.table("simulation")
    sim = Simulation(
        timestep=sim_t.number("timestep", 1e-4, positive=True),
        integrator=sim_t.choice("integrator", tuple(INTEGRATORS), "implicitfast"),
        duration=sim_t.number("duration", 1.0, positive=True),
        sample_rate=sim_t.number("sample_rate", 1000.0, positive=True),
        initial_joint_angles=None,
    )
    n_links = sum(s.links for s in segments)
    limits.check_run(sim.duration, sim.timestep, sim.sample_rate, columns=9 * n_links + 40)
    if sim_t.has("initial_joint_angles"):
        v = sim_t.raw("initial_joint_angles")
        if not isinstance(v, list):
            raise SpecError("simulation.initial_joint_angles", "must be a list of angles [rad]")
        sim = Simulation(**{**sim.__dict__,
                            "initial_joint_angles": tuple(number(x, "simulation.initial_joint_angles") for x in v)})
    if sim_t.has("initial_curvature"):
        if sim.initial_joint_angles is not None:
            raise SpecError("simulation.initial_curvature", "give initial_curvature or initial_joint_angles, not both")
        sim = Simulation(**{**sim.__dict__, "initial_curvature": sim_t.number("initial_curvature")})
    sim_t.finish()
    lc = None
    if top.has("length_constraint"):
        lt = top.table("length_constraint")
        lc = LengthConstraint(length=lt.number("length", positive=True, required=True),
                              time_constant=lt.number("time_constant", 0.0, nonnegative=True),
                              anchor=lt.choice("anchor", ("base", "holder"), "base"))
        lt.finish()
        total = sum(sg.length for sg in segments)
        if lc.length >= total:
            raise SpecError("length_constraint.length", f"must be shorter than the rod ({total:g} m)")
    tip = None
    if top.has("tip"):
        tt = top.table("tip")
        dia = tt.number("diameter", positive=True, required=True)
        if tt.has("mass") == tt.has("density"):
            raise SpecError(tt.key("mass"), "give the tip sphere's mass or its density (one of them)")
        vol = math.pi * dia ** 3 / 6
        mass = tt.number("mass", positive=True) if tt.has("mass") else tt.number("density", positive=True) * vol
        tt.finish()
        tip = TipMass(diameter=dia, mass=mass)
    top.finish()
    return Spec(name=name, segments=tuple(segments), head=head, mount=mount, motor=motor,
                gravity=gravity, fluid=fluid, simulation=sim, raw=data, source=source,
                length_constraint=lc, tip=tip, joint_placement=placement)


def load_spec(path_or_data, overrides=()) -> Spec:
    """Load a spec from a TOML path (or a dict), apply dotted overrides, and validate it."""
    if isinstance(path_or_data, Spec):
        if overrides:
            return parse_spec(apply_overrides(path_or_data.raw, overrides), source=path_or_data.source)
        return path_or_data
    if isinstance(path_or_data, dict):
        return parse_spec(apply_overrides(path_or_data, overrides))
    data = read_toml(os.fspath(path_or_data))
    return parse_spec(apply_overrides(data, overrides), source=os.fspath(path_or_data))
