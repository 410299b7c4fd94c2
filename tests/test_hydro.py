"""Hydrodynamics: the callback's forces against closed forms, a slow reference and rigid-body dynamics.

Independent references used here:
- closed-form drag/lift/Stokes/RFT forces on a rigid rod in pure translation (laws from the spec
  parameters only: 001 eqs. 22-24, 002 eq. 3, resistive-force theory);
- a slow per-element reference (``mujoco.mj_objectVelocity`` + ``mujoco.mj_applyFT``) that re-derives
  the fluid elements from the spec (joint rule, Gauss points, local radius) without reading ``ff.fe``;
- terminal velocity, neutral buoyancy, added-mass acceleration, added-mass frequency shift and the
  apparent weight on a clamp, each from Newton's laws for a straight rigid rod.
"""
from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest
import scipy.linalg

from prb_swim.engine import hydro, implicit
from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.stability import stable_timestep

RHO = 1000.0          # fluid density [kg/m^3]
G = 9.81              # [m/s^2]
STEEL = {"youngs_modulus": 2e11, "density": 7800.0}
EX = np.array([1.0, 0.0, 0.0])


def circle(d):
    return {"shape": "circle", "diameter": d}


def strip(w, t):
    return {"shape": "rectangle", "width": w, "thickness": t}


def make_spec(section, fluid, *, length=0.2, links=3, mount=None, head=None, gravity=(0.0, 0.0, -G),
              material=STEEL, **rod):
    fl = dict(fluid) if fluid.get("model", "none") == "none" else {"density": RHO, **fluid}
    spec = {"rod": {"length": length, "links": links, "section": section, "material": material, **rod},
            "mount": mount or {"type": "free"},
            "environment": {"gravity": list(gravity), "fluid": fl}}
    if head is not None:
        spec["head"] = head
    return spec


def section_props(section):
    """Closed-form section data from the spec: area, presented half-widths (h_y, h_z), lift h,
    half perimeter, RFT radius a, 'sphere' radius."""
    if section["shape"] == "circle":
        r = section["diameter"] / 2
        return dict(area=math.pi * r * r, hy=r, hz=r, h=r, half_perimeter=math.pi * r, a=r, r_sphere=r)
    w, t = section["width"], section["thickness"]
    return dict(area=w * t, hy=t / 2, hz=w / 2, h=w / 2, half_perimeter=w + t, a=w / 4, r_sphere=w / 2)


def translated_state(rm, v):
    """MjData with the free joint translating at world velocity v, everything else at rest (straight)."""
    m = rm.model
    d = mujoco.MjData(m)
    j = m.joint("root")
    d.qvel[j.dofadr[0]:j.dofadr[0] + 3] = v
    mujoco.mj_forward(m, d)
    return d


def rod_force_closed_form(section, fluid, L, N, v):
    """Total fluid force [N] on a straight rod along world x translating at v (world = local frame)."""
    p = section_props(section)
    v = np.asarray(v, float)
    s = np.linalg.norm(v)
    model = fluid["model"]
    rho = fluid.get("density", RHO)
    if model == "drag":
        cd, cl, ct = fluid.get("cd", 1.1), fluid.get("cl", 0.0), fluid.get("ct", 0.0)
        # normal drag 0.5 rho cd (2 h_presented) L |v| v_n; tangential 0.5 rho ct (P/2) L |v| v_x
        normal = -0.5 * rho * cd * L * s * np.array([0.0, 2 * p["hy"] * v[1], 2 * p["hz"] * v[2]])
        tangential = -0.5 * rho * ct * p["half_perimeter"] * L * s * v[0] * EX
        # lift (001 eq. 23: y row cd v_y - cl v_z, z row cl v_y + cd v_z): -cl rho h L |v| (x x v)
        lift = -cl * rho * p["h"] * L * s * np.cross(EX, v)
        return normal + tangential + lift
    sphere, ct, cn = linear_coefficients(fluid, L, p)
    if sphere is not None:
        return -N * sphere * v
    return -L * np.array([ct * v[0], cn * v[1], cn * v[2]])


def linear_coefficients(fluid, L, p):
    """Linear-law coefficients from the spec: (6 pi mu R per link, or None), c_t, c_n [N s/m^2]."""
    mu = fluid.get("viscosity", 0.0009)
    preset = fluid.get("preset", "rft")
    if preset == "sphere":
        return 6 * math.pi * mu * p["r_sphere"], 0.0, 0.0
    if preset == "custom":
        return None, fluid.get("ct_linear", 0.0), fluid["cn"]
    lg = math.log(2 * L / p["a"])
    return None, 2 * math.pi * mu / (lg - 0.5), 4 * math.pi * mu / (lg + 0.5)


def head_semi_axes(head):
    if head["shape"] == "box":
        return head["length"] / 2, head["width"] / 2, head["height"] / 2
    return head["length"] / 2, head["diameter"] / 2, head["diameter"] / 2


def head_closed_form(head):
    """(volume, frontal areas (A_x, A_y, A_z)) of a head, from its shape."""
    a, b, c = head_semi_axes(head)
    if head["shape"] in ("ellipsoid", "sphere"):
        return 4 / 3 * math.pi * a * b * c, np.array([math.pi * b * c, math.pi * a * c, math.pi * a * b])
    if head["shape"] == "cylinder":
        return math.pi * b * c * 2 * a, np.array([math.pi * b * c, 4 * a * c, 4 * a * b])
    return 8 * a * b * c, np.array([4 * b * c, 4 * a * c, 4 * a * b])


def head_force_closed_form(head, fluid, v):
    v = np.asarray(v, float)
    vol, areas = head_closed_form(head)
    if fluid["model"] == "drag":
        cd = np.asarray(head.get("cd", [1.0] * 3), float) * np.ones(3)
        return -0.5 * fluid.get("density", RHO) * cd * areas * np.linalg.norm(v) * v
    r_eq = (3 * vol / (4 * math.pi)) ** (1 / 3)      # volume-equivalent sphere (hydro docstring)
    return -6 * math.pi * fluid["viscosity"] * r_eq * v


# --------------------------------------------------------------------------------------------------
# 1. Rigid translation: exact force of each law.

LAWS = {
    "drag-circle": (circle(0.01), {"model": "drag", "cd": 1.1, "cl": 0.3, "ct": 0.05}),
    "drag-strip": (strip(0.02, 0.001), {"model": "drag", "cd": 1.9, "cl": -0.4, "ct": 0.02}),
    "stokes-rft-circle": (circle(0.004), {"model": "stokes", "viscosity": 0.0964, "density": 864.0}),
    "stokes-rft-strip": (strip(0.02, 0.001), {"model": "stokes", "viscosity": 0.0964}),
    "stokes-custom": (circle(0.004), {"model": "stokes", "preset": "custom", "cn": 0.7, "ct_linear": 0.25}),
    "stokes-sphere-circle": (circle(0.004), {"model": "stokes", "preset": "sphere", "viscosity": 0.0964}),
    "stokes-sphere-strip": (strip(0.02, 0.001), {"model": "stokes", "preset": "sphere", "viscosity": 0.0964}),
}

VELOCITIES = {
    "broadside-z": [0.0, 0.0, -0.37],
    "edge-y": [0.0, 0.52, 0.0],
    "axial-x": [0.21, 0.0, 0.0],
    "oblique-yz": [0.0, 0.3, -0.4],
    "general": [0.15, -0.25, 0.33],
}


@pytest.mark.parametrize("vname", list(VELOCITIES))
@pytest.mark.parametrize("law", list(LAWS))
def test_translation_force_matches_closed_form(law, vname):
    section, fluid = LAWS[law]
    L, N = 0.2, 4
    rm = build(make_spec(section, fluid, length=L, links=N))
    v = np.array(VELOCITIES[vname])
    d = translated_state(rm, v)
    ff = hydro.FluidForces(rm)
    q = ff.generalized(d)
    expected = rod_force_closed_form(section, fluid, L, N, v)
    total = ff.wrench[:, 3:].sum(axis=0)
    # Exact closed forms (Gauss quadrature of a constant integrand): only rounding, so 1e-12.
    scale = np.linalg.norm(expected)
    assert scale > 0
    np.testing.assert_allclose(total, expected, rtol=0, atol=1e-12 * scale)
    dof = rm.model.joint("root").dofadr[0]
    np.testing.assert_allclose(q[dof:dof + 3], expected, rtol=0, atol=1e-12 * scale)
    # Uniform load on a straight rod: centre of pressure at L/2, so the free joint's torque about
    # the carriage (the rod base, identity orientation) is (L/2) x  x  F.
    np.testing.assert_allclose(q[dof + 3:dof + 6], np.cross(0.5 * L * EX, expected), rtol=0,
                               atol=1e-12 * scale * L)
    # Each hinge (planar rods bend about local y) carries the moment of the load outboard of it:
    # joint i at s_i = (i + 1/2) L/N. Uniform laws: load F (L - s_i)/L at lever (L - s_i)/2.
    # 'sphere': one sphere per nominal link at each link centre, the last half-link half a sphere.
    l = L / N
    for i, name in enumerate(rm.joint_names):
        s_i = (i + 0.5) * l
        if fluid.get("preset") == "sphere":
            n_full = N - 1 - i                                   # full links outboard of joint i
            lever_weight = n_full ** 2 / 2 * l + 0.5 * (L - l / 4 - s_i)
            moment = np.cross(lever_weight * EX, expected / N)
        else:
            moment = np.cross(0.5 * (L - s_i) * EX, expected * (L - s_i) / L)
        jd = rm.model.joint(name).dofadr[0]
        np.testing.assert_allclose(q[jd], moment[1], rtol=0, atol=1e-12 * scale * L)


def test_lift_direction_and_sign_flip():
    """Lift is perpendicular to the rod axis and to v, of size cl rho h L v^2, and flips with cl."""
    L = 0.2
    for section in (circle(0.01), strip(0.02, 0.001)):
        p = section_props(section)
        v = np.array([0.0, 0.3, -0.4])
        speed = np.linalg.norm(v)
        forces = {}
        for cl in (0.35, -0.35):
            fluid = {"model": "drag", "cd": 1.1, "cl": cl, "ct": 0.0}
            rm = build(make_spec(section, fluid, length=L, links=3))
            ff = hydro.FluidForces(rm)
            ff.generalized(translated_state(rm, v))
            forces[cl] = ff.wrench[:, 3:].sum(axis=0)
        drag = 0.5 * (forces[0.35] + forces[-0.35])          # the part even in cl
        lift = 0.5 * (forces[0.35] - forces[-0.35])          # the part odd in cl (lift of cl = +0.35)
        expected_drag = -0.5 * RHO * 1.1 * L * speed * np.array([0, 2 * p["hy"] * v[1], 2 * p["hz"] * v[2]])
        np.testing.assert_allclose(drag, expected_drag, rtol=1e-12, atol=1e-15)
        # |lift| = cl rho h L |v|^2, perpendicular to v and to the axis; cl > 0 points along -(x x v).
        assert abs(np.dot(lift, v)) < 1e-12 * np.linalg.norm(lift) * speed
        assert abs(lift[0]) < 1e-15
        np.testing.assert_allclose(np.linalg.norm(lift), 0.35 * RHO * p["h"] * L * speed ** 2, rtol=1e-12)
        assert np.dot(lift, np.cross(EX, v)) < 0
        # For a circle (no edge-on/broadside asymmetry) drag is exactly along -v.
        if section["shape"] == "circle":
            np.testing.assert_allclose(np.cross(drag, v), 0.0, atol=1e-12 * np.linalg.norm(drag) * speed)


HEADS = {
    "ellipsoid": {"shape": "ellipsoid", "length": 0.06, "diameter": 0.03, "mass": 0.05, "cd": [0.3, 0.9, 1.2]},
    "cylinder": {"shape": "cylinder", "length": 0.05, "diameter": 0.025, "mass": 0.05, "cd": [0.8, 1.1, 1.3]},
    "box": {"shape": "box", "length": 0.05, "width": 0.03, "height": 0.02, "mass": 0.05, "cd": [1.0, 1.2, 1.4]},
}


@pytest.mark.parametrize("model", ["drag", "stokes"])
@pytest.mark.parametrize("hname", list(HEADS))
def test_head_translation_force(hname, model):
    head = HEADS[hname]
    section = circle(0.006)
    fluid = {"model": "drag", "cd": 1.1, "cl": 0.2, "ct": 0.05} if model == "drag" else \
        {"model": "stokes", "viscosity": 0.0964}
    L, N = 0.15, 3
    rm = build(make_spec(section, fluid, length=L, links=N, head=head))
    v = np.array([0.12, -0.2, 0.31])
    d = translated_state(rm, v)
    ff = hydro.FluidForces(rm)
    q = ff.generalized(d)
    f_head = head_force_closed_form(head, fluid, v)
    f_rod = rod_force_closed_form(section, fluid, L, N, v)
    hid = rm.body_id("head")
    scale = np.linalg.norm(f_head) + np.linalg.norm(f_rod)
    np.testing.assert_allclose(ff.wrench[hid, 3:], f_head, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(ff.wrench[:, 3:].sum(axis=0), f_head + f_rod, rtol=0, atol=1e-12 * scale)
    dof = rm.model.joint("root").dofadr[0]
    np.testing.assert_allclose(q[dof:dof + 3], f_head + f_rod, rtol=0, atol=1e-12 * scale)
    # Torque about the head centre: the head's own force acts there, the rod's at a + L/2.
    a = head_semi_axes(head)[0]
    np.testing.assert_allclose(q[dof + 3:dof + 6], np.cross((a + L / 2) * EX, f_rod), rtol=0,
                               atol=1e-12 * scale * L)


# --------------------------------------------------------------------------------------------------
# 2. Slow reference: per-element loop with mj_objectVelocity + mj_applyFT, law re-derived from the spec.

def _reference_elements(spec):
    """(body name, local x of element, law parameters) re-derived from the spec dict.

    Joint rule: N equal elements, joint at each element centre; body 0 = [0, s_0], body i+1 =
    [s_i, s_{i+1}] (last one ends at L). Gauss-Legendre points per body piece, weight = length.
    """
    rod, fluid = spec["rod"], spec["environment"]["fluid"]
    L, N = rod["length"], rod["links"]
    nq = fluid.get("quadrature_points", 2)
    s_joint = (np.arange(N) + 0.5) * L / N
    bounds = np.concatenate([[0.0], s_joint, [L]])
    names = ["rod_base"] + [f"link_{i:02d}" for i in range(N)]
    sec = rod["section"]
    out = []
    x_gl, w_gl = np.polynomial.legendre.leggauss(nq)
    for k, name in enumerate(names):
        a, b = bounds[k], bounds[k + 1]
        if fluid["model"] == "stokes" and fluid.get("preset", "rft") == "sphere":
            xs, ws = np.array([0.5 * (a + b)]), np.array([(b - a) / (L / N)])  # one sphere per link length
        else:
            xs, ws = 0.5 * (b - a) * x_gl + 0.5 * (a + b), 0.5 * (b - a) * w_gl
        for x, w in zip(xs, ws):
            if sec["shape"] == "circle":
                d0 = sec.get("base_diameter", sec.get("diameter"))
                d1 = sec.get("tip_diameter", sec.get("diameter"))
                local = circle(d0 + (d1 - d0) * x / L)
            else:
                local = sec
            out.append((name, x - a, w, section_props(local)))
    return out


def _law_rod(fluid, L, p, w, v):
    """Force in the link frame on one element of weight w (length, or link fraction for 'sphere')."""
    rho = fluid.get("density", RHO)
    s = np.linalg.norm(v)
    if fluid["model"] == "drag":
        cd, cl, ct = fluid.get("cd", 1.1), fluid.get("cl", 0.0), fluid.get("ct", 0.0)
        return -w * rho * s * np.array([0.5 * ct * p["half_perimeter"] * v[0],
                                        cd * p["hy"] * v[1] - cl * p["h"] * v[2],
                                        cl * p["h"] * v[1] + cd * p["hz"] * v[2]])
    sphere, ct, cn = linear_coefficients(fluid, L, p)
    if sphere is not None:
        return -w * sphere * v
    return -w * np.array([ct * v[0], cn * v[1], cn * v[2]])


def _law_head(head, fluid, v, wl):
    """(force, torque) in the head frame at its centre."""
    vol, areas = head_closed_form(head)
    a, b, c = head_semi_axes(head)
    if fluid["model"] == "drag":
        rho = fluid.get("density", RHO)
        cd = np.asarray(head.get("cd", [1.0] * 3), float) * np.ones(3)
        f = -0.5 * rho * cd * areas * np.linalg.norm(v) * v
        r, Lh = 0.5 * (b + c), 2 * a
        a_su, a_la = 2 * math.pi * r * r + 2 * math.pi * r * Lh, 2 * r * Lh
        t = -0.5 * rho * head.get("cr", 0.0) * np.array([a_su, a_la, a_la]) * r ** 3 * np.linalg.norm(wl) * wl
        return f, t
    mu = fluid["viscosity"]
    r_eq = (3 * vol / (4 * math.pi)) ** (1 / 3)
    return -6 * math.pi * mu * r_eq * v, -8 * math.pi * mu * r_eq ** 3 * wl


def reference_generalized(rm, spec, d):
    """Generalised fluid force by an independent per-element loop over bodies."""
    m = rm.model
    fluid = spec["environment"]["fluid"]
    L = spec["rod"]["length"]
    qfrc = np.zeros(m.nv)
    vel = np.zeros(6)

    def body_velocity(bid):
        # [angular; linear] in world coordinates, linear velocity at the body COM (xipos).
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, bid, vel, 0)
        return vel[:3].copy(), vel[3:].copy()

    for name, x, w, p in _reference_elements(spec):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        R = d.xmat[bid].reshape(3, 3)
        point = d.xpos[bid] + R @ np.array([x, 0.0, 0.0])
        om, v_com = body_velocity(bid)
        v_pt = v_com + np.cross(om, point - d.xipos[bid])
        f_local = _law_rod(fluid, L, p, w, R.T @ v_pt)
        mujoco.mj_applyFT(m, d, R @ f_local, np.zeros(3), point, bid, qfrc)
    head = spec.get("head")
    if head is not None:
        bid = rm.body_id("head")
        R = d.xmat[bid].reshape(3, 3)
        point = d.xpos[bid].copy()                      # the head's geometric centre (body origin)
        om, v_com = body_velocity(bid)
        v_pt = v_com + np.cross(om, point - d.xipos[bid])
        f_l, t_l = _law_head(head, fluid, R.T @ v_pt, R.T @ om)
        mujoco.mj_applyFT(m, d, R @ f_l, R @ t_l, point, bid, qfrc)
        # Buoyancy rho V acts at the centre of buoyancy; gravcomp already lifts it at the com, so the
        # remainder is the couple of +B at the centre and -B at the com.
        vol, _ = head_closed_form(head)
        B = -fluid.get("density", RHO) * vol * np.array(spec["environment"]["gravity"])
        mujoco.mj_applyFT(m, d, B, np.zeros(3), point, bid, qfrc)
        mujoco.mj_applyFT(m, d, -B, np.zeros(3), d.xipos[bid].copy(), bid, qfrc)
    return qfrc


REF_RODS = {
    "tapered-circle+ellipsoid": dict(
        section={"shape": "circle", "base_diameter": 0.012, "tip_diameter": 0.004},
        head={"shape": "ellipsoid", "length": 0.06, "diameter": 0.03, "mass": 0.05, "cd": [0.3, 0.9, 1.2],
              "cr": 0.8, "com": [0.004, 0.002, -0.003]},
        rest_curvature=[3.0, -2.0]),
    "strip+cylinder": dict(
        section=strip(0.02, 0.002),
        head={"shape": "cylinder", "length": 0.05, "diameter": 0.025, "mass": 0.04, "cd": [0.8, 1.1, 1.3],
              "cr": 1.5, "com": [-0.003, 0.0, 0.002]},
        rest_curvature=[0.0, 4.0]),
}
REF_FLUIDS = {
    "drag": {"model": "drag", "cd": 1.1, "cl": -0.45, "ct": 0.07, "quadrature_points": 3},
    "stokes": {"model": "stokes", "viscosity": 0.0964, "density": 864.0},
    "stokes-sphere": {"model": "stokes", "preset": "sphere", "viscosity": 0.0964, "density": 864.0},
}


@pytest.mark.parametrize("fname", list(REF_FLUIDS))
@pytest.mark.parametrize("rname", list(REF_RODS))
def test_generalized_force_matches_slow_reference(rname, fname):
    cfg = REF_RODS[rname]
    spec = make_spec(cfg["section"], REF_FLUIDS[fname], length=0.15, links=4, head=cfg["head"],
                     bending="spatial", torsion=True, rest_curvature=cfg["rest_curvature"],
                     gravity=(0.3, -0.5, -G))
    rm = build(spec)
    m = rm.model
    ff = hydro.FluidForces(rm)
    rng = np.random.default_rng(20240611)
    root = m.joint("root")
    qa, va = root.qposadr[0], root.dofadr[0]
    rod_q, rod_v = rm.joint_qpos(), rm.joint_dof()
    for _ in range(6):
        d = mujoco.MjData(m)
        d.qpos[qa:qa + 3] = rng.normal(0, 0.1, 3)
        quat = rng.normal(size=4)
        d.qpos[qa + 3:qa + 7] = quat / np.linalg.norm(quat)
        d.qpos[rod_q] = rng.uniform(-0.6, 0.6, len(rod_q))
        d.qvel[va:va + 3] = rng.normal(0, 0.3, 3)
        d.qvel[va + 3:va + 6] = rng.normal(0, 2.0, 3)
        d.qvel[rod_v] = rng.normal(0, 3.0, len(rod_v))
        mujoco.mj_forward(m, d)
        q_ref = reference_generalized(rm, spec, d)
        q = ff.generalized(d)
        # Same quadrature, same law, different code path: agreement to rounding (1e-9 relative).
        np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-9 * np.linalg.norm(q_ref))
        # The installed callback adds exactly this to qfrc_passive.
        mujoco.mj_forward(m, d)
        base = d.qfrc_passive.copy()
        with hydro.installed(ff):
            mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_passive - base, q_ref, rtol=0, atol=1e-9 * np.linalg.norm(q_ref))


# --------------------------------------------------------------------------------------------------
# 3. Terminal velocity and neutral buoyancy.

DENSE_ROD = {"youngs_modulus": 2e9, "density": 7800.0}     # steel density; soft enough for dt = 1e-4
M_CARRIAGE = 1e-6                                         # slider carriage [kg] (no fluid, no buoyancy)


def linear_cn(section, fluid, L):
    if fluid.get("preset") == "custom":
        return fluid["cn"]
    lg = math.log(2 * L / section_props(section)["a"])
    return 4 * math.pi * fluid["viscosity"] / (lg + 0.5)


FALLING = {
    "drag-circle": (circle(0.005), {"model": "drag", "cd": 1.1, "ct": 0.1}),
    "drag-strip": (strip(0.01, 0.002), {"model": "drag", "cd": 1.9, "ct": 0.1}),
    "stokes-rft-circle": (circle(0.005), {"model": "stokes", "viscosity": 5.0}),
    "stokes-custom-strip": (strip(0.01, 0.002), {"model": "stokes", "preset": "custom", "cn": 20.0, "ct_linear": 5.0}),
}


@pytest.mark.parametrize("case", list(FALLING))
def test_terminal_velocity_broadside(case):
    section, fluid = FALLING[case]
    L = 0.1
    rm = build(make_spec(section, fluid, length=L, links=3, material=DENSE_ROD,
                         mount={"type": "slider", "axis": [0, 0, 1], "mass": M_CARRIAGE}))
    p = section_props(section)
    # Apparent weight: rod (rho_s - rho) A L g plus the carriage, which the rod drags along.
    W = (DENSE_ROD["density"] - RHO) * p["area"] * L * G + M_CARRIAGE * G
    if fluid["model"] == "drag":
        v_t = math.sqrt(W / (0.5 * RHO * fluid["cd"] * 2 * p["hz"] * L))   # broadside: h_z presented
    else:
        v_t = W / (linear_cn(section, fluid, L) * L)
    tr = simulate(rm, 1.0, timestep=1e-4, sample_rate=100.0)
    v = tr.qvel[-1, rm.model.joint("slide").dofadr[0]]
    # Asked: 1 %. The run lasts > 10 approach times (v_t tanh(t/tau) or v_t (1 - exp(-t/tau))), and the
    # discrete steady state is the exact force balance, so the residual is ~1e-10: we ask 1e-6.
    assert v < 0
    assert abs(-v / v_t - 1) < 1e-6
    # At terminal speed nothing accelerates: the rod's push on its mount is exactly the carriage's
    # weight, held up (+z). The rod stays straight to ~1e-6 rad (the carriage's weight bends it), which
    # tilts the drag by that much sideways: 1e-5 W on x, 1e-6 W on z (second order).
    f = tr.base_force[-1]
    assert abs(f[2] - M_CARRIAGE * G) < 1e-6 * W
    assert abs(f[0]) < 1e-5 * W and abs(f[1]) < 1e-12 * W
    assert np.max(np.abs(tr.joint_angles[-1])) < 1e-5


@pytest.mark.parametrize("model", ["drag", "stokes"])
def test_neutral_buoyancy_no_drift(model):
    """Rod and head both at the fluid's density, free mount, gravity on: nothing moves (1 s)."""
    fluid = {"model": model, "cd": 1.1} if model == "drag" else {"model": "stokes", "viscosity": 0.0009}
    head = {"shape": "sphere", "diameter": 0.02, "density": RHO}
    rm = build(make_spec(circle(0.006), fluid, length=0.1, links=3, head=head,
                         material={"youngs_modulus": 2e9, "density": RHO}))
    tr = simulate(rm, 1.0, timestep=1e-4, sample_rate=10.0)
    # Weight and buoyancy agree to rounding (~1e-16 g), so the drift is ~1e-15 m; ask 1e-9 m.
    assert np.max(np.abs(tr.head_pos - tr.head_pos[0])) < 1e-9
    assert np.max(np.abs(tr.tip_pos - tr.tip_pos[0])) < 1e-9
    assert np.max(np.abs(tr.head_quat - tr.head_quat[0])) < 1e-9
    assert np.max(np.abs(tr.joint_angles)) < 1e-9


# --------------------------------------------------------------------------------------------------
# 4. Added mass: a rod pushed broadside from rest accelerates at F / (m + m_added).

ADDED = {
    "circle-default": (circle(0.008), None, 0.6),
    "circle-override": (circle(0.008), 0.85, 0.85),
    "strip-default": (strip(0.02, 0.001), None, 1.0),
    "strip-override": (strip(0.02, 0.001), 0.7, 0.7),
}


def _uniform_push(rm, L, N, f_per_length, a_carriage):
    """xfrc_applied (nbody, 6): a uniform broadside (+z) load on the rod, each body's share at its
    com (= the centroid of a uniform body), plus m_c a on the carriage so it keeps up exactly."""
    x = np.zeros((rm.model.nbody, 6))          # xfrc_applied rows are [force, torque]
    l = L / N
    lengths = [l / 2] + [l] * (N - 1) + [l / 2]
    for name, ln in zip(rm.body_names, lengths):
        x[rm.body_id(name), 2] = f_per_length * ln
    x[rm.body_id("carriage"), 2] = M_CARRIAGE * a_carriage
    return x


@pytest.mark.parametrize("case", list(ADDED))
def test_added_mass_acceleration(case):
    section, coeff, ca = ADDED[case]
    L, N = 0.12, 3
    fluid = {"model": "drag", "cd": 1.1}
    if coeff is not None:
        fluid["added_mass_coefficient"] = coeff
    rho_s = 1850.0
    rm = build(make_spec(section, fluid, length=L, links=N, gravity=(0, 0, 0),
                         material={"youngs_modulus": 2e9, "density": rho_s},   # soft: dt 1e-4 stable
                         mount={"type": "slider", "axis": [0, 0, 1], "mass": M_CARRIAGE}))
    p = section_props(section)
    m_s = rho_s * p["area"] * L
    m_a = ca * RHO * math.pi * p["hz"] ** 2 * L       # broadside: radius, or half the strip's width
    F = 0.02                                          # [N]
    a = F / (m_s + m_a)
    m, d = rm.model, mujoco.MjData(rm.model)
    d.xfrc_applied[:] = _uniform_push(rm, L, N, F / L, a)
    mujoco.mj_forward(m, d)
    # From rest (no drag yet): exact, so rounding only (1e-9). The hinges stay unbent (uniform load
    # on a uniform rod).
    slide = m.joint("slide").dofadr[0]
    assert abs(d.qacc[slide] / a - 1) < 1e-9
    assert np.max(np.abs(d.qacc[rm.joint_dof()])) < 1e-9 * a / L
    # The same push through simulate's external hook, with drag: M dv/dt = F - c v^2 from rest gives
    # v = v_t tanh(t / tau), v_t = sqrt(F / c), tau = M / sqrt(F c), M = m_s + m_a (+ carriage).
    if not case.endswith("default"):
        return
    c = 0.5 * RHO * 1.1 * 2 * p["hz"] * L
    M = m_s + m_a + M_CARRIAGE
    v_t, tau = math.sqrt(F / c), M / math.sqrt(F * c)
    xfrc = _uniform_push(rm, L, N, F / L, a)

    def push(model, data):
        data.xfrc_applied[:] = xfrc

    dt = 1e-4
    tr = simulate(rm, round(tau / dt) * dt, timestep=dt, sample_rate=1 / (10 * dt), external=push)
    v = tr.qvel[:, slide]
    expected = v_t * np.tanh(tr.t / tau)
    # Explicit drag in a first-order step (tau ~ 0.15-0.26 s): error ~ dt / tau < 1e-3; ask 2e-3 of v_t.
    # (Measured ~1e-4. Without the added mass, v(tau) would be 14 % (circle) / 31 % (strip) higher.)
    assert np.max(np.abs(v - expected)) < 2e-3 * v_t


# --------------------------------------------------------------------------------------------------
# 5. The strip's natural frequency falls by the added-mass factor in water.

def _mass_and_stiffness(m):
    """Joint-space mass matrix (nv, nv) at the rest pose and the joint stiffness matrix (diagonal)."""
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M, np.diag([float(np.ravel(m.jnt_stiffness[j])[0]) for j in range(m.njnt)])


def _tip_frequency(rm, mode, dt, periods=10):
    """Frequency [Hz] of the free vibration started in joint-space shape ``mode`` (tip z crossings)."""
    m = rm.model
    M, K = _mass_and_stiffness(m)
    # Rayleigh quotient, only to size the run
    f_guess = math.sqrt(mode @ K @ mode / (mode @ M @ mode)) / (2 * math.pi)
    # ~50 samples a period (recording costs more than stepping): linear interpolation of a sine's zero
    # crossing errs by O((2 pi / 50)^3 / 12) ~ 2e-4 of a crossing interval at worst, and averages out
    # over the ~20 crossings' fit.
    every = max(1, round(1 / (50 * f_guess * dt)))
    tr = simulate(rm, periods / f_guess, timestep=dt, sample_rate=1 / (every * dt), initial_joint_angles=mode)
    z = tr.tip_pos[:, 2]                     # rest: the clamped rod lies along x at z = 0
    t = tr.t
    idx = np.flatnonzero(np.sign(z[:-1]) != np.sign(z[1:]))
    tc = t[idx] - z[idx] * (t[idx + 1] - t[idx]) / (z[idx + 1] - z[idx])   # linear interpolation
    slope = np.polyfit(np.arange(len(tc)), tc, 1)[0]                     # half period
    return 1 / (2 * slope)


def test_added_mass_lowers_natural_frequency():
    w, t, L, N = 0.02, 0.001, 0.1, 6
    mat = {"youngs_modulus": 2e10, "density": 1850.0}
    common = dict(length=L, links=N, mount={"type": "clamped"}, gravity=(0, 0, 0), material=mat)
    vac = build(make_spec(strip(w, t), {"model": "none"}, **common))
    wat = build(make_spec(strip(w, t), {"model": "drag", "cd": 0.0, "cl": 0.0, "ct": 0.0}, **common))
    # Start both in the first mode shape of the vacuum chain so one mode rings (same shape in water:
    # the added mass scales the mass matrix uniformly), amplitude 1e-3 rad at the root.
    Mm, K = _mass_and_stiffness(vac.model)
    _, V = scipy.linalg.eigh(K, Mm)
    mode = 1e-3 * V[:, 0] / V[0, 0]
    # Steps inside the stable limits (6.6e-5 s in vacuum, 2e-4 s in water).
    assert 4e-5 < stable_timestep(vac.model, 1.0) and 1e-4 < stable_timestep(wat.model, 1.0)
    f_vac = _tip_frequency(vac, mode, dt=4e-5)
    f_wat = _tip_frequency(wat, mode, dt=1e-4)
    m_s = 1850.0 * w * t                     # per length
    m_a = RHO * math.pi * (w / 2) ** 2       # per length, strip theory (C_a = 1)
    ratio = math.sqrt(m_s / (m_s + m_a))
    # Asked 1 %. Section rotary inertia (t^2/l^2 ~ 3e-3 of the link inertia, not scaled by added
    # mass) and the step's (omega dt)^2/24 < 1e-5 leave ~2e-5 (measured): ask 1e-3.
    assert abs((f_wat / f_vac) / ratio - 1) < 1e-3


# --------------------------------------------------------------------------------------------------
# 6. Base wrench: a clamped rod at rest in water presses on its clamp with its apparent weight.

@pytest.mark.parametrize("case", ["circle-drag", "strip-stokes"])
def test_clamped_rod_apparent_weight_on_mount(case):
    if case == "circle-drag":
        section, fluid = circle(0.005), {"model": "drag", "cd": 1.1, "cl": 0.2}
    else:
        section, fluid = strip(0.02, 0.002), {"model": "stokes", "viscosity": 0.0964}
    L = 0.1
    rm = build(make_spec(section, fluid, length=L, links=3, mount={"type": "clamped"}, joint_damping=0.5))
    tr = simulate(rm, 0.1, timestep=2e-5, sample_rate=100.0)
    p = section_props(section)
    W = (STEEL["density"] - RHO) * p["area"] * L * G       # apparent weight [N]
    # Settled by the joint damping (released straight, the sag rings down to < 2e-9 W by 0.1 s): the
    # rod pushes down by W at its middle. 1e-6 relative; the sag shortens the lever by (sag/L)^2 ~ 1e-9.
    np.testing.assert_allclose(tr.base_force[-1], [0.0, 0.0, -W], rtol=0, atol=1e-6 * W)
    # Torque about site_base of -W z at (L/2) x: (L/2) x  x  (-W z) = +(L/2) W y.
    np.testing.assert_allclose(tr.base_torque[-1], [0.0, 0.5 * L * W, 0.0], rtol=0, atol=1e-6 * W * L)


# --------------------------------------------------------------------------------------------------
# 5. The implicit linear drag (engine.implicit): its damping matrix, and its step against the explicit one.

@pytest.mark.parametrize("fname", ["stokes", "stokes-sphere"])
@pytest.mark.parametrize("rname", list(REF_RODS))
def test_drag_damping_matrix_is_the_force_jacobian(rname, fname):
    """C = sum J^T D J from the composite recursion equals -d(qfrc_fluid)/d(qvel), by central
    differences of the force kernel (exact for a linear law), at random 3D states with a head."""
    cfg = REF_RODS[rname]
    spec = make_spec(cfg["section"], REF_FLUIDS[fname], length=0.15, links=4, head=cfg["head"],
                     bending="spatial", torsion=True, rest_curvature=cfg["rest_curvature"])
    rm = build(spec)
    m = rm.model
    ff = hydro.FluidForces(rm)
    imp = implicit.ImplicitDrag(copy.deepcopy(m), ff)
    rng = np.random.default_rng(7)
    root = m.joint("root")
    qa = root.qposadr[0]
    for _ in range(3):
        d = mujoco.MjData(m)
        quat = rng.normal(size=4)
        d.qpos[qa + 3:qa + 7] = quat / np.linalg.norm(quat)
        d.qpos[rm.joint_qpos()] = rng.uniform(-0.6, 0.6, len(rm.joint_qpos()))
        d.qvel[:] = rng.normal(0, 1.0, m.nv)
        mujoco.mj_forward(m, d)
        C = imp.damping(d)
        fd = np.zeros((m.nv, m.nv))
        v0 = d.qvel.copy()
        for j in range(m.nv):
            for sgn in (1, -1):
                d.qvel[:] = v0
                d.qvel[j] += sgn * 1e-3
                mujoco.mj_forward(m, d)
                fd[:, j] -= sgn * ff.generalized(d) / 2e-3
        np.testing.assert_allclose(C, fd, rtol=0, atol=1e-9 * np.abs(fd).max())
        np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-12 * np.abs(C).max())
        assert np.linalg.eigvalsh(C).min() > -1e-12 * np.abs(C).max()     # dissipative


def test_implicit_step_only_for_linear_drag():
    """The quadratic law keeps MuJoCo's own step (the callback path, unchanged); stokes takes the
    implicit step unless environment.fluid.implicit = false; rk4 keeps the explicit path."""
    base = make_spec(circle(0.006), {"model": "drag"}, links=3)
    assert not implicit.applies(build(base).spec)
    st = make_spec(circle(0.006), {"model": "stokes", "viscosity": 1.0}, links=3)
    assert implicit.applies(build(st).spec)
    off = make_spec(circle(0.006), {"model": "stokes", "viscosity": 1.0, "implicit": False}, links=3)
    assert not implicit.applies(build(off).spec)
    rk = {**st, "simulation": {"integrator": "rk4"}}
    assert not implicit.applies(build(rk).spec)


def test_implicit_matches_explicit_where_both_stable():
    """A flapping rod in a viscous fluid, clamped-hinge servo: at a step both paths resolve, the
    implicit and explicit trajectories agree to first order in dt (the gap halves with dt)."""
    def run(dt, imp):
        spec = make_spec(circle(0.004), {"model": "stokes", "viscosity": 2.0, "implicit": imp}, length=0.1,
                         links=5, mount={"type": "hinge"}, gravity=(0.0, 0.0, 0.0),
                         material={"youngs_modulus": 5e6, "density": 1100.0})
        spec["motor"] = {"control": "position", "kp": 0.05, "kv": 1e-4, "amplitude_deg": 20.0, "frequency": 5.0}
        return simulate(build(spec), 0.4, timestep=dt, sample_rate=500.0)
    gaps = []
    for dt in (4e-5, 2e-5):
        a, b = run(dt, False), run(dt, True)
        scale = np.abs(a.tip_pos[:, 2]).max()
        gaps.append(np.abs(a.tip_pos[:, 2] - b.tip_pos[:, 2]).max() / scale)
    assert gaps[1] < 2e-3
    assert 1.6 < gaps[0] / gaps[1] < 2.4
