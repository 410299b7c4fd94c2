"""Markdown pieces of the microswimmer report (:mod:`.report`): number and mark formatting, the
failed-point list and the sperm-number table. Pure text; no I/O."""
from __future__ import annotations

import math

__all__ = ["MAX_FAILED_LISTED", "fmt", "mark", "cell", "pct", "short", "point_list", "failed_lines", "sperm_lines"]

#: the report lists failed points one by one up to this many, else grouped by error type
MAX_FAILED_LISTED = 20
GEOMETRY, FREQUENCY, DISTRIBUTION, DRAG = "swimmer.geometry", "swimmer.frequency", "swimmer.distribution", "swimmer.drag"


def fmt(v, spec=".3g") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return format(v, spec)


def mark(v) -> str:
    return "–" if v is None else ("✓" if v else "✗")


def cell(s) -> str:
    return " ".join(str(s).split()).replace("|", "\\|")


def pct(v) -> str:
    return "–" if v is None else ("inf" if math.isinf(v) else f"{100 * v:.2g} %")


def sperm_lines(sperm: list, optimum: tuple | None = None) -> list:
    """Markdown lines of the tails' sperm numbers (:func:`prb_swim.systems.microswimmer.theory.sperm_numbers`
    rows: geometry, drag, frequency [Hz], sp) beside the linear-theory optimum ``(Sp*, t*)``."""
    if not sperm:
        return []
    freqs = sorted({r["frequency"] for r in sperm})
    out = ["## Sperm numbers", ""]
    if optimum is not None:
        out += [f"Sp = L (xi_n omega / B)^(1/4) of each tail (uniform k: B = k_ref x the joint spacing; xi_n the "
                f"drag law's mean normal coefficient). The linear theory of the angle-driven tail gives the most "
                f"thrust at Sp* = {optimum[0]:.2f} (peak thrust {optimum[1]:.4f} xi_n omega L^2 theta_0^2 at "
                f"xi_t/xi_n = 1/2; the ratio scales the thrust, not Sp*). Far above Sp* the bending wave dies "
                f"within about L/Sp of the base and the rest of the tail only adds drag.", ""]
    out += ["| drag | geometry | " + " | ".join(f"Sp at {f:g} Hz" for f in freqs) + " |",
            "|" + "---|" * (2 + len(freqs))]
    for law in dict.fromkeys(r["drag"] for r in sperm):
        for g in dict.fromkeys(r["geometry"] for r in sperm if r["drag"] == law):
            v = {r["frequency"]: r["sp"] for r in sperm if r["drag"] == law and r["geometry"] == g}
            out.append(f"| {law} | {g.replace('_', ' ')} | " + " | ".join(fmt(v.get(f), ".3g") for f in freqs) + " |")
    lt = [r for r in sperm if r.get("thrust")]
    if lt:
        out += ["", "Linear theory of the distributions (every one starts from the same base stiffness, as in the "
                    "study): the thrust of each relative to uniform at the tail's Sp, best first.", "",
                "| drag | geometry | f [Hz] | Sp | thrust / uniform's, best first |", "|---|---|---|---|---|"]
        for r in lt:
            t = r["thrust"]
            u = t.get("uniform") or max(t.values())
            order = sorted(t, key=t.get, reverse=True)
            out.append(f"| {r['drag']} | {r['geometry'].replace('_', ' ')} | {r['frequency']:g} | {r['sp']:.3g} | "
                       + ", ".join(f"{d} {t[d] / u:.3f}" for d in order) + " |")
    return out + [""]


def short(err: str, n: int = 160) -> str:
    err = cell(err)
    return err if len(err) <= n else err[:n - 3] + "..."


def point_list(points) -> str:
    """"0-3, 7, 9-11" for integer points in order; other ids listed as they are."""
    if not all(isinstance(p, int) for p in points):
        return ", ".join(str(p) for p in points)
    out, start, prev = [], None, None
    for p in sorted(points):
        if prev is not None and p == prev + 1:
            prev = p
            continue
        if start is not None:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
        start = prev = p
    if start is not None:
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(out)


def failed_lines(failed: list, per_point: int = MAX_FAILED_LISTED) -> list:
    """One row per failed point when there are at most ``per_point``, else one per error type (the
    text before the first colon) with its points and one example message."""
    if not failed:
        return ["None."]
    if len(failed) <= per_point:
        out = ["| point | geometry | distribution | f [Hz] | drag | error |", "|---|---|---|---|---|---|"]
        for r in failed:
            out.append(f"| {r.get('point')} | {r.get(GEOMETRY)} | {r.get(DISTRIBUTION)} "
                       f"| {fmt(r.get(FREQUENCY), 'g')} | {r.get(DRAG) or '–'} | {short(r.get('error', ''))} |")
        return out
    groups = {}
    for r in failed:
        groups.setdefault(str(r["error"]).split(":")[0].strip(), []).append(r)
    out = [f"{len(failed)} failed points, by error type.", "",
           "| error type | count | points | example |", "|---|---|---|---|"]
    for kind, rs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        out.append(f"| {short(kind, 60)} | {len(rs)} | {point_list([r.get('point') for r in rs])} "
                   f"| {short(rs[0]['error'])} |")
    return out
