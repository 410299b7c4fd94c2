"""The four-flagella vehicle of 001 Sec. VI: a free-floating shell carrying four flagellar modules.

Spec: ``models/flagellum_vehicle.toml`` (strict TOML, every key documented there): the shell (an
ellipsoid: its mass, centre of mass, inertia, 001 eq. 24 drag, eqs. 20-21 added mass), the module
spec it carries (a ``flagellum_<material>.toml``; only its rod, motor and fluid are used) and the
``[[modules]]`` (where each sits on the shell, its motor axis, turning direction, at-rest phase and
whether it runs when steering).

Model (:func:`build_vehicle`): one MuJoCo model, ``world -> shell`` (free joint ``root``) and, per
module, the chain :func:`prb_swim.engine.build.build` makes for the module spec without its head, attached
to the shell with ``MjsFrame.attach_body`` under the prefix ``<module name>_`` (``upper_left_rod_base``,
``upper_left_motor``, ...). The hydrodynamics are the single module's laws: the fluid elements of
:func:`prb_swim.engine.hydro.elements` for each module, body ids remapped onto the composite model, plus one
element for the shell (001 eq. 24), all evaluated by one :class:`prb_swim.engine.hydro.FluidForces`.
Buoyancy and added mass follow build's gravcomp scheme (the shell's buoyancy acts at its centre, off
its com, through a couple pair, as for a module's canister).

Balance: with ``mass = "neutral"`` and ``com = "balanced"`` the shell's mass makes the vehicle
neutrally buoyant and its com puts the vehicle's centre of mass at the vehicle's centre of buoyancy
(+ ``com_offset``) in the at-rest shape the run starts from (:func:`balance`); a run whose
held modules are turned to another at-rest orientation (steering) is rebalanced for it.

Runs (:func:`run`): "straight" (all four motors at ``fraction`` x 51 r/min in their directions, 001
Sec. VI-A), "steer" (the ``steer = true`` modules run, the others are held still by a position servo
at their at-rest angle, 001 Sec. VI-B) and "hold" (every motor held: the vehicle should stay put).
The lift coefficient's sign follows each module's direction (:func:`prb_swim.systems.flagellum.module.module_overrides`);
a held filament gets ``steering.held_cl`` (0: a still filament has no circulation).

Units SI; angles in rad unless the name says ``_deg``; frames: shell x forward along the centre
line, z up at rest; the world's z is up.
"""
from __future__ import annotations

import copy
import math
import os
import re
import time
import types
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.systems.flagellum import module as flagellum
from prb_swim.engine import hydro
from prb_swim.engine import metrics
from prb_swim.engine.build import RodModel, build, physical_inertia
from prb_swim.core.errors import InputError, SimulationDiverged, SpecError
from prb_swim.systems.flagellum.module import _nice_floor
from prb_swim.engine.geometry import prolate_added_mass
from prb_swim.core.io import atomic_path, check_output_dirs, write_csv_columns
from prb_swim.engine.spec import Spec, _number, _Table, apply_overrides, load_spec, open_top, parse_spec, read_toml

MODES = ("straight", "steer", "hold")
_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_INERTIA")
_MAX_SPEED = 1e5
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


# --------------------------------------------------------------------------------------------------
# Spec

@dataclass(frozen=True)
class ShellSpec:
    """The shell: an ellipsoid with semi-axes (a, b, c) [m] along its x (centre line), y, z.

    mass [kg] or None (neutral buoyancy of the whole vehicle); com (3,) [m, shell frame] or None
    (balanced: vehicle com = vehicle centre of buoyancy + com_offset); inertia (3,) [kg m^2] about
    the com or None (uniform solid ellipsoid); cd (3,) drag coefficients on the areas normal to x, y,
    z; cr (3,) rotational coefficients about x, y, z (001 eq. 24); added_mass: 001 eqs. 20-21.
    """

    semi_axes: tuple
    mass: float | None
    com: tuple | None
    com_offset: tuple
    inertia: tuple | None
    cd: tuple
    cr: tuple
    added_mass: bool

    @property
    def volume(self) -> float:
        a, b, c = self.semi_axes
        return 4.0 / 3.0 * math.pi * a * b * c

    @property
    def areas(self) -> tuple:
        """(A_x, A_y, A_z) [m^2]: projected areas normal to x (frontal), y and z."""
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


def _vec_or_word(t: _Table, name: str, word: str, n: int, positive: bool = False):
    """A key that is either the string ``word`` (-> None) or a list of ``n`` numbers."""
    t.used.add(name)
    v = t.data.get(name, word)
    if isinstance(v, str):
        if v != word:
            raise SpecError(t.key(name), f"must be {word!r} or a list of {n} numbers, got {v!r}")
        return None
    if not isinstance(v, list) or len(v) != n:
        raise SpecError(t.key(name), f"must be {word!r} or a list of {n} numbers, got {v!r}")
    return tuple(_number(x, t.key(name), positive=positive) for x in v)


def _parse_shell(t: _Table) -> ShellSpec:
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
        mass = _number(mv, t.key("mass"), positive=True)
    com = _vec_or_word(t, "com", "balanced", 3)
    inertia = _vec_or_word(t, "inertia", "uniform", 3, positive=True)
    sh = ShellSpec(semi_axes=semi, mass=mass, com=com,
                   com_offset=t.vector("com_offset", 3, (0.0, 0.0, 0.0)),
                   inertia=inertia,
                   cd=_nonneg3(t, "cd", (0.45, 0.5, 0.5)),
                   cr=_nonneg3(t, "cr", (0.0, 0.05, 0.05)),
                   added_mass=t.boolean("added_mass", True))
    t.finish()
    return sh


def _nonneg3(t: _Table, name: str, default) -> tuple:
    v = t.vector(name, 3, default)
    for x in v:
        if x < 0:
            raise SpecError(t.key(name), f"must be non-negative, got {list(v)}")
    return v


def _parse_module(t: _Table) -> ModuleMount:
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
    mods = tuple(_parse_module(_Table(m, f"modules.{i}")) for i, m in enumerate(mods_raw))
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


# --------------------------------------------------------------------------------------------------
# Geometry

def mount_frame(shell: ShellSpec, mount: ModuleMount) -> tuple[np.ndarray, np.ndarray]:
    """Where a module sits and how its chain is turned: (position (3,) [m], R (3, 3)), shell frame.

    R's columns are the module's rod_base axes: x = the motor axis (out of the shell), z = minus
    the direction the hook bends to at rest, so that the hook (pre-curved towards its local -z, see
    :mod:`prb_swim.engine.build`) bends towards ``cos(phase) n_in + sin(phase) (x cross n_in)``, where
    n_in is the direction across the axis that turns it towards the rear centre line (-x).
    The default position is the point of the ellipsoid whose outward normal is the motor axis.
    """
    phi, inc, th = (math.radians(v) for v in (mount.azimuth_deg, mount.inclination_deg, mount.phase_deg))
    rhat = np.array([0.0, math.cos(phi), math.sin(phi)])
    ax = np.array([-math.cos(inc), 0.0, 0.0]) + math.sin(inc) * rhat
    n_in = np.array([-math.sin(inc), 0.0, 0.0]) - math.cos(inc) * rhat
    bend = math.cos(th) * n_in + math.sin(th) * np.cross(ax, n_in)
    z = -bend
    y = np.cross(z, ax)
    R = np.column_stack([ax, y, z])
    if mount.position is not None:
        pos = np.array(mount.position, float)
    else:
        s2 = np.array(shell.semi_axes, float) ** 2
        pos = s2 * ax / math.sqrt(float(ax @ (s2 * ax)))   # the normal of x^2/a^2 + ... = 1 is along ax
    return pos, R


def _mat2quat(R) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).reshape(9))
    return q


# --------------------------------------------------------------------------------------------------
# Model

@dataclass
class ModuleInfo:
    """One attached module. ``body_map`` (nbody of the standalone module model,) maps its body ids
    to the composite model's; ``motor_qadr``/``motor_dof``/``actuator``: the composite's addresses."""

    mount: ModuleMount
    prefix: str
    position: np.ndarray
    frame: np.ndarray
    body_ids: np.ndarray
    body_map: np.ndarray
    motor_qadr: int
    motor_dof: int
    actuator: int


def is_vehicle_spec(path) -> bool:
    """True if the TOML file at ``path`` is a vehicle spec (it has ``[shell]`` and ``[[modules]]``)."""
    try:
        data = read_toml(os.fspath(path))
    except SpecError:
        return False
    return isinstance(data, dict) and "shell" in data and "modules" in data


@dataclass
class VehicleModel:
    """A compiled vehicle and what is needed to run it.

    spec: the vehicle spec; module_spec: the module's spec as attached (no head, clamped at its
    rod_base); module_rm: the standalone module model (its inertias and fluid elements);
    model: the composite ``MjModel`` balanced for the spec's at-rest shape; mjspec: its ``MjSpec``;
    modules: per module :class:`ModuleInfo`; shell_id: the shell's body id; balance: the shell's
    computed mass properties (see :func:`balance`); timestep [s].
    """

    spec: VehicleSpec
    module_spec: Spec
    module_rm: RodModel
    model: mujoco.MjModel
    mjspec: mujoco.MjSpec
    modules: list
    shell_id: int
    balance: dict
    timestep: float
    meta: dict = field(default_factory=dict)

    @property
    def density(self) -> float:
        f = self.module_spec.fluid
        return f.density if f.model != "none" else 0.0

    def to_xml(self) -> str:
        return self.mjspec.to_xml()


def _module_spec(vs: VehicleSpec) -> Spec:
    base = load_spec(vs.module, list(vs.module_set))
    ov = []
    if vs.filament_links is not None:
        ov.append(f"rod.segments.{flagellum.filament_index(base)}.links={vs.filament_links}")
    base = load_spec(base, ov) if ov else base
    raw = copy.deepcopy(base.raw)
    raw.pop("head", None)
    raw["mount"] = {"type": "clamped"}       # the chain's rod_base at its own origin; placed by a frame
    spec = parse_spec(raw, source=vs.module)
    if spec.motor is None or spec.motor.control != "velocity":
        raise SpecError("module", f"{vs.module}: the module needs a velocity (wheel-mode) [motor]")
    if spec.fluid.model != "drag":
        raise SpecError("module", f"{vs.module}: the vehicle needs the module's fluid model \"drag\"")
    return spec


def _compile(ms: mujoco.MjSpec) -> mujoco.MjModel:
    # as build(): a Python passive callback installed meanwhile would break the compiler's forward pass
    previous = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(None)
    try:
        return ms.compile()
    finally:
        mujoco.set_mjcb_passive(previous)


def build_vehicle(path, overrides=()) -> VehicleModel:
    """Build the vehicle of a spec (TOML path, dict or :class:`VehicleSpec`) with dotted overrides.

    The module is built once with :func:`prb_swim.engine.build.build` and its chain attached to the shell
    once per ``[[modules]]`` entry. If the timestep exceeds 0.8 of the stiffest mode's limit (2 /
    omega_max), a 1-2-5 step at or below half the limit is used instead (as flagellum.prepare).
    """
    from prb_swim.engine.stability import stable_timestep

    vs = load_vehicle(path, overrides)
    mspec = _module_spec(vs)
    rm = build(mspec)
    ms = mujoco.MjSpec()
    ms.modelname = vs.name
    ms.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    ms.compiler.autolimits = True
    child_opt = rm.mjspec.option
    ms.option.timestep = child_opt.timestep           # equal options: no attach conflict
    ms.option.integrator = child_opt.integrator
    ms.option.gravity = np.array(child_opt.gravity, float)
    ms.visual.global_.offwidth = 1280
    ms.visual.global_.offheight = 720
    ms.stat.extent = 1.0
    world = ms.worldbody
    world.add_light(name="light", pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_camera(name="top", pos=[0.0, 0.0, 2.5], quat=[1, 0, 0, 0])
    shell = world.add_body(name="shell")
    shell.add_freejoint(name="root")
    shell.explicitinertial = True
    shell.mass = 1.0
    shell.inertia = [1e-3, 1e-3, 1e-3]
    g = shell.add_geom(name="shell_geom", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=list(vs.shell.semi_axes),
                       rgba=[0.75, 0.75, 0.78, 0.6], contype=0, conaffinity=0, density=0.0, group=1)
    g.mass = 0.0
    shell.add_site(name="site_nose", pos=[vs.shell.semi_axes[0], 0, 0], size=[0.004, 0, 0], rgba=[1, 0.2, 0.2, 1])
    frames = []
    for mnt in vs.modules:
        pos, R = mount_frame(vs.shell, mnt)
        f = shell.add_frame(name=f"{mnt.name}_mount", pos=list(pos), quat=list(_mat2quat(R)))
        f.attach_body(rm.mjspec.copy().body("rod_base"), f"{mnt.name}_", "")
        frames.append((pos, R))
    if vs.timestep is not None:
        ms.option.timestep = vs.timestep
    model = _compile(ms)
    dt = float(model.opt.timestep)
    limit = stable_timestep(model, 1.0)
    if math.isfinite(limit) and dt > 0.8 * limit:
        dt = _nice_floor(0.5 * limit)
        ms.option.timestep = dt
    infos = []
    for mnt, (pos, R) in zip(vs.modules, frames):
        pre = f"{mnt.name}_"
        bmap = np.full(rm.model.nbody, -1, np.int64)
        for b in range(1, rm.model.nbody):
            bmap[b] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, pre + rm.model.body(b).name)
        j = model.joint(pre + "motor")
        infos.append(ModuleInfo(mount=mnt, prefix=pre, position=pos, frame=R,
                                body_ids=np.array([bmap[rm.body_id(n)] for n in rm.body_names]), body_map=bmap,
                                motor_qadr=int(j.qposadr[0]), motor_dof=int(j.dofadr[0]),
                                actuator=int(model.actuator(pre + "motor").id)))
    vm = VehicleModel(spec=vs, module_spec=mspec, module_rm=rm, model=model, mjspec=ms, modules=infos,
                      shell_id=int(model.body("shell").id), balance={}, timestep=dt,
                      meta={"stable_limit": limit})
    vm.model, vm.balance = compile_balanced(vm, np.zeros(len(infos)), keep=True)
    return vm


def balance(vm: VehicleModel, model: mujoco.MjModel, motor_angles) -> dict:
    """The shell's mass properties for the at-rest shape with ``motor_angles`` (one per module, [rad]).

    Neutral buoyancy: m_shell = rho_w (V_shell + sum V_b) - sum m_b over the module bodies b
    (structural masses; the modules' silicone is denser than water, so the shell is lighter than its
    displacement). Balanced com: the vehicle's com X_G = (m_shell c + sum m_b x_b) / M equals its
    centre of buoyancy X_B = (V_shell * 0 + sum V_b x_b) / V_total plus ``com_offset``; x_b are the
    bodies' coms in the shell frame (a link's com is its centre of buoyancy: mass and added mass
    both follow the section area). Returns a dict: mass, com (3,), inertia (3,) (structural, about
    the com), added_mass, added_inertia (3,), volume, rho, gravcomp, module_mass, module_volume,
    vehicle_com (3,), vehicle_cob (3,).
    """
    sh = vm.spec.shell
    rho = vm.density
    d = mujoco.MjData(model)
    for mod, q in zip(vm.modules, motor_angles):
        d.qpos[mod.motor_qadr] = q
    mujoco.mj_kinematics(model, d)
    R0 = d.xmat[vm.shell_id].reshape(3, 3)
    p0 = d.xpos[vm.shell_id]
    ms_sum, mx_sum, v_sum, vx_sum = 0.0, np.zeros(3), 0.0, np.zeros(3)
    for mod in vm.modules:
        for name, bi in zip(vm.module_rm.body_names, vm.module_rm.inertias):
            bid = mod.body_map[vm.module_rm.body_id(name)]
            x = R0.T @ (d.xipos[bid] - p0)
            ms_sum += bi.structural_mass
            mx_sum += bi.structural_mass * x
            v_sum += bi.volume
            vx_sum += bi.volume * x
    vol = sh.volume
    if sh.mass is None:
        if rho <= 0:
            raise SpecError("shell.mass", "neutral buoyancy needs a fluid with a density")
        mass = rho * (vol + v_sum) - ms_sum
        if mass <= 0:
            raise SpecError("shell.mass", "the shell cannot float the modules' weight: neutral mass "
                            f"{mass:g} kg")
    else:
        mass = sh.mass
    if sh.com is None:
        if rho <= 0:
            raise SpecError("shell.com", "a balanced com needs a fluid with a density")
        cob = vx_sum / (vol + v_sum)
        total = mass + ms_sum
        com = (total * (cob + np.array(sh.com_offset)) - mx_sum) / mass
    else:
        com = np.array(sh.com, float)
    a, b, c = sh.semi_axes
    inertia = (mass / 5.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]) if sh.inertia is None
               else np.array(sh.inertia, float))
    m_add, i_add = 0.0, np.zeros(3)
    if sh.added_mass and rho > 0:
        k = prolate_added_mass(a, 0.5 * (b + c))        # 001 eqs. 20-21: (axial, lateral, rotational)
        m_add = k[1] * rho * vol                         # MuJoCo's mass is scalar: the lateral one, as build()
        i_add = np.array([0.0, 1.0, 1.0]) * k[2] * rho * vol
    total_mass = mass + ms_sum
    vcom = (mass * com + mx_sum) / total_mass
    vcob = vx_sum / (vol + v_sum)
    return {"mass": float(mass), "com": com, "inertia": inertia, "added_mass": float(m_add),
            "added_inertia": i_add, "volume": vol, "rho": rho,
            "gravcomp": (m_add + rho * vol) / (mass + m_add) if rho > 0 else 0.0,
            "module_mass": ms_sum / len(vm.modules), "module_volume": v_sum / len(vm.modules),
            "vehicle_mass": float(total_mass), "vehicle_displacement": float(rho * (vol + v_sum)),
            "vehicle_com": vcom, "vehicle_cob": vcob}


def compile_balanced(vm: VehicleModel, motor_angles, keep: bool = False):
    """(model, balance dict) with the shell's mass properties balanced for ``motor_angles`` [rad].

    The shell body of ``vm.mjspec`` is set, compiled, and (unless ``keep``) restored."""
    bal = balance(vm, vm.model, motor_angles)
    body = vm.mjspec.body("shell")
    saved = (body.mass, np.array(body.ipos), np.array(body.inertia), body.gravcomp)
    body.mass = bal["mass"] + bal["added_mass"]
    body.ipos = bal["com"]
    body.inertia = physical_inertia(bal["inertia"] + bal["added_inertia"])
    body.gravcomp = bal["gravcomp"]
    try:
        model = _compile(vm.mjspec)
    finally:
        if not keep:
            body.mass, body.ipos, body.inertia, body.gravcomp = saved
    return model, bal


# --------------------------------------------------------------------------------------------------
# Hydrodynamics

def shell_element(vm: VehicleModel) -> dict:
    """The shell's fluid element (001 eq. 24) at its geometric centre: quad (3, 3), rquad (3,)."""
    sh, rho = vm.spec.shell, vm.density
    A = np.array(sh.areas)
    return {"quad": 0.5 * rho * np.diag(np.array(sh.cd) * A),
            "rquad": 0.5 * rho * np.array(sh.cr) * A * sh.radius ** 3}


def module_coefficients(vm: VehicleModel, fraction: float, running) -> list:
    """(C_D, C_L) per module: Table II at ``fraction`` with C_L's sign following the direction for
    running modules; held ones get Table II's C_D and ``steering.held_cl`` (times the direction)."""
    mat = flagellum.filament_material(vm.module_spec)
    cd, cl = flagellum.coefficients(mat, fraction)
    out = []
    for mod, on in zip(vm.modules, running):
        d = mod.mount.direction
        out.append((cd, d * cl) if on else (cd, d * vm.spec.held_cl))
    return out


def fluid_elements(vm: VehicleModel, model: mujoco.MjModel, coefficients, shell_balance: dict,
                   take_gravcomp: bool = True) -> hydro.FluidElements:
    """All fluid elements of the composite ``model``: each module's (hydro.elements of the module
    spec with its (C_D, C_L), body ids remapped), the shell's, the couple pair putting the shell's
    buoyancy at its centre, and (``take_gravcomp``) every body's gravity compensation as point loads
    at its com, so that a copy of ``model`` with ``body_gravcomp = 0`` behaves identically."""
    parts = {k: [] for k in ("body", "pos", "quad", "lin", "rquad", "rlin", "couple_body", "couple_arm",
                             "couple_mass")}
    for mod, (cd, cl) in zip(vm.modules, coefficients):
        spec = load_spec(vm.module_spec, [f"environment.fluid.cd={cd!r}", f"environment.fluid.cl={cl!r}"])
        fe = hydro.elements(RodModel(**{**vm.module_rm.__dict__, "spec": spec}))
        for key in parts:
            v = getattr(fe, key)
            parts[key].append(mod.body_map[v] if key in ("body", "couple_body") else v)
    se = shell_element(vm)
    sid = vm.shell_id
    parts["body"].append(np.array([sid], np.int64))
    parts["pos"].append(np.zeros((1, 3)))
    parts["quad"].append(se["quad"][None])
    parts["lin"].append(np.zeros((1, 3)))
    parts["rquad"].append(se["rquad"][None])
    parts["rlin"].append(np.zeros((1, 3)))
    rv = shell_balance["rho"] * shell_balance["volume"]
    com = np.array(model.body_ipos[sid], float)
    cb, ca, cm = [sid, sid], [np.zeros(3), com], [rv, -rv]      # buoyancy at the centre, not the com
    if take_gravcomp:
        for b in np.flatnonzero(model.body_gravcomp > 0):
            cb.append(int(b))
            ca.append(np.array(model.body_ipos[b], float))
            cm.append(float(model.body_gravcomp[b] * model.body_mass[b]))
    parts["couple_body"].append(np.array(cb, np.int64))
    parts["couple_arm"].append(np.array(ca, float).reshape(-1, 3))
    parts["couple_mass"].append(np.array(cm, float))
    cat = {k: np.ascontiguousarray(np.concatenate(v)) for k, v in parts.items()}
    for k in ("body", "couple_body"):
        cat[k] = cat[k].astype(np.int64)
        if np.any(cat[k] < 0):
            raise RuntimeError("a module body did not map onto the composite model")
    return hydro.FluidElements(**cat)


def forces_for(model: mujoco.MjModel, fe: hydro.FluidElements) -> hydro.FluidForces:
    """A :class:`prb_swim.engine.hydro.FluidForces` for a composite model (it only reads ``.model``)."""
    return hydro.FluidForces(types.SimpleNamespace(model=model), fe=fe)


# --------------------------------------------------------------------------------------------------
# Runs

@dataclass
class VehicleRun:
    """A vehicle run. T samples, K modules (``module_names``).

    t (T,) [s]; pos (T, 3) [m]: the shell's centre (world); quat (T, 4) (w, x, y, z): its attitude;
    yaw, pitch, roll (T,) [rad]: z-y-x angles of the shell (yaw and roll unwrapped);
    motor_angle, motor_speed, motor_torque (T, K) [rad, rad/s, N m] (angle from the at-rest phase);
    reaction_torque (T, 3) [N m]: the motors' reactions on the shell, sum of -torque x axis, shell frame
    (x: about the centre line); mean_reaction_torque (3,): its mean over ``window``.
    Metrics over ``window`` (whole motor turns after the settling time): velocity (3,) [m/s] by
    regression (prb_swim.engine.metrics.mean_speed), speed = |velocity|, forward/lateral/vertical_speed along
    the initial heading, across it (left positive) and up; average_speed = straight-line distance /
    duration (the paper's measure); path_length [m]: of the shell's centre averaged over one motor
    turn (the wobble taken out); turn_rate [rad/s] (regression of yaw, > 0 turns left), turn_radius [m]
    (mean path speed / |turn_rate|, inf when not turning), turn_radius_fit [m] (circle fit to the
    window's path, NaN if it covers less than 90 deg); roll_rate, pitch_rate [rad/s]; max_tilt [rad];
    hold_error [rad]: the largest deviation of a held motor from its target; wall_time [s].
    """

    mode: str
    fraction: float
    module_names: list
    running: list
    t: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    motor_angle: np.ndarray
    motor_speed: np.ndarray
    motor_torque: np.ndarray
    reaction_torque: np.ndarray
    mean_reaction_torque: np.ndarray
    window: tuple
    turns: int
    velocity: np.ndarray
    speed: float
    speed_stderr: float
    forward_speed: float
    lateral_speed: float
    vertical_speed: float
    average_speed: float
    path_length: float
    turn_rate: float
    turn_radius: float
    turn_radius_fit: float
    roll_rate: float
    pitch_rate: float
    max_tilt: float
    hold_error: float
    wall_time: float
    meta: dict = field(default_factory=dict)

    def summary(self) -> dict:
        keys = ("mode", "fraction", "speed", "speed_stderr", "forward_speed", "lateral_speed", "vertical_speed",
                "average_speed", "path_length", "turn_rate", "turn_radius", "turn_radius_fit", "roll_rate",
                "pitch_rate", "max_tilt", "hold_error", "wall_time", "turns")
        out = {k: getattr(self, k) for k in keys}
        out["window"] = list(self.window)
        out["velocity"] = [float(v) for v in self.velocity]
        out.update({k: v for k, v in self.meta.items() if isinstance(v, (int, float, str))})
        return out

    def columns(self) -> dict:
        cols = {"t": self.t}
        for k, ax in enumerate("xyz"):
            cols[ax] = self.pos[:, k]
        for k, ax in enumerate("wxyz"):
            cols[f"q{ax}"] = self.quat[:, k]
        cols["yaw"], cols["pitch"], cols["roll"] = self.yaw, self.pitch, self.roll
        for j, n in enumerate(self.module_names):
            cols[f"{n}_angle"] = self.motor_angle[:, j]
            cols[f"{n}_speed"] = self.motor_speed[:, j]
            cols[f"{n}_torque"] = self.motor_torque[:, j]
        return cols

    def to_csv(self, path: str) -> None:
        """Write the samples as CSV (header row, SI units, ``t`` first), atomically."""
        write_csv_columns(path, self.columns())


def _angles(quat: np.ndarray):
    """z-y-x (yaw, pitch, roll) [rad] of (T, 4) quaternions (w, x, y, z), yaw and roll unwrapped."""
    w, x, y, z = quat.T
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return np.unwrap(yaw), pitch, np.unwrap(roll)


def _running_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred running mean over ``n`` samples (``x`` (T, D)); the ends use what is available."""
    if n <= 1 or len(x) < n:
        return x.copy()
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    half = n // 2
    idx = np.arange(len(x))
    lo = np.clip(idx - half, 0, len(x))
    hi = np.clip(idx - half + n, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _circle_fit(xy: np.ndarray) -> float:
    """Radius [m] of the least-squares (Kasa) circle through points (N, 2)."""
    x, y = xy[:, 0], xy[:, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    cx, cy = sol[0] / 2, sol[1] / 2
    return float(math.sqrt(max(sol[2] + cx * cx + cy * cy, 0.0)))


def initial_angles(vm: VehicleModel, mode: str) -> np.ndarray:
    """Motor angles [rad] at t = 0 (relative to each module's spec phase) for ``mode``: held modules
    in the steering mode turn to ``steering.held_phase_deg``."""
    out = np.zeros(len(vm.modules))
    if mode == "steer":
        for k, mod in enumerate(vm.modules):
            if not mod.mount.steer:
                out[k] = math.radians(vm.spec.held_phase_deg - mod.mount.phase_deg)
    return out


def running_modules(vm: VehicleModel, mode: str) -> list:
    if mode == "straight":
        return [True] * len(vm.modules)
    if mode == "steer":
        run = [bool(m.mount.steer) for m in vm.modules]
        if not any(run):
            raise SpecError("modules", "the steering mode needs at least one module with steer = true")
        return run
    return [False] * len(vm.modules)


def prepare_run(vm: VehicleModel, mode: str, fraction: float):
    """(model to step (gravcomp in the kernel), FluidForces, initial motor angles, running flags,
    ctrl targets (K,), balance dict) for a run in ``mode`` at ``fraction`` of omega_max."""
    if mode not in MODES:
        raise InputError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    running = running_modules(vm, mode)
    q0 = initial_angles(vm, mode)
    if np.any(q0 != 0):
        model, bal = compile_balanced(vm, q0)
    else:
        model, bal = vm.model, vm.balance
    coeffs = module_coefficients(vm, fraction, running)
    fe = fluid_elements(vm, model, coeffs, bal, take_gravcomp=True)
    m = copy.deepcopy(model)
    m.body_gravcomp[:] = 0.0                      # carried by the kernel (hydro.runtime's scheme)
    m.opt.timestep = vm.timestep
    targets = np.zeros(len(vm.modules))
    kp, kv = vm.spec.hold_kp, vm.spec.hold_kv
    for k, (mod, on) in enumerate(zip(vm.modules, running)):
        a = mod.actuator
        if on:
            targets[k] = flagellum.motor_speed(fraction, mod.mount.direction)
        else:
            # the wheel-mode servo becomes a position servo at its at-rest angle: it holds the hook
            m.actuator_gainprm[a, :] = 0.0
            m.actuator_biasprm[a, :] = 0.0
            m.actuator_gainprm[a, 0] = kp
            m.actuator_biasprm[a, 1] = -kp
            m.actuator_biasprm[a, 2] = -kv
            targets[k] = q0[k]
    return m, forces_for(m, fe), q0, running, targets, bal


def run(vehicle: VehicleModel, mode: str = "straight", duration: float | None = None, fraction: float = 1.0, *,
        settle: float | None = None, sample_rate: float | None = None) -> VehicleRun:
    """Simulate the vehicle from rest at the world origin in ``mode`` for ``duration`` [s].

    ``fraction``: motor speed / (51 r/min) of the running modules (Table II covers 0.75-1.00; in
    "hold" it only picks the C_D of the still filaments). ``settle`` [s]: the start-up left out of
    the metrics (default: the spec's, or half the run if that leaves less than one motor turn).

    Raises:
        SimulationDiverged: NaN, a MuJoCo warning, a reset or runaway speeds (naming the time).
    """
    vm = vehicle
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction) and fraction > 0):
        raise InputError(f"fraction: must be a positive number, got {fraction!r}")
    duration = vm.spec.duration if duration is None else duration
    if not (duration > 0 and math.isfinite(duration)):
        raise InputError(f"duration: must be a positive number of seconds, got {duration}")
    sample_rate = vm.spec.sample_rate if sample_rate is None else sample_rate
    if not (sample_rate > 0 and math.isfinite(sample_rate)):
        raise InputError(f"sample_rate: must be positive, got {sample_rate}")
    m, forces, q0, running, targets, bal = prepare_run(vm, mode, fraction)
    dt = m.opt.timestep
    every = max(1, int(round(1.0 / (sample_rate * dt))))
    n_steps = int(round(duration / dt))
    n_samples = n_steps // every + 1
    K = len(vm.modules)
    qadr = np.array([mod.motor_qadr for mod in vm.modules])
    dadr = np.array([mod.motor_dof for mod in vm.modules])
    acts = np.array([mod.actuator for mod in vm.modules])
    d = mujoco.MjData(m)
    d.qpos[qadr] = q0
    d.ctrl[acts] = targets
    t = np.zeros(n_samples)
    qp = np.zeros((n_samples, 7))
    ma, msp, mt = (np.zeros((n_samples, K)) for _ in range(3))
    warn_idx = [getattr(mujoco.mjtWarning, w) for w in _WARNINGS]
    messages = []

    def check(t_now):
        for w in warn_idx:
            if d.warning[w].number > 0:
                text = messages[-1].split(". The simulation")[0].strip() if messages else ""
                raise SimulationDiverged(t_now, f"{mujoco.mjtWarning(w).name}: {text}".rstrip(": "),
                                         "try a smaller simulation.timestep")
        if not math.isfinite(float(d.qpos.sum()) + float(d.qvel.sum())):
            raise SimulationDiverged(t_now, "NaN in the state", "try a smaller simulation.timestep")
        if float(np.abs(d.qvel).max()) > _MAX_SPEED:
            raise SimulationDiverged(t_now, f"speed above {_MAX_SPEED:g} (energy blow-up)",
                                     "try a smaller simulation.timestep")

    def record(i):
        t[i] = d.time
        qp[i] = d.qpos[:7]
        ma[i] = d.qpos[qadr]
        msp[i] = d.qvel[dadr]
        mt[i] = d.actuator_force[acts]

    previous_warning = mujoco.get_mju_user_warning()
    wall0 = time.perf_counter()
    mujoco.set_mju_user_warning(messages.append)
    try:
        with hydro.installed(forces):
            mujoco.mj_forward(m, d)
            check(0.0)
            record(0)
            k = 1
            done = 0
            while done < n_steps:
                n = min(every, n_steps - done)
                t_before = d.time
                mujoco.mj_step(m, d, n)
                done += n
                if d.time < t_before:
                    check(t_before)
                    raise SimulationDiverged(t_before, "MuJoCo reset the simulation", "try a smaller timestep")
                check(d.time)
                if n == every and k < n_samples:
                    record(k)
                    k += 1
    finally:
        mujoco.set_mju_user_warning(previous_warning)
    wall = time.perf_counter() - wall0
    t, qp, ma, msp, mt = t[:k], qp[:k], ma[:k], msp[:k], mt[:k]
    return _metrics(vm, mode, fraction, running, q0, targets, t, qp, ma, msp, mt, settle, wall, bal, dt)


def _metrics(vm, mode, fraction, running, q0, targets, t, qp, ma, msp, mt, settle, wall, bal, dt) -> VehicleRun:
    pos, quat = qp[:, :3], qp[:, 3:7]
    yaw, pitch, roll = _angles(quat)
    freq = fraction * flagellum.OMEGA_MAX / (2 * math.pi)
    T = float(t[-1])
    start = vm.spec.settle if settle is None else float(settle)
    if start + 1.0 / freq > T:
        start = T / 2
    if T - start >= 1.0 / freq:
        t0, t1, turns = metrics.cycle_window(t, freq, start)
    else:
        t0, t1, turns = start, T, 0
    window = (t0, t1)
    fit = metrics.mean_speed(t, pos, window)
    f0 = np.array([math.cos(yaw[0]), math.sin(yaw[0]), 0.0])
    l0 = np.array([-f0[1], f0[0], 0.0])
    v = fit.velocity
    turn_rate = float(metrics.mean_speed(t, yaw, window).velocity[0])
    roll_rate = float(metrics.mean_speed(t, roll, window).velocity[0])
    pitch_rate = float(metrics.mean_speed(t, pitch, window).velocity[0])
    per_turn = max(1, int(round(1.0 / (freq * max(t[1] - t[0], 1e-12))))) if len(t) > 1 else 1
    smooth = _running_mean(pos, per_turn)
    path_length = float(np.sum(np.linalg.norm(np.diff(smooth, axis=0), axis=1)))
    mask = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    sw = smooth[mask]
    v_path = float(np.sum(np.linalg.norm(np.diff(sw[:, :2], axis=0), axis=1))) / max(t1 - t0, 1e-12)
    turn_radius = v_path / abs(turn_rate) if abs(turn_rate) > 1e-12 else math.inf
    swept = abs(float(yaw[mask][-1] - yaw[mask][0])) if mask.sum() > 1 else 0.0
    turn_radius_fit = _circle_fit(sw[:, :2]) if swept >= math.pi / 2 else math.nan
    # tilt: angle of the shell's z axis from the world's
    w, x, y, _ = quat.T
    cos_tilt = 1 - 2 * (x * x + y * y)
    max_tilt = float(np.max(np.arccos(np.clip(cos_tilt, -1, 1))))
    held = [k for k, on in enumerate(running) if not on]
    hold_error = float(np.max(np.abs(ma[:, held] - targets[held]))) if held else 0.0
    dist = float(np.linalg.norm((pos[-1] - pos[0])[:2]))
    links = vm.module_spec.segments[flagellum.filament_index(vm.module_spec)].links
    axes = np.array([mm.frame[:, 0] for mm in vm.modules])
    reaction = -mt @ axes
    return VehicleRun(mode=mode, fraction=float(fraction), module_names=[mm.mount.name for mm in vm.modules],
                      running=list(running), t=t, pos=pos, quat=quat, yaw=yaw, pitch=pitch, roll=roll,
                      motor_angle=ma, motor_speed=msp, motor_torque=mt, reaction_torque=reaction,
                      mean_reaction_torque=reaction[mask].mean(axis=0), window=window, turns=int(turns),
                      velocity=v, speed=fit.speed, speed_stderr=float(np.linalg.norm(fit.stderr)),
                      forward_speed=float(v @ f0), lateral_speed=float(v @ l0), vertical_speed=float(v[2]),
                      average_speed=dist / T if T > 0 else 0.0, path_length=path_length, turn_rate=turn_rate,
                      turn_radius=turn_radius, turn_radius_fit=turn_radius_fit, roll_rate=roll_rate,
                      pitch_rate=pitch_rate, max_tilt=max_tilt, hold_error=hold_error, wall_time=wall,
                      meta={"timestep": dt, "links": links,
                            "shell_mass": bal["mass"], "shell_com_x": float(bal["com"][0]),
                            "shell_com_z": float(bal["com"][2]), "vehicle_mass": bal["vehicle_mass"],
                            "spec": vm.spec.name})


# --------------------------------------------------------------------------------------------------
# Plot

def plot_trajectory(runs, path: str, title: str = "") -> None:
    """Top view (world x-y) of the shell's path for one or more runs, with heading arrows; PNG,
    written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if isinstance(runs, VehicleRun):
        runs = [runs]
    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    for i, r in enumerate(runs):
        c = plt.cm.tab10(i % 10)
        lab = f"{r.mode} ({r.fraction:g} x omega_max): {r.speed * 100:.2f} cm/s"
        if r.mode == "steer":
            lab += f", {math.degrees(r.turn_rate):+.2f} deg/s"
        ax.plot(r.pos[:, 0] * 100, r.pos[:, 1] * 100, "-", color=c, lw=1.2, label=lab)
        n_arrows = 12
        idx = np.unique(np.linspace(0, len(r.t) - 1, n_arrows).astype(int))
        span = max(np.ptp(r.pos[:, 0]), np.ptp(r.pos[:, 1]), 0.05) * 100
        L = 0.06 * span
        ax.quiver(r.pos[idx, 0] * 100, r.pos[idx, 1] * 100, L * np.cos(r.yaw[idx]), L * np.sin(r.yaw[idx]),
                  color=c, angles="xy", scale_units="xy", scale=1, width=0.004)
        ax.plot(r.pos[0, 0] * 100, r.pos[0, 1] * 100, "o", color=c, ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "vehicle path (top view; arrows: heading)", fontsize=10)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


# --------------------------------------------------------------------------------------------------
# Command line

def add_vehicle_arguments(parser) -> None:
    """Arguments of ``prb-swim flagellum vehicle`` on its (sub)parser."""
    parser.add_argument("spec", help="vehicle spec (TOML), e.g. models/flagellum_vehicle.toml")
    parser.add_argument("--mode", choices=MODES, default="straight",
                        help="straight: all four motors; steer: the steer = true modules, the others held; "
                             "hold: every motor held")
    parser.add_argument("--duration", type=float, help="simulated time [s] (default: simulation.duration)")
    parser.add_argument("--fraction", type=float, default=1.0, help="motor speed / (51 r/min) (default 1.0)")
    parser.add_argument("--settle", type=float, help="start-up left out of the metrics [s] (default: the spec's)")
    parser.add_argument("--out", help="write the run (CSV: t, shell position, attitude, motor angles and torques)")
    parser.add_argument("--plot", help="PNG: top view of the path with heading arrows")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="vehicle spec override, e.g. filament_links=6 (repeatable)")


def run_vehicle_cli(args) -> int:
    """``prb-swim flagellum vehicle``: run, print the speed (and turn rate and radius), write outputs."""
    check_output_dirs(args.out, args.plot)
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError(f"--duration: must be a positive number of seconds, got {args.duration}")
    if args.settle is not None and not (args.settle >= 0 and math.isfinite(args.settle)):
        raise InputError(f"--settle: must be a non-negative number of seconds, got {args.settle}")
    vm = build_vehicle(args.spec, args.set)
    r = run(vm, args.mode, args.duration, args.fraction, settle=args.settle)
    print(f"{vm.spec.name}: {r.mode} at {r.fraction:g} x 51 r/min, {len(vm.modules)} modules x "
          f"{r.meta['links']} filament links, dt {r.meta['timestep']:g} s, {r.t[-1]:g} s simulated in "
          f"{r.wall_time:.1f} s")
    print(f"  mean speed {r.speed * 100:.3f} cm/s (+- {r.speed_stderr * 100:.3f};"
          f" forward {r.forward_speed * 100:+.3f},"
          f" lateral {r.lateral_speed * 100:+.3f}, vertical {r.vertical_speed * 100:+.3f}) over"
          f" {r.window[0]:.2f}-{r.window[1]:.2f} s; distance / time {r.average_speed * 100:.3f} cm/s;"
          f" path {r.path_length * 100:.1f} cm")
    print(f"  roll rate {math.degrees(r.roll_rate):+.3f} deg/s, pitch rate {math.degrees(r.pitch_rate):+.3f} deg/s,"
          f" max tilt {math.degrees(r.max_tilt):.2f} deg")
    if r.mode == "steer":
        fit = "" if math.isnan(r.turn_radius_fit) else f" (circle fit {r.turn_radius_fit * 100:.1f} cm)"
        side = "left" if r.turn_rate > 0 else "right"
        run_side = "left" if sum(m.position[1] for m, on in zip(vm.modules, r.running) if on) > 0 else "right"
        print(f"  turn rate {math.degrees(r.turn_rate):+.3f} deg/s (turning {side}; the running modules are on"
              f" the {run_side}), radius"
              f" {r.turn_radius * 100:.1f} cm{fit}; held motors within {math.degrees(r.hold_error):.3g} deg")
    if args.out:
        r.to_csv(args.out)
    if args.plot:
        plot_trajectory([r], args.plot, title=f"{vm.spec.name}: {r.mode}")
    return 0
