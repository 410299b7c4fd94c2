"""Reporting layer of the microswimmer design study of 002 (Sec. 4-5: Fig. 8, Tables 2 and 3).

The study sweeps four tail geometries x four excitation frequencies x the stiffness distributions of
002 Sec. 4.1 (optionally under two drag laws); the sweep itself lives elsewhere and writes a results
CSV. This module only reads that CSV and compares it with the paper:

- :func:`read_results`: the results CSV, numbers parsed, names normalised;
- :func:`guidelines`: our Table 3, by the paper's priority rule (Sec. 5.2 note 1) and by mean rank;
- :func:`compare_guidelines`: our Table 3 beside the paper's (``prb_swim/data/microswimmer_guidelines.csv``):
  the paper's pick's rank and shortfall from our best, agreeing within :data:`.comparison.TOLERANCE`
  (exact ties reported as ties; :mod:`.comparison`), also over all frequencies;
- :func:`trends`: each trend the paper states (Sec. 4.2-4.4, 5.1) as a count of agreeing cases;
- :func:`drag_comparison`: guidelines, trends and speed rankings under two drag laws;
- :func:`report_text`, :func:`table_csv`, :func:`reproduce`: the report (text and CSV, returned, never
  written: ``prb-swim reproduce microswimmer-guidelines`` writes them). The figures (Fig. 8, heat
  maps) are drawn by :mod:`prb_swim.media.microswimmer_plots` from :class:`ResultsTable`.

Results CSV (``#`` lines are comments): ``point``, the axis columns ``swimmer.geometry``
(cylindrical | conical | conical_with_sphere | flat), ``swimmer.frequency`` [Hz],
``swimmer.distribution`` (:data:`DISTRIBUTIONS`), optionally ``swimmer.drag`` (stokes | rft), the
metrics ``vx`` [m/s] (forward speed), ``fx`` [N] (thrust), ``efficiency`` [-], ``cot_m`` [J/m] (cost of
transport; ``inf`` when vx <= 0), possibly others, then ``error`` (empty if the point succeeded) and
``wall_time`` [s]. Rows with an error are skipped by every analysis and listed in the report.

Rankings and trends are compared with the paper, never magnitudes: its absolute figures are not
self-consistent (:data:`CAVEAT`).
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import DATA_DIR
from prb_swim.core.tables import read_table
from prb_swim.systems.microswimmer import comparison
from prb_swim.systems.microswimmer.text import sperm_lines
from prb_swim.systems.microswimmer.text import failed_lines as _failed_lines
from prb_swim.systems.microswimmer.text import fmt as _fmt
from prb_swim.systems.microswimmer.text import mark as _mark
from prb_swim.systems.microswimmer.text import pct as _pct

__all__ = [
    "GEOMETRY", "FREQUENCY", "DISTRIBUTION", "DRAG", "INDICES", "HIGHER_IS_BETTER", "REQUIRED",
    "GEOMETRIES", "GROUP_1", "EXPONENTIAL", "GROUP_2", "BASELINE", "DISTRIBUTIONS", "CANDIDATES",
    "OBJECTIVES", "DRAG_LAWS", "PAPER_CSV", "CAVEAT", "INDEX_TEXT", "OBJECTIVE_TEXT",
    "normalise_distribution", "normalise_geometry", "read_results", "failed_points", "paper_guidelines",
    "drag_laws", "ResultsTable", "guidelines", "compare_guidelines", "verdict", "trends", "drag_comparison",
    "DECIDING", "sperm_lines", "table_csv", "report_text", "results_source", "Reproduction", "reproduce",
]

GEOMETRY = "swimmer.geometry"
FREQUENCY = "swimmer.frequency"
DISTRIBUTION = "swimmer.distribution"
DRAG = "swimmer.drag"
#: the four performance indices of 002 Sec. 4.1 item 4
INDICES = ("vx", "fx", "efficiency", "cot_m")
#: True where a higher value is better (cot_m: the lowest positive finite value is best)
HIGHER_IS_BETTER = {"vx": True, "fx": True, "efficiency": True, "cot_m": False}
REQUIRED = ("point", GEOMETRY, FREQUENCY, DISTRIBUTION) + INDICES + ("error",)

GEOMETRIES = ("cylindrical", "conical", "conical_with_sphere", "flat")
#: 002 Sec. 4.1 item 3, group 1: uniform and the linear and logarithmic ramps
GROUP_1 = ("uniform", "ascending linear", "descending linear", "ascending logarithmic", "descending logarithmic")
#: 002 eq. 4, group 2 without its reference (uniform)
EXPONENTIAL = ("exponential a=1", "exponential a=2", "exponential a=3")
#: group 2: uniform (the reference) and the descending exponentials
GROUP_2 = ("uniform",) + EXPONENTIAL
#: the as-cast tail's own beam-theory stiffness: an extra baseline, in neither group
BASELINE = "beam"
DISTRIBUTIONS = GROUP_1 + EXPONENTIAL + (BASELINE,)
#: the distributions Table 3 chooses from (group 1 + group 2)
CANDIDATES = GROUP_1 + EXPONENTIAL
OBJECTIVES = ("speed_and_force", "efficiency_and_cotm")
#: the index that decides each objective (002 Sec. 5.2 note 1: speed before force, CoT before efficiency)
DECIDING = {"speed_and_force": "vx", "efficiency_and_cotm": "cot_m"}
DRAG_LAWS = ("stokes", "rft")
PAPER_CSV = os.path.join(DATA_DIR, "microswimmer_guidelines.csv")

#: how the report names each objective and index
OBJECTIVE_TEXT = {"speed_and_force": "speed and force", "efficiency_and_cotm": "efficiency and CoT_m"}
INDEX_TEXT = {"vx": "v_x", "fx": "F_x", "efficiency": "efficiency", "cot_m": "CoT_m"}

# The caveat's figures: 002 Table 3 (cylindrical, descending linear), Sec. 4.1 (mass, length) and the
# silicone oil of its Sec. 3.2.
_PAPER_FX, _PAPER_VX, _TAIL_MASS, _TAIL_LENGTH, _OIL_VISCOSITY = 0.64, 28.83e-3, 0.202e-3, 4.3e-3, 0.0964
_STOKES = 6.0 * math.pi * _OIL_VISCOSITY * _TAIL_LENGTH * _PAPER_VX   # N: a sphere of radius = the tail
CAVEAT = (
    "**Caveat.** The paper's absolute figures are not self-consistent, so this report compares "
    "rankings and trends, not magnitudes; the paper's figures are shown for reference only. Table 3 "
    f"gives {_PAPER_FX} N of thrust from a {_TAIL_MASS * 1e3:.3g} g tail swimming at "
    f"{_PAPER_VX * 1e3:.2f} mm/s, yet the Stokes drag 6 pi mu R v of a sphere as large as the whole "
    f"{_TAIL_LENGTH * 1e3:.1f} mm tail in the paper's silicone oil (mu = {_OIL_VISCOSITY} Pa s) at that "
    f"speed is {_STOKES * 1e3:.2f} mN, about {round(_PAPER_FX / _STOKES, -2):,.0f} times less (and "
    f"{_PAPER_FX} N is some {round(_PAPER_FX / (_TAIL_MASS * 9.81), -1):.0f} times the tail's weight). "
    "Its efficiencies of 2.47 to 15.03 exceed 1 for a ratio of mechanical to electrical power, CoTm is "
    "printed in W/m for an energy per distance (ours is in J/m), and Table 3's CoTm of 0.64 (cylindrical, "
    "exponential a = 3) is below the 1.82 that Table 2 gives as the best of either group.")


# ------------------------------------------------------------------------------------------ names
def normalise_distribution(name) -> str:
    """The canonical label (one of :data:`DISTRIBUTIONS`) of a stiffness distribution name as the
    paper or a sweep may spell it: "Logarithmic descending" -> "descending logarithmic",
    "Exponential with a = 3" -> "exponential a=3", "k uniform" -> "uniform", "descending_linear".
    InputError naming ``swimmer.distribution`` for an unknown name."""
    s = re.sub(r"[\s_\-]+", " ", str(name).strip().lower())
    s = re.sub(r"^k\s+", "", s)
    label = None
    if s.startswith("exp"):
        m = re.search(r"a\s*=?\s*(\d+(?:\.\d*)?)", s) or re.search(r"(\d+(?:\.\d*)?)", s)
        if m:
            label = f"exponential a={float(m.group(1)):g}"
    else:
        words = set(s.split())
        direction = ("ascending" if words & {"ascending", "increasing"} else
                     "descending" if words & {"descending", "decreasing"} else None)
        kind = ("linear" if "linear" in words else
                "logarithmic" if words & {"logarithmic", "log"} else None)
        if direction and kind:
            label = f"{direction} {kind}"
        elif words & {"uniform", "constant"}:
            label = "uniform"
        elif "beam" in words or s in ("as cast", "as-cast"):
            label = "beam"
    if label not in DISTRIBUTIONS:
        raise InputError(f"{DISTRIBUTION}: unknown distribution {str(name)!r} (one of {', '.join(DISTRIBUTIONS)})")
    return label


def normalise_geometry(name) -> str:
    """The canonical label (one of :data:`GEOMETRIES`) of a tail geometry: "Conical with spherical
    mass" -> "conical_with_sphere", "planar" -> "flat". InputError naming ``swimmer.geometry``."""
    s = re.sub(r"[\s\-]+", "_", str(name).strip().lower())
    words = set(s.split("_"))
    label = None
    if words & {"conical", "cone"}:
        label = "conical_with_sphere" if words & {"sphere", "spherical", "ball", "mass"} else "conical"
    elif words & {"cylindrical", "cylinder"}:
        label = "cylindrical"
    elif words & {"flat", "planar", "plane", "rectangular"}:
        label = "flat"
    if label is None:
        raise InputError(f"{GEOMETRY}: unknown geometry {str(name)!r} (one of {', '.join(GEOMETRIES)})")
    return label


# ------------------------------------------------------------------------------------------ input
def _number(raw: str) -> float:
    return float(raw.strip())


def read_results(path, drag=None) -> list[dict]:
    """Read the sweep's results CSV (through :func:`prb_swim.core.tables.read_table`).

    Returns one dict per data row, keyed by the CSV's column names: ``point`` (int where it is one),
    ``swimmer.geometry`` and ``swimmer.distribution`` normalised (:func:`normalise_geometry`,
    :func:`normalise_distribution`), ``swimmer.frequency`` [Hz] float, ``swimmer.drag`` lower-case
    or None, the metrics float (``inf``/``nan`` allowed; None where a failed row left them empty),
    ``error`` str ("" if the point succeeded), ``wall_time`` [s] float or None; other columns float
    where they parse, else their text. Rows whose every cell is empty are skipped. ``drag``: the drag
    law of a file without a ``swimmer.drag`` column (a sweep writes its fixed values as no column),
    set on every row; a file whose own column names another law is refused.

    Raises InputError naming the file (and data row, 1-based) for a missing or empty file, a missing
    column, an unknown geometry or distribution, a bad frequency, or a successful row whose metric is
    not a number.
    """
    path = os.fspath(path)
    table = read_table(path, required=REQUIRED, min_rows=0, what="results file")
    rows = []
    for n, raw in enumerate(table.rows, start=1):
        if not any(raw.values()):
            continue
        failed = bool(raw["error"])
        row = {}
        try:
            for col, v in raw.items():
                row[col] = _parse_field(col, v, failed)
        except InputError as exc:
            raise InputError(f"{path}, row {n}: {exc}") from None
        if drag is not None:
            law = str(drag).strip().lower()
            if row.get(DRAG) not in (None, law):
                raise InputError(f"{path}, row {n}: {DRAG} is {row[DRAG]!r}, not {law!r}")
            row[DRAG] = law
        rows.append(row)
    if not rows:
        raise InputError(f"{path}: no result rows")
    return rows


def _parse_field(col: str, v: str, failed: bool):
    if col == "point":
        return int(v) if re.fullmatch(r"[+-]?\d+", v) else v
    if col == GEOMETRY:
        return normalise_geometry(v)
    if col == DISTRIBUTION:
        return normalise_distribution(v)
    if col == FREQUENCY:
        try:
            f = _number(v)
        except ValueError:
            raise InputError(f"{FREQUENCY}: not a number: {v!r}") from None
        if not (math.isfinite(f) and f > 0):
            raise InputError(f"{FREQUENCY}: must be a positive frequency [Hz], got {v!r}")
        return f
    if col == DRAG:
        return v.lower() or None
    if col == "error":
        return v
    if col in INDICES or col == "wall_time":
        if not v and (failed or col == "wall_time"):
            return None
        try:
            return _number(v)
        except ValueError:
            if failed:
                return None
            raise InputError(f"{col}: not a number: {v!r}") from None
    if not v:
        return None
    try:
        return _number(v)
    except ValueError:
        return v


def failed_points(rows) -> list[dict]:
    """The rows whose ``error`` is non-empty (the sweep's failed points), in file order."""
    return [r for r in rows if r.get("error")]


def paper_guidelines(paper_csv=PAPER_CSV) -> dict:
    """002 Table 3 from ``paper_csv``: {(geometry, objective): {"distribution", "vx_mm_s", "fx_n",
    "efficiency", "cotm_w_m"}} (figures as printed, None where the table gives none)."""
    paper_csv = os.fspath(paper_csv)
    need = ("geometry", "objective", "recommended_distribution")
    recs = read_table(paper_csv, required=need, what="guidelines file").rows
    out = {}
    for i, r in enumerate(recs, 1):
        try:
            key = (normalise_geometry(r["geometry"]), r["objective"].strip())
            entry = {"distribution": normalise_distribution(r["recommended_distribution"])}
            for c in ("vx_mm_s", "fx_n", "efficiency", "cotm_w_m"):
                v = r.get(c) or ""
                entry[c] = float(v) if v else None
        except (InputError, ValueError) as exc:
            raise InputError(f"{paper_csv}: data row {i}: {exc}") from None
        if key[1] not in OBJECTIVES:
            raise InputError(f"{paper_csv}: data row {i}: unknown objective {key[1]!r} "
                             f"(one of {', '.join(OBJECTIVES)})")
        out[key] = entry
    return out


# ------------------------------------------------------------------------------------------ table
def drag_laws(rows) -> list:
    """The drag laws of ``rows`` (None dropped), stokes and rft first."""
    found = {r.get(DRAG) for r in rows} - {None, ""}
    return [d for d in DRAG_LAWS if d in found] + sorted(found - set(DRAG_LAWS))


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


class ResultsTable:
    """The successful points of one drag law, indexed by (geometry, distribution, frequency).

    ``rows``: :func:`read_results` rows (failed ones are dropped); ``drag``: the drag law (needed
    when the rows hold several). ``geometries``, ``distributions`` (in :data:`GEOMETRIES` /
    :data:`DISTRIBUTIONS` order) and ``frequencies`` [Hz] (ascending) are those present; ``cells``
    maps (geometry, distribution, frequency) to its row."""

    def __init__(self, rows, drag=None):
        ok = [r for r in rows if not r.get("error")]
        laws = drag_laws(ok)
        if drag is None:
            if len(laws) > 1:
                raise InputError(f"{DRAG}: the results hold several drag laws ({', '.join(laws)}); choose one")
        else:
            drag = str(drag).strip().lower()
            if not laws and ok:
                raise InputError(f"{DRAG}: the results name no drag law; leave the drag law unset")
            ok = [r for r in ok if r.get(DRAG) == drag]
            if not ok and laws:
                raise InputError(f"{DRAG}: no successful points under drag law {drag!r} "
                                 f"(the results hold {', '.join(laws)})")
        self.drag = drag if drag is not None else (laws[0] if laws else None)
        self.cells = {}
        for r in ok:
            key = (normalise_geometry(r[GEOMETRY]), normalise_distribution(r[DISTRIBUTION]), float(r[FREQUENCY]))
            if key in self.cells:
                raise InputError(f"point {r.get('point')}: duplicates point {self.cells[key].get('point')} "
                                 f"({key[0]}, {key[1]}, {key[2]:g} Hz)")
            self.cells[key] = r
        present = {k[0] for k in self.cells}
        self.geometries = [g for g in GEOMETRIES if g in present]
        present = {k[1] for k in self.cells}
        self.distributions = [d for d in DISTRIBUTIONS if d in present]
        self.frequencies = sorted({k[2] for k in self.cells})

    def row(self, g, d, f):
        return self.cells.get((g, d, f))

    def value(self, g, d, f, index):
        """The raw value of ``index`` at a point; None if the point or the value is missing (or NaN)."""
        r = self.cells.get((g, d, f))
        v = None if r is None else r.get(index)
        if not isinstance(v, (int, float)) or math.isnan(v):
            return None
        return float(v)

    def score(self, g, d, f, index):
        """``index`` oriented so that higher is better; None if missing. cot_m: -cot_m, and -inf where
        cot_m is not positive and finite (the swimmer does not advance: the worst)."""
        v = self.value(g, d, f, index)
        if v is None or HIGHER_IS_BETTER.get(index, True):
            return v
        return -v if (math.isfinite(v) and v > 0) else -math.inf

    def best(self, g, dists, index, f=None):
        """The best score of ``index`` among ``dists`` at frequency ``f`` (all frequencies if None)."""
        fs = self.frequencies if f is None else [f]
        s = [x for d in dists for q in fs if (x := self.score(g, d, q, index)) is not None]
        return max(s) if s else None


# ------------------------------------------------------------------------------------- guidelines
def _objective_key(row, objective):
    """Sort key (larger is better) of a point for ``objective``; None if the point is not eligible."""
    def num(v):
        return float(v) if _finite(v) else -math.inf

    if objective == "speed_and_force":
        vx = row.get("vx")
        return (float(vx), num(row.get("fx"))) if _finite(vx) else None
    c = row.get("cot_m")
    if not (_finite(c) and c > 0):
        return None
    return (-float(c), num(row.get("efficiency")))


def _candidate_list(candidates) -> list:
    out = []
    for c in candidates:
        d = normalise_distribution(c)
        if d not in out:
            out.append(d)
    return out


def guidelines(rows, drag=None, candidates=CANDIDATES) -> list[dict]:
    """Our 002 Table 3: for each geometry and objective, the recommended stiffness distribution.

    Priority rule (002 Sec. 5.2 note 1): ``speed_and_force`` -> the distribution of the point with the
    highest vx [m/s] over all frequencies (tie: higher fx); ``efficiency_and_cotm`` -> the point with
    the lowest positive finite cot_m [J/m] (tie: higher efficiency). A more robust reading is given
    too: the distribution with the best mean rank over the frequencies (rank 1 best, ties averaged;
    for cot_m a non-positive or infinite value ranks last). Only distributions with a result at as many
    frequencies as the best-covered one compete there, so a failed point cannot help a distribution.

    ``rows``: :func:`read_results` rows (failed ones are skipped); ``drag``: the drag law to use
    (needed when the rows hold several); ``candidates``: the distributions to choose from
    (default :data:`CANDIDATES`: groups 1 and 2, without "beam").

    Returns one dict per (geometry, objective), geometries in :data:`GEOMETRIES` order: geometry,
    objective, drag, distribution (None if no point is eligible), frequency [Hz], point, vx [m/s],
    fx [N], efficiency [-], cot_m [J/m] of the winning point; runner_up (the best other distribution),
    runner_up_frequency, margin (relative difference of the deciding index: (vx_best - vx_2)/|vx_best|
    or (cot_2 - cot_best)/cot_best); mean_rank_distribution, mean_rank, mean_rank_frequencies;
    candidates (how many distributions had an eligible point).
    """
    t = ResultsTable(rows, drag)
    cands = _candidate_list(candidates)
    return [_guideline(t, g, obj, cands) for g in t.geometries for obj in OBJECTIVES]


def _guideline(t: ResultsTable, g: str, objective: str, cands: list) -> dict:
    best = {}
    for d in cands:
        for f in t.frequencies:
            r = t.row(g, d, f)
            k = None if r is None else _objective_key(r, objective)
            if k is not None and (d not in best or k > best[d][0]):
                best[d] = (k, f, r)
    order = sorted(best, key=lambda d: best[d][0], reverse=True)   # equal keys: reported in "tied"
    index = DECIDING[objective]
    out = {"geometry": g, "objective": objective, "drag": t.drag, "distribution": None, "frequency": None,
           "point": None, "vx": None, "fx": None, "efficiency": None, "cot_m": None, "runner_up": None,
           "runner_up_frequency": None, "margin": None, "candidates": len(order), "tied": [],
           "scores": {d: t.value(g, d, best[d][1], index) for d in order},
           "per_frequency": {f: {d: v for d in cands if (v := t.value(g, d, f, index)) is not None}
                             for f in t.frequencies}}
    if order:
        _, f, r = best[order[0]]
        out.update(distribution=order[0], frequency=f, point=r.get("point"),
                   tied=[d for d in order if best[d][0] == best[order[0]][0]],
                   **{i: t.value(g, order[0], f, i) for i in INDICES})
    if len(order) > 1:
        _, f2, r2 = best[order[1]]
        out.update(runner_up=order[1], runner_up_frequency=f2)
        if objective == "speed_and_force":
            a, b = out["vx"], float(r2["vx"])
            out["margin"] = (a - b) / abs(a) if a != 0 else math.nan
        else:
            a, b = out["cot_m"], float(r2["cot_m"])
            out["margin"] = (b - a) / a
    out.update(_mean_rank(t, g, objective, cands, order))
    return out


def _mean_rank(t: ResultsTable, g: str, objective: str, cands: list, priority: list) -> dict:
    from scipy.stats import rankdata   # imported when used (~0.6 s)
    ranks = {d: [] for d in cands}
    for f in t.frequencies:
        names, vals = [], []
        for d in cands:
            if objective == "speed_and_force":
                v = t.value(g, d, f, "vx")
                v = None if v is None else -v
            else:
                v = t.value(g, d, f, "cot_m")
                if v is not None and not (math.isfinite(v) and v > 0):
                    v = math.inf
            if v is not None:
                names.append(d)
                vals.append(v)
        if names:
            for d, r in zip(names, rankdata(vals)):
                ranks[d].append(float(r))
    full = max((len(v) for v in ranks.values()), default=0)
    if full == 0:
        return {"mean_rank_distribution": None, "mean_rank": None, "mean_rank_frequencies": 0}
    means = {d: float(np.mean(v)) for d, v in ranks.items() if len(v) == full}
    pos = {d: i for i, d in enumerate(priority)}
    win = min(means, key=lambda d: (means[d], pos.get(d, len(pos)), cands.index(d)))
    return {"mean_rank_distribution": win, "mean_rank": means[win], "mean_rank_frequencies": full}


def compare_guidelines(ours, paper_csv=PAPER_CSV, tolerance=comparison.TOLERANCE) -> list[dict]:
    """Our Table 3 (:func:`guidelines`) beside the paper's, one dict per row of ``ours``: geometry,
    objective, drag, ours (our distribution; the first of ``tied`` when several tie exactly), tied,
    mean_rank (our mean-rank winner), paper (the paper's, normalised); the paper's pick among ours by
    the priority rule (its best point over the frequencies, judged on the deciding index vx or
    cot_m): paper_rank, paper_of (candidates ranked), paper_shortfall [-] (from our best), within
    (the candidates within ``tolerance``) and agree (the pick within ``tolerance`` of our best; None
    if either side has no recommendation or the pick has no result); the same over all frequencies
    (each distribution's deciding index relative to the best at each frequency, averaged:
    :func:`comparison.relative_scores`): all_f_best, all_f_rank, all_f_shortfall, all_f_agree, and
    paper_ranks_by_frequency {f: rank}; mean_rank_agree (names equal); our figures ours_frequency
    [Hz], ours_vx_mm_s, ours_fx_n, ours_efficiency, ours_cot_m_j_m, runner_up, margin; the paper's as
    printed: paper_vx_mm_s, paper_fx_n, paper_efficiency, paper_cotm_w_m (its CoTm unit)."""
    paper = paper_guidelines(paper_csv)
    out = []
    for o in ours:
        p = paper.get((o["geometry"], o["objective"]), {})
        pd = p.get("distribution")
        mine, mr = o.get("distribution"), o.get("mean_rank_distribution")
        vx = o.get("vx")
        hib = HIGHER_IS_BETTER[DECIDING[o["objective"]]]
        a = comparison.assess(o.get("scores", {}), pd, hib, tolerance)
        pf = o.get("per_frequency", {})
        rel = comparison.relative_scores(pf, hib)
        b = comparison.assess(rel, pd, True, tolerance)
        by_f = {f: next((r["rank"] for r in comparison.rank_scores(v, hib) if r["name"] == pd), None)
                for f, v in pf.items()}
        out.append({
            "geometry": o["geometry"], "objective": o["objective"], "drag": o.get("drag"),
            "ours": mine, "tied": list(o.get("tied") or ([mine] if mine else [])), "mean_rank": mr, "paper": pd,
            "paper_rank": a["rank"], "paper_of": a["n"], "paper_shortfall": a["shortfall"], "within": a["within"],
            "agree": None if mine is None or pd is None else a["agree"],
            "all_f_best": b["best"], "all_f_rank": b["rank"], "all_f_shortfall": b["shortfall"],
            "all_f_agree": None if not rel or pd is None else b["agree"], "paper_ranks_by_frequency": by_f,
            "tolerance": tolerance,
            "mean_rank_agree": None if mr is None or pd is None else mr == pd,
            "ours_frequency": o.get("frequency"), "ours_vx_mm_s": None if vx is None else vx * 1e3,
            "ours_fx_n": o.get("fx"), "ours_efficiency": o.get("efficiency"), "ours_cot_m_j_m": o.get("cot_m"),
            "runner_up": o.get("runner_up"), "margin": o.get("margin"),
            "paper_vx_mm_s": p.get("vx_mm_s"), "paper_fx_n": p.get("fx_n"),
            "paper_efficiency": p.get("efficiency"), "paper_cotm_w_m": p.get("cotm_w_m")})
    return out


# ----------------------------------------------------------------------------------------- trends
def _with_count(verdict_text: str, count: str) -> str:
    """The verdict with its k/n count, once ("partly (3/6)" already carries it)."""
    return verdict_text if f"({count})" in verdict_text else f"{verdict_text} ({count})"


def verdict(agreed: int, total: int) -> str:
    """"agreed" (all cases), "not agreed" (none), "partly (k/n)", or "no data" (no case)."""
    if total == 0:
        return "no data"
    if agreed == total:
        return "agreed"
    if agreed == 0:
        return "not agreed"
    return f"partly ({agreed}/{total})"


def _trend(tid: str, statement: str, source: str, cases: list) -> dict:
    agreed = sum(1 for _, ok in cases if ok)
    return {"id": tid, "statement": statement, "source": source, "agreed": agreed, "total": len(cases),
            "verdict": verdict(agreed, len(cases)),
            "cases": [{"case": c, "agree": bool(ok)} for c, ok in cases]}


def _monotone(seq, increasing: bool) -> bool:
    pairs = list(zip(seq, seq[1:]))
    return all(b > a for a, b in pairs) if increasing else all(b < a for a, b in pairs)


def _t1(t: ResultsTable, tid: str, index: str, better_with_f: bool, statement: str) -> dict:
    cases = []
    for g in t.geometries:
        for d in t.distributions:
            seq = [s for f in t.frequencies if (s := t.score(g, d, f, index)) is not None]
            if len(seq) >= 2 and any(math.isfinite(s) for s in seq):
                cases.append((f"{g}, {d}", _monotone(seq, better_with_f)))
    return _trend(tid, statement, "Sec. 4.2, Fig. 8(a)", cases)


def _group_extreme(t: ResultsTable, tid, statement, source, geometries, want, worst: bool) -> dict:
    """Cases (geometry, frequency, index): is the worst (best) group-1 score one of ``want``?"""
    cases = []
    for g in geometries:
        if g not in t.geometries:
            continue
        for f in t.frequencies:
            for index in INDICES:
                s = {d: x for d in GROUP_1 if (x := t.score(g, d, f, index)) is not None}
                mine = [x for d, x in s.items() if d in want]
                rest = [x for d, x in s.items() if d not in want]
                if mine and rest:
                    ok = min(mine) <= min(rest) if worst else max(mine) >= max(rest)
                    cases.append((f"{g}, {f:g} Hz, {index}", ok))
    return _trend(tid, statement, source, cases)


def trends(rows, drag=None) -> list[dict]:
    """Each trend 002 states, as a count of agreeing cases in our results (one drag law).

    - T1/T1b/T1c/T1d (Sec. 4.2): vx rises, fx rises, efficiency falls, cot_m rises (worsens) strictly
      with frequency, over every (geometry, distribution) series;
    - T2 (Sec. 4.3): in group 1 the worst value is an ascending distribution, per (geometry,
      frequency, index); T3: for the cylindrical and conical tails the best group-1 value is a
      descending one; T3b: for the conical-with-sphere and flat tails it is the uniform one;
    - T4 (Sec. 5.1, Table 2): per geometry and index, the best exponential (group 2) value over all
      frequencies is at least as good as the best group-1 value (Table 2's efficiencies tie);
    - T5 (Sec. 4.3): along uniform, a=1, a=2, a=3 every index improves strictly, per (geometry,
      frequency, index); T5b: its exception (Fig. 8(d)): at the lowest frequency an exponential has a
      lower cot_m than uniform, at the highest uniform has the lowest cot_m of group 2 (all
      geometries but flat);
    - T6 (Sec. 4.4): under uniform k the flat and conical-with-sphere tails beat the other two, per
      (frequency, index).

    "Better" follows :data:`HIGHER_IS_BETTER`; a non-positive or infinite cot_m is the worst.
    Returns dicts: id, statement, source, agreed, total, verdict (:func:`verdict`), cases
    (list of {"case", "agree"}).
    """
    t = ResultsTable(rows, drag)
    out = [
        _t1(t, "T1", "vx", True, "higher frequency -> more speed (v_x rises with f)"),
        _t1(t, "T1b", "fx", True, "higher frequency -> more thrust (F_x rises with f)"),
        _t1(t, "T1c", "efficiency", False, "higher frequency -> less efficiency"),
        _t1(t, "T1d", "cot_m", False, "higher frequency -> worse (higher) CoT_m"),
        _group_extreme(t, "T2", "ascending stiffness is the worst of group 1", "Sec. 4.3",
                       GEOMETRIES, ("ascending linear", "ascending logarithmic"), worst=True),
        _group_extreme(t, "T3", "descending stiffness is the best of group 1 for the cylindrical and conical tails",
                       "Sec. 4.3, Fig. 8(b)", ("cylindrical", "conical"),
                       ("descending linear", "descending logarithmic"), worst=False),
        _group_extreme(t, "T3b", "uniform stiffness is the best of group 1 for the conical-with-sphere and flat tails",
                       "Sec. 4.3, Fig. 8(c)", ("conical_with_sphere", "flat"), ("uniform",), worst=False),
    ]
    cases = []
    for g in t.geometries:
        for index in INDICES:
            a, b = t.best(g, EXPONENTIAL, index), t.best(g, GROUP_1, index)
            if a is not None and b is not None:
                cases.append((f"{g}, {index}", a >= b))
    out.append(_trend("T4", "group 2 (exponential) outperforms group 1", "Sec. 5.1, Table 2", cases))
    cases = []
    for g in t.geometries:
        for f in t.frequencies:
            for index in INDICES:
                seq = [s for d in GROUP_2 if (s := t.score(g, d, f, index)) is not None]
                if len(seq) >= 2:
                    cases.append((f"{g}, {f:g} Hz, {index}", _monotone(seq, True)))
    out.append(_trend("T5", "more non-uniformity (higher a) -> better, in every index", "Sec. 4.3", cases))
    cases = []
    if len(t.frequencies) >= 2:
        lo, hi = t.frequencies[0], t.frequencies[-1]
        for g in t.geometries:
            if g == "flat":
                continue
            u_lo, e_lo = t.score(g, "uniform", lo, "cot_m"), t.best(g, EXPONENTIAL, "cot_m", lo)
            if u_lo is not None and e_lo is not None:
                cases.append((f"{g}, {lo:g} Hz: an exponential below uniform", e_lo > u_lo))
            u_hi, e_hi = t.score(g, "uniform", hi, "cot_m"), t.best(g, EXPONENTIAL, "cot_m", hi)
            if u_hi is not None and e_hi is not None:
                cases.append((f"{g}, {hi:g} Hz: uniform the lowest", u_hi > e_hi))
    out.append(_trend("T5b", "CoT_m: exponential below uniform at low f, uniform lowest at high f (not flat)",
                      "Sec. 4.3, Fig. 8(d)", cases))
    cases = []
    top = ("flat", "conical_with_sphere")
    for f in t.frequencies:
        for index in INDICES:
            s = {g: x for g in t.geometries if (x := t.score(g, "uniform", f, index)) is not None}
            mine = [x for g, x in s.items() if g in top]
            rest = [x for g, x in s.items() if g not in top]
            if mine and rest:
                cases.append((f"{f:g} Hz, {index}", min(mine) > max(rest)))
    out.append(_trend("T6", "flat and conical-with-sphere are the best geometries under uniform k", "Sec. 4.4", cases))
    return out


# ------------------------------------------------------------------------------------------- drag
def drag_comparison(rows) -> dict:
    """Guidelines, trends and speed rankings under the first two drag laws of ``rows`` (stokes, rft).

    Returns {"laws": [a, b], "compared": bool} and, when two laws are present: "guidelines" (per
    geometry and objective: distributions {law: label}, same), "guidelines_same" (count),
    "trends" (per trend: verdicts {law: verdict}, agreed {law: "k/n"}, same), "spearman" (per
    geometry and frequency with at least three distributions whose vx is finite under both laws:
    geometry, frequency [Hz], n, rho: scipy.stats.spearmanr of the two vx rankings; pairs where either
    ranking is constant are left out) and "spearman_mean" (their mean; NaN if none).
    """
    from scipy.stats import spearmanr   # imported when used (~0.6 s)
    laws = drag_laws([r for r in rows if not r.get("error")])
    if len(laws) < 2:
        return {"laws": laws, "compared": False}
    a, b = laws[:2]
    ga = {(x["geometry"], x["objective"]): x for x in guidelines(rows, a)}
    gb = {(x["geometry"], x["objective"]): x for x in guidelines(rows, b)}
    gl = []
    for g in GEOMETRIES:
        for obj in OBJECTIVES:
            if (g, obj) in ga or (g, obj) in gb:
                da = ga.get((g, obj), {}).get("distribution")
                db = gb.get((g, obj), {}).get("distribution")
                gl.append({"geometry": g, "objective": obj, "distributions": {a: da, b: db},
                           "same": da is not None and da == db})
    tr = []
    for x, y in zip(trends(rows, a), trends(rows, b)):
        tr.append({"id": x["id"], "statement": x["statement"],
                   "verdicts": {a: x["verdict"], b: y["verdict"]},
                   "agreed": {a: f"{x['agreed']}/{x['total']}", b: f"{y['agreed']}/{y['total']}"},
                   "same": x["verdict"] == y["verdict"]})
    ta, tb = ResultsTable(rows, a), ResultsTable(rows, b)
    sp = []
    for g in GEOMETRIES:
        for f in sorted(set(ta.frequencies) & set(tb.frequencies)):
            pairs = [(va, vb) for d in DISTRIBUTIONS
                     if (va := ta.value(g, d, f, "vx")) is not None and (vb := tb.value(g, d, f, "vx")) is not None
                     and math.isfinite(va) and math.isfinite(vb)]
            if len(pairs) < 3:
                continue
            x, y = np.array(pairs).T
            if np.ptp(x) == 0 or np.ptp(y) == 0:
                continue
            sp.append({"geometry": g, "frequency": f, "n": len(pairs), "rho": float(spearmanr(x, y)[0])})
    return {"laws": [a, b], "compared": True, "guidelines": gl,
            "guidelines_same": sum(1 for x in gl if x["same"]), "trends": tr, "spearman": sp,
            "spearman_mean": float(np.mean([s["rho"] for s in sp])) if sp else math.nan}


# ----------------------------------------------------------------------------------------- report
def _paper_figures(c: dict) -> str:
    if c["objective"] == "speed_and_force":
        if c["paper_vx_mm_s"] is None:
            return "–"
        return f"v_x {_fmt(c['paper_vx_mm_s'], 'g')} mm/s, F_x {_fmt(c['paper_fx_n'], 'g')} N"
    if c["paper_efficiency"] is None:
        return "–"
    return f"eff. {_fmt(c['paper_efficiency'], 'g')}, CoTm {_fmt(c['paper_cotm_w_m'], 'g')} W/m"


def _tied(c) -> str:
    t = c.get("tied") or []
    return " = ".join(t) + " (tie)" if len(t) > 1 else (c["ours"] or "–")


def _table3_lines(cmp: list) -> list:
    tol = cmp[0]["tolerance"] if cmp else comparison.TOLERANCE
    out = ["| geometry | objective | ours | at f [Hz] | v_x [mm/s] | F_x [N] | efficiency | CoT_m [J/m] "
           "| paper | paper's rank | shortfall | agree | all f: rank, shortfall | all f agree | rank at each f "
           "| within tolerance | paper's figures |",
           "|" + "---|" * 17]
    for c in cmp:
        by_f = "/".join("–" if r is None else str(r) for r in c["paper_ranks_by_frequency"].values())
        rank = "–" if c["paper_rank"] is None else f"{c['paper_rank']} of {c['paper_of']}"
        allf = "–" if c["all_f_rank"] is None else f"{c['all_f_rank']}, {_pct(c['all_f_shortfall'])}"
        out.append(f"| {c['geometry'].replace('_', ' ')} | {OBJECTIVE_TEXT[c['objective']]} | {_tied(c)} "
                   f"| {_fmt(c['ours_frequency'], 'g')} | {_fmt(c['ours_vx_mm_s'])} | {_fmt(c['ours_fx_n'])} "
                   f"| {_fmt(c['ours_efficiency'])} | {_fmt(c['ours_cot_m_j_m'])} | {c['paper'] or '–'} "
                   f"| {rank} | {_pct(c['paper_shortfall'])} | {_mark(c['agree'])} | {allf} "
                   f"| {_mark(c['all_f_agree'])} | {by_f or '–'} | {', '.join(c['within']) or '–'} "
                   f"| {_paper_figures(c)} |")
    n = sum(1 for c in cmp if c["agree"] is not None)
    k = sum(1 for c in cmp if c["agree"])
    ka = sum(1 for c in cmp if c["all_f_agree"])
    na = sum(1 for c in cmp if c["all_f_agree"] is not None)
    e = sum(1 for c in cmp if c["paper"] is not None and c["paper"] in c["tied"])
    m = sum(1 for c in cmp if c["mean_rank_agree"])
    nm = sum(1 for c in cmp if c["mean_rank_agree"] is not None)
    out += ["", f"Agreement with the paper's Table 3 (its pick within {100 * tol:g} % of our best): {k}/{n} by the "
                f"priority rule, {ka}/{na} over all frequencies; the paper's pick is our best (or tied for it) in "
                f"{e}/{n}; {m}/{nm} by mean rank."]
    return out


def _trend_lines(tr: list, show: int = 5) -> list:
    out = ["| id | the paper's trend | source | agreed | verdict |", "|---|---|---|---|---|"]
    for x in tr:
        out.append(f"| {x['id']} | {x['statement']} | {x['source']} | {x['agreed']}/{x['total']} | {x['verdict']} |")
    notes = []
    for x in tr:
        if x["verdict"].startswith("partly"):
            against = [c["case"] for c in x["cases"] if not c["agree"]]
            more = f" and {len(against) - show} more" if len(against) > show else ""
            notes.append(f"- {x['id']} against: {'; '.join(against[:show])}{more}")
    return out + ([""] + notes if notes else [])


def table_csv(rows, paper_csv=PAPER_CSV) -> str:
    """Our Table 3 beside the paper's (:func:`compare_guidelines`), every drag law, as CSV text."""
    cols = ("drag", "geometry", "objective", "distribution", "frequency_hz", "vx_m_s", "fx_n", "efficiency",
            "cot_m_j_m", "tied", "runner_up", "margin", "mean_rank_distribution", "mean_rank", "paper_distribution",
            "paper_rank", "paper_shortfall", "agree", "all_f_rank", "all_f_shortfall", "all_f_agree", "tolerance",
            "mean_rank_agree", "paper_vx_mm_s", "paper_fx_n", "paper_efficiency", "paper_cotm_w_m")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    ok = [r for r in rows if not r.get("error")]
    for law in (drag_laws(ok) or [None]):
        ours = guidelines(rows, law)
        for o, c in zip(ours, compare_guidelines(ours, paper_csv)):
            vals = (law, o["geometry"], o["objective"], o["distribution"], o["frequency"], o["vx"], o["fx"],
                    o["efficiency"], o["cot_m"], ";".join(c["tied"]), o["runner_up"], o["margin"],
                    o["mean_rank_distribution"], o["mean_rank"], c["paper"], c["paper_rank"], c["paper_shortfall"],
                    c["agree"], c["all_f_rank"], c["all_f_shortfall"], c["all_f_agree"], c["tolerance"],
                    c["mean_rank_agree"], c["paper_vx_mm_s"], c["paper_fx_n"], c["paper_efficiency"],
                    c["paper_cotm_w_m"])
            w.writerow(["" if v is None else (f"{v:.9g}" if isinstance(v, float) else v) for v in vals])
    return buf.getvalue()


def report_text(rows, paper_csv=PAPER_CSV, sperm=None, optimum=None) -> str:
    """The markdown report: our Table 3 beside the paper's with ranks, shortfalls and agreement marks,
    the trends, the tails' sperm numbers beside the linear-theory optimum (``sperm``, ``optimum``:
    :func:`sperm_lines`; left out when None), the drag-law comparison (when the rows hold two laws),
    the failed points and :data:`CAVEAT`."""
    ok = [r for r in rows if not r.get("error")]
    failed = failed_points(rows)
    laws = drag_laws(ok)
    t_all = [ResultsTable(rows, law) for law in (laws or [None])]
    geos = [g for g in GEOMETRIES if any(g in t.geometries for t in t_all)]
    freqs = sorted({f for t in t_all for f in t.frequencies})
    dists = [d for d in DISTRIBUTIONS if any(d in t.distributions for t in t_all)]
    out = ["# Microswimmer design guidelines: 002 Table 3 from our results", "",
           f"{len(rows)} points: {len(ok)} succeeded, {len(failed)} failed. "
           f"Geometries: {', '.join(geos) or '–'}; frequencies: {', '.join(f'{f:g}' for f in freqs) or '–'} Hz; "
           f"distributions: {', '.join(dists) or '–'}; drag law: {', '.join(laws) or 'one (not named)'}.", "",
           "Priority rule (002 Sec. 5.2 note 1): speed and force -> the point with the highest v_x over all "
           "frequencies (tie: F_x); efficiency and CoT_m -> the lowest positive finite CoT_m (tie: efficiency). "
           "Exact ties are shown as ties (a = b), never broken by list order. Candidates: groups 1 and 2 (not "
           "beam). The paper's pick is ranked among them on the deciding index (v_x or CoT_m) at its best point "
           "(rank 1 = ours; exact ties share a rank) with its shortfall from our best; a row agrees when that "
           f"shortfall is at most {100 * comparison.TOLERANCE:g} %. 'All f' ranks each distribution by its "
           "deciding index relative to the best at each frequency, averaged over the frequencies (the priority "
           "rule alone is decided at one frequency: 90 Hz for speed); 'rank at each f' is the pick's rank "
           "at each frequency, lowest first.", ""]
    for law in (laws or [None]):
        suffix = f" (drag law: {law})" if law else ""
        ours = guidelines(rows, law)
        out += [f"## Table 3{suffix}", ""]
        out += _table3_lines(compare_guidelines(ours, paper_csv)) if ours else ["No successful points."]
        out += ["", f"## The paper's trends{suffix}", ""]
        out += _trend_lines(trends(rows, law))
        out.append("")
    out += sperm_lines(sperm, optimum)
    dc = drag_comparison(rows)
    if dc["compared"]:
        a, b = dc["laws"]
        out += [f"## Drag laws: {a} against {b}", "",
                f"Same guideline under both: {dc['guidelines_same']}/{len(dc['guidelines'])}.", "",
                f"| geometry | objective | {a} | {b} | same |", "|---|---|---|---|---|"]
        for x in dc["guidelines"]:
            out.append(f"| {x['geometry'].replace('_', ' ')} | {OBJECTIVE_TEXT[x['objective']]} "
                       f"| {x['distributions'][a] or '–'} | {x['distributions'][b] or '–'} | {_mark(x['same'])} |")
        out += ["", f"| trend | {a} | {b} | same |", "|---|---|---|---|"]
        for x in dc["trends"]:
            out.append(f"| {x['id']} | {_with_count(x['verdicts'][a], x['agreed'][a])} "
                       f"| {_with_count(x['verdicts'][b], x['agreed'][b])} | {_mark(x['same'])} |")
        sp = dc["spearman"]
        out += ["", f"Spearman rank correlation of the distributions' v_x ranking under {a} and {b}, mean over "
                    f"{len(sp)} (geometry, frequency) pairs: {_fmt(dc['spearman_mean'], '.3f')}"
                    + (f" (range {min(s['rho'] for s in sp):.3f} to {max(s['rho'] for s in sp):.3f})." if sp else "."),
                ""]
    out += ["## Failed points", ""] + _failed_lines(failed) + ["", CAVEAT, ""]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------- reproduce
def results_source(item) -> tuple:
    """(path, drag law or None) of a results argument: ``PATH`` or ``LAW=PATH`` (a path that exists
    is taken as it is, even if it looks like ``LAW=PATH``)."""
    item = os.fspath(item)
    m = re.fullmatch(r"([A-Za-z][\w-]*)=(.+)", item)
    if m and not os.path.exists(item):
        return m.group(2), m.group(1).lower()
    return item, None


@dataclass
class Reproduction:
    """The guideline report of one or more results files: ``rows`` (:func:`read_results` rows of
    every file), ``text`` (:func:`report_text`, markdown), ``csv`` (:func:`table_csv`) and ``drag``
    (the first drag law of the successful rows, the one Fig. 8 shows; None if they name none)."""

    rows: list
    text: str
    csv: str
    drag: str | None


def reproduce(results_path, paper_csv=PAPER_CSV, sperm=None, optimum=None) -> Reproduction:
    """Read ``results_path`` and build the report (:class:`Reproduction`); writes nothing.

    ``results_path``: one results CSV, or a list of them; each may be given as ``LAW=PATH`` to
    label a file without a ``swimmer.drag`` column (``["stokes=a.csv", "rft=b.csv"]`` compares the
    two drag laws). ``sperm``, ``optimum``: the sperm-number section (:func:`report_text`)."""
    items = [results_path] if isinstance(results_path, (str, os.PathLike)) else list(results_path)
    if not items:
        raise InputError("RESULTS: no results file given")
    rows = []
    for item in items:
        path, law = results_source(item)
        rows += read_results(path, drag=law)
    laws = drag_laws([r for r in rows if not r.get("error")])
    return Reproduction(rows=rows, text=report_text(rows, paper_csv, sperm, optimum), csv=table_csv(rows, paper_csv),
                        drag=laws[0] if laws else None)
