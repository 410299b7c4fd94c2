"""Beam physics of the PRB chain against closed forms and symmetries (no fluid).

Every check compares the chain with something it was not built from: Euler-Bernoulli deflection and
the first cantilever mode, an independent numerical Euler-Bernoulli integration for a tapered rod,
the circular arc of a rest-curved rod, energy conservation, and mirror symmetry. Where the expected
discretisation error has a closed form it is derived in the test and asserted too.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import minimize_scalar

from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.stability import stable_timestep

G = 9.81


# ------------------------------------------------------------------------------------------------
# helpers
def _rod_spec(length, links, section, material, *, gravity=(0.0, 0.0, -G), mount=None, **rod):
    spec = {"rod": {"length": length, "links": links, "section": section, "material": material, **rod},
            "mount": mount or {"type": "clamped"},
            "environment": {"gravity": list(gravity), "fluid": {"model": "none"}}}
    return spec


def _stiffness(model):
    """Per-dof joint stiffness k [N m/rad] (MuJoCo 4 stores a polynomial 3-vector per joint)."""
    k = np.zeros(model.nv)
    for j in range(model.njnt):
        k[model.jnt_dofadr[j]] = np.ravel(model.jnt_stiffness[j])[0]
    return k


def _site(rm, name):
    return mujoco.mj_name2id(rm.model, mujoco.mjtObj.mjOBJ_SITE, name)


def _static_solve(rm, tol=1e-14, maxit=100):
    """Equilibrium of a clamped chain: spring torque balances gravity (qfrc_passive = qfrc_bias at qvel=0).

    Fixed-point iteration q += (qfrc_passive - qfrc_bias) / k; it converges because gravity's
    geometric stiffness is tiny next to the joint springs for a small deflection.
    """
    m = rm.model
    d = mujoco.MjData(m)
    k = _stiffness(m)
    for _ in range(maxit):
        mujoco.mj_forward(m, d)
        step = (d.qfrc_passive - d.qfrc_bias) / k
        d.qpos[:] += step  # clamped mount: every dof is a hinge with qposadr == dofadr
        if np.max(np.abs(step)) < tol:
            break
    else:
        raise AssertionError("static solve did not converge")
    mujoco.mj_forward(m, d)
    return d


def _fit_frequency(t, x, f_lo, f_hi):
    """Frequency [Hz] of the best-fitting sinusoid c + a cos(wt) + b sin(wt) in [f_lo, f_hi].

    A least-squares fit over many periods is insensitive to the (orthogonal) higher modes; a grid
    search first avoids locking onto a side lobe, then a bounded scalar search refines.
    """
    def resid(w):
        X = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
        c, *_ = np.linalg.lstsq(X, x, rcond=None)
        return float(np.sum((X @ c - x) ** 2))

    grid = 2 * math.pi * np.linspace(f_lo, f_hi, 301)
    i = int(np.argmin([resid(w) for w in grid]))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    r = minimize_scalar(resid, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * grid[i]})
    return r.x / (2 * math.pi)


def _mean_over_periods(t, x, f):
    """Time mean of x over the largest whole number of periods 1/f from t[0] (interpolated ends)."""
    k = int((t[-1] - t[0]) * f)
    tg = np.linspace(t[0], t[0] + k / f, 400 * k + 1)
    return float(np.trapezoid(np.interp(tg, t, x), tg) / (tg[-1] - tg[0]))


# ------------------------------------------------------------------------------------------------
# 1. cantilever strip under a gravity step: mean deflection and first mode converge to Euler-Bernoulli
STRIP = dict(length=0.15, width=0.02, thickness=0.001, E=2e10, rho=1850.0)


def test_cantilever_step_load_converges_to_euler_bernoulli():
    L, b, h, E, rho = (STRIP[k] for k in ("length", "width", "thickness", "E", "rho"))
    area, inertia = b * h, b * h ** 3 / 12
    w = rho * area * G
    delta_eb = w * L ** 4 / (8 * E * inertia)  # 0.46 % of L: linear regime
    f1 = 1.8751 ** 2 * math.sqrt(E * inertia / (rho * area * L ** 4)) / (2 * math.pi)  # 23.6 Hz
    defl_err, freq_err = {}, {}
    for n in (5, 10, 20):
        rm = build(_rod_spec(L, n, {"shape": "rectangle", "width": b, "thickness": h},
                             {"youngs_modulus": E, "density": rho}))
        # Zero damping; released straight with gravity on, the tip oscillates about the static
        # deflection, so the mean over whole periods is the static value.
        tr = simulate(rm, 12.0 / f1, timestep=stable_timestep(rm.model, 0.5), sample_rate=50 * f1)
        z = -tr.tip_pos[:, 2]
        peak = np.fft.rfftfreq(len(z), tr.t[1] - tr.t[0])[np.argmax(np.abs(np.fft.rfft(z - z.mean())))]
        f = _fit_frequency(tr.t, z, 0.8 * peak, 1.2 * peak)
        defl_err[n] = _mean_over_periods(tr.t, z, f) / delta_eb - 1
        freq_err[n] = f / f1 - 1
        # Discrete closed form of the joint rule (joint at each element centre, k = EI/l, exact
        # lumped moments): tip = sum_j M(s_j) l / EI (L - s_j) is the midpoint rule for
        # int (L-s)^3, whose error for a cubic is exactly l^2/24 [f']_0^L, i.e. -1/(2 N^2).
        # Measured agreement ~2e-5 (dynamic residue + geometric nonlinearity); 1e-4 allowed.
        assert defl_err[n] == pytest.approx(-1.0 / (2 * n * n), abs=1e-4), (n, defl_err[n])
    # Convergence: errors shrink with links, at second order (a 1/N rule would give ratios ~2).
    assert abs(defl_err[5]) > abs(defl_err[10]) > abs(defl_err[20])
    assert abs(freq_err[5]) > abs(freq_err[10]) > abs(freq_err[20])
    assert abs(defl_err[10] / defl_err[20]) > 3.0
    assert abs(freq_err[10] / freq_err[20]) > 3.0
    # Required < 3 % at 20 links; measured -0.127 % (deflection) and +0.058 % (frequency).
    assert abs(defl_err[20]) < 0.002
    assert abs(freq_err[20]) < 0.001


# ------------------------------------------------------------------------------------------------
# 2. energy of an undamped chain in vacuum (springs + gravity, large swinging motion)
def _energies(m, d):
    """(kinetic, spring, gravity) energy [J] at d's forwarded state: 0.5 v'Mv, 0.5 sum k q^2, -sum m g.x."""
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)  # mujoco >= 4 takes d
    ke = 0.5 * d.qvel @ M @ d.qvel
    spring = 0.5 * np.sum(_stiffness(m) * d.qpos ** 2)
    grav = -np.sum(m.body_mass * (d.xipos @ m.opt.gravity))
    return ke, spring, grav


def _energy_run(rm, dt, q0, duration):
    tr = simulate(rm, duration, timestep=dt, sample_rate=200.0, initial_joint_angles=q0)
    m = rm.model
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    own, native = [], []
    for qp, qv in zip(tr.qpos, tr.qvel):
        d.qpos[:], d.qvel[:] = qp, qv
        mujoco.mj_forward(m, d)
        own.append(_energies(m, d))
        native.append(d.energy.sum())
    m.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    return tr, np.array(own), np.array(native)


def test_undamped_chain_conserves_energy():
    L, dia, E, rho, n = 0.3, 0.004, 5e6, 1100.0, 6
    # A soft clamped rod (w L^3 / EI ~ 60) released from a bent pose: it swings like a sprung
    # pendulum, exchanging kinetic, spring and gravity energy in comparable amounts.
    spec = _rod_spec(L, n, {"shape": "circle", "diameter": dia}, {"youngs_modulus": E, "density": rho})
    spec["simulation"] = {"integrator": "rk4"}
    rm = build(spec)
    dt0 = stable_timestep(rm.model, 0.5)
    q0 = 0.3 * np.linspace(1.0, -0.75, n)
    duration = 10.0
    drift = {}
    for div in (4, 8):
        tr, e, native = _energy_run(rm, dt0 / div, q0, duration)
        total = e.sum(axis=1)
        ke_max = e[:, 0].max()
        # MuJoCo's own energy (mjENBL_ENERGY) includes the joint springs: it equals ours to round-off.
        assert np.max(np.abs(native - total)) < 1e-12 * ke_max
        # The exchange is real: spring and gravity energy each swing by a large part of KE_max.
        assert np.ptp(e[:, 1]) > 0.5 * ke_max and np.ptp(e[:, 2]) > 0.5 * ke_max
        drift[div] = np.ptp(total) / ke_max
    # Many periods: count the tip's zero crossings about its mean (~2.5 Hz -> ~25 periods).
    z = tr.tip_pos[:, 2] - tr.tip_pos[:, 2].mean()
    periods = np.count_nonzero(np.diff(np.sign(z)) != 0) / 2
    assert periods >= 15
    # RK4 at omega_max dt = 1/8: energy spread measured 2.2e-5 of KE_max over 10 s; allow 2e-4.
    assert drift[8] < 2e-4
    # ... and the spread is integration error, not a leak in the model: it shrinks at high order
    # when dt halves (RK4 -> 16x; measured ~58x); a non-conservative force would not vanish.
    assert drift[4] / drift[8] > 8.0


# ------------------------------------------------------------------------------------------------
# 3. tapered circular cantilever: static tip deflection vs numerical Euler-Bernoulli
def _eb_tapered_tip(L, d0, d1, E, rho, n_grid=200001):
    """Tip deflection [m] and the midpoint-rule error coefficient of a tapered cantilever under self-weight.

    Independent of the model: curvature M(s) / (E I(s)) integrated twice on a fine grid, with
    M(s) = int_s^L w(sigma) (sigma - s) dsigma obtained by integrating the load twice from the tip.
    Also returns c such that the PRB joint rule (joint at each element centre, k = 1 / int ds/EI,
    exact lumped moments) has the leading relative error c / N^2:
    tip_N = sum_j F(s_j) C_j with F = M (L - s), C_j = int_elem 1/EI, whose expansion about the
    element centre gives error -(l^2 / 24) int (2 F' c' + F'' c) ds, c = 1/EI.
    """
    s = np.linspace(0.0, L, n_grid)
    dia = d0 + (d1 - d0) * s / L
    w = rho * math.pi * dia ** 2 / 4 * G
    EI = E * math.pi * dia ** 4 / 64
    shear = -cumulative_trapezoid(w[::-1], s[::-1], initial=0.0)[::-1]      # int_s^L w
    moment = -cumulative_trapezoid(shear[::-1], s[::-1], initial=0.0)[::-1]  # int_s^L shear
    slope = cumulative_trapezoid(moment / EI, s, initial=0.0)
    defl = cumulative_trapezoid(slope, s, initial=0.0)
    c = 1.0 / EI
    F = moment * (L - s)
    Fp = np.gradient(F, s)
    coef = -(L ** 2 / 24) * np.trapezoid(2 * Fp * np.gradient(c, s) + np.gradient(Fp, s) * c, s) \
        / np.trapezoid(F * c, s)
    return defl[-1], coef


def test_tapered_cantilever_static_deflection():
    L, d0, d1, E, rho = 0.3, 0.010, 0.004, 2e9, 1150.0
    ref, coef = _eb_tapered_tip(L, d0, d1, E, rho)
    assert 1e-3 < ref / L < 1e-2  # small deflection (0.18 % of L): linear theory applies
    err = {}
    for n in (10, 20):
        rm = build(_rod_spec(L, n, {"shape": "circle", "base_diameter": d0, "tip_diameter": d1},
                             {"youngs_modulus": E, "density": rho}))
        d = _static_solve(rm)
        err[n] = -d.site_xpos[_site(rm, "site_tip")][2] / ref - 1
    # Required < 1 % at 20 links; measured +0.32 % at 10 and +0.080 % at 20 links (the taper
    # changes the joint rule's error coefficient from the uniform rod's -1/2 to +0.32).
    assert abs(err[20]) < 0.002
    # Second-order convergence to the Euler-Bernoulli solution ...
    assert 3.5 < err[10] / err[20] < 4.5
    # ... with the derived leading coefficient (0.321): measured deviation 4e-6 at 20 links
    # (the O(1/N^4) remainder); 3e-5 allowed.
    assert err[20] == pytest.approx(coef / 20 ** 2, abs=3e-5)


# ------------------------------------------------------------------------------------------------
# 4. rest curvature: the rod rests in its arc
@pytest.mark.parametrize("case", ["planar_y", "planar_z", "spatial_yz"])
def test_rest_curvature_holds_circular_arc(case):
    L = 0.2
    kap = 1.5 * math.pi / L  # a 270 degree arc
    if case == "planar_y":
        rod = {"bending_axis": "y", "rest_curvature": kap}
        ky, kz = kap, 0.0
    elif case == "planar_z":
        rod = {"bending_axis": "z", "rest_curvature": kap}
        ky, kz = 0.0, kap
    else:  # curvature vector (0, ky, kz) with no twist: a circle in a tilted plane
        ky, kz = 0.6 * kap, 0.8 * kap
        rod = {"bending": "spatial", "torsion": True, "rest_curvature": [ky, kz]}
    # Exact arc: the frame turns about the fixed axis u = (0, ky, kz)/|k|; the centreline leaves
    # along x and bends towards u x e_x = (0, kz, -ky)/|k| (about +y, x turns to -z).
    arc = (np.array([1.0, 0.0, 0.0]) * math.sin(kap * L) / kap
           + np.array([0.0, kz, -ky]) / kap * (1 - math.cos(kap * L)) / kap)
    errs = {}
    for n in (5, 10, 20):
        rm = build(_rod_spec(L, n, {"shape": "rectangle", "width": 0.01, "thickness": 0.002},
                             {"youngs_modulus": 2e9, "density": 1200.0}, gravity=(0.0, 0.0, 0.0), **rod))
        tr = simulate(rm, 0.05, timestep=stable_timestep(rm.model, 0.5), sample_rate=1000.0)
        # No load: the stress-free arc is an equilibrium (qpos = 0 is the rest shape).
        assert np.max(np.abs(tr.joint_angles)) < 1e-12
        assert np.max(np.abs(tr.tip_pos - tr.tip_pos[0])) < 1e-12 * L
        tip = tr.tip_pos[-1]
        # Derived discretisation error: the chain's link directions are the arc's tangents at the
        # cell centres (midpoint rule, error +l^3 k^2 e/24 per cell) plus two half cells at the
        # ends (-k l^2 e'(0)/8 and +k l^2 e'(kL)/8); summed this is tip = (1 - (k l)^2 / 12) arc
        # + O((k l)^4). Measured remainder (k l)^4 / 720; (k l)^4 / 300 allowed.
        kl = kap * L / n
        pred = (1 - kl ** 2 / 12) * arc
        assert np.linalg.norm(tip - pred) < kl ** 4 / 300 * np.linalg.norm(arc), (n, tip, pred)
        errs[n] = np.linalg.norm(tip - arc) / np.linalg.norm(arc)
    # Converges to the arc at second order (0.46 % at 20 links for this 270 degree arc).
    assert errs[5] > errs[10] > errs[20]
    assert 3.5 < errs[10] / errs[20] < 4.5
    assert errs[20] < 0.005


# ------------------------------------------------------------------------------------------------
# 5. mirror symmetry of a spatial rod
def test_spatial_rod_mirror_symmetry():
    # Gravity along -y lies in the mirror plane z = 0, so z -> -z is a symmetry. A reflection flips
    # the pseudovector components about x and y: hinge_y and twist angles change sign, hinge_z not.
    L, n = 0.2, 8
    rm = build(_rod_spec(L, n, {"shape": "rectangle", "width": 0.006, "thickness": 0.003},
                         {"youngs_modulus": 5e7, "density": 1100.0}, gravity=(0.0, -G, 0.0),
                         bending="spatial", torsion=True))
    names = rm.joint_names
    s = rm.geometry.s_joint / L
    q = np.zeros(len(names))
    flip = np.ones(len(names))
    for i, nm in enumerate(names):
        j = int(nm.rsplit("_", 1)[1])
        if nm.startswith("hinge_y"):
            q[i], flip[i] = 0.04 * (1.0 - s[j]), -1.0
        elif nm.startswith("hinge_z"):
            q[i] = 0.02 * math.cos(math.pi * s[j])
        else:
            q[i], flip[i] = 0.01 * s[j], -1.0
    # Smooth initial shapes and dt at a quarter of the linear limit: large random bends with torsion
    # pump the stiff, light twist modes and can make implicitfast diverge at safety 0.5.
    dt = stable_timestep(rm.model, 0.25)
    a = simulate(rm, 1.0, timestep=dt, sample_rate=500.0, initial_joint_angles=q)
    b = simulate(rm, 1.0, timestep=dt, sample_rate=500.0, initial_joint_angles=q * flip)
    # The motion is genuinely three-dimensional, so the check is not trivially z = 0.
    assert np.ptp(a.tip_pos[:, 2]) > 0.01 * L and np.ptp(a.tip_pos[:, 1]) > 0.01 * L
    mirrored = b.tip_pos * np.array([1.0, 1.0, -1.0])
    # Round-off only (measured: bit-identical); 1e-9 L allowed.
    assert np.max(np.abs(a.tip_pos - mirrored)) < 1e-9 * L
    assert np.max(np.abs(a.joint_angles - b.joint_angles * flip)) < 1e-9


# ------------------------------------------------------------------------------------------------
# 6. a spatial strip bent about its local z uses I_z
def test_spatial_strip_bends_about_z_with_iz():
    L, b, h, E, rho = 0.15, 0.004, 0.002, 2e9, 1200.0
    Iy, Iz = b * h ** 3 / 12, h * b ** 3 / 12  # I_z = 4 I_y: the wrong moment would be 4x off
    w = rho * b * h * G
    delta = w * L ** 4 / (8 * E * Iz)  # 0.19 % of L
    err = {}
    for n in (10, 20):
        # euler_deg = [90, 0, 0] turns the rod's local y onto world z: gravity acts along local -y.
        rm = build(_rod_spec(L, n, {"shape": "rectangle", "width": b, "thickness": h},
                             {"youngs_modulus": E, "density": rho}, bending="spatial",
                             mount={"type": "clamped", "euler_deg": [90.0, 0.0, 0.0]}))
        d = _static_solve(rm)
        tip = d.site_xpos[_site(rm, "site_tip")]
        qy = d.qpos[[rm.model.joint(nm).qposadr[0] for nm in rm.joint_names if nm.startswith("hinge_y")]]
        assert np.max(np.abs(qy)) < 1e-15  # no out-of-plane (about-y) bending at all
        assert abs(tip[1]) < 1e-15
        err[n] = -tip[2] / delta - 1
        # Same discrete closed form as test 1: -1/(2 N^2) (measured to 3e-6).
        assert err[n] == pytest.approx(-1.0 / (2 * n * n), abs=1e-4)
    assert abs(err[20]) < 0.002  # measured -0.125 %
    assert abs(err[20] + 1 - Iy / Iz) > 0.5  # and far from what I_y would give (0.25 x)


# ------------------------------------------------------------------------------------------------
# constant-strain sections (the piecewise-constant-strain discretisation of 000/001)
def _ritz_tip_deflection(force, ei, length, sections):
    """Tip deflection [m] of a uniform cantilever under a tip force whose curvature is constant on
    each of ``sections`` equal pieces (the Ritz solution): kappa_s = F (L - x_s) / EI at the piece's
    midpoint x_s, w = sum_s kappa_s int_s (L - x) dx = F / EI sum_s (L - x_s)^2 L_s (1 piece: F L^3 / 4EI,
    many: F L^3 / 3EI)."""
    ls = length / sections
    mids = (np.arange(sections) + 0.5) * ls
    return force / ei * float(np.sum((length - mids) ** 2 * ls))


@pytest.mark.parametrize("sections", [1, 3, 0])
def test_constant_strain_sections_give_the_ritz_deflection(sections):
    """A 12-link uniform cantilever under a small tip force, settled by heavy joint damping: with its
    joints in S constant-strain sections (joint equalities) the tip deflects by the Ritz solution for
    S pieces of constant curvature (S = 0: every joint free, the chain's own 12 pieces), and every
    joint of a section turns by the same angle."""
    L, n, dia, E = 0.3, 12, 0.01, 2e8
    ei = E * math.pi * dia ** 4 / 64
    force = 1e-3 * 3 * ei / L ** 2                     # tip deflection ~ 0.1 % of L: small-deflection theory
    rod = {"joint_damping": 0.05, "bending_axis": "y"}
    if sections:
        rod["sections"] = sections
    spec = _rod_spec(L, n, {"shape": "circle", "diameter": dia}, {"youngs_modulus": E, "density": 1000.0},
                     gravity=(0.0, 0.0, 0.0), **rod)
    spec["simulation"] = {"timestep": 2e-5, "duration": 1.5, "sample_rate": 100.0}
    rm = build(spec)
    assert rm.model.neq == (n - sections if sections else 0)
    tip = _site(rm, "site_tip")
    body = int(rm.model.site_bodyid[tip])

    def push(m, d):
        d.qfrc_applied[:] = 0.0
        mujoco.mj_applyFT(m, d, np.array([0.0, 0.0, force]), np.zeros(3), d.site_xpos[tip], body, d.qfrc_applied)

    tr = simulate(rm, 1.5, sample_rate=100.0, external=push)
    d = mujoco.MjData(rm.model)
    d.qpos[:] = tr.qpos[-1]
    mujoco.mj_forward(rm.model, d)
    w = float(d.site_xpos[tip][2])
    expected = _ritz_tip_deflection(force, ei, L, sections or n)
    assert abs(w) == pytest.approx(expected, rel=5e-3)
    assert abs(tr.qvel[-1]).max() < 1e-3 * abs(tr.qpos[-1]).max() / 0.01     # settled
    if sections:
        q = tr.qpos[-1].reshape(sections, n // sections)
        np.testing.assert_allclose(q, q[:, :1] * np.ones_like(q), rtol=5e-3)   # the soft constraint's give
    # the closed forms bracket the continuum: one piece 3/4 of it, three 35/36
    assert _ritz_tip_deflection(1.0, 1.0, 1.0, 1) == pytest.approx(0.25)
    assert _ritz_tip_deflection(1.0, 1.0, 1.0, 3) == pytest.approx(35 / 108)
