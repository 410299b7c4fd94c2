"""Figures of the microswimmer of 002: one design point's run, and the design study (Fig. 8, heat maps).

- :func:`plot_point`: one design point (``prb-swim microswimmer run --plot``): the reference and
  tracked motor angle, the fluid force on the clamped tail with its cycle mean (the thrust), and the
  head's forward position on the slide, against time [s].
- :func:`fig8`: 002 Fig. 8 from our results (``prb-swim reproduce microswimmer-guidelines --plot``);
- :func:`heatmaps`: one index over distribution x frequency, one panel per geometry.

The study figures read results rows (:func:`prb_swim.systems.microswimmer.report.read_results`)
through :class:`~prb_swim.systems.microswimmer.report.ResultsTable`; every PNG is written by
:func:`prb_swim.media.figures.save_figure` (atomically, the figure always closed).
"""
from __future__ import annotations

import math

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import check_output_dirs
from prb_swim.media.figures import plt, pyplot, save_figure
from prb_swim.systems.microswimmer.report import (
    DISTRIBUTIONS, FREQUENCY, GEOMETRIES, GROUP_1, GROUP_2, HIGHER_IS_BETTER, INDEX_TEXT, INDICES,
    ResultsTable,
)
from prb_swim.systems.microswimmer.swimmer import UF, UL, Run, SwimmerSpec

__all__ = ["plot_point", "fig8", "heatmaps"]

#: resolution of the study figures (Fig. 8, heat maps) [dpi]; one design point's figure uses
#: :data:`prb_swim.media.figures.DPI`
DPI_STUDY = 100


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


# ------------------------------------------------------------------------------- one design point
def plot_point(sw: SwimmerSpec, clamped: Run, slide: Run, idx: dict, out_png) -> None:
    """PNG of one design point: reference and tracked motor angle [deg], the fluid force on the
    clamped tail [uN] with its cycle mean (the thrust ``idx["fx"]``), and the head's forward position
    on the slide [mm], against time [s]; the averaging window shaded. ``clamped``/``slide``: the two
    :class:`~prb_swim.systems.microswimmer.swimmer.Run` of :func:`~prb_swim.systems.microswimmer.swimmer.run_point`,
    ``idx`` their :func:`~prb_swim.systems.microswimmer.swimmer.indices`."""
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    lg = slide.log
    ax[0].plot(lg["t"], np.degrees(lg["theta_ref"]), "k--", lw=1, label="reference")
    ax[0].plot(lg["t"], np.degrees(lg["theta"]), lw=1, label="motor angle")
    ax[0].set_ylabel("angle [deg]")
    ax[0].legend(loc="upper right", fontsize=8)
    tr = clamped.traj
    ax[1].plot(tr.t, -clamped.fluid_x * UF * 1e6, lw=1, label="forward fluid force on the tail")
    ax[1].axhline(idx["fx"] * 1e6, color="C3", label=f"thrust {idx['fx'] * 1e6:.3g} uN (whole cycles)")
    ax[1].set_ylabel("force [uN]")
    ax[1].legend(loc="upper right", fontsize=8)
    ts = slide.traj
    ax[2].plot(ts.t, -ts.head_pos[:, 0] * UL * 1e3, lw=1)
    ax[2].set_ylabel("head forward position [mm]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.axvspan(*slide.window, color="0.92", zorder=-1)
        a.grid(alpha=0.3)
    ax[0].set_title(f"{sw.geometry}, {sw.distribution}, {sw.frequency:g} Hz: vx {idx['vx'] * 1e3:.3g} mm/s, "
                    f"efficiency {idx['efficiency']:.3g} (shaded: averaging window)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out_png)


# ------------------------------------------------------------------------------ the study (Fig. 8)
def _colour(d: str) -> str:
    return f"C{DISTRIBUTIONS.index(d) % 10}"


def _unit(index: str, values=()) -> tuple:
    """(factor, axis label) that show ``index`` in readable units (``values``: its values in SI)."""
    if index == "vx":
        return 1e3, "v_x [mm/s]"
    if index == "fx":
        m = max((abs(v) for v in values if _finite(v)), default=0.0)
        if m < 1e-3:
            return 1e6, "F_x [µN]"
        if m < 1.0:
            return 1e3, "F_x [mN]"
        return 1.0, "F_x [N]"
    if index == "efficiency":
        return 1.0, "efficiency [-]"
    if index == "cot_m":
        return 1.0, "CoT_m [J/m]"
    return 1.0, index


def _all_values(t: ResultsTable, index: str) -> list:
    return [v for (g, d, f) in t.cells if (v := t.value(g, d, f, index)) is not None]


def _plotted(v, factor):
    return v * factor if v is not None and math.isfinite(v) else math.nan


def _log_if_wide(ax, values, ratio: float = 20.0) -> None:
    v = [x for x in values if _finite(x)]
    if v and min(v) > 0 and max(v) / min(v) > ratio:
        ax.set_yscale("log")


def _no_data(ax, what="no data") -> None:
    ax.text(0.5, 0.5, what, ha="center", va="center", transform=ax.transAxes, fontsize=9, color="0.4")


def fig8(rows, out_png, drag=None) -> None:
    """002 Fig. 8 from our results, as one PNG written atomically to ``out_png``:
    (a) the four indices against frequency, cylindrical tail, uniform k; (b) the four indices of the
    group-1 distributions, cylindrical tail, grouped bars per frequency; (c) the mean forward speed
    over the frequencies for uniform and descending linear k in the four geometries; (d) cot_m
    against frequency for group 2 in each geometry (log axis when the range is wide).
    ``drag``: the drag law to plot (needed when the rows hold several)."""
    check_output_dirs(out_png)
    t = ResultsTable(rows, drag)
    fig = plt.figure(figsize=(15, 11), layout="constrained")
    sf = fig.subfigures(2, 2)
    fx_unit = _unit("fx", _all_values(t, "fx"))
    units = {i: (fx_unit if i == "fx" else _unit(i)) for i in INDICES}
    g = "cylindrical"
    # (a)
    axs = sf[0, 0].subplots(2, 2)
    for ax, index in zip(axs.flat, INDICES):
        k, label = units[index]
        pts = [(f, _plotted(t.value(g, "uniform", f, index), k)) for f in t.frequencies
               if t.row(g, "uniform", f) is not None]
        if pts:
            ax.plot(*zip(*pts), "o-", color=_colour("uniform"))
            if index == "cot_m":
                _log_if_wide(ax, [p[1] for p in pts])
        else:
            _no_data(ax)
        if t.frequencies:
            ax.set_xticks(t.frequencies)
        ax.set_xlabel("frequency [Hz]", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    sf[0, 0].suptitle("(a) cylindrical tail, uniform k: indices against frequency", fontsize=10)
    # (b)
    axs = sf[0, 1].subplots(2, 2)
    dists = [d for d in GROUP_1 if any(t.row(g, d, f) is not None for f in t.frequencies)]
    x = np.arange(len(t.frequencies))
    for ax, index in zip(axs.flat, INDICES):
        k, label = units[index]
        if not dists:
            _no_data(ax)
        w = 0.8 / max(len(dists), 1)
        heights = []
        for i, d in enumerate(dists):
            h = [_plotted(t.value(g, d, f, index), k) for f in t.frequencies]
            heights += h
            ax.bar(x + (i - (len(dists) - 1) / 2) * w, h, w, color=_colour(d), label=d)
        if index == "cot_m":
            _log_if_wide(ax, heights)
        ax.set_xticks(x, [f"{f:g}" for f in t.frequencies])
        ax.set_xlabel("frequency [Hz]", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, axis="y")
    if dists:
        axs.flat[0].legend(fontsize=6)
    sf[0, 1].suptitle("(b) cylindrical tail, group-1 distributions", fontsize=10)
    # (c)
    ax = sf[1, 0].subplots()
    pair = ("uniform", "descending linear")
    xg = np.arange(len(GEOMETRIES))
    drawn = False
    for i, d in enumerate(pair):
        h = []
        for geo in GEOMETRIES:
            v = [t.value(geo, d, f, "vx") for f in t.frequencies]
            v = [q for q in v if q is not None and math.isfinite(q)]
            h.append(float(np.mean(v)) * 1e3 if v else math.nan)
        drawn = drawn or any(math.isfinite(q) for q in h)
        ax.bar(xg + (i - 0.5) * 0.38, h, 0.38, color=_colour(d), label=f"{d} k")
    if not drawn:
        _no_data(ax)
    ax.set_xticks(xg, [geo.replace("_", " ") for geo in GEOMETRIES])
    ax.set_ylabel("mean v_x over the frequencies [mm/s]")
    ax.axhline(0, color="k", lw=0.5)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    sf[1, 0].suptitle("(c) mean forward speed: uniform and descending linear k", fontsize=10)
    # (d)
    axs = sf[1, 1].subplots(2, 2)
    for ax, geo in zip(axs.flat, GEOMETRIES):
        vals = []
        for d in GROUP_2:
            pts = [(f, _plotted(t.value(geo, d, f, "cot_m"), 1.0)) for f in t.frequencies
                   if t.row(geo, d, f) is not None]
            if pts:
                ax.plot(*zip(*pts), "o-", ms=3, color=_colour(d), label=d)
                vals += [p[1] for p in pts]
        if vals:
            _log_if_wide(ax, vals, ratio=10.0)
            ax.legend(fontsize=6)
        else:
            _no_data(ax)
        if t.frequencies:
            ax.set_xticks(t.frequencies)
        ax.set_title(geo.replace("_", " "), fontsize=8)
        ax.set_xlabel("frequency [Hz]", fontsize=8)
        ax.set_ylabel("CoT_m [J/m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    sf[1, 1].suptitle("(d) CoT_m against frequency, group 2", fontsize=10)
    fig.suptitle("002 Fig. 8 from our results" + (f" (drag law: {t.drag})" if t.drag else ""), fontsize=12)
    save_figure(fig, out_png, dpi=DPI_STUDY)


def heatmaps(rows, out_png, index: str = "vx", drag=None) -> None:
    """Heat maps of ``index`` (vx, fx, efficiency, cot_m or another numeric metric column) over
    distribution (rows) x frequency (columns), one per geometry, written atomically to ``out_png``.
    Missing or non-finite cells are grey (non-finite ones are labelled)."""
    check_output_dirs(out_png)
    t = ResultsTable(rows, drag)
    numeric = {k for r in t.cells.values() for k, v in r.items() if isinstance(v, float) and k not in
               (FREQUENCY, "wall_time")}
    if index not in INDICES and index not in numeric:
        raise InputError(f"index: unknown metric {index!r} (one of {', '.join(sorted(set(INDICES) | numeric))})")
    geos = t.geometries or ["(no results)"]
    ncols = min(len(geos), 2)
    nrows = math.ceil(len(geos) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.8 * ncols, 4.4 * nrows), layout="constrained", squeeze=False)
    k, label = _unit(index, _all_values(t, index))
    higher = HIGHER_IS_BETTER.get(index, True)
    for ax in axes.flat[len(geos):]:
        ax.axis("off")
    for ax, g in zip(axes.flat, geos):
        dists = [d for d in t.distributions if any(t.row(g, d, f) is not None for f in t.frequencies)]
        m = np.full((len(dists), len(t.frequencies)), np.nan)
        for i, d in enumerate(dists):
            for j, f in enumerate(t.frequencies):
                m[i, j] = _plotted(t.value(g, d, f, index), k)
        ax.set_title(g.replace("_", " "), fontsize=10)
        if not np.isfinite(m).any():
            _no_data(ax)
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        cmap = pyplot().colormaps["viridis" if higher else "viridis_r"].with_extremes(bad="0.85")
        fin = m[np.isfinite(m)]
        norm = pyplot().matplotlib.colors.LogNorm(fin.min(), fin.max()) if fin.min() > 0 and fin.max() / fin.min() > 20 else None
        im = ax.imshow(np.ma.masked_invalid(m), cmap=cmap, norm=norm, aspect="auto")
        for i, d in enumerate(dists):
            for j, f in enumerate(t.frequencies):
                raw = t.value(g, d, f, index)
                if raw is None:
                    continue
                if math.isfinite(raw):
                    r, gr, b, _ = cmap(im.norm(m[i, j]))
                    colour = "k" if 0.299 * r + 0.587 * gr + 0.114 * b > 0.5 else "w"
                    ax.text(j, i, f"{m[i, j]:.3g}", ha="center", va="center", fontsize=7, color=colour)
                else:
                    ax.text(j, i, f"{raw:g}", ha="center", va="center", fontsize=7, color="k")
        ax.set_xticks(range(len(t.frequencies)), [f"{f:g}" for f in t.frequencies])
        ax.set_yticks(range(len(dists)), dists, fontsize=8)
        ax.set_xlabel("frequency [Hz]")
        fig.colorbar(im, ax=ax, label=label)
    fig.suptitle(f"{INDEX_TEXT.get(index, index)} by distribution and frequency"
                 + (f" (drag law: {t.drag})" if t.drag else ""), fontsize=11)
    save_figure(fig, out_png, dpi=DPI_STUDY)
