"""The microswimmer of 002: tail geometry and stiffness mapping, the motor and compensator in a run,
the power balance, and the performance indices on cases with known answers."""
from __future__ import annotations

import math
import os
import types
from dataclasses import replace

import numpy as np
import pytest

from prb_swim.engine import dcmotor
from prb_swim.systems.microswimmer import swimmer as ms
from prb_swim.systems.microswimmer import theory
from prb_swim.engine.build import build
from prb_swim.core.errors import SpecError
from prb_swim.engine.metrics import cycle_mean
from prb_swim.engine.simulate import simulate
from prb_swim.engine.hydro import FluidForces
from prb_swim.cli.main import main
from prb_swim.cli import microswimmer as cli_ms
from prb_swim.scale.sweep import run_sweep

FAST = {"swimmer.frequency": 90.0, "simulation.cycles": 5, "simulation.settle_cycles": 3}
#: the explicit path at the step the study used before the implicit default (issue 18)
EXPLICIT = {"simulation.timestep": 1e-5, "fluid.implicit": False, "simulation.extrapolate": False}


def swimmer(**kw):
    return ms.load_swimmer(None, {**FAST, **kw})


# --- stiffness segments and distributions -----------------------------------------------------
def test_segments_map_two_joints_each_and_by_position():
    seg = ms.segment_of_joints(10)
    assert seg.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    edges = [0.0, *ms.SEGMENT_BREAKS, 1.0]
    for n in (5, 10, 11, 20, 33):
        u = (np.arange(n) + 0.5) / n                      # joints at element centres
        s = ms.segment_of_joints(n)
        for j in range(n):
            assert edges[s[j]] <= u[j] < edges[s[j] + 1]
        assert np.all(np.diff(s) >= 0)


def test_segment_lengths_are_the_papers_breaks():
    lam = ms.segment_lengths()
    assert lam.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(lam, [0.2444, 0.1564, 0.1842, 0.1824, 0.2326], atol=1e-12)


def test_distributions_start_at_k_ref_and_follow_their_laws():
    c = 10.0
    for d in ms.DISTRIBUTIONS[:-1]:
        assert ms.segment_factors(d, c)[0] == pytest.approx(1.0)
    np.testing.assert_allclose(ms.segment_factors("descending linear", c), [1, .775, .55, .325, .1])
    np.testing.assert_allclose(ms.segment_factors("ascending linear", c), [1, 3.25, 5.5, 7.75, 10])
    np.testing.assert_allclose(np.log10(ms.segment_factors("descending logarithmic", c)), [0, -.25, -.5, -.75, -1])
    np.testing.assert_allclose(ms.segment_factors("ascending logarithmic", c), 1 / ms.segment_factors("descending logarithmic", c))
    lam = [0.2444, 0.1564, 0.1842, 0.1824, 0.2326]
    for a in (1, 2, 3):
        k = [1.0]
        for i in range(1, 5):
            k.append(k[-1] * math.exp(-a * (lam[i] + 0.2)))       # 002 eq. 4
        np.testing.assert_allclose(ms.segment_factors(f"exponential a={a}"), k, rtol=1e-12)
    # no contrast: every group-1 distribution is the uniform one
    for d in ("descending linear", "ascending linear", "descending logarithmic", "ascending logarithmic"):
        np.testing.assert_allclose(ms.segment_factors(d, 1.0), np.ones(5))


def test_joint_stiffness_maps_segments_onto_joints():
    sw = swimmer(**{"swimmer.distribution": "descending linear"})
    k = ms.joint_stiffness(sw)
    kref = ms.reference_stiffness(sw)
    f = ms.segment_factors("descending linear")
    np.testing.assert_allclose(k, kref * np.repeat(f, 2), rtol=1e-12)
    # and the built model carries them (model units: 1e-12 N m per unit)
    rm = build(ms.rod_spec(sw, "clamped"))
    np.testing.assert_allclose(rm.model.jnt_stiffness[[rm.model.joint(n).id for n in rm.joint_names]] * ms.UT,
                               k, rtol=1e-12)


def test_reference_stiffness_is_beam_theory_and_in_the_papers_range():
    sw = swimmer()
    tg = ms.tail_geometry(sw)
    r = tg.base_radius
    assert ms.reference_stiffness(sw) == pytest.approx(1.25e5 * math.pi * r ** 4 / 4 / (4.3e-3 / 10), rel=1e-12)
    # 002: uniform k from eq. 2 (l = the flagellum length) lies in [1e-9, 1e-8] N m for every geometry
    for g in ms.GEOMETRIES:
        s = ms.load_swimmer(None, {"swimmer.geometry": g, "tail.stiffness_rule": "paper"})
        assert 1e-9 <= ms.reference_stiffness(s) <= 1.2e-8, g
    # the as-cast (beam) tail: uniform for the prismatic ones, r^4 for the cone
    for g in ("cylindrical", "flat"):
        s = ms.load_swimmer(None, {"swimmer.geometry": g, "swimmer.distribution": "beam"})
        np.testing.assert_allclose(ms.joint_stiffness(s), ms.reference_stiffness(s), rtol=1e-9)
    s = ms.load_swimmer(None, {"swimmer.geometry": "conical", "swimmer.distribution": "beam"})
    k = ms.joint_stiffness(s)
    tg = ms.tail_geometry(s)
    # independent: the element's compliance integral(ds / E I) by a fine midpoint rule
    ref = []
    for j in range(10):
        u = (j + (np.arange(4000) + 0.5) / 4000) / 10
        r = tg.base_radius + (tg.tip_radius - tg.base_radius) * u
        ref.append(1 / np.mean(1 / (1.25e5 * math.pi * r ** 4 / 4)) / (tg.length / 10))
    np.testing.assert_allclose(k, ref, rtol=1e-6)
    assert np.all(np.diff(k) < 0)


def test_damping_rule():
    sw = swimmer()
    k = ms.joint_stiffness(sw)
    np.testing.assert_allclose(ms.joint_damping(sw, k), 1e-6 * np.sqrt(4 * k * 2.02e-7 / 11))


@pytest.mark.parametrize("geometry", ms.GEOMETRIES)
def test_four_geometries_have_equal_mass_and_the_papers_lengths(geometry):
    sw = swimmer(**{"swimmer.geometry": geometry})
    rm = build(ms.rod_spec(sw, "clamped"))
    structural = sum(b.structural_mass for b in rm.inertias) * ms.UM   # engine's own mass integration
    assert structural == pytest.approx(2.02e-7, rel=1e-9)
    assert rm.spec.length * ms.UL == pytest.approx({"cylindrical": 4.3e-3, "flat": 4.3e-3, "conical": 6.6e-3,
                                                    "conical_with_sphere": 5.5e-3}[geometry])
    assert (rm.spec.tip is not None) == (geometry == "conical_with_sphere")


def test_spec_errors_name_the_key():
    with pytest.raises(SpecError, match="swimmer.geometry"):
        ms.load_swimmer(None, {"swimmer.geometry": "helical"})
    with pytest.raises(SpecError, match="tail.colour"):
        ms.load_swimmer(None, {"tail.colour": 1.0})
    with pytest.raises(SpecError, match="simulation.settle_cycles"):
        ms.load_swimmer(None, {"simulation.cycles": 4, "simulation.settle_cycles": 4})
    with pytest.raises(SpecError, match="motor.coil"):
        ms.load_swimmer(None, {"motor.coil": 1.0})
    with pytest.raises(SpecError, match="compensator.phase_margin_deg"):
        ms.load_swimmer(None, {"compensator.phase_margin_deg": 30.0})
    with pytest.raises(SpecError, match="swimmer.frequency"):
        ms.load_swimmer(None, {"swimmer.frequency": -1.0})


def test_shipped_spec_equals_the_defaults():
    a, b = ms.load_swimmer("models/microswimmer.toml"), ms.load_swimmer(None)
    assert dcmotor.DCMotor(**a.motor) == dcmotor.DCMotor(**b.motor)
    assert replace(a, motor={}) == replace(b, motor={})


# --- motor and compensator --------------------------------------------------------------------
def test_compensator_meets_its_margin_and_tracks_in_the_run():
    sw = swimmer()
    _motor, _tail, comp = ms.design(sw)
    mg = comp.margins
    assert mg.stable and mg.phase_margin_deg >= 45 and mg.bandwidth_hz >= 90
    assert mg.gain_margin_db > 6
    idx = ms.evaluate(sw, runs=("slider",))
    assert idx["tracking_ratio"] == pytest.approx(1.0, abs=0.05)      # theta follows A sin(2 pi 90 t)


def test_motor_power_balance_in_a_run():
    """Electrical = mechanical + copper (+ rotor friction) over whole cycles (the hook's bookkeeping);
    the mechanical power is the work MuJoCo's joint receives (torque x the angle increments); and,
    independently, that work is what the fluid and the joint dampers dissipate, to first order in dt
    (checked on the explicit path at 10 us; the default implicit step at 50 us has a 22 % gap, the
    first-order error that the default's Richardson extrapolation cancels)."""
    sw = swimmer(**EXPLICIT)
    run = ms.run_point(sw, "clamped")
    lg, (t0, t1) = run.log, run.window
    sel = (lg["t"] >= t0 - 1e-12) & (lg["t"] < t1 - 1e-12)
    motor = dcmotor.DCMotor(**sw.motor)
    el = lg["electrical"][sel].sum()
    cu = lg["copper"][sel].sum()
    mech = lg["mechanical"][sel].sum()
    fric = (motor.reflected_friction * lg["omega"][sel] ** 2).sum()
    assert el > 0 and cu > 0 and mech > 0
    assert abs(el - (cu + mech + fric)) / el < 1e-9
    assert 0.5 < mech / el < 1
    # MuJoCo's angle advances by omega_(k+1) dt: the shaft work equals torque x angle increments
    th = lg["theta"]
    work_q = np.sum(lg["torque"][:-1] * np.diff(th))
    work_p = np.sum(ms.shaft_power(lg)[:-1]) * sw.timestep
    assert work_p == pytest.approx(work_q, rel=1e-9)
    # Energy balance on MuJoCo's side, independent of the motor's bookkeeping: see below.
    gap1 = _shaft_minus_dissipation(sw, run)
    gap2 = _shaft_minus_dissipation(swimmer(**{**EXPLICIT, "simulation.timestep": sw.timestep / 2}))
    assert 0 < gap1 < 0.035                         # 2.9 % at 90 Hz and dt = 10 us ...
    assert gap2 / gap1 == pytest.approx(0.5, abs=0.03)   # ... first order in dt: it is the integrator's


def _shaft_minus_dissipation(sw, run=None) -> float:
    """(mean shaft power - mean dissipation) / dissipation over whole cycles of a clamped run. The
    dissipation is evaluated from the sampled states with the fluid law (every dof) plus the tail's
    joint dampers; with the stored energy periodic, the two powers must agree as dt -> 0."""
    import mujoco


    run = run or ms.run_point(sw, "clamped")
    lg, (t0, t1) = run.log, run.window
    sel = (lg["t"] >= t0 - 1e-12) & (lg["t"] < t1 - 1e-12)
    shaft = float(np.mean(ms.shaft_power(lg)[sel]))
    rm = build(ms.rod_spec(sw, "clamped"))
    m, tr = rm.model, run.traj
    ff, d = FluidForces(rm), mujoco.MjData(m)
    tail = [m.joint(n).dofadr[0] for n in rm.joint_names]
    diss = np.empty(len(tr.t))
    for k in range(len(tr.t)):
        d.qpos[:], d.qvel[:] = tr.qpos[k], tr.qvel[k]
        mujoco.mj_forward(m, d)
        diss[k] = -ff.generalized(d) @ d.qvel + np.sum(m.dof_damping[tail] * d.qvel[tail] ** 2)
    dissipated = float(cycle_mean(tr.t, diss, sw.frequency, start=t0)) * ms.UT
    return shaft / dissipated - 1


# --- performance indices on cases with known answers -----------------------------------------
def _fake_runs(sw, speed=2e-3, force=1e-6, p_el=3e-6, p_mech=1e-6):
    """Synthetic runs: head moving forward at ``speed`` with a cycle ripple, clamped base force
    ``force`` forward with a ripple, constant electrical power; indices must recover them exactly."""
    f, dt = sw.frequency, sw.timestep
    t = np.arange(0, sw.cycles / f + dt / 2, 1 / (sw.samples_per_cycle * f))
    ripple = np.sin(2 * math.pi * f * t)
    traj = types.SimpleNamespace(
        t=t, head_pos=np.column_stack([-(speed * t + 1e-5 * ripple) / ms.UL, 0 * t, 0 * t]),
        tip_pos=np.column_stack([0 * t, 0 * t, 1e-4 * ripple / ms.UL]))
    ts = np.arange(0, sw.cycles / f, dt)
    om = np.full_like(ts, 2.0)
    log = dict(t=ts, electrical=np.full_like(ts, p_el), copper=np.full_like(ts, p_el - p_mech),
               torque=np.full_like(ts, p_mech / 2.0), omega=om, theta=np.sin(2 * math.pi * f * ts),
               theta_ref=np.sin(2 * math.pi * f * ts))
    window = (sw.settle_cycles / f, sw.cycles / f)
    fluid_x = -(force + 5e-6 * ripple) / ms.UF          # the fluid pushes the tail forward (-x)
    return ms.Run("clamped", traj, log, window, fluid_x=fluid_x), ms.Run("slider", traj, log, window)


def test_indices_on_a_synthetic_case():
    sw = swimmer()
    c, s = _fake_runs(sw)
    idx = ms.indices(sw, c, s)
    assert idx["vx"] == pytest.approx(2e-3, rel=1e-9)
    assert idx["fx"] == pytest.approx(1e-6, rel=1e-6)
    assert idx["efficiency"] == pytest.approx(1 / 3, rel=1e-9)
    assert idx["cot_m"] == pytest.approx(3e-6 / 2e-3, rel=1e-9)
    # half the peak-to-peak of the samples: at worst the sampled sinusoid's cos(pi / samples a cycle)
    assert 1e-4 * math.cos(math.pi / sw.samples_per_cycle) * (1 - 1e-9) <= idx["tip_amplitude"] <= 1e-4 * (1 + 1e-9)
    c, s = _fake_runs(sw, speed=-1e-3)
    assert ms.indices(sw, c, s)["cot_m"] == math.inf       # a swimmer going backwards never arrives


def test_isotropic_drag_cannot_propel():
    """Per-element drag the same in every direction (002's 6 pi mu R taken isotropically): the drag
    on the tail is -C times the velocity of its centre of drag, whose cycle mean vanishes, so thrust
    and speed vanish but for small inertial effects; the normal-only law (002's perpendicular
    dampers) propels."""
    iso = ms.evaluate(swimmer(**{"swimmer.drag": "sphere"}))
    nor = ms.evaluate(swimmer(**{"swimmer.drag": "stokes"}))
    assert nor["vx"] > 0 and nor["fx"] > 0
    assert abs(iso["fx"]) < 0.05 * nor["fx"]
    assert abs(iso["vx"]) < 0.02 * nor["vx"]


def _rigid_tail_thrust(dt: float, scheme: str):
    """(mean thrust, thrust rms) [N] of a rigid tail swung about its base at step dt [s] with the
    implicit ``scheme``; asserts the shaft power against its closed form on the way."""
    sw = swimmer(**{"simulation.timestep": dt, "swimmer.drag": "stokes", "fluid.implicit_scheme": scheme})
    tg = ms.tail_geometry(sw)
    L = tg.length
    cn = 6 * math.pi * sw.viscosity * tg.base_radius / (L / sw.joints)
    crot = cn * L ** 3 / 3
    d = ms.rod_spec(sw, "clamped")
    d["rod"]["joint_damping"] = [1e4 * crot / ms.UT] * sw.joints   # lock the joints (implicit damping)
    rm = build(d)
    motor, _tail, comp = ms.design(sw)
    ctl = dcmotor.MotorController(motor, comp, dt)
    A, w = math.radians(sw.amplitude_deg), 2 * math.pi * sw.frequency
    hook = dcmotor.mujoco_external(ctl, lambda t: A * math.sin(w * t), torque_scale=1 / ms.UT,
                                   back_emf="implicit")
    tr = simulate(rm, external=hook)
    lg = hook.arrays()
    t0, t1 = sw.settle_cycles / sw.frequency, sw.cycles / sw.frequency
    sel = (lg["t"] >= t0 - 1e-12) & (lg["t"] < t1 - 1e-12)
    amp = 0.5 * np.ptp(lg["theta"][sel])
    p = np.mean(ms.shaft_power(lg)[sel])
    assert p == pytest.approx(0.5 * crot * (amp * w) ** 2, rel=1e-3)
    fl = ms.tail_fluid_force_x(rm, tr)
    fx = float(cycle_mean(tr.t, -fl, sw.frequency, start=t0)) * ms.UF
    rms = float(np.std(fl[tr.t >= t0])) * ms.UF
    return fx, rms


def test_rigid_tail_power_and_no_thrust():
    """A rigid tail swung about its base is a reciprocal stroke: at zero Reynolds number the mean
    thrust vanishes (on the Euler step to first order in dt: the discrete stroke is not exactly
    reciprocal; the midpoint step removes that error), and the shaft power is the closed
    form 1/2 c_rot (A omega)^2 with c_rot = c_n L^3 / 3 for the per-element Stokes law."""
    (f1, rms), (f2, _) = (_rigid_tail_thrust(dt, "euler") for dt in (1e-5, 5e-6))
    assert abs(f1) < 0.005 * rms
    assert f2 / f1 == pytest.approx(0.5, abs=0.02)              # first order in dt ...
    assert abs(2 * f2 - f1) < 0.02 * abs(f1)                    # ... extrapolating to zero
    m1, _ = _rigid_tail_thrust(1e-5, "midpoint")
    assert abs(m1) < 0.05 * abs(f1)                             # no first-order residual


def test_zero_contrast_gives_the_uniform_result():
    a = ms.evaluate(swimmer(**{"swimmer.contrast": 1.0, "swimmer.distribution": "descending linear"}),
                    runs=("clamped",))
    b = ms.evaluate(swimmer(**{"swimmer.distribution": "uniform"}), runs=("clamped",))
    assert a == b


def test_evaluate_point_applies_sweep_values(tmp_path):
    idx = ms.evaluate_point("models/microswimmer.toml", {**FAST, "swimmer.geometry": "flat"})
    for k in ("vx", "fx", "efficiency", "cot_m", "p_elec", "p_mech"):
        assert math.isfinite(idx[k])
    assert 0 < idx["efficiency"] < 1
    assert tuple(idx) == ms.METRICS                              # what the registry declares


def _small_sweep(tmp_path, metrics, fixed: str, axes: str):
    """A small microswimmer sweep file on the shipped base spec (TOML lines for fixed and axes)."""
    base = os.path.abspath("models/microswimmer.toml")
    path = tmp_path / "small.toml"
    path.write_text(f'''[sweep]
system = "microswimmer"
base = "{base}"
metrics = {metrics}
[sweep.fixed]
{fixed}
[sweep.axes]
{axes}
''')
    return path


def test_sweep_and_guidelines_through_the_cli(tmp_path, capsys):
    """A 2 x 2 microswimmer sweep through `prb-swim sweep`, then the guideline report on it."""
    sweep_file = _small_sweep(tmp_path, '["vx", "fx", "efficiency", "cot_m"]',
                              '"swimmer.frequency" = 90.0\n"simulation.cycles" = 5\n"simulation.settle_cycles" = 3',
                              '"swimmer.geometry" = ["cylindrical", "flat"]\n'
                              '"swimmer.distribution" = ["uniform", "ascending linear"]')
    out = tmp_path / "res.csv"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    lines = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]      # (the fingerprint line)
    assert len(lines) == 5 and lines[0].startswith("point,swimmer.geometry,swimmer.distribution,vx,fx")
    vals = [ln.split(",") for ln in lines[1:]]
    assert all(v[-2] == "" for v in vals)                        # no errors
    # ascending stiffness is slower than uniform for both tails (002 Sec. 4.3)
    vx = {(v[1], v[2]): float(v[3]) for v in vals}
    for g in ("cylindrical", "flat"):
        assert vx[(g, "ascending linear")] < vx[(g, "uniform")]
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2


def test_run_cli_writes_summary_and_plot(tmp_path, capsys):
    import json

    import matplotlib.image as mpimg


    js, png = tmp_path / "p.json", tmp_path / "p.png"
    args = ["microswimmer", "run"]
    for k, v in FAST.items():
        args += ["--set", f"{k}={v}"]
    assert main(args + ["--summary", str(js), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "cylindrical tail" in out and "vx " in out and f"wrote {js}" in out
    data = json.loads(js.read_text())
    assert data["vx"] > 0 and data["fx"] > 0 and data["geometry"] == "cylindrical"
    img = mpimg.imread(str(png))
    assert img.shape[0] > 100 and img.std() > 0
    assert main(["microswimmer", "run", "--plot", str(tmp_path / "no" / "p.png")]) == 2
    # the old --json spelling still works, with a deprecation line; the spec as --spec too
    js2 = tmp_path / "old.json"
    assert main(args + ["--spec", "models/microswimmer.toml", "--json", str(js2), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "--json is deprecated" in cap.err and "--spec is deprecated" in cap.err and cap.out == ""
    assert json.loads(js2.read_text()) == data


def test_motor_cli_prints_the_design(tmp_path, capsys):
    import json


    js = tmp_path / "m.json"
    assert main(["microswimmer", "motor", "models/microswimmer.toml", "--set", 'compensator.kind="pid"',
                 "--summary", str(js)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("motor: R ") and "load (rigid cylindrical tail)" in out and "pid: PM" in out
    assert "90.0 Hz: amplitude ratio" in out
    data = json.loads(js.read_text())
    assert data["compensator"]["kind"] == "pid" and data["compensator"]["margins"]["phase_margin_deg"] >= 45
    assert data["motor"]["rotor_inertia"] == ms.MOTOR_DEFAULTS["rotor_inertia"]
    assert main(["microswimmer", "motor", "--set", "compensator.phase_margin_deg=30"]) == 2


def test_reproduce_without_results_runs_the_study(tmp_path, monkeypatch, capsys):
    """`reproduce microswimmer-guidelines` with no RESULTS runs the shipped study (here a 2-point
    stand-in) into microswimmer_results.csv in the working directory, then reports on it."""
    study = tmp_path / "study.toml"
    study.write_text(f'''[sweep]
system = "microswimmer"
base = "{os.path.abspath("models/microswimmer.toml")}"
metrics = ["vx", "fx", "efficiency", "cot_m"]
[sweep.fixed]
"simulation.cycles" = 5
"simulation.settle_cycles" = 3
[sweep.axes]
"swimmer.geometry" = ["cylindrical"]
"swimmer.frequency" = [90.0]
"swimmer.distribution" = ["uniform", "ascending linear"]
''')
    monkeypatch.setattr(ms, "STUDY", str(study))
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "microswimmer-guidelines", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    res = tmp_path / cli_ms.DEFAULT_RESULTS
    assert len([ln for ln in res.read_text().splitlines() if not ln.startswith("#")]) == 3
    assert main(["reproduce", "microswimmer-guidelines", str(res)]) == 0
    assert "2 points: 2 succeeded, 0 failed" in capsys.readouterr().out


# --- drag-law convergence with the joint count --------------------------------------------------
def _speed_thrust(joints, drag):
    r = ms.evaluate(swimmer(**{"tail.joints": joints, "swimmer.drag": drag}))
    return r["vx"], r["fx"]


@pytest.mark.slow
def test_default_drag_converges_with_the_joint_count():
    """Cylindrical tail, 90 Hz, RFT (the default): speed and thrust converge with the joint count at
    second order. Against 40 joints, 20 are within 2.5 % (issue 14's line) and the error at 10 is ~4x
    (2^2) the error at 20. At the converged step (explicit, Richardson over 1.25 / 2.5 us) 10 / 20
    joints are +9.8 / +2.0 % on vx and +10.4 / +2.1 % on fx: issue 14's "10 within 10 %" held only at
    the old 10 us step's error (+9.2 / +9.7 %); docs/microswimmer.md."""
    ref = _speed_thrust(40, "rft")
    err = {n: [abs(x / r - 1) for x, r in zip(_speed_thrust(n, "rft"), ref)] for n in (10, 20)}
    assert max(err[20]) < 0.025, err
    for e10, e20 in zip(err[10], err[20]):
        # e_N ~ C (1/N^2 - 1/40^2): the ratio of the 10- and 20-joint errors is 5 at second order
        assert 4.0 < e10 / e20 < 6.0, err
        assert e10 < 0.12, err


def test_papers_per_element_drag_grows_with_the_joint_count():
    """002's 6 pi mu R per element: the drag per unit length doubles with the joints, and so does
    the tail's normal drag coefficient (the sperm number grows as joints^(1/4)); speed follows."""
    a = theory.tail_sperm(swimmer(**{"swimmer.drag": "stokes"}))
    b = theory.tail_sperm(swimmer(**{"swimmer.drag": "stokes", "tail.joints": 20}))
    assert b["xi_n"] / a["xi_n"] == pytest.approx(20 / 10, rel=1e-9)
    assert b["sp"] / a["sp"] == pytest.approx(2 ** 0.25, rel=1e-9)
    r = theory.tail_sperm(swimmer(**{"tail.joints": 20}))
    assert r["xi_n"] == pytest.approx(theory.tail_sperm(swimmer())["xi_n"], rel=1e-9)   # RFT: per length
    (v10, _), (v20, _) = _speed_thrust(10, "stokes"), _speed_thrust(20, "stokes")
    assert v20 > 1.15 * v10


# --- linear theory of the angle-driven tail -----------------------------------------------------
def test_linear_theory_small_sperm_number_closed_form():
    """Sp -> 0: eta = s - i Sp^4 q(s), q'''' = s with the same ends, q = s^5/120 - s^3/12 + s^2/6, so
    t = (1 - r)/2 Sp^4 integral(s q' - q) = (1 - r)/2 (7/360) Sp^4."""
    for sp in (0.2, 0.3):
        assert theory.linear_thrust(sp) == pytest.approx(0.25 * 7 / 360 * sp ** 4, rel=2e-3)
    assert theory.linear_thrust(0.3, xi_ratio=0.0) == pytest.approx(2 * theory.linear_thrust(0.3), rel=1e-12)


def test_linear_theory_against_a_collocation_solve():
    """The exponential solution against scipy's solve_bvp of the same boundary-value problem
    (eta, eta', eta'', eta''' as a first-order complex system), and the optimum near Sp = 1.88."""
    from scipy.integrate import solve_bvp

    for sp in (2.0, 4.0):
        x = np.linspace(0, 1, 101)
        sol = solve_bvp(lambda s, y: np.vstack([y[1], y[2], y[3], -1j * sp ** 4 * y[0]]),
                        lambda a, b: np.array([a[0], a[1] - 1, b[2], b[3]]),
                        x, np.zeros((4, x.size), complex), tol=1e-6)
        assert sol.success
        s = np.linspace(0, 1, 4001)
        y = sol.sol(s)
        t_ref = -0.25 * np.trapezoid(np.real(1j * y[0] * np.conj(y[1])), s)
        assert theory.linear_thrust(sp) == pytest.approx(t_ref, rel=1e-4)
    sp_opt, t_opt = theory.optimum_sperm()
    assert sp_opt == pytest.approx(1.88, abs=0.01) and t_opt == pytest.approx(0.0301, abs=2e-4)
    assert theory.linear_thrust(sp_opt) > theory.linear_thrust(sp_opt * 1.1)


def test_sperm_number_of_the_default_tail_by_hand():
    """RFT on the 0.202 mg cylinder (L = 4.3 mm): Sp = L (c_n omega / E I)^(1/4) with
    c_n = 4 pi mu / (ln(2 L / a) + 0.5) written out here."""
    sw = swimmer()
    tg = ms.tail_geometry(sw)
    a, L = tg.base_radius, tg.length
    cn = 4 * math.pi * 0.0964 / (math.log(2 * L / a) + 0.5)
    ei = 1.25e5 * math.pi * a ** 4 / 4
    r = theory.tail_sperm(sw)
    assert r["xi_n"] == pytest.approx(cn, rel=1e-9) and r["bending"] == pytest.approx(ei, rel=1e-9)
    assert r["sp"] == pytest.approx(L * (cn * 2 * math.pi * 90.0 / ei) ** 0.25, rel=1e-9)
    # 002's rule "paper" (k = E I / L at its 10 joints) is a tail 10x softer: Sp x 10^(1/4)
    p = theory.tail_sperm(swimmer(**{"tail.stiffness_rule": "paper"}))
    assert p["sp"] / r["sp"] == pytest.approx(10 ** 0.25, rel=1e-9)


def test_profile_thrust_against_the_exact_uniform_solution():
    """The box-scheme solve of a piecewise tail: a uniform one is the exact solution; every segment
    c times stiffer is the uniform tail at Sp / c^(1/4); softening toward the tip helps at fixed base
    stiffness (the study's design), stiffening toward it hurts."""
    for sp in (2.0, 7.0):
        assert theory.profile_thrust(sp, np.ones(5)) == pytest.approx(theory.linear_thrust(sp), rel=1e-5)
        assert theory.profile_thrust(sp, 16 * np.ones(5)) == pytest.approx(theory.linear_thrust(sp / 2), rel=1e-5)
    t = theory.distribution_thrust(7.0, ("uniform", "exponential a=3", "ascending linear", "beam"))
    assert set(t) == {"uniform", "exponential a=3", "ascending linear"}
    assert t["exponential a=3"] > t["uniform"] > t["ascending linear"]
    with pytest.raises(ValueError):
        theory.profile_thrust(2.0, np.ones(4))


# --- the step: cycle grid, implicit drag and Richardson extrapolation (issue 18) ------------------
@pytest.mark.parametrize("f", [30.0, 50.0, 70.0, 90.0])
@pytest.mark.parametrize("dt", [1.25e-6, 1e-5, 5e-5, 1e-4])
def test_cycle_grid_keeps_whole_steps_and_samples_for_both_runs(f, dt):
    sw = ms.on_cycle_grid(swimmer(**{"swimmer.frequency": f, "simulation.timestep": dt}))
    for s in (sw, ms._coarse(sw)):
        n = 1 / (s.frequency * s.timestep)
        assert n == pytest.approx(round(n), abs=1e-6)                    # whole steps a cycle
        k = round(n) / s.samples_per_cycle
        assert k == pytest.approx(round(k), abs=1e-9) and round(k) >= 1   # samples whole steps apart
    assert ms._coarse(sw).timestep == 2 * sw.timestep
    assert abs(sw.timestep / dt - 1) < 0.2


def test_default_step_matches_the_converged_explicit_path():
    """The default (the implicit midpoint step, 200 steps a drive cycle, no extrapolation) against
    the explicit path at its converged step (Richardson over 2.5 / 5 us; that pair and 1.25 / 2.5 us
    agree to 0.03 %): within 1 % on every index the study ranks, where the first-order Euler
    scheme at the same step is several % off."""
    study = {"simulation.cycles": 10, "simulation.settle_cycles": 4}
    sw = swimmer(**study)
    assert sw.implicit_drag and sw.implicit_scheme == "midpoint" and not sw.extrapolate
    assert sw.timestep == pytest.approx(1 / (200 * sw.frequency), rel=1e-12)
    new = ms.evaluate(sw)
    euler = ms.evaluate(swimmer(**study, **{"fluid.implicit_scheme": "euler"}))
    ref = ms.evaluate(swimmer(**study, **{"simulation.timestep": 2.5e-6, "fluid.implicit": False,
                                          "simulation.extrapolate": True}))
    for k in ("vx", "fx", "efficiency", "cot_m"):
        assert new[k] == pytest.approx(ref[k], rel=0.01), k
    assert abs(euler["vx"] / ref["vx"] - 1) > 0.03                       # the midpoint step does the work
    assert new["efficiency"] == pytest.approx(new["p_mech"] / new["p_elec"], rel=1e-12)
    assert new["cot_m"] == pytest.approx(new["p_elec"] / new["vx"], rel=1e-12)


def test_batch_executor_runs_the_microswimmer_on_threads(tmp_path):
    """`--executor batch` on a microswimmer sweep with 2 workers: its points run together on threads
    of one process (the note says so and why there is no lockstep); results equal the process
    executor's exactly. With one worker it says why it runs them on the pool."""
    sweep_file = _small_sweep(tmp_path, '["vx", "fx", "p_elec"]',
                              '"simulation.cycles" = 4\n"simulation.settle_cycles" = 2',
                              '"swimmer.distribution" = ["uniform", "exponential a=3"]\n'
                              '"swimmer.frequency" = [30.0, 90.0]\n"swimmer.geometry" = ["conical", "flat"]')
    notes = []
    rows = run_sweep(str(sweep_file), str(tmp_path / "b.csv"), executor="batch", workers=2,
                     progress=lambda done, total, note="": notes.append(note))
    ref = run_sweep(str(sweep_file), str(tmp_path / "p.csv"), progress=False)
    assert any("threads of one process" in n and "compiled code" in n for n in notes)
    assert len(rows) == 8
    key = lambda r: (r["swimmer.geometry"], r["swimmer.frequency"], r["swimmer.distribution"])
    got = sorted((key(r), r["vx"], r["fx"], r["p_elec"]) for r in rows)
    want = sorted((key(r), r["vx"], r["fx"], r["p_elec"]) for r in ref)
    assert got == want
    notes.clear()
    run_sweep(str(sweep_file), str(tmp_path / "b1.csv"), executor="batch",
              progress=lambda done, total, note="": notes.append(note))
    assert any("compiled code" in n and "process pool" in n for n in notes)
    notes.clear()                          # the process executor on 2 workers: threads too, same results
    rows = run_sweep(str(sweep_file), str(tmp_path / "p2.csv"), workers=2,
                     progress=lambda done, total, note="": notes.append(note))
    assert any("threads of this process" in n for n in notes)
    assert sorted((key(r), r["vx"], r["fx"], r["p_elec"]) for r in rows) == want


def test_study_window_is_at_steady_state():
    """The study's protocol (10 cycles, the last 6 averaged) against 40 cycles (the last 6 after 34):
    the tail's slowest elastic mode has decayed; measured within 0.14 % on vx and fx (conical, 90 Hz)."""
    geo = {"swimmer.geometry": "conical", "swimmer.frequency": 90.0}
    short = ms.evaluate(ms.load_swimmer(None, geo))
    long = ms.evaluate(ms.load_swimmer(None, {**geo, "simulation.cycles": 40, "simulation.settle_cycles": 34}))
    for k in ("vx", "fx", "p_elec"):
        assert short[k] == pytest.approx(long[k], rel=0.005), k
