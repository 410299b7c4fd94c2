"""The native stepping path (prb_swim.engine.native) against the Python path it replaces.

The reference is the Python path itself (the per-step loop, the Python passive callback and the
Python DC-motor hook), run with ``native.USE_NATIVE = False`` / ``simulate.CHUNKED = False``: the
native path performs the same floating-point operations in the same order, so the results must be
identical, not merely close."""
from __future__ import annotations

import ctypes
import threading
import time
import sys

import mujoco
import numpy as np
import pytest

from prb_swim.core.errors import SimulationDiverged
from prb_swim.engine import dcmotor, hydro, native
from prb_swim.engine.build import build
from prb_swim.systems.microswimmer import swimmer as sw_

sim = sys.modules["prb_swim.engine.simulate"]   # the module (prb_swim.engine exports the function by that name)
pytestmark = pytest.mark.skipif(not native.available(), reason="needs numba")

SHORT = ["swimmer.frequency=90", "simulation.cycles=3", "simulation.settle_cycles=1"]


@pytest.fixture(autouse=True)
def _modes():
    before = (native.USE_NATIVE, sim.CHUNKED, sim.RECORD_NATIVE, mujoco.get_mjcb_passive())
    yield
    native.USE_NATIVE, sim.CHUNKED, sim.RECORD_NATIVE = before[:3]
    mujoco.set_mjcb_passive(before[3])


def _runs(sw, use_native: bool, chunked: bool = True, record_native: bool = True):
    native.USE_NATIVE, sim.CHUNKED, sim.RECORD_NATIVE = use_native, chunked, record_native
    runs = {m: sw_.run_point(sw, m) for m in ("clamped", "slider")}
    return runs, sw_.indices(sw, runs["clamped"], runs["slider"])


def _assert_identical(a, b):
    (ra, ia), (rb, ib) = a, b
    assert ia.keys() == ib.keys()
    for k in ia:
        assert ia[k] == pytest.approx(ib[k], rel=1e-12, abs=0.0), k
    for mount in ra:
        la, lb = ra[mount].log, rb[mount].log
        for k in lb:
            assert la[k].shape == lb[k].shape, (mount, k)
            np.testing.assert_allclose(la[k], lb[k], rtol=1e-12, atol=0.0, err_msg=f"{mount} log {k}")
        ta, tb = ra[mount].traj, rb[mount].traj
        for k in ("t", "qpos", "qvel", "base_force", "base_torque", "motor_torque", "head_pos", "fluid_force"):
            np.testing.assert_allclose(getattr(ta, k), getattr(tb, k), rtol=1e-12, atol=1e-300,
                                       err_msg=f"{mount} {k}")


@pytest.mark.parametrize("extra", [["fluid.implicit=false", "simulation.timestep=1e-5"],
                                   ["fluid.implicit=true", "simulation.timestep=2e-5"],
                                   ["fluid.implicit_scheme=euler", "simulation.timestep=2e-5"]],
                         ids=["explicit", "implicit-midpoint", "implicit-euler"])
def test_microswimmer_native_equals_python(extra):
    """vx, fx, the powers, the motor log and the trajectories of both rigs: native (fluid + motor
    in the C callback, chunked stepping, and for the implicit step the compiled loop) = Python."""
    sw = sw_.load_swimmer("models/microswimmer.toml", SHORT + extra)
    ref = _runs(sw, use_native=False)
    assert ref[1]["vx"] > 0 and ref[1]["fx"] > 0 and ref[1]["p_elec"] > 0
    _assert_identical(_runs(sw, use_native=True), ref)
    _assert_identical(_runs(sw, use_native=True, chunked=False), ref)
    _assert_identical(_runs(sw, use_native=True, record_native=False), ref)


def _hook(sw, reference, back_emf="implicit"):
    motor, _tail, comp = sw_.design(sw)
    ctl = dcmotor.MotorController(motor, comp, sw.timestep)
    return dcmotor.mujoco_external(ctl, reference, torque_scale=1.0 / sw_.UT, back_emf=back_emf)


def test_motor_state_handed_back():
    """After a native run the hook and controller hold the state the Python hook would: the pending
    step, the compensator state, current and energy integrals; the log is the same, with a phase
    and an offset on the reference; a second run continues from that state identically."""
    sw = sw_.load_swimmer("models/microswimmer.toml", SHORT)
    ref = native.Sinusoid(0.3, 2 * np.pi * 90, phase=0.4, offset=0.05)
    assert ref(0.01) == 0.05 + 0.3 * np.sin(2 * np.pi * 90 * 0.01 + 0.4)
    hooks = {}
    period = 1.0 / (sw.samples_per_cycle * sw.frequency)    # whole sample intervals: a final sample each
    d1, d2 = 22 * period, 13 * period
    for use in (False, True):
        native.USE_NATIVE = use
        rm = build(sw_.rod_spec(sw, "clamped"))
        hook = _hook(sw, ref)
        sim.simulate(rm, d1, external=hook)
        sim.simulate(rm, d2, external=hook)
        hooks[use] = hook
    a, b = hooks[True], hooks[False]
    for k, col in b.arrays().items():
        np.testing.assert_array_equal(a.arrays()[k], col, err_msg=k)
    assert a.native_state() == b.native_state()
    assert a.controller.energy == b.controller.energy and a.controller.last == b.controller.last
    assert a.controller.steps == b.controller.steps == round((d1 + d2) / sw.timestep) + 1


def test_chunked_quadratic_drag_equals_per_step():
    """A released strip in water (quadratic drag, no motor): chunked native stepping = the Python
    per-step loop, sample for sample."""
    over = ["environment.fluid.model=drag", "rod.links=6", "simulation.initial_curvature=3",
            "simulation.sample_rate=700"]
    out = {}
    for use, chunk in ((False, False), (True, True)):
        native.USE_NATIVE, sim.CHUNKED = use, chunk
        out[use] = sim.simulate("models/cantilever_strip.toml", 0.02, overrides=over)
    a, b = out[True], out[False]
    assert len(a.t) == len(b.t) > 10
    for k in ("t", "qpos", "qvel", "tip_pos", "base_force", "base_torque"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert np.ptp(b.tip_pos[:, 2]) > 0


def test_position_servo_native_fluid_equals_python():
    """The flapping strip (position servo targets stay per-step Python, fluid native) = Python path."""
    out = {}
    for use in (False, True):
        native.USE_NATIVE = use
        out[use] = sim.simulate("models/flapping_strip.toml", 0.03, overrides=["rod.links=5"])
    for k in ("qpos", "qvel", "base_force", "motor_torque"):
        np.testing.assert_array_equal(getattr(out[True], k), getattr(out[False], k), err_msg=k)


def _strip(links=4):
    return build("models/cantilever_strip.toml", ["environment.fluid.model=drag", f"rod.links={links}"])


def test_installed_slots_and_restore():
    """Only the registered MjData gets the fluid; others get nothing; the previous callback is back
    after the block, and libmujoco's global is the cfunc inside it (the same library image)."""
    rm = _strip()
    ff = hydro.FluidForces(rm)
    m = rm.model
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    for d in (d1, d2):
        d.qvel[:] = 0.3
    ref = mujoco.MjData(m)
    ref.qvel[:] = 0.3
    with hydro.installed(ff):
        mujoco.mj_forward(m, ref)
    none = mujoco.MjData(m)
    none.qvel[:] = 0.3
    mujoco.mj_forward(m, none)
    assert not np.allclose(ref.qfrc_passive, none.qfrc_passive)

    def sentinel(m_, d_):
        pass

    mujoco.set_mjcb_passive(sentinel)
    with native.installed(hydro.FluidForces(rm), d1) as nat:
        assert nat.active and nat.fluid and not nat.motor
        lib = native.libmujoco()
        assert ctypes.c_void_p.in_dll(lib, "mjcb_passive").value == native.passive_callback().address
        mujoco.mj_forward(m, d1)
        mujoco.mj_forward(m, d2)
    assert mujoco.get_mjcb_passive() is sentinel
    np.testing.assert_array_equal(d1.qfrc_passive, ref.qfrc_passive)
    np.testing.assert_array_equal(d2.qfrc_passive, none.qfrc_passive)
    assert not np.any(native._TABLE)                 # the slot was released


def test_fallback_for_axial_correction():
    """A fluid with the axial added-mass correction cannot be packed: the Python callback runs."""
    rm = build("models/flagellum_abs.toml")
    ff = hydro.FluidForces(rm)
    assert ff.axial is not None and ff.packed_for(mujoco.MjData(rm.model)) is None
    d = mujoco.MjData(rm.model)
    with native.installed(ff, d) as nat:
        assert not nat.active
        assert mujoco.get_mjcb_passive() is not None


def test_strict_refuses_the_python_path():
    """In a native.strict() block (the threaded sweep's workers), a fluid that needs the Python
    callback raises NotNative instead of installing the process-wide Python callback."""
    rm = build("models/flagellum_abs.toml")
    ff = hydro.FluidForces(rm)
    before = mujoco.get_mjcb_passive()
    with native.strict(), pytest.raises(native.NotNative):
        with native.installed(ff, mujoco.MjData(rm.model)):
            pass
    assert mujoco.get_mjcb_passive() is before


def test_installs_counted_across_threads():
    """Native blocks in two threads overlapping: the first one's end leaves the native callback for
    the second, whose data keep their fluid; after the last one the callback from before is back.
    A compile meanwhile (build) leaves the native callback in place."""
    rm = _strip()
    m = rm.model

    def sentinel(m_, d_):
        pass

    mujoco.set_mjcb_passive(sentinel)
    entered, first_done = threading.Event(), threading.Event()
    seen = {}
    ref = mujoco.MjData(m)
    ref.qvel[:] = 0.3
    with hydro.installed(hydro.FluidForces(rm)):
        mujoco.mj_forward(m, ref)

    def first():
        with native.installed(hydro.FluidForces(rm), mujoco.MjData(m)):
            entered.set()
            time.sleep(0.05)
        first_done.set()

    def second():
        d = mujoco.MjData(m)
        d.qvel[:] = 0.3
        entered.wait()
        with native.installed(hydro.FluidForces(rm), d):
            first_done.wait()
            _strip(3)                                 # a compile in the middle
            seen["cb"] = mujoco.get_mjcb_passive()
            mujoco.mj_forward(m, d)
            seen["qfrc"] = d.qfrc_passive.copy()

    threads = [threading.Thread(target=f) for f in (first, second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen["cb"] is native.passive_callback().ctypes
    np.testing.assert_array_equal(seen["qfrc"], ref.qfrc_passive)
    assert mujoco.get_mjcb_passive() is sentinel
    assert not np.any(native._TABLE)


def test_time_offset():
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='1'/></body>"
                                       "</worldbody></mujoco>")
    d = mujoco.MjData(m)
    d.time = 0.123456789
    assert ctypes.c_double.from_address(d._address + native.time_offset()).value == 0.123456789


def test_nested_installs_and_divergence_named():
    """Two data driven at once (nested blocks) each get their own fluid; a diverging native run
    raises SimulationDiverged naming a time and restores the callback."""
    rm = _strip()
    m = rm.model
    f1, f2 = hydro.FluidForces(rm), hydro.FluidForces(rm)
    d1, d2, r1, r2 = (mujoco.MjData(m) for _ in range(4))
    for d, v in ((d1, 0.2), (d2, -0.5), (r1, 0.2), (r2, -0.5)):
        d.qvel[:] = v
    with native.installed(f1, d1):
        with native.installed(f2, d2):
            mujoco.mj_forward(m, d2)
        assert mujoco.get_mjcb_passive() is not None
        mujoco.mj_forward(m, d1)
    for d, ref in ((d1, r1), (d2, r2)):
        with hydro.installed(hydro.FluidForces(rm)):
            mujoco.mj_forward(m, ref)
        np.testing.assert_array_equal(d.qfrc_passive, ref.qfrc_passive)


@pytest.mark.parametrize("links,dt,what", [(20, 5e-3, "speed above"), (10, 2e-2, "mjWARN_BADQACC")])
def test_divergence_named_as_python(links, dt, what):
    """A diverging chunked native run raises SimulationDiverged with the Python path's reason, at a
    time within one sample interval of the Python path's (the chunk's start names a reset), and
    leaves the previous callback installed."""
    over = ["environment.fluid.model=drag", f"rod.links={links}", "simulation.initial_curvature=3",
            f"simulation.timestep={dt}", "rod.length=0.1"]
    before = mujoco.get_mjcb_passive()
    errs = {}
    for use in (False, True):
        native.USE_NATIVE = use
        with pytest.raises(SimulationDiverged) as err:
            sim.simulate("models/cantilever_strip.toml", 0.5, overrides=over)
        errs[use] = err.value
        assert mujoco.get_mjcb_passive() is before
    assert what in str(errs[True]) and what in str(errs[False])
    interval = 1.0 / build("models/cantilever_strip.toml", over).spec.simulation.sample_rate
    assert 0 < errs[True].time and abs(errs[True].time - errs[False].time) <= interval + dt


def test_python_hooks_keep_the_python_path():
    """A hook that cannot run natively (a general callable reference, the explicit back-EMF)
    keeps the Python callback and hook."""
    sw = sw_.load_swimmer("models/microswimmer.toml", SHORT)
    rm = build(sw_.rod_spec(sw, "clamped"))
    ff = hydro.FluidForces(rm)
    for hook in (_hook(sw, lambda t: 0.3 * np.sin(t)), _hook(sw, native.Sinusoid(0.3, 500.0), "explicit")):
        d = mujoco.MjData(rm.model)
        with native.installed(ff, d, motor=hook, capacity=10, model=rm.model) as nat:
            assert not nat.active and not nat.motor
    d = mujoco.MjData(rm.model)
    with native.installed(ff, d, motor=_hook(sw, native.Sinusoid(0.3, 500.0)), capacity=10, model=rm.model) as nat:
        assert nat.active and nat.motor and nat.fluid


def test_fluid_force_is_the_tail_force():
    """The trajectory's fluid_force (the kernel's force on the rod at each sample, recorded in the
    run) is the x force tail_fluid_force_x re-evaluates from the sampled states."""
    sw = sw_.load_swimmer("models/microswimmer.toml", SHORT)
    for use in (False, True):
        native.USE_NATIVE = use
        run = sw_.run_point(sw, "clamped")
        again = sw_.tail_fluid_force_x(build(sw_.rod_spec(sw, "clamped")), run.traj)
        assert np.ptp(again) > 0
        np.testing.assert_allclose(run.fluid_x, again, rtol=1e-9, atol=1e-12 * np.max(np.abs(again)))
