"""The batched path (prb_swim.engine.batch) and batched fitting evaluations (prb_swim.fitting.fitter).

Independent references: the single-simulation callback path (prb_swim.engine.simulate.simulate, whose fluid
force is a passive callback evaluated inside every step) for the batched trajectories; each design
simulated on its own for the batch's independence; the serial deflection release
(StripModel.release) and the serial fit for the batched fitting evaluations; a closed-form model
for the fitting API.

The substep assumption under test: the batched path evaluates the fluid kernel at the state a step
starts from and holds it over a chunk of steps. With chunk = 1 that is what the callback does, so
the two agree to round-off (asserted at 1e-9 relative); with longer chunks the force lags the state
and the error grows linearly with the chunk length (asserted: first order).
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from prb_swim.engine import batch
from prb_swim.core.errors import InputError, SimulationDiverged
from prb_swim.fitting.fitter import Parameter, fit
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec
from prb_swim.scale import batch_executor
from prb_swim.systems.rod import rod_metrics
from prb_swim.fitting import fitter as fitting
from prb_swim.fitting.deflection import StripModel
from prb_swim.fitting.deflection import DeflectionProblem, synthesize
from prb_swim.fitting.traces import deflection_signal
from prb_swim.fitting.deflection import fit_deflection

BACKENDS = ["batch", "rollout"] if batch.batch_available() else ["rollout"]

STRIP = {"length": 0.17, "links": 4, "section": {"shape": "rectangle", "width": 0.04, "thickness": 0.000254},
         "material": "Fiberglass", "bending": "planar", "joint_damping": 0.0004511}
# a fiberglass strip flapped in water: quadratic drag with lift, added mass and buoyancy (the kernel
# carries MuJoCo's gravity compensation)
FLAP = {"name": "flap", "rod": STRIP, "mount": {"type": "hinge", "euler_deg": [90.0, 0.0, 0.0]},
        "motor": {"control": "position", "kp": 2.0, "kv": 0.01, "amplitude_deg": 20.0, "frequency": 8.0},
        "environment": {"gravity": [0.0, 0.0, -9.81],
                        "fluid": {"model": "drag", "density": 1000.0, "cd": 1.1, "cl": 0.2}},
        "simulation": {"timestep": 1e-4, "duration": 0.25, "sample_rate": 400.0}}
# a free swimmer: a bottom-heavy head (buoyancy couple) and a tail in Stokes drag
FREE = {"name": "free", "rod": {"length": 0.05, "links": 3, "section": {"shape": "circle", "diameter": 0.002},
                                "material": "Dragon Skin 30", "joint_damping": 1e-6},
        "head": {"shape": "ellipsoid", "length": 0.02, "diameter": 0.01, "density": 1100.0, "com": [0.0, 0.0, -0.001]},
        "mount": {"type": "free"},
        "motor": {"control": "position", "kp": 0.05, "kv": 1e-4, "amplitude_deg": 30.0, "frequency": 5.0},
        "environment": {"fluid": {"model": "stokes", "viscosity": 0.05, "implicit": False}},
        "simulation": {"timestep": 1e-4, "duration": 0.25, "sample_rate": 400.0}}
# (the batched path is the explicit callback path: implicit stokes designs are refused, see below)
# MuJoCo's native fluid (no kernel; MuJoCo's gravity compensation) on a gantry with dry friction
NATIVE = {"name": "native", "rod": dict(STRIP, links=3),
          "mount": {"type": "gantry", "euler_deg": [90.0, 0.0, 0.0], "frictionloss": 0.001, "damping": 0.01,
                    "mass": 0.05},
          "motor": {"control": "position", "kp": 2.0, "kv": 0.01, "amplitude_deg": 30.0, "frequency": 4.0},
          "environment": {"fluid": {"model": "mujoco", "density": 1000.0, "viscosity": 0.0009, "added_mass": False}},
          "simulation": {"timestep": 1e-4, "duration": 0.25, "sample_rate": 400.0}}
FIELDS = ("t", "qpos", "qvel", "tip_pos", "link_pos", "link_quat", "head_pos", "base_force", "base_torque",
          "motor_torque", "motor_power")


def with_(spec: dict, **changes) -> dict:
    """A copy of ``spec`` with dotted-key changes."""
    out = copy.deepcopy(spec)
    for key, v in changes.items():
        node = out
        *head, last = key.split("__")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = v
    return out


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(a))), 1e-300))


# ---------------------------------------------------------------- the batched path vs the callback
@pytest.mark.parametrize("backend", BACKENDS)
def test_chunk_of_one_step_is_the_callback_path(backend):
    """Three designs that differ in values only (drive frequency and amplitude, damping, drag and lift
    coefficients, density) stepped together equal their single-simulation runs to round-off."""
    designs = [FLAP,
               with_(FLAP, motor__frequency=10.0, motor__amplitude_deg=12.0, rod__joint_damping=2e-3),
               with_(FLAP, environment__fluid={"model": "drag", "density": 1200.0, "cd": 1.6, "cl": -0.3})]
    got = batch.simulate_batch(designs, backend=backend)
    for spec, tr in zip(designs, got):
        ref = simulate(spec)
        assert tr.t.shape == ref.t.shape and np.array_equal(tr.t, ref.t)
        for f in FIELDS:
            assert rel(getattr(ref, f), getattr(tr, f)) < 1e-9, f
        m_ref, m_got = rod_metrics(load_spec(spec), ref), rod_metrics(load_spec(spec), tr)
        for k in m_ref:
            assert m_got[k] == pytest.approx(m_ref[k], rel=1e-9, abs=1e-15), k
    # the designs really differ (the batch did not run one design three times)
    assert rel(got[0].base_force, got[1].base_force) > 0.1 and rel(got[0].base_force, got[2].base_force) > 0.1


@pytest.mark.parametrize("spec", [FREE, NATIVE], ids=["free-stokes-head", "native-gantry"])
def test_chunk_of_one_step_on_other_mounts_and_fluids(spec):
    """A free swimmer (head buoyancy couple, Stokes drag; the wrench correction's kernel part) and
    MuJoCo's native fluid on a gantry with dry friction (MuJoCo's gravcomp, a constraint solver)."""
    other = with_(spec, motor__frequency=3.0)
    ref = [simulate(spec), simulate(other)]
    for tr, r in zip(batch.simulate_batch([spec, other], backend=BACKENDS[0]), ref):
        for f in FIELDS:
            assert rel(getattr(r, f), getattr(tr, f)) < 1e-9, f
    if spec is FREE:
        assert abs(ref[0].head_pos[-1, 0] - ref[0].head_pos[0, 0]) > 1e-5     # it swims


def test_implicit_linear_drag_is_not_batched():
    """A stokes design on the implicit step (the default) is refused by the batched path, which
    holds an explicit force; the sweep's batch executor sends it to the process pool instead."""
    spec = copy.deepcopy(FREE)
    del spec["environment"]["fluid"]["implicit"]
    with pytest.raises(InputError, match="implicit"):
        batch.simulate_batch([spec, with_(spec, motor__frequency=3.0)])


def test_error_grows_linearly_with_the_chunk_length():
    """A force held over n steps is a lagged explicit force: the error of the sampled state against
    the callback path is first order in n (and round-off at n = 1)."""
    ref = simulate(FLAP)
    err = {}
    for n in (1, 4, 16):
        tr = batch.simulate_batch([FLAP], chunk=n)[0]
        err[n] = rel(ref.qpos, tr.qpos)
    assert err[1] < 1e-12
    assert 1e-5 < err[4] < 1e-2
    ratio = err[16] / err[4]
    assert 2.5 < ratio < 6.0, err                                        # 4x longer: ~4x the error
    # every metric of the sweep moves by less than the state's error bound at chunk 4
    m_ref = rod_metrics(load_spec(FLAP), ref)
    m4 = rod_metrics(load_spec(FLAP), batch.simulate_batch([FLAP], chunk=4)[0])
    assert all(abs(m4[k] - m_ref[k]) <= 2e-2 * abs(m_ref[k]) + 1e-12 for k in m_ref)


def test_backends_agree_at_longer_chunks():
    if len(BACKENDS) < 2:
        pytest.skip("mujoco.batch is not available")
    a = batch.simulate_batch([FLAP, with_(FLAP, motor__frequency=5.0)], chunk=8, backend="batch")
    b = batch.simulate_batch([FLAP, with_(FLAP, motor__frequency=5.0)], chunk=8, backend="rollout")
    for x, y in zip(a, b):
        for f in FIELDS:
            assert rel(getattr(x, f), getattr(y, f)) < 1e-10, f


def test_a_design_does_not_depend_on_its_batch():
    alone = batch.simulate_batch([FLAP], chunk=2)[0]
    mixed = batch.simulate_batch([with_(FLAP, motor__frequency=7.0), FLAP,
                                  with_(FLAP, rod__joint_damping=1e-3)], chunk=2)[1]
    for f in FIELDS:
        assert np.array_equal(getattr(alone, f), getattr(mixed, f)), f


def test_a_diverging_design_is_reported_and_the_others_finish():
    # undamped and stiff: the explicit spring needs dt < 2 / omega_max, far below 2e-3 s
    bad = with_(FLAP, rod__joint_damping=0.0, rod__stiffness=50.0, simulation__timestep=1e-4)
    with pytest.raises(SimulationDiverged):
        simulate(with_(bad, simulation__timestep=2e-3))
    good = with_(FLAP, simulation__timestep=2e-3)
    out = batch.simulate_batch([good, with_(bad, simulation__timestep=2e-3), good], chunk=1)
    assert isinstance(out[1], SimulationDiverged) and "diverged" in str(out[1])
    ref = simulate(good)
    for tr in (out[0], out[2]):
        assert not isinstance(tr, Exception)
        assert rel(ref.qpos, tr.qpos) < 1e-9


def test_what_cannot_share_a_batch_is_refused():
    with pytest.raises(InputError, match="model structure"):
        batch.simulate_batch([FLAP, with_(FLAP, rod__links=5)])
    with pytest.raises(InputError, match="rk4"):
        batch.simulate_batch([with_(FLAP, simulation__integrator="rk4")])
    with pytest.raises(InputError, match="duration"):
        batch.simulate_batch([FLAP, with_(FLAP, simulation__duration=0.5)])
    with pytest.raises(InputError, match="chunk"):
        batch.simulate_batch([FLAP], chunk=0)
    with pytest.raises(InputError, match="backend"):
        batch.simulate_batch([FLAP], backend="gpu")
    assert batch.simulate_batch([]) == []


def test_plan_groups_points_by_model_structure(tmp_path):
    base = tmp_path / "flap.toml"
    base.write_text('name = "flap"\n[rod]\nlength = 0.17\nlinks = 3\n'
                    'section = { shape = "rectangle", width = 0.04, thickness = 0.000254 }\n'
                    'material = "Fiberglass"\n[mount]\ntype = "hinge"\n[motor]\ncontrol = "position"\n'
                    'kp = 2.0\nkv = 0.01\namplitude_deg = 20.0\nfrequency = 2.0\n'
                    '[environment]\nfluid = { model = "drag" }\n')
    values = [{"motor.frequency": 2.0, "rod.links": 3}, {"motor.frequency": 3.0, "rod.links": 4},
              {"motor.frequency": 4.0, "rod.links": 3}, {"rod.links": "many"},
              {"motor.frequency": 2.0, "rod.links": 3, "simulation.integrator": "rk4"},
              {"motor.frequency": 5.0, "rod.links": 4, "environment.fluid.cd": 2.0}]
    groups, errors, built = batch_executor.plan(str(base), values)
    assert sorted(map(sorted, groups)) == [[0, 2], [1, 5], [4]]
    assert list(errors) == [3] and errors[3].startswith("SpecError: rod.links")
    assert sorted(built) == [0, 1, 2, 4, 5]


# ------------------------------------------------------------------------ batched fit evaluations
T = np.linspace(0.0, 3.0, 40)
Y = 2.0 * np.exp(-1.3 * T) + 0.5 + np.random.default_rng(1).normal(0.0, 0.01, T.size)
PARAMS = [Parameter("a", "m", 0.1, 10.0, 1.0), Parameter("b", "1/s", 1e-2, 1e2, 0.5, log=True),
          Parameter("c", "m", -2.0, 2.0, 0.0)]


def decay(v):
    return v["a"] * np.exp(-v["b"] * T) + v["c"] - Y


class Decay:
    """A residual object that provides its own batch hook (as a model's problem class would)."""

    def __init__(self):
        self.batches = []

    def residual(self, v):
        return decay(v)

    def evaluate_many(self, values_list):
        self.batches.append(len(values_list))
        return [decay(v) for v in values_list]


def test_batched_jacobians_give_the_serial_fit():
    ref = fit(decay, PARAMS, starts=3, refine=2)
    obj = Decay()
    res = fit(obj.residual, PARAMS, starts=3, refine=2)       # the bound method's object has the hook
    assert res.values == ref.values and res.nfev == ref.nfev and res.cost == ref.cost
    assert np.array_equal(res.jac, ref.jac)
    assert max(obj.batches) == len(PARAMS) and obj.batches.count(2) >= 1   # Jacobian columns; screened starts
    spec = Decay()
    sres = fit(decay, PARAMS, starts=3, refine=2, evaluate_many=spec.evaluate_many, speculative=True)
    assert sres.values == ref.values and sres.nfev >= ref.nfev
    assert max(spec.batches) == len(PARAMS) + 1                             # the residual with its columns
    assert len(spec.batches) < len(obj.batches)
    # the truth is recovered (closed form: a = 2, b = 1.3, c = 0.5 within the noise)
    assert res.values["b"] == pytest.approx(1.3, rel=0.02)
    with pytest.raises(ValueError, match="speculative"):
        fit(decay, PARAMS, speculative=True)


def test_batched_jacobians_without_scipys_workers(monkeypatch):
    """SciPy < 1.16 has no least_squares(workers=): the fit then passes its own forward differences
    (SciPy's step rule, the same Jacobians) as jac, and gets the serial fit within the solver's
    tolerance (a callable jac takes SciPy down a path that differs at ~1e-10)."""

    monkeypatch.setattr(fitting, "_least_squares_has_workers", lambda: False)
    ref = fit(decay, PARAMS, starts=2)
    obj = Decay()
    res = fit(decay, PARAMS, starts=2, evaluate_many=obj.evaluate_many)
    assert max(obj.batches) == len(PARAMS)
    for k in ref.values:
        assert res.values[k] == pytest.approx(ref.values[k], rel=1e-8)


def test_a_process_pool_gives_the_serial_fit():
    ref = fit(decay, PARAMS, starts=2)
    res = fit(decay, PARAMS, starts=2, workers=2)
    assert res.values == ref.values and res.nfev == ref.nfev


def test_batched_deflection_releases_equal_the_serial_ones():

    strip = StripModel("models/deflection_strip.toml")
    jobs = [(0.8, 3e-4, 0.015), (0.8 * (1 + 1e-7), 3e-4, 0.015), (0.9, 3.1e-4, 0.0151)]
    ref = [strip.release(*j, 0.1) for j in jobs]
    n0 = strip.simulations
    got = batch.release_many(strip, jobs, 0.1, threads=2)
    assert strip.simulations == n0 + len(jobs)
    for r, g in zip(ref, got):
        for a, b in zip(r, g):
            assert np.array_equal(a, b)


def test_deflection_evaluator_gives_the_serial_residuals():

    defl = deflection_signal(synthesize("models/deflection_strip.toml", 0.8, 3e-4, 0.015, duration=0.4))
    serial = DeflectionProblem(StripModel("models/deflection_strip.toml"), defl)
    batched = DeflectionProblem(StripModel("models/deflection_strip.toml"), defl)
    ev = batch.DeflectionEvaluator(batched, threads=2)
    v0 = {"stiffness": 0.8, "damping": 3e-4, "initial_deflection": 0.015, "release_time": 0.0, "rest_offset": 0.0}
    pts = [v0, {**v0, "stiffness": 0.81}, {**v0, "damping": 3.2e-4}, {**v0, "release_time": 1e-4},
           {**v0, "rest_offset": 1e-5}]
    got = ev(pts)
    assert ev.batches == [3]                   # release time and rest offset need no simulation
    for v, r in zip(pts, got):
        assert np.array_equal(serial.residual(v), r)
    assert math.isfinite(float(np.sum(got[0] ** 2)))


def test_fit_deflection_with_threads_is_the_serial_fit():
    """`prb-swim fit deflection --threads N`: the batched, speculative fit returns the serial k and c."""

    a = fit_deflection("models/data/deflection_trace.csv", "models/deflection_strip.toml")
    b = fit_deflection("models/data/deflection_trace.csv", "models/deflection_strip.toml", threads=2)
    assert b.values["stiffness"] == pytest.approx(a.values["stiffness"], rel=1e-9)
    assert b.values["damping"] == pytest.approx(a.values["damping"], rel=1e-9)
