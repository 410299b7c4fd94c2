"""The four-flagella vehicle of 001 Sec. VI: a free-floating shell carrying four flagellar modules.

Spec: ``models/flagellum_vehicle.toml`` (strict TOML, every key documented there; parsed by
:mod:`prb_swim.systems.flagellum.vehicle_spec`, whose names this module re-exports): the shell (an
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
import re
import time
import types
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.tables import write_table
from prb_swim.engine import hydro, metrics
from prb_swim.engine.build import compile_spec, RodModel, build, mjcf_header, physical_inertia, spec_xml
from prb_swim.engine.geometry import prolate_added_mass
from prb_swim.engine.spec import Spec, load_spec, parse_spec
from prb_swim.engine.stability import stable_timestep
from prb_swim.engine.stepping import advance, guarded
from prb_swim.systems.flagellum import module as flagellum
from prb_swim.systems.flagellum.vehicle_spec import (SPEC_PATH, ModuleMount, ShellSpec, VehicleSpec, default_spec,
                                                     is_vehicle_spec, load_vehicle, parse_vehicle)

__all__ = ["MODES", "SPEC_PATH", "default_spec", "ShellSpec", "ModuleMount", "VehicleSpec", "parse_vehicle",
           "load_vehicle", "mount_frame", "ModuleInfo", "is_vehicle_spec", "VehicleModel", "build_vehicle",
           "balance", "compile_balanced", "shell_element", "module_coefficients", "fluid_elements",
           "forces_for", "PROTOCOL_RUN", "PROTOCOL_DISTANCE", "VehicleRun", "initial_angles", "running_modules", "prepare_run", "start_data",
           "run", "run_states"]

MODES = ("straight", "steer", "hold")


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
        """The MJCF (no ``<frame>``: each module's chain is placed by its ``rod_base`` pose, so
        dm_control's parser reads it), headed by :func:`prb_swim.engine.build.mjcf_header`."""
        xml = "\n".join(ln for ln in spec_xml(self.mjspec).split("\n")
                        if not _IDENTITY_FRAME.fullmatch(ln.strip()))
        return mjcf_header(self.spec.name, self.module_spec.fluid.model, self.spec.source,
                           builder="prb_swim.systems.flagellum.vehicle.build_vehicle") + xml

    def fluid_runtime(self, mode: str = "straight", fraction: float = 1.0):
        """(MjModel to step, :class:`~prb_swim.engine.hydro.FluidForces`) of a run in ``mode`` at
        ``fraction`` of omega_max (:func:`prepare_run`): what :func:`prb_swim.fluid` installs."""
        m, forces, *_ = prepare_run(self, mode, fraction)
        return m, forces


#: The attachment frames build_vehicle leaves in the spec: identity, so dropping them from the MJCF
#: changes nothing in the compiled model.
_IDENTITY_FRAME = re.compile(r'<frame( name="[^"]*")?>|</frame>')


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


def build_vehicle(path, overrides=()) -> VehicleModel:
    """Build the vehicle of a spec (TOML path, dict or :class:`VehicleSpec`) with dotted overrides.

    The module is built once with :func:`prb_swim.engine.build.build` and its chain attached to the shell
    once per ``[[modules]]`` entry. If the timestep exceeds 0.8 of the stiffest mode's limit (2 /
    omega_max), a 1-2-5 step at or below half the limit is used instead (as flagellum.prepare).
    """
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
        # Attached through an identity frame, the chain's rod_base then placed at the mount (the
        # frame's pose composed with its own): the compiled model is the one a posed frame gives,
        # and the MJCF has no <frame> (dm_control's parser refuses them; VehicleModel.to_xml).
        f = shell.add_frame(name=f"{mnt.name}_mount")
        child = rm.mjspec.copy()
        for key in list(child.keys):             # the module's own start: the vehicle has its own key
            child.delete(key)
        b = f.attach_body(child.body("rod_base"), f"{mnt.name}_", "")
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, _mat2quat(R), np.asarray(b.quat, float))
        b.pos = list(pos + R @ np.asarray(b.pos, float))
        b.quat = list(q)
        frames.append((pos, R))
    if vs.timestep is not None:
        ms.option.timestep = vs.timestep
    model = compile_spec(ms)
    dt = float(model.opt.timestep)
    limit = stable_timestep(model, 1.0)
    if math.isfinite(limit) and dt > 0.8 * limit:
        dt = flagellum.nice_floor(0.5 * limit)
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
    # The start of the default run as keyframe "home": at rest at the origin, motors at their at-rest
    # angles (the balanced shape), commands the straight run's speeds (the balanced compile below
    # carries it into the model).
    home_ctrl = np.zeros(model.nu)
    for info in infos:
        home_ctrl[info.actuator] = flagellum.motor_speed(1.0, info.mount.direction)
    ms.add_key(name="home", time=0.0, qpos=list(model.qpos0), ctrl=list(home_ctrl))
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
        model = compile_spec(vm.mjspec)
    finally:
        if not keep:
            body.mass, body.ipos, body.inertia, body.gravcomp = saved
    return model, bal


# --------------------------------------------------------------------------------------------------
# Hydrodynamics

def shell_element(vm: VehicleModel) -> dict:
    """The shell's fluid element (001 eq. 24) at its geometric centre: quad (3, 3), rquad (6,)
    (:class:`prb_swim.engine.hydro.FluidElements`: the rotational block scaled by |w| or, with
    ``rotational_drag = "linear"``, by |v|)."""
    sh, rho = vm.spec.shell, vm.density
    A = np.array(sh.areas)
    rot = 0.5 * rho * np.array(sh.cr) * A * sh.radius ** 3
    z = np.zeros(3)
    return {"quad": 0.5 * rho * np.diag(np.array(sh.cd) * A),
            "rquad": np.concatenate([z, rot]) if sh.rotational_drag == "linear" else np.concatenate([rot, z])}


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


def forces_for(model: mujoco.MjModel, fe: hydro.FluidElements, vm: VehicleModel | None = None) -> hydro.FluidForces:
    """A :class:`prb_swim.engine.hydro.FluidForces` for a composite model (it only reads ``.model``).
    With ``vm`` it also carries every module's axial added-mass correction when the module spec
    sets ``added_mass_axial = false`` (:func:`prb_swim.engine.hydro.axial_added_mass`, bodies mapped)."""
    ff = hydro.FluidForces(types.SimpleNamespace(model=model), fe=fe)
    ax = hydro.axial_added_mass(vm.module_rm) if vm is not None else None
    if ax is not None:
        ff.axial = hydro.AxialAddedMass(model, np.concatenate([mod.body_map[ax.body] for mod in vm.modules]),
                                        np.concatenate([ax.pos] * len(vm.modules)),
                                        np.concatenate([ax.mass] * len(vm.modules)))
    return ff


# --------------------------------------------------------------------------------------------------
# Runs

#: 001 Sec. VI-A's protocol: 12 s of running from rest (motors on at 1 s, 70 cm covered at 13 s) [s]
PROTOCOL_RUN = 12.0
#: the distance 001 measured over it [m]
PROTOCOL_DISTANCE = 0.70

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
        write_table(path, self.columns())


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
    return m, forces_for(m, fe, vm), q0, running, targets, bal


def start_data(vm: VehicleModel, model: mujoco.MjModel, q0, targets) -> mujoco.MjData:
    """Fresh ``MjData`` of ``model`` (from :func:`prepare_run`) at rest at the world origin, motors at
    their initial angles ``q0`` (K,) [rad] and controls at ``targets`` (K,)."""
    d = mujoco.MjData(model)
    d.qpos[[mod.motor_qadr for mod in vm.modules]] = q0
    d.ctrl[[mod.actuator for mod in vm.modules]] = targets
    return d


def _check_run(vm: VehicleModel, duration, fraction, sample_rate):
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction) and fraction > 0):
        raise InputError(f"fraction: must be a positive number, got {fraction!r}")
    duration = vm.spec.duration if duration is None else duration
    if not (duration > 0 and math.isfinite(duration)):
        raise InputError(f"duration: must be a positive number of seconds, got {duration}")
    sample_rate = vm.spec.sample_rate if sample_rate is None else sample_rate
    if not (sample_rate > 0 and math.isfinite(sample_rate)):
        raise InputError(f"sample_rate: must be positive, got {sample_rate}")
    return duration, sample_rate


def _stepped(vm: VehicleModel, mode: str, fraction: float, duration: float, sample_rate: float, record,
             progress=None):
    """The vehicle's stepping loop on :mod:`prb_swim.engine.stepping` (its one divergence rule).

    Runs ``round(duration / dt)`` steps, calling ``record(d)`` at t = 0 (after ``mj_forward``) and
    after every whole sample interval (``round(1 / (sample_rate dt))`` steps); a last partial
    interval is stepped but not recorded. Returns (model, q0, running, targets, balance)."""
    m, forces, q0, running, targets, bal = prepare_run(vm, mode, fraction)
    dt = m.opt.timestep
    every = max(1, int(round(1.0 / (sample_rate * dt))))
    n_steps = int(round(duration / dt))
    d = start_data(vm, m, q0, targets)
    with hydro.installed(forces), guarded(m, d) as guard:
        mujoco.mj_forward(m, d)
        guard.check(0.0)
        record(d)
        done = 0
        while n_steps - done >= every:
            advance(m, d, every, guard=guard, check_every=every)
            done += every
            record(d)
            if progress is not None:
                progress(done, n_steps, "")
        if done < n_steps:
            advance(m, d, n_steps - done, guard=guard, check_every=every)
    return m, q0, running, targets, bal


def run(vehicle: VehicleModel, mode: str = "straight", duration: float | None = None, fraction: float = 1.0, *,
        settle: float | None = None, sample_rate: float | None = None, progress=None) -> VehicleRun:
    """Simulate the vehicle from rest at the world origin in ``mode`` for ``duration`` [s].

    ``fraction``: motor speed / (51 r/min) of the running modules (Table II covers 0.75-1.00; in
    "hold" it only picks the C_D of the still filaments). ``settle`` [s]: the start-up left out of
    the metrics (default: the spec's, or half the run if that leaves less than one motor turn).
    ``progress(done, total, note)``: told of the steps done after every sample (optional).

    Raises:
        SimulationDiverged: NaN, a MuJoCo warning, a reset or runaway speeds (naming the time;
            the rule of :mod:`prb_swim.engine.stepping`).
    """
    vm = vehicle
    duration, sample_rate = _check_run(vm, duration, fraction, sample_rate)
    dt = vm.timestep
    every = max(1, int(round(1.0 / (sample_rate * dt))))
    n_samples = int(round(duration / dt)) // every + 1
    K = len(vm.modules)
    qadr = np.array([mod.motor_qadr for mod in vm.modules])
    dadr = np.array([mod.motor_dof for mod in vm.modules])
    acts = np.array([mod.actuator for mod in vm.modules])
    root = int(vm.model.joint("root").qposadr[0])            # the shell's free joint: position, quaternion
    t = np.zeros(n_samples)
    qp = np.zeros((n_samples, 7))
    ma, msp, mt = (np.zeros((n_samples, K)) for _ in range(3))
    k = 0

    def record(d):
        nonlocal k
        t[k] = d.time
        qp[k] = d.qpos[root:root + 7]
        ma[k] = d.qpos[qadr]
        msp[k] = d.qvel[dadr]
        mt[k] = d.actuator_force[acts]
        k += 1

    wall0 = time.perf_counter()
    m, q0, running, targets, bal = _stepped(vm, mode, fraction, duration, sample_rate, record, progress)
    wall = time.perf_counter() - wall0
    t, qp, ma, msp, mt = t[:k], qp[:k], ma[:k], msp[:k], mt[:k]
    return _metrics(vm, mode, fraction, running, q0, targets, t, qp, ma, msp, mt, settle, wall, bal,
                    m.opt.timestep)


def run_states(vehicle: VehicleModel, mode: str = "straight", duration: float = 2.0, fraction: float = 1.0,
               sample_rate: float = 30.0) -> tuple:
    """(model, t (T,) [s], qpos (T, nq)): the full state of a :func:`run` sampled at ``sample_rate``
    [Hz] (what rendering needs; :func:`run` records the shell and the motors only). Same loop and
    divergence rule as :func:`run`."""
    duration, sample_rate = _check_run(vehicle, duration, fraction, sample_rate)
    ts, qs = [], []

    def record(d):
        ts.append(float(d.time))
        qs.append(d.qpos.copy())

    m, *_ = _stepped(vehicle, mode, fraction, duration, sample_rate, record)
    return m, np.array(ts), np.array(qs)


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
    # 001's protocol (Sec. VI-A, Fig. 17): the motors start at 1 s and the vehicle has covered 70 cm
    # at 13 s, i.e. after 12 s of running from rest; ours run from t = 0
    if T >= PROTOCOL_RUN - 1e-9:
        p12 = np.array([np.interp(PROTOCOL_RUN, t, pos[:, k]) for k in range(3)])
        protocol_distance = float(np.linalg.norm((p12 - pos[0])[:2]))
    else:
        protocol_distance = math.nan
    links = vm.module_spec.segments[flagellum.filament_index(vm.module_spec)].links
    axes = np.array([mm.frame[:, 0] for mm in vm.modules])
    reaction = -mt @ axes
    return VehicleRun(mode=mode, fraction=float(fraction), module_names=[mm.mount.name for mm in vm.modules],
                      running=list(running), t=t, pos=pos, quat=quat, yaw=yaw, pitch=pitch, roll=roll,
                      motor_angle=ma, motor_speed=msp, motor_torque=mt, reaction_torque=reaction,
                      mean_reaction_torque=reaction[mask].mean(axis=0), window=window, turns=int(turns),
                      velocity=v, speed=fit.speed, speed_stderr=float(np.linalg.norm(fit.stderr)),
                      forward_speed=metrics.forward_speed(t, pos, f0, window)[0], lateral_speed=float(v @ l0), vertical_speed=float(v[2]),
                      average_speed=dist / T if T > 0 else 0.0, path_length=path_length, turn_rate=turn_rate,
                      turn_radius=turn_radius, turn_radius_fit=turn_radius_fit, roll_rate=roll_rate,
                      pitch_rate=pitch_rate, max_tilt=max_tilt, hold_error=hold_error, wall_time=wall,
                      meta={"timestep": dt, "links": links, "protocol_distance": protocol_distance,
                            "protocol_time": PROTOCOL_RUN,
                            "shell_mass": bal["mass"], "shell_com_x": float(bal["com"][0]),
                            "shell_com_z": float(bal["com"][2]), "vehicle_mass": bal["vehicle_mass"],
                            "spec": vm.spec.name})
