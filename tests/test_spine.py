"""The bistable spine of 003 (prb_swim.systems.spine): mirror states, the bar, snap-through, speed, gantry fit.

Independent references: the static rest shapes and the quasi-static snap angle come from a SciPy
energy minimisation of the planar chain (prb_swim.systems.spine.equilibrium / static_fold: NumPy geometry,
no MuJoCo), the mirror image of a run, and synthetic data with a known friction.
"""
from __future__ import annotations

import filecmp
import json
import math
import os

import mujoco
import numpy as np
import pytest
import scipy.optimize

from prb_swim.cli import main as cli
from prb_swim.core.errors import SpecError
from prb_swim.core.tables import read_table
from prb_swim.systems import spine
from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import read_toml
from prb_swim.engine.stability import highest_frequency
from prb_swim.scale.sweep import load_sweep
from prb_swim.systems import registry

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "bistable_spine.toml")
# The complete setting (added mass) at a 1 ms step: stable (limit 2.2 ms) and ~10x cheaper than
# the paper setting; its mean speed is ~10 % off the converged value, which these tests don't need.
CHEAP = ('environment.fluid.model="drag"', "environment.fluid.added_mass=true", "simulation.timestep=1e-3")


def test_shipped_spec_equals_package_copy():
    # `prb-swim spine ...` without --spec reads the package copy; it must be the shipped model.
    assert filecmp.cmp(SPEC, spine.SPEC_PATH, shallow=False)


def test_two_mirror_states_are_the_static_rest_shapes():
    """Servo held at zero (paper setting, 4 s): started bent to either side, the spine settles into
    mirror images of each other, each the chain's static energy minimum under the bar."""
    r = spine.states(SPEC, settle_time=4.0)
    assert (r.plus.side, r.minus.side) == (1, -1)
    # Mirror symmetry: the model and the two starts are exact mirror images, so only rounding
    # separates the runs (measured 4e-13 m over the whole chain).
    assert r.shape_mirror_error < 1e-9
    assert r.tip_mirror_error < 1e-9
    for st in (r.plus, r.minus):
        assert st.rod_speed < 1e-4                         # at rest (measured 7e-8 rad/s)
        assert st.max_deflection > 0.1                     # a deep C, not a straight strip (136 mm)
        # Against the independent static solution: the residual is the soft bar's give under its
        # ~5 N compression (tendon/connect constraints with time constant 2 dt); measured 2.8e-5 m.
        assert st.equilibrium_error < 1e-4
        assert st.constraint_error < 1e-4
    rm = build(spine.with_values(spine.load(SPEC), amplitude_deg=0.0))
    ep, em = spine.equilibrium(rm, 1), spine.equilibrium(rm, -1)
    assert ep.energy == pytest.approx(em.energy, rel=1e-9)
    assert np.allclose(ep.points * [1, -1], em.points, atol=1e-7)   # the statics are mirror images too


def test_bar_holds_length_and_pin_through_a_snap():
    """Through a snap-through (paper setting), the constraint_length sensor stays at Lc and the tip
    at the bar's end; the sensor agrees with the distance between the recorded sites."""
    s = spine.load(SPEC)
    rm = build(s)
    lc = s.length_constraint.length
    adr = rm.model.sensor("constraint_length").adr[0]
    madr = rm.model.joint("motor").qposadr[0]
    eq = spine.equilibrium(rm, 1)
    sensed = []

    def record(model, data):
        if not sensed:
            data.qpos[madr] = eq.motor_angle   # start at rest: the servo holds the rest shape
        sensed.append(float(data.sensordata[adr]))
    traj = simulate(rm, 1.5, initial_joint_angles=eq.joint_angles,
                    control=spine.half_wave(0.0, math.radians(115.0), 0.5, -1.0), external=record)
    sensed = np.array(sensed[1:])
    w = spine.mid_deflection_points(spine.body_points(rm, traj), spine.nodes(rm), 0.4)
    assert w[0] > 0 > w[-1]                                 # it did snap
    # 2 dt constraint time constant under a bar force of a few N: measured max 6e-5 m (0.03 %).
    assert np.max(np.abs(sensed - lc)) < 2e-4
    dist = np.linalg.norm(traj.tip_pos - traj.base_pos, axis=1)
    assert np.max(np.abs(dist - lc)) < 2e-4
    tip_body = spine.body_points(rm, traj)[:, -1]
    assert np.max(np.abs(tip_body - [lc, 0.0])) < 2e-4    # pinned at the bar's end, not just at range


def test_a_bar_free_to_turn_about_the_servo_never_snaps():
    # anchor = "base": the bar is pinned at the servo axis and turns with it, so the servo only
    # rotates the whole C (it carries no moment at rest): no snap even at 115 deg (why the spine
    # needs anchor = "holder"). Measured: w stays within 15 % of its rest value.
    s = spine.load(SPEC, list(CHEAP) + ['length_constraint.anchor="base"'])
    rm = build(s)
    eq = spine.equilibrium(rm, 1)
    assert abs(eq.motor_torque) < 1e-5                      # no moment on the servo at rest
    t = spine.snaps(rm, 115.0, 0.5, 1, start=eq)
    assert not t.crossed and not t.snapped


def test_threshold_bisection_brackets_and_matches_the_static_fold():
    tol = 2.0
    r = spine.threshold(SPEC, CHEAP, tolerance_deg=tol)
    lo, hi = r.bracket_deg
    assert hi - lo <= tol and r.amplitude_deg == hi
    assert r.simulations == len(r.trials)
    rm = build(spine.load(SPEC, CHEAP))
    eq = spine.equilibrium(rm, 1)
    # Re-simulated independently of the bisection: just below does not snap, just above does,
    # and well below / above likewise (the snap is monotone in the amplitude here).
    assert not spine.snaps(rm, lo, 0.5, 1, start=eq).snapped
    assert spine.snaps(rm, hi, 0.5, 1, start=eq).snapped
    assert not spine.snaps(rm, lo - 2 * tol, 0.5, 1, start=eq).snapped
    assert spine.snaps(rm, hi + 2 * tol, 0.5, 1, start=eq).snapped
    # A 1 s half-wave is slow next to the strip's modes: the dynamic threshold sits just above the
    # quasi-static fold of the energy landscape (measured 92.5 vs 91.1 deg; servo lag and drag add).
    assert r.static_fold_deg <= hi + 0.5
    assert hi - r.static_fold_deg < 4.0


def test_speed_sign_mirror_and_regression():
    """Forward is nose-first; the mirrored gait swims at the same speed with mirrored drift; the
    reported speed is the least-squares slope of the head position along the nose."""
    over = list(CHEAP) + ["simulation.duration=3.0"]
    a = spine.speed(SPEC, over, keep_run=True)
    b = spine.speed(SPEC, over, amplitude_deg=-115.0)      # starts on the other side, servo mirrored
    assert a.snaps >= 3
    assert a.speed > 0.01                                   # swims nose-first (measured 0.07 m/s)
    # Mirror image runs: exactly equal up to rounding (measured 1e-15 m/s).
    assert b.speed == pytest.approx(a.speed, abs=1e-9)
    assert b.lateral == pytest.approx(-a.lateral, abs=1e-9)
    tr = a.run.traj
    fwd = spine.forward_axis(build(spine.load(SPEC, over)), tr)[0]
    x = tr.head_pos @ fwd
    assert np.polyfit(tr.t, x, 1)[0] == pytest.approx(a.speed, rel=1e-9)
    assert (x[-1] - x[0]) / tr.t[-1] == pytest.approx(a.speed, rel=0.3)   # net travel agrees roughly
    assert np.allclose(fwd, [-1.0, 0.0, 0.0])               # nose = world -x for the shipped mount


def test_optimizer_respects_the_simulation_budget():
    over = list(CHEAP) + ["simulation.duration=2.0"]
    r = spine.optimize(SPEC, over, (0.19, 0.23), (95.0, 120.0), max_simulations=6)
    assert r.simulations <= 6 and len(r.history) == r.simulations
    assert r.speed == max(h[2] for h in r.history)
    assert 0.19 <= r.length <= 0.23 and 95.0 <= r.amplitude_deg <= 120.0


@pytest.mark.slow
def test_gantry_friction_recovery():
    """Speeds synthesised at a known friction (0.05 N) with 2 % noise at two lengths (paper
    setting, 2.5 s runs): the per-length root finds recover it, starting from the spec's 0.0907 N."""
    over = ["simulation.duration=2.5"]
    true = 0.05
    data = spine.synthesize_speeds(SPEC, over, lengths=(0.20, 0.24), runs=3, frictionloss=true, noise=0.02,
                                   seed=1)
    fit = spine.fit_gantry(data, SPEC, over)
    # 2 % noise on 3 runs moves each mean ~1.2 %; the speed's elasticity to friction is ~0.5 here,
    # so each per-length value is within ~3 %: allow 8 %. Measured: -1.8 % and -0.02 % per length,
    # -0.9 % on average, 16 simulations.
    for x in fit.per_length:
        assert x.value == pytest.approx(true, rel=0.08)
        assert x.ci95[0] < true < x.ci95[1]
    assert fit.value == pytest.approx(true, rel=0.05)
    assert fit.ci95[0] < true < fit.ci95[1]
    assert fit.rmse < 0.05 * np.mean([np.mean(v) for v in data.values()])
    rec = spine.gantry_record(fit, argv=["test"])
    assert rec.kind == "gantry" and rec.parameters["frictionloss"].value == fit.value
    assert len(rec.extra["per_length"]) == 2


BAD_SPEEDS = {
    "nan": "constraint_length,speed\n0.2,0.05\n0.2,nan\n0.24,0.05\n",
    "missing column": "constraint_length,velocity\n0.2,0.05\n0.24,0.05\n",
    "one length": "constraint_length,speed\n0.2,0.05\n0.2,0.06\n0.2,0.055\n",
    "non-numeric": "constraint_length,speed\n0.2,fast\n0.24,0.05\n",
    "negative speed": "constraint_length,speed\n0.2,-0.05\n0.24,0.05\n",
    "empty": "",
    "header only": "constraint_length,speed\n",
    "ragged row": "constraint_length,speed\n0.2,0.05,7\n0.24,0.05\n",
    "length beyond the rod": "constraint_length,speed\n0.2,0.05\n0.5,0.05\n",
}


@pytest.mark.parametrize("case", list(BAD_SPEEDS))
def test_fit_gantry_bad_input(case, tmp_path, capsys):
    src = tmp_path / "speeds.csv"
    src.write_text(BAD_SPEEDS[case])
    out = tmp_path / "rec.json"
    code = cli.main(["fit", "gantry", SPEC, str(src), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("prb-swim: error:")
    assert "Traceback" not in err
    assert not out.exists() and os.listdir(tmp_path) == ["speeds.csv"]


def test_fit_gantry_missing_file_and_directory(tmp_path, capsys):
    code = cli.main(["fit", "gantry", SPEC, str(tmp_path / "nope.csv"), "--out", str(tmp_path / "r.json")])
    assert code == 2 and "no such file" in capsys.readouterr().err
    good = tmp_path / "s.csv"
    good.write_text("constraint_length,speed\n0.2,0.05\n0.24,0.05\n")
    code = cli.main(["fit", "gantry", SPEC, str(good), "--out", str(tmp_path / "no" / "r.json")])
    assert code == 2 and "output directory" in capsys.readouterr().err


# ------------------------------------------------------------------ one speed metric, one sweep, the CLI
FAST = list(CHEAP) + ["simulation.duration=1.0"]
FAST_VALUES = {"environment.fluid.model": "drag", "environment.fluid.added_mass": True,
               "simulation.timestep": 1e-3, "simulation.duration": 1.0}


def test_sweep_evaluator_reports_the_speed_of_speed():
    """The spine's sweep evaluator (system "spine") and spine.speed() give the same speed for the
    same point: both start at rest from the computed equilibrium and use metrics.forward_speed."""
    got = spine.evaluate_point(SPEC, {**FAST_VALUES, "length_constraint.length": 0.22})
    assert set(got) == set(spine.METRICS)
    r = spine.speed(SPEC, FAST, length=0.22, keep_run=True)
    assert got["speed"] == r.speed and got["lateral"] == r.lateral and got["stderr"] == r.stderr
    assert got["snaps"] == r.snaps
    tr = r.run.traj
    # the one metric: the regression slope of the head along the nose
    fwd = spine.forward_axis(build(spine.load(SPEC, FAST)), tr)[0]
    assert r.speed == pytest.approx(np.polyfit(tr.t, tr.head_pos @ fwd, 1)[0], rel=1e-9)
    assert math.isfinite(got["power"]) and got["mid_amplitude"] > 0.01


def test_spine_sweep_command_and_speed_command_agree(tmp_path, capsys):
    """`prb-swim spine sweep` (prb_swim.sweep with the spine's evaluator) and `prb-swim spine speed`
    report the same speed for the same run."""
    csv, js = tmp_path / "sweep.csv", tmp_path / "speed.json"
    sets = [x for item in FAST for x in ("--set", item)]
    assert cli.main(["spine", "sweep", SPEC, *sets, "--lengths", "0.2,0.24", "--out", str(csv)]) == 0
    assert "least-squares slope" in capsys.readouterr().out
    assert cli.main(["spine", "speed", SPEC, *sets, "--set", "length_constraint.length=0.24",
                     "--out", str(js)]) == 0
    table = read_table(csv)
    assert list(table["constraint_length"]) == [0.2, 0.24]
    speed = json.loads(js.read_text())["speed"]
    assert table["speed"][1] == pytest.approx(speed, rel=1e-8)       # CSV keeps 9 digits


def test_old_spec_spelling_still_works_with_a_deprecation_line(tmp_path, capsys):
    js = tmp_path / "s.json"
    sets = [x for item in FAST for x in ("--set", item)]
    assert cli.main(["spine", "speed", "--spec", SPEC, *sets, "--out", str(js), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "--spec is deprecated" in err and js.exists()
    # fit gantry: the old `fit gantry SPEEDS --spec SPEC` (bad data: fails before any simulation)
    src = tmp_path / "speeds.csv"
    src.write_text(BAD_SPEEDS["one length"])
    code = cli.main(["fit", "gantry", str(src), "--spec", SPEC, "--out", str(tmp_path / "r.json")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 2
    assert "--spec is deprecated" in lines[0] and "two or more constraint lengths" in lines[1]


def test_spine_sweep_file_names_the_spine_system():
    assert read_toml(os.path.join(ROOT, "models", "spine_sweep.toml"))["sweep"]["system"] == "spine"


@pytest.mark.skipif("spine" not in registry.names(), reason="systems.registry does not name the spine yet")
def test_registry_finds_the_spine_and_its_evaluator():
    sys_ = registry.get("spine")
    assert sys_.evaluate is spine.evaluate_point and tuple(sys_.metrics) == spine.METRICS
    assert registry.system_of(SPEC).name == "spine"
    sw = load_sweep(os.path.join(ROOT, "models", "spine_sweep.toml"))
    assert sw.system == "spine" and set(sw.metrics) <= set(spine.METRICS)


def test_out_format_comes_from_the_suffix(tmp_path, capsys):
    # a result the command cannot write in that format is refused before any simulation
    assert cli.main(["spine", "speed", "--out", str(tmp_path / "r.md")]) == 2
    assert "writes .json" in capsys.readouterr().err
    assert cli.main(["spine", "sweep", "--out", str(tmp_path / "r.xml")]) == 2
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------- joint placement: 003's chain beside ours
ENDS = 'rod.joint_placement="link_ends"'
STRIP_EI = 2.0e10 * 0.040 * 0.000254 ** 3 / 12          # E I [N m^2] of a 20 GPa, 40 x 0.254 mm strip


def _cantilever(links, placement, **rod):
    """A clamped 0.4 m strip, no fluid, no gravity, bending about local y (deflecting along z)."""
    return build({"rod": {"length": 0.4, "links": links, "joint_placement": placement, "bending": "planar",
                          "section": {"shape": "rectangle", "width": 0.040, "thickness": 0.000254},
                          "material": {"youngs_modulus": 2.0e10, "density": 1235.0}, **rod},
                  "mount": {"type": "clamped"},
                  "environment": {"gravity": [0.0, 0.0, 0.0], "fluid": {"model": "none"}}})


def _tip_deflection(rm, load):
    """Static tip deflection [m] along z under a dead tip load ``load`` [N] along +z: MuJoCo's own
    spring torques balance the load's generalised force (fixed point q += residual / k)."""
    m = rm.model
    d = mujoco.MjData(m)
    k = np.array([np.ravel(m.jnt_stiffness[j])[0] for j in range(m.njnt)])
    tip_site = m.site("site_tip").id
    body = int(m.site_bodyid[tip_site])
    for _ in range(200):
        mujoco.mj_forward(m, d)
        ext = np.zeros(m.nv)
        mujoco.mj_applyFT(m, d, np.array([0.0, 0.0, load]), np.zeros(3), d.site_xpos[tip_site], body, ext)
        step = (d.qfrc_passive + ext - d.qfrc_bias) / k
        d.qpos[:] += step
        if np.max(np.abs(step)) < 1e-15:
            break
    mujoco.mj_forward(m, d)
    return float(d.site_xpos[tip_site][2])


def test_joint_placement_is_validated():
    with pytest.raises(SpecError, match="rod.joint_placement"):
        spine.load(SPEC, ['rod.joint_placement="link_starts"'])
    with pytest.raises(SpecError, match="rod.links"):
        spine.load(SPEC, [ENDS, "rod.links=1", "rod.stiffness=0.1"])
    # link_ends has one joint fewer than links: a per-joint list counts joints
    with pytest.raises(SpecError, match="rod.stiffness"):
        spine.load(SPEC, [ENDS, "rod.stiffness=[" + ",".join(["0.8764"] * 10) + "]"])
    s = spine.load(SPEC, [ENDS, "rod.stiffness=[" + ",".join(["0.8764"] * 9) + "]"])
    assert s.joint_placement == "link_ends" and s.n_joints == 9 and spine.load(SPEC).n_joints == 10
    with pytest.raises(SpecError, match="rod.joint_placement"):
        build({"rod": {"joint_placement": "link_ends", "segments": [
            {"length": 0.1, "links": 2, "section": {"shape": "circle", "diameter": 0.01}, "material": "ABS"}]}})


def test_link_ends_chain_is_003s_and_matches_its_own_closed_form():
    """link_ends: N equal links, N - 1 joints at s = l .. (N - 1) l, the first link rigid with the
    holder, each joint's stiffness as given. A tip load P on such a chain bends joint j by
    P (L - s_j) / k, so the tip moves P l^2 / k * sum_{m=1}^{N-1} m^2 (small deflection, by hand)."""
    n, k, load = 6, 0.05, 2e-5
    rm = _cantilever(n, "link_ends", stiffness=k)
    l = 0.4 / n
    assert np.allclose(rm.geometry.s_joint, l * np.arange(1, n))
    assert rm.model.njnt == n - 1 and len(rm.body_names) == n        # rod_base is the first link
    assert np.allclose(rm.geometry.k_bend[:, 0], k)
    exact = load * l ** 2 / k * sum(m * m for m in range(1, n))   # 2.7e-4 m: linear regime
    assert _tip_deflection(rm, load) == pytest.approx(exact, rel=1e-4)
    # the links weigh the same: the first link (rod_base) is one whole link, not a half stub
    masses = [rm.model.body(b).mass[0] for b in rm.body_names]
    assert np.allclose(masses, masses[0], rtol=1e-9)


@pytest.mark.parametrize("placement", ["element_centres", "link_ends"])
def test_both_placements_converge_to_euler_bernoulli(placement):
    """Beam-theory joints (k = E I / l): the tip-loaded cantilever against P L^3 / (3 E I). The
    discrete closed forms (derived by hand): element centres are the midpoint rule of
    int (L - s)^2 ds, ratio 1 - 1/(4 N^2); link ends lose the compliance of [0, l/2] and give
    sum_{m<N} m^2 / (N^3 / 3) = (1 - 1/N)(1 - 1/(2N)), first order, from below (too stiff)."""
    load = 2e-5
    eb = load * 0.4 ** 3 / (3 * STRIP_EI)                            # 1.2 mm: 0.3 % of L
    err = {}
    for n in (5, 10, 20):
        got = _tip_deflection(_cantilever(n, placement), load) / eb
        want = 1 - 1 / (4 * n * n) if placement == "element_centres" else (1 - 1 / n) * (1 - 1 / (2 * n))
        assert got == pytest.approx(want, abs=2e-5), (n, got, want)
        err[n] = got - 1
    order = math.log2(err[10] / err[20])
    assert order == pytest.approx(2.0 if placement == "element_centres" else 1.0, abs=0.15)
    if placement == "link_ends":
        assert all(e < 0 for e in err.values())                   # converges from below


def _fold_by_penalty(n, k, kp, length, chord, side=1):
    """Quasi-static snap angle [deg] of 003's chain, solved here independently of the library's
    SLSQP statics: n equal links, joints of stiffness k between neighbours, the first link turned
    by the servo angle phi held by its gain kp at the command u; the tip pinned at (chord, 0) by a
    stiff quadratic penalty; BFGS energy minima followed in the command (continuation from a bulge
    to ``side``) until the minimum on that side disappears (the chain falls to the other side)."""
    l = length / n
    pen = 1e7                                           # N/m: bar error ~ 1e-6 m under its few N
    target = np.array([chord, 0.0])

    def energy(x, u):
        psi = x[0] + np.concatenate([[0.0], np.cumsum(x[1:])])
        r = l * np.array([np.cos(psi).sum(), np.sin(psi).sum()]) - target
        g = np.cumsum((pen * l * (-np.sin(psi) * r[0] + np.cos(psi) * r[1]))[::-1])[::-1]
        g[0] += kp * (x[0] - u)
        g[1:] += k * x[1:]
        return 0.5 * kp * (x[0] - u) ** 2 + 0.5 * k * np.sum(x[1:] ** 2) + 0.5 * pen * r @ r, g

    def solve(x0, u):
        return scipy.optimize.minimize(energy, x0, args=(u,), jac=True, method="BFGS",
                                       options={"gtol": 1e-10, "maxiter": 20000}).x

    def on_side(x):                                     # the mid-length node's side of the bar
        psi = x[0] + np.concatenate([[0.0], np.cumsum(x[1:])])
        y = l * np.cumsum(np.sin(psi))
        mid = y[n // 2 - 1] if n % 2 == 0 else 0.5 * (y[n // 2 - 1] + y[n // 2])
        return np.sign(mid) == side

    good, x = 0.0, solve(np.concatenate([[0.5 * side], np.full(n - 1, -side * math.pi / n)]), 0.0)
    assert on_side(x)
    bad = None
    while bad is None:
        xn = solve(x, -side * math.radians(good + 2.0))
        if on_side(xn):
            good, x = good + 2.0, xn
        else:
            bad = good + 2.0
    while bad - good > 0.02:
        mid = 0.5 * (good + bad)
        xn = solve(x, -side * math.radians(mid))
        good, x, bad = (mid, xn, bad) if on_side(xn) else (good, x, mid)
    return 0.5 * (good + bad)


def test_link_ends_snap_threshold_against_an_independent_quasi_static_solve():
    """Five links (four joints, 003's k scaled by 5/10: the same continuum), paper setting: the
    library's fold and the MuJoCo bisection against the penalty/BFGS fold solved above."""
    n = 5
    ov = [ENDS, f"rod.links={n}", f"rod.stiffness={0.8764 * n / 10!r}",
          f"rod.joint_damping={0.0004511 * n / 10!r}"]
    s = spine.load(SPEC, ov)
    fold = _fold_by_penalty(n, 0.8764 * n / 10, s.motor.kp, s.length, s.length_constraint.length)
    assert spine.static_fold(build(s), 1) == pytest.approx(fold, abs=0.1)        # measured 73.77 / 73.77
    r = spine.threshold(SPEC, ov, tolerance_deg=0.5, lo_deg=70.0, hi_deg=80.0)
    # a 1 s half-wave is slow next to the chain's modes: just above the fold (measured +1.3 deg)
    assert fold - 0.1 <= r.amplitude_deg <= fold + 3.0, (r.amplitude_deg, fold)


# ----------------------------------------------------------------------------------- the stable step
STIFF_ROOT = "rod.stiffness=[" + ",".join(["500.0"] + ["0.8764"] * 9) + "]"   # needs dt < 1.6e-5 s


@pytest.mark.parametrize("command", ["threshold", "states", "speed", "sweep"])
def test_every_spine_command_refuses_a_timestep_above_the_stable_step(command, tmp_path, capsys):
    out = tmp_path / ("r.csv" if command == "sweep" else "r.json")
    code = cli.main(["spine", command, "--set", STIFF_ROOT, "--out", str(out)]
                    + (["--lengths", "0.2,0.22"] if command == "sweep" else []))
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and not out.exists()
    assert "simulation.timestep = 0.0001 s" in err
    stable = float(err.split("stable step ")[1].split(" s")[0])
    assert 1.4e-5 < stable < 1.8e-5            # the independent estimate: 1.6e-5 s
    assert f"--set simulation.timestep={0.5 * stable:.2g}" in err
    # the step it asks for is accepted
    assert spine.check_timestep(build(spine.load(SPEC, [STIFF_ROOT, "simulation.timestep=8e-6"]))) > 8e-6


def test_the_refused_step_really_is_unstable():
    """The estimate is the limit of the explicit spring: the same stiff root joint on a clamped
    strip (no fluid, no damping) grows without bound just above it and stays bounded just below."""
    rm = _cantilever(10, "element_centres", stiffness=[500.0] + [0.8764] * 9)
    limit = 2.0 / highest_frequency(rm.model)
    growth = {}
    for f in (0.5, 0.95, 1.05):
        m = rm.model
        m.opt.timestep = f * limit
        d = mujoco.MjData(m)
        d.qpos[0] = 1e-3
        peak = 0.0
        for _ in range(4000):
            mujoco.mj_step(m, d)
            peak = max(peak, float(np.max(np.abs(d.qpos))))
        growth[f] = peak / 1e-3
    # bounded below the limit (symplectic Euler's stiff-mode amplitude factor 1/sqrt(1 - (omega dt/2)^2)
    # is at most 3.2 at 0.95 of it; measured peaks 4.5x / 8.1x the start at 0.5 / 0.95), unbounded above
    assert growth[0.95] < 3.5 * growth[0.5] and growth[1.05] > 1e3 * growth[0.5], growth


@pytest.mark.slow
def test_threshold_of_003s_chain_is_near_its_80_deg_and_ours_above_85(capsys):
    """The issue's acceptance through the CLI (paper setting, 10 links, 0.5 Hz): 003's chain within
    4 deg of 003's 80 deg (measured 83.55), ours above 85 (measured 92.54)."""
    got = {}
    for name, extra in (("ends", ["--set", ENDS]), ("centres", [])):
        assert cli.main(["spine", "threshold", *extra]) == 0
        line = capsys.readouterr().out.splitlines()[0]
        got[name] = float(line.split("): ")[1].split(" deg")[0])
        assert ("link ends" in line) == (name == "ends")
    assert abs(got["ends"] - 80.0) <= 4.0 and got["centres"] > 85.0, got
