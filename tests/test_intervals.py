"""Intervals that mean what they say (prb_swim.fitting.intervals through fitting.fitter.fit): coverage under
residuals correlated in time, bounds respected by profile likelihood, parameters on bounds flagged with a
one-sided interval, identifiability warnings; fit records of schema 2 and the old schema 1; the HTML
report. The models are closed forms (linear or exponential), so the truth and the exact answers are known."""
from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest

from prb_swim.core.records import SCHEMAS, FitRecord, Param, load_record, provenance, save_record
from prb_swim.fitting import intervals as ivl
from prb_swim.fitting.fitter import Parameter, fit
from prb_swim.media.fit_report import SECTIONS, write_fit_report

HERE = os.path.dirname(os.path.abspath(__file__))


def _ar1(rng, n, rho, sigma):
    e = np.empty(n)
    e[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + math.sqrt(1 - rho * rho) * rng.normal(0.0, sigma)
    return e


def test_series_layout_puts_components_and_holes_in_place():
    frames = np.array([0, 1, 3, 4])                    # frame 2 dropped
    lay = ivl.series_layout(np.concatenate([frames, frames]), 8)
    assert lay.T == 5 and lay.C == 2
    assert lay.comp.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert lay.frame.tolist() == [0, 1, 3, 4, 0, 1, 3, 4]
    with pytest.raises(ValueError):
        ivl.series_layout([0.5, 1.0], 2)


def test_sandwich_is_the_textbook_covariance_for_independent_residuals():
    """With m_hat = 0 and no AR(1) correlation the sandwich reduces to s^2 (J^T J)^-1 (one component)."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(400, 3))
    r = rng.normal(size=400)
    cov, info = ivl.hac_covariance(J, r, np.arange(400))
    iid = r @ r / 397 * np.linalg.inv(J.T @ J)
    assert info.bandwidth == 0 and info.ar1 < 0.05
    # the floor at the textbook variance and a small AR(1) term: within a few per cent
    assert np.allclose(np.diag(cov), np.diag(iid), rtol=0.15)
    assert np.all(np.diag(cov) >= np.diag(iid) * (1 - 1e-12))


def test_correlated_residuals_get_intervals_that_cover():
    """A line through AR(1) noise (rho = 0.8, 150 samples): the textbook 95 % interval of the slope covers
    the truth far less often than 95 %; the sandwich interval (time_index given) at least 90 % of the
    time, over 200 seeded draws."""
    t = np.linspace(0.0, 1.0, 150)
    params = [Parameter("a", "m", -10, 10, 0.0), Parameter("b", "m/s", -10, 10, 0.0)]
    hit_iid = hit_hac = 0
    n = 200
    for seed in range(n):
        rng = np.random.default_rng(500 + seed)
        y = 0.3 + 1.2 * t + _ar1(rng, t.size, 0.8, 0.05)

        def r(v):
            return v["a"] + v["b"] * t - y

        iid = fit(r, params, starts=1)
        hac = fit(r, params, starts=1, time_index=np.arange(t.size))
        hit_iid += iid.ci95["b"][0] <= 1.2 <= iid.ci95["b"][1]
        hit_hac += hac.ci95["b"][0] <= 1.2 <= hac.ci95["b"][1]
        assert hac.method["b"] == "wald-hac"
    assert hit_iid / n < 0.8
    assert hit_hac / n >= 0.9
    assert hac.interval_info["ar1_coefficient"] > 0.5 and hac.interval_info["effective_samples"] < 60


def test_profile_interval_of_a_linear_model_is_the_linearised_one():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 60)
    y = 2.0 - 0.7 * t + rng.normal(0, 0.02, t.size)
    params = [Parameter("a", "-", -10, 10, 0.0), Parameter("b", "-", -10, 10, 0.0)]
    wald = fit(lambda v: v["a"] + v["b"] * t - y, params, starts=1)
    prof = fit(lambda v: v["a"] + v["b"] * t - y, params, starts=1, intervals="profile")
    assert prof.method == {"a": "profile", "b": "profile"}
    for name in ("a", "b"):
        assert np.allclose(prof.ci95[name], wald.ci95[name], rtol=0, atol=0.03 * (wald.ci95[name][1] - wald.ci95[name][0]))


def test_an_interval_never_leaves_the_bounds_and_says_where_it_was_cut():
    """An exponential decay whose rate the data hardly constrain (the decay over the window is 0.5 %):
    the linearised interval of the rate (+-0.03 1/s about 0.005) would reach below its lower bound 0;
    the profile interval ends on
    the bound, flagged, and the fit warns about the parameter."""
    t = np.linspace(0.0, 1.0, 50)
    rng = np.random.default_rng(4)
    y = 1.0 * np.exp(-0.005 * t) + rng.normal(0.0, 0.03, t.size)
    params = [Parameter("a", "m", 0.1, 10.0, 0.5), Parameter("rate", "1/s", 0.0, 5.0, 1.0)]
    res = fit(lambda v: v["a"] * np.exp(-v["rate"] * t) - y, params, starts=2, seed=0)
    lo, hi = res.ci95["rate"]
    assert 0.0 <= lo <= res.values["rate"] <= hi <= 5.0
    assert res.method["rate"] == "profile"
    assert "clipped_lower" in res.flags["rate"] or "at_lower_bound" in res.flags["rate"]
    assert any(w.startswith("rate") for w in res.warnings)
    rec = res.to_record("decay", provenance(argv=["test"]))
    p = rec.parameters["rate"]
    assert p.bounds[0] <= p.ci95[0] and p.ci95[1] <= p.bounds[1] and p.interval == "profile"
    assert set(res.flags["rate"]) <= set(p.flags)


def test_a_parameter_on_its_bound_gets_a_one_sided_interval():
    """Data that want a negative slope, a slope bounded below by 0: the fit ends on the bound; the
    interval is [0, upper] from the one-sided (95 %) profile, flagged and warned about."""
    t = np.linspace(0, 1, 40)
    rng = np.random.default_rng(0)
    y = 1.0 - 0.3 * t + rng.normal(0, 0.01, t.size)
    params = [Parameter("a", "-", -5, 5, 0.0), Parameter("slope", "-", 0.0, 5.0, 1.0)]
    res = fit(lambda v: v["a"] + v["slope"] * t - y, params, starts=1)
    assert res.values["slope"] == pytest.approx(0.0, abs=1e-9)
    assert {"at_lower_bound", "one_sided"} <= set(res.flags["slope"])
    lo, hi = res.ci95["slope"]
    assert lo == 0.0 and 0.0 < hi < 5.0
    assert "slope" in res.at_bound
    assert any("sits on its lower bound" in w for w in res.warnings)


def test_strongly_correlated_parameters_are_warned_about():
    t = np.linspace(1.0, 1.1, 30)                  # a + b t over a narrow range: a and b correlate ~ -1
    rng = np.random.default_rng(2)
    y = 1.0 + 2.0 * t + rng.normal(0, 0.01, t.size)
    params = [Parameter("a", "-", -50, 50, 0.0), Parameter("b", "-", -50, 50, 0.0)]
    res = fit(lambda v: v["a"] + v["b"] * t - y, params, starts=1)
    assert abs(res.corr[0, 1]) > 0.95
    assert any("correlate" in w for w in res.warnings)


def test_records_clip_flag_and_load_the_old_schema(tmp_path):
    """A schema-1 record (a copy of the shipped rig fit before schema 2, whose arm_damping sits on its
    bound 0 with an interval straddling it) still loads: the interval is cut at the bound and flagged,
    and a save writes it in the current schema, flags included. A schema-2 record round-trips with
    its flags."""
    rec = load_record(os.path.join(HERE, "data", "fit_record_v1_rig.json"))
    assert rec.schema == SCHEMAS[0]
    p = rec.parameters["arm_damping"]
    assert p.ci95[0] >= p.bounds[0] == 0.0
    assert {"at_lower_bound", "one_sided", "clipped_lower"} <= set(p.flags)
    save_record(rec, tmp_path / "v1.json")
    raw = json.loads((tmp_path / "v1.json").read_text())
    assert raw["schema"] == "prb_swim.fit/2" and "clipped_lower" in raw["parameters"]["arm_damping"]["flags"]
    assert load_record(tmp_path / "v1.json").parameters == rec.parameters
    new = FitRecord(kind="x", parameters={"k": Param("k", 1.0, "N", bounds=(0.0, 2.0), ci95=(-1.0, 3.0),
                                                      interval="wald-hac")},
                    statistics={"warnings": ["w"]}, provenance={})
    assert new.parameters["k"].ci95 == (0.0, 2.0)
    assert new.parameters["k"].flags == ("clipped_lower", "clipped_upper")
    save_record(new, tmp_path / "v2.json")
    raw = json.loads((tmp_path / "v2.json").read_text())
    assert raw["schema"] == "prb_swim.fit/2"
    assert raw["parameters"]["k"]["flags"] == ["clipped_lower", "clipped_upper"]
    assert load_record(tmp_path / "v2.json") == new
    with pytest.raises(ValueError):
        Param("k", 1.0, "N", flags=("nonsense",))


def test_no_shipped_record_has_an_interval_beyond_its_bounds():
    """Every record in fits/ as it loads (schema-1 ones are cut and flagged on load); the records a
    fit writes now are cut or profiled when they are made."""
    fits = os.path.join(HERE, "..", "fits")
    for name in sorted(os.listdir(fits)):
        if name.endswith(".json"):
            rec = load_record(os.path.join(fits, name))
            for p in rec.parameters.values():
                if p.ci95 is not None:
                    assert p.bounds[0] <= p.ci95[0] <= p.ci95[1] <= p.bounds[1], (name, p.name)


def test_the_html_report_is_self_contained_and_has_every_section(tmp_path):
    t = np.linspace(0.0, 3.0, 60)
    rng = np.random.default_rng(0)
    y = 2.0 * np.exp(-1.3 * t) + _ar1(rng, t.size, 0.6, 0.02)
    params = [Parameter("a", "m", 0.0, 10.0, 0.5), Parameter("b", "1/s", 1e-2, 1e2, 5.0, log=True)]
    res = fit(lambda v: v["a"] * np.exp(-v["b"] * t) - y, params, starts=3, time_index=np.arange(t.size))
    rec = res.to_record("decay", provenance(argv=["prb-swim", "fit", "decay"]))
    video = tmp_path / "v.mp4"
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(64))     # only embedded, not decoded
    out = tmp_path / "r.html"
    write_fit_report(out, rec, res, video=video)
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert re.findall(r'<section id="(\w+)"', text) == list(SECTIONS)
    assert "http://" not in text and "https://" not in text and "<script" not in text
    assert len(re.findall(r'src="data:image/png;base64,', text)) >= 2      # residuals + correlation
    assert 'src="data:video/mp4;base64,' in text
    for needle in ("1/s", "wald-hac", "package_version", "autocorrelation", "cost"):
        assert needle in text, needle
