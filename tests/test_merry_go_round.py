"""The merry-go-round rig of 001 Sec. V-A (prb_swim.systems.flagellum.merry_go_round).

Independent references: the towed rig's closed-form terminal speed (a known torque against the
canister's quadratic drag and the arm's linear damping), the independence of the steady speed from
the arm's starting speed, the sign of the thrust (the soft modules push, the rigid one pulls: 001
Table IV's experiment, never imposed in the code), serial against pooled runs, and rig parameters
and filament coefficients recovered from noisy synthetic speeds made with known values.
"""
from __future__ import annotations

import filecmp
import math
import os

import numpy as np
import pytest

from prb_swim.systems.flagellum import module as flagellum
from prb_swim.systems.flagellum import merry_go_round as mg
from prb_swim.cli.common import spec_of, write_output
from prb_swim.cli.main import main, parser
from prb_swim.core.errors import InputError
from prb_swim.core.tables import read_table
from prb_swim.core.records import load_record, save_record
from prb_swim.engine.spec import load_spec
from prb_swim.systems.flagellum import calibration as cal

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "flagellum_merry_go_round.toml")
MODULE = os.path.join(ROOT, "models", "flagellum_dragon_skin_30.toml")
TABLE_IV = os.path.join(ROOT, "prb_swim", "data", "flagellum_merry_go_round_speeds.csv")


# ---------------------------------------------------------------------------------------- the spec
def test_package_copy_is_identical():
    assert filecmp.cmp(SPEC, mg.PACKAGE_SPEC, shallow=False)


def test_rig_carries_the_static_module_on_a_tangent_arm():
    rig, mod = load_spec(SPEC), load_spec(MODULE)
    for key in ("rod", "motor", "environment"):
        assert rig.raw[key] == mod.raw[key], key
    assert rig.head == mod.head
    assert rig.mount.type == "arm" and rig.mount.radius > 0
    rm = flagellum.prepare(rig, flagellum.module_overrides(rig, links=2))
    assert mg.soft_sign(rm) == 1.0                   # the soft thrust (towards the motor) turns +z
    ax = flagellum.module_axis(rm)
    assert abs(ax[2]) < 1e-12                        # horizontal
    bad = load_spec(SPEC, ["mount.euler_deg=[0.0, 0.0, 0.0]"])   # module radial: no thrust torque
    with pytest.raises(InputError, match="tangent"):
        mg.soft_sign(flagellum.prepare(bad, flagellum.module_overrides(bad, links=2)))


# ------------------------------------------------------------------------------------- the physics
def _towed(cd, damping, torque, **kw):
    """Motor held still, no drag on the rod, no rotational drag on the canister, no shaft or disk
    drag: a torque on the arm against the canister's axial drag 0.5 rho cd A v^2 (at R_a) and the
    arm's damping c w."""
    ov = ["motor.speed=0.0", "head.cr=0.0", f"head.cd.0={cd!r}", f"mount.damping={damping!r}",
          "head.disk.cd=0.0", "head.shaft.cd=0.0", "head.shaft.ct=0.0"]
    return mg.arm_speed(SPEC, "Dragon Skin 30", 1.0, links=2, coefficients_from=(0.0, 0.0), overrides=ov,
                        arm_torque=torque, **kw)


@pytest.mark.parametrize("mode", mg.CANISTER_DRAG_MODES)
@pytest.mark.parametrize("cd,damping,torque", [(0.9, 0.0, 0.005), (0.0, 0.1, 0.005), (0.9, 0.05, -0.005)])
def test_towed_rig_reaches_the_closed_form_terminal_speed(cd, damping, torque, mode):
    s = load_spec(SPEC)
    R, rho = s.mount.radius, s.fluid.density
    area = math.pi * (s.head.diameter / 2) ** 2
    a, b = R * 0.5 * rho * cd * area, damping / R              # |torque| = a v^2 + b v
    v = (-b + math.sqrt(b * b + 4 * a * abs(torque))) / (2 * a) if a > 0 else abs(torque) / b
    v = math.copysign(v, torque)
    # Started at the answer, the arm stays there only if it is the equilibrium: any imbalance would
    # accelerate it (the rig's time constant, ~2 s, is shorter than the run).
    r = _towed(cd, damping, torque, initial_speed=v, duration=4.0, settle=1.0, canister_drag=mode)
    assert r.speed == pytest.approx(v, rel=3e-3)
    assert r.steady and r.warning == ""
    assert r.arm_speed == pytest.approx(r.speed / R, rel=1e-12)


def _mean_abs_square(w0, a):
    """Closed form of the period mean of |w0 + a cos t| (w0 + a cos t) (a > 0): the quadratic law's
    rectified mean under a sinusoidal swing (w0^2 + a^2 / 2 when the speed never reverses)."""
    if a <= abs(w0):
        return math.copysign(w0 * w0 + a * a / 2, w0)

    def prim(t):          # an antiderivative of (w0 + a cos t)^2
        return w0 * w0 * t + 2 * w0 * a * math.sin(t) + a * a * (t / 2 + math.sin(2 * t) / 4)

    t0 = math.acos(-w0 / a)                     # where the speed changes sign in (0, pi)
    return ((prim(t0) - prim(0.0)) - (prim(math.pi) - prim(t0))) / math.pi


@pytest.mark.parametrize("w0,a", [(0.06, 0.08), (-0.05, 0.02), (0.0, 0.1)])
def test_turn_mean_drag_follows_the_mean_rate_not_the_swing(w0, a):
    """TurnMeanDrag against closed forms: under an arm rate w0 + a cos(2 pi t / T) sampled n times a
    turn, the boxcar over the last turn gives exactly -k |w0| w0 once a turn has passed (the swing
    averages out), while the instantaneous quadratic law's turn mean is the rectified closed form,
    larger than |w0| w0 whenever the rate reverses (the extra drag the swing would add)."""
    k, n = 0.37, 400
    drag = mg.TurnMeanDrag(k, n, initial=0.0)
    ph = 2 * math.pi * np.arange(3 * n) / n
    w = w0 + a * np.cos(ph)
    tau = np.array([drag(float(x)) for x in w])
    assert tau[n - 1:] == pytest.approx(-k * abs(w0) * w0, abs=1e-12)
    inst = -k * np.mean(np.abs(w[:n]) * w[:n])
    assert inst == pytest.approx(-k * _mean_abs_square(w0, a), rel=1e-6, abs=1e-12)
    if a > abs(w0) and w0 != 0:
        assert abs(inst) > abs(k * w0 * w0) * 1.2
    assert mg.canister_drag_constant(load_spec(SPEC)) == pytest.approx(
        0.5 ** 3 * 0.5 * 1000.0 * 2.5 * math.pi * 0.035 ** 2, rel=1e-9)
    with pytest.raises(InputError):
        mg.arm_speed(SPEC, "Dragon Skin 30", 1.0, links=2, duration=2.0, canister_drag="wake")


def test_a_run_still_spinning_up_is_flagged():
    r = _towed(0.9, 0.0, 0.005, initial_speed=0.0, duration=3.0, settle=0.5)
    assert not r.steady
    assert "not steady" in r.warning


def test_steady_speed_does_not_depend_on_the_starting_speed():
    runs = [mg.arm_speed(SPEC, "Smooth-Sil 940", 1.0, links=3, duration=9.0, initial_speed=g) for g in (0.0, 0.3)]
    assert all(r.steady for r in runs)
    assert runs[0].speed > 0.02
    assert runs[1].speed == pytest.approx(runs[0].speed, rel=5e-3)


def test_soft_module_pushes_rigid_pulls_and_the_pool_keeps_order():
    """001 Table IV: the soft modules run canister first, the rigid ABS one the other way; the sign
    comes out of the simulated thrust. Pooled runs equal serial ones, in the order asked."""
    cases = [dict(spec=SPEC, material=m, fraction=1.0, links=2, duration=7.0) for m in ("ABS", "Mold Star 30")]
    pooled = mg.run_cases(cases, workers=2)
    serial = mg.run_cases(cases, workers=1)
    assert [r.material for r in pooled] == ["ABS", "Mold Star 30"]
    assert [r.speed for r in pooled] == [r.speed for r in serial]
    assert pooled[0].speed < 0 < pooled[1].speed
    assert (pooled[0].links, pooled[1].links) == (mg.RIGID_LINKS, 2)     # links: the soft module's


def test_table_iv_cases_follow_the_paper_and_run_abs_rigid_links():
    cases = mg.table_iv_cases(SPEC)
    assert [(c["material"], c["fraction"]) for c in cases] == [(m, f) for m, f, _, _ in flagellum.table_iv()]
    assert f"rod.segments.1.links={mg.RIGID_LINKS}" in mg.case_overrides(SPEC, "ABS", 0.75, links=8)
    assert "rod.segments.1.links=8" in mg.case_overrides(SPEC, "Mold Star 30", 0.75, links=8)
    assert not any("links" in o for o in mg.case_overrides(SPEC, "Dragon Skin 30", 0.75))


# ------------------------------------------------------------------------------------ speeds files
def test_reads_table_iv_experiment():
    d = mg.read_speeds(TABLE_IV, column="speed_exp_m_s")
    assert list(zip(d.material, d.fraction, d.speed)) == [(m, f, v) for m, f, v, _ in flagellum.table_iv()]


@pytest.mark.parametrize("body,match", [
    ("material,omega_fraction\nABS,1.0\n", "missing column 'speed_m_s'"),
    ("material,omega_fraction,speed_m_s\nsilk,1.0,0.1\n", "unknown material"),
    ("material,omega_fraction,speed_m_s\nABS,1.0,nan\n", "NaN"),
    ("material,omega_fraction,speed_m_s\nABS,0.5,0.1\n", "outside Table II"),
    ("material,omega_fraction,speed_m_s\nABS,fast,0.1\n", "non-numeric"),
    ("material,omega_fraction,speed_m_s\nABS,1.0\n", "fields"),
    ("# only a comment\n", "empty"),
])
def test_bad_speeds_files_name_the_problem(tmp_path, body, match):
    p = tmp_path / "speeds.csv"
    p.write_text(body)
    with pytest.raises(InputError, match=match) as e:
        mg.read_speeds(p)
    assert str(p) in str(e.value)
    with pytest.raises(InputError, match="no such"):
        mg.read_speeds(tmp_path / "missing.csv")


def test_speeds_round_trip(tmp_path):
    d = mg.SpeedData("x", ("ABS", "Dragon Skin 30"), (0.75, 1.0), (-0.0281, 0.0744))
    p = tmp_path / "s.csv"
    mg.write_speeds(p, d, "synthetic\nsecond line")
    back = mg.read_speeds(p)
    assert (back.material, back.fraction, back.speed) == (d.material, d.fraction, d.speed)


def test_cli_rejects_bad_input_before_simulating(tmp_path, capsys):
    def fails(argv, needle):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err

    fails(["reproduce", "table-iv", SPEC, "--workers", "0"], "workers")
    fails(["reproduce", "table-iv", SPEC, "--out", str(tmp_path / "no" / "t.csv")], "output directory")
    fails(["reproduce", "table-iv", MODULE], "arm mount")
    fails(["reproduce", "table-iv", "--spec", MODULE], "arm mount")       # the old spelling, deprecated
    fails(["reproduce", "table-iv", SPEC, "--sections", "3"], "rod.segments.1.sections")   # 16 links: not in 3
    fails(["reproduce", "table-iv", SPEC, "--sections", "-1"], "--sections")
    fails(["reproduce", "table-iv", SPEC, "--links", "15", "--sections", "3", "--cross-validate"], "--sections")
    fails(["fit", "speeds", SPEC, str(tmp_path / "none.csv"), "--fit", "rig", "--out", str(tmp_path / "r.json")],
          "no such")
    fails(["fit", "speeds", SPEC, TABLE_IV, "--column", "speed_exp_m_s", "--fit", "rig", "--parameters",
           "arm_colour", "--out", str(tmp_path / "r.json")], "unknown rig parameter")
    # the old order (speeds first, --spec), with a deprecation line
    fails(["fit", "speeds", TABLE_IV, "--column", "speed_exp_m_s", "--spec", SPEC, "--fit", "rig", "--parameters",
           "arm_colour", "--out", str(tmp_path / "r.json")], "unknown rig parameter")
    fails(["fit", "speeds", SPEC, TABLE_IV, "--column", "speed_exp_m_s", "--fit", "coefficients", "--method",
           "surface", "--out", str(tmp_path / "r.json")], "only for --fit rig")
    fails(["fit", "speeds", SPEC, TABLE_IV, "--column", "speed_exp_m_s", "--fit", "rig", "--method", "surface",
           "--parameters", "arm_damping", "--out", str(tmp_path / "r.json")], "not a surface unknown")
    assert not os.listdir(tmp_path)


def test_reproduce_cli_parses_spec_first_and_defaults():
    p = parser()
    a = p.parse_args(["reproduce", "table-iv"])
    assert a.workers == 1 and spec_of(a) == mg.default_spec() and a.canister_drag == "turn-mean"
    a = p.parse_args(["reproduce", "table-iv", SPEC, "--workers", "2"])
    assert a.workers == 2 and spec_of(a) == SPEC
    a = p.parse_args(["fit", "speeds", TABLE_IV, "--fit", "rig", "--out", "x.json"])
    assert a.speeds == TABLE_IV and spec_of(a) == mg.default_spec() and a.workers == 1
    a = p.parse_args(["fit", "speeds", SPEC, TABLE_IV, "--fit", "rig", "--out", "x.json"])
    assert a.speeds == TABLE_IV and spec_of(a) == SPEC


def test_table_iv_columns_and_csv(tmp_path):
    """The table's CSV (--out) from made-up results: one row per case, in Table IV's order."""
    paper = flagellum.table_iv()
    rows = []
    for m, f, exp, model in paper:
        r = mg.ArmResult(material=m, fraction=f, direction=1, links=2, cd=1.0, cl=-0.1, speed=exp * 1.1,
                         stderr=1e-4, arm_speed=0.1, radius=0.5, window=(1.0, 2.0), turns=3,
                         half_speeds=(exp, exp), steady=True, warning="", initial_speed=0.0, timestep=1e-4,
                         wall_time=0.0)
        rows.append(mg.TableIVRow(material=m, fraction=f, speed=r.speed, paper_exp=exp, paper_model=model,
                                  error=r.speed - exp, error_pct=10.0, steady=True, warning="", result=r))
    res = mg.TableIV(rows=rows, mean_abs_error=0.0, mean_abs_error_pct=10.0, paper_model_mean_abs_error=0.0,
                     signs_match=True, workers=1, wall_time=0.0, setting={})
    cols = mg.table_iv_columns(res)
    out = tmp_path / "t.csv"
    write_output(str(out), cols)
    back = read_table(out)
    assert len(back) == 16 and back.text("material") == [m for m, *_ in paper]
    np.testing.assert_allclose(back["speed_m_s"], [1.1 * e for _, _, e, _ in paper], rtol=1e-9)
    assert list(back["steady"]) == [1.0] * 16


# -------------------------------------------------------------------------------------- recoveries
#: the recoveries run on a light arm (the rig's former 0.04 kg m^2): it spins up from rest within the
#: short runs; the inertia is the same in the synthetic truth and in the fit
LIGHT = ["mount.inertia=0.04"]


def _synthetic(cases, truth_overrides, noise, seed, links, duration, coefficients=None):
    """Speeds the model makes with known parameters (long runs from rest), times (1 + noise N(0,1))."""
    coefficients = coefficients or {}
    runs = mg.run_cases([dict(spec=SPEC, material=m, fraction=f, links=links, duration=duration,
                              overrides=tuple(LIGHT + list(truth_overrides)),
                              coefficients_from=coefficients.get(m, "table-ii"))
                         for m, f in cases], workers=2)
    assert all(r.steady for r in runs)
    v = np.array([r.speed for r in runs]) * (1 + noise * np.random.default_rng(seed).standard_normal(len(runs)))
    return mg.SpeedData("<synthetic>", tuple(m for m, _ in cases), tuple(f for _, f in cases), tuple(v))


def test_rig_recovery_canister_drag(tmp_path):
    truth = 2.0
    cases = [("Dragon Skin 30", 0.85), ("Dragon Skin 30", 1.0), ("Smooth-Sil 940", 1.0)]
    data = _synthetic(cases, [f"head.cd.0={truth}"], 0.01, 3, links=2, duration=9.0)
    # 5 s runs, 2 s left out: the rod starts in its rest shape, and the turn-mean canister drag lags
    # the spin-up by up to a turn, so a 4 s run with 1 s left out is still 3-4 % fast (measured)
    res = mg.fit_speeds(data, SPEC, fit="rig", parameters=["canister_cd"], links=2, duration=5.0, settle=2.0,
                        starts=1, overrides=LIGHT)
    f = res.fits["rig"]
    lo, hi = f.ci95["canister_cd"]
    assert lo < truth < hi
    assert f.values["canister_cd"] == pytest.approx(truth, rel=0.08)
    assert hi - lo < 0.6 * truth
    rec = mg.fit_record(res, argv=["prb-swim", "fit", "speeds"])
    save_record(rec, tmp_path / "rec.json")
    back = load_record(tmp_path / "rec.json")
    assert back == rec and back.kind == mg.KIND_RIG
    assert back.extra["spec_keys"]["canister_cd"] == "head.cd.0"
    assert len(back.extra["cases"]) == 3


def test_coefficient_groups():
    sub = mg.SpeedData("x", ("Mold Star 30", "Mold Star 30"), (0.75, 0.95), (0.04, 0.07))
    lift = mg._group_coefficients("lift", sub, {"cl": -0.2}, {"Mold Star 30": 1.1})
    assert lift == {("Mold Star 30", 0.75): (1.1, -0.2), ("Mold Star 30", 0.95): (1.1, -0.2)}
    pair = mg._group_coefficients("per-material", sub, {"cd": 0.7, "cl": -0.2})
    assert set(pair.values()) == {(0.7, -0.2)}


@pytest.mark.slow
def test_rig_recovery_canister_drag_and_arm_damping():
    truth = {"canister_cd": 2.0, "arm_damping": 0.05}
    cases = [(m, f) for m in ("Dragon Skin 30", "Smooth-Sil 940") for f in (0.75, 0.85, 1.0)]
    data = _synthetic(cases, mg.rig_overrides(truth), 0.01, 5, links=2, duration=12.0)
    res = mg.fit_speeds(data, SPEC, fit="rig", links=2, duration=8.0, starts=1, overrides=LIGHT)
    f = res.fits["rig"]
    for k, v in truth.items():
        lo, hi = f.ci95[k]
        assert lo < v < hi, (k, f.values[k], (lo, hi))
    assert f.values["canister_cd"] == pytest.approx(2.0, rel=0.25)


@pytest.mark.slow
def test_lift_recovery_one_material():
    """The speeds' own combination: C_L per material with C_D at Table II's mean (a free (C_D, C_L)
    pair is degenerate along a valley, README)."""
    truth = -0.35
    cases = [("Mold Star 30", f) for f in flagellum.FRACTIONS]
    cd = float(np.mean([flagellum.coefficients("Mold Star 30", f)[0] for f in flagellum.FRACTIONS]))
    co = {("Mold Star 30", f): (cd, truth) for f in flagellum.FRACTIONS}
    runs = mg.run_cases([dict(spec=SPEC, material=m, fraction=f, links=2, duration=12.0, overrides=tuple(LIGHT),
                              coefficients_from=co[(m, f)]) for m, f in cases], workers=2)
    assert all(r.steady for r in runs)
    # 3 % noise, about the rounding of Table IV's speeds (two significant figures)
    v = np.array([r.speed for r in runs]) * (1 + 0.03 * np.random.default_rng(7).standard_normal(len(runs)))
    data = mg.SpeedData("<synthetic>", tuple(m for m, _ in cases), tuple(f for _, f in cases), tuple(v))
    res = mg.fit_speeds(data, SPEC, fit="coefficients", coefficients="lift", links=2, duration=9.0, starts=1,
                        overrides=LIGHT)
    f = res.fits["Mold Star 30"]
    lo, hi = f.ci95["cl"]
    assert lo < truth < hi, (f.values["cl"], (lo, hi))
    assert f.values["cl"] == pytest.approx(truth, abs=0.05)
    rec = mg.fit_record(res, argv=["x"])
    assert set(rec.parameters) == {"cl_mold_star_30"} and rec.extra["coefficients_mode"] == "lift"


# ------------------------------------------------------------------------ Table IV at low resolution
#: tolerance of the fast Table IV check: the shipped rig's prediction misses these two cases by
#: +20.3 % (Dragon Skin 30) and -12.5 % (ABS) at 4 links, 6 s (measured with the turn-mean canister
#: drag; 16 links are ~+7 % faster on the soft module), so 30 % catches a broken chain (a sign, a
#: factor of two in the canister block or the thrust) without tracking the reproduction's own error
TABLE_IV_TOLERANCE = 0.30


@pytest.mark.parametrize("material,measured", [("Dragon Skin 30", 0.074), ("ABS", -0.036)])
def test_table_iv_case_at_low_link_count(material, measured):
    """One soft and the rigid case of 001 Table IV (omega_max) with the shipped rig, 4 links, 6 s,
    the arm starting at the measured speed: the sign of the experiment, within the tolerance."""
    r = mg.arm_speed(SPEC, material=material, fraction=1.0, links=4, duration=6.0, initial_speed=measured)
    assert np.sign(r.speed) == np.sign(measured)
    assert abs(r.speed / measured - 1.0) < TABLE_IV_TOLERANCE, r.speed


# --------------------------------------------------------------------- the response-surface calibration
def _synthetic_design(truth, noise=0.01, seed=4):
    """A design whose runs follow a known rig law instead of the simulation: each case's arm speed u
    solves  a0 (1 + k ln I) - a1 u = R_a 0.5 rho C A_fr u^2 + tau_f + tau_load  (thrust falling with
    speed, the canister's drag, the bearing's friction, the load), with per-case a0, a1, k; the
    'measured' speeds are that law at ``truth`` with relative noise."""

    s = mg.load_rig_spec(SPEC)
    R, rho, A, c0 = s.mount.radius, s.fluid.density, s.head.frontal_areas[0], s.head.cd[0]
    rng = np.random.default_rng(seed)
    mats = ["Dragon Skin 30", "Mold Star 30", "Smooth-Sil 940", "ABS"]
    cases = [(m, f) for m in mats for f in (0.75, 0.85, 0.95, 1.0)]
    a0 = rng.uniform(0.01, 0.02, len(cases))               # N m
    a1 = rng.uniform(0.02, 0.06, len(cases))               # N m s/m
    k = np.array([0.02 if m != "ABS" else 0.35 for m, _ in cases])
    sign = np.array([1.0 if m != "ABS" else -1.0 for m, _ in cases])

    def law(i, C, inertia, tau):
        q = R * 0.5 * rho * C * A
        rhs = a0[i] * (1 + k[i] * math.log(inertia)) - tau       # q u^2 + a1 u - rhs = 0
        return (-a1[i] + math.sqrt(a1[i] ** 2 + 4 * q * max(rhs, 0.0))) / (2 * q)

    meas = np.array([sign[i] * law(i, truth["canister_cd"], truth["arm_inertia"], truth["arm_friction"])
                     for i in range(len(cases))])
    meas = meas * (1 + noise * rng.standard_normal(len(cases)))
    data = mg.SpeedData(path="synthetic", material=tuple(m for m, _ in cases),
                        fraction=tuple(f for _, f in cases), speed=tuple(meas))
    torques = np.array([[f * R * 0.5 * rho * c0 * A * v * v for f in cal.DESIGN_LOADS] for v in meas])
    speeds = np.array([[[sign[c] * law(c, c0, inertia, torques[c, j]) for j in range(len(cal.DESIGN_LOADS))]
                        for inertia in cal.DESIGN_INERTIAS] for c in range(len(cases))])
    return cal.Design(data=data, spec=s, inertias=cal.DESIGN_INERTIAS, loads=cal.DESIGN_LOADS, torques=torques,
                      speeds=speeds, c0=c0, radius=R, area=A, rho=rho, run={}, simulations=0, wall_time=0.0)


def test_surface_calibration_recovers_a_known_rig_from_noisy_speeds():

    truth = {"canister_cd": 3.2, "arm_inertia": 0.4, "arm_friction": 2e-4}
    d = _synthetic_design(truth)
    c = cal.calibrate(d, starts=2)                 # starts at the spec's C = 2.5, I = 0.22, no friction
    for name in ("canister_cd", "arm_inertia"):
        lo, hi = c.fit.ci95[name]
        assert lo <= truth[name] <= hi, (name, c.fit.values[name], (lo, hi))
        assert c.fit.values[name] == pytest.approx(truth[name], rel=0.15)
    assert c.surrogate_pct() < 2.0                 # ~ the 1 % noise


@pytest.mark.slow
def test_surface_cross_validation_on_a_known_rig():
    """With ABS among the training materials (the one the arm's inertia moves) the held-out ones
    come within a few %; without it the inertia is not determined."""

    d = _synthetic_design({"canister_cd": 3.2, "arm_inertia": 0.4, "arm_friction": 2e-4})
    cv = cal.cross_validate(d, starts=2)
    assert len(cv.splits) == 6
    for sp in cv.splits:
        if "ABS" in sp["train"]:
            assert sp["surrogate_pct"] < 5.0, sp


def test_surface_is_exact_at_the_design_points():

    d = _synthetic_design({"canister_cd": 2.5, "arm_inertia": 0.3, "arm_friction": 0.0}, noise=0.0)
    for i, inertia in enumerate(cal.DESIGN_INERTIAS):
        u = cal.surrogate_speeds(d, {"canister_cd": d.c0, "arm_inertia": inertia, "arm_friction": 0.0})
        np.testing.assert_allclose(u, d.speeds[:, i, 0], rtol=1e-9)
