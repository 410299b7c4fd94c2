#!/usr/bin/env python
"""Recompute the validation table of docs/physics.md and print it as Markdown (not a test).

Each row's "measured" figure comes from the same setup as the test that holds it (the test is named
in the row's function below): tests/test_beam.py, tests/test_hydro.py,
tests/test_native_and_callback.py and tests/test_mounts_metrics.py. The tests assert each figure
within a tolerance but print nothing; this script prints the figures, rounded to the digits the doc
shows. It builds and runs the models through the public API (``prb_swim.build``,
``prb_swim.simulate``, ``prb_swim.engine.hydro``); the independent references (closed forms, the
slow per-element loop, the static solve, the frequency fit) are repeated here, not imported from the
tests.

    python scripts/validation_table.py            # every row, about 40 s on one core
    python scripts/validation_table.py --quick    # skip the two slowest rows (gravity-step
                                                  # cantilever and the 10 s RK4 energy run)

Progress (one line a row, with its time) goes to stderr, the table to stdout. A figure whose
qualitative claim (second order, bitwise, exact) does not hold is printed as measured, so a change
shows in the table rather than being hidden.
"""
from __future__ import annotations

import argparse
import copy
import math
import sys
import time

import mujoco
import numpy as np
import scipy.linalg
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import minimize_scalar

from prb_swim import SimulationDiverged, build, simulate
from prb_swim.engine import hydro
from prb_swim.engine.stability import stable_timestep

G = 9.81
RHO = 1000.0
EX = np.array([1.0, 0.0, 0.0])


# ------------------------------------------------------------------------------------ formatting
def sig(x: float, digits: int, sign: bool = False) -> str:
    """x in fixed point with ``digits`` significant digits ("-0.505", "+0.058", "2.00")."""
    if x == 0:
        return "0"
    dec = max(digits - 1 - math.floor(math.log10(abs(float(f"{x:.{digits - 1}e}")))), 0)
    return f"{x:{'+' if sign else ''}.{dec}f}"


def sci(x: float, digits: int) -> str:
    """x in scientific notation with ``digits`` significant digits and a bare exponent ("2.2e-5")."""
    if x == 0 or not math.isfinite(x):
        return "0" if x == 0 else "FAILED"
    mant, exp = f"{x:.{digits - 1}e}".split("e")
    return f"{mant}e{int(exp)}"


def pct(x: float, digits: int, sign: bool = False) -> str:
    return sig(100 * x, digits, sign)


# ------------------------------------------------------------------------- beam (tests/test_beam.py)
def rod_spec(length, links, section, material, *, gravity=(0.0, 0.0, -G), mount=None, **rod):
    return {"rod": {"length": length, "links": links, "section": section, "material": material, **rod},
            "mount": mount or {"type": "clamped"},
            "environment": {"gravity": list(gravity), "fluid": {"model": "none"}}}


def stiffness(model):
    """Per-dof joint stiffness k [N m/rad] (MuJoCo 4 stores a polynomial 3-vector per joint)."""
    k = np.zeros(model.nv)
    for j in range(model.njnt):
        k[model.jnt_dofadr[j]] = np.ravel(model.jnt_stiffness[j])[0]
    return k


def site(rm, name):
    return mujoco.mj_name2id(rm.model, mujoco.mjtObj.mjOBJ_SITE, name)


def static_solve(rm, tol=1e-14, maxit=100):
    """Equilibrium of a clamped chain by the fixed point q += (qfrc_passive - qfrc_bias) / k."""
    m = rm.model
    d = mujoco.MjData(m)
    k = stiffness(m)
    for _ in range(maxit):
        mujoco.mj_forward(m, d)
        step = (d.qfrc_passive - d.qfrc_bias) / k
        d.qpos[:] += step
        if np.max(np.abs(step)) < tol:
            break
    else:
        raise RuntimeError("static solve did not converge")
    mujoco.mj_forward(m, d)
    return d


def fit_frequency(t, x, f_lo, f_hi):
    """Frequency [Hz] of the best-fitting sinusoid c + a cos(wt) + b sin(wt) in [f_lo, f_hi]."""
    def resid(w):
        X = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
        c, *_ = np.linalg.lstsq(X, x, rcond=None)
        return float(np.sum((X @ c - x) ** 2))

    grid = 2 * math.pi * np.linspace(f_lo, f_hi, 301)
    i = int(np.argmin([resid(w) for w in grid]))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    r = minimize_scalar(resid, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * grid[i]})
    return r.x / (2 * math.pi)


def mean_over_periods(t, x, f):
    """Time mean of x over the largest whole number of periods 1/f from t[0]."""
    k = int((t[-1] - t[0]) * f)
    tg = np.linspace(t[0], t[0] + k / f, 400 * k + 1)
    return float(np.trapezoid(np.interp(tg, t, x), tg) / (tg[-1] - tg[0]))


def cantilever_rows():
    """test_cantilever_step_load_converges_to_euler_bernoulli: deflection and frequency errors."""
    L, b, h, E, rho = 0.15, 0.02, 0.001, 2e10, 1850.0
    area, inertia = b * h, b * h ** 3 / 12
    delta_eb = rho * area * G * L ** 4 / (8 * E * inertia)
    f1 = 1.8751 ** 2 * math.sqrt(E * inertia / (rho * area * L ** 4)) / (2 * math.pi)
    defl, freq = {}, {}
    for n in (5, 10, 20):
        rm = build(rod_spec(L, n, {"shape": "rectangle", "width": b, "thickness": h},
                            {"youngs_modulus": E, "density": rho}))
        tr = simulate(rm, 12.0 / f1, timestep=stable_timestep(rm.model, 0.5), sample_rate=50 * f1)
        z = -tr.tip_pos[:, 2]
        peak = np.fft.rfftfreq(len(z), tr.t[1] - tr.t[0])[np.argmax(np.abs(np.fft.rfft(z - z.mean())))]
        f = fit_frequency(tr.t, z, 0.8 * peak, 1.2 * peak)
        defl[n] = mean_over_periods(tr.t, z, f) / delta_eb - 1
        freq[n] = f / f1 - 1
    closed = all(abs(defl[n] + 1 / (2 * n * n)) < 1e-4 for n in defl)
    order2 = abs(defl[10] / defl[20]) > 3.0 and abs(freq[10] / freq[20]) > 3.0
    note = " (= -1/(2N^2), second order)" if closed and order2 else \
        f" (ratio 10/20 links {defl[10] / defl[20]:.2f})"
    return [
        ("clamped strip under a gravity step, time-mean tip deflection, 5 / 10 / 20 links",
         "Euler-Bernoulli `w L^4 / (8 E I)`",
         f"{pct(defl[5], 3)} / {pct(defl[10], 3)} / **{pct(defl[20], 3)} %**{note}"),
        ("dominant tip frequency, 5 / 10 / 20 links",
         "first mode `1.8751^2 sqrt(E I / (rho A L^4))`",
         f"{pct(freq[5], 2, True)} / {pct(freq[10], 2, True)} / **{pct(freq[20], 2, True)} %**"),
    ]


def eb_tapered_tip(L, d0, d1, E, rho, n_grid=200001):
    """Tip deflection [m] of a tapered cantilever under self-weight (EB, integrated on a fine grid)."""
    s = np.linspace(0.0, L, n_grid)
    dia = d0 + (d1 - d0) * s / L
    w = rho * math.pi * dia ** 2 / 4 * G
    EI = E * math.pi * dia ** 4 / 64
    shear = -cumulative_trapezoid(w[::-1], s[::-1], initial=0.0)[::-1]
    moment = -cumulative_trapezoid(shear[::-1], s[::-1], initial=0.0)[::-1]
    slope = cumulative_trapezoid(moment / EI, s, initial=0.0)
    return cumulative_trapezoid(slope, s, initial=0.0)[-1]


def tapered_row():
    """test_tapered_cantilever_static_deflection."""
    L, d0, d1, E, rho = 0.3, 0.010, 0.004, 2e9, 1150.0
    ref = eb_tapered_tip(L, d0, d1, E, rho)
    err = {}
    for n in (10, 20):
        rm = build(rod_spec(L, n, {"shape": "circle", "base_diameter": d0, "tip_diameter": d1},
                            {"youngs_modulus": E, "density": rho}))
        d = static_solve(rm)
        err[n] = -d.site_xpos[site(rm, "site_tip")][2] / ref - 1
    return [("tapered circular cantilever (10 -> 4 mm), 10 / 20 links", "numerical EB double integration",
             f"{pct(err[10], 2, True)} / {pct(err[20], 2, True)} %")]


def strip_z_row():
    """test_spatial_strip_bends_about_z_with_iz (20 links)."""
    L, b, h, E, rho = 0.15, 0.004, 0.002, 2e9, 1200.0
    Iz = h * b ** 3 / 12
    delta = rho * b * h * G * L ** 4 / (8 * E * Iz)
    rm = build(rod_spec(L, 20, {"shape": "rectangle", "width": b, "thickness": h},
                        {"youngs_modulus": E, "density": rho}, bending="spatial",
                        mount={"type": "clamped", "euler_deg": [90.0, 0.0, 0.0]}))
    d = static_solve(rm)
    err = -d.site_xpos[site(rm, "site_tip")][2] / delta - 1
    return [("strip bending about z (spatial rod)", "`w L^4 / (8 E I_z)`", f"{pct(err, 3)} % at 20 links")]


def rest_arc_row():
    """test_rest_curvature_holds_circular_arc (all three cases; the figure is the worst at 20 links)."""
    L = 0.2
    kap = 1.5 * math.pi / L
    cases = {"planar_y": ({"bending_axis": "y", "rest_curvature": kap}, kap, 0.0),
             "planar_z": ({"bending_axis": "z", "rest_curvature": kap}, 0.0, kap),
             "spatial_yz": ({"bending": "spatial", "torsion": True, "rest_curvature": [0.6 * kap, 0.8 * kap]},
                            0.6 * kap, 0.8 * kap)}
    worst20, worst_ratio, moved = 0.0, [], 0.0
    for rod, ky, kz in cases.values():
        arc = (EX * math.sin(kap * L) / kap + np.array([0.0, kz, -ky]) / kap * (1 - math.cos(kap * L)) / kap)
        errs = {}
        for n in (10, 20):
            rm = build(rod_spec(L, n, {"shape": "rectangle", "width": 0.01, "thickness": 0.002},
                                {"youngs_modulus": 2e9, "density": 1200.0}, gravity=(0.0, 0.0, 0.0), **rod))
            tr = simulate(rm, 0.05, timestep=stable_timestep(rm.model, 0.5), sample_rate=1000.0)
            moved = max(moved, float(np.max(np.abs(tr.joint_angles))),
                        float(np.max(np.abs(tr.tip_pos - tr.tip_pos[0]))) / L)
            errs[n] = np.linalg.norm(tr.tip_pos[-1] - arc) / np.linalg.norm(arc)
        worst20 = max(worst20, errs[20])
        worst_ratio.append(errs[10] / errs[20])
    order = "(second order)" if all(3.5 < r < 4.5 for r in worst_ratio) else \
        f"(ratio 10/20 links {min(worst_ratio):.2f})"
    rest = "rod exactly at rest" if moved == 0 else f"rod at rest to {sci(moved, 1)} (rad, or of L)"
    return [("270 deg rest arc, 20 links", "circular arc chord", f"{pct(worst20, 2)} % {order}, {rest}")]


def mirror_row():
    """test_spatial_rod_mirror_symmetry."""
    L, n = 0.2, 8
    rm = build(rod_spec(L, n, {"shape": "rectangle", "width": 0.006, "thickness": 0.003},
                        {"youngs_modulus": 5e7, "density": 1100.0}, gravity=(0.0, -G, 0.0),
                        bending="spatial", torsion=True))
    s = rm.geometry.s_joint / L
    q, flip = np.zeros(len(rm.joint_names)), np.ones(len(rm.joint_names))
    for i, nm in enumerate(rm.joint_names):
        j = int(nm.rsplit("_", 1)[1])
        if nm.startswith("hinge_y"):
            q[i], flip[i] = 0.04 * (1.0 - s[j]), -1.0
        elif nm.startswith("hinge_z"):
            q[i] = 0.02 * math.cos(math.pi * s[j])
        else:
            q[i], flip[i] = 0.01 * s[j], -1.0
    dt = stable_timestep(rm.model, 0.25)
    a = simulate(rm, 1.0, timestep=dt, sample_rate=500.0, initial_joint_angles=q)
    b = simulate(rm, 1.0, timestep=dt, sample_rate=500.0, initial_joint_angles=q * flip)
    dev = max(float(np.max(np.abs(a.tip_pos - b.tip_pos * np.array([1.0, 1.0, -1.0])))) / L,
              float(np.max(np.abs(a.joint_angles - b.joint_angles * flip))))
    text = "bitwise identical" if dev == 0 else f"{sci(dev, 1)} (of L, or rad)"
    return [("mirrored initial state, spatial rod with torsion", "mirror symmetry", text)]


def energies(m, d):
    """(kinetic, spring, gravity) energy [J] at d's forwarded state."""
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return (0.5 * d.qvel @ M @ d.qvel, 0.5 * np.sum(stiffness(m) * d.qpos ** 2),
            -np.sum(m.body_mass * (d.xipos @ m.opt.gravity)))


def energy_row():
    """test_undamped_chain_conserves_energy (RK4 at a step of an eighth of the stable one)."""
    L, dia, E, rho, n = 0.3, 0.004, 5e6, 1100.0, 6
    spec = rod_spec(L, n, {"shape": "circle", "diameter": dia}, {"youngs_modulus": E, "density": rho})
    spec["simulation"] = {"integrator": "rk4"}
    rm = build(spec)
    dt0 = stable_timestep(rm.model, 0.5)
    q0 = 0.3 * np.linspace(1.0, -0.75, n)
    tr = simulate(rm, 10.0, timestep=dt0 / 8, sample_rate=200.0, initial_joint_angles=q0)
    m, d = rm.model, mujoco.MjData(rm.model)
    e = []
    for qp, qv in zip(tr.qpos, tr.qvel):
        d.qpos[:], d.qvel[:] = qp, qv
        mujoco.mj_forward(m, d)
        e.append(energies(m, d))
    e = np.array(e)
    z = tr.tip_pos[:, 2] - tr.tip_pos[:, 2].mean()
    periods = np.count_nonzero(np.diff(np.sign(z)) != 0) / 2    # the test's count (the swing is not periodic)
    spread = np.ptp(e.sum(axis=1)) / e[:, 0].max()
    return [(f"undamped chain, {periods:.0f} periods, RK4", "energy conservation",
             f"spread {sci(spread, 2)} of peak kinetic energy")]


# --------------------------------------------------------------- mounts (tests/test_mounts_metrics.py)
def small_rod(**kw):
    r = {"length": 0.1, "links": 4, "section": {"shape": "circle", "diameter": 0.005},
         "material": {"youngs_modulus": 1e8, "density": 1200.0}, "joint_damping": 1e-4}
    r.update(kw)
    return r


def swimmer_drift(dt, integrator):
    spec = {"rod": small_rod(), "head": {"shape": "sphere", "diameter": 0.03, "mass": 0.02},
            "mount": {"type": "free"},
            "motor": {"control": "position", "kp": 0.05, "kv": 1e-4, "amplitude_deg": 30, "frequency": 4.0},
            "environment": {"gravity": [0.0, 0.0, 0.0]},
            "simulation": {"timestep": dt, "integrator": integrator}}
    coms = []
    traj = simulate(spec, 0.5, external=lambda m, d: coms.append(d.subtree_com[0].copy()))
    return np.ptp(np.array(coms[1:]), axis=0).max(), np.ptp(traj.tip_pos, axis=0).max()


def swimmer_row():
    """test_free_swimmer_in_vacuum_conserves_momentum."""
    d1, travel = swimmer_drift(1e-4, "implicitfast")
    d2, _ = swimmer_drift(5e-5, "implicitfast")
    d4, _ = swimmer_drift(5e-5, "rk4")
    order = "first order in dt" if abs(d2 / d1 - 0.5) < 0.025 else f"halving dt: x{d2 / d1:.2f}"
    return [("free swimmer flapping in vacuum", "momentum (fixed centre of mass)",
             f"drift {sci(d1 / travel, 2)} x tip travel ({order}), {sci(d4 / travel, 2)} with RK4")]


def gantry_figures():
    """test_gantry_friction_holds_below_and_slides_above: (relative acceleration error, creep [m])."""
    M, f = 0.5, 0.2
    spec = {"rod": small_rod(), "head": {"shape": "box", "length": 0.05, "width": 0.05, "height": 0.05, "mass": M},
            "mount": {"type": "gantry", "frictionloss": f},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-4}}
    rm = build(spec)
    m_total = float(sum(rm.model.body_mass[1:]))
    hid = rm.body_id("head")
    out = []
    for F in (3.0 * f, 0.5 * f):
        def push(model, data, F=F):
            data.xfrc_applied[hid, 0] = F
        traj = simulate(rm, 0.2, external=push)
        x = traj.head_pos[:, 0]
        out.append(2 * (x[-1] - x[0]) / traj.t[-1] ** 2 / ((F - f) / m_total) - 1 if F > f else abs(x[-1] - x[0]))
    return out


# ------------------------------------------------------------------------- hydro (tests/test_hydro.py)
STEEL = {"youngs_modulus": 2e11, "density": 7800.0}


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
    """Area, presented half-widths (h_y, h_z), lift h, half perimeter, RFT radius a, sphere radius."""
    if section["shape"] == "circle":
        r = section["diameter"] / 2
        return dict(area=math.pi * r * r, hy=r, hz=r, h=r, half_perimeter=math.pi * r, a=r, r_sphere=r)
    w, t = section["width"], section["thickness"]
    return dict(area=w * t, hy=t / 2, hz=w / 2, h=w / 2, half_perimeter=w + t, a=w / 4, r_sphere=w / 2)


def translated_state(rm, v):
    m = rm.model
    d = mujoco.MjData(m)
    j = m.joint("root")
    d.qvel[j.dofadr[0]:j.dofadr[0] + 3] = v
    mujoco.mj_forward(m, d)
    return d


def linear_coefficients(fluid, L, p):
    """(6 pi mu R per link, or None), c_t, c_n [N s/m^2] of the linear law."""
    mu = fluid.get("viscosity", 0.0009)
    preset = fluid.get("preset", "rft")
    if preset == "sphere":
        return 6 * math.pi * mu * p["r_sphere"], 0.0, 0.0
    if preset == "custom":
        return None, fluid.get("ct_linear", 0.0), fluid["cn"]
    lg = math.log(2 * L / p["a"])
    return None, 2 * math.pi * mu / (lg - 0.5), 4 * math.pi * mu / (lg + 0.5)


def rod_force_closed_form(section, fluid, L, N, v):
    """Total fluid force [N] on a straight rod along world x translating at v."""
    p = section_props(section)
    v = np.asarray(v, float)
    s = np.linalg.norm(v)
    if fluid["model"] == "drag":
        rho = fluid.get("density", RHO)
        cd, cl, ct = fluid.get("cd", 1.1), fluid.get("cl", 0.0), fluid.get("ct", 0.0)
        normal = -0.5 * rho * cd * L * s * np.array([0.0, 2 * p["hy"] * v[1], 2 * p["hz"] * v[2]])
        tangential = -0.5 * rho * ct * p["half_perimeter"] * L * s * v[0] * EX
        lift = -cl * rho * p["h"] * L * s * np.cross(EX, v)
        return normal + tangential + lift
    sphere, ct, cn = linear_coefficients(fluid, L, p)
    if sphere is not None:
        return -N * sphere * v
    return -L * np.array([ct * v[0], cn * v[1], cn * v[2]])


def head_semi_axes(head):
    if head["shape"] == "box":
        return head["length"] / 2, head["width"] / 2, head["height"] / 2
    return head["length"] / 2, head["diameter"] / 2, head["diameter"] / 2


def head_closed_form(head):
    """(volume, frontal areas (A_x, A_y, A_z))."""
    a, b, c = head_semi_axes(head)
    if head["shape"] in ("ellipsoid", "sphere"):
        return 4 / 3 * math.pi * a * b * c, np.array([math.pi * b * c, math.pi * a * c, math.pi * a * b])
    if head["shape"] == "cylinder":
        return math.pi * b * c * 2 * a, np.array([math.pi * b * c, 4 * a * c, 4 * a * b])
    return 8 * a * b * c, np.array([4 * b * c, 4 * a * c, 4 * a * b])


def head_force_closed_form(head, fluid, v):
    vol, areas = head_closed_form(head)
    if fluid["model"] == "drag":
        cd = np.asarray(head.get("cd", [1.0] * 3), float) * np.ones(3)
        return -0.5 * fluid.get("density", RHO) * cd * areas * np.linalg.norm(v) * v
    return -6 * math.pi * fluid["viscosity"] * (3 * vol / (4 * math.pi)) ** (1 / 3) * np.asarray(v)


LAWS = {
    "drag-circle": (circle(0.01), {"model": "drag", "cd": 1.1, "cl": 0.3, "ct": 0.05}),
    "drag-strip": (strip(0.02, 0.001), {"model": "drag", "cd": 1.9, "cl": -0.4, "ct": 0.02}),
    "stokes-rft-circle": (circle(0.004), {"model": "stokes", "viscosity": 0.0964, "density": 864.0}),
    "stokes-rft-strip": (strip(0.02, 0.001), {"model": "stokes", "viscosity": 0.0964}),
    "stokes-custom": (circle(0.004), {"model": "stokes", "preset": "custom", "cn": 0.7, "ct_linear": 0.25}),
    "stokes-sphere-circle": (circle(0.004), {"model": "stokes", "preset": "sphere", "viscosity": 0.0964}),
    "stokes-sphere-strip": (strip(0.02, 0.001), {"model": "stokes", "preset": "sphere", "viscosity": 0.0964}),
}
VELOCITIES = [[0.0, 0.0, -0.37], [0.0, 0.52, 0.0], [0.21, 0.0, 0.0], [0.0, 0.3, -0.4], [0.15, -0.25, 0.33]]
HEADS = {
    "ellipsoid": {"shape": "ellipsoid", "length": 0.06, "diameter": 0.03, "mass": 0.05, "cd": [0.3, 0.9, 1.2]},
    "cylinder": {"shape": "cylinder", "length": 0.05, "diameter": 0.025, "mass": 0.05, "cd": [0.8, 1.1, 1.3]},
    "box": {"shape": "box", "length": 0.05, "width": 0.03, "height": 0.02, "mass": 0.05, "cd": [1.0, 1.2, 1.4]},
}


def translation_figure():
    """Worst relative deviation (max component / norm of the expected force) over
    test_translation_force_matches_closed_form, test_lift_direction_and_sign_flip and
    test_head_translation_force: total force, root-dof force and torque, hinge moments, lift."""
    worst = 0.0
    L, N = 0.2, 4
    for section, fluid in LAWS.values():
        rm = build(make_spec(section, fluid, length=L, links=N))
        ff = hydro.FluidForces(rm)
        dof = rm.model.joint("root").dofadr[0]
        for v in map(np.array, VELOCITIES):
            q = ff.generalized(translated_state(rm, v))
            exp = rod_force_closed_form(section, fluid, L, N, v)
            scale = np.linalg.norm(exp)
            worst = max(worst, np.max(np.abs(ff.wrench[:, 3:].sum(axis=0) - exp)) / scale,
                        np.max(np.abs(q[dof:dof + 3] - exp)) / scale,
                        np.max(np.abs(q[dof + 3:dof + 6] - np.cross(0.5 * L * EX, exp))) / (scale * L))
            l = L / N
            for i, name in enumerate(rm.joint_names):
                s_i = (i + 0.5) * l
                if fluid.get("preset") == "sphere":
                    n_full = N - 1 - i
                    moment = np.cross((n_full ** 2 / 2 * l + 0.5 * (L - l / 4 - s_i)) * EX, exp / N)
                else:
                    moment = np.cross(0.5 * (L - s_i) * EX, exp * (L - s_i) / L)
                worst = max(worst, abs(q[rm.model.joint(name).dofadr[0]] - moment[1]) / (scale * L))
    for section in (circle(0.01), strip(0.02, 0.001)):
        p = section_props(section)
        v = np.array([0.0, 0.3, -0.4])
        speed = np.linalg.norm(v)
        forces = {}
        for cl in (0.35, -0.35):
            rm = build(make_spec(section, {"model": "drag", "cd": 1.1, "cl": cl, "ct": 0.0}, length=L, links=3))
            ff = hydro.FluidForces(rm)
            ff.generalized(translated_state(rm, v))
            forces[cl] = ff.wrench[:, 3:].sum(axis=0)
        drag = 0.5 * (forces[0.35] + forces[-0.35])
        lift = 0.5 * (forces[0.35] - forces[-0.35])
        exp_drag = -0.5 * RHO * 1.1 * L * speed * np.array([0, 2 * p["hy"] * v[1], 2 * p["hz"] * v[2]])
        exp_lift = 0.35 * RHO * p["h"] * L * speed ** 2
        if np.dot(lift, np.cross(EX, v)) >= 0:
            return math.inf                                   # wrong lift sign: printed as FAILED
        worst = max(worst, np.max(np.abs(drag - exp_drag)) / np.linalg.norm(exp_drag),
                    abs(np.linalg.norm(lift) / exp_lift - 1),
                    abs(np.dot(lift, v)) / (np.linalg.norm(lift) * speed), abs(lift[0]) / exp_lift)
    Lh, Nh = 0.15, 3
    v = np.array([0.12, -0.2, 0.31])
    for head in HEADS.values():
        for fluid in ({"model": "drag", "cd": 1.1, "cl": 0.2, "ct": 0.05}, {"model": "stokes", "viscosity": 0.0964}):
            section = circle(0.006)
            rm = build(make_spec(section, fluid, length=Lh, links=Nh, head=head))
            ff = hydro.FluidForces(rm)
            q = ff.generalized(translated_state(rm, v))
            f_head = head_force_closed_form(head, fluid, v)
            f_rod = rod_force_closed_form(section, fluid, Lh, Nh, v)
            scale = np.linalg.norm(f_head) + np.linalg.norm(f_rod)
            dof = rm.model.joint("root").dofadr[0]
            a = head_semi_axes(head)[0]
            worst = max(worst, np.max(np.abs(ff.wrench[rm.body_id("head"), 3:] - f_head)) / scale,
                        np.max(np.abs(ff.wrench[:, 3:].sum(axis=0) - f_head - f_rod)) / scale,
                        np.max(np.abs(q[dof:dof + 3] - f_head - f_rod)) / scale,
                        np.max(np.abs(q[dof + 3:dof + 6] - np.cross((a + Lh / 2) * EX, f_rod))) / (scale * Lh))
    return worst


def reference_elements(spec):
    """(body name, local x, weight, section props) of every fluid element, re-derived from the spec."""
    rod, fluid = spec["rod"], spec["environment"]["fluid"]
    L, N = rod["length"], rod["links"]
    x_gl, w_gl = np.polynomial.legendre.leggauss(fluid.get("quadrature_points", 2))
    bounds = np.concatenate([[0.0], (np.arange(N) + 0.5) * L / N, [L]])
    names = ["rod_base"] + [f"link_{i:02d}" for i in range(N)]
    sec = rod["section"]
    out = []
    for k, name in enumerate(names):
        a, b = bounds[k], bounds[k + 1]
        if fluid["model"] == "stokes" and fluid.get("preset", "rft") == "sphere":
            xs, ws = np.array([0.5 * (a + b)]), np.array([(b - a) / (L / N)])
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


def law_rod(fluid, L, p, w, v):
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


def law_head(head, fluid, v, wl):
    vol, areas = head_closed_form(head)
    a, b, c = head_semi_axes(head)
    if fluid["model"] == "drag":
        rho = fluid.get("density", RHO)
        cd = np.asarray(head.get("cd", [1.0] * 3), float) * np.ones(3)
        r, Lh = 0.5 * (b + c), 2 * a
        a_su, a_la = 2 * math.pi * r * r + 2 * math.pi * r * Lh, 2 * r * Lh
        t = -0.5 * rho * head.get("cr", 0.0) * np.array([a_su, a_la, a_la]) * r ** 3 * np.linalg.norm(wl) * wl
        return -0.5 * rho * cd * areas * np.linalg.norm(v) * v, t
    mu = fluid["viscosity"]
    r_eq = (3 * vol / (4 * math.pi)) ** (1 / 3)
    return -6 * math.pi * mu * r_eq * v, -8 * math.pi * mu * r_eq ** 3 * wl


def reference_generalized(rm, spec, d):
    """Generalised fluid force by a slow per-element mj_objectVelocity / mj_applyFT loop."""
    m = rm.model
    fluid = spec["environment"]["fluid"]
    L = spec["rod"]["length"]
    qfrc, vel = np.zeros(m.nv), np.zeros(6)

    def body_velocity(bid):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, bid, vel, 0)
        return vel[:3].copy(), vel[3:].copy()

    for name, x, w, p in reference_elements(spec):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        R = d.xmat[bid].reshape(3, 3)
        point = d.xpos[bid] + R @ np.array([x, 0.0, 0.0])
        om, v_com = body_velocity(bid)
        f_local = law_rod(fluid, L, p, w, R.T @ (v_com + np.cross(om, point - d.xipos[bid])))
        mujoco.mj_applyFT(m, d, R @ f_local, np.zeros(3), point, bid, qfrc)
    head = spec["head"]
    bid = rm.body_id("head")
    R = d.xmat[bid].reshape(3, 3)
    point = d.xpos[bid].copy()
    om, v_com = body_velocity(bid)
    f_l, t_l = law_head(head, fluid, R.T @ (v_com + np.cross(om, point - d.xipos[bid])), R.T @ om)
    mujoco.mj_applyFT(m, d, R @ f_l, R @ t_l, point, bid, qfrc)
    B = -fluid.get("density", RHO) * head_closed_form(head)[0] * np.array(spec["environment"]["gravity"])
    mujoco.mj_applyFT(m, d, B, np.zeros(3), point, bid, qfrc)
    mujoco.mj_applyFT(m, d, -B, np.zeros(3), d.xipos[bid].copy(), bid, qfrc)
    return qfrc


REF_RODS = [
    dict(section={"shape": "circle", "base_diameter": 0.012, "tip_diameter": 0.004},
         head={"shape": "ellipsoid", "length": 0.06, "diameter": 0.03, "mass": 0.05, "cd": [0.3, 0.9, 1.2],
               "cr": 0.8, "com": [0.004, 0.002, -0.003]}, rest_curvature=[3.0, -2.0]),
    dict(section=strip(0.02, 0.002),
         head={"shape": "cylinder", "length": 0.05, "diameter": 0.025, "mass": 0.04, "cd": [0.8, 1.1, 1.3],
               "cr": 1.5, "com": [-0.003, 0.0, 0.002]}, rest_curvature=[0.0, 4.0]),
]
REF_FLUIDS = [
    {"model": "drag", "cd": 1.1, "cl": -0.45, "ct": 0.07, "quadrature_points": 3},
    {"model": "stokes", "viscosity": 0.0964, "density": 864.0},
    {"model": "stokes", "preset": "sphere", "viscosity": 0.0964, "density": 864.0},
]


def slow_reference_figure():
    """test_generalized_force_matches_slow_reference: (max |q - q_ref| / |q_ref| of the kernel, whether
    the installed callback adds q_ref within the test's 1e-9)."""
    worst, callback_ok = 0.0, True
    for cfg in REF_RODS:
        for fluid in REF_FLUIDS:
            spec = make_spec(cfg["section"], fluid, length=0.15, links=4, head=cfg["head"], bending="spatial",
                             torsion=True, rest_curvature=cfg["rest_curvature"], gravity=(0.3, -0.5, -G))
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
                scale = np.linalg.norm(q_ref)
                worst = max(worst, np.max(np.abs(ff.generalized(d) - q_ref)) / scale)
                # The installed callback adds the same to qfrc_passive; seen as a difference of two
                # passive forces (springs ~1e3 x larger), so only the test's 1e-9 is checked here.
                mujoco.mj_forward(m, d)
                base = d.qfrc_passive.copy()
                with hydro.installed(ff):
                    mujoco.mj_forward(m, d)
                callback_ok &= bool(np.max(np.abs(d.qfrc_passive - base - q_ref)) < 1e-9 * scale)
    return worst, callback_ok


DENSE_ROD = {"youngs_modulus": 2e9, "density": 7800.0}
M_CARRIAGE = 1e-6
FALLING = [
    (circle(0.005), {"model": "drag", "cd": 1.1, "ct": 0.1}),
    (strip(0.01, 0.002), {"model": "drag", "cd": 1.9, "ct": 0.1}),
    (circle(0.005), {"model": "stokes", "viscosity": 5.0}),
    (strip(0.01, 0.002), {"model": "stokes", "preset": "custom", "cn": 20.0, "ct_linear": 5.0}),
]


def terminal_figure():
    """test_terminal_velocity_broadside: max |v / v_t - 1| over the four laws."""
    worst = 0.0
    L = 0.1
    for section, fluid in FALLING:
        rm = build(make_spec(section, fluid, length=L, links=3, material=DENSE_ROD,
                             mount={"type": "slider", "axis": [0, 0, 1], "mass": M_CARRIAGE}))
        p = section_props(section)
        W = (DENSE_ROD["density"] - RHO) * p["area"] * L * G + M_CARRIAGE * G
        if fluid["model"] == "drag":
            v_t = math.sqrt(W / (0.5 * RHO * fluid["cd"] * 2 * p["hz"] * L))
        else:
            cn = fluid["cn"] if fluid.get("preset") == "custom" else \
                4 * math.pi * fluid["viscosity"] / (math.log(2 * L / p["a"]) + 0.5)
            v_t = W / (cn * L)
        tr = simulate(rm, 1.0, timestep=1e-4, sample_rate=100.0)
        worst = max(worst, abs(-tr.qvel[-1, rm.model.joint("slide").dofadr[0]] / v_t - 1))
    return worst


def neutral_figure():
    """test_neutral_buoyancy_no_drift: largest head or tip displacement [m] in 1 s (drag and stokes)."""
    worst = 0.0
    for fluid in ({"model": "drag", "cd": 1.1}, {"model": "stokes", "viscosity": 0.0009}):
        rm = build(make_spec(circle(0.006), fluid, length=0.1, links=3,
                             head={"shape": "sphere", "diameter": 0.02, "density": RHO},
                             material={"youngs_modulus": 2e9, "density": RHO}))
        tr = simulate(rm, 1.0, timestep=1e-4, sample_rate=10.0)
        worst = max(worst, np.max(np.abs(tr.head_pos - tr.head_pos[0])), np.max(np.abs(tr.tip_pos - tr.tip_pos[0])))
    return worst


def added_mass_figure():
    """test_added_mass_acceleration: max |a / (F / (m_s + m_a)) - 1| from rest over the four cases."""
    worst = 0.0
    L, N, rho_s, F = 0.12, 3, 1850.0, 0.02
    for section, coeff, ca in ((circle(0.008), None, 0.6), (circle(0.008), 0.85, 0.85),
                               (strip(0.02, 0.001), None, 1.0), (strip(0.02, 0.001), 0.7, 0.7)):
        fluid = {"model": "drag", "cd": 1.1}
        if coeff is not None:
            fluid["added_mass_coefficient"] = coeff
        rm = build(make_spec(section, fluid, length=L, links=N, gravity=(0, 0, 0),
                             material={"youngs_modulus": 2e9, "density": rho_s},
                             mount={"type": "slider", "axis": [0, 0, 1], "mass": M_CARRIAGE}))
        p = section_props(section)
        a = F / (rho_s * p["area"] * L + ca * RHO * math.pi * p["hz"] ** 2 * L)
        m, d = rm.model, mujoco.MjData(rm.model)
        l = L / N
        for name, ln in zip(rm.body_names, [l / 2] + [l] * (N - 1) + [l / 2]):
            d.xfrc_applied[rm.body_id(name), 2] = F / L * ln
        d.xfrc_applied[rm.body_id("carriage"), 2] = M_CARRIAGE * a
        mujoco.mj_forward(m, d)
        worst = max(worst, abs(d.qacc[m.joint("slide").dofadr[0]] / a - 1))
    return worst


def mass_and_stiffness(m):
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M, np.diag([float(np.ravel(m.jnt_stiffness[j])[0]) for j in range(m.njnt)])


def tip_frequency(rm, mode, dt, periods=10):
    """Frequency [Hz] of the free vibration started in joint-space shape ``mode`` (tip z crossings)."""
    M, K = mass_and_stiffness(rm.model)
    f_guess = math.sqrt(mode @ K @ mode / (mode @ M @ mode)) / (2 * math.pi)
    every = max(1, round(1 / (50 * f_guess * dt)))
    tr = simulate(rm, periods / f_guess, timestep=dt, sample_rate=1 / (every * dt), initial_joint_angles=mode)
    z, t = tr.tip_pos[:, 2], tr.t
    idx = np.flatnonzero(np.sign(z[:-1]) != np.sign(z[1:]))
    tc = t[idx] - z[idx] * (t[idx + 1] - t[idx]) / (z[idx + 1] - z[idx])
    return 1 / (2 * np.polyfit(np.arange(len(tc)), tc, 1)[0])


def frequency_figures():
    """test_added_mass_lowers_natural_frequency: (f_water / f_vacuum, sqrt(m_s / (m_s + m_a)))."""
    w, t, L, N = 0.02, 0.001, 0.1, 6
    common = dict(length=L, links=N, mount={"type": "clamped"}, gravity=(0, 0, 0),
                  material={"youngs_modulus": 2e10, "density": 1850.0})
    vac = build(make_spec(strip(w, t), {"model": "none"}, **common))
    wat = build(make_spec(strip(w, t), {"model": "drag", "cd": 0.0, "cl": 0.0, "ct": 0.0}, **common))
    Mm, K = mass_and_stiffness(vac.model)
    _, V = scipy.linalg.eigh(K, Mm)
    mode = 1e-3 * V[:, 0] / V[0, 0]
    ratio = tip_frequency(wat, mode, dt=1e-4) / tip_frequency(vac, mode, dt=4e-5)
    m_s, m_a = 1850.0 * w * t, RHO * math.pi * (w / 2) ** 2
    return ratio, math.sqrt(m_s / (m_s + m_a))


def apparent_weight_figures():
    """test_clamped_rod_apparent_weight_on_mount: max |base force - (0, 0, -W)| / W, per case
    (circle in quadratic drag, strip in Stokes flow)."""
    out = []
    L = 0.1
    for section, fluid in ((circle(0.005), {"model": "drag", "cd": 1.1, "cl": 0.2}),
                           (strip(0.02, 0.002), {"model": "stokes", "viscosity": 0.0964})):
        rm = build(make_spec(section, fluid, length=L, links=3, mount={"type": "clamped"}, joint_damping=0.5))
        tr = simulate(rm, 0.1, timestep=2e-5, sample_rate=100.0)
        W = (STEEL["density"] - RHO) * section_props(section)["area"] * L * G
        out.append(np.max(np.abs(tr.base_force[-1] - [0.0, 0.0, -W])) / W)
    return out


# ---------------------------------------------------- native vs callback (tests/test_native_and_callback.py)
LS, WS, TS = 0.2, 0.02, 0.001
RHO_S, MU = 1850.0, 0.0009


def strip_spec(fluid, *, links=4, mount=None, gravity=(0.0, 0.0, 0.0), density=RHO_S, motor=None,
               timestep=1e-4):
    spec = {"name": "strip",
            "rod": {"length": LS, "links": links, "section": {"shape": "rectangle", "width": WS, "thickness": TS},
                    "material": {"youngs_modulus": 2e10, "density": density}},
            "mount": mount or {"type": "free"},
            "environment": {"gravity": list(gravity), "fluid": fluid},
            "simulation": {"timestep": timestep, "sample_rate": 1000.0}}
    if motor is not None:
        spec["motor"] = motor
    return spec


def native(shape="inertia", density=RHO, viscosity=0.0):
    return {"model": "mujoco", "density": density, "viscosity": viscosity, "added_mass": False, "shape": shape}


def drag(cd=1.0, added_mass=False, **kw):
    return {"model": "drag", "density": RHO, "cd": cd, "added_mass": added_mass, **kw}


def massless_carriage(rm):
    rm.model.body_mass[rm.body_id("carriage")] = 0.0
    return rm


def translated(rm, v_local, seed=None):
    m = rm.model
    d = mujoco.MjData(m)
    R = np.eye(3)
    if seed is not None:
        q = np.random.default_rng(seed).normal(size=4)
        q /= np.linalg.norm(q)
        Rf = np.zeros(9)
        mujoco.mju_quat2Mat(Rf, q)
        R = Rf.reshape(3, 3)
        d.qpos[3:7] = q
    d.qvel[0:3] = R @ np.asarray(v_local, float)
    mujoco.mj_forward(m, d)
    return d


def rel_err(a, b) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def native_figures():
    """(inertia box vs drag cd = 1, viscous vs custom stokes, ellipsoid broadside vs cd = pi/4): worst rel_err."""
    box = 0.0
    nat, ours = massless_carriage(build(strip_spec(native()))), build(strip_spec(drag(cd=1.0)))
    for seed in (None, 7):
        for axis, speed in ((2, 0.3), (2, -1.1), (1, 0.7), (1, -0.25)):
            v = np.zeros(3)
            v[axis] = speed
            box = max(box, rel_err(hydro.FluidForces(ours).generalized(translated(ours, v, seed)),
                                   translated(nat, v, seed).qfrc_fluid.copy()))
    visc = 0.0
    c = 2 * math.pi * MU * (LS / 2 + WS + TS) / LS
    ours = build(strip_spec({"model": "stokes", "preset": "custom", "cn": c, "ct_linear": c,
                             "viscosity": MU, "density": 0.0, "added_mass": False}, links=1))
    v = np.array([0.12, -0.31, 0.27])
    for shape in ("inertia", "ellipsoid"):
        nat = massless_carriage(build(strip_spec(native(shape, density=0.0, viscosity=MU), links=1)))
        for seed in (3, None):
            visc = max(visc, rel_err(hydro.FluidForces(ours).generalized(translated(ours, v, seed)),
                                     translated(nat, v, seed).qfrc_fluid.copy()))
    ell = 0.0
    nat, ours = massless_carriage(build(strip_spec(native("ellipsoid")))), build(strip_spec(drag(cd=math.pi / 4)))
    for speed in (0.3, -0.8):
        for seed in (None, 5):
            ell = max(ell, rel_err(hydro.FluidForces(ours).generalized(translated(ours, [0, 0, speed], seed)),
                                   translated(nat, [0, 0, speed], seed).qfrc_fluid))
    return box, visc, ell


def native_terminal_figure():
    """test_terminal_velocity_native_equals_callback: max |v_callback / v_native - 1|."""
    worst = 0.0
    for shape, cd in (("inertia", 1.0), ("ellipsoid", math.pi / 4)):
        v = [simulate(massless_carriage(build(strip_spec(f, gravity=(0, 0, -G)))), 0.3).qvel[-1, 2]
             for f in (native(shape), drag(cd=cd))]
        worst = max(worst, abs(v[1] / v[0] - 1))
    return worst


def flapping(fluid):
    return strip_spec(fluid, mount={"type": "hinge"}, gravity=(0, 0, -G),
                      motor={"control": "position", "kp": 2.0, "kv": 0.01, "amplitude_deg": 20.0, "frequency": 4.0})


class Sentinel:
    """A previously installed passive callback that records the models it is called for."""

    def __init__(self):
        self.models = []

    def __call__(self, m, d):
        self.models.append(m)


def callback_contract_holds() -> bool:
    """The checks of test_callback_installed_only_while_simulating, _restored_when_external_raises,
    _restored_when_simulation_diverges and test_fluid_then_vacuum_equals_fresh_vacuum; True if all
    hold exactly (identity of the callbacks, bitwise equality of the runs)."""
    before = mujoco.get_mjcb_passive()
    ok = True
    om = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    try:
        for with_sentinel in (False, True):
            # installed only while simulating, chained to the previous callback for other models
            rm = build(flapping(drag(added_mass=True)))
            ref = hydro.FluidForces(rm, take_gravcomp=True)
            od = mujoco.MjData(om)
            seen, exact = [], []
            prev = Sentinel() if with_sentinel else None
            mujoco.set_mjcb_passive(prev)

            def hook(m, d):
                seen.append(mujoco.get_mjcb_passive())
                if len(seen) == 3:
                    d2 = copy.copy(d)
                    mujoco.mj_forward(m, d2)
                    base = d2.qfrc_spring + d2.qfrc_damper + d2.qfrc_gravcomp
                    exact.append(np.max(np.abs(d2.qfrc_passive - base - ref.generalized(d2)))
                                 <= 1e-12 * np.max(np.abs(d2.qfrc_passive)))
                    mujoco.mj_step(om, od)

            simulate(rm, 0.005, external=hook)
            ok &= mujoco.get_mjcb_passive() is prev and bool(exact) and all(exact)
            ok &= bool(seen) and all(cb is seen[0] and cb is not None and cb is not prev for cb in seen)
            if with_sentinel:
                ok &= not any(mm is rm.model for mm in prev.models) and any(mm is om for mm in prev.models)
            # restored when the external hook raises
            prev = Sentinel() if with_sentinel else None
            mujoco.set_mjcb_passive(prev)
            steps = []

            def failing(m, d):
                steps.append(d.time)
                if len(steps) == 5:
                    raise RuntimeError("hook failed")

            try:
                simulate(rm, 0.01, external=failing)
                ok = False
            except RuntimeError:
                pass
            ok &= len(steps) == 5 and mujoco.get_mjcb_passive() is prev and (prev is None or prev.models == [])
            # restored when the run diverges
            spec = strip_spec(drag(added_mass=True), links=10, mount={"type": "clamped"}, timestep=5e-3)
            spec["rod"]["length"] = 0.1
            spec["rod"]["section"]["width"] = 0.01
            spec["simulation"]["initial_joint_angles"] = [0.01] * 10
            rd = build(spec)
            prev = Sentinel() if with_sentinel else None
            mujoco.set_mjcb_passive(prev)
            try:
                simulate(rd, 0.5)
                ok = False
            except SimulationDiverged:
                pass
            ok &= mujoco.get_mjcb_passive() is prev
            if with_sentinel:
                ok &= not any(mm is rd.model for mm in prev.models)
        # not leaking: a vacuum run after a fluid run is bitwise a fresh one
        mujoco.set_mjcb_passive(None)
        vac = flapping({"model": "none"})
        fresh = simulate(vac, 0.05)
        wet = simulate(flapping(drag(added_mass=True)), 0.05)
        after = simulate(vac, 0.05)
        for name in ("qpos", "qvel", "base_force", "base_torque", "motor_torque", "tip_pos"):
            ok &= np.array_equal(getattr(after, name), getattr(fresh, name))
        ok &= np.max(np.abs(wet.tip_pos - fresh.tip_pos)) > 1e-4
    finally:
        mujoco.set_mjcb_passive(before)
    return bool(ok)


# ------------------------------------------------------------------------------------------ table
def rows(quick: bool):
    """Yield (check, reference, measured) in the doc's order, the slow rows as "(skipped, --quick)"."""
    if quick:
        yield ("clamped strip under a gravity step, time-mean tip deflection, 5 / 10 / 20 links",
               "Euler-Bernoulli `w L^4 / (8 E I)`", "(skipped, --quick)")
        yield ("dominant tip frequency, 5 / 10 / 20 links", "first mode `1.8751^2 sqrt(E I / (rho A L^4))`",
               "(skipped, --quick)")
    else:
        yield from cantilever_rows()
    yield from tapered_row()
    yield from strip_z_row()
    yield from rest_arc_row()
    yield from mirror_row()
    if quick:
        yield ("undamped chain, 26 periods, RK4", "energy conservation", "(skipped, --quick)")
    else:
        yield from energy_row()
    yield from swimmer_row()
    yield ("each drag law on a translated rigid rod and head (magnitude, direction, lift sign)", "closed forms",
           f"{sci(translation_figure(), 1)} relative")
    kernel, callback_ok = slow_reference_figure()
    yield ("fluid kernel vs a slow per-element `mj_objectVelocity` / `mj_applyFT` loop",
           "independent implementation",
           f"{sci(kernel, 1)} relative" + ("" if callback_ok else " (installed callback: FAILED)"))
    yield ("dense rod falling broadside (quadratic, RFT, custom)", "weight - buoyancy = drag",
           f"{sci(terminal_figure(), 1)} relative")
    yield ("neutrally buoyant rod, 1 s", "no motion", f"{sci(neutral_figure(), 1)} m")
    yield ("broadside push from rest (circle C_a = 0.6, strip C_a = 1, overrides)", "`F / (m + m_added)`",
           f"{sci(added_mass_figure(), 1)} relative")
    ratio, expected = frequency_figures()
    yield ("strip's in-water / vacuum natural frequency", "`sqrt(m_s / (m_s + m_a))`",
           f"{ratio:.6f} vs {expected:.6f}")
    circle_drag, strip_stokes = apparent_weight_figures()
    yield ("clamped rod at rest in water, base force", "apparent weight `(m - rho V) g`",
           f"{sci(circle_drag, 1)} (circle, drag); {sci(strip_stokes, 1)} (strip, Stokes: its sag still"
           " ringing down at 0.1 s)")
    accel, creep = gantry_figures()
    yield ("gantry pushed above / below its friction", "`(F - f) / M` / no motion",
           f"{pct(abs(accel), 1)} % / {sci(creep, 1)} m creep in 0.2 s")
    box, visc, ell = native_figures()
    yield ("MuJoCo inertia-box vs our drag law (cd = 1, principal axes)", "MuJoCo's native model", sci(box, 1))
    yield ("MuJoCo viscous drag vs our custom linear law; ellipsoid broadside vs cd = pi/4",
           "MuJoCo's native model", f"{sci(visc, 2)}; {sci(ell, 2)}")
    yield ("terminal velocity, native vs callback", "each other", sci(native_terminal_figure(), 1))
    yield ("callback installed only during a run, restored on error, not leaking", "MuJoCo's callback slot",
           "exact" if callback_contract_holds() else "FAILED (run tests/test_native_and_callback.py)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="skip the gravity-step cantilever and the 10 s RK4 energy run (the slowest rows)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    lines = ["| check | reference | measured |", "|---|---|---|"]
    t_row = t0
    for check, reference, measured in rows(args.quick):
        now = time.perf_counter()
        print(f"[{now - t0:6.1f} s, row {now - t_row:5.1f} s] {check}", file=sys.stderr, flush=True)
        t_row = now
        lines.append(f"| {check} | {reference} | {measured} |")
    print("\n".join(lines))
    print(f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
