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

import numpy as np
import pytest

from prb_swim.cli import main as cli
from prb_swim.core.tables import read_table
from prb_swim.systems import spine
from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import read_toml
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
