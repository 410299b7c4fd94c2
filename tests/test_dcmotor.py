"""The DC motor of 002 and its compensator (prb_swim.engine.dcmotor).

Independent references: margins and bandwidth re-measured by a brute-force dense sweep of the loop
gain evaluated with numpy.polyval (no scipy, no interpolation) and closed-loop stability from the
eigenvalues of the feedback state space assembled here; tracking checked by scipy.signal.lsim of
that state space and by the discrete controller against a rigid inertia + damper integrated exactly
in this file (and against MuJoCo itself); the armature update checked against fine Euler
sub-stepping; the power balance closed with mechanical energies from the independent integrator.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy import signal

from prb_swim.engine.dcmotor import (DCMotor, MotorController, default_design, design_compensator, loop_margins,
                              mujoco_external, plant, plant_tf, rigid_tail_load)
from prb_swim.core.errors import InputError

A_REF = 0.35  # reference amplitude [rad] (002 gives none; 20 deg)


@pytest.fixture(scope="module")
def setup():
    motor = DCMotor()
    tail = rigid_tail_load()
    return motor, tail


@pytest.fixture(scope="module")
def designs(setup):
    motor, tail = setup
    out = {}
    for kind in ("lead", "pid"):
        for bw, pm in ((200.0, 45.0), (500.0, 60.0)):
            out[kind, bw, pm] = design_compensator(motor, tail.inertia, tail.damping, bandwidth_hz=bw,
                                                   phase_margin_deg=pm, kind=kind)
    return out


# --- brute-force references ------------------------------------------------------------------------
def _sweep(comp, f_lo=1.0, f_hi=2e5, n=400_000):
    f = np.geomspace(f_lo, f_hi, n)
    s = 2j * np.pi * f
    loop = (np.polyval(comp.num, s) * np.polyval(comp.plant_num, s)
            / (np.polyval(comp.den, s) * np.polyval(comp.plant_den, s)))
    return f, loop


def _brute_margins(comp):
    f, loop = _sweep(comp)
    mag = np.abs(loop)
    k = int(np.argmin(np.abs(np.log(mag))))
    pm = (math.degrees(np.angle(loop[k])) + 180.0) % 360.0
    # phase crossovers: Im L changes sign where Re L < 0
    sc = np.nonzero((np.sign(loop.imag[:-1]) != np.sign(loop.imag[1:])) & (loop.real[:-1] < 0))[0]
    gm = min(-20 * math.log10(mag[j]) for j in sc) if sc.size else math.inf
    t = np.abs(loop / (1 + loop))
    bw = f[np.nonzero(t < 1 / math.sqrt(2))[0][0]]
    return pm, gm, f[k], bw


def _feedback_ss(comp):
    """Closed loop theta_ref -> theta assembled from the plant and compensator state spaces."""
    ap, bp, cp, dp = signal.tf2ss(comp.plant_num, comp.plant_den)
    ac, bc, cc, dc = signal.tf2ss(comp.num, comp.den)
    # u = cc xc + dc (r - y), y = cp xp (strictly proper plant)
    assert np.allclose(dp, 0)
    n_p, n_c = ap.shape[0], ac.shape[0]
    a = np.block([[ap - bp @ (dc * cp), bp @ cc], [-bc @ cp, ac]])
    b = np.vstack([bp * dc, bc])
    c = np.hstack([cp, np.zeros((1, n_c))])
    return a, b, c, np.zeros((1, 1)), n_p


def _fit_sine(t, y, f):
    """Amplitude and phase lag [deg] of y against sin(2 pi f t) by least squares (with offset)."""
    x = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    a, b, _ = np.linalg.lstsq(x, y, rcond=None)[0]
    return math.hypot(a, b), -math.degrees(math.atan2(b, a))


def _run_rigid(ctl, inertia, damping, f, amp, duration):
    """The discrete controller against J theta'' = tau - c theta', integrated exactly for held tau.

    Returns t (S+1,), theta (S+1,) and per-step cumulative energies [J]: electrical, copper, magnetic
    stored, rotor friction, load kinetic energy, load damping dissipation."""
    dt = ctl.dt
    n = int(round(duration / dt))
    a = math.exp(-damping * dt / inertia)
    tau_m = inertia / damping
    g1, g2 = tau_m * (1 - a), tau_m * (1 - a * a) / 2
    th = om = diss = 0.0
    theta = np.zeros(n + 1)
    energy = np.zeros((n + 1, 6))
    for k in range(n):
        _, _, tq = ctl.step(amp * math.sin(2 * math.pi * f * k * dt), th, om)
        w_inf = tq / damping
        d0 = om - w_inf
        diss += damping * (w_inf * w_inf * dt + 2 * w_inf * d0 * g1 + d0 * d0 * g2)
        th += w_inf * dt + d0 * g1
        om = w_inf + d0 * a
        theta[k + 1] = th
        e = ctl.energy
        energy[k + 1] = (e["electrical"], e["copper"], e["magnetic_stored"], e["friction"],
                         0.5 * inertia * om * om, diss)
    return np.arange(n + 1) * dt, theta, energy


# --- the plant --------------------------------------------------------------------------------------
def test_plant_state_space_matches_transfer_function_and_dc_speed(setup):
    motor, tail = setup
    ss = plant(motor, tail.inertia, tail.damping)
    tf = plant_tf(motor, tail.inertia, tail.damping)
    w = np.geomspace(1, 1e7, 50)
    h_ss = np.array([(ss.C @ np.linalg.solve(1j * x * np.eye(3) - ss.A, ss.B))[0, 0] for x in w])
    _, h_tf = signal.freqresp(tf, w)
    assert np.allclose(h_ss, h_tf, rtol=1e-9)
    # steady speed per volt of the angle-integrating plant: N kt / (R b_t + N^2 kt ke)
    n = motor.gear_ratio
    bt = motor.reflected_friction + tail.damping
    expect = n * motor.kt / (motor.R * bt + n * n * motor.kt * motor.ke)
    assert abs(abs(h_tf[0]) * w[0] - expect) / expect < 1e-3  # at w = 1 rad/s, far below the poles
    # the quasi-static (L = 0) plant agrees below the electrical pole R/L
    qs = plant_tf(DCMotor(inductance=0.0), tail.inertia, tail.damping)
    low = w < 2e3  # R/L = 3.3e5 rad/s
    _, h_qs = signal.freqresp(qs, w[low])
    assert np.all(np.abs(h_qs / h_tf[low] - 1) < 1e-2)


def test_rigid_tail_load_closed_form():
    tail = rigid_tail_load(mass=2.02e-4, length=4.3e-3, viscosity=0.0964, density=1065.02, elements=11)
    assert tail.inertia == pytest.approx(2.02e-4 * 4.3e-3 ** 2 / 3, rel=1e-12)
    assert 1065.02 * math.pi * tail.radius ** 2 * 4.3e-3 == pytest.approx(2.02e-4, rel=1e-12)
    n = 11
    sum_s2 = 4.3e-3 ** 2 * (n / 3 - 1 / (12 * n))  # sum of (i + 1/2)^2 (L/n)^2, i < n
    assert tail.damping == pytest.approx(6 * math.pi * 0.0964 * tail.radius * sum_s2, rel=1e-12)


# --- the compensator meets its margins --------------------------------------------------------------
@pytest.mark.parametrize("kind", ["lead", "pid"])
@pytest.mark.parametrize("bw,pm", [(200.0, 45.0), (500.0, 60.0)])
def test_compensator_meets_margin_and_bandwidth_brute_force(designs, kind, bw, pm):
    comp = designs[kind, bw, pm]
    pm_b, gm_b, fc_b, bw_b = _brute_margins(comp)
    assert pm_b >= pm
    assert bw_b >= bw
    assert gm_b > 20.0
    mg = comp.margins
    assert mg.phase_margin_deg == pytest.approx(pm_b, abs=0.05)
    assert mg.crossover_hz == pytest.approx(fc_b, rel=1e-3)
    assert mg.bandwidth_hz == pytest.approx(bw_b, rel=1e-3)
    assert mg.gain_margin_db == pytest.approx(gm_b, abs=0.05)
    a, _, _, _, _ = _feedback_ss(comp)
    assert np.all(np.linalg.eigvals(a).real < 0)
    assert mg.stable


def test_margin_routine_on_a_textbook_loop():
    # L = K / (s (s + 1)^2): phase crossover at w = 1 where |L| = K/2, so GM = 20 log10(2/K).
    k = 0.5
    mg = loop_margins([k], np.polymul([1, 0], [1, 2, 1]))
    assert mg.gain_margin_db == pytest.approx(20 * math.log10(2 / k), abs=1e-3)
    assert mg.phase_crossover_hz == pytest.approx(1 / (2 * math.pi), rel=1e-4)
    # gain crossover: k = w (1 + w^2)
    wc = float(np.roots([1, 0, 1, -k])[np.isreal(np.roots([1, 0, 1, -k]))].real[0])
    assert mg.crossover_hz == pytest.approx(wc / (2 * math.pi), rel=1e-4)
    assert mg.phase_margin_deg == pytest.approx(90 - 2 * math.degrees(math.atan(wc)), abs=1e-3)


# --- tracking ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["lead", "pid"])
def test_lsim_tracking_matches_frequency_response(designs, kind):
    comp = designs[kind, 500.0, 60.0]
    a, b, c, d, _ = _feedback_ss(comp)
    for f in (30.0, 90.0):
        t = np.arange(0, 40 / f, 1 / (f * 400))
        _, y, _ = signal.lsim((a, b, c, d), A_REF * np.sin(2 * np.pi * f * t), t)
        last = t >= t[-1] - 5 / f
        amp, lag = _fit_sine(t[last], y[last], f)
        ratio, lag_pred = comp.tracking_at(f)
        assert amp / A_REF == pytest.approx(ratio[0], rel=5e-3)
        assert lag == pytest.approx(lag_pred[0], abs=0.5)


@pytest.mark.parametrize("f", [30.0, 90.0])
def test_discrete_controller_tracks_a_rigid_load(setup, designs, f):
    motor, tail = setup
    comp = designs["pid", 500.0, 60.0]
    ctl = MotorController(motor, comp, 1e-5)
    jt = motor.reflected_inertia + tail.inertia
    dur = 0.05 + 6 / f
    t, theta, _ = _run_rigid(ctl, jt, tail.damping, f, A_REF, dur)
    last = t >= t[-1] - 4 / f
    amp, lag = _fit_sine(t[last], theta[last], f)
    ratio, lag_pred = comp.tracking_at(f)
    assert amp / A_REF == pytest.approx(ratio[0], rel=0.01)
    assert lag == pytest.approx(lag_pred[0], abs=1.0)


def test_default_design_tracks_all_drive_frequencies():
    motor, tail, comp = default_design()
    assert comp.margins.phase_margin_deg >= 45 and comp.margins.bandwidth_hz >= 90
    for f, (ratio, lag) in comp.tracking.items():
        assert abs(ratio - 1) < 0.1 and 0 < lag < 15, (f, ratio, lag)


def test_mujoco_hinge_with_the_hook_tracks_like_the_rigid_model(setup, designs):
    motor, tail = setup
    comp = designs["lead", 500.0, 60.0]
    dt, f = 1e-5, 90.0
    xml = f"""<mujoco><option timestep="{dt}" gravity="0 0 0" integrator="implicitfast"/>
      <worldbody><body name="tail">
        <joint name="motor" type="hinge" axis="0 0 1" armature="{motor.reflected_inertia:.12g}"
               damping="{tail.damping:.12g}"/>
        <inertial pos="0 0 0" mass="{tail.mass:.12g}"
                  diaginertia="{tail.inertia:.12g} {tail.inertia:.12g} {tail.inertia:.12g}"/>
      </body></worldbody>
      <actuator><motor name="motor" joint="motor" gear="1"/></actuator></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    hook = mujoco_external(MotorController(motor, comp, dt), lambda t: A_REF * math.sin(2 * math.pi * f * t))
    n = int(round((0.05 + 6 / f) / dt))
    for _ in range(n):
        hook(m, d)
        mujoco.mj_step(m, d)
    log = hook.arrays()
    last = log["t"] >= log["t"][-1] - 4 / f
    amp, lag = _fit_sine(log["t"][last], log["theta"][last], f)
    ratio, lag_pred = comp.tracking_at(f)
    assert amp / A_REF == pytest.approx(ratio[0], rel=0.01)
    assert lag == pytest.approx(lag_pred[0], abs=1.0)
    assert np.all(np.abs(log["voltage"]) <= motor.voltage_limit)
    # a called-twice-without-step hook re-applies the torque instead of stepping again
    steps = hook.controller.steps
    hook(m, d)
    hook(m, d)
    assert hook.controller.steps == steps + 1


def test_hook_rejects_a_position_actuator(setup, designs):
    motor, _ = setup
    m = mujoco.MjModel.from_xml_string("""<mujoco><option timestep="1e-5"/><worldbody><body>
      <joint name="motor" type="hinge"/><geom size="0.01"/></body></worldbody><actuator><position name="motor" joint="motor" kp="1"/>
      </actuator></mujoco>""")
    ctl = MotorController(motor, designs["lead", 500.0, 60.0], m.opt.timestep)
    with pytest.raises(InputError, match="actuator"):
        mujoco_external(ctl, lambda t: 0.0)(m, mujoco.MjData(m))


# --- the armature circuit and the power balance -----------------------------------------------------
@pytest.mark.parametrize("dt", [1e-6, 1e-4])
def test_exact_current_update_matches_fine_substeps(designs, dt):
    """One step with V and omega held: exponential update vs 20000 explicit Euler sub-steps."""
    motor = DCMotor()
    ctl = MotorController(motor, designs["lead", 500.0, 60.0], dt, current=0.05)
    omega = 200.0
    v, imean, torque = ctl.step(0.01, 0.0, omega, load_torque=-2e-5)
    assert ctl.last.load == pytest.approx(2e-5 * omega, rel=1e-12)
    h = dt / 20000
    i, s1, s2 = 0.05, 0.0, 0.0
    for _ in range(20000):
        di = (v - motor.R * i - motor.ke * omega) / motor.L
        i_new = i + h * di
        s1 += 0.5 * (i + i_new) * h
        s2 += 0.5 * (i * i + i_new * i_new) * h
        i = i_new
    assert ctl.current == pytest.approx(i, rel=1e-3, abs=1e-9)
    assert imean == pytest.approx(s1 / dt, rel=1e-3)
    assert ctl.last.copper == pytest.approx(motor.R * s2 / dt, rel=1e-3)
    assert torque == pytest.approx(motor.kt * imean - motor.b * omega, rel=1e-12)
    p = ctl.last
    assert p.electrical == pytest.approx(p.copper + p.magnetic + p.conversion, rel=1e-9)
    assert p.conversion == pytest.approx(p.mechanical + p.friction, rel=1e-9)


def test_power_balance_over_whole_cycles(setup, designs):
    """Electrical energy = copper + magnetic + rotor friction + load kinetic + load damping, with the
    mechanical terms from the independent integrator, over 4 whole cycles in the steady state."""
    motor, tail = setup
    comp = designs["pid", 500.0, 60.0]
    f, dt = 90.0, 5e-6
    ctl = MotorController(motor, comp, dt)
    jt = motor.reflected_inertia + tail.inertia
    t, _, energy = _run_rigid(ctl, jt, tail.damping, f, A_REF, 0.04 + 4 / f)
    k0 = int(round(0.04 / dt))
    e = energy[-1] - energy[k0]
    electrical, rest = e[0], e[1:].sum()
    assert electrical > 0
    assert abs(electrical - rest) / electrical < 1e-3
    # and the shares are physical: copper dominates a small coreless motor; friction is tiny
    assert e[1] > 0.5 * electrical and 0 < e[3] < 0.05 * electrical


def test_quasi_static_motor_and_long_steps_are_stable(designs):
    comp = designs["lead", 500.0, 60.0]
    for motor in (DCMotor(inductance=0.0), DCMotor()):
        ctl = MotorController(motor, comp, 1e-4)  # dt = 33 L/R for the default inductance
        tail = rigid_tail_load()
        t, theta, _ = _run_rigid(ctl, motor.reflected_inertia + tail.inertia, tail.damping, 30.0, A_REF, 0.2)
        assert np.all(np.isfinite(theta))
        amp, _ = _fit_sine(t[t > 0.1], theta[t > 0.1], 30.0)
        assert amp / A_REF == pytest.approx(comp.tracking_at(30.0)[0][0], rel=0.02)


def _step_response(ctl, jt, c, n=20000):
    th = om = 0.0
    vs, ths = [], []
    a = math.exp(-c * ctl.dt / jt)
    for _ in range(n):
        v, _, tq = ctl.step(1.0, th, om)
        w_inf = tq / c
        th += w_inf * ctl.dt + (om - w_inf) * (jt / c) * (1 - a)
        om = w_inf + (om - w_inf) * a
        vs.append(v)
        ths.append(th)
    return np.abs(vs), np.array(ths)


def test_voltage_saturates_and_the_loop_recovers(designs):
    """A 1 rad step with a 0.5 V supply saturates for long; anti-windup keeps the PID from winding up."""
    motor = DCMotor(voltage_limit=0.5)
    tail = rigid_tail_load()
    comp = designs["pid", 500.0, 60.0]
    jt, c = motor.reflected_inertia + tail.inertia, tail.damping
    vs, ths = _step_response(MotorController(motor, comp, 1e-5), jt, c)
    assert vs.max() <= 0.5 + 1e-15
    assert np.mean(vs == 0.5) > 0.05         # it did saturate
    assert abs(ths[-1] - 1.0) < 1e-3         # and it settles on the target
    _, ths_wound = _step_response(MotorController(motor, comp, 1e-5, anti_windup=False), jt, c)
    assert ths.max() - 1 < 0.5 * (ths_wound.max() - 1)  # wind-up overshoots at least twice as much


# --- bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,field", [
    (dict(resistance=-1.0), "resistance"), (dict(resistance=0.0), "resistance"),
    (dict(inductance=-1e-6), "inductance"), (dict(torque_constant=float("nan")), "torque_constant"),
    (dict(voltage_limit=0.0), "voltage_limit"), (dict(gear_ratio=-2.0), "gear_ratio"),
    (dict(back_emf_constant=3e-3), "back_emf_constant"), (dict(rotor_inertia="x"), "rotor_inertia"),
])
def test_bad_motor_raises_input_error(kwargs, field):
    with pytest.raises(InputError, match=field):
        DCMotor(**kwargs)


@pytest.mark.parametrize("kwargs,field", [
    (dict(bandwidth_hz=0.0), "bandwidth_hz"), (dict(bandwidth_hz=-100.0), "bandwidth_hz"),
    (dict(bandwidth_hz=float("nan")), "bandwidth_hz"), (dict(phase_margin_deg=95.0), "phase_margin_deg"),
    (dict(kind="pd"), "kind"), (dict(bandwidth_hz=1e6), "bandwidth_hz"),
])
def test_bad_design_raises_input_error(setup, kwargs, field):
    motor, tail = setup
    with pytest.raises(InputError, match=field):
        design_compensator(motor, tail.inertia, tail.damping, **kwargs)


def test_bad_load_and_dt_raise_input_error(setup, designs):
    motor, tail = setup
    with pytest.raises(InputError, match="load_damping"):
        design_compensator(motor, tail.inertia, -1.0)
    with pytest.raises(InputError, match="mass"):
        rigid_tail_load(mass=-1.0)
    with pytest.raises(InputError, match="dt"):
        MotorController(motor, designs["lead", 500.0, 60.0], 0.0)
    with pytest.raises(InputError, match="dt"):
        MotorController(motor, designs["lead", 500.0, 60.0], 1e-3)  # too slow for a 320 Hz crossover
