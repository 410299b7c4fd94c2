"""The deflection fit (003 Sec. 2.2): joint stiffness and damping of a clamped strip from its
released tip trace.

Checks against independent references: the chain's closed-form linear statics (release shape), the
eigen-analysis against time stepping (modal figures), known parameters recovered from noisy
synthetic traces (made at half the fit's timestep), an analytic damped cosine no simulation made,
frame invariance (rotation, mirror, shift of the tracker frame), and the CLI's bad-input contract.
"""
from __future__ import annotations

import copy
import math
import os
import re

import mujoco
import numpy as np
import pytest

from prb_swim.cli import main as cli
from prb_swim.engine.build import build
from prb_swim.fitting.deflection import SAFETY, StripModel, fit_deflection, synthesize
from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.records import FitRecord, Param, load_record, provenance, save_record
from prb_swim.engine.stability import stable_timestep
from prb_swim.fitting.traces import Trace, deflection_signal, read_trace, write_trace
from prb_swim.media.fit_report import SECTIONS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "deflection_strip.toml")
EXAMPLE = os.path.join(ROOT, "models", "data", "deflection_trace.csv")
EXAMPLE_TRUE = {"stiffness": 0.80, "damping": 3.0e-4}        # scripts/make_deflection_trace.py


@pytest.fixture(scope="module")
def strip():
    return StripModel(SPEC)


def _rel(a, b):
    return a / b - 1.0


# ---------------------------------------------------------------------------------------------
# the model the fit uses
def test_timestep_is_the_undamped_stability_limit(strip):
    for k in (0.3, 0.8764, 2.5):
        m = copy.deepcopy(strip.rm.model)
        m.jnt_stiffness[strip.jids] = k
        assert strip.timestep(k) == pytest.approx(stable_timestep(m, SAFETY), rel=1e-9)


def test_release_shape_is_the_chains_tip_load_equilibrium(strip):
    """Small deflection: a transverse tip load P on a chain of springs k gives theta_i = P (L - s_i) / k
    (linear statics, independent of k); the solved shape must match it, and reach the asked deflection."""
    L = strip.spec.length
    s = strip.rm.geometry.s_joint
    th = strip.initial_angles(0.8764, 1e-5)
    expected = (L - s) / (L - s[0]) * th[0]
    assert np.allclose(th, expected, rtol=1e-5, atol=0)
    # large deflection: geometric nonlinearity, still exactly u0 at the tip and independent of k
    u0 = 0.015
    th1 = strip.initial_angles(0.5, u0)
    th2 = strip.initial_angles(2.0, u0)
    assert np.allclose(th1, th2, rtol=1e-9, atol=1e-14)   # gravity is out of the bending plane
    _, tip_r, e_u, _ = strip.rest(0.5)
    d = strip._forward(th1)
    assert (d.site_xpos[strip.site_tip] - tip_r) @ e_u == pytest.approx(u0, rel=1e-10)
    # and it is an equilibrium: spring torques balance the tip load through the Jacobian
    strip._set(0.5, 0.0)
    d = strip._forward(th1)
    gen = (d.qfrc_passive - d.qfrc_bias)[strip.dadr]
    J = strip._tip_jac(d)
    P = np.linalg.lstsq((J.T @ e_u)[:, None], -gen, rcond=None)[0][0]
    assert np.max(np.abs(gen + J.T @ (P * e_u))) < 1e-10 * np.max(np.abs(gen))


def test_release_rings_at_the_modal_frequency_and_decay(strip):
    """Eigen-analysis of (K = kI, C = cI, M) against the time-stepped release: zero-crossing
    frequency within 0.2 % and envelope decay within 2 % (peaks after 40 ms, when the higher modes
    the tip-load shape excites have died out; the peak sampling at dt is exact to ~1e-6)."""
    k, c = 0.7, 2.0e-4
    mode = strip.modal(k, c)
    t, u, _ = strip.release(k, c, 0.01, 0.6)
    sgn = np.signbit(u)
    idx = np.flatnonzero(sgn[1:] != sgn[:-1])
    tc = t[idx] - u[idx] * (t[idx + 1] - t[idx]) / (u[idx + 1] - u[idx])
    f = 1.0 / (2.0 * np.mean(np.diff(tc[2:])))
    assert _rel(f, mode["f_damped"]) == pytest.approx(0.0, abs=2e-3)
    pk = [np.argmax(np.abs(u[a:b])) + a for a, b in zip(idx[:-1], idx[1:])]
    pk = [i for i in pk if t[i] > 0.04]
    slope = np.polyfit(t[pk], np.log(np.abs(u[pk])), 1)[0]
    assert _rel(-slope, mode["decay_rate"]) == pytest.approx(0.0, abs=2e-2)


# ---------------------------------------------------------------------------------------------
# (a) recovery of known parameters
def _check_recovery(res, truth, tol_k, tol_c):
    v = res.values
    ek, ec = _rel(v["stiffness"], truth["stiffness"]), _rel(v["damping"], truth["damping"])
    assert abs(ek) < tol_k, f"stiffness off by {ek:+.3%}"
    assert abs(ec) < tol_c, f"damping off by {ec:+.3%}"
    for name in ("stiffness", "damping"):
        lo, hi = res.ci95[name]
        assert lo <= truth[name] <= hi, f"{name}: truth {truth[name]} outside the 95 % CI [{lo}, {hi}]"
    return ek, ec


def test_recovers_k_and_c_at_the_default_truncation():
    """k = 1.2 N m/rad, c = 1.5e-4 N m s/rad (not the spec's 0.8764 / 4.511e-4), 12 mm release 0.5 ms
    after the first frame, 1 % noise, 360 fps, a turned and shifted tracker frame; the fit starts at
    1.4 k and 0.6 c (and the spec's values). Truncated at 0.8 the window holds ~3.7 periods and only a
    20 % decay, so c is the weak parameter: over 24 noise draws of this setup the errors had sd
    0.06 % (k) and 3.0 % (c), max 0.13 % and 7.0 %; tolerances k 1 %, c 12.5 % (~4 sd), plus the
    truth inside the 95 % CIs (24/24 and 24/24 draws). This draw: k -0.04 %, c +4.5 %."""
    truth = {"stiffness": 1.2, "damping": 1.5e-4}
    tr = synthesize(SPEC, truth["stiffness"], truth["damping"], 0.012, duration=1.2, noise=0.01, seed=11,
                    angle_deg=35.0, offset=(0.2, -0.1), release_time=5e-4)
    res = fit_deflection(tr, SPEC, starts=2, x0={"stiffness": 1.4 * truth["stiffness"],
                                                 "damping": 0.6 * truth["damping"]})
    _check_recovery(res, truth, 0.01, 0.125)
    assert res.values["release_time"] == pytest.approx(5e-4, abs=1e-4)
    assert res.extra["simulations"] < 150


def test_recovers_k_and_c_with_3_percent_noise_at_half_amplitude():
    """3 % noise, truncated where the amplitude is down to 0.5 (a longer window): over 24 draws of this
    setup sd 0.12 % (k) and 2.3 % (c), max 0.20 % and 5.3 %; tolerances k 1 %, c 7.5 % (~3 sd), truth
    inside the CIs (24/24, 23/24 draws). Start: 0.6 k and 2 c. This draw: k +0.18 %, c +0.3 %."""
    truth = {"stiffness": 0.6, "damping": 2.5e-4}
    tr = synthesize(SPEC, truth["stiffness"], truth["damping"], 0.015, duration=1.0, noise=0.03, seed=12,
                    angle_deg=-60.0, offset=(1.0, 0.5))
    res = fit_deflection(tr, SPEC, truncate=0.5, starts=1, x0={"stiffness": 0.6 * truth["stiffness"],
                                                               "damping": 2.0 * truth["damping"]})
    _check_recovery(res, truth, 0.01, 0.075)


def test_fit_does_not_depend_on_the_tracker_frame():
    """Rotating, mirroring and shifting the tracker frame changes nothing (same noise draw)."""
    tr = synthesize(SPEC, 0.9, 4e-4, 0.015, duration=1.0, noise=0.01, seed=4)
    ref = fit_deflection(tr, SPEC, starts=1)
    R = np.array([[0.0, -1.0], [1.0, 0.0]])              # 90 deg
    M = np.array([[1.0, 0.0], [0.0, -1.0]])              # mirror
    for A in (R, M @ R):
        moved = Trace("<moved>", tr.t, tr.pos @ A.T + np.array([3.0, -2.0]), tr.columns)
        res = fit_deflection(moved, SPEC, starts=1)
        for name in ("stiffness", "damping", "initial_deflection"):
            assert res.values[name] == pytest.approx(ref.values[name], rel=1e-6)


# ---------------------------------------------------------------------------------------------
# (b) an analytic damped oscillation no simulation made
def _analytic(fd=21.0, zeta=0.034, amp=0.015, rate=360.0, duration=1.5, angle_deg=25.0):
    wd = 2 * math.pi * fd
    wn = wd / math.sqrt(1 - zeta * zeta)
    sigma = zeta * wn
    t = np.arange(int(duration * rate) + 1) / rate
    u = amp * np.exp(-sigma * t) * np.cos(wd * t)
    phi = math.radians(angle_deg)
    pos = np.column_stack([0.4 + 0.17 * math.cos(phi) - u * math.sin(phi),
                           0.1 + 0.17 * math.sin(phi) + u * math.cos(phi)])
    return Trace("<analytic>", t, pos, ["t", "x", "y"]), fd, sigma


def test_fit_reproduces_an_analytic_damped_oscillation():
    """A exp(-zeta w t) cos(w_d t) with the strip's figures (Table 1 gives f_d = 21.1 Hz, zeta = 0.034
    on this model), 15 mm: the fitted model's own first mode must have the analytic damped frequency
    within 1 % and decay rate within 5 %. Truncated at 0.5 (2.5 periods) the errors are +0.008 % and
    -1.3 %. At the default 0.8 the window is one period, and the higher modes that the held-tip
    release shape excites (and the pure cosine lacks) bias the decay by -5.5 % (frequency +0.5 %):
    the frequency is still held to 1 %, the decay to 8 % there."""
    tr, fd, sigma = _analytic()
    res = fit_deflection(tr, SPEC, truncate=0.5, starts=1)
    mode = res.extra["model_first_mode"]
    assert abs(_rel(mode["f_damped"], fd)) < 0.01
    assert abs(_rel(mode["decay_rate"], sigma)) < 0.05
    res8 = fit_deflection(tr, SPEC, starts=1)
    mode8 = res8.extra["model_first_mode"]
    assert abs(_rel(mode8["f_damped"], fd)) < 0.01
    assert abs(_rel(mode8["decay_rate"], sigma)) < 0.08


def test_truncation_cut_follows_the_envelope():
    """The cut is where the amplitude is down to the fraction: ln(1/f) / sigma for an exponential
    envelope (within 1 %). With 3 % noise its spread over 16 draws is below 10 % (sd) and its mean
    within 5 % of the exact cut (measured: sd 5.8 %, mean +2.8 % over 40 draws; the first-peak-below
    rule it replaces spread by a factor of two)."""
    tr, _, sigma = _analytic(zeta=0.01)
    d = deflection_signal(tr)
    for frac in (0.8, 0.5):
        assert d.truncation_time(frac) - tr.t[0] == pytest.approx(math.log(1 / frac) / sigma, rel=0.01)
    assert d.frequency == pytest.approx(21.0, rel=2e-3)
    assert d.decay_rate == pytest.approx(sigma, rel=0.02)
    cuts = []
    for seed in range(16):
        noisy = Trace("<n>", tr.t, tr.pos + np.random.default_rng(seed).normal(0, 0.03 * 0.015, tr.pos.shape),
                      tr.columns)
        cuts.append(deflection_signal(noisy).truncation_time(0.8))
    exact = math.log(1 / 0.8) / sigma
    assert np.std(cuts) / exact < 0.10
    assert abs(np.mean(cuts) / exact - 1) < 0.05
    with pytest.raises(InputError):
        d.truncation_time(1.0)


# ---------------------------------------------------------------------------------------------
# (c) bad input through the CLI: one line, exit 2, no record
def _write(path, header, rows):
    with open(path, "w") as fh:
        fh.write(header + "\n")
        for r in rows:
            fh.write(",".join(f"{x:.9g}" for x in r) + "\n")


def _bad_traces(d):
    tr, _, _ = _analytic()
    t, p = tr.t, tr.pos
    good = np.column_stack([t, p])
    cases = {}
    cases["missing file"] = (os.path.join(d, "nope.csv"), "nope.csv: no such file")
    path = os.path.join(d, "nocol.csv")
    _write(path, "t,x", good[:, :2])
    cases["missing column"] = (path, "missing column(s) y")
    bad = good.copy()
    bad[40, 2] = np.nan
    path = os.path.join(d, "nan.csv")
    _write(path, "t,x,y", bad)
    cases["NaN"] = (path, "NaN or infinite value in column 'y'")
    bad = good.copy()
    bad[30, 0] = bad[29, 0]
    path = os.path.join(d, "time.csv")
    _write(path, "t,x,y", bad)
    cases["non-increasing time"] = (path, "time is not strictly increasing")
    path = os.path.join(d, "short.csv")
    _write(path, "t,x,y", good[:25])                    # 25 frames at 360 fps: 1.5 periods at 21 Hz
    cases["fewer than two periods"] = (path, "fewer than 2 oscillation periods")
    const = good.copy()
    const[:, 1:] = [0.3, 0.2]
    path = os.path.join(d, "const.csv")
    _write(path, "t,x,y", const)
    cases["constant signal"] = (path, "constant signal")
    path = os.path.join(d, "rows.csv")
    _write(path, "t,x,y", good[:5])
    cases["too few rows"] = (path, "too few rows")
    path = os.path.join(d, "good.csv")
    _write(path, "t,x,y", good)
    cases["bad --truncate"] = (path, "--truncate", ["--truncate", "1.5"])
    return cases


def _cli(capsys, *args):
    """``prb-swim ARGS`` in-process (``prb_swim.cli.main.main``): (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_bad_traces_exit_2_with_one_line_and_no_record(tmp_path, capsys):
    cases = _bad_traces(str(tmp_path))
    for name, case in cases.items():
        path, expect, *more = case
        out = tmp_path / f"{name.replace(' ', '_')}.json"
        code, stdout, stderr = _cli(capsys, "fit", "deflection", SPEC, path, "--out", out,
                                    "--plot", str(out) + ".png", *(more[0] if more else []))
        assert code == 2, f"{name}: exit {code}, stderr {stderr!r}"
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0], f"{name}: {stderr!r}"
        assert "Traceback" not in stderr and stdout == ""
        assert not out.exists() and not os.path.exists(str(out) + ".png"), f"{name}: wrote output"
    leftovers = [p.name for p in tmp_path.iterdir() if p.suffix in (".json", ".png") or p.name.startswith(".tmp")]
    assert leftovers == []


def test_old_cli_spellings_still_work_with_a_deprecation_line(tmp_path, capsys):
    """``fit deflection TRACE --spec SPEC`` and ``--threads N``: parsed as before, one deprecation line
    each (the error below is the trace's, so the trace and the spec were told apart)."""
    path = os.path.join(str(tmp_path), "nocol.csv")
    _write(path, "t,x", np.zeros((30, 2)))
    out = tmp_path / "r.json"
    code, stdout, stderr = _cli(capsys, "fit", "deflection", path, "--spec", SPEC, "--out", out, "--threads", "2")
    lines = stderr.strip().splitlines()
    assert code == 2 and stdout == ""
    assert sum("deprecated" in ln for ln in lines) == 2
    assert "--spec" in stderr and "--workers" in stderr
    assert "nocol.csv" in lines[-1] and "missing column(s) y" in lines[-1]
    code, _, stderr = _cli(capsys, "fit", "deflection", path, "--out", out)
    assert code == 2 and "needs SPEC and TRACE" in stderr
    assert not out.exists()


def test_cli_fits_the_shipped_example(tmp_path, capsys):
    """The shipped synthetic trace (k = 0.80, c = 3.0e-4): the CLI prints values with 95 % CIs
    containing the truth, writes a record that round-trips and a PNG."""
    out, png, html = tmp_path / "strip.json", tmp_path / "strip.png", tmp_path / "strip.html"
    code, stdout, stderr = _cli(capsys, "fit", "deflection", SPEC, EXAMPLE, "--out", out, "--plot", png,
                                "--report", html)
    assert code == 0, stderr
    # the report: self-contained, every section, the parameters with units and interval methods
    text = html.read_text()
    assert re.findall(r'<section id="(\w+)"', text) == list(SECTIONS)
    assert "<script" not in text and "https://" not in text
    assert len(re.findall(r'src="data:image/png;base64,', text)) >= 3      # data + fit, residuals, correlations
    for needle in ("N m/rad", "N m s/rad", "wald-hac", "spec_sha256", "merged", "screened"):
        assert needle in text, needle
    assert "95% CI" in stdout and "RMSE" in stdout and "simulations" in stdout
    rec = load_record(out)
    assert rec.kind == "deflection"
    for name, true in EXAMPLE_TRUE.items():
        p = rec.parameters[name]
        assert p.ci95[0] <= true <= p.ci95[1]
        assert p.bounds[0] < p.value < p.bounds[1]
    assert abs(_rel(rec.parameters["stiffness"].value, 0.80)) < 0.01
    assert rec.statistics["nfev"] > 0 and rec.statistics["status"] > 0
    assert rec.provenance["data_sha256"] and rec.provenance["command"].startswith("prb-swim fit deflection")
    assert rec.extra["link_length_m"] == pytest.approx(0.017)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    save_record(rec, tmp_path / "again.json")
    assert load_record(tmp_path / "again.json") == rec


def test_reading_traces_with_comments_z_and_extra_columns(tmp_path):
    path = tmp_path / "t.csv"
    tr, _, _ = _analytic()
    pos3 = np.column_stack([tr.pos, np.full(len(tr.t), 0.05)])
    write_trace(path, tr.t, pos3, comments=["synthetic", "units: s, m"])
    text = path.read_text().replace("t,x,y,z", "T, X ,y,z")
    path.write_text(text)
    got = read_trace(path)
    assert got.dim == 3 and got.columns == ["t", "x", "y", "z"]
    bom = tmp_path / "bom.csv"                                  # a UTF-8 byte-order mark (spreadsheet export)
    bom.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert np.array_equal(read_trace(bom).pos, got.pos)
    assert np.allclose(got.pos[:, :2], tr.pos, atol=1e-9)       # 9 significant digits on disk
    d3 = deflection_signal(got)                                 # a constant z changes nothing
    d2 = deflection_signal(tr)
    assert np.allclose(d3.u, d2.u, atol=1e-8) and d3.period == pytest.approx(d2.period, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# (d) a spec loading k and c from a fit record
def _strip_record(k, c, link_length=0.017):
    return FitRecord(kind="deflection",
                     parameters={"stiffness": Param("stiffness", k, "N m/rad", bounds=(0.1, 10.0), ci95=(k * 0.99, k * 1.01)),
                                 "damping": Param("damping", c, "N m s/rad", bounds=(1e-6, 1e-2))},
                     statistics={"cost": 0.0}, provenance=provenance(argv=["test"]),
                     extra={"link_length_m": link_length})


def _joint_values(rm):
    m = rm.model
    jid = [m.joint(n).id for n in rm.joint_names]
    dof = rm.joint_dof()
    return np.array([np.ravel(m.jnt_stiffness[j])[0] for j in jid]), np.array(m.dof_damping[dof])


def test_spec_loads_stiffness_and_damping_from_a_record(tmp_path):
    k, c = 0.734, 3.21e-4
    (tmp_path / "fits").mkdir()
    save_record(_strip_record(k, c), tmp_path / "fits" / "strip.json")
    text = open(SPEC).read()
    body = text.replace("stiffness = 0.8764", 'fit_record = "fits/strip.json"').replace(
        "joint_damping = 0.0004511           # N m s/rad per joint (003 Table 1)\n", "")
    spec = tmp_path / "strip.toml"
    spec.write_text(body)
    old = os.getcwd()
    os.chdir("/")                      # the record path is relative to the spec file, not the cwd
    try:
        rm = build(str(spec))
    finally:
        os.chdir(old)
    ks, cs = _joint_values(rm)
    assert np.all(ks == k) and np.all(cs == c) and len(ks) == 10
    # the raw spec keeps the reference, so overrides re-resolve it (here with 20 links)
    rm20 = build(rm.spec, ["rod.links=20"])
    ks20, cs20 = _joint_values(rm20)
    assert len(ks20) == 20 and np.all(ks20 == k) and np.all(cs20 == c)
    # inline-table form, per-length transfer keeps k l and c l of the fitted 17 mm links
    body2 = text.replace("stiffness = 0.8764", 'stiffness = { fit_record = "fits/strip.json", transfer = "per_length" }')
    body2 = body2.replace("joint_damping = 0.0004511", 'joint_damping = { fit_record = "fits/strip.json", transfer = "per_length" }')
    (tmp_path / "strip2.toml").write_text(body2)
    rm2 = build(str(tmp_path / "strip2.toml"), ["rod.links=20"])
    ks2, cs2 = _joint_values(rm2)
    assert np.allclose(ks2, k * 0.017 / 0.0085) and np.allclose(cs2, c * 0.017 / 0.0085)
    # and through --set on the shipped spec
    rm3 = build(SPEC, ["rod.stiffness={ fit_record = \"%s\" }" % (tmp_path / "fits" / "strip.json")])
    assert np.all(_joint_values(rm3)[0] == k) and np.all(_joint_values(rm3)[1] == 4.511e-4)


def test_spec_record_errors_name_the_key_and_file(tmp_path):
    save_record(_strip_record(0.7, 3e-4), tmp_path / "r.json")
    gantry = FitRecord(kind="gantry", parameters={"stiffness": Param("stiffness", 1.0, "N s/m")},
                       statistics={}, provenance={})
    save_record(gantry, tmp_path / "g.json")
    rec = str(tmp_path / "r.json")
    cases = [
        (["rod.fit_record=\"%s\"" % rec], "give fit_record or stiffness"),        # spec already has stiffness
        (["rod.stiffness={ fit_record = \"%s\" }" % (tmp_path / "missing.json")], "no such fit record"),
        (["rod.stiffness={ fit_record = \"%s\" }" % (tmp_path / "g.json")], "needs 'N m/rad'"),
        (["rod.stiffness={ fit_record = \"%s\", parameter = \"k\" }" % rec], "has no parameter 'k'"),
        (["rod.stiffness={ fit_record = \"%s\", transfer = \"magic\" }" % rec], "transfer"),
    ]
    for overrides, text in cases:
        with pytest.raises(SpecError) as exc:
            build(SPEC, overrides)
        assert text in str(exc.value) and "rod." in str(exc.value)


def test_fit_record_of_a_deflection_fit_feeds_a_spec(tmp_path):
    """End to end: fit -> record -> spec -> model with the fitted joint constants."""
    tr = synthesize(SPEC, 0.9, 4e-4, 0.015, duration=1.0, noise=0.0)
    res = fit_deflection(tr, SPEC, starts=1)
    path = tmp_path / "fit.json"
    save_record(res.to_record("deflection", provenance(argv=["test"])), path)
    rm = build(SPEC, [f'rod.stiffness={{ fit_record = "{path}" }}',
                      f'rod.joint_damping={{ fit_record = "{path}" }}'])
    ks, cs = _joint_values(rm)
    assert np.all(ks == res.values["stiffness"]) and np.all(cs == res.values["damping"])
    # noise-free, so only the discretisation differs (synthesis at half the fit's step): 0.01 % / 0.1 %
    assert abs(_rel(res.values["stiffness"], 0.9)) < 1e-4 and abs(_rel(res.values["damping"], 4e-4)) < 1e-3


def test_deflection_fit_refuses_unsuitable_specs():
    with pytest.raises(SpecError, match="clamped"):
        StripModel(SPEC, ["mount.type=\"slider\""])
    with pytest.raises(SpecError, match="planar"):
        StripModel(SPEC, ["rod.bending=\"spatial\""])
    assert mujoco.mj_name2id(StripModel(SPEC).model, mujoco.mjtObj.mjOBJ_SITE, "site_tip") >= 0
