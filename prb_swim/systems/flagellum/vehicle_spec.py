"""The four-flagella vehicle's spec (001 Sec. VI): parsing and validation of ``models/flagellum_vehicle.toml``.

A vehicle spec (strict TOML, every key documented in the shipped file) names the module spec it
carries (``module``, relative to the vehicle file, with ``module_set`` overrides and
``filament_links``), the ``[shell]`` (an ellipsoid: semi-axes [m], mass [kg] or "neutral", com [m]
or "balanced", inertia [kg m^2] or "uniform", 001 eq. 24 drag coefficients, added mass), the
``[[modules]]`` (name, azimuth_deg, inclination_deg, position [m], direction +-1, phase_deg, steer),
``[steering]`` (held_phase_deg, hold_kp [N m/rad], hold_kv [N m s/rad], held_cl) and
``[simulation]`` (timestep, duration, settle [s], sample_rate [Hz]). :class:`SpecError` names the
bad key. The model and runs are in :mod:`prb_swim.systems.flagellum.vehicle`.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

from prb_swim.core.errors import SpecError
from prb_swim.core.io import REPO_DIR
from prb_swim.engine.spec import Table, apply_overrides, number, open_top, read_toml

__all__ = ["SPEC_PATH", "default_spec", "ShellSpec", "ModuleMount", "VehicleSpec", "parse_vehicle",
           "load_vehicle", "is_vehicle_spec"]

#: the repo's vehicle spec, relative to the working directory (the CLI default)
SPEC_PATH = os.path.join("models", "flagellum_vehicle.toml")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def default_spec() -> str:
    """``models/flagellum_vehicle.toml`` under the working directory if it is there, else the
    source checkout's copy."""
    return SPEC_PATH if os.path.exists(SPEC_PATH) else os.path.join(REPO_DIR, SPEC_PATH)


@dataclass(frozen=True)
class ShellSpec:
    """The shell: an ellipsoid with semi-axes (a, b, c) [m] along its x (centre line), y, z.

    mass [kg] or None (neutral buoyancy of the whole vehicle); com (3,) [m, shell frame] or None
    (balanced: vehicle com = vehicle centre of buoyancy + com_offset); inertia (3,) [kg m^2] about
    the com or None (uniform solid ellipsoid); cd (3,) drag coefficients on the areas normal to x, y,
    z; cr (3,) rotational coefficients about x, y, z (001 eq. 24); added_mass: 001 eqs. 20-21;
    drag_areas (3,) [m^2] or None (the ellipsoid's projected areas, :attr:`areas`): the areas the
    coefficients multiply; rotational_drag: "angular" (torque ~ |w| w) or "linear" (~ |v| w, 001
    eq. 22 and the authors' code).
    """

    semi_axes: tuple
    mass: float | None
    com: tuple | None
    com_offset: tuple
    inertia: tuple | None
    cd: tuple
    cr: tuple
    added_mass: bool
    drag_areas: tuple | None = None
    rotational_drag: str = "angular"

    @property
    def volume(self) -> float:
        a, b, c = self.semi_axes
        return 4.0 / 3.0 * math.pi * a * b * c

    @property
    def areas(self) -> tuple:
        """(A_x, A_y, A_z) [m^2]: the drag areas, ``drag_areas`` or the ellipsoid's projected areas
        normal to x (frontal), y and z."""
        if self.drag_areas is not None:
            return tuple(self.drag_areas)
        a, b, c = self.semi_axes
        return math.pi * b * c, math.pi * a * c, math.pi * a * b

    @property
    def radius(self) -> float:
        """R_b [m]: the equatorial radius (001 eq. 24)."""
        return 0.5 * (self.semi_axes[1] + self.semi_axes[2])


@dataclass(frozen=True)
class ModuleMount:
    """One module on the shell (see the spec file for the meaning of each field)."""

    name: str
    azimuth_deg: float
    inclination_deg: float
    position: tuple | None
    direction: int
    phase_deg: float
    steer: bool


@dataclass(frozen=True)
class VehicleSpec:
    """A validated vehicle spec. ``module`` is the module spec's absolute path."""

    name: str
    source: str
    module: str
    module_set: tuple
    filament_links: int | None
    shell: ShellSpec
    modules: tuple
    held_phase_deg: float
    hold_kp: float
    hold_kv: float
    held_cl: float
    timestep: float | None
    duration: float
    sample_rate: float
    settle: float
    raw: dict = field(repr=False, compare=False, default_factory=dict)


def _vec_or_word(t: Table, name: str, word: str, n: int, positive: bool = False):
    """A key that is either the string ``word`` (-> None) or a list of ``n`` numbers."""
    t.used.add(name)
    v = t.data.get(name, word)
    if isinstance(v, str):
        if v != word:
            raise SpecError(t.key(name), f"must be {word!r} or a list of {n} numbers, got {v!r}")
        return None
    if not isinstance(v, list) or len(v) != n:
        raise SpecError(t.key(name), f"must be {word!r} or a list of {n} numbers, got {v!r}")
    return tuple(number(x, t.key(name), positive=positive) for x in v)


def _parse_shell(t: Table) -> ShellSpec:
    semi = t.vector("semi_axes", 3, positive=True)
    if semi is None:
        raise SpecError(t.key("semi_axes"), "is required (ellipsoid semi-axes [m] along x, y, z)")
    t.used.add("mass")
    mv = t.data.get("mass", "neutral")
    if isinstance(mv, str):
        if mv != "neutral":
            raise SpecError(t.key("mass"), f"must be 'neutral' or a positive number [kg], got {mv!r}")
        mass = None
    else:
        mass = number(mv, t.key("mass"), positive=True)
    com = _vec_or_word(t, "com", "balanced", 3)
    inertia = _vec_or_word(t, "inertia", "uniform", 3, positive=True)
    sh = ShellSpec(semi_axes=semi, mass=mass, com=com,
                   com_offset=t.vector("com_offset", 3, (0.0, 0.0, 0.0)),
                   inertia=inertia,
                   cd=_nonneg3(t, "cd", (0.45, 0.5, 0.5)),
                   cr=_nonneg3(t, "cr", (0.0, 0.05, 0.05)),
                   added_mass=t.boolean("added_mass", True),
                   drag_areas=_vec_or_word(t, "drag_areas", "ellipsoid", 3, positive=True),
                   rotational_drag=t.choice("rotational_drag", ("angular", "linear"), "angular"))
    t.finish()
    return sh


def _nonneg3(t: Table, name: str, default) -> tuple:
    v = t.vector(name, 3, default)
    for x in v:
        if x < 0:
            raise SpecError(t.key(name), f"must be non-negative, got {list(v)}")
    return v


def _parse_module(t: Table) -> ModuleMount:
    name = t.raw("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise SpecError(t.key("name"), f"must be a name of letters, digits and _ (got {name!r})")
    az = t.number("azimuth_deg", required=True)
    inc = t.number("inclination_deg", 45.0)
    if not 0.0 <= inc <= 180.0:
        raise SpecError(t.key("inclination_deg"), f"must be within 0-180 deg, got {inc:g}")
    pos = t.vector("position", 3)
    d = t.integer("direction", required=True)
    if d not in (1, -1):
        raise SpecError(t.key("direction"), f"must be +1 or -1, got {d}")
    m = ModuleMount(name=name, azimuth_deg=az, inclination_deg=inc, position=pos, direction=d,
                    phase_deg=t.number("phase_deg", 0.0), steer=t.boolean("steer", False))
    t.finish()
    return m


def parse_vehicle(data: dict, *, source: str = "") -> VehicleSpec:
    """Validate a vehicle spec given as nested dicts (as from TOML). SpecError names the bad key."""
    data, base, top, name = open_top(data, source, "vehicle")
    mod = top.raw("module")
    if not isinstance(mod, str) or not mod:
        raise SpecError("module", "is required: the module spec (TOML path, relative to the vehicle file)")
    mod_path = mod if os.path.isabs(mod) else os.path.join(base, mod)
    if not os.path.isfile(mod_path):
        raise SpecError("module", f"{mod_path}: no such file")
    ms = top.raw("module_set", [])
    if not isinstance(ms, list) or not all(isinstance(x, str) and "=" in x for x in ms):
        raise SpecError("module_set", "must be a list of \"KEY=VALUE\" strings (module spec overrides)")
    links = top.integer("filament_links", None, minimum=1)
    if not top.has("shell"):
        raise SpecError("shell", "is required")
    shell = _parse_shell(top.table("shell"))
    mods_raw = top.raw("modules")
    if not isinstance(mods_raw, list) or not mods_raw:
        raise SpecError("modules", "must be a non-empty list of [[modules]] tables")
    mods = tuple(_parse_module(Table(m, f"modules.{i}")) for i, m in enumerate(mods_raw))
    names = [m.name for m in mods]
    if len(set(names)) != len(names):
        raise SpecError("modules", "module names must be unique")
    st = top.table("steering")
    held_phase = st.number("held_phase_deg", 0.0)
    kp = st.number("hold_kp", 20.0, positive=True)
    kv = st.number("hold_kv", 0.2, nonnegative=True)
    held_cl = st.number("held_cl", 0.0)
    st.finish()
    sim = top.table("simulation")
    dt = sim.number("timestep", None, positive=True)
    dur = sim.number("duration", 20.0, positive=True)
    sr = sim.number("sample_rate", 100.0, positive=True)
    settle = sim.number("settle", 5.0, nonnegative=True)
    sim.finish()
    top.finish()
    return VehicleSpec(name=name, source=source, module=os.path.abspath(mod_path), module_set=tuple(ms),
                       filament_links=links, shell=shell, modules=mods, held_phase_deg=held_phase,
                       hold_kp=kp, hold_kv=kv, held_cl=held_cl, timestep=dt, duration=dur, sample_rate=sr,
                       settle=settle, raw=data)


def load_vehicle(path_or_data, overrides=()) -> VehicleSpec:
    """Load a vehicle spec from a TOML path (or a dict) with dotted ``KEY=VALUE`` overrides."""
    if isinstance(path_or_data, VehicleSpec):
        if not overrides:
            return path_or_data
        return parse_vehicle(apply_overrides(path_or_data.raw, overrides), source=path_or_data.source)
    if isinstance(path_or_data, dict):
        return parse_vehicle(apply_overrides(path_or_data, overrides))
    path = os.fspath(path_or_data)
    return parse_vehicle(apply_overrides(read_toml(path), overrides), source=path)



def is_vehicle_spec(path) -> bool:
    """True if the TOML file at ``path`` is a vehicle spec (it has ``[shell]`` and ``[[modules]]``)."""
    try:
        data = read_toml(os.fspath(path))
    except SpecError:
        return False
    return isinstance(data, dict) and "shell" in data and "modules" in data
