"""Start-up cost: what importing the package (a CLI command, a spawned pool worker) pulls in.

Spawned sweep workers re-run the ``prb-swim`` script's imports (``prb_swim.cli.main``) and then
unpickle their task (``prb_swim.scale.executors``), so every heavy third-party module imported at a
module's top is paid once per worker before its first point. The rare paths import theirs when used.
"""
import contextlib
import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats

from prb_swim.engine import dcmotor, lti
from prb_swim.engine.build import build
from prb_swim.fitting.fitter import t_quantile
from prb_swim.systems.microswimmer import swimmer as sw_mod

#: third-party modules no package import may load (each 0.1-0.9 s); numba.np.arraymath is what numba
#: loads (with scipy.linalg) when its first compiled function is loaded, which import must not do
HEAVY = ("scipy.stats", "scipy.signal", "scipy.optimize", "scipy.interpolate", "scipy.sparse", "scipy.linalg",
         "matplotlib", "dm_control", "distributed", "cv2", "numba.np.arraymath")


def _imported(*cli_args) -> set:
    """The modules a fresh interpreter imports for ``prb-swim CLI_ARGS`` (``python -X importtime -m
    prb_swim.cli.main ...``: every import, from its report on stderr)."""
    out = subprocess.run([sys.executable, "-X", "importtime", "-m", "prb_swim.cli.main", *cli_args],
                         capture_output=True, text=True, check=True)
    names = {line.rsplit("|", 1)[1].strip() for line in out.stderr.splitlines() if line.startswith("import time:")}
    assert "prb_swim.cli.common" in names and len(names) > 100      # (cli.main itself runs as __main__)
    return names


def test_package_import_loads_no_heavy_module():
    """What a spawned worker pays first: the CLI (whose imports cover the sweep executors and the
    swimmer) loads none of the heavy third-party modules."""
    names = _imported("--help")
    assert {"prb_swim.scale.executors", "prb_swim.systems.microswimmer.swimmer"} <= names
    assert sorted(m for m in HEAVY if m in names) == []


@pytest.mark.parametrize("p", [0.95, 0.975, 0.5, 0.01])
@pytest.mark.parametrize("dof", [1, 2, 3, 7.5, 30, 1000])
def test_t_quantile_is_scipy_stats_t_ppf(p, dof):
    got = t_quantile(p, dof)
    assert got == float(scipy.stats.t.ppf(p, dof))          # bitwise: the same special function
    assert math.isfinite(got)


def _model_arrays(m):
    out = {}
    for name in dir(m):
        if name.startswith("_"):
            continue
        try:
            v = getattr(m, name)
        except Exception:  # noqa: BLE001 - some attributes are not readable on a model
            continue
        if isinstance(v, np.ndarray):
            out[name] = v
    out["opt"] = np.array([getattr(m.opt, k) for k in ("timestep", "integrator", "viscosity", "density")], float)
    return out


@pytest.mark.parametrize("geometry,mount", [("conical_with_sphere", "clamped"), ("flat", "slider")])
def test_swimmer_model_with_new_springs_is_the_built_model(geometry, mount):
    """The swimmer's model of a design point made from the same shape's model (springs re-set, one
    compile) equals the model built from scratch: every MjModel array, the spec and the geometry."""
    sw_mod._SHAPES.clear()
    sw_mod._MODELS.clear()
    first = sw_mod.load_swimmer(None, {"swimmer.geometry": geometry, "swimmer.distribution": "uniform"})
    sw_mod._model(first, mount)
    sw = sw_mod.load_swimmer(None, {"swimmer.geometry": geometry, "swimmer.distribution": "beam",
                                    "swimmer.frequency": 90.0})
    got = sw_mod._model(sw, mount)
    assert len(sw_mod._SHAPES) == 1                         # made from the first point's shape
    spec = sw_mod.rod_spec(sw, mount)
    spec["simulation"].pop("timestep")
    spec["simulation"].pop("sample_rate")
    want = build(spec)
    assert got is not want and got.mjspec is not want.mjspec
    a, b = _model_arrays(got.model), _model_arrays(want.model)
    assert a.keys() == b.keys() and len(a) > 100
    for k in a:
        assert a[k].shape == b[k].shape and np.array_equal(a[k], b[k], equal_nan=True), k
    assert got.spec == want.spec
    for f in dataclasses.fields(want.geometry):
        x, y = getattr(got.geometry, f.name), getattr(want.geometry, f.name)
        assert (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y), f.name
    assert got.joint_names == want.joint_names and got.body_names == want.body_names
    assert not np.array_equal(sw_mod._model(first, mount).model.jnt_stiffness, got.model.jnt_stiffness)


def test_motor_design_and_controller_do_not_import_scipy_signal():
    """A worker's first point designs the compensator and discretises it: without scipy.signal (~1 s)
    or scipy.optimize (~0.3 s). A whole design point through the CLI (design, controller, both runs)."""
    names = _imported("microswimmer", "run", "--set", "simulation.cycles=2", "--set", "simulation.settle_cycles=1",
                      "--quiet")
    assert "prb_swim.engine.lti" in names
    assert [m for m in ("scipy.signal", "scipy.stats", "scipy.optimize") if m in names] == []


def test_lti_is_scipy_signal_bit_for_bit():
    """engine.lti's freqs, tf2ss and Tustin discretisation against scipy.signal's, on random systems
    (leading zeros in the denominator included) and on the motor's compensator and plant."""
    import scipy.signal as ss
    rng = np.random.default_rng(7)
    systems = []
    for trial in range(120):
        n = int(rng.integers(1, 5))
        den = rng.normal(size=n + 1) * 10 ** rng.uniform(-3, 3, n + 1)
        num = rng.normal(size=int(rng.integers(1, n + 2))) * 10 ** rng.uniform(-3, 3)
        systems.append((num, np.r_[0.0, den] if trial % 5 == 0 else den))
    motor, tail, comp = dcmotor.default_design()
    systems += [(comp.num, comp.den), dcmotor.plant_poly(motor, tail.inertia, tail.damping)]
    w = np.logspace(-2, 6, 40)
    for num, den in systems:
        assert np.array_equal(lti.freqs(num, den, w)[1], ss.freqs(num, den, worN=w)[1])
        mine, theirs = lti.tf2ss(num, den), ss.tf2ss(num, den)
        assert all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(mine, theirs))
        for dt in (1e-5, 3.3e-4):
            d1, d2 = lti.bilinear(mine, dt), ss.cont2discrete(theirs, dt, method="bilinear")
            assert all(np.array_equal(a, b) for a, b in zip(d1[:4], d2[:4]))
    tf = dcmotor.plant_tf(motor, tail.inertia, tail.damping)
    num, den = dcmotor.plant_poly(motor, tail.inertia, tail.damping)
    assert np.array_equal(np.ravel(tf.num), num) and np.array_equal(np.ravel(tf.den), den)


def test_brentq_is_scipy_brentq_bit_for_bit():
    import scipy.optimize as so
    rng = np.random.default_rng(11)
    cases = 0
    for t in range(600):
        c = rng.normal(size=int(rng.integers(2, 6)))

        def f(x, c=c, wiggle=t % 3 == 0):
            return float(np.polyval(c, x)) + (math.sin(3 * x) if wiggle else 0.0)
        a, b = sorted(rng.uniform(-3, 3, 2))
        if f(a) == 0 or f(b) == 0 or (f(a) > 0) == (f(b) > 0):
            with pytest.raises(ValueError) if (f(a) > 0) == (f(b) > 0) and f(a) and f(b) else contextlib.nullcontext():
                lti.brentq(f, a, b)
            continue
        xtol = (1e-6, 2e-12, 1e-3)[t % 3]
        assert lti.brentq(f, a, b, xtol=xtol) == so.brentq(f, a, b, xtol=xtol)
        cases += 1
    assert cases > 150
