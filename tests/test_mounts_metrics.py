"""Mounts, motors and metrics: each against a conservation law or a closed form."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from prb_swim.engine import metrics
from prb_swim.engine.build import build
from prb_swim.core.errors import InputError
from prb_swim.engine.metrics import cycle_mean, mean_speed
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec
from prb_swim.systems import rod as rod_system
from prb_swim.engine.build import retimed


def rod(**kw):
    r = {"length": 0.1, "links": 4, "section": {"shape": "circle", "diameter": 0.005},
         "material": {"youngs_modulus": 1e8, "density": 1200.0}, "joint_damping": 1e-4}
    r.update(kw)
    return r


def _swimmer_com_drift(dt, integrator):
    spec = {"rod": rod(), "head": {"shape": "sphere", "diameter": 0.03, "mass": 0.02},
            "mount": {"type": "free"},
            "motor": {"control": "position", "kp": 0.05, "kv": 1e-4, "amplitude_deg": 30, "frequency": 4.0},
            "environment": {"gravity": [0.0, 0.0, 0.0]},
            "simulation": {"timestep": dt, "integrator": integrator}}
    coms = []
    traj = simulate(spec, 0.5, external=lambda m, d: coms.append(d.subtree_com[0].copy()))
    return np.ptp(np.array(coms[1:]), axis=0).max(), np.ptp(traj.tip_pos, axis=0).max()


def test_free_swimmer_in_vacuum_conserves_momentum():
    # A head with a flapping tail, no gravity, no fluid: only internal forces act, so the centre of
    # mass must stay put. MuJoCo integrates in joint space, so the discrete drift is an integration
    # error: first order for the Euler-type integrators (halves with dt), far smaller with RK4.
    drift1, travel = _swimmer_com_drift(1e-4, "implicitfast")
    drift2, _ = _swimmer_com_drift(5e-5, "implicitfast")
    assert travel > 0.01                              # the tail really moved (m)
    assert drift1 < 3e-4 * travel                     # measured 1.4e-4 x travel
    assert drift2 / drift1 == pytest.approx(0.5, rel=0.05)
    drift_rk4, _ = _swimmer_com_drift(5e-5, "rk4")
    assert drift_rk4 < 1e-6 * travel                  # measured 3.7e-7 x travel


def test_gantry_friction_holds_below_and_slides_above():
    # Carriage of mass M on x-y slides with friction loss f: a push F < f leaves it still; F > f
    # accelerates it at (F - f) / M (MuJoCo's frictionloss is a Coulomb force).
    M, f = 0.5, 0.2
    spec = {"rod": rod(), "head": {"shape": "box", "length": 0.05, "width": 0.05, "height": 0.05, "mass": M},
            "mount": {"type": "gantry", "frictionloss": f},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-4}}
    rm = build(spec)
    m_total = float(sum(rm.model.body_mass[1:]))
    hid = rm.body_id("head")
    for F, expect_move in ((0.5 * f, False), (3.0 * f, True)):
        def push(model, data, F=F):
            data.xfrc_applied[hid, 0] = F
        traj = simulate(rm, 0.2, external=push)
        x = traj.head_pos[:, 0]
        if not expect_move:
            # MuJoCo's dry friction is a soft constraint (time constant 2 dt here): it creeps
            # slightly; measured 4e-7 m in 0.2 s at half the friction force.
            assert abs(x[-1] - x[0]) < 2e-6
        else:
            t = traj.t
            a = 2 * (x[-1] - x[0]) / t[-1] ** 2
            assert a == pytest.approx((F - f) / m_total, rel=0.005)   # measured 0.05 %


def test_arm_keeps_the_head_on_its_circle():
    R = 0.3
    spec = {"rod": rod(), "head": {"shape": "cylinder", "length": 0.07, "diameter": 0.07, "mass": 0.3},
            "mount": {"type": "arm", "radius": R, "inertia": 1e-3},
            "environment": {"gravity": [0.0, 0.0, -9.81]}, "simulation": {"timestep": 1e-4}}
    rm = build(spec)
    hid = rm.body_id("head")

    def push(model, data):
        data.xfrc_applied[hid, 1] = 0.05   # tangential push at the head
    traj = simulate(rm, 0.3, external=push)
    r = np.linalg.norm(traj.head_pos[:, :2], axis=1)
    assert np.max(np.abs(r - R)) < 1e-9
    assert np.ptp(traj.head_pos[:, 2]) < 1e-9
    ang = np.unwrap(np.arctan2(traj.head_pos[:, 1], traj.head_pos[:, 0]))
    assert ang[-1] > 0.01                              # it turned, the way it was pushed


def test_position_servo_tracks_and_torque_limit_holds():
    spec = {"rod": rod(), "mount": {"type": "hinge"},
            "motor": {"control": "position", "kp": 2.0, "kv": 0.01, "amplitude_deg": 10.0, "frequency": 1.0},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-4}}
    traj = simulate(spec, 1.0)
    cmd = np.radians(10.0) * np.sin(2 * math.pi * traj.t)
    assert np.max(np.abs(traj.motor_angle - cmd)) < 0.05 * np.radians(10.0)
    spec["motor"]["torque_limit"] = 1e-4
    traj = simulate(spec, 0.5)
    assert np.max(np.abs(traj.motor_torque)) <= 1e-4 * (1 + 1e-9)
    # power is torque times speed, sample by sample
    np.testing.assert_allclose(traj.motor_power, traj.motor_torque * traj.motor_speed)


def test_hinge_base_torque_balances_the_motor_in_vacuum():
    # A rigid-ish rod spun up by the motor, no gravity: the torque the rod exerts on its base about
    # the motor axis is minus d(H)/dt of the rod; with the motor joint massless the actuator torque
    # equals the torque transmitted, so base torque = -motor torque (about the axis).
    spec = {"rod": rod(links=2, material={"youngs_modulus": 1e10, "density": 1200.0}), "mount": {"type": "hinge"},
            "motor": {"control": "position", "kp": 0.5, "kv": 0.005, "amplitude_deg": 20.0, "frequency": 2.0},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-5}}
    traj = simulate(spec, 0.2)
    np.testing.assert_allclose(traj.base_torque[:, 1], -traj.motor_torque, atol=1e-9 + 1e-6 * np.abs(traj.motor_torque).max())


def test_mean_speed_is_the_regression_slope():
    t = np.linspace(0, 10, 2001)
    v = np.array([0.03, -0.01, 0.0])
    pos = np.outer(t, v) + 0.002 * np.sin(2 * math.pi * 1.3 * t)[:, None]
    fit = mean_speed(t, pos, window=(2.0, 10.0))
    np.testing.assert_allclose(fit.velocity, v, atol=3e-5)
    assert fit.speed == pytest.approx(np.linalg.norm(v), rel=1e-3)
    assert np.all(fit.stderr > 0)
    exact = mean_speed(t, 0.5 * t)
    assert exact.speed == pytest.approx(0.5, rel=1e-12)


def test_cycle_mean_uses_whole_cycles_only():
    f = 2.0
    t = np.linspace(0, 3.3, 3301)      # 6.6 cycles: the partial one must be dropped
    x = 1.5 + np.sin(2 * math.pi * f * t)
    assert cycle_mean(t, x, f) == pytest.approx(1.5, abs=1e-6)
    assert cycle_mean(t, np.sin(2 * math.pi * f * t) ** 2, f, start=0.1) == pytest.approx(0.5, abs=1e-6)
    with pytest.raises(InputError):
        cycle_mean(t[:100], x[:100], f)                  # less than one cycle
    bad = x.copy()
    bad[10] = np.nan
    with pytest.raises(InputError, match="NaN"):
        cycle_mean(t, bad, f)
    with pytest.raises(InputError, match="NaN"):
        mean_speed(t, bad)


def test_timestep_override_retimes_step_dependent_constraints():
    # Dry friction and the default length-constraint time constant follow the step (2 dt): a
    # --timestep override must carry them along, or a coarser step would run a too-stiff constraint.

    spec = {"rod": rod(length=0.2, links=6), "mount": {"type": "gantry", "frictionloss": 0.1},
            "length_constraint": {"length": 0.15},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-4}}
    rm = build(spec)
    m = retimed(rm.model, rm.spec, 4e-4)
    assert m.opt.timestep == 4e-4 and rm.model.opt.timestep == 1e-4      # the built model is untouched
    dof = rm.model.joint("slide_x").dofadr[0]
    np.testing.assert_allclose(m.dof_solref[dof], [8e-4, 1.0])
    np.testing.assert_allclose(m.eq_solref[0], [8e-4, 1.0])
    np.testing.assert_allclose(rm.model.eq_solref[0], [2e-4, 1.0])


def test_torque_motor_spins_up_as_torque_over_inertia():
    """A torque motor driving a rigid one-link rod in vacuum: theta = tau t^2 / (2 I), with I the
    rod's moment of inertia about the motor axis from the geometry (m L^2 / 3 for a thin rod)."""
    import math


    L, r, rho, tau = 0.1, 0.002, 1000.0, 1e-4
    spec = {"rod": {"length": L, "links": 1, "section": {"shape": "circle", "diameter": 2 * r},
                    "material": {"youngs_modulus": 1e9, "density": rho}, "bending": "planar"},
            "mount": {"type": "hinge"}, "motor": {"control": "torque", "axis": [0.0, 0.0, 1.0]},
            "environment": {"gravity": [0.0, 0.0, 0.0]}, "simulation": {"timestep": 1e-4, "integrator": "rk4"}}
    m = rho * math.pi * r * r * L
    inertia = m * L * L / 3 + m * r * r / 4          # about an end, across the rod (solid cylinder)
    traj = simulate(spec, 0.2, control=lambda t: [tau], initial_joint_angles=None)
    # the rod's one elastic joint sits at mid-length; with a 1 GPa rod it stays straight
    assert np.max(np.abs(traj.joint_angles)) < 1e-6
    assert traj.motor_angle[-1] == pytest.approx(tau * 0.2 ** 2 / (2 * inertia), rel=2e-3)


def test_one_speed_metric_simulate_summary_and_rod_sweep_agree():
    """The same run gives the same speed from `simulate --summary` and the `rod` sweep evaluator: both are
    metrics.forward_speed of the head along -x over the run's second half, which is the least-squares slope
    of -x(t) there (checked against numpy's polyfit, an independent fit)."""
    flap = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "flapping_strip.toml")
    spec = load_spec(flap, ["rod.links=3", "simulation.duration=2.0", 'mount.type="slider"'])
    tr = simulate(spec)
    f = rod_system.motor_frequency(spec)
    a = metrics.summary(tr, f, start=float(tr.t[-1]) / 2)["speed"]
    b = rod_system.rod_metrics(spec, tr)["speed"]
    c, _ = metrics.forward_speed(tr.t, tr.head_pos, (-1.0, 0.0, 0.0), (float(tr.t[-1]) / 2, float(tr.t[-1])))
    assert a == b == c and abs(a) > 1e-4
    half = tr.t >= float(tr.t[-1]) / 2
    slope = np.polyfit(tr.t[half], -tr.head_pos[half, 0], 1)[0]
    assert abs(a - slope) <= 1e-9 * abs(slope)
