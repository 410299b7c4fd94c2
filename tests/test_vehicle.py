"""The four-flagella vehicle of 001 Sec. VI (prb_swim.systems.flagellum.vehicle): balance, forces, symmetry, steering.

Independent references used here:
- MuJoCo's own gravity (qfrc_bias at rest) and gravity compensation (qfrc_gravcomp) against the
  shell's balance: the vehicle is neutral in every attitude, and a com offset h below the centre of
  buoyancy gives the closed-form righting torque W h sin(tilt);
- a slow per-element reference for the composite model's fluid force: each module's elements taken
  from a module built on its own with flagellum.module_overrides for its direction, the shell's
  written from 001 eq. 24 here, all evaluated with mujoco.mj_jac at the element points;
- symmetry: the mirrored vehicle (modules reflected left-right, directions flipped, phases negated)
  runs the mirror image of the path; turning all motors the same way rolls the vehicle, alternating
  directions cancel the roll;
- the steering turn's sign against the yaw torque of the running motors' reactions, computed from
  the recorded motor torques and the module axes (not from the path).
Filaments of 4 links and 2-3 s runs keep it fast (~1 s wall per simulated 2 s).
"""
from __future__ import annotations

import copy
import json
import math
import os
import tomllib

import mujoco
import numpy as np
import pytest

from prb_swim.systems.flagellum import module as fl
from prb_swim.engine import hydro
from prb_swim.systems.flagellum import vehicle as V
from prb_swim.engine.build import build
from prb_swim.cli.main import main
from prb_swim.core.errors import SimulationDiverged, SpecError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "models", "flagellum_vehicle.toml")
# Few links; and the paper's balance (com exactly at the centre of buoyancy, no righting moment), so
# the checks below see the modules' own torques and the layout's symmetry, not the ballast's.
FAST = ["filament_links=4", "shell.com_offset=[0.0, 0.0, 0.0]"]


def raw_spec() -> dict:
    with open(SPEC, "rb") as fh:
        raw = tomllib.load(fh)
    raw["module"] = os.path.join(ROOT, "models", raw["module"])
    return raw


@pytest.fixture(scope="module")
def vm():
    return V.build_vehicle(SPEC, FAST)


@pytest.fixture(scope="module")
def runs(vm):
    """Straight and steering runs of the default vehicle (3 s: ~2.5 motor turns). The straight run's
    window leaves out its first 1.5 s: while the motors spin up, the hooks (which bend, 001 Sec. II-A)
    yaw the shell by ~3.7 deg a body length over 1-3 s, 0.6 deg over 1.5-3 s (measured)."""
    return {"straight": V.run(vm, "straight", 3.0, settle=1.5), "steer": V.run(vm, "steer", 3.0, settle=1.0)}


# --------------------------------------------------------------------------------------------------
# Spec

@pytest.mark.parametrize("override, key", [
    ("colour=1", "colour"),
    ("shell.colour=1", "shell.colour"),
    ("modules.1.spin=2", "modules.1.spin"),
    ("modules.2.direction=2", "modules.2.direction"),
    ("modules.0.inclination_deg=200.0", "modules.0.inclination_deg"),
    ('shell.mass="heavy"', "shell.mass"),
    ("shell.cd=[0.4, 0.5]", "shell.cd"),
    ('module="no_such_module.toml"', "module"),
    ("steering.hold_kp=-1.0", "steering.hold_kp"),
    ("simulation.dt=0.001", "simulation.dt"),
    ("filament_links=0", "filament_links"),
])
def test_bad_spec_names_the_key(override, key):
    with pytest.raises(SpecError) as exc:
        V.build_vehicle(SPEC, [override])
    assert exc.value.key == key


def test_duplicate_module_names_and_missing_fields():
    raw = raw_spec()
    raw["modules"][1]["name"] = raw["modules"][0]["name"]
    with pytest.raises(SpecError, match="modules"):
        V.load_vehicle(raw)
    raw = raw_spec()
    del raw["modules"][3]["direction"]
    with pytest.raises(SpecError) as exc:
        V.load_vehicle(raw)
    assert exc.value.key == "modules.3.direction"
    raw = raw_spec()
    for m in raw["modules"]:
        m["steer"] = False
    with pytest.raises(SpecError, match="steer"):
        V.run(V.build_vehicle(raw, FAST), "steer", 0.1)


# --------------------------------------------------------------------------------------------------
# Composition, balance

def test_modules_attach_with_their_gravcomp_and_layout(vm):
    rm = vm.module_rm
    m = vm.model
    assert m.nu == 4 and m.njnt == 1 + 4 * len(rm.model.jnt_type)
    for mod in vm.modules:
        for name in rm.body_names:
            b = rm.body_id(name)
            c = mod.body_map[b]
            assert m.body(c).name == mod.prefix + name
            assert m.body_gravcomp[c] == pytest.approx(rm.model.body_gravcomp[b], rel=1e-12)
            assert m.body_mass[c] == pytest.approx(rm.model.body_mass[b], rel=1e-12)
        ax = mod.frame[:, 0]
        # motor axis 45 deg off the rear centre line, normal to the ellipsoid at the mount
        assert math.degrees(math.acos(-ax[0])) == pytest.approx(45.0, abs=1e-9)
        a, b, c = vm.spec.shell.semi_axes
        p = mod.position
        assert (p[0] / a) ** 2 + (p[1] / b) ** 2 + (p[2] / c) ** 2 == pytest.approx(1.0, abs=1e-12)
        normal = p / np.array([a, b, c]) ** 2
        np.testing.assert_allclose(normal / np.linalg.norm(normal), ax, atol=1e-12)
        assert p[0] < 0                      # at the rear
    # quadrotor layout: the four axes sum to a pure rearward vector
    s = sum(mod.frame[:, 0] for mod in vm.modules)
    np.testing.assert_allclose(s[1:], 0.0, atol=1e-12)


def test_hooks_rest_straight_or_splayed_as_phased(vm):
    """phase 0: the hook bends towards the centre line and the filament trails parallel to it;
    phase 180: bent outwards, the filament at 90 deg to it."""
    d = mujoco.MjData(vm.model)
    mujoco.mj_kinematics(vm.model, d)
    for mod in vm.modules:
        last = mod.body_ids[-1]
        fil_dir = d.xmat[last].reshape(3, 3)[:, 0]
        ang = math.degrees(math.acos(np.clip(-fil_dir[0], -1, 1)))
        assert ang == pytest.approx(0.0 if mod.mount.phase_deg == 0 else 90.0, abs=1e-3)  # 45 deg to 5 digits


def _root_gravity_buoyancy(vm, model, d):
    """Generalised weight + buoyancy on the free joint's 6 dofs at rest: MuJoCo's gravity and
    gravcomp, plus the shell's buoyancy couple (the kernel's point loads, no velocity)."""
    bal = vm.balance
    fe = V.fluid_elements(vm, model, [(0.0, 0.0)] * 4, bal, take_gravcomp=False)
    q = V.forces_for(model, fe).generalized(d)
    return (q + d.qfrc_gravcomp - d.qfrc_bias)[:6]


def test_neutral_in_every_attitude_and_righting_with_a_low_com(vm):
    rng = np.random.default_rng(7)
    b = vm.balance
    assert b["vehicle_mass"] == pytest.approx(b["vehicle_displacement"], rel=1e-12)
    np.testing.assert_allclose(b["vehicle_com"], b["vehicle_cob"], atol=1e-12)
    # the modules sit at the rear: the shell's own com is forward of its centre (001 Sec. VI)
    assert b["com"][0] > 0
    W = b["vehicle_mass"] * 9.81
    for _ in range(4):
        d = mujoco.MjData(vm.model)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        mujoco.mj_forward(vm.model, d)
        np.testing.assert_allclose(_root_gravity_buoyancy(vm, vm.model, d), 0.0, atol=1e-9 * W)
    h = 0.01
    low = V.build_vehicle(SPEC, FAST + [f"shell.com_offset=[0.0, 0.0, {-h}]"])
    for tilt in (0.2, 0.5):
        d = mujoco.MjData(low.model)
        d.qpos[3:7] = [math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0]     # roll by `tilt`
        mujoco.mj_forward(low.model, d)
        f = _root_gravity_buoyancy(low, low.model, d)
        np.testing.assert_allclose(f[:3], 0.0, atol=1e-9 * W)
        # free-joint torque (shell frame): the buoyancy's couple turns the shell back upright
        assert f[3] == pytest.approx(-W * h * math.sin(tilt), rel=1e-6)
        assert abs(f[4]) < 1e-9 * W and abs(f[5]) < 1e-9 * W


# --------------------------------------------------------------------------------------------------
# Fluid force against a slow reference

def _reference_qfrc(vm, model, d, coeffs):
    """Slow reference: element forces evaluated with mj_jac at each element point."""
    nv = model.nv
    out = np.zeros(nv)

    def add(body, point_local, quad, lin, rquad, rlin):
        nonlocal out
        R = d.xmat[body].reshape(3, 3)
        p = d.xpos[body] + R @ point_local
        jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
        mujoco.mj_jac(model, d, jp, jr, p, body)
        v, w = R.T @ (jp @ d.qvel), R.T @ (jr @ d.qvel)
        f = -np.linalg.norm(v) * quad @ v - lin * v
        t = -(np.linalg.norm(w) * rquad[:3] + np.linalg.norm(v) * rquad[3:]) * w - rlin * w
        out += jp.T @ (R @ f) + jr.T @ (R @ t)

    for mod, (cd, cl) in zip(vm.modules, coeffs):
        ov = fl.module_overrides(vm.module_spec, fraction=1.0, direction=1, coefficients_from=(cd, cl))
        rm = build(vm.module_spec, ov)
        assert rm.spec.fluid.cl == cl
        fe = hydro.elements(rm)
        for e in range(fe.n):
            body = model.body(mod.prefix + rm.model.body(int(fe.body[e])).name).id
            add(body, fe.pos[e], fe.quad[e], fe.lin[e], fe.rquad[e], fe.rlin[e])
    sh = vm.spec.shell
    a, b, c = sh.semi_axes
    A = (np.array(sh.drag_areas) if sh.drag_areas is not None       # the authors' areas, or eq. 24's
         else np.array([math.pi * b * c, math.pi * a * c, math.pi * a * b]))
    rho, R_b = 1000.0, 0.5 * (b + c)
    sid = vm.shell_id
    rot = 0.5 * rho * np.array(sh.cr) * A * R_b ** 3
    rot6 = np.concatenate([np.zeros(3), rot] if sh.rotational_drag == "linear" else [rot, np.zeros(3)])
    add(sid, np.zeros(3), 0.5 * rho * np.diag(np.array(sh.cd) * A), np.zeros(3), rot6, np.zeros(3))
    # the shell's buoyancy at its centre instead of its com (where gravcomp applies it)
    rv = rho * sh.volume * np.array([0, 0, 9.81])
    for point, sign in ((d.xpos[sid], 1.0), (d.xipos[sid], -1.0)):
        jp = np.zeros((3, nv))
        mujoco.mj_jac(model, d, jp, None, point, sid)
        out += sign * jp.T @ rv
    return out


def test_composite_fluid_force_matches_slow_reference(vm):
    rng = np.random.default_rng(20241213)
    model = vm.model
    for running in ([True] * 4, [True, False, False, True]):
        coeffs = V.module_coefficients(vm, 0.85, running)
        mat_cd, mat_cl = fl.coefficients("Mold Star 30", 0.85)
        for (cd, cl), mod, on in zip(coeffs, vm.modules, running):
            assert cd == mat_cd
            assert cl == (mod.mount.direction * mat_cl if on else 0.0)    # lift follows the direction
        fe = V.fluid_elements(vm, model, coeffs, vm.balance, take_gravcomp=False)
        fe_g = V.fluid_elements(vm, model, coeffs, vm.balance, take_gravcomp=True)
        ff, ff_g = V.forces_for(model, fe), V.forces_for(model, fe_g)
        for _ in range(3):
            d = mujoco.MjData(model)
            d.qpos[0:3] = rng.normal(0, 0.2, 3)
            quat = rng.normal(size=4)
            d.qpos[3:7] = quat / np.linalg.norm(quat)
            d.qpos[7:] = rng.uniform(-0.5, 0.5, model.nq - 7)
            d.qvel[0:3] = rng.normal(0, 0.1, 3)
            d.qvel[3:6] = rng.normal(0, 1.0, 3)
            d.qvel[6:] = rng.normal(0, 3.0, model.nv - 6)
            mujoco.mj_forward(model, d)
            ref = _reference_qfrc(vm, model, d, coeffs)
            q = ff.generalized(d)
            np.testing.assert_allclose(q, ref, rtol=0, atol=1e-9 * np.linalg.norm(ref))
            # the kernel's copy of MuJoCo's gravity compensation
            np.testing.assert_allclose(ff_g.generalized(d) - q, d.qfrc_gravcomp, rtol=0,
                                       atol=1e-9 * np.linalg.norm(d.qfrc_gravcomp))


# --------------------------------------------------------------------------------------------------
# Runs

def test_held_vehicle_stays_put(vm):
    r = V.run(vm, "hold", 2.0)
    drift = np.max(np.linalg.norm(r.pos - r.pos[0], axis=1))
    # the filaments (denser than water) sag a little under their weight and tilt the shell
    assert drift < 1e-3                                # m over 2 s (measured ~0.1 mm)
    assert r.max_tilt < math.radians(3.0)              # measured ~1.2 deg
    assert r.hold_error < math.radians(0.1)            # the position servos hold the hooks


def test_straight_run_goes_forward_without_turning_or_rolling_away(vm, runs):
    r = runs["straight"]
    assert r.turns >= 1
    # the soft modules push: forward along the nose (+x); lateral and vertical drifts are small
    assert r.forward_speed > 0.02
    assert abs(r.lateral_speed) < 0.05 * r.forward_speed        # measured ~1 %
    assert abs(r.vertical_speed) < 0.25 * r.forward_speed       # measured ~10 %
    assert abs(r.turn_rate) * 0.21 < 0.05 * r.forward_speed     # heading change over a body length
    # all four motors the same way: their reactions add up about the centre line and roll the shell
    same = V.build_vehicle(SPEC, FAST + [f"modules.{k}.direction=1" for k in range(4)])
    rs = V.run(same, "straight", 3.0, settle=1.0)
    tx, tx_same = r.mean_reaction_torque[0], rs.mean_reaction_torque[0]
    print(f"straight: roll reaction {tx:+.2e} N m (all one way {tx_same:+.2e}); roll rate "
          f"{r.roll_rate:+.3f} rad/s (all one way {rs.roll_rate:+.3f}); lateral/forward "
          f"{r.lateral_speed / r.forward_speed:+.3f}, vertical/forward {r.vertical_speed / r.forward_speed:+.3f}")
    assert abs(tx) < 0.1 * abs(tx_same)
    assert abs(rs.roll[-1]) > 3 * np.max(np.abs(r.roll))        # rolls away instead of wobbling


def _mirrored(raw):
    """Reflect the vehicle in its x-z plane: azimuth -> 180 - azimuth, directions flipped, phases
    (right-handed about each motor axis) negated."""
    raw = copy.deepcopy(raw)
    for m in raw["modules"]:
        m["azimuth_deg"] = 180.0 - m["azimuth_deg"]
        m["direction"] = -m["direction"]
        m["phase_deg"] = -m.get("phase_deg", 0.0)
    raw.setdefault("steering", {})["held_phase_deg"] = -raw.get("steering", {}).get("held_phase_deg", 0.0)
    return raw


def test_mirrored_vehicle_steers_the_mirror_path(vm, runs):
    r = runs["steer"]
    mv = V.build_vehicle(_mirrored(raw_spec()), FAST)
    rm = V.run(mv, "steer", 3.0, settle=1.0)
    scale = np.max(np.abs(r.pos))
    # the model is exactly mirror-symmetric (measured: equal to ~1e-15)
    np.testing.assert_allclose(rm.pos[:, 0], r.pos[:, 0], atol=1e-9 * scale)
    np.testing.assert_allclose(rm.pos[:, 1], -r.pos[:, 1], atol=1e-9 * scale)
    np.testing.assert_allclose(rm.pos[:, 2], r.pos[:, 2], atol=1e-9 * scale)
    np.testing.assert_allclose(rm.yaw, -r.yaw, atol=1e-9)
    np.testing.assert_allclose(rm.roll, -r.roll, atol=1e-9)
    np.testing.assert_allclose(rm.pitch, r.pitch, atol=1e-9)
    assert rm.turn_rate == pytest.approx(-r.turn_rate, rel=1e-9)


def test_steering_turns_with_the_running_motors_reaction(vm, runs):
    r, s = runs["steer"], runs["straight"]
    assert r.hold_error < math.radians(0.1)
    assert abs(r.turn_rate) > math.radians(3.0)                 # measured ~10 deg/s at 4 links
    assert abs(r.turn_rate) > 10 * abs(s.turn_rate)
    # Yaw torque of the motors' reactions on the shell (world z), from the recorded torques: each
    # running motor pushes the shell with -tau a (a: its axis). The model turns the way it points;
    # whether that is towards the running side depends on the modules' turning senses.
    mask = (r.t >= r.window[0]) & (r.t <= r.window[1])
    yaw_torque = 0.0
    for k, mod in enumerate(vm.modules):
        if r.running[k]:
            yaw_torque += -np.mean(r.motor_torque[mask, k]) * mod.frame[2, 0]
    assert np.sign(r.turn_rate) == np.sign(yaw_torque)
    side = np.sign(sum(mod.position[1] for mod, on in zip(vm.modules, r.running) if on))
    print(f"steer: turn {math.degrees(r.turn_rate):+.2f} deg/s, running side {'left' if side > 0 else 'right'}")


# --------------------------------------------------------------------------------------------------
# Outputs and command line

def test_cli_writes_csv_and_plot_and_rejects_bad_input(tmp_path, capsys):
    out, png = tmp_path / "run.csv", tmp_path / "traj.png"
    sets = sum((["--set", s] for s in FAST), [])
    rc = main(["flagellum", "vehicle", SPEC, "--mode", "steer", "--duration", "0.3", "--settle", "0.1",
               "--out", str(out), "--plot", str(png)] + sets)
    assert rc == 0
    text = capsys.readouterr().out
    assert "mean speed" in text and "turn rate" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "x", "y", "z"] and "upper_left_torque" in header
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the CSV is the run's samples, as VehicleRun.to_csv writes them
    r = V.run(V.build_vehicle(SPEC, FAST), "steer", 0.3, settle=0.1)
    r.to_csv(tmp_path / "direct.csv")
    assert out.read_text() == (tmp_path / "direct.csv").read_text()
    assert main(["flagellum", "vehicle", SPEC, "--duration", "-1"]) == 2
    assert "duration" in capsys.readouterr().err
    assert main(["flagellum", "vehicle", SPEC, "--out", str(tmp_path / "missing" / "x.csv")]) == 2
    assert "output directory" in capsys.readouterr().err
    assert main(["flagellum", "vehicle", SPEC, "--set", "shell.semi_axes=[0.1, 0.1]"]) == 2
    assert "shell.semi_axes" in capsys.readouterr().err


def test_cli_old_spec_option_and_json_summary(tmp_path, capsys):
    """``--spec SPEC`` still works (with a deprecation line); a .json --out is the run's summary."""
    out = tmp_path / "run.json"
    rc = main(["flagellum", "vehicle", "--spec", SPEC, "--mode", "hold", "--duration", "0.2", "--settle", "0.05",
               "--out", str(out), "--quiet"] + sum((["--set", s] for s in FAST), []))
    assert rc == 0
    cap = capsys.readouterr()
    assert "deprecated" in cap.err and cap.out == ""
    summary = json.loads(out.read_text())
    assert summary["mode"] == "hold" and summary["turns"] >= 0


def test_run_states_match_the_run():
    """The full-state sampling for rendering steps the same loop as run(): same shell path."""
    vm = V.build_vehicle(SPEC, FAST)
    r = V.run(vm, "straight", 0.4, sample_rate=50.0, settle=0.1)
    m, t, q = V.run_states(vm, "straight", 0.4, sample_rate=50.0)
    np.testing.assert_array_equal(t, r.t)
    root = m.joint("root").qposadr[0]
    np.testing.assert_array_equal(q[:, root:root + 3], r.pos)
    assert q.shape == (len(t), m.nq)


def test_divergence_raises_with_the_time():
    """A far too long step blows the run up: SimulationDiverged (the stepping module's rule)."""
    vm = V.build_vehicle(SPEC, FAST + ["simulation.timestep=0.05"])
    vm.model.opt.timestep = 0.05
    vm.timestep = 0.05
    with pytest.raises(SimulationDiverged) as exc:
        V.run(vm, "straight", 2.0)
    assert exc.value.time > 0
