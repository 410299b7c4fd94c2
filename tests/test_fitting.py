"""The fitting layer: fit records (schema, exact round trip, errors, provenance) and the generic
bounded least-squares API (recovery, confidence-interval coverage, log parameters, multistart,
rank deficiency). The models here are closed forms, so the truth is known exactly."""
from __future__ import annotations

import hashlib
import json
import math
import os

import numpy as np
import pytest
import scipy.stats

from prb_swim.core.errors import InputError
from prb_swim.fitting.fitter import Parameter, covariance, fit, latin_hypercube
from prb_swim.core.records import SCHEMA, FitRecord, Param, load_record, provenance, save_record
import prb_swim


# ---------------------------------------------------------------------------------------------
# records
def _record():
    return FitRecord(
        kind="deflection",
        parameters={
            "stiffness": Param("stiffness", 0.8764, "N m/rad", bounds=(0.2, 3.5), ci95=(0.87, 0.883),
                               stderr=0.0031),
            "damping": Param("damping", 4.511e-4, "N m s/rad", bounds=(1e-6, 1e-2), ci95=None, stderr=None),
            "offset": Param("offset", -1.0 / 3.0, "m"),                  # unbounded: (-inf, inf)
        },
        statistics={"cost": np.float64(1.25e-7), "rmse": 1 / 7, "nfev": np.int64(97), "status": 2,
                    "message": "`ftol` termination condition is satisfied.", "n_data": 56,
                    "correlation": {"names": ["a", "b"], "matrix": np.array([[1.0, -0.5], [-0.5, 1.0]])},
                    "nan_is_null": float("nan"), "tuple_is_list": (1, 2)},
        provenance=provenance(argv=["prb-swim", "fit", "deflection", "a b.csv"]),
        extra={"simulations": 80, "notes": ["settled"]},
    )


def test_record_round_trips_exactly(tmp_path):
    rec = _record()
    path = tmp_path / "fit.json"
    save_record(rec, path)
    back = load_record(path)
    assert back == rec
    assert back.schema == SCHEMA == "prb_swim.fit/2"
    # infinite bounds are stored as null and come back infinite
    assert back.parameters["offset"].bounds == (-math.inf, math.inf)
    raw = json.loads(path.read_text())
    assert raw["parameters"]["offset"]["bounds"] == [None, None]
    assert raw["statistics"]["nan_is_null"] is None
    # a second save of the loaded record is byte-identical
    path2 = tmp_path / "again.json"
    save_record(back, path2)
    assert path2.read_bytes() == path.read_bytes()
    # no temporary files are left next to the record
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.json", "fit.json"]


@pytest.mark.parametrize("content, problem", [
    (None, "no such fit record"),
    ("{not json", "broken JSON"),
    ('{"schema": "other/1", "kind": "x", "parameters": {}}', "not a prb_swim fit record"),
    ('{"schema": "prb_swim.fit/1", "kind": "x", "parameters": {"k": {"unit": "m"}}, '
     '"statistics": {}, "provenance": {}}', "has no 'value'"),
    ('{"schema": "prb_swim.fit/1", "kind": "x", "parameters": {"k": {"value": 1, "unit": "m", '
     '"bounds": [0]}}, "statistics": {}, "provenance": {}}', "bounds"),
    ('{"schema": "prb_swim.fit/1", "kind": "x", "parameters": {"k": {"value": 1, "unit": "m"}}, '
     '"provenance": {}}', "'statistics'"),
])
def test_bad_record_files_name_the_file(tmp_path, content, problem):
    path = tmp_path / "bad.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError) as exc:
        load_record(path)
    msg = str(exc.value)
    assert str(path) in msg and problem in msg and "\n" not in msg


def test_save_into_missing_directory_writes_nothing(tmp_path):
    with pytest.raises(InputError):
        save_record(_record(), tmp_path / "no" / "fit.json")
    assert list(tmp_path.iterdir()) == []


def test_provenance_hashes_the_files(tmp_path):
    data = tmp_path / "trace.csv"
    data.write_bytes(b"t,x,y\n0,1,2\n")
    spec = tmp_path / "spec.toml"
    spec.write_bytes(b"name = 'x'\n")
    prov = provenance(data_path=data, spec_path=spec, argv=["prb-swim", "fit", "deflection", str(data)],
                      spec_data={"rod": {"links": 10}})
    assert prov["data_sha256"] == hashlib.sha256(data.read_bytes()).hexdigest()
    assert prov["spec_sha256"] == hashlib.sha256(spec.read_bytes()).hexdigest()
    assert prov["command"].startswith("prb-swim fit deflection ")
    import datetime

    assert prov["package_version"] == prb_swim.__version__
    date = datetime.datetime.fromisoformat(prov["date"])
    assert date.utcoffset() == datetime.timedelta(0)
    assert len(prov["spec_data_sha256"]) == 64


# ---------------------------------------------------------------------------------------------
# generic fit API
T = np.linspace(0.0, 3.0, 40)
A_TRUE, B_TRUE = 2.0, 1.3
SIGMA = 0.05


def _decay_params(x0a=0.5, x0b=5.0):
    return [Parameter("a", "m", 0.0, 10.0, x0=x0a), Parameter("b", "1/s", 1e-2, 1e2, x0=x0b, log=True)]


def test_recovers_exponential_decay_and_its_linearised_intervals():
    rng = np.random.default_rng(0)
    y = A_TRUE * np.exp(-B_TRUE * T) + rng.normal(0.0, SIGMA, T.size)
    # stat_tol=None: SciPy's own tolerances, so the Jacobian is the one at the reported optimum and the
    # textbook interval below holds to 1e-4 (the default stops earlier: checked at the end)
    res = fit(lambda v: v["a"] * np.exp(-v["b"] * T) - y, _decay_params(), starts=3, seed=1, stat_tol=None)
    assert res.success
    # 40 points at 2.5 % noise: the linearised standard errors are ~3 %; 4 sigma of slack
    assert abs(res.values["a"] - A_TRUE) < 4 * res.stderr["a"]
    assert abs(res.values["b"] - B_TRUE) < 4 * res.stderr["b"]
    # the intervals are the textbook ones: s^2 (J^T J)^-1 in the internal coordinates, t quantile
    J = np.column_stack([np.exp(-res.values["b"] * T),
                         -res.values["a"] * T * np.exp(-res.values["b"] * T) * res.values["b"]])  # d/d ln b
    s2 = float(res.residuals @ res.residuals) / (T.size - 2)
    cov = s2 * np.linalg.inv(J.T @ J)
    tq = scipy.stats.t.ppf(0.975, T.size - 2)
    lo, hi = res.ci95["a"]
    assert np.isclose(hi - lo, 2 * tq * math.sqrt(cov[0, 0]), rtol=1e-4)
    blo, bhi = res.ci95["b"]      # log parameter: exp(ln b +- t sd), asymmetric, positive
    assert np.isclose(blo, res.values["b"] * math.exp(-tq * math.sqrt(cov[1, 1])), rtol=1e-4)
    assert np.isclose(bhi, res.values["b"] * math.exp(tq * math.sqrt(cov[1, 1])), rtol=1e-4)
    assert bhi - res.values["b"] > res.values["b"] - blo > 0
    assert np.isclose(res.rmse, math.sqrt(np.mean(res.residuals ** 2)))
    assert res.n_data == T.size and res.dof == T.size - 2
    # the default statistical stop (the Gauss-Newton step left below 0.01 standard errors, or a last
    # step below 0.5 taken without a new Jacobian) moves the answer by under 1 % of a standard error
    quick = fit(lambda v: v["a"] * np.exp(-v["b"] * T) - y, _decay_params(), starts=3, seed=1)
    assert quick.success and quick.nfev < res.nfev
    for name in ("a", "b"):
        assert abs(quick.values[name] - res.values[name]) < 0.01 * res.stderr[name]
        assert np.allclose(quick.ci95[name], res.ci95[name], rtol=2e-3)
    assert res.method == {"a": "wald-iid", "b": "wald-iid"} and not any(res.flags.values())


def test_confidence_interval_coverage_over_noise_draws():
    """Over 300 seeded noise draws the 95 % intervals must cover the truth 95 % of the time.

    Binomial(300, 0.95) has sd 1.26 %, so [91 %, 98.5 %] is about -3/+2.8 sd; a covariance off by a
    factor 2 (or a missing t quantile at this dof) would fall outside (coverage ~ 80 % or ~99.9 %).
    """
    n, hits_a, hits_b = 300, 0, 0
    for seed in range(n):
        rng = np.random.default_rng(1000 + seed)
        y = A_TRUE * np.exp(-B_TRUE * T) + rng.normal(0.0, SIGMA, T.size)
        res = fit(lambda v: v["a"] * np.exp(-v["b"] * T) - y, _decay_params(1.5, 1.0), starts=1)
        hits_a += res.ci95["a"][0] <= A_TRUE <= res.ci95["a"][1]
        hits_b += res.ci95["b"][0] <= B_TRUE <= res.ci95["b"][1]
    assert 0.91 <= hits_a / n <= 0.985
    assert 0.91 <= hits_b / n <= 0.985


def test_multistart_escapes_a_local_minimum():
    """A frequency fit is multimodal: from omega0 = 2.6 the local solver settles in a side minimum;
    the Latin-hypercube starts find the true omega = 7 (the global minimum, zero residual)."""
    t = np.linspace(0.0, 4.0, 200)
    y = np.sin(7.0 * t)
    params = [Parameter("omega", "rad/s", 0.5, 12.0, x0=2.6)]

    def r(v):
        return np.sin(v["omega"] * t) - y

    one = fit(r, params, starts=1)
    assert abs(one.values["omega"] - 7.0) > 0.5          # stuck (checks the test is meaningful)
    many = fit(r, params, starts=8, seed=0)
    assert abs(many.values["omega"] - 7.0) < 1e-6
    assert many.cost < 1e-12 < one.cost
    assert len(many.starts) == 8 and many.starts[many.best_start].cost == many.cost
    assert many.nfev == sum(s.nfev for s in many.starts)
    # screening: one residual per start, the local solver from x0 and the 2 best others only
    screened = fit(r, params, starts=8, seed=0, refine=3)
    assert abs(screened.values["omega"] - 7.0) < 1e-6
    assert sum(s.failed == "screened" for s in screened.starts) == 5
    assert screened.nfev < many.nfev


def test_merging_starts_changes_nothing_but_the_work():
    rng = np.random.default_rng(5)
    y = A_TRUE * np.exp(-B_TRUE * T) + rng.normal(0.0, SIGMA, T.size)

    def r(v):
        return v["a"] * np.exp(-v["b"] * T) - y

    full = fit(r, _decay_params(), starts=6, seed=2, merge_radius=None)
    merged = fit(r, _decay_params(), starts=6, seed=2)
    # the same optimum to well within the convergence tolerance (1e-4 standard errors)
    for name in ("a", "b"):
        assert abs(merged.values[name] - full.values[name]) < 1e-4 * full.stderr[name]
    assert merged.nfev < full.nfev
    assert any(s.failed == "merged" for s in merged.starts)


def test_latin_hypercube_is_seeded_inside_bounds_and_honours_scatter():
    ps = [Parameter("k", "N m/rad", 0.1, 10.0, 1.0, log=True), Parameter("u0", "m", 0.0, 1.0, 0.25, scatter=False)]
    a = latin_hypercube(ps, 16, seed=3)
    b = latin_hypercube(ps, 16, seed=3)
    assert a == b
    ks = np.array([p["k"] for p in a])
    assert np.all((ks >= 0.1) & (ks <= 10.0))
    # stratified in ln k: one point per sixteenth of [ln 0.1, ln 10]
    bins = np.floor((np.log(ks) - math.log(0.1)) / (math.log(100.0) / 16)).astype(int)
    assert sorted(bins) == list(range(16))
    assert all(p["u0"] == 0.25 for p in a)


def test_unidentifiable_parameters_get_no_interval():
    t = np.linspace(0, 1, 20)
    y = 3.0 * t + np.random.default_rng(0).normal(0, 0.01, t.size)
    ps = [Parameter("a", "-", -10, 10, 0.0), Parameter("b", "-", -10, 10, 0.0), Parameter("c", "-", -10, 10, 0.0)]
    res = fit(lambda v: (v["a"] + v["b"]) * t + v["c"] - y, ps, starts=1)
    assert res.values["a"] + res.values["b"] == pytest.approx(3.0, abs=0.05)
    assert res.ci95["a"] is None and res.ci95["b"] is None     # only a + b is determined
    assert res.ci95["c"] is not None


def test_covariance_matches_the_normal_equations():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(30, 3))
    r = rng.normal(size=30)
    cov, corr, dof = covariance(J, r)
    assert dof == 27
    assert np.allclose(cov, r @ r / 27 * np.linalg.inv(J.T @ J))
    assert np.allclose(np.diag(corr), 1.0)


def test_fit_result_to_record_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    y = A_TRUE * np.exp(-B_TRUE * T) + rng.normal(0.0, SIGMA, T.size)
    res = fit(lambda v: v["a"] * np.exp(-v["b"] * T) - y, _decay_params(), starts=2)
    rec = res.to_record("decay", provenance(argv=["test"]), extra={"note": "closed form"})
    assert rec.parameters["b"].unit == "1/s" and rec.parameters["b"].bounds == (1e-2, 1e2)
    assert rec.parameters["a"].ci95 == pytest.approx(res.ci95["a"])
    for key in ("cost", "rmse", "nfev", "status", "message", "n_data"):
        assert key in rec.statistics
    path = tmp_path / "decay.json"
    save_record(rec, path)
    assert load_record(path) == rec
    assert os.path.getsize(path) > 0


def test_parameter_validation():
    with pytest.raises(ValueError):
        Parameter("k", "N m/rad", 0.0, 1.0, 0.5, log=True)     # log needs a positive lower bound
    with pytest.raises(ValueError):
        Parameter("k", "-", 1.0, 0.5, 0.7)
    with pytest.raises(ValueError):
        Parameter("k", "-", 0.0, 1.0, 2.0)
