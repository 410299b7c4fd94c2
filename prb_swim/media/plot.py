"""Plots of results (matplotlib, Agg backend; no display needed).

Every public ``*`` function below writes one PNG atomically (a temporary file in the target's
directory, renamed on success: a failure leaves no partial or stale file) and returns None. Inputs
are SI and the axes say so; bad input raises :class:`~prb_swim.core.errors.InputError` naming the argument
or column.

- :func:`plot_run`: a trajectory's tip trace, joint angles and shapes (``prb-swim simulate --plot``).
- :func:`fit_overlay`: measured against predicted series, the residuals in a panel below.
- :func:`speed_vs_parameter`: speeds (with error bars) against a design parameter, optional groups.
- :func:`sweep_heatmap` (and :func:`heatmap_grid`, :func:`read_sweep_csv`): a metric of a design
  sweep over two of its axes, one panel per value of a third; failed points hatched.
- :func:`sweep_plot`: the default figure of a sweep's results (a line for one axis, else a heat map).
- :func:`wrench_timeseries`: base force and torque against time, with their whole-cycle means.
- :func:`trajectory_plane`: swimmer paths in the plane with start/end markers and heading arrows
  (:func:`draw_trajectory` draws the same into an existing axes).

``prb-swim plot sweep|wrench|path`` (:mod:`prb_swim.cli.media`) draws these from saved CSVs.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.tables import read_table
from prb_swim.engine import metrics
from prb_swim.media.figures import plt, pyplot, save_figure

__all__ = ["plot_run", "fit_overlay", "speed_vs_parameter", "read_sweep_csv", "HeatmapGrid", "REDUCERS",
           "heatmap_grid", "sweep_heatmap", "sweep_plot", "wrench_timeseries", "draw_trajectory",
           "trajectory_plane", "check_rows"]


def _array(name: str, x, ndim=(1,)) -> np.ndarray:
    """``x`` as a float array of one of the dimensions ``ndim`` with at least one finite value
    (NaN entries are allowed: they plot as gaps); InputError naming ``name`` otherwise."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not an array of numbers") from None
    if a.ndim not in ndim:
        raise InputError(f"{name}: must have {' or '.join(str(d) for d in ndim)} dimension(s), got shape {a.shape}")
    if a.size == 0 or not np.any(np.isfinite(a)):
        raise InputError(f"{name}: no finite values")
    return a


def plot_run(traj, path: str, title: str = "") -> None:
    """Tip trace, joint angles and rod shapes of a trajectory, written atomically to ``path`` (PNG)."""
    fig, ax = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    t = traj.t
    for k, lab in enumerate("xyz"):
        ax[0].plot(t, (traj.tip_pos[:, k] - traj.base_pos[:, k]) * 1e3, label=f"tip {lab} - base {lab}")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("tip relative to base [mm]")
    ax[0].legend(fontsize=8)
    n = traj.joint_angles.shape[1]
    for j in np.unique(np.linspace(0, n - 1, min(n, 5)).astype(int)):
        ax[1].plot(t, np.degrees(traj.joint_angles[:, j]), label=traj.joint_names[j])
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("joint angle [deg]")
    ax[1].legend(fontsize=8)
    # Show the shape in the world plane it moves in most.
    span = np.ptp(np.concatenate([traj.link_pos.reshape(-1, 3), traj.tip_pos]), axis=0)
    a, b = sorted(np.argsort(span)[-2:])
    for i in np.unique(np.linspace(0, len(t) - 1, 9).astype(int)):
        pts = np.vstack([traj.link_pos[i], traj.tip_pos[i][None]])
        c = plt.cm.viridis(t[i] / max(t[-1], 1e-12))
        ax[2].plot(pts[:, a] * 1e3, pts[:, b] * 1e3, "-o", ms=2, color=c)
    ax[2].set_aspect("equal", adjustable="datalim")
    ax[2].set_xlabel(f"{'xyz'[a]} [mm]")
    ax[2].set_ylabel(f"{'xyz'[b]} [mm]")
    ax[2].set_title("shape (colour = time)", fontsize=9)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


# ------------------------------------------------------------------------------------ fit overlay
def _with_unit(label: str, unit: str) -> str:
    return f"{label} [{unit}]" if unit else label


def fit_overlay(t, measured, predicted, out_png, *, labels=None, title: str = "", xlabel: str = "t [s]",
                ylabel: str = "value", unit: str = "") -> None:
    """Measured (dots) against predicted (lines) series over ``t``, residuals below (shared x).

    Args:
        t: (T,) abscissa, in the units ``xlabel`` states (default time [s]).
        measured, predicted: (T,) or (T, K) arrays of the same shape, in ``unit`` (e.g. "m", "m/s");
            NaN entries (gaps in a measurement) are skipped.
        labels: K series names (a string for one series); default "series 1..K".
        title: shown before the RMS residual, which is over every finite residual of every series
            (the legend gives each series' own).
        ylabel, unit: the quantity and its SI unit, for the axis labels.
    """
    t = _array("t", t)
    meas = _array("measured", measured, (1, 2))
    pred = _array("predicted", predicted, (1, 2))
    if meas.shape != pred.shape:
        raise InputError(f"predicted: shape {pred.shape} differs from measured {meas.shape}")
    if meas.shape[0] != t.shape[0]:
        raise InputError(f"measured: {meas.shape[0]} samples but t has {t.shape[0]}")
    meas2, pred2 = meas.reshape(len(t), -1), pred.reshape(len(t), -1)
    K = meas2.shape[1]
    if labels is None:
        labels = [f"series {k + 1}" for k in range(K)] if K > 1 else ["series"]
    elif isinstance(labels, str):
        labels = [labels]
    labels = [str(x) for x in labels]
    if len(labels) != K:
        raise InputError(f"labels: {len(labels)} labels for {K} series")
    res = meas2 - pred2
    ok = np.isfinite(res)
    if not ok.any():
        raise InputError("measured, predicted: no sample where both are finite")
    rms_all = float(np.sqrt(np.mean(res[ok] ** 2)))
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, height_ratios=(2.2, 1),
                                  constrained_layout=True)
    for k in range(K):
        c = plt.cm.tab10(k % 10)
        rk = res[ok[:, k], k]
        rms = float(np.sqrt(np.mean(rk ** 2))) if rk.size else float("nan")
        ax.plot(t, meas2[:, k], ".", ms=3, color=c, label=f"{labels[k]}: measured")
        ax.plot(t, pred2[:, k], "-", lw=1.2, color=c, label=f"{labels[k]}: predicted (RMS residual {rms:.3g})")
        axr.plot(t, res[:, k], ".-", ms=2, lw=0.6, color=c)
    axr.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel(_with_unit(ylabel, unit))
    axr.set_ylabel(_with_unit("measured - predicted", unit))
    axr.set_xlabel(xlabel)
    ax.legend(fontsize=7, ncol=2 if K > 2 else 1)
    ax.grid(alpha=0.3)
    axr.grid(alpha=0.3)
    head = f"{title}: " if title else ""
    ax.set_title(f"{head}RMS residual {rms_all:.4g}{(' ' + unit) if unit else ''}", fontsize=10)
    save_figure(fig, out_png)


# ---------------------------------------------------------------------------- speed vs parameter
def _series_xy(prefix: str, x, y, err):
    """Validated (x, y, err) of one series; ``prefix`` ("" or "groups['a'] ") starts the names."""
    x = _array(f"{prefix}x", x)
    y = _array(f"{prefix}speed", y)
    if x.shape != y.shape:
        raise InputError(f"{prefix}speed: {len(y)} values for {len(x)} parameter values")
    if err is not None:
        try:
            e = np.asarray(err, float)
        except (TypeError, ValueError):
            raise InputError(f"{prefix}stderr: not an array of numbers") from None
        if e.ndim == 0:
            e = np.full(len(y), float(e))
        if e.shape != y.shape:
            raise InputError(f"{prefix}stderr: {e.size} values for {len(y)} speeds")
        if np.any(e[np.isfinite(e)] < 0):
            raise InputError(f"{prefix}stderr: negative values")
        err = e
    return x, y, err


def _draw_points(ax, x, y, err, label, color, connect: bool) -> None:
    o = np.argsort(x, kind="stable")
    ax.errorbar(x[o], y[o], yerr=None if err is None else err[o], fmt="o-" if connect else "o", ms=4, lw=1,
                capsize=3, color=color, label=label)


def speed_vs_parameter(x, speed, out_png, *, xlabel: str, stderr=None, groups=None, label: str | None = None,
                       ylabel: str = "mean speed [m/s]", title: str = "", connect: bool = True) -> None:
    """Speeds (points, with +- ``stderr`` error bars) against a design parameter.

    Args:
        x, speed: (N,) parameter values (in the units ``xlabel`` states) and speeds [m/s]; either
            may be None when ``groups`` carries all the data.
        xlabel: the parameter and its unit, e.g. "constraint length [m]" (required).
        stderr: (N,) standard errors [m/s] (or a scalar for all), optional.
        groups: {label: (x, y) or (x, y, err)}: further series, one colour each (e.g. per material).
        label: legend name of the ``x, speed`` series.
        ylabel: the ordinate (default "mean speed [m/s]": another quantity may be plotted the same way).
        connect: join each series' points in order of x.
    """
    series = []
    if x is not None or speed is not None:
        if x is None or speed is None:
            raise InputError("x, speed: give both or neither")
        series.append((label or "", *_series_xy("", x, speed, stderr)))
    if groups is not None:
        if not isinstance(groups, Mapping) or not groups:
            raise InputError("groups: must be a non-empty mapping label -> (x, y[, err])")
        for g, val in groups.items():
            if not isinstance(val, (tuple, list)) or len(val) not in (2, 3):
                raise InputError(f"groups[{g!r}]: must be (x, y) or (x, y, err)")
            gx, gy, ge = (*val, None) if len(val) == 2 else val
            series.append((str(g), *_series_xy(f"groups[{g!r}] ", gx, gy, ge)))
    if not series:
        raise InputError("speed_vs_parameter: no data (give x and speed, or groups)")
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    for i, (lab, sx, sy, se) in enumerate(series):
        _draw_points(ax, sx, sy, se, lab or None, plt.cm.tab10(i % 10), connect)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if any(s[0] for s in series):
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    save_figure(fig, out_png)


# -------------------------------------------------------------------------------- sweep heat maps
def _parse_cell(s: str):
    """A sweep CSV cell as the value the sweep wrote: "" -> None, integers, floats (repr precision,
    inf), true/false -> bool, anything else the string."""
    if s == "":
        return None
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        pass
    if s in ("true", "false"):
        return s == "true"
    return s


def read_sweep_csv(path) -> list[dict]:
    """The rows of a results CSV of ``prb-swim sweep`` (or any CSV table with a header) as dicts,
    cells typed as the sweep wrote them (see :func:`_parse_cell`); the ``error`` column stays a
    string ("" for a point that succeeded). Read by :func:`prb_swim.core.tables.read_table`
    (``#`` comments and blank lines skipped, cells stripped); InputError naming the file if it is
    missing, empty or ragged."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such sweep results file")
    table = read_table(path, what="sweep results file")
    return [{h: (c if h == "error" else _parse_cell(c)) for h, c in row.items()} for row in table.rows]


def _key(v):
    """A hashable grid key of an axis value (lists from TOML become tuples)."""
    if isinstance(v, list):
        return tuple(_key(x) for x in v)
    return v


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _levels(values) -> tuple:
    """Distinct values: sorted when all are numbers, else in order of first appearance."""
    seen = {}
    for v in values:
        seen.setdefault(_key(v), None)
    lv = list(seen)
    if lv and all(_is_number(v) for v in lv):
        lv.sort(key=float)
    return tuple(lv)


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    return str(v)


@dataclass(frozen=True)
class HeatmapGrid:
    """A metric of sweep rows on the grid of two axes' values.

    ``values[iy, ix]`` is the metric where ``y_key == y_values[iy]`` and ``x_key == x_values[ix]``
    (reduced over the successful points in that cell: several when other axes vary), NaN where no
    point succeeded; ``n_points`` / ``n_failed`` (ny, nx) count the rows in each cell and the
    failed ones (a non-empty ``error``, or no metric value)."""

    x_key: str
    y_key: str
    metric: str
    x_values: tuple
    y_values: tuple
    values: np.ndarray
    n_points: np.ndarray
    n_failed: np.ndarray

    @property
    def failed(self) -> np.ndarray:
        """(ny, nx) bool: cells whose every point failed."""
        return (self.n_points > 0) & (self.n_failed == self.n_points)

    @property
    def missing(self) -> np.ndarray:
        """(ny, nx) bool: cells no row falls in."""
        return self.n_points == 0


REDUCERS = {"mean": np.mean, "min": np.min, "max": np.max, "median": np.median}


def check_rows(rows, columns, source: str) -> list:
    """``rows`` as a list of mappings that all hold ``columns`` (None entries skipped); InputError
    naming ``source`` and the first missing column otherwise."""
    if isinstance(rows, (str, bytes)) or not hasattr(rows, "__iter__"):
        raise InputError(f"{source}: rows must be a list of dicts (or a results CSV path)")
    rows = list(rows)
    if not rows:
        raise InputError(f"{source}: no rows")
    for i, r in enumerate(rows):
        if not isinstance(r, Mapping):
            raise InputError(f"{source}: row {i} is not a mapping of column -> value")
        for c in columns:
            if c is not None and c not in r:
                have = ", ".join(map(str, r))
                raise InputError(f"{source}: no column {c!r} (row {i} has {have})")
    return rows


def _row_failed(r: Mapping, metric: str, source: str, i: int):
    """(failed, value) of one row."""
    err = r.get("error")
    if err not in (None, "") and not (isinstance(err, float) and math.isnan(err)):
        return True, None
    v = r[metric]
    if v is None or v == "":
        return True, None
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{source}: metric {metric!r} of row {i} is not a number: {r[metric]!r}") from None
    if math.isnan(v):
        return True, None
    return False, v


def heatmap_grid(rows, x_key: str, y_key: str, metric: str, *, x_values=None, y_values=None,
                 reduce: str = "mean", source: str = "sweep results") -> HeatmapGrid:
    """The :class:`HeatmapGrid` of ``metric`` over ``x_key`` x ``y_key`` from sweep ``rows`` (dicts
    as :func:`prb_swim.scale.sweep.run_sweep` returns or :func:`read_sweep_csv` reads: axis keys,
    metrics, ``error``). Axis levels are the distinct values (numbers sorted, other values in
    order of appearance) unless ``x_values`` / ``y_values`` give them; rows off those levels are
    left out. Cells holding several successful points get their ``reduce`` ("mean", "min", "max",
    "median"). InputError naming a missing column, a non-numeric metric or a bad ``reduce``."""
    if reduce not in REDUCERS:
        raise InputError(f"reduce: must be one of {', '.join(REDUCERS)}, got {reduce!r}")
    rows = check_rows(rows, (x_key, y_key, metric), source)
    xs = tuple(_key(v) for v in x_values) if x_values is not None else _levels(r[x_key] for r in rows)
    ys = tuple(_key(v) for v in y_values) if y_values is not None else _levels(r[y_key] for r in rows)
    xi = {v: i for i, v in enumerate(xs)}
    yi = {v: i for i, v in enumerate(ys)}
    cells: dict = {}
    n_pts = np.zeros((len(ys), len(xs)), int)
    n_bad = np.zeros_like(n_pts)
    for i, r in enumerate(rows):
        kx, ky = _key(r[x_key]), _key(r[y_key])
        if kx not in xi or ky not in yi:
            continue
        bad, v = _row_failed(r, metric, source, i)
        c = (yi[ky], xi[kx])
        n_pts[c] += 1
        if bad:
            n_bad[c] += 1
        else:
            cells.setdefault(c, []).append(v)
    vals = np.full(n_pts.shape, np.nan)
    for c, vs in cells.items():
        vals[c] = float(REDUCERS[reduce](np.asarray(vs, float)))
    return HeatmapGrid(x_key=x_key, y_key=y_key, metric=metric, x_values=xs, y_values=ys, values=vals,
                       n_points=n_pts, n_failed=n_bad)


def _draw_heatmap(ax, g: HeatmapGrid, norm, cmap, annotate: bool):
    img = ax.imshow(np.ma.masked_invalid(g.values), origin="lower", cmap=cmap, norm=norm, aspect="auto",
                    interpolation="nearest")
    ax.set_xticks(range(len(g.x_values)), [_fmt(v) for v in g.x_values],
                  rotation=45 if len(g.x_values) > 6 else 0, ha="right" if len(g.x_values) > 6 else "center")
    ax.set_yticks(range(len(g.y_values)), [_fmt(v) for v in g.y_values])
    ax.set_xlim(-0.5, len(g.x_values) - 0.5)
    ax.set_ylim(-0.5, len(g.y_values) - 0.5)
    ax.set_facecolor("0.93")                       # cells with no point at all
    ny, nx = g.values.shape
    for iy in range(ny):
        for ix in range(nx):
            if g.failed[iy, ix]:
                ax.add_patch(pyplot().Rectangle((ix - 0.5, iy - 0.5), 1, 1, facecolor="0.8", edgecolor="tab:red",
                                       hatch="xx", lw=0.8))
                if annotate:
                    ax.text(ix, iy, "failed", ha="center", va="center", fontsize=7, color="k",
                            bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none", alpha=0.8))
                continue
            v = g.values[iy, ix]
            if not annotate or g.n_points[iy, ix] == 0:
                continue
            txt = _fmt(float(v)) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
            if g.n_failed[iy, ix]:
                txt += f"\n({g.n_failed[iy, ix]}/{g.n_points[iy, ix]} failed)"
            light = math.isfinite(v) and norm(v) < 0.5
            ax.text(ix, iy, txt, ha="center", va="center", fontsize=7, color="w" if light else "k")
    return img


def sweep_heatmap(rows, x_key: str, y_key: str, metric: str, out_png, *, facet: str | None = None,
                  reduce: str = "mean", title: str = "", xlabel: str | None = None, ylabel: str | None = None,
                  clabel: str | None = None, cmap: str = "viridis", annotate: bool | None = None) -> None:
    """A heat map of ``metric`` over two sweep axes, one panel per value of ``facet``.

    Args:
        rows: sweep result rows (see :func:`heatmap_grid`), or the path of a results CSV.
        x_key, y_key: the axis columns (dotted spec keys; numeric or categorical).
        metric: the metric column (its unit is the evaluator's: say it in ``clabel``).
        facet: a third column: one panel per value, all on the same grid and colour scale.
        reduce: how cells holding several points (other axes varying) are combined.
        xlabel, ylabel, clabel: axis and colour-bar labels (default: the column names).
        annotate: write the value in each cell (default: when the grid has at most 144 cells).

    Failed points (non-empty ``error`` or no metric) are hatched and marked "failed"; a cell with
    some failures says how many. Cells with no point are left grey.
    """
    source = "sweep results"
    if isinstance(rows, (str, bytes)) or hasattr(rows, "__fspath__"):
        source = str(rows)
        rows = read_sweep_csv(rows)
    rows = check_rows(rows, (x_key, y_key, metric, facet), source)
    xs = _levels(r[x_key] for r in rows)
    ys = _levels(r[y_key] for r in rows)
    facets = _levels(r[facet] for r in rows) if facet else (None,)
    grids = []
    for fv in facets:
        sub = rows if facet is None else [r for r in rows if _key(r[facet]) == fv]
        grids.append((fv, heatmap_grid(sub, x_key, y_key, metric, x_values=xs, y_values=ys, reduce=reduce,
                                       source=source)))
    finite = np.concatenate([g.values[np.isfinite(g.values)] for _, g in grids])
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        if lo == hi:
            lo, hi = lo - 0.5 * max(abs(lo), 1.0), hi + 0.5 * max(abs(hi), 1.0)
    else:
        lo, hi = 0.0, 1.0
    norm = pyplot().Normalize(lo, hi)
    cm = pyplot().colormaps[cmap].copy()
    if annotate is None:
        annotate = len(xs) * len(ys) <= 144
    n = len(grids)
    ncol = min(n, 3)
    nrow = math.ceil(n / ncol)
    w = min(max(2.5 + 0.55 * len(xs), 4.5), 9.0)
    h = min(max(2.0 + 0.4 * len(ys), 3.5), 7.0)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol + 1.2, h * nrow), squeeze=False, constrained_layout=True)
    img = None
    for k, (fv, g) in enumerate(grids):
        ax = axes[k // ncol, k % ncol]
        img = _draw_heatmap(ax, g, norm, cm, annotate)
        ax.set_xlabel(xlabel or x_key)
        ax.set_ylabel(ylabel or y_key)
        if facet is not None:
            ax.set_title(f"{facet} = {_fmt(fv)}", fontsize=9)
    for k in range(n, nrow * ncol):
        axes[k // ncol, k % ncol].set_visible(False)
    fig.colorbar(img, ax=axes.ravel().tolist(), label=clabel or metric, shrink=0.9)
    n_failed = sum(int(g.n_failed.sum()) for _, g in grids)
    n_all = sum(int(g.n_points.sum()) for _, g in grids)
    multi = any(int(g.n_points.max(initial=0)) > 1 for _, g in grids)
    note = f"{n_all} points, {n_failed} failed" + (f"; {reduce} of each cell's points" if multi else "")
    fig.suptitle(f"{title or metric} ({note})", fontsize=10)
    save_figure(fig, out_png)


def sweep_plot(rows, axes, metric: str, out_png, *, title: str = "", clabel: str | None = None) -> None:
    """The default figure of a sweep: ``metric`` against the one axis of a 1-axis sweep (failed
    points marked on the axis), else :func:`sweep_heatmap` over the first two ``axes`` with one
    panel per value of the third (further axes are averaged). ``axes``: the sweep's axis keys in
    order (``Sweep.keys``)."""
    axes = list(axes)
    if not axes:
        raise InputError("sweep_plot: the sweep has no axes")
    if len(axes) >= 2:
        sweep_heatmap(rows, axes[0], axes[1], metric, out_png, facet=axes[2] if len(axes) > 2 else None,
                      title=title, clabel=clabel)
        return
    source = "sweep results"
    if isinstance(rows, (str, bytes)) or hasattr(rows, "__fspath__"):
        source = str(rows)
        rows = read_sweep_csv(rows)
    rows = check_rows(rows, (axes[0], metric), source)
    ok, bad = [], []
    for i, r in enumerate(rows):
        failed, v = _row_failed(r, metric, source, i)
        (bad if failed else ok).append((r[axes[0]], v))
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    levels = _levels([x for x, _ in ok + bad])
    numeric = all(_is_number(v) for v in levels)
    pos = (lambda v: float(v)) if numeric else (lambda v: levels.index(_key(v)))
    ok = [(x, v) for x, v in ok if math.isfinite(v)]   # an infinite metric has no place on the axis
    if ok:
        xo = np.array([pos(x) for x, _ in ok], float)
        yo = np.array([v for _, v in ok])
        ux = np.unique(xo)
        if len(ux) == len(xo):
            o = np.argsort(xo, kind="stable")
            ax.plot(xo[o], yo[o], "o-", ms=4, label="succeeded")
        else:                                       # other axes varied: every point, and the mean
            ax.plot(xo, yo, "o", ms=4, alpha=0.5, label="succeeded (every point)")
            ax.plot(ux, [yo[xo == u].mean() for u in ux], "-", lw=1.5, color="k", label="mean per value")
    if bad:
        ax.plot([pos(x) for x, _ in bad], np.zeros(len(bad)), "x", color="tab:red", ms=8, mew=2,
                transform=ax.get_xaxis_transform(), clip_on=False, label="failed")
    if not numeric:
        ax.set_xticks(range(len(levels)), [_fmt(v) for v in levels])
    ax.set_xlabel(axes[0])
    ax.set_ylabel(clabel or metric)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{title or metric} ({len(rows)} points, {len(bad)} failed)", fontsize=10)
    save_figure(fig, out_png)


# ------------------------------------------------------------------------------------ base wrench
def wrench_timeseries(t, force, torque, out_png, *, frequency: float | None = None, start: float | None = None,
                      title: str = "", components=("x", "y", "z")) -> None:
    """Base force [N] and torque [N m] (T, 3) against time ``t`` (T,) [s], two panels.

    With ``frequency`` [Hz] (the actuation's), each component's mean over the whole cycles from
    ``start`` [s] (default: the first sample; see :func:`prb_swim.engine.metrics.cycle_mean`) is drawn as
    a dashed line over that window, its value in the legend. ``components`` names the three
    columns (default world x, y, z)."""
    t = _array("t", t)
    F = _array("force", force, (2,))
    M = _array("torque", torque, (2,))
    for name, a in (("force", F), ("torque", M)):
        if a.shape != (len(t), 3):
            raise InputError(f"{name}: must have shape (T, 3) = ({len(t)}, 3), got {a.shape}")
    if len(components) != 3:
        raise InputError("components: need three names")
    means = window = None
    if frequency is not None:
        if not np.all(np.isfinite(F)) or not np.all(np.isfinite(M)):
            raise InputError("force, torque: cycle means need finite values")
        means = (metrics.cycle_mean(t, F, frequency, start), metrics.cycle_mean(t, M, frequency, start))
        window = metrics.cycle_window(t, frequency, start)
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    for row, (a, sym, unit) in enumerate(((F, "F", "N"), (M, "T", "N m"))):
        ax = axs[row]
        for k in range(3):
            c = plt.cm.tab10(k)
            lab = f"{sym}_{components[k]}"
            if means is not None:
                lab += f" (mean {means[row][k]:+.4g} {unit})"
            ax.plot(t, a[:, k], lw=0.9, color=c, label=lab)
            if means is not None:
                ax.hlines(means[row][k], window[0], window[1], colors=[c], linestyles="--", lw=1.6)
        if window is not None:
            ax.axvspan(window[0], window[1], color="0.92", zorder=0)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"base {'force' if row == 0 else 'torque'} [{unit}]")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
    axs[1].set_xlabel("t [s]")
    sub = (f"dashed: means over {window[2]} whole cycles of {frequency:g} Hz, "
           f"t = {window[0]:.4g}..{window[1]:.4g} s (shaded)") if window else ""
    fig.suptitle("\n".join(s for s in (title or "base wrench", sub) if s), fontsize=10)
    save_figure(fig, out_png)


# ----------------------------------------------------------------------------- paths in the plane
def _paths(xy) -> list:
    if isinstance(xy, Mapping):
        items = list(xy.items())
    elif isinstance(xy, (list, tuple)) and xy and all(isinstance(p, (list, tuple)) and len(p) == 2
                                                      and isinstance(p[0], str) for p in xy):
        items = list(xy)
    else:
        items = [("path", xy)]
    if not items:
        raise InputError("xy: no paths")
    out = []
    for lab, p in items:
        a = _array(f"path {lab!r}", p, (2,))
        if a.shape[1] not in (2, 3) or a.shape[0] < 1:
            raise InputError(f"path {lab!r}: must have shape (T, 2) (or (T, 3): x, y used), got {a.shape}")
        out.append((str(lab), a[:, :2]))
    return out


def draw_trajectory(ax, xy, *, heading=None, equal: bool = True, arrows: int = 10, scale: float = 1.0) -> None:
    """Draw paths into ``ax``: each (T, 2) path [m] a line (times ``scale`` for the axis units),
    a circle at its start and a square at its end; ``heading`` (T,) [rad] per path (one array for
    a single path, or a list with None entries) adds ``arrows`` arrows along it. ``xy``: a (T, 2)
    array, a list of (label, array) or a dict label -> array."""
    paths = _paths(xy)
    if heading is None:
        heads = [None] * len(paths)
    elif len(paths) == 1 and not isinstance(heading, (list, tuple)):
        heads = [heading]
    else:
        heads = list(heading)
    if len(heads) != len(paths):
        raise InputError(f"heading: {len(heads)} heading series for {len(paths)} paths")
    allp = np.concatenate([p for _, p in paths]) * scale
    span = float(np.nanmax(np.ptp(allp, axis=0))) if len(allp) > 1 else 0.0
    L = 0.06 * span if span > 0 else 1.0
    for i, ((lab, p), hd) in enumerate(zip(paths, heads)):
        p = p * scale
        c = plt.cm.tab10(i % 10)
        ax.plot(p[:, 0], p[:, 1], "-", lw=1.2, color=c, label=lab)
        ax.plot(p[0, 0], p[0, 1], "o", ms=7, color=c, mec="k")
        ax.plot(p[-1, 0], p[-1, 1], "s", ms=7, color=c, mec="k")
        if hd is not None:
            h = _array(f"heading of {lab!r}", hd)
            if h.shape != (len(p),):
                raise InputError(f"heading of {lab!r}: {h.size} angles for {len(p)} positions")
            idx = np.unique(np.linspace(0, len(p) - 1, max(int(arrows), 1)).astype(int))
            ax.quiver(p[idx, 0], p[idx, 1], L * np.cos(h[idx]), L * np.sin(h[idx]), color=c, angles="xy",
                      scale_units="xy", scale=1, width=0.004)
    ax.plot([], [], "o", color="w", mec="k", label="start")
    ax.plot([], [], "s", color="w", mec="k", label="end")
    if equal:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def trajectory_plane(xy, out_png, *, heading=None, equal: bool = True, title: str = "", xlabel: str = "x [m]",
                     ylabel: str = "y [m]", arrows: int = 10) -> None:
    """Swimmer paths in the plane [m]: ``xy`` a (T, 2) array or a list of (label, (T, 2) array)
    (a dict label -> array also works; (T, 3) world positions are plotted in x-y), a circle at
    each start and a square at each end; ``heading`` [rad] arrows (see :func:`draw_trajectory`);
    ``equal`` keeps the axes' scales equal."""
    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    try:
        draw_trajectory(ax, xy, heading=heading, equal=equal, arrows=arrows)
    except BaseException:
        plt.close(fig)
        raise
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title or "path in the plane", fontsize=10)
    save_figure(fig, out_png)
