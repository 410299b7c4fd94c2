"""Spec -> MJCF: the rod becomes a named chain of rigid links with torsional springs and dampers.

Tree (names are part of the contract, see README "Generated model"):

    world
      arm            (arm mount only: hinge ``arm`` about the mount's vertical axis)
        head | carriage   (a rigid head, or a point carriage for slider/gantry/hull/free mounts;
                           joints ``slide``, ``slide_x``/``slide_y`` (+ hinge ``yaw`` for a hull)
                           or free joint ``root``)
          rod_base   (the stub from s = 0 to the first joint, the whole first link under
                      ``joint_placement = "link_ends"``; hinge ``motor`` + actuator ``motor``
                      when there is a [motor]; site ``site_base``; sensors ``base_force``/``base_torque``)
            link_00  (joint(s) ``hinge_00`` or ``hinge_y_00``/``hinge_z_00``, ``twist_00``)
              link_01 ...
                link_NN  (site ``site_tip`` at the rod's end)

All joints are at qpos = 0 in the stress-free (rest-curved) shape: rest curvature is built into the
body orientations, so the springs' reference angle is zero. Inertias are explicit (integrated along
the rod, :func:`prb_swim.engine.geometry.body_inertia`); geoms are visual only (no mass, no contacts), except
that MuJoCo's native ellipsoid fluid model reads their sizes.

Buoyancy and added mass: a body that carries added mass m_a (folded into its MuJoCo mass, so the
added-mass force is implicit) and displaces volume V has ``gravcomp = (m_a + rho_w V) / (m_s + m_a)``,
so the net weight is exactly (m_s - rho_w V) g while the inertia is m_s + m_a.
"""
from __future__ import annotations

import contextlib
import math
import os
import warnings
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import SpecError
from prb_swim.core.io import atomic_write_text
from prb_swim.core.version import __version__
from prb_swim.engine.geometry import RodGeometry, body_inertia, discretise, prolate_added_mass
from prb_swim.engine.spec import INTEGRATORS, Spec, load_spec

_Y90 = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # turns a geom's z axis onto x
_TINY_MASS = 1e-6
_TINY_INERTIA = 1e-12


@dataclass
class RodModel:
    """A compiled model and everything needed to interpret it.

    Attributes:
        spec: the validated spec.  geometry: joint positions and springs.
        model: the compiled ``mujoco.MjModel``.  mjspec: the ``mujoco.MjSpec`` it came from.
        body_names: rod bodies, ``["rod_base", "link_00", ...]`` (N + 1).
        joint_names: the rod's joints in qpos order (bending, then twist, per joint).
        inertias: per rod body, :class:`BodyInertia` as built (N + 1).
        head_added_mass: (k_axial, k_lateral, k_rot) of the head, or None.
        buoyancy: list of (body name, rho_w V [kg], local vector com -> centre of buoyancy [m]).
    """

    spec: Spec
    geometry: RodGeometry
    model: mujoco.MjModel
    mjspec: mujoco.MjSpec
    body_names: list
    joint_names: list
    inertias: list
    head_added_mass: tuple | None = None
    buoyancy: list = field(default_factory=list)

    def body_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)

    def joint_qpos(self) -> np.ndarray:
        """qpos addresses of the rod joints, shape (n_joints,)."""
        return np.array([self.model.joint(n).qposadr[0] for n in self.joint_names], int)

    def joint_dof(self) -> np.ndarray:
        return np.array([self.model.joint(n).dofadr[0] for n in self.joint_names], int)

    def to_xml(self) -> str:
        """The MJCF, headed by a comment naming the forces that live outside it (:func:`mjcf_header`)."""
        return mjcf_header(self.spec.name, self.spec.fluid.model, self.spec.source) + spec_xml(self.mjspec)


#: Passive callbacks a compile need not lift: they act only on the MjData registered with them (the
#: compiler's own is not), so other threads may keep stepping under them meanwhile
#: (:mod:`prb_swim.engine.native` registers its compiled callback here).
SAFE_CALLBACKS: list = []


@contextlib.contextmanager
def _callback_lifted():
    """No Python passive callback installed in the block (the compiler's forward pass breaks under
    one: mujoco#1376); a callback of :data:`SAFE_CALLBACKS` stays, so a compile in one thread does not
    take the forces away from a simulation stepping in another."""
    previous = mujoco.get_mjcb_passive()
    lift = previous is not None and not any(previous is c for c in SAFE_CALLBACKS)
    if lift:
        mujoco.set_mjcb_passive(None)
    try:
        yield
    finally:
        if lift:
            mujoco.set_mjcb_passive(previous)


def spec_xml(ms: mujoco.MjSpec) -> str:
    """``ms.to_xml()`` with any Python passive callback lifted meanwhile (writing compiles, and the
    compiler's forward pass breaks under one: mujoco#1376), e.g. inside :func:`prb_swim.fluid`."""
    with _callback_lifted():
        return ms.to_xml()


def mjcf_header(name: str, fluid_model: str, source: str = "", builder: str = "prb_swim.build") -> str:
    """The comment heading a written MJCF: its start (keyframe ``home``) and, for the callback fluid
    models ("drag", "stokes"), that the fluid forces are not in the file and how to get them
    (:func:`prb_swim.engine.fluid.fluid`)."""
    spec = os.path.basename(source) if source else "SPEC.toml"
    lines = [f'prb_swim {__version__} model "{name}" (fluid model "{fluid_model}").',
             'Start from keyframe "home": mujoco.mj_resetDataKeyframe(m, d, m.key("home").id).']
    if fluid_model in ("drag", "stokes"):
        lines += ["Forces NOT in this file: the fluid forces (drag, lift, Stokes drag on the rod, head and tip;",
                  "the righting couple of an off-centre head) are prb_swim's passive-force callback",
                  "(mjcb_passive). Stepped without it the model moves as in vacuum; buoyancy and added mass",
                  "ARE here (body gravcomp, masses). To step it with the fluid in your own loop:",
                  f'    rm = {builder}("{spec}")',
                  "    with prb_swim.fluid(rm) as m:     # m: the MjModel to step (it may differ from rm.model)",
                  "        d = mujoco.MjData(m)",
                  '        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)',
                  "        mujoco.mj_step(m, d)          # or dm_control Physics, mujoco.viewer.launch_passive",
                  "or open it with the forces on: prb-swim view SPEC."]
    elif fluid_model == "mujoco":
        lines.append("The fluid is MuJoCo's own model (option density, viscosity): every force is in this file.")
    else:
        lines.append("No fluid: every force is in this file.")
    return "<!--\n" + "".join(f"  {ln}\n" for ln in lines) + "-->\n"


def _quat_yz(ay: float, az: float) -> np.ndarray:
    """Quaternion of the rest rotation ``exp([0, ay, az])``: a turn by hypot(ay, az) about (0, ay, az) [rad].

    This is the exact rotation of one element of a rod with constant curvature vector (0, k_y, k_z)
    (a circle). Composing a turn about y with one about the new z instead adds a spurious twist
    ay * az / 2 per joint, so a doubly curved rest shape became a helix converging only as 1/N.
    """
    ang = math.hypot(ay, az)
    if ang == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    out = np.zeros(4)
    mujoco.mju_axisAngle2Quat(out, np.array([0.0, ay / ang, az / ang]), ang)
    return out


def _quat_mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, float))
    return out.reshape(3, 3)


def _euler_quat(euler_deg) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_euler2Quat(out, np.radians(np.asarray(euler_deg, float)), "xyz")
    return out


def physical_inertia(inertia, keep=(True, True, True)) -> np.ndarray:
    """Make diagonal moments (3,) satisfy the triangle inequality, changing only axes not in ``keep``.

    Added mass is not a rigid body's inertia and can break A + B >= C (a strip's broadside added
    inertia about y dwarfs I_x + I_z; its own-axis added inertia dwarfs both). MuJoCo refuses such
    bodies, so the moments about axes that no joint of the body excites are raised (or, for a
    violating axis that is itself free, lowered) just enough.
    """
    i = np.maximum(np.asarray(inertia, float), _TINY_INERTIA).copy()
    margin = 1e-4  # relative: survives MJCF's 6-digit numbers (a thin lamina sits exactly on A + B = C)
    for _ in range(3):
        for c in range(3):
            a, b = [k for k in range(3) if k != c]
            deficit = i[c] - (i[a] + i[b]) * (1 - margin)
            if deficit <= 0:
                continue
            if not keep[c] and keep[a] and keep[b]:
                i[c] = (i[a] + i[b]) * (1 - margin)
            else:
                free = [k for k in (a, b) if not keep[k]] or [min((a, b), key=lambda k: i[k])]
                i[free[0]] += deficit / (1 - margin) * (1 + margin)
    return i


def _set_inertial(body, mass: float, com, inertia, keep=(True, True, True)) -> None:
    body.explicitinertial = True
    body.mass = max(float(mass), _TINY_MASS)
    body.ipos = np.asarray(com, float)
    body.inertia = physical_inertia(inertia, keep)


def _visual(body, kind, size, pos=(0, 0, 0), quat=(1, 0, 0, 0), rgba=(0.2, 0.5, 0.8, 1.0), name=None,
            ellipsoid=False):
    g = body.add_geom(type=kind, size=list(size) + [0.0] * (3 - len(size)), pos=list(pos), quat=list(quat),
                      rgba=list(rgba), contype=0, conaffinity=0, density=0.0, group=1)
    if name:
        g.name = name
    if ellipsoid:
        g.fluid_ellipsoid = 1.0
    return g


def _head_geom(body, head, ellipsoid):
    a, b, c = head.semi_axes
    rgba = (0.7, 0.7, 0.7, 1.0)
    if head.shape == "sphere":
        return _visual(body, mujoco.mjtGeom.mjGEOM_SPHERE, [a], rgba=rgba, name="head_geom", ellipsoid=ellipsoid)
    if head.shape == "ellipsoid":
        return _visual(body, mujoco.mjtGeom.mjGEOM_ELLIPSOID, [a, b, c], rgba=rgba, name="head_geom",
                       ellipsoid=ellipsoid)
    if head.shape == "cylinder":
        return _visual(body, mujoco.mjtGeom.mjGEOM_CYLINDER, [b, a], quat=_Y90, rgba=rgba, name="head_geom",
                       ellipsoid=ellipsoid)
    return _visual(body, mujoco.mjtGeom.mjGEOM_BOX, [a, b, c], rgba=rgba, name="head_geom", ellipsoid=ellipsoid)


def head_inertia(head) -> np.ndarray:
    """Diagonal inertia [kg m^2] of a uniform solid head about its com (or the spec's values)."""
    if head.inertia is not None:
        return np.array(head.inertia, float)
    a, b, c = head.semi_axes
    m = head.mass
    if head.shape in ("ellipsoid", "sphere"):
        return m / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    if head.shape == "cylinder":
        r2, l2 = b * b, (2 * a) ** 2
        return m * np.array([r2 / 2, r2 / 4 + l2 / 12, r2 / 4 + l2 / 12])
    return m / 3 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def _check(spec: Spec) -> None:
    f = spec.fluid
    if f.model == "mujoco" and f.added_mass:
        raise SpecError("environment.fluid.added_mass",
                        "MuJoCo's native fluid model cannot carry our added mass: both paths would act on "
                        "the same bodies (use model = \"drag\" for added mass)")
    if spec.mount.type == "hinge" and spec.motor is None:
        raise SpecError("motor", "a hinge mount needs a [motor] table")
    ini = spec.simulation.initial_joint_angles
    if ini is not None:
        cut = 1 if spec.joint_placement == "link_ends" else 0     # link_ends: a joint between neighbours only
        nj = sum((s.links - cut) * ((2 if s.bending == "spatial" else 1) + (1 if s.torsion else 0))
                 for s in spec.segments)
        if len(ini) != nj:
            raise SpecError("simulation.initial_joint_angles", f"needs {nj} angles, got {len(ini)}")


def build(spec_or_path, overrides=(), home=None) -> RodModel:
    """Build and compile the MuJoCo model of a spec (a :class:`Spec`, a TOML path or a dict).

    The model carries its starting state as keyframe ``home`` (see :func:`home_state`); ``home``, a
    ``{joint name: qpos value [rad or m]}`` mapping, overrides single joints of it (the spine puts
    its computed rest shape there)."""
    spec = load_spec(spec_or_path, overrides)
    _check(spec)
    geo = discretise(spec)
    fluid = spec.fluid
    rho_w = fluid.density if fluid.model != "none" else 0.0
    use_added = fluid.model in ("drag", "stokes") and fluid.added_mass and rho_w > 0
    native = fluid.model == "mujoco"
    ellipsoid = native and fluid.shape == "ellipsoid"

    ms = mujoco.MjSpec()
    ms.modelname = spec.name
    ms.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    ms.compiler.autolimits = True
    opt = ms.option
    opt.timestep = spec.simulation.timestep
    opt.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[spec.simulation.integrator])
    opt.gravity = np.array(spec.gravity, float)
    if native:
        opt.density = fluid.density
        opt.viscosity = fluid.viscosity
    ms.visual.global_.offwidth = 1280
    ms.visual.global_.offheight = 720
    ms.stat.extent = max(spec.length, 0.05)

    world = ms.worldbody
    world.add_light(name="light", pos=[0, 0, 2 + spec.length], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    mount = spec.mount
    buoy = []
    parent = world
    top_pos = np.array(mount.pos, float)
    top_quat = _euler_quat(mount.euler_deg)
    if mount.type == "arm":
        # the arm turns about the world's vertical through `pos`; `euler_deg` orients what it carries
        arm = world.add_body(name="arm", pos=top_pos)
        j = arm.add_joint(name="arm", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        j.damping = _dampvec(j, mount.damping)
        _friction(j, mount.frictionloss, spec.simulation.timestep)
        inertia = max(mount.inertia, _TINY_INERTIA)
        _set_inertial(arm, _TINY_MASS, [0, 0, 0], [inertia, inertia, inertia])
        _visual(arm, mujoco.mjtGeom.mjGEOM_CAPSULE, [0.002, mount.radius / 2], pos=[mount.radius / 2, 0, 0],
                quat=_Y90, rgba=(0.4, 0.4, 0.4, 1), name="arm_geom")
        parent = arm
        top_pos = np.array([mount.radius, 0.0, 0.0])

    head = spec.head
    head_k = None
    carrier = None
    if head is not None or mount.type in ("slider", "gantry", "free", "hull"):
        name = "head" if head is not None else "carriage"
        carrier = parent.add_body(name=name, pos=top_pos, quat=top_quat)
        # Slides are along world axes whatever way the carried body is turned (joint axes are in
        # the body frame, so rotate them back).
        to_local = _quat_mat(top_quat).T
        if mount.type == "slider":
            j = carrier.add_joint(name="slide", type=mujoco.mjtJoint.mjJNT_SLIDE,
                                  axis=list(to_local @ (np.asarray(mount.axis) / np.linalg.norm(mount.axis))))
            j.damping = _dampvec(j, mount.damping)
            _friction(j, mount.frictionloss, spec.simulation.timestep)
        elif mount.type in ("gantry", "hull"):
            for nm, ax in (("slide_x", [1.0, 0, 0]), ("slide_y", [0, 1.0, 0])):
                j = carrier.add_joint(name=nm, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(to_local @ ax))
                j.damping = _dampvec(j, mount.damping)
                _friction(j, mount.frictionloss, spec.simulation.timestep)
            if mount.type == "hull":
                # a floating hull: free in the horizontal plane and in heading (world z), holding
                # heave, pitch and roll (001 Sec. V-B: the hull takes the motor's roll reaction)
                j = carrier.add_joint(name="yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(to_local @ [0, 0, 1.0]))
        elif mount.type == "free":
            carrier.add_freejoint(name="root")
        if head is not None:
            m_s = head.mass
            inertia = head_inertia(head)
            vol = head.volume
            m_add = 0.0
            if use_added:
                a, b, c = head.semi_axes
                head_k = prolate_added_mass(a, 0.5 * (b + c))
                m_add = head_k[1] * rho_w * vol
                inertia = inertia + np.array([0.0, 1.0, 1.0]) * head_k[2] * rho_w * vol
            _set_inertial(carrier, m_s + m_add, head.com, inertia)
            _head_geom(carrier, head, ellipsoid)
            if rho_w > 0 and fluid.model != "none":
                carrier.gravcomp = (m_add + rho_w * vol) / (m_s + m_add)
                buoy.append((name, rho_w * vol, -np.array(head.com, float)))
        else:
            _set_inertial(carrier, mount.mass, [0, 0, 0], [_TINY_INERTIA] * 3)
            _visual(carrier, mujoco.mjtGeom.mjGEOM_SPHERE, [0.003], rgba=(0.6, 0.6, 0.6, 1), name="carriage_geom")
        parent = carrier
        base_pos = np.array([head.semi_axes[0] if head is not None else 0.0, 0.0, 0.0])
        base_quat = np.array([1.0, 0, 0, 0])
    else:
        base_pos, base_quat = top_pos, top_quat

    rod_base = parent.add_body(name="rod_base", pos=base_pos, quat=base_quat)
    if spec.motor is not None:
        mot = spec.motor
        j = rod_base.add_joint(name="motor", type=mujoco.mjtJoint.mjJNT_HINGE,
                               axis=list(np.asarray(mot.axis) / np.linalg.norm(mot.axis)))
        j.armature = mot.armature
        j.damping = _dampvec(j, mot.damping)
        act = ms.add_actuator(name="motor", target="motor", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        if mot.control == "position":
            act.set_to_position(kp=mot.kp, kv=mot.kv)
        elif mot.control == "velocity":
            act.set_to_velocity(kv=mot.kv)
        else:
            act.set_to_motor()
        if mot.torque_limit > 0:
            act.forcelimited = True
            act.forcerange = [-mot.torque_limit, mot.torque_limit]
    rod_base.add_site(name="site_base", size=[0.002, 0, 0], rgba=[1, 0.2, 0.2, 1])

    bodies = [rod_base]
    n = len(geo.s_joint)
    width = max(2, len(str(n - 1)))
    joint_names = []
    prev_s = 0.0
    body = rod_base
    for i in range(n):
        rel = geo.s_joint[i] - prev_s
        body = body.add_body(name=f"link_{i:0{width}d}", pos=[rel, 0, 0],
                             quat=list(_quat_yz(*geo.rest_angle[i])))
        seg = spec.segments[geo.segment_of_joint[i]]
        axes = []
        if seg.bending == "spatial":
            axes = [(f"hinge_y_{i:0{width}d}", [0, 1, 0], geo.k_bend[i, 0], geo.damping[i]),
                    (f"hinge_z_{i:0{width}d}", [0, 0, 1], geo.k_bend[i, 1], geo.damping[i])]
        elif seg.bending_axis == "y":
            axes = [(f"hinge_{i:0{width}d}", [0, 1, 0], geo.k_bend[i, 0], geo.damping[i])]
        else:
            axes = [(f"hinge_{i:0{width}d}", [0, 0, 1], geo.k_bend[i, 1], geo.damping[i])]
        if seg.torsion:
            axes.append((f"twist_{i:0{width}d}", [1, 0, 0], geo.k_twist[i], geo.twist_damping[i]))
        for nm, ax, k, c in axes:
            j = body.add_joint(name=nm, type=mujoco.mjtJoint.mjJNT_HINGE, axis=ax)
            j.stiffness = _dampvec(j, k, "stiffness")
            j.damping = _dampvec(j, c)
            joint_names.append(nm)
        bodies.append(body)
        prev_s = geo.s_joint[i]
    body.add_site(name="site_tip", pos=[geo.length - geo.s_joint[-1], 0, 0], size=[0.002, 0, 0],
                  rgba=[0.2, 1, 0.2, 1])
    if spec.tip is not None:
        _visual(body, mujoco.mjtGeom.mjGEOM_SPHERE, [spec.tip.radius], pos=[geo.length - geo.s_joint[-1], 0, 0],
                rgba=(0.8, 0.4, 0.2, 1.0), name="tip_sphere", ellipsoid=ellipsoid)

    inertias = []
    for b_idx, b in enumerate(bodies):
        bi = body_inertia(spec, geo, b_idx, fluid_density=rho_w, added_mass=use_added,
                          added_mass_coefficient=fluid.added_mass_coefficient)
        inertias.append(bi)
        seg = spec.segments[geo.segment_of_joint[max(b_idx - 1, 0)]]
        keep = (seg.torsion, seg.bending == "spatial" or seg.bending_axis == "y",
                seg.bending == "spatial" or seg.bending_axis == "z")
        if spec.motor is not None and b_idx == 0:
            keep = (True, True, True)
        _set_inertial(b, bi.mass, bi.com, bi.inertia, keep)
        if rho_w > 0:
            b.gravcomp = (bi.added_mass + rho_w * bi.volume) / bi.mass
        x0 = geo.s_body_start[b_idx]
        for p in geo.body_pieces[b_idx]:
            seg = spec.segments[p.segment]
            sec = seg.section
            half = 0.5 * (p.b - p.a)
            mid = 0.5 * (p.a + p.b)
            pos = [mid - x0, 0.0, 0.0]
            if sec.shape == "circle":
                u = (mid - geo.segment_start[p.segment]) / seg.length
                r = float(sec.diameter(u)) / 2
                _visual(b, mujoco.mjtGeom.mjGEOM_CYLINDER, [r, half], pos=pos, quat=_Y90, ellipsoid=ellipsoid)
            else:
                _visual(b, mujoco.mjtGeom.mjGEOM_BOX, [half, sec.width / 2, sec.thickness / 2], pos=pos,
                        ellipsoid=ellipsoid)

    section_equalities(ms, spec, geo, joint_names)
    lc = spec.length_constraint
    if lc is not None:
        tendon = ms.add_tendon(name="length_constraint", rgba=[0.9, 0.6, 0.1, 1.0], width=0.001)
        tendon.wrap_site("site_base")
        tendon.wrap_site("site_tip")
        if lc.anchor == "holder":
            # The bar is rigid with the rod's holder, along the rod's x axis at qpos = 0: pin the tip
            # to its far end (the tendon stays, for the constraint_length sensor).
            end = np.asarray(base_pos, float) + _quat_mat(base_quat)[:, 0] * lc.length
            parent.add_site(name="constraint_anchor", pos=list(end), size=[0.002, 0, 0], rgba=[0.9, 0.6, 0.1, 1])
            eq = ms.add_equality(name="length_constraint", type=mujoco.mjtEq.mjEQ_CONNECT,
                                 objtype=mujoco.mjtObj.mjOBJ_SITE, name1="site_tip", name2="constraint_anchor")
            lc_eq = None
        else:
            eq = ms.add_equality(name="length_constraint", type=mujoco.mjtEq.mjEQ_TENDON,
                                 objtype=mujoco.mjtObj.mjOBJ_TENDON, name1="length_constraint")
            lc_eq = eq                           # polycoef[0] set after compiling (below)
        eq.solref = [lc.time_constant or 2.0 * spec.simulation.timestep, 1.0]
        ms.add_sensor(name="constraint_length", type=mujoco.mjtSensor.mjSENS_TENDONPOS,
                      objtype=mujoco.mjtObj.mjOBJ_TENDON, objname="length_constraint")
    ms.add_sensor(name="base_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                  objname="site_base")
    ms.add_sensor(name="base_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                  objname="site_base")
    ms.add_sensor(name="tip_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
                  objname="site_tip")
    if spec.motor is not None:
        ms.add_sensor(name="motor_torque", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                      objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname="motor")
    world.add_camera(name="side", pos=[spec.length / 2, -2.5 * spec.length, 0.0],
                  quat=list(_euler_quat([90, 0, 0])))
    if lc is None:
        lc_eq = None
    model = compile_spec(ms)
    # The starting state as keyframe "home" (mj_resetDataKeyframe loads it): the spec's
    # initial_joint_angles / initial_curvature (or the caller's ``home``) and the motor's command at
    # t = 0. Its qpos needs the compiled layout, so the spec is compiled again with the key.
    qpos, ctrl = home_state(spec, geo, model, joint_names, home)
    ms.add_key(name="home", time=0.0, qpos=list(qpos), ctrl=list(ctrl))
    model = compile_spec(ms)
    if lc_eq is not None:
        # MuJoCo's tendon equality reads L - L(qpos0) = polycoef[0]: offset from the rest length.
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "length_constraint")
        eid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "length_constraint")
        data = np.zeros(len(lc_eq.data))
        data[0] = lc.length - float(model.tendon_length0[tid])
        lc_eq.data = data
        model.eq_data[eid, :len(data)] = data
        # MuJoCo scales the constraint's softness by the tendon's inverse inertia at qpos0, but a
        # straight rod's chord is stationary there (dL/dq = 0), which would make the constraint
        # infinitely stiff. Use its value in the buckled arc the constraint imposes instead.
        model.tendon_invweight0[tid] = _constraint_invweight(model, spec, geo, joint_names, lc.length)
    for b_idx, b in enumerate(bodies):
        buoy.append((b.name, rho_w * inertias[b_idx].volume, np.zeros(3)))
    return RodModel(spec=spec, geometry=geo, model=model, mjspec=ms, body_names=[b.name for b in bodies],
                    joint_names=joint_names, inertias=inertias, head_added_mass=head_k, buoyancy=buoy)


#: The section equalities' impedance (MuJoCo solimp: d0, dwidth, width, midpoint, power). MuJoCo's
#: default (0.9, 0.95) leaves a steady violation of ~3 % of a section's joint angles under a static
#: load; 0.99-0.999 cuts it ten-fold, to 0.3 % (tests/test_beam.py) at no cost in stability (the time
#: constant, 2 x the timestep, sets that).
SECTION_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def section_equalities(ms: mujoco.MjSpec, spec: Spec, geo: RodGeometry, joint_names) -> None:
    """Add the joint equalities of every segment with ``sections`` (constant-strain sections).

    A segment of J joints in S sections has S groups of J / S consecutive joints; within a group each
    joint's angle about each of its axes (hinge_y, hinge_z, twist, or the planar hinge) equals the
    group's first joint's (``mjEQ_JOINT``, q_i = q_first), so the section bends and twists at one
    constant strain: the piecewise-constant-strain model of 000/001 in a PRB chain. Each joint keeps
    its own spring, so a section's generalised stiffness is the sum of its joints' (the integral of
    EI over the section, as in PCS). The constraints are stiff (time constant 2 x the timestep,
    impedance :data:`SECTION_SOLIMP`). A chain attached elsewhere (the vehicle's modules) carries its
    equalities with it.
    """
    per_link: dict[int, list[str]] = {}           # link index -> its joints' names, in axis order
    for nm in joint_names:
        per_link.setdefault(int(nm.rsplit("_", 1)[1]), []).append(nm)
    for k, seg in enumerate(spec.segments):
        if not seg.sections:
            continue
        idx = list(np.flatnonzero(geo.segment_of_joint == k))
        per = len(idx) // seg.sections
        for g in range(seg.sections):
            group = idx[g * per:(g + 1) * per]
            for a, first in enumerate(per_link[group[0]]):
                for i in group[1:]:
                    eq = ms.add_equality(name=f"section_{per_link[i][a]}", type=mujoco.mjtEq.mjEQ_JOINT,
                                         objtype=mujoco.mjtObj.mjOBJ_JOINT, name1=per_link[i][a], name2=first)
                    data = np.zeros(len(eq.data))
                    data[1] = 1.0                    # polycoef: q1 = 0 + 1 q2
                    eq.data = data
                    eq.solref = [2.0 * spec.simulation.timestep, 1.0]
                    eq.solimp = list(SECTION_SOLIMP)


def compile_spec(ms: mujoco.MjSpec) -> mujoco.MjModel:
    """``ms.compile()`` with no passive callback installed meanwhile (every builder compiles through it)."""
    # MuJoCo's compiler runs a forward pass; a Python passive callback installed meanwhile (another
    # simulation's, e.g. from inside its `external` hook) breaks it (mujoco#1376). Lift it around.
    try:
        with _callback_lifted(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model = ms.compile()
    except ValueError as exc:
        raise compile_error(exc) from None
    # MuJoCo's compiler warns (a Python UserWarning) where its forward pass at qpos0 fails, e.g. a
    # singular inertia matrix from sizes many orders apart: the model would not step sensibly.
    bad = [w for w in caught if "Check model" in str(w.message)]
    if bad:
        text = str(bad[0].message).split(" Check model", 1)[0]
        dof = text.rsplit("DOF ", 1)[-1].rstrip(".") if "DOF " in text else ""
        if dof.isascii() and dof.isdigit() and int(dof) < model.nv:
            text += f" Element name '{model.body(model.dof_bodyid[int(dof)]).name}'"
        raise compile_error(ValueError(text))
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return model


#: MJCF element-name prefixes -> the spec table that made them (for MuJoCo's compile errors).
_ELEMENT_KEYS = (("link_", "rod"), ("rod_", "rod"), ("hinge_", "rod"), ("twist_", "rod"), ("site_tip", "rod"),
                 ("head", "head"), ("motor", "motor"), ("tip", "tip"), ("carriage", "mount"), ("mount", "mount"),
                 ("length_constraint", "length_constraint"), ("section_", "rod"))


def compile_error(exc: ValueError) -> SpecError:
    """MuJoCo's compile error as a SpecError naming the spec table whose element it names
    (``link_03`` -> ``rod``, ``head``, ``motor``...): one line, the values being out of the range
    MuJoCo's compiler handles (a mass or inertia below mjMINVAL, a too-small axis...)."""
    text = " ".join(str(exc).replace("Error:", "").split())
    element = ""
    if "Element name '" in text:
        element = text.split("Element name '", 1)[1].split("'", 1)[0]
    key = next((k for prefix, k in _ELEMENT_KEYS if element.startswith(prefix)), "model")
    what = text.split(" Element name", 1)[0].strip()
    where = f" at {element}" if element else ""
    return SpecError(key, f"MuJoCo cannot compile the model ({what}{where}): a size, mass or direction in "
                          f"[{key}] is outside the range MuJoCo handles")


def start_angles(spec: Spec, geo: RodGeometry, joint_names) -> np.ndarray | None:
    """The rod joint angles (N,) [rad] a run starts from: the spec's ``initial_joint_angles``, else
    its ``initial_curvature`` bent in (:func:`bend_angles`), else None (the rest shape)."""
    ini = spec.simulation.initial_joint_angles
    if ini is None and spec.simulation.initial_curvature is not None:
        ini = bend_angles(spec, geo, joint_names, spec.simulation.initial_curvature)
    return None if ini is None else np.asarray(ini, float)


def home_state(spec: Spec, geo: RodGeometry, model: mujoco.MjModel, joint_names, home=None):
    """(qpos (nq,), ctrl (nu,)) of keyframe ``home``: ``model.qpos0`` with the rod joints at
    :func:`start_angles` and the joints named in ``home`` ({name: value}) set; the motor's command
    is its waveform at t = 0 (position: angle [rad], velocity: speed [rad/s], torque: 0)."""
    qpos = np.array(model.qpos0, float)
    ini = start_angles(spec, geo, joint_names)
    if ini is not None:
        qpos[[int(model.joint(n).qposadr[0]) for n in joint_names]] = ini
    for name, value in dict(home or {}).items():
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0 or int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise SpecError("home", f"no hinge or slide joint named {name!r}")
        qpos[model.jnt_qposadr[jid]] = float(value)
    ctrl = np.zeros(model.nu)
    if spec.motor is not None and model.nu:
        ctrl[model.actuator("motor").id] = float(spec.motor.target(0.0))
    return qpos, ctrl


def friction_solref(timestep: float) -> list:
    """Dry-friction constraint time constant: 2 dt, the stiffest MuJoCo resolves stably.

    MuJoCo's frictionloss is a soft constraint; with its default 0.02 s time constant a gantry pushed
    at half its friction force creeps (4e-5 m in 0.2 s in tests/test_mounts_metrics.py), at 2 dt
    about 100x less.
    """
    return [2.0 * timestep, 1.0]


def retimed(model: mujoco.MjModel, spec: Spec, timestep: float) -> mujoco.MjModel:
    """A copy of ``model`` stepping at ``timestep`` [s], with every setting that follows the step
    (dry-friction and default length-constraint time constants, 2 dt) updated with it."""
    import copy

    m = copy.deepcopy(model)
    m.opt.timestep = timestep
    for dof in np.flatnonzero(m.dof_frictionloss > 0):
        m.dof_solref[dof] = friction_solref(timestep)
    lc = spec.length_constraint
    if lc is not None and not lc.time_constant:
        eid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "length_constraint")
        m.eq_solref[eid] = [2.0 * timestep, 1.0]
    return m


def _friction(joint, value, timestep):
    joint.frictionloss = value
    if value > 0:
        joint.solref_friction = friction_solref(timestep)


def buckled_curvature(rod_length: float, chord: float) -> float:
    """Curvature [1/m] of the circular arc of length ``rod_length`` whose chord is ``chord`` [m]."""
    import scipy.optimize

    ratio = chord / rod_length
    # sin(x) / x = ratio with x = kappa L / 2 in (0, pi)
    x = scipy.optimize.brentq(lambda x: math.sin(x) / x - ratio, 1e-9, math.pi - 1e-12)
    return 2.0 * x / rod_length


def bend_angles(spec: Spec, geo: RodGeometry, joint_names, kappa: float) -> np.ndarray:
    """Rod joint angles [rad] (in ``joint_names`` order) bending the rod uniformly by ``kappa``
    [1/m] about its bending axis (hinge_y for spatial rods) on top of its rest shape."""
    out = np.zeros(len(joint_names))
    for k, name in enumerate(joint_names):
        if name.startswith("twist_") or name.startswith("hinge_z_"):
            continue
        seg = spec.segments[geo.segment_of_joint[int(name.rsplit("_", 1)[1])]]
        out[k] = kappa * seg.length / seg.links
    return out


def _constraint_invweight(model, spec, geo, joint_names, chord) -> float:
    d = mujoco.MjData(model)
    qadr = [model.joint(n).qposadr[0] for n in joint_names]
    d.qpos[qadr] = bend_angles(spec, geo, joint_names, buckled_curvature(geo.length, chord))
    mujoco.mj_forward(model, d)
    # dL/dq of the straight bar between the two sites: u . (J_tip - J_base)
    sb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "site_base")
    st = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
    jb, jt = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, jb, None, sb)
    mujoco.mj_jacSite(model, d, jt, None, st)
    u = d.site_xpos[st] - d.site_xpos[sb]
    u = u / np.linalg.norm(u)
    J = u @ (jt - jb)
    Minv_J = np.zeros(model.nv)
    mujoco.mj_solveM(model, d, Minv_J.reshape(1, -1), J.reshape(1, -1))
    w = float(J @ Minv_J)
    return w if w > 0 else 1.0


def _dampvec(joint, value, attr="damping"):
    """Joint damping/stiffness: MuJoCo 4 stores them as 3-vectors (polynomial coefficients)."""
    cur = getattr(joint, attr)
    if np.ndim(cur):
        out = np.zeros_like(np.asarray(cur, float))
        out[0] = value
        return out
    return float(value)


def write_xml(spec_or_path, out: str, overrides=()) -> RodModel:
    """Build ``spec_or_path`` and write its MJCF to ``out`` atomically."""
    rm = build(spec_or_path, overrides)
    atomic_write_text(out, rm.to_xml())
    return rm
