"""The reporting layer of the microswimmer study of 002 (prb_swim.systems.microswimmer.report).

Every expectation comes from synthetic results built with a known answer: each point's indices are
made from a "quality" per (geometry, distribution) and a power of the frequency,

    vx = 1e-4 qs (f/30)^p [m/s],  fx = 1e-6 qs (f/30)^p [N],
    efficiency = 0.05 qe / (f/30)^p,  cot_m = 1e-3 (f/30)^p / qe [J/m],

so a higher quality is better in every index, p = +1 gives the paper's frequency trends (Sec. 4.2)
and p = -1 reverses them. The winners, counts and verdicts below follow from those designs by hand.
"""
from __future__ import annotations

import csv
import math
import os

import numpy as np
import pytest

from prb_swim.cli import microswimmer as cli_ms
from prb_swim.cli.main import main
from prb_swim.core.errors import InputError
from prb_swim.media import microswimmer_plots as mp
from prb_swim.systems.microswimmer import comparison as cmp
from prb_swim.systems.microswimmer import report as mr

FREQS = (30.0, 50.0, 70.0, 90.0)
GEOS = ("cylindrical", "conical", "conical_with_sphere", "flat")
ALL = ("uniform", "ascending linear", "descending linear", "ascending logarithmic", "descending logarithmic",
       "exponential a=1", "exponential a=2", "exponential a=3", "beam")
G1 = ALL[:5]
# A study built to agree with every trend of Sec. 4-5 (T5b aside): ascending worst, descending best of
# group 1 for the cylindrical and conical tails, uniform best of group 1 for the other two, the
# exponentials better than all of group 1 and improving with a, flat and sphere tails best.
PAPERLIKE = {
    "cylindrical": {"ascending linear": 1.0, "ascending logarithmic": 1.2, "beam": 1.5, "uniform": 2.0,
                    "descending logarithmic": 2.5, "descending linear": 3.0},
    "flat": {"ascending linear": 1.0, "ascending logarithmic": 1.2, "beam": 1.5, "descending logarithmic": 1.8,
             "descending linear": 1.9, "uniform": 2.0},
}
PAPERLIKE["conical"] = PAPERLIKE["cylindrical"]
PAPERLIKE["conical_with_sphere"] = PAPERLIKE["flat"]
for _g in PAPERLIKE.values():
    _g.update({"exponential a=1": 3.5, "exponential a=2": 4.0, "exponential a=3": 4.5})
SCALE = {"cylindrical": 1.0, "conical": 1.1, "conical_with_sphere": 2.0, "flat": 2.5}


def paperlike(g, d, f):
    return PAPERLIKE[g][d] * SCALE[g]


def reversed_(g, d, f):
    return 1.0 / paperlike(g, d, f)


def make_rows(qs, qe=None, *, power=1.0, drag=None, geometries=GEOS, distributions=ALL, freqs=FREQS):
    """Synthetic results rows (the CSV's columns) from quality functions qs, qe (g, d, f) -> > 0."""
    qe = qe or qs
    rows = []
    for g in geometries:
        for d in distributions:
            for f in freqs:
                s = (f / 30.0) ** power
                r = {"point": len(rows), mr.GEOMETRY: g, mr.FREQUENCY: f, mr.DISTRIBUTION: d,
                     "vx": 1e-4 * qs(g, d, f) * s, "fx": 1e-6 * qs(g, d, f) * s,
                     "efficiency": 0.05 * qe(g, d, f) / s, "cot_m": 1e-3 * s / qe(g, d, f),
                     "p_elec": 1e-3 * s, "error": "", "wall_time": 2.5}
                if drag is not None:
                    r[mr.DRAG] = drag
                rows.append(r)
    return rows


def write_csv(path, rows, columns=None):
    columns = columns or list(rows[0])
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write("# synthetic microswimmer results\n")
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                        for c in columns])
    return str(path)


def find(rows, g, d, f):
    (r,) = [r for r in rows if r[mr.GEOMETRY] == g and r[mr.DISTRIBUTION] == d and r[mr.FREQUENCY] == f]
    return r


def by_id(tr):
    return {t["id"]: t for t in tr}


# Table 3's winners, designed in: speed from qs, efficiency/CoT_m from qe
PAPER_SPEED = {"cylindrical": "descending linear", "conical": "descending logarithmic",
               "conical_with_sphere": "exponential a=2", "flat": "exponential a=3"}
PAPER_ENERGY = {"cylindrical": "exponential a=3", "conical": "exponential a=1",
                "conical_with_sphere": "exponential a=3", "flat": "exponential a=3"}
FILLER = {d: 1.0 + 0.1 * i for i, d in enumerate(ALL)}      # 1.0 .. 1.8, all below the winners' 3.0


def table3_design(speed=PAPER_SPEED, energy=PAPER_ENERGY):
    def qs(g, d, f):
        return 3.0 if d == speed[g] else (10.0 if d == "beam" else FILLER[d])   # beam is no candidate

    def qe(g, d, f):
        return 3.0 if d == energy[g] else (10.0 if d == "beam" else FILLER[d])

    return qs, qe


# ----------------------------------------------------------------------------------------- input
def test_read_results_parses_numbers_and_names(tmp_path):
    rows = make_rows(paperlike)
    rows[0][mr.DISTRIBUTION] = "Logarithmic descending"
    rows[1][mr.DISTRIBUTION] = "Exponential with a = 3"
    rows[2][mr.GEOMETRY] = "Conical with spherical mass"
    rows[3]["cot_m"] = math.inf
    got = mr.read_results(write_csv(tmp_path / "r.csv", rows))
    assert len(got) == len(rows)
    assert got[0][mr.DISTRIBUTION] == "descending logarithmic"
    assert got[1][mr.DISTRIBUTION] == "exponential a=3"
    assert got[2][mr.GEOMETRY] == "conical_with_sphere"
    assert got[3]["cot_m"] == math.inf
    assert got[5]["point"] == 5 and got[5][mr.FREQUENCY] == rows[5][mr.FREQUENCY]
    assert got[5]["vx"] == rows[5]["vx"] and got[5]["p_elec"] == rows[5]["p_elec"]
    assert got[5]["error"] == "" and got[5]["wall_time"] == 2.5


def test_read_results_errors_name_the_file_and_column(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(InputError, match="nope.csv"):
        mr.read_results(missing)
    rows = make_rows(paperlike, geometries=GEOS[:1])
    cols = [c for c in rows[0] if c != "cot_m"]
    with pytest.raises(InputError, match=r"r1\.csv.*cot_m"):
        mr.read_results(write_csv(tmp_path / "r1.csv", rows, cols))
    rows[4]["vx"] = "fast"
    with pytest.raises(InputError, match=r"r2\.csv, row 5: vx"):     # data rows 1..5 hold rows[0..4]
        mr.read_results(write_csv(tmp_path / "r2.csv", rows))
    rows[4]["vx"] = 1e-4
    rows[4][mr.DISTRIBUTION] = "zigzag"
    with pytest.raises(InputError, match="swimmer.distribution.*zigzag"):
        mr.read_results(write_csv(tmp_path / "r3.csv", rows))
    (tmp_path / "empty.csv").write_text("# nothing\n")
    with pytest.raises(InputError, match="empty.csv"):
        mr.read_results(tmp_path / "empty.csv")


def test_failed_rows_are_skipped_and_counted(tmp_path):
    qs, qe = table3_design()
    rows = make_rows(qs, qe)
    # the cylindrical speed winner's 90 Hz point failed, and a failed row carries absurd numbers
    win = find(rows, "cylindrical", "descending linear", 90.0)
    win.update(vx=None, fx=None, efficiency=None, cot_m=None, error="SimulationDiverged: t = 0.1 s")
    junk = find(rows, "cylindrical", "uniform", 90.0)
    junk.update(vx=99.0, cot_m=1e-12, efficiency=1e3, error="timeout | after 600 s")
    got = mr.read_results(write_csv(tmp_path / "r.csv", rows))
    assert [r["point"] for r in mr.failed_points(got)] == sorted([win["point"], junk["point"]])   # file order
    g = {(x["geometry"], x["objective"]): x for x in mr.guidelines(got)}
    cyl = g[("cylindrical", "speed_and_force")]
    assert cyl["distribution"] == "descending linear" and cyl["frequency"] == 70.0   # its best surviving point
    assert g[("cylindrical", "efficiency_and_cotm")]["distribution"] == "exponential a=3"
    text = mr.report_text(got)
    assert f"{len(rows)} points: {len(rows) - 2} succeeded, 2 failed" in text
    assert "SimulationDiverged: t = 0.1 s" in text and "timeout \\| after 600 s" in text


def test_many_failures_are_grouped_by_error_type():
    rows = make_rows(paperlike)
    for r in rows[:30]:
        r["error"] = f"SimulationDiverged: simulation diverged at t = {r['point']} s"
    rows[40]["error"] = "TimeoutError: point took too long"
    text = mr.report_text(rows)
    assert f"{len(rows)} points: {len(rows) - 31} succeeded, 31 failed" in text
    assert "| SimulationDiverged | 30 | 0-29 | SimulationDiverged: simulation diverged at t = 0 s |" in text
    assert "| TimeoutError | 1 | 40 |" in text


def test_duplicate_points_are_refused():
    rows = make_rows(paperlike, geometries=GEOS[:1])
    rows.append(dict(rows[3], point=999))
    with pytest.raises(InputError, match="999.*duplicates point 3"):
        mr.guidelines(rows)


# ------------------------------------------------------------------------------------ guidelines
def test_guidelines_pick_the_designed_winners():
    qs, qe = table3_design()
    out = mr.guidelines(make_rows(qs, qe))
    assert [(x["geometry"], x["objective"]) for x in out] == [(g, o) for g in GEOS for o in mr.OBJECTIVES]
    for x in out:
        g = x["geometry"]
        if x["objective"] == "speed_and_force":
            assert x["distribution"] == PAPER_SPEED[g] and x["mean_rank_distribution"] == PAPER_SPEED[g]
            assert x["frequency"] == 90.0                            # vx rises with f
            assert x["vx"] == pytest.approx(1e-4 * 3.0 * 3.0) and x["fx"] == pytest.approx(1e-6 * 9.0)
            # runner-up: the best filler candidate other than the winner (beam is excluded)
            others = {d: v for d, v in FILLER.items() if d not in (PAPER_SPEED[g], "beam")}
            second = max(others, key=others.get)
            assert x["runner_up"] == second
            assert x["margin"] == pytest.approx((3.0 - others[second]) / 3.0)
        else:
            assert x["distribution"] == PAPER_ENERGY[g] and x["mean_rank_distribution"] == PAPER_ENERGY[g]
            assert x["frequency"] == 30.0                            # cot_m rises with f
            assert x["cot_m"] == pytest.approx(1e-3 / 3.0) and x["efficiency"] == pytest.approx(0.15)
            others = {d: v for d, v in FILLER.items() if d not in (PAPER_ENERGY[g], "beam")}
            second = max(others, key=others.get)
            assert x["runner_up"] == second
            assert x["margin"] == pytest.approx((1e-3 / others[second] - 1e-3 / 3.0) / (1e-3 / 3.0))
        assert x["candidates"] == 8


def test_beam_competes_only_when_asked():
    qs, qe = table3_design()
    rows = make_rows(qs, qe)
    out = mr.guidelines(rows, candidates=mr.CANDIDATES + ("beam",))
    assert {x["distribution"] for x in out} == {"beam"}


def test_ties_break_on_the_second_index():
    rows = make_rows(lambda g, d, f: 1.0, geometries=GEOS[:1])
    a, b = find(rows, "cylindrical", "uniform", 90.0), find(rows, "cylindrical", "exponential a=2", 90.0)
    for r in (a, b):
        r.update(vx=1.0, cot_m=1e-6)
    a.update(fx=1.0, efficiency=0.1)
    b.update(fx=2.0, efficiency=0.2)
    s, e = mr.guidelines(rows)
    assert s["distribution"] == "exponential a=2" and s["margin"] == 0.0
    assert e["distribution"] == "exponential a=2" and e["runner_up"] == "uniform"


def test_mean_rank_reads_every_frequency():
    # "descending linear" has one huge point at 90 Hz and is last elsewhere; "uniform" is first at
    # 30-70 Hz and second at 90: the priority rule picks the first, the mean rank the second
    def qs(g, d, f):
        if d == "descending linear":
            return 50.0 if f == 90.0 else 0.1
        return 5.0 if d == "uniform" else 1.0 + 0.1 * ALL.index(d)

    s, _ = mr.guidelines(make_rows(qs, geometries=GEOS[:1]))
    assert s["distribution"] == "descending linear" and s["mean_rank_distribution"] == "uniform"
    assert s["mean_rank"] == pytest.approx((1 + 1 + 1 + 2) / 4) and s["mean_rank_frequencies"] == 4


def test_infinite_cost_of_transport_never_wins(tmp_path):
    qs, qe = table3_design()
    rows = make_rows(qs, qe, geometries=GEOS[:1])
    for f in FREQS[:2]:   # a tail that swims backwards at low f: the best efficiency, no finite cot_m
        find(rows, "cylindrical", "uniform", f).update(vx=-1e-3, efficiency=10.0, cot_m=math.inf)
    got = mr.read_results(write_csv(tmp_path / "r.csv", rows))
    s, e = mr.guidelines(got)
    assert e["distribution"] == "exponential a=3" and e["mean_rank_distribution"] == "exponential a=3"
    assert e["runner_up"] != "uniform"
    assert s["distribution"] == "descending linear"
    t1d = by_id(mr.trends(got))["T1d"]   # cot_m goes from "does not advance" to finite: not worse
    assert {"case": "cylindrical, uniform", "agree": False} in t1d["cases"]
    assert t1d["verdict"] == f"partly ({t1d['total'] - 1}/{t1d['total']})"
    assert "| cylindrical | efficiency and CoT_m | exponential a=3 |" in mr.report_text(got)


def test_compare_guidelines_against_the_papers_names(tmp_path):
    qs, qe = table3_design()
    cmp = mr.compare_guidelines(mr.guidelines(make_rows(qs, qe)))
    assert len(cmp) == 8 and all(c["agree"] is True and c["mean_rank_agree"] is True for c in cmp)
    cyl = cmp[0]
    assert cyl["paper_vx_mm_s"] == 28.83 and cyl["paper_fx_n"] == 0.64
    assert cyl["ours_vx_mm_s"] == pytest.approx(0.9)
    # the cylindrical speed winner moved to uniform: exactly that row disagrees
    speed = dict(PAPER_SPEED, cylindrical="uniform")
    cmp = mr.compare_guidelines(mr.guidelines(make_rows(*table3_design(speed=speed))))
    assert [c["agree"] for c in cmp] == [False] + [True] * 7
    assert cmp[0]["ours"] == "uniform" and cmp[0]["paper"] == "descending linear"
    # the paper's own spellings (Table 3: "Logarithmic descending", "Exponential with a = 1")
    paper = tmp_path / "paper.csv"
    paper.write_text("# Table 3\ngeometry,objective,recommended_distribution,vx_mm_s,fx_n,efficiency,cotm_w_m\n"
                     "Conical,speed_and_force,Logarithmic descending,28.74,0.63,,\n"
                     "conical,efficiency_and_cotm,Exponential with a = 1,,,2.47,2.07\n")
    ours = [x for x in mr.guidelines(make_rows(qs, qe)) if x["geometry"] == "conical"]
    cmp = mr.compare_guidelines(ours, paper)
    assert [c["agree"] for c in cmp] == [True, True]
    assert [c["paper"] for c in cmp] == ["descending logarithmic", "exponential a=1"]


def test_normalise_names():
    assert mr.normalise_distribution("descending_linear") == "descending linear"
    assert mr.normalise_distribution("Linear ascending") == "ascending linear"
    assert mr.normalise_distribution("k uniform") == "uniform"
    assert mr.normalise_distribution("exponential with a=2") == "exponential a=2"
    assert mr.normalise_geometry("planar") == "flat"
    assert mr.normalise_geometry("conical-with-sphere") == "conical_with_sphere"
    with pytest.raises(InputError, match="exponential a=7"):
        mr.normalise_distribution("exponential a=7")
    with pytest.raises(InputError, match="swimmer.geometry"):
        mr.normalise_geometry("spiral")


# ------------------------------------------------------------------- ranks, ties, the tolerance
def test_rank_scores_share_ranks_on_exact_ties_whatever_the_order():
    vals = {"a": 1.0, "b": 2.0, "c": 2.0, "d": 0.5}
    for order in (vals, dict(reversed(list(vals.items())))):
        r = {x["name"]: x for x in cmp.rank_scores(order)}
        assert (r["b"]["rank"], r["c"]["rank"], r["a"]["rank"], r["d"]["rank"]) == (1, 1, 3, 4)
        assert r["b"]["tied"] and r["c"]["tied"] and not r["a"]["tied"]
        assert r["a"]["shortfall"] == pytest.approx(0.5) and r["d"]["shortfall"] == pytest.approx(0.75)
    # a cost: lower is better; zero, negative or infinite share the last rank with an infinite shortfall
    r = {x["name"]: x for x in cmp.rank_scores({"a": 1.0, "b": math.inf, "c": -1.0, "d": 1.0, "e": 1.5},
                                               higher_is_better=False)}
    assert (r["a"]["rank"], r["d"]["rank"], r["e"]["rank"], r["b"]["rank"], r["c"]["rank"]) == (1, 1, 3, 4, 4)
    assert r["e"]["shortfall"] == pytest.approx(0.5) and math.isinf(r["b"]["shortfall"])


def test_assess_counts_a_pick_within_the_tolerance_as_agreeing():
    vals = {"a": 1.0, "b": 0.995, "c": 0.98, "d": None}
    b = cmp.assess(vals, "b")
    assert (b["rank"], b["agree"], b["n"], b["best"], b["tie"]) == (2, True, 3, ["a"], False)
    assert b["shortfall"] == pytest.approx(0.005) and b["within"] == ["a", "b"]
    c = cmp.assess(vals, "c")
    assert c["rank"] == 3 and c["agree"] is False and c["shortfall"] == pytest.approx(0.02)
    assert cmp.assess(vals, "c", tolerance=0.03)["agree"] is True
    assert cmp.assess(vals, "d")["rank"] is None and cmp.assess(vals, "d")["agree"] is None
    tie = cmp.assess({"x": 3.0, "y": 3.0, "z": 1.0}, "y")
    assert tie["tie"] and tie["best"] == ["x", "y"] and tie["rank"] == 1 and tie["agree"] is True
    cost = cmp.assess({"a": 1.0, "b": 1.009, "c": 1.02}, "b", higher_is_better=False)
    assert cost["agree"] is True and cost["shortfall"] == pytest.approx(0.009)
    with pytest.raises(ValueError):
        cmp.assess(vals, "a", tolerance=-0.1)


def test_relative_scores_average_every_frequency():
    pf = {30.0: {"a": 2.0, "b": 1.0, "c": 1.0}, 90.0: {"a": 4.0, "b": 8.0}}      # c lacks 90 Hz: not scored
    assert cmp.relative_scores(pf) == pytest.approx({"a": (1 + 0.5) / 2, "b": (0.5 + 1) / 2})
    cost = cmp.relative_scores({30.0: {"a": 1.0, "b": 2.0}, 90.0: {"a": math.inf, "b": 4.0}}, False)
    assert cost == pytest.approx({"a": 0.5, "b": (0.5 + 1) / 2})


def _speed_rows(vx90: dict):
    """One tail; every candidate at 1.0 (x f/30) but the given 90 Hz speeds [relative units]."""
    rows = make_rows(lambda g, d, f: 1.0, geometries=GEOS[:1])
    for d, v in vx90.items():
        find(rows, "cylindrical", d, 90.0).update(vx=1e-4 * v, fx=1e-6 * v)
    return rows


def test_table3_reports_exact_ties_and_near_ties_by_the_tolerance():
    # an exact tie (vx and fx) between uniform and the paper's descending linear: a tie, never broken by
    # the candidates' order, and the paper's pick agrees (rank 1)
    rows = _speed_rows({"uniform": 9.0, "descending linear": 9.0})
    (s, _e) = mr.guidelines(rows)
    assert s["tied"] == ["uniform", "descending linear"]
    c = mr.compare_guidelines([s])[0]
    assert (c["paper"], c["paper_rank"], c["agree"], c["paper_shortfall"]) == ("descending linear", 1, True, 0.0)
    assert "uniform = descending linear (tie)" in mr.report_text(rows)
    # 0.5 % behind: rank 2 and agreeing; 2 % behind: rank 2 and not agreeing
    for lag, ok in ((0.995, True), (0.98, False)):
        c = mr.compare_guidelines(mr.guidelines(_speed_rows({"uniform": 9.0, "descending linear": 9.0 * lag}))[:1])[0]
        assert c["paper_rank"] == 2 and c["agree"] is ok and c["paper_shortfall"] == pytest.approx(1 - lag)
        assert c["within"] == (["uniform", "descending linear"] if ok else ["uniform"])


def test_table3_all_frequency_rank_is_not_decided_at_90_hz():
    # uniform is first at 30-70 Hz and 0.5 % behind exponential a=1 at 90 Hz (where the priority rule
    # decides); descending linear (the paper's pick) is second everywhere, 10 % behind
    def qs(g, d, f):
        if d == "uniform":
            return 2.0 if f < 90 else 2.0 * 0.995
        return {"exponential a=1": 1.5 if f < 90 else 2.0, "descending linear": 1.8}.get(d, 1.0)

    rows = make_rows(qs, geometries=GEOS[:1])
    s = mr.guidelines(rows)[0]
    c = mr.compare_guidelines([s])[0]
    assert s["distribution"] == "exponential a=1"
    assert c["paper_rank"] == 3 and c["agree"] is False and c["paper_shortfall"] == pytest.approx(0.1)
    assert list(c["paper_ranks_by_frequency"].values()) == [2, 2, 2, 3]
    assert c["all_f_best"] == ["uniform"] and c["all_f_rank"] == 2 and c["all_f_agree"] is False
    rel = {"uniform": (3 + 0.995) / 4, "descending linear": (3 * 0.9 + 0.9) / 4}
    assert c["all_f_shortfall"] == pytest.approx(1 - rel["descending linear"] / rel["uniform"])


# ---------------------------------------------------------------------------------------- trends
# cases: T1* one per (geometry, distribution) series; T2, T5 per (geometry, f, index); T3, T3b per
# (two geometries, f, index); T4 per (geometry, index); T6 per (f, index); T5b per non-flat geometry
# at the lowest and highest frequency
TOTALS = {"T1": 36, "T1b": 36, "T1c": 36, "T1d": 36, "T2": 64, "T3": 32, "T3b": 32, "T4": 16, "T5": 64,
          "T6": 16, "T5b": 6}


def test_trends_agree_on_data_built_to_agree():
    tr = by_id(mr.trends(make_rows(paperlike)))
    assert set(tr) == set(TOTALS)
    for tid, n in TOTALS.items():
        assert tr[tid]["total"] == n, tid
        if tid != "T5b":
            assert tr[tid]["verdict"] == "agreed", tid
    # the ordering never changes with f, so uniform is never the lowest at 90 Hz: half of T5b
    assert tr["T5b"]["verdict"] == "partly (3/6)"


def test_trends_disagree_on_reversed_data():
    tr = by_id(mr.trends(make_rows(reversed_, power=-1.0)))
    for tid in TOTALS:
        if tid != "T5b":
            assert tr[tid]["verdict"] == "not agreed" and tr[tid]["total"] == TOTALS[tid], tid


def test_cost_of_transport_crossover_t5b():
    # uniform's cot_m is constant in quality; the exponentials beat it at 30 Hz and lose at 90 Hz
    def qe(g, d, f):
        if d in ("exponential a=1", "exponential a=2", "exponential a=3"):
            return {30.0: 3.0, 50.0: 2.5, 70.0: 1.5, 90.0: 1.0}[f] + 0.1 * int(d[-1])
        return 2.0

    tr = by_id(mr.trends(make_rows(paperlike, qe)))
    assert tr["T5b"]["verdict"] == "agreed" and tr["T5b"]["total"] == 6
    # ... which breaks T5's monotone improvement in a for the energy indices at 70 and 90 Hz only
    assert tr["T5"]["agreed"] == 64 - 4 * 2 * 2


def test_partial_trend_counts():
    rows = make_rows(paperlike)
    r50 = find(rows, "conical", "beam", 50.0)
    r50["vx"] = 2 * find(rows, "conical", "beam", 70.0)["vx"]       # one series stops rising
    find(rows, "flat", "ascending linear", 30.0)["fx"] = 1.0          # the worst thrust is no longer ascending
    tr = by_id(mr.trends(rows))
    assert tr["T1"]["verdict"] == "partly (35/36)"
    assert [c["case"] for c in tr["T1"]["cases"] if not c["agree"]] == ["conical, beam"]
    assert tr["T2"]["verdict"] == "agreed"      # ascending logarithmic is still the worst thrust there
    find(rows, "flat", "ascending logarithmic", 30.0)["fx"] = 1.0
    tr = by_id(mr.trends(rows))
    assert tr["T2"]["verdict"] == "partly (63/64)"
    assert [c["case"] for c in tr["T2"]["cases"] if not c["agree"]] == ["flat, 30 Hz, fx"]
    assert mr.verdict(0, 0) == "no data"


# ------------------------------------------------------------------------------------------ drag
def test_drag_comparison_identical_and_reversed_laws():
    same = make_rows(paperlike, drag="stokes") + make_rows(paperlike, drag="rft")
    dc = mr.drag_comparison(same)
    assert dc["compared"] and dc["laws"] == ["stokes", "rft"]
    assert dc["spearman_mean"] == pytest.approx(1.0) and len(dc["spearman"]) == 16
    assert dc["guidelines_same"] == 8 and all(t["same"] for t in dc["trends"])
    flipped = make_rows(paperlike, drag="stokes") + make_rows(reversed_, drag="rft")
    dc = mr.drag_comparison(flipped)
    assert dc["spearman_mean"] == pytest.approx(-1.0)
    assert all(s["rho"] == pytest.approx(-1.0) and s["n"] == 9 for s in dc["spearman"])
    t2 = [t for t in dc["trends"] if t["id"] == "T2"][0]
    assert t2["verdicts"] == {"stokes": "agreed", "rft": "not agreed"} and not t2["same"]
    assert mr.drag_comparison(make_rows(paperlike)) == {"laws": [], "compared": False}
    with pytest.raises(InputError, match="several drag laws"):
        mr.guidelines(same)
    assert len(mr.guidelines(same, drag="rft")) == 8
    with pytest.raises(InputError, match="no successful points under drag law 'viscous'"):
        mr.trends(same, drag="viscous")
    text = mr.report_text(flipped)
    assert "## Drag laws: stokes against rft" in text and "-1.000" in text
    assert "## Table 3 (drag law: stokes)" in text and "## Table 3 (drag law: rft)" in text


# ----------------------------------------------------------------------------------------- plots
def _check_png(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.size > 0 and img.ndim == 3 and float(np.std(img)) > 0
    assert not [n for n in os.listdir(os.path.dirname(path)) if n.startswith(".tmp-")]


def test_fig8_and_heatmaps_write_pngs(tmp_path):
    rows = make_rows(paperlike)
    find(rows, "flat", "uniform", 30.0)["cot_m"] = math.inf
    mp.fig8(rows, tmp_path / "fig8.png")
    _check_png(str(tmp_path / "fig8.png"))
    mp.heatmaps(rows, tmp_path / "h_vx.png")
    _check_png(str(tmp_path / "h_vx.png"))
    one = [r for r in rows if r[mr.GEOMETRY] == "flat"]       # any numeric metric column, here cot_m with an inf
    mp.heatmaps(one, tmp_path / "h_cot.png", index="cot_m")
    _check_png(str(tmp_path / "h_cot.png"))
    with pytest.raises(InputError, match="index: unknown metric 'speed'.*p_elec"):
        mp.heatmaps(rows, tmp_path / "h.png", index="speed")
    assert not (tmp_path / "h.png").exists()
    with pytest.raises(InputError, match="does not exist"):
        mp.fig8(rows, tmp_path / "missing" / "f.png")


# ------------------------------------------------------------------------------------ report, CLI
def test_report_text_sections():
    text = mr.report_text(make_rows(*table3_design()))
    for part in ("## Table 3", "## The paper's trends", "## Failed points", "None.", "**Caveat.**",
                 "Agreement with the paper's Table 3 (its pick within 1 % of our best): 8/8 by the priority "
                 "rule, 8/8 over all frequencies; the paper's pick is our best (or tied for it) in 8/8; "
                 "8/8 by mean rank."):
        assert part in text
    assert "## Drag laws" not in text
    assert "0.64 N of thrust" in text and "rankings and trends, not magnitudes" in text


def test_reproduce_returns_the_report_and_writes_nothing(tmp_path):
    res = write_csv(tmp_path / "r.csv", make_rows(*table3_design()))
    before = sorted(os.listdir(tmp_path))
    rep = mr.reproduce(res)
    assert sorted(os.listdir(tmp_path)) == before
    assert rep.text == mr.report_text(rep.rows) and rep.csv == mr.table_csv(rep.rows)
    assert rep.drag is None and len(rep.rows) == 9 * 4 * 4
    with pytest.raises(InputError, match="no results file"):
        mr.reproduce([])


@pytest.fixture
def no_study(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the sweep must not run when results are given")

    monkeypatch.setattr(cli_ms, "run_study", boom)


def test_cli_with_results(tmp_path, capsys, no_study):
    res = write_csv(tmp_path / "r.csv", make_rows(*table3_design()))
    out, table, plot = tmp_path / "rep.md", tmp_path / "t3.csv", tmp_path / "f8.png"
    rc = main(["reproduce", "microswimmer-guidelines", res, "--out", str(out), "--plot", str(plot)])
    assert rc == 0
    cap = capsys.readouterr()
    printed = cap.out
    assert "# Microswimmer design guidelines" in printed and "wrote" in cap.err
    assert out.read_text(encoding="utf-8").strip() == printed.strip()
    _check_png(str(plot))
    assert main(["reproduce", "microswimmer-guidelines", res, "--out", str(table), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    with open(table, newline="") as fh:
        recs = list(csv.DictReader(fh))
    assert len(recs) == 8 and all(r["agree"] == "True" for r in recs)
    assert recs[0]["distribution"] == "descending linear" and float(recs[0]["frequency_hz"]) == 90.0
    for bad in ("r.json", "report"):                         # refused before anything is read
        assert main(["reproduce", "microswimmer-guidelines", res, "--out", str(tmp_path / bad)]) == 2
        assert "--out" in capsys.readouterr().err and not (tmp_path / bad).exists()


def test_cli_old_spellings_still_work(tmp_path, capsys, no_study):
    res = write_csv(tmp_path / "r.csv", make_rows(*table3_design()))
    out, table = tmp_path / "rep.md", tmp_path / "t3.csv"
    assert main(["reproduce", "microswimmer-guidelines", "--results", res, "--out", str(out),
                 "--csv", str(table)]) == 0
    err = capsys.readouterr().err
    assert "--results is deprecated" in err and "--csv is deprecated" in err
    assert out.read_text(encoding="utf-8").startswith("# Microswimmer design guidelines")
    with open(table, newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 8


def test_cli_runs_the_study_without_results(tmp_path, capsys, monkeypatch):
    res = write_csv(tmp_path / "r.csv", make_rows(*table3_design()))
    calls = []
    monkeypatch.setattr(cli_ms, "run_study", lambda out, workers=1, args=None: calls.append((out, workers)) or res)
    assert main(["reproduce", "microswimmer-guidelines", "--workers", "2"]) == 0
    assert calls == [(cli_ms.DEFAULT_RESULTS, 2)] and "## Table 3" in capsys.readouterr().out
    # an output directory that does not exist is refused before the (long) sweep
    assert main(["reproduce", "microswimmer-guidelines", "--out", str(tmp_path / "no" / "r.md")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert len(calls) == 1


def test_two_drag_law_files_are_compared(tmp_path, capsys):
    # a sweep writes its fixed drag law as no column: LAW=PATH labels each file
    a = write_csv(tmp_path / "stokes.csv", make_rows(paperlike))
    b = write_csv(tmp_path / "rft.csv", make_rows(reversed_))
    table = tmp_path / "t3.csv"
    assert main(["reproduce", "microswimmer-guidelines", f"stokes={a}", f"rft={b}", "--out", str(table)]) == 0
    text = capsys.readouterr().out
    assert "## Drag laws: stokes against rft" in text and "pairs: -1.000" in text
    with open(table, newline="") as fh:
        assert [r["drag"] for r in csv.DictReader(fh)] == ["stokes"] * 8 + ["rft"] * 8
    tagged = make_rows(paperlike, drag="rft", geometries=GEOS[:1])
    path = write_csv(tmp_path / "tagged.csv", tagged)
    assert {r[mr.DRAG] for r in mr.read_results(path, drag="RFT")} == {"rft"}
    with pytest.raises(InputError, match=r"tagged\.csv, row 1: swimmer.drag is 'rft', not 'stokes'"):
        mr.read_results(path, drag="stokes")
