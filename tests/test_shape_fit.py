"""The drag-lift shape fit (001 Sec. IV-B): marker kinematics, marker files, recovery, CLI.

Independent references: the tip site MuJoCo computes (s = L), a straight rod at rest (positions
along the axis from the base site), the one-link chain's closed-form rest geometry and the exact
45 deg hook arc (second-order convergence with the hook's link count), the steady regime's rigid
rotation with the motor (what makes the fitted azimuth a pure heading), the mirror symmetry of the
two motor directions (the sign convention of C_L), the mean of a chi distribution (the errors of
pure noise), and known coefficients recovered from noisy synthetic markers made at half the fit's
timestep.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from prb_swim.systems.flagellum import module as fl
from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.records import load_record
from prb_swim.cli.main import main
from prb_swim.systems.flagellum.drag_lift import (Markers, ShapeProblem, default_arc_lengths, fit_drag_lift,
                                                  marker_positions, read_markers, rotate_about, synthesize,
                                                  trajectory_markers, write_markers)
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "flagellum_smooth_sil_940.toml")
EXAMPLE = os.path.join(ROOT, "models", "data", "flagellum_markers.csv")
KAPPA = 15.70796          # 1/m: the hook's rest curvature in the spec (45 deg over 50 mm)
L_HOOK = 0.05


def _rest_traj(overrides):
    """Model and a trajectory whose first sample (t = 0) is the rest shape (a stable step: a
    finely cut ABS hook is stiff)."""
    rm = fl.prepare(SPEC, overrides)
    return rm, simulate(rm, 5 * rm.model.opt.timestep, sample_rate=1.0 / rm.model.opt.timestep)


# ---------------------------------------------------------------------------------------------
# marker kinematics
def test_last_point_is_the_tip_site_and_points_are_continuous_across_joints():
    """s = L against MuJoCo's tip site over a deforming run; points just before and after every
    joint coincide (the link before a joint ends where the next one starts)."""
    ov = fl.module_overrides(SPEC, fraction=1.0, coefficients_from=(1.0, -0.2), links=3)
    rm = fl.prepare(SPEC, ov)
    tr = simulate(rm, 0.6, sample_rate=50)
    L = rm.geometry.length
    tip = trajectory_markers(rm, tr, [L])[:, 0]
    assert np.max(np.abs(tip - tr.tip_pos)) < 1e-12
    assert np.ptp(tr.tip_pos, axis=0).max() > 0.05         # it did move and bend
    eps = 1e-7
    sj = rm.geometry.s_joint
    before = trajectory_markers(rm, tr, sj - eps)
    after = trajectory_markers(rm, tr, sj + eps)
    assert np.max(np.linalg.norm(after - before, axis=2)) < 2.01 * eps
    # a single pose gives the same as the trajectory form
    one = marker_positions(rm.geometry, tr.link_pos[-1], tr.link_quat[-1], [0.1, L])
    assert np.allclose(one, trajectory_markers(rm, tr, [0.1, L])[-1], atol=0, rtol=0)


def test_straight_rod_at_rest_lies_on_the_axis():
    """Without the hook's pre-curvature the module at rest hangs straight down (mount euler
    [0, 90, 0]: the head's x is world -z) from the base site at the canister's face."""
    rm, tr = _rest_traj(["rod.segments.0.rest_curvature=[0.0, 0.0]", "rod.segments.1.links=5"])
    base = tr.base_pos[0]
    assert np.allclose(base, [0.0, 0.0, -0.035], atol=1e-12)    # half the 70 mm canister
    s = np.array([0.0, 0.01, 0.025, 0.05, 0.0811, 0.2, 0.3499, 0.35])
    p = trajectory_markers(rm, tr, s)[0]
    assert np.allclose(p, base + np.outer(s, [0.0, 0.0, -1.0]), atol=1e-12)


def _arc(s):
    """The exact rest shape in the rod_base frame: a 45 deg arc about local y over the hook, then
    straight along the hook's end tangent."""
    sh = np.minimum(s, L_HOOK)
    p = np.stack([np.sin(KAPPA * sh) / KAPPA, 0 * sh, -(1 - np.cos(KAPPA * sh)) / KAPPA], -1)
    t_end = np.array([math.cos(KAPPA * L_HOOK), 0.0, -math.sin(KAPPA * L_HOOK)])
    return p + np.outer(np.maximum(s - L_HOOK, 0.0), t_end)


def _local(tr, p):
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, tr.link_quat[0, 0])
    return (p - tr.link_pos[0, 0]) @ R.reshape(3, 3)


def test_pre_curved_hook_at_rest_matches_the_chain_and_converges_to_the_arc():
    s = np.array([0.0125, 0.025, 0.0375, 0.05, 0.125, 0.35])
    # one hook link: the chain's own closed form (straight stub to the joint at L_h / 2, then the
    # whole 45 deg turn there, the filament straight on)
    rm, tr = _rest_traj(["rod.segments.1.links=2"])
    p = _local(tr, trajectory_markers(rm, tr, s)[0])
    th = KAPPA * L_HOOK
    j = L_HOOK / 2
    chain = np.where(s[:, None] <= j, np.outer(s, [1, 0, 0]),
                     np.array([j, 0, 0]) + np.outer(s - j, [math.cos(th), 0, -math.sin(th)]))
    assert np.allclose(p, chain, atol=1e-12)
    # against the exact arc (densely along the hook, and on the filament): the midpoint chain
    # deviates by ~ kappa l^2 / 8 (l = L_h / n), so the error falls 4x per halving of the link
    dense = np.concatenate([np.linspace(0.0, L_HOOK, 401), [0.125, 0.35]])
    errs = []
    for n in (1, 2, 4, 8):
        rm, tr = _rest_traj([f"rod.segments.0.links={n}", "rod.segments.1.links=2"])
        p = _local(tr, trajectory_markers(rm, tr, dense)[0])
        err = float(np.max(np.linalg.norm(p - _arc(dense), axis=1)))
        bound = KAPPA * (L_HOOK / n) ** 2 / 8
        assert 0.9 * bound < err < 1.05 * bound, (n, err, bound)
        errs.append(err)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios
    assert errs[0] < 5e-3 and errs[-1] < 1e-4


def test_steady_shape_turns_rigidly_with_the_motor():
    """Once settled, the markers at t + dt are those at t turned by omega dt about the module
    axis (right-handed about motor -> tip for a positive speed): the azimuth is a pure heading."""
    period = 2 * math.pi / fl.OMEGA_MAX
    t = 3.0 * period + np.linspace(0.0, 0.4, 9)
    dt = 0.25 * period
    md = Markers(path="<test>", t=np.concatenate([t, t + dt]), pos=np.zeros((2 * len(t), 6, 3)))
    prob = ShapeProblem(SPEC, md, fraction=1.0, links=3)
    p = prob.simulate(1.0, -0.2)
    a, b = p[:len(t)], p[len(t):]
    turned = rotate_about(a, prob.base, prob.axis, fl.OMEGA_MAX * dt)
    assert np.max(np.linalg.norm(b - a, axis=2)) > 0.1                # a quarter turn apart
    assert np.max(np.linalg.norm(turned - b, axis=2)) < 5e-4          # settled to < 0.5 mm


def test_the_other_direction_is_the_mirror_image_with_the_same_coefficients():
    """C_L is given for the positive direction: a module turning the other way with the same
    (C_D, C_L) is the mirror image (y -> -y: the hook bends in the x-z plane at t = 0)."""
    t = np.linspace(0.3, 1.2, 10)
    plus = synthesize(SPEC, 0.9, -0.3, t, fraction=0.9, direction=1, links=2, timestep_factor=1.0)
    minus = synthesize(SPEC, 0.9, -0.3, t, fraction=0.9, direction=-1, links=2, timestep_factor=1.0)
    mirrored = plus.pos * np.array([1.0, -1.0, 1.0])
    assert np.max(np.abs(plus.pos[..., 1])) > 0.05             # the shape is not planar
    assert np.max(np.abs(minus.pos - mirrored)) < 1e-9


# ---------------------------------------------------------------------------------------------
# marker files
def test_marker_file_round_trip_and_defaults(tmp_path):
    spec = load_spec(SPEC)
    assert np.allclose(default_arc_lengths(spec), [0.025, 0.05, 0.125, 0.2, 0.275, 0.35])
    rng = np.random.default_rng(0)
    md = Markers(path="x", t=np.arange(5) * 0.04 + 1.0, pos=rng.normal(0, 0.1, (5, 6, 3)),
                 arc_lengths=np.array([0.02, 0.05, 0.1, 0.2, 0.3, 0.35]))
    p = tmp_path / "m.csv"
    write_markers(p, md, ["a comment"])
    back = read_markers(p)
    assert back.path == str(p) and back.comments == ["a comment"]
    assert np.allclose(back.t, md.t, atol=1e-6) and np.allclose(back.pos, md.pos, atol=1e-6)
    assert np.allclose(back.arc_lengths, md.arc_lengths)
    # no arc_lengths line, columns in another order, upper case, an extra column: defaults apply
    cols = [f"M{i}_{c}" for i in range(6, 0, -1) for c in "zyx"]
    rows = [",".join(["t", "frame"] + cols)]
    for k in range(3):
        rows.append(",".join([f"{0.1 * k:.3f}", str(k)] + [f"{0.001 * (j + k):.4f}" for j in range(18)]))
    q = tmp_path / "n.csv"
    q.write_text("\n".join(rows) + "\n")
    m2 = read_markers(q)
    assert m2.arc_lengths is None and m2.pos.shape == (3, 6, 3)
    assert m2.pos[1, 5, 2] == pytest.approx(0.001)          # m6_z is the first marker column


def test_the_example_file_reads():
    md = read_markers(EXAMPLE)
    assert md.n_markers == 6 and len(md) >= 30
    assert np.allclose(md.arc_lengths, [0.025, 0.05, 0.125, 0.2, 0.275, 0.35])


def _write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


HEAD6 = "t," + ",".join(f"m{i}_{c}" for i in range(1, 7) for c in "xyz")
ROW = ",".join(["0.0"] + ["0.01"] * 18)
ROW2 = ",".join(["0.1"] + ["0.01"] * 18)


@pytest.mark.parametrize("text, needle", [
    ("# only a comment\n", "no header"),
    (HEAD6.replace("t,", "time,") + "\n" + ROW + "\n" + ROW2 + "\n", "'t'"),
    (HEAD6.replace(",m3_z", "") + "\n" + ROW[:-5] + "\n" + ROW2[:-5] + "\n", "m3_z"),
    (HEAD6 + "\n" + ROW + "\n" + ROW2.replace("0.01", "nan", 5).replace("nan", "0.01", 4) + "\n", "'m2_y'"),
    (HEAD6 + "\n" + ROW + "\n" + ROW2.replace("0.01", "abc", 1) + "\n", "'m1_x'"),
    (HEAD6 + "\n" + ROW + "\n" + ROW2[:-5] + "\n", "fields"),
    (HEAD6 + "\n" + ROW2 + "\n" + ROW + "\n", "'t'"),
    (HEAD6 + "\n" + ROW + "\n", "at least"),
    ("t,m1_x,m1_y,m1_z\n0,1,2,3\n1,1,2,3\n", "arc_lengths"),
    ("# arc_lengths = 0.1, 0.2\nt,m1_x,m1_y,m1_z\n0,1,2,3\n1,1,2,3\n", "arc_lengths"),
    ("# arc_lengths = 0.1, x\nt,m1_x,m1_y,m1_z\n0,1,2,3\n1,1,2,3\n", "arc_lengths"),
    ("# arc_lengths = 0.2, 0.1\nt,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n0,1,2,3,1,2,3\n1,1,2,3,1,2,3\n", "increase"),
    (HEAD6 + ",m1_w\n" + ROW + ",0\n" + ROW2 + ",0\n", "'m1_w'"),
    (HEAD6 + ",m1_x\n" + ROW + ",0\n" + ROW2 + ",0\n", "m1_x"),
    ("t,a,b\n0,1,2\n1,1,2\n", "no marker columns"),
])
def test_bad_marker_files_raise_input_error_naming_file_and_column(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        read_markers(path)
    assert path in str(exc.value) and needle in str(exc.value)


def test_missing_file_and_off_module_arc_length(tmp_path):
    with pytest.raises(InputError, match="no such marker file"):
        read_markers(str(tmp_path / "nope.csv"))
    path = _write(tmp_path, "# arc_lengths = 0.1, 0.5\nt,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n0,1,2,3,1,2,3\n1,1,2,3,1,2,3\n")
    with pytest.raises(InputError, match="beyond the module"):
        ShapeProblem(SPEC, read_markers(path))
    with pytest.raises(SpecError):                    # not a flagellum module in the static test
        ShapeProblem(os.path.join(ROOT, "models", "deflection_strip.toml"), read_markers(EXAMPLE))


# ---------------------------------------------------------------------------------------------
# recovery
def test_recovers_known_coefficients_from_noisy_markers():
    """Markers made with (C_D, C_L, azimuth) = (0.7, -0.3, 0.1 rad) at half the fit's step, 3 mm
    noise; the fit from 001's rigid (1.1, -0.1) recovers them within 3 standard errors and
    (cd 0.05, cl 0.02, 0.02 rad), and the Table III-style mean error is the noise's own: the mean
    of a 3-D Gaussian's norm, 2 sqrt(2 / pi) sigma."""
    true = {"cd": 0.7, "cl": -0.3, "azimuth": 0.1}
    sigma = 0.003
    t = np.arange(1.2, 2.4, 0.05)
    md = synthesize(SPEC, true["cd"], true["cl"], t, fraction=1.0, links=2, azimuth=true["azimuth"],
                    noise=sigma, seed=0)
    res = fit_drag_lift(md, SPEC, fraction=1.0, links=2, starts=1)
    assert res.success
    for name, tol in (("cd", 0.05), ("cl", 0.02), ("azimuth", 0.02)):
        err = res.values[name] - true[name]
        assert abs(err) < tol and abs(err) < 3 * res.stderr[name], (name, res.values[name], res.stderr[name])
        lo, hi = res.ci95[name]
        assert lo < res.values[name] < hi
    assert res.rmse == pytest.approx(sigma, rel=0.1)
    e = res.extra["errors_at_fit"]
    expected = 100 * 2 * math.sqrt(2 / math.pi) * sigma / 0.35
    assert e["mean_error_pct"] == pytest.approx(expected, rel=0.1)
    assert res.extra["errors_at_rigid_start"]["mean_error_pct"] > 1.5 * e["mean_error_pct"]


@pytest.mark.slow
def test_multistart_recovers_far_coefficients_in_the_other_direction():
    """Steady-regime markers (one turn after three) of a module turning in the negative direction
    with coefficients far from every default start (C_D = 1.8, C_L = -0.6 for the positive
    direction), fitted with a 3-start multistart."""
    true = {"cd": 1.8, "cl": -0.6, "azimuth": -0.3}
    period = 2 * math.pi / (0.75 * fl.OMEGA_MAX)
    t = 3 * period + np.arange(0.0, period, 0.06)
    md = synthesize(SPEC, true["cd"], true["cl"], t, fraction=0.75, direction=-1, links=3,
                    azimuth=true["azimuth"], noise=0.003, seed=4)
    res = fit_drag_lift(md, SPEC, fraction=0.75, direction=-1, links=3, starts=3)
    for name, tol in (("cd", 0.1), ("cl", 0.04), ("azimuth", 0.03)):
        err = res.values[name] - true[name]
        assert abs(err) < tol and abs(err) < 3 * res.stderr[name], (name, res.values[name], res.stderr[name])


# ---------------------------------------------------------------------------------------------
# CLI
def test_cli_writes_the_record_and_plot(tmp_path, capsys):
    t = np.arange(0.8, 1.6, 0.08)
    md = synthesize(SPEC, 0.8, -0.25, t, fraction=1.0, links=2, noise=0.002, seed=1)
    data = tmp_path / "m.csv"
    write_markers(data, md)
    out, png = tmp_path / "fit.json", tmp_path / "fit.png"
    rc = main(["fit", "drag-lift", SPEC, str(data), "--out", str(out), "--plot", str(png), "--fraction", "1.0",
               "--links", "2", "--starts", "1", "--fix-azimuth"])
    assert rc == 0 and out.exists() and png.exists()
    rec = load_record(out)
    assert rec.kind == "drag-lift" and set(rec.parameters) == {"cd", "cl"}
    assert rec.parameters["cd"].ci95 is not None
    assert abs(rec.value("cd") - 0.8) < 0.1 and abs(rec.value("cl") + 0.25) < 0.05
    assert rec.provenance["data_sha256"] and "drag-lift" in rec.provenance["command"]
    assert rec.extra["errors_at_fit"]["mean_error_pct"] > 0
    assert "Table III-style errors" in capsys.readouterr().out


@pytest.mark.parametrize("extra, needle", [
    (["--starts", "0"], "--starts"), (["--fraction", "-1"], "--fraction"), (["--links", "0"], "--links"),
])
def test_cli_rejects_bad_options(tmp_path, capsys, extra, needle):
    out = tmp_path / "fit.json"
    assert main(["fit", "drag-lift", SPEC, EXAMPLE, "--out", str(out)] + extra) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_input_is_input_error_without_output(tmp_path, capsys):
    bad = _write(tmp_path, HEAD6 + "\n" + ROW + "\n" + ROW2.replace("0.01", "nan", 1) + "\n")
    out = tmp_path / "fit.json"
    for argv in ([SPEC, bad, "--out", str(out)],
                 [SPEC, str(tmp_path / "missing.csv"), "--out", str(out)],
                 [SPEC, EXAMPLE, "--out", str(tmp_path / "no" / "dir.json")],
                 [EXAMPLE, "--out", str(out)]):                    # no spec
        assert main(["fit", "drag-lift"] + argv) == 2
        err = capsys.readouterr().err
        assert "error" in err and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == ["bad.csv"]          # no output, no temporary left


def test_main_exit_code_2_on_bad_markers(tmp_path, capsys):
    """The old spelling (markers first, --spec) still parses, with a deprecation line."""
    bad = _write(tmp_path, HEAD6 + "\n" + ROW + "\n")
    out = tmp_path / "fit.json"
    assert main(["fit", "drag-lift", bad, "--spec", SPEC, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert bad in err and "Traceback" not in err and not out.exists()
    assert "deprecated" in err
