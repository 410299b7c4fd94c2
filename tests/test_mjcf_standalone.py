"""Self-contained MJCF (issue 16): every shipped model's MJCF loads in MuJoCo and in dm_control, starts
from its ``home`` key and steps in plain MuJoCo; ``prb_swim.fluid`` gives any loop the fluid forces."""
from __future__ import annotations

import glob
import re
import os

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from prb_swim.cli.main import main
from prb_swim.cli import model as cli_model
from prb_swim.core.errors import InputError
from prb_swim.engine import hydro
from prb_swim.engine.build import build
from prb_swim.engine.fluid import fluid
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import read_toml
from prb_swim.engine.stepping import WARNINGS
from prb_swim.systems import registry
from prb_swim.systems.flagellum.vehicle import build_vehicle
from prb_swim.systems.spine.model import build_with_home
from prb_swim.systems.spine import equilibrium, gait_side

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = sorted(p for p in glob.glob(os.path.join(REPO, "models", "*.toml")) if "sweep" not in read_toml(p))
FLAPPING = os.path.join(REPO, "models", "flapping_strip.toml")
SPINE = os.path.join(REPO, "models", "bistable_spine.toml")
VEHICLE = os.path.join(REPO, "models", "flagellum_vehicle.toml")


def built(path, overrides=()):
    """The model ``prb-swim build`` writes (the spine with its computed rest shape as ``home``)."""
    system = registry.system_of(path)
    if system.name == "spine":
        return build_with_home(path, overrides)
    return system.build(path, overrides)


def warnings(d) -> dict:
    return {w: int(d.warning[getattr(mujoco.mjtWarning, w)].number) for w in WARNINGS
            if d.warning[getattr(mujoco.mjtWarning, w)].number}


def test_every_shipped_model_is_covered():
    names = {os.path.basename(p) for p in MODELS}
    assert {"bistable_spine.toml", "flagellum_vehicle.toml", "microswimmer.toml", "flapping_strip.toml"} <= names
    assert not any("sweep" in n or "study" in n for n in names)


@pytest.mark.parametrize("path", MODELS, ids=os.path.basename)
def test_mjcf_loads_everywhere_and_steps_from_home(path, tmp_path):
    xml = built(path).to_xml()
    assert xml.startswith("<!--") and 'keyframe "home"' in xml.split("-->")[0]
    assert not re.search(r"<frame[ >]", xml)
    out = tmp_path / "model.xml"
    out.write_text(xml)
    root = mjcf.from_path(str(out))                   # dm_control's parser
    assert [k.name for k in root.keyframe.key] == ["home"]
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    for _ in range(500):
        mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert warnings(d) == {}, os.path.basename(path)


def test_rod_home_key_is_the_specs_start():
    rm = build(SPINE)              # the rod builder: the spec's initial_joint_angles, servo command at t = 0
    key = rm.model.key("home")
    np.testing.assert_array_equal(key.qpos[rm.joint_qpos()], rm.spec.simulation.initial_joint_angles)
    assert key.ctrl[0] == rm.spec.motor.target(0.0)
    rm = build(FLAPPING, ["simulation.initial_curvature=2.0"])
    q = rm.model.key("home").qpos[rm.joint_qpos()]
    assert np.all(q > 0) and np.allclose(q, q[0])


def test_spine_home_is_its_rest_shape_at_any_link_count():
    rm = build_with_home(SPINE, ["rod.links=6"])
    eq = equilibrium(rm, gait_side(rm.spec))
    key = rm.model.key("home")
    np.testing.assert_allclose(key.qpos[rm.joint_qpos()], eq.joint_angles, atol=1e-9)
    assert key.qpos[rm.model.joint("motor").qposadr[0]] == pytest.approx(eq.motor_angle, abs=1e-9)
    # at rest there: a plain second of MuJoCo barely moves it
    m = mujoco.MjModel.from_xml_string(rm.to_xml())
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_step(m, d, 2000)
    assert warnings(d) == {} and float(np.abs(d.qvel).max()) < 1e-3


def test_vehicle_mjcf_has_no_frame_and_compiles_to_the_same_model():
    vm = build_vehicle(VEHICLE)
    xml = vm.to_xml()
    assert not re.search(r"<frame[ >]", xml)
    a = mujoco.MjModel.from_xml_string(xml)
    b = mujoco.MjModel.from_xml_string(vm.mjspec.to_xml())     # the spec's own MJCF, identity frames in it
    for name in ("body_pos", "body_quat", "body_ipos", "body_mass", "jnt_axis", "key_qpos", "key_ctrl"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_allclose(a.body_pos, vm.model.body_pos, atol=1e-6)
    key = vm.model.key("home")
    assert np.all(np.abs(key.ctrl) > 0)       # the straight run's motor speeds


def test_plain_loop_inside_fluid_is_simulate():
    rm = build(FLAPPING, ["rod.links=6"])
    duration = 0.05
    traj = simulate(rm, duration)
    dt = rm.model.opt.timestep
    n = int(round(duration / dt))
    before = mujoco.get_mjcb_passive()
    with fluid(rm) as m:
        assert m is not rm.model and not np.any(m.body_gravcomp)   # the runtime model: gravcomp in the kernel
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        for k in range(n):
            d.ctrl[0] = rm.spec.motor.target(k * dt)
            mujoco.mj_step(m, d)
    assert mujoco.get_mjcb_passive() is before
    np.testing.assert_allclose(d.qpos, traj.qpos[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.qvel, traj.qvel[-1], rtol=0, atol=1e-9)
    # without the forces the strip moves otherwise (the MJCF alone is in vacuum)
    m = rm.model
    d2 = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d2, 0)
    for k in range(n):
        d2.ctrl[0] = rm.spec.motor.target(k * dt)
        mujoco.mj_step(m, d2)
    assert np.max(np.abs(d2.qpos - d.qpos)) > 1e-5


def test_fluid_on_a_model_of_ones_own_keeps_its_gravcomp():
    rm = build(FLAPPING, ["rod.links=6"])
    duration = 0.02
    traj = simulate(rm, duration)
    dt = rm.model.opt.timestep
    own = mujoco.MjModel.from_xml_string(rm.to_xml())    # e.g. what dm_control compiles from the MJCF
    with fluid(rm, model=own) as m:
        assert m is own
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        for k in range(int(round(duration / dt))):
            d.ctrl[0] = rm.spec.motor.target(k * dt)
            mujoco.mj_step(m, d)
    # the MJCF's numbers are rounded to 6 digits: close, not equal
    np.testing.assert_allclose(d.qpos, traj.qpos[-1], atol=1e-4)
    with pytest.raises(InputError):
        with fluid(rm, model=build(FLAPPING, ["rod.links=4"]).model):
            pass
    with pytest.raises(InputError):
        with fluid(rm.model):
            pass


def _run(m, d, rm, n):
    dt = m.opt.timestep
    for k in range(n):
        d.ctrl[0] = rm.spec.motor.target(k * dt)
        mujoco.mj_step(m, d)


def test_two_models_with_different_fluids_keep_their_forces_apart():
    a = build(FLAPPING, ["rod.links=5"])
    b = build(FLAPPING, ["rod.links=5", "environment.fluid.density=1200.0", "environment.fluid.cd=3.0"])
    n = 300
    solo = []
    for rm in (a, b):
        with fluid(rm) as m:
            d = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, d, 0)
            _run(m, d, rm, n)
            solo.append(d.qpos.copy())
    assert np.max(np.abs(solo[0] - solo[1])) > 1e-6
    with fluid(a) as ma, fluid(b) as mb:
        da, db = mujoco.MjData(ma), mujoco.MjData(mb)
        mujoco.mj_resetDataKeyframe(ma, da, 0)
        mujoco.mj_resetDataKeyframe(mb, db, 0)
        dt = ma.opt.timestep
        for k in range(n):          # in turn, one step each
            da.ctrl[0] = a.spec.motor.target(k * dt)
            mujoco.mj_step(ma, da)
            db.ctrl[0] = b.spec.motor.target(k * dt)
            mujoco.mj_step(mb, db)
    np.testing.assert_array_equal(da.qpos, solo[0])
    np.testing.assert_array_equal(db.qpos, solo[1])
    assert mujoco.get_mjcb_passive() is None


def test_fluid_restores_the_callback_when_the_block_raises_and_passes_other_models_on():
    calls = []

    def mine(m, d):
        calls.append(m)

    other = build(FLAPPING, ["rod.links=3"]).model
    rm = build(FLAPPING, ["rod.links=3"])
    mujoco.set_mjcb_passive(mine)
    try:
        with pytest.raises(RuntimeError):
            with fluid(rm):
                mujoco.mj_step(other, mujoco.MjData(other))    # not ours: goes to the previous callback
                assert calls and calls[-1] is other
                raise RuntimeError("boom")
        assert mujoco.get_mjcb_passive() is mine
    finally:
        mujoco.set_mjcb_passive(None)


def test_fluid_of_the_vehicle_and_of_a_native_fluid():
    vm = build_vehicle(VEHICLE, ["filament_links=4"])
    with fluid(vm) as m:
        assert m.nbody == vm.model.nbody and not np.any(m.body_gravcomp)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_step(m, d, 50)
        assert np.all(np.isfinite(d.qpos))
    native = build(SPINE)
    with fluid(native) as m:              # MuJoCo's own fluid: nothing to install
        assert m is native.model and mujoco.get_mjcb_passive() is None
    assert isinstance(hydro.forces_for(build(FLAPPING, ["rod.links=3"])), hydro.FluidForces)


def test_view_without_a_display_exits_2(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", FLAPPING]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "display" in err[0]


class _FakeViewer:
    def __init__(self, frames):
        self.frames, self.synced = frames, 0

    def is_running(self):
        return self.synced < self.frames

    def sync(self):
        self.synced += 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.filterwarnings("ignore:.*DISPLAY")
def test_view_steps_the_model_with_the_forces_on(monkeypatch):
    import mujoco.viewer

    seen = {}

    def launch_passive(m, d):
        seen["model"], seen["data"] = m, d
        seen["callback"] = mujoco.get_mjcb_passive()
        return _FakeViewer(1000)

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(mujoco.viewer, "launch_passive", launch_passive)
    assert main(["view", FLAPPING, "--set", "rod.links=4", "--duration", "0.01", "--speed", "100", "--quiet"]) == 0
    assert seen["callback"] is not None and mujoco.get_mjcb_passive() is None
    assert seen["data"].time == pytest.approx(0.01, abs=2 * seen["model"].opt.timestep)


def test_view_loop_keeps_real_time():
    rm = build(FLAPPING, ["rod.links=3"])
    m, d = rm.model, mujoco.MjData(rm.model)
    now = [0.0]
    slept = []
    t = cli_model.view_loop(m, d, _FakeViewer(3), control=lambda t: 0.0, clock=lambda: now[0],
                            sleep=lambda s: (slept.append(s), now.__setitem__(0, now[0] + s)))
    assert t == pytest.approx(3 / 60.0, abs=2 * m.opt.timestep) and len(slept) == 3


@pytest.mark.filterwarnings("ignore:.*DISPLAY")
def test_fluid_drives_a_dm_control_physics_as_a_plain_loop():
    from dm_control import mujoco as dm_mujoco

    rm = build(FLAPPING, ["rod.links=5", "motor.phase_deg=90"])
    xml = rm.to_xml()
    n, dt = 300, rm.model.opt.timestep
    physics = dm_mujoco.Physics.from_xml_string(xml)
    with fluid(rm, model=physics.model.ptr) as m:
        assert m is physics.model.ptr
        with physics.reset_context():
            mujoco.mj_resetDataKeyframe(physics.model.ptr, physics.data.ptr, 0)
        for k in range(n):
            physics.data.ctrl[0] = rm.spec.motor.target(k * dt)
            physics.step()
    own = mujoco.MjModel.from_xml_string(xml)
    with fluid(rm, model=own) as m:
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        _run(m, d, rm, n)
    np.testing.assert_array_equal(physics.data.qpos, d.qpos)
    vacuum = mujoco.MjData(own)
    mujoco.mj_resetDataKeyframe(own, vacuum, 0)
    _run(own, vacuum, rm, n)
    assert np.max(np.abs(vacuum.qpos - d.qpos)) > 1e-3


@pytest.mark.parametrize("name", ["flagellum_vehicle.toml", "microswimmer.toml"])
def test_prb_swim_build_output_parses_in_dm_control(name, tmp_path):
    out = tmp_path / "m.xml"
    assert main(["build", os.path.join(REPO, "models", name), "--out", str(out), "--quiet"]) == 0
    root = mjcf.from_path(str(out))
    assert [k.name for k in root.keyframe.key] == ["home"]
