"""Fair ranking of candidates for the Table 3 comparison: ranks with ties, shortfalls, a tolerance.

A paper's pick is judged against our results by its *rank* among the candidates and its *shortfall*
from our best (the relative amount by which its deciding index falls short), and counts as agreeing
when that shortfall is within :data:`TOLERANCE`. Exact ties share a rank (competition ranking:
1, 1, 3) and are reported as ties; no list order ever breaks them. Pure functions on
``{candidate: value}`` dicts (no I/O, no simulation).
"""
from __future__ import annotations

import math

__all__ = ["TOLERANCE", "valid", "shortfall", "rank_scores", "assess", "relative_scores"]

#: a paper's pick agrees when it falls short of our best by at most this fraction (1 %)
TOLERANCE = 0.01


def valid(value, higher_is_better: bool = True) -> bool:
    """True for a value that can be ranked on its merit: finite, and positive for a cost (a cost
    that is zero, negative or infinite means the swimmer does not advance: the worst)."""
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return False
    return higher_is_better or value > 0


def shortfall(value, best, higher_is_better: bool = True) -> float:
    """Relative shortfall of ``value`` from ``best`` [-] (0 for the best, > 0 worse): (best - v) / |best|
    when higher is better, (v - best) / |best| for a cost; inf for an invalid value (:func:`valid`)."""
    if not valid(value, higher_is_better):
        return math.inf
    if value == best:
        return 0.0
    if best == 0:
        return math.inf
    d = (best - value) if higher_is_better else (value - best)
    return float(d / abs(best))


def rank_scores(values: dict, higher_is_better: bool = True) -> list[dict]:
    """Rank ``values`` ({name: value}; None entries are left out).

    Returns one dict per ranked name, best first (equal values in the given order, marked as tied):
    name, value, rank (1 + the number of strictly better names; exact ties share it; every invalid
    value shares the last rank), shortfall (:func:`shortfall` from the best valid value), tied (True
    when another name has the same rank)."""
    names = [n for n, v in values.items() if v is not None]
    ok = [values[n] for n in names if valid(values[n], higher_is_better)]
    best = (max(ok) if higher_is_better else min(ok)) if ok else None

    def key(n):
        v = values[n]
        if not valid(v, higher_is_better):
            return math.inf
        return -v if higher_is_better else v

    keys = {n: key(n) for n in names}
    out = []
    for n in sorted(names, key=lambda n: keys[n]):           # sorted() is stable: no reordering of equals
        rank = 1 + sum(1 for m in names if keys[m] < keys[n])
        sf = math.inf if best is None else shortfall(values[n], best, higher_is_better)
        out.append({"name": n, "value": values[n], "rank": rank, "shortfall": sf})
    counts = {}
    for r in out:
        counts[r["rank"]] = counts.get(r["rank"], 0) + 1
    for r in out:
        r["tied"] = counts[r["rank"]] > 1
    return out


def assess(values: dict, pick, higher_is_better: bool = True, tolerance: float = TOLERANCE) -> dict:
    """How ``pick`` fares among ``values`` ({name: value}): pick, n (names ranked), best (the names at
    rank 1: several when tied), tie (len(best) > 1), within (the names within ``tolerance`` of the
    best), rank, shortfall [-] and agree (shortfall <= tolerance) of the pick; rank, shortfall and
    agree are None when the pick has no value."""
    if not (isinstance(tolerance, (int, float)) and tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative fraction, got {tolerance!r}")
    ranked = rank_scores(values, higher_is_better)
    best = [r["name"] for r in ranked if r["rank"] == 1 and math.isfinite(r["shortfall"])]
    out = {"pick": pick, "n": len(ranked), "best": best, "tie": len(best) > 1,
           "within": [r["name"] for r in ranked if r["shortfall"] <= tolerance],
           "rank": None, "shortfall": None, "agree": None}
    for r in ranked:
        if r["name"] == pick:
            out.update(rank=r["rank"], shortfall=r["shortfall"], agree=r["shortfall"] <= tolerance)
    return out


def relative_scores(per_frequency: dict, higher_is_better: bool = True) -> dict:
    """The mean over frequencies of each name's value relative to that frequency's best, in (0, 1]
    (1 = best at every frequency): ``per_frequency`` is {frequency: {name: value}}. For a cost the
    relative value is best / value; an invalid value (:func:`valid`) scores 0. Only names with a
    value at every frequency are scored (a missing point cannot help a name)."""
    freqs = list(per_frequency)
    if not freqs:
        return {}
    common = [n for n in per_frequency[freqs[0]] if all(per_frequency[f].get(n) is not None for f in freqs)]
    acc = {n: 0.0 for n in common}
    for f in freqs:
        vals = per_frequency[f]
        ok = [vals[n] for n in common if valid(vals[n], higher_is_better)]
        if not ok:
            continue
        best = max(ok) if higher_is_better else min(ok)
        if best <= 0:                       # nobody advances at this frequency: no relative measure
            continue
        for n in common:
            v = vals[n]
            if not valid(v, higher_is_better):
                continue
            acc[n] += (v / best) if higher_is_better else (best / v)
    return {n: acc[n] / len(freqs) for n in common}
