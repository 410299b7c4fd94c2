"""The angle-driven elastic filament of Wiggins & Goldstein (1998) against its linear theory.

A filament of length L = 1 m and bending stiffness EI = 1 N m^2 in a linear resistive fluid
(xi_par = xi_perp / 2) has its base angle driven as theta0 sin(2 pi f t) at f = 1 Hz, the base pinned
(a hinge mount with a stiff position servo). The sperm number Sp = L (xi_perp omega / EI)^(1/4) sets
xi_perp. Its small-amplitude theory, solved here: the deflection h = Re[H(x) e^(i omega t)] obeys

    EI H'''' = (rho_A omega^2 - i omega xi_perp) H,   H(0) = 0, H'(0) = theta0, H''(L) = H'''(L) = 0

(the line mass rho_A kept, 1 % of the drag at the drive; the clamped-angle, force- and torque-free
problem). Its four exponential solutions e^(k x), k^4 = (rho_A omega^2 - i omega xi_perp) / EI, make
the boundary conditions a dense 4 x 4 complex solve. The cycle-mean propulsive force is
(xi_perp - xi_par) int_0^L <dh/dt dh/dx> dx. The simulation's is the cycle mean of the fluid force
on the filament, re-evaluated from the sampled states with the compiled law; it is normalised by the
amplitude the servo actually reached (its first harmonic), as the theory is linear in theta0.

The PRB chain (20 links) must match within 1.5 % on the explicit path at a small step, and within
2 % at dt = 1e-3 s (1000 steps a period) on the implicit path (:mod:`prb_swim.engine.implicit`),
where the explicit path diverges.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from prb_swim.core.errors import SimulationDiverged
from prb_swim.engine import hydro, implicit
from prb_swim.engine.build import build
from prb_swim.engine.metrics import cycle_mean
from prb_swim.engine.simulate import simulate

L, EI, F, LINKS = 1.0, 1.0, 1.0, 20
OMEGA = 2 * math.pi * F
DIAMETER = 0.01                                # [m] (any: only EI and the line mass enter)
THETA0 = 0.02                                  # [rad] base amplitude: small, the theory is linear
INERTIA = 0.01                                 # rho_A omega / xi_perp: nearly inertia-free
_X, _W = np.polynomial.legendre.leggauss(200)   # quadrature of the thrust integral over [0, L]


def xi_perp(sp: float) -> float:
    return sp ** 4 * EI / (L ** 4 * OMEGA)


def filament(sp: float, links: int = LINKS, implicit_drag: bool = True) -> dict:
    xi = xi_perp(sp)
    rho_a = INERTIA * xi / OMEGA
    area = math.pi * DIAMETER ** 2 / 4
    return {
        "name": f"wiggins_goldstein_sp{sp:g}",
        "rod": {"length": L, "links": links, "section": {"shape": "circle", "diameter": DIAMETER},
                "material": {"youngs_modulus": EI / (math.pi * DIAMETER ** 4 / 64), "density": rho_a / area},
                "bending": "planar", "bending_axis": "y"},
        "mount": {"type": "hinge"},
        "motor": {"control": "position", "kp": 1e3, "kv": 0.0, "amplitude_deg": math.degrees(THETA0),
                  "frequency": F},
        "environment": {"gravity": [0.0, 0.0, 0.0],
                        "fluid": {"model": "stokes", "preset": "custom", "cn": xi, "ct_linear": xi / 2,
                                  "added_mass": False, "implicit": implicit_drag}},
        "simulation": {"timestep": 1e-3, "duration": 2.0 / F, "sample_rate": 100.0 * F},
    }


def theory(sp: float, inertia: float = INERTIA):
    """(cycle-mean thrust [N] for THETA0, slope(x) -> H'(x) / theta0 (complex)) of the linear theory."""
    xi = xi_perp(sp)
    rho_a = inertia * xi / OMEGA
    k = complex((rho_a * OMEGA ** 2 - 1j * OMEGA * xi) / EI) ** 0.25 * np.array([1, 1j, -1, -1j])
    bc = np.array([np.ones(4), k, k ** 2 * np.exp(k * L), k ** 3 * np.exp(k * L)])
    c = np.linalg.solve(bc, np.array([0.0, 1.0, 0.0, 0.0]))
    x, w = 0.5 * L * (_X + 1), 0.5 * L * _W
    E = np.exp(np.outer(x, k))
    H, dH = E @ c, E @ (c * k)
    thrust = (xi - xi / 2) * np.sum(w * 0.5 * np.real(1j * OMEGA * H * np.conj(dH))) * THETA0 ** 2
    return -thrust, (lambda s: np.exp(np.outer(np.atleast_1d(s), k)) @ (c * k))


def periodic_start(rm, slope) -> np.ndarray:
    """Rod joint angles [rad] of the theory's shape at t = 0 for the drive theta0 sin(omega t): each
    joint takes the slope change over its element (joints at element centres)."""
    s = np.asarray(rm.geometry.s_joint)
    half = 0.5 * L / rm.spec.n_links
    psi = lambda x: np.real(-1j * THETA0 * slope(x))      # rotation angle about y (= -dh/dx: same theory)
    return psi(np.minimum(s + half, L)) - psi(np.maximum(s - half, 0.0))


def fluid_force_x(rm, traj) -> np.ndarray:
    m = rm.model
    ff = hydro.FluidForces(rm)
    d = mujoco.MjData(m)
    rod = np.array([rm.body_id(n) for n in rm.body_names])
    out = np.empty(len(traj.t))
    q = np.zeros(m.nv)
    for k in range(len(traj.t)):
        d.qpos[:], d.qvel[:] = traj.qpos[k], traj.qvel[k]
        mujoco.mj_forward(m, d)
        q[:] = 0.0
        ff.apply(d, q)
        out[k] = ff.wrench[rod, 3].sum()
    return out


def simulated_thrust(sp: float, dt: float, implicit_drag: bool, links: int = LINKS) -> float:
    """Cycle-mean thrust [N] over the second cycle, normalised to the amplitude THETA0."""
    rm = build(filament(sp, links, implicit_drag))
    _, slope = theory(sp)
    tr = simulate(rm, timestep=dt, initial_joint_angles=periodic_start(rm, slope))
    t0 = 1.0 / F
    thrust = -cycle_mean(tr.t, fluid_force_x(rm, tr), F, start=t0)
    sel = (tr.t >= t0 - 1e-9) & (tr.t < 2.0 / F - 1e-9)
    amp = abs(2 * np.mean(tr.motor_angle[sel] * np.exp(-1j * OMEGA * tr.t[sel])))
    return thrust * (THETA0 / amp) ** 2


def explicit_step(sp: float) -> float:
    """Half the explicit path's stable step (the engine's estimate), rounded down to divide the
    sampling interval (1/100 of the period)."""
    limit = implicit.step_limits(build(filament(sp, implicit_drag=False)))["explicit"]
    return 1.0 / (100 * F * math.ceil(1.0 / (100 * F * 0.5 * limit)))


def test_theory_optimum_near_sperm_number_two():
    """The theory's normalised thrust T / (xi_perp omega L^2 theta0^2), inertia-free, peaks at
    ~0.030 near Sp 1.9 (Wiggins & Goldstein's optimum for this problem)."""
    sps = np.linspace(1.0, 4.0, 61)
    norm = [theory(s, 1e-9)[0] / (xi_perp(s) * OMEGA * L ** 2 * THETA0 ** 2) for s in sps]
    best = int(np.argmax(norm))
    assert 1.75 < sps[best] < 2.05
    assert 0.029 < norm[best] < 0.031


@pytest.mark.parametrize("sp", [2.0, 4.0])
def test_thrust_matches_linear_theory_explicit_small_step(sp):
    dt = explicit_step(sp)
    T, _ = theory(sp)
    err = simulated_thrust(sp, dt, implicit_drag=False) / T - 1
    assert abs(err) < 0.015, f"Sp {sp}: {100 * err:+.2f} % at dt {dt:.3g} s"


@pytest.mark.parametrize("sp", [2.0, 4.0])
def test_thrust_matches_linear_theory_implicit_at_drive_step(sp):
    T, _ = theory(sp)
    err = simulated_thrust(sp, 1e-3, implicit_drag=True) / T - 1
    assert abs(err) < 0.02, f"Sp {sp}: {100 * err:+.2f} % at dt 1e-3 s"


def test_explicit_path_diverges_at_drive_step():
    """The switch: at dt = 1e-3 s, 70x the explicit path's stable step, the explicit drag blows up."""
    rm = build(filament(2.0, implicit_drag=False))
    assert implicit.step_limits(rm)["explicit"] < 1e-4
    with pytest.raises(SimulationDiverged):
        simulate(rm, 0.1, timestep=1e-3)


def test_implicit_and_explicit_agree_where_both_stable():
    """At the explicit path's own stable step (Sp 4), the two paths give the same thrust to 0.1 %."""
    dt = explicit_step(4.0)
    a = simulated_thrust(4.0, dt, implicit_drag=False)
    b = simulated_thrust(4.0, dt, implicit_drag=True)
    assert abs(b / a - 1) < 1e-3


def _thrust_5_links(dt: float, scheme: str) -> float:
    spec = filament(2.0, links=5)
    spec["environment"]["fluid"]["implicit_scheme"] = scheme
    rm = build(spec)
    _, slope = theory(2.0)
    tr = simulate(rm, timestep=dt, initial_joint_angles=periodic_start(rm, slope))
    return -cycle_mean(tr.t, fluid_force_x(rm, tr), F, start=1.0 / F)


@pytest.mark.parametrize("scheme, order", [("euler", 1), ("midpoint", 2)])
def test_implicit_scheme_convergence_order(scheme, order):
    """Halving the step divides the implicit step's thrust error by 2 (Euler) or 4 (midpoint): the
    successive differences of a 5-link filament (Sp 2) at dt = 0.01/22, 0.01/44, 0.01/88 s (the last
    near the explicit path's stable step, where no mode is much stiffer than 1/dt). Measured ratios
    2.00 and 4.00; the midpoint's error at 0.01/88 s is 1e-6 of the thrust, Euler's 1.8e-3."""
    t = [_thrust_5_links(0.01 / n, scheme) for n in (22, 44, 88)]
    ratio = (t[0] - t[1]) / (t[1] - t[2])
    assert ratio == pytest.approx(2 ** order, rel=0.05)
