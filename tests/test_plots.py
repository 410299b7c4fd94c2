"""Plots (prb_swim.media.plot and the --plot of the spine commands): every function writes a non-blank PNG
atomically; what is drawn is checked against independent expectations (hand-built tables, analytic
means, the inputs themselves) by inspecting the figure before it is saved."""
from __future__ import annotations

import csv
import math
import os

import matplotlib.image as mpimg
import numpy as np
import pytest

from prb_swim.cli.main import main
from prb_swim.core.errors import InputError
from prb_swim.engine.simulate import read_csv
from prb_swim.media import plot
from prb_swim.scale import sweep as sw

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "models")
# The spine's cheap setting of tests/test_spine.py: stable at 1 ms, ~10x cheaper than the paper's.
CHEAP = ['environment.fluid.model="drag"', "environment.fluid.added_mass=true", "simulation.timestep=1e-3"]


def check_png(path, min_px=150):
    """A real, non-blank PNG, and no temporary file left beside it."""
    img = mpimg.imread(str(path))
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert img.shape[0] >= min_px and img.shape[1] >= min_px
    assert float(np.std(img[..., :3])) > 0.01
    d = os.path.dirname(os.path.abspath(path))
    assert not [n for n in os.listdir(d) if n.startswith(".tmp-")]


@pytest.fixture
def figs(monkeypatch):
    """The figures the plot functions save, kept for inspection (they still get written)."""
    saved = []
    orig = plot.save_figure

    def keep(fig, path):
        saved.append(fig)
        orig(fig, path)

    monkeypatch.setattr(plot, "save_figure", keep)
    return saved


# ------------------------------------------------------------------------------------ fit overlay
def test_fit_overlay_draws_both_series_and_their_residuals(tmp_path, figs):
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 101)
    pred = np.column_stack([np.sin(2 * np.pi * 3 * t), 0.5 * np.cos(2 * np.pi * 3 * t)]) * 1e-3
    meas = pred + rng.normal(0.0, 2e-5, pred.shape)
    out = tmp_path / "fit.png"
    plot.fit_overlay(t, meas, pred, out, labels=["u", "w"], title="tip", ylabel="tip deflection", unit="m")
    check_png(out)
    fig, = figs
    top, res = fig.axes
    rms = math.sqrt(np.mean((meas - pred) ** 2))
    assert f"{rms:.4g}" in top.get_title() and "m" in top.get_title()
    assert top.get_ylabel() == "tip deflection [m]" and res.get_xlabel() == "t [s]"
    # the residual panel holds measured - predicted of each series, at the measured times
    lines = [ln for ln in res.get_lines() if len(ln.get_xdata()) == len(t)]
    assert len(lines) == 2
    for k, ln in enumerate(lines):
        np.testing.assert_allclose(ln.get_xdata(), t)
        np.testing.assert_allclose(ln.get_ydata(), meas[:, k] - pred[:, k])
    # the legend gives each series' own RMS
    texts = [x.get_text() for x in top.get_legend().get_texts()]
    assert any(f"{math.sqrt(np.mean((meas[:, 1] - pred[:, 1]) ** 2)):.3g}" in s and s.startswith("w") for s in texts)


def test_fit_overlay_one_series_with_gaps(tmp_path, figs):
    t = np.arange(10.0)
    meas = t * 2.0
    meas[3] = np.nan                                   # a tracking gap: skipped, not an error
    plot.fit_overlay(t, meas, t * 2.0 + 0.5, tmp_path / "one.png", labels="speed", unit="m/s")
    check_png(tmp_path / "one.png")
    assert "RMS residual 0.5 m/s" in figs[0].axes[0].get_title()


@pytest.mark.parametrize("kw, name", [
    (dict(predicted=np.zeros((10, 3))), "predicted"),
    (dict(t=np.arange(9.0)), "measured"),
    (dict(labels=["a"]), "labels"),
    (dict(measured="fast"), "measured"),
])
def test_fit_overlay_bad_input_names_the_argument(tmp_path, kw, name):
    args = dict(t=np.arange(10.0), measured=np.zeros((10, 2)), predicted=np.ones((10, 2)))
    args.update(kw)
    out = tmp_path / "bad.png"
    with pytest.raises(InputError, match=name):
        plot.fit_overlay(args["t"], args["measured"], args["predicted"], out, labels=kw.get("labels"))
    assert os.listdir(tmp_path) == []


# -------------------------------------------------------------------------------- speed vs param
def test_speed_vs_parameter_points_errors_and_groups(tmp_path, figs):
    x = [0.22, 0.18, 0.20]                             # unsorted: drawn in order of x
    v = [0.055, 0.05, 0.06]
    se = [0.001, 0.002, 0.003]
    out = tmp_path / "speed.png"
    plot.speed_vs_parameter(x, v, out, xlabel="constraint length [m]", stderr=se, label="simulated",
                            groups={"measured": ([0.18, 0.2], [0.04, 0.05], [0.01, 0.02]),
                                    "model": ([0.18, 0.2], [0.045, 0.052])})
    check_png(out)
    ax = figs[0].axes[0]
    assert ax.get_xlabel() == "constraint length [m]" and ax.get_ylabel() == "mean speed [m/s]"
    data = ax.get_lines()
    np.testing.assert_allclose(data[0].get_xdata(), [0.18, 0.20, 0.22])
    np.testing.assert_allclose(data[0].get_ydata(), [0.05, 0.06, 0.055])
    # error bars: one vertical segment per point, +- its own stderr
    segs = [s for c in ax.collections for s in c.get_segments()]
    spans = sorted(round(float(s[1, 1] - s[0, 1]), 9) for s in segs)
    assert spans == sorted(round(2 * e, 9) for e in se + [0.01, 0.02])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["simulated", "measured", "model"]


@pytest.mark.parametrize("kw, name", [
    (dict(x=[1, 2], speed=[1, 2, 3]), "speed"),
    (dict(x=[1, 2], speed=[1, 2], stderr=[1, -1]), "stderr"),
    (dict(x=None, speed=None), "no data"),
    (dict(x=None, speed=None, groups={"a": ([1], [1, 2])}), "groups"),
])
def test_speed_vs_parameter_bad_input(tmp_path, kw, name):
    with pytest.raises(InputError, match=name):
        plot.speed_vs_parameter(kw.pop("x"), kw.pop("speed"), tmp_path / "s.png", xlabel="x [m]", **kw)
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------------- heat maps
# A hand-built table: material (categorical, in this order of first appearance) x frequency
# (numeric, given unsorted) -> speed; (Mold, 2.0) failed; (Dragon, 0.5) has no point at all.
TABLE = {("Mold", 1.0): 0.031, ("Mold", 0.5): 0.012, ("Dragon", 2.0): 0.072, ("Dragon", 1.0): 0.041,
         ("ABS", 2.0): 0.005, ("ABS", 0.5): 0.001, ("ABS", 1.0): 0.003}


def table_rows():
    rows = []
    order = [("Mold", 1.0), ("Dragon", 2.0), ("Mold", 0.5), ("ABS", 2.0), ("Mold", 2.0), ("Dragon", 1.0),
             ("ABS", 0.5), ("ABS", 1.0)]
    for i, (m, f) in enumerate(order):
        failed = (m, f) == ("Mold", 2.0)
        rows.append({"point": i, "material": m, "frequency": f, "speed": None if failed else TABLE[(m, f)],
                     "error": "simulation diverged at t = 0.1 s" if failed else "", "wall_time": 0.5})
    return rows


def test_heatmap_grid_puts_each_value_in_its_cell():
    g = plot.heatmap_grid(table_rows(), "material", "frequency", "speed")
    assert g.x_values == ("Mold", "Dragon", "ABS")      # categorical: order of appearance
    assert g.y_values == (0.5, 1.0, 2.0)                # numeric: sorted
    assert g.values.shape == (3, 3)
    for iy, f in enumerate(g.y_values):
        for ix, m in enumerate(g.x_values):
            if (m, f) in TABLE:
                assert g.values[iy, ix] == TABLE[(m, f)]
                assert not g.failed[iy, ix] and not g.missing[iy, ix]
            else:
                assert math.isnan(g.values[iy, ix])
    assert g.failed[2, 0] and g.n_failed[2, 0] == 1          # (Mold, 2.0)
    assert g.missing[0, 1] and g.n_points[0, 1] == 0         # (Dragon, 0.5)
    assert g.n_points.sum() == 8 and g.n_failed.sum() == 1


def test_heatmap_grid_reduces_cells_with_several_points_and_counts_partial_failures():
    rows = [{"a": 1, "b": "x", "m": 2.0, "error": ""}, {"a": 1, "b": "x", "m": 4.0, "error": ""},
            {"a": 1, "b": "x", "m": None, "error": "boom"}, {"a": 2, "b": "x", "m": 7.0, "error": ""},
            {"a": 2, "b": "x", "m": float("nan")}]       # no error column, NaN metric: failed too
    g = plot.heatmap_grid(rows, "a", "b", "m")
    assert g.values[0, 0] == 3.0 and g.n_points[0, 0] == 3 and g.n_failed[0, 0] == 1 and not g.failed[0, 0]
    assert g.values[0, 1] == 7.0 and g.n_failed[0, 1] == 1
    assert plot.heatmap_grid(rows, "a", "b", "m", reduce="max").values[0, 0] == 4.0
    with pytest.raises(InputError, match="reduce"):
        plot.heatmap_grid(rows, "a", "b", "m", reduce="sum")


def test_sweep_heatmap_image_is_the_grid_and_failed_cells_are_hatched(tmp_path, figs):
    out = tmp_path / "heat.png"
    plot.sweep_heatmap(table_rows(), "material", "frequency", "speed", out, clabel="speed [m/s]")
    check_png(out)
    ax = figs[0].axes[0]
    img = ax.get_images()[0].get_array()
    g = plot.heatmap_grid(table_rows(), "material", "frequency", "speed")
    np.testing.assert_array_equal(np.ma.filled(img, np.nan), g.values)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Mold", "Dragon", "ABS"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.5", "1", "2"]
    hatched = [p for p in ax.patches if p.get_hatch()]
    assert len(hatched) == 1
    assert hatched[0].get_xy() == (-0.5, 1.5)                # column Mold (0), row 2.0 (2)
    assert "1 failed" in figs[0]._suptitle.get_text()


def test_sweep_heatmap_facets_share_grid_and_colour_scale(tmp_path, figs):
    rows = []
    for i, (a, b, c) in enumerate((a, b, c) for c in ("left", "right") for a in (1, 2, 3) for b in (0.1, 0.2)):
        rows.append({"point": i, "a": a, "b": b, "c": c, "m": a * b * (10 if c == "right" else 1), "error": ""})
    rows[0]["error"], rows[0]["m"] = "diverged", None
    out = tmp_path / "facets.png"
    plot.sweep_heatmap(rows, "a", "b", "m", out, facet="c")
    check_png(out)
    panels = [ax for ax in figs[0].axes if ax.get_images()]
    assert [ax.get_title() for ax in panels] == ["c = left", "c = right"]
    for ax, c in zip(panels, ("left", "right")):
        im = ax.get_images()[0]
        assert im.norm.vmin == pytest.approx(0.2) and im.norm.vmax == pytest.approx(6.0)   # over both panels
        arr = np.ma.filled(im.get_array(), np.nan)
        for iy, b in enumerate((0.1, 0.2)):
            for ix, a in enumerate((1, 2, 3)):
                want = np.nan if (c, a, b) == ("left", 1, 0.1) else a * b * (10 if c == "right" else 1)
                np.testing.assert_allclose(arr[iy, ix], want)


def test_sweep_results_csv_round_trips_into_the_heatmap(tmp_path, monkeypatch, figs):
    """A real sweep's CSV (the sweep module's own writer, an evaluator of this module) reads back
    as the rows run_sweep returned; the heat map of the file equals that of the rows."""
    (tmp_path / "base.toml").write_text('name = "base"\n')
    (tmp_path / "s.toml").write_text(f"""
[sweep]
system = "{__name__}:fake_eval"
base = "base.toml"
[sweep.axes]
"geom.x" = [1.5, 4.0, 9.0]
"geom.kind" = ["a", "bad", "c"]
""")
    rows = sw.run_sweep(str(tmp_path / "s.toml"), tmp_path / "res.csv", progress=False, allow_code=True)
    back = plot.read_sweep_csv(tmp_path / "res.csv")
    assert len(back) == len(rows) == 9
    for r, b in zip(rows, back):
        assert set(b) == set(r)
        for k in r:
            if isinstance(r[k], float):
                assert b[k] == pytest.approx(r[k], rel=1e-15)
            else:
                assert b[k] == r[k]
    g_rows = plot.heatmap_grid(rows, "geom.x", "geom.kind", "speed")
    g_file = plot.heatmap_grid(back, "geom.x", "geom.kind", "speed")
    np.testing.assert_array_equal(g_rows.values, g_file.values)
    assert g_file.failed[1].all() and not g_file.failed[[0, 2]].any()    # the "bad" row failed
    np.testing.assert_allclose(g_file.values[2], [1.5 * 3, 4.0 * 3, 9.0 * 3])
    plot.sweep_heatmap(str(tmp_path / "res.csv"), "geom.x", "geom.kind", "speed", tmp_path / "res.png")
    check_png(tmp_path / "res.png")


def fake_eval(base, values):
    if values["geom.kind"] == "bad":
        raise InputError("geom.kind: bad")
    return {"speed": values["geom.x"] * {"a": 1.0, "c": 3.0}[values["geom.kind"]]}


@pytest.mark.parametrize("kw, name", [
    (dict(x_key="length"), "'length'"),
    (dict(y_key="amplitude"), "'amplitude'"),
    (dict(metric="thrust"), "'thrust'"),
    (dict(facet="material2"), "'material2'"),
])
def test_sweep_heatmap_missing_column_names_it(tmp_path, kw, name):
    args = dict(x_key="material", y_key="frequency", metric="speed", facet=None)
    args.update(kw)
    with pytest.raises(InputError, match=name):
        plot.sweep_heatmap(table_rows(), args["x_key"], args["y_key"], args["metric"], tmp_path / "h.png",
                           facet=args["facet"])
    assert os.listdir(tmp_path) == []


def test_bad_sweep_input(tmp_path):
    with pytest.raises(InputError, match="no rows"):
        plot.heatmap_grid([], "a", "b", "m")
    rows = table_rows()
    rows[1]["speed"] = "fast"
    with pytest.raises(InputError, match="'speed' of row 1"):
        plot.heatmap_grid(rows, "material", "frequency", "speed")
    with pytest.raises(InputError, match="no such sweep results file"):
        plot.read_sweep_csv(tmp_path / "nope.csv")
    (tmp_path / "ragged.csv").write_text("point,a,m,error,wall_time\n0,1,2,,0.1\n1,2\n")
    with pytest.raises(InputError, match="row 2"):
        plot.read_sweep_csv(tmp_path / "ragged.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty"):
        plot.read_sweep_csv(tmp_path / "empty.csv")


def test_sweep_plot_one_axis_marks_failures(tmp_path, figs):
    rows = [{"point": i, "k": k, "m": None if k == 3 else k * k, "error": "x" if k == 3 else ""}
            for i, k in enumerate([4, 1, 3, 2])]
    plot.sweep_plot(rows, ["k"], "m", tmp_path / "line.png")
    check_png(tmp_path / "line.png")
    ax = figs[0].axes[0]
    ok, bad = ax.get_lines()[:2]
    np.testing.assert_allclose(ok.get_xdata(), [1, 2, 4])
    np.testing.assert_allclose(ok.get_ydata(), [1, 4, 16])
    np.testing.assert_allclose(bad.get_xdata(), [3])


# ---------------------------------------------------------------------------------------- wrench
def test_wrench_timeseries_cycle_means_are_the_analytic_means(tmp_path, figs):
    f = 2.0
    t = np.linspace(0.0, 3.0, 3001)
    ph = 2 * np.pi * f * t
    F = np.column_stack([0.3 + np.sin(ph), -0.1 + 0.5 * np.cos(ph), 0.02 * np.sin(2 * ph)])
    M = np.column_stack([1e-3 * np.cos(ph), 2e-3 + 1e-3 * np.sin(ph), -5e-4 + 0 * t])
    out = tmp_path / "wrench.png"
    plot.wrench_timeseries(t, F, M, out, frequency=f, start=0.6)
    check_png(out)
    axF, axM = figs[0].axes
    assert axF.get_ylabel() == "base force [N]" and axM.get_ylabel() == "base torque [N m]"
    for ax, want in ((axF, [0.3, -0.1, 0.0]), (axM, [0.0, 2e-3, -5e-4])):
        segs = [s for c in ax.collections for s in getattr(c, "get_segments", lambda: [])()]
        assert len(segs) == 3
        for s, w in zip(segs, want):
            # whole cycles from 0.6 s: 4 cycles of 0.5 s -> 0.6 .. 2.6 s
            np.testing.assert_allclose(s[:, 0], [0.6, 2.6])
            assert s[0, 1] == pytest.approx(w, abs=1e-6)


def test_wrench_timeseries_without_frequency_and_bad_input(tmp_path):
    t = np.linspace(0, 1, 50)
    plot.wrench_timeseries(t, np.random.default_rng(1).normal(size=(50, 3)), np.zeros((50, 3)) + t[:, None],
                           tmp_path / "w.png")
    check_png(tmp_path / "w.png")
    with pytest.raises(InputError, match="force"):
        plot.wrench_timeseries(t, np.zeros((50, 2)), np.zeros((50, 3)), tmp_path / "x.png")
    with pytest.raises(InputError, match="cycle"):
        plot.wrench_timeseries(t, np.zeros((50, 3)), np.zeros((50, 3)), tmp_path / "x.png", frequency=0.5)
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------------------ paths in a plane
def test_trajectory_plane_paths_with_start_end_markers_and_heading(tmp_path, figs):
    th = np.linspace(0.0, np.pi, 60)
    a = np.column_stack([np.cos(th), np.sin(th)]) * 0.1
    b = np.column_stack([th * 0.01, -th * 0.02, np.zeros_like(th)])     # (T, 3): x, y plotted
    out = tmp_path / "paths.png"
    plot.trajectory_plane([("swimmer", a), ("drifter", b)], out, heading=[th + np.pi / 2, None])
    check_png(out)
    ax = figs[0].axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]" and ax.get_aspect() == 1.0
    lines = ax.get_lines()
    for k, p in enumerate((a, b[:, :2])):
        path, start, end = lines[3 * k: 3 * k + 3]
        np.testing.assert_allclose(np.column_stack([path.get_xdata(), path.get_ydata()]), p)
        assert (start.get_marker(), end.get_marker()) == ("o", "s")
        np.testing.assert_allclose([start.get_xdata()[0], start.get_ydata()[0]], p[0])
        np.testing.assert_allclose([end.get_xdata()[0], end.get_ydata()[0]], p[-1])
    q, = [c for c in ax.collections if hasattr(c, "U")]                 # arrows only on the first path
    ang = np.arctan2(q.V, q.U)
    idx = np.unique(np.linspace(0, 59, 10).astype(int))
    np.testing.assert_allclose(np.cos(ang - (th[idx] + np.pi / 2)), 1.0, atol=1e-9)


def test_trajectory_plane_single_array_and_bad_input(tmp_path):
    xy = np.column_stack([np.arange(5.0), np.arange(5.0) ** 2]) * 1e-2
    plot.trajectory_plane(xy, tmp_path / "one.png", equal=False)
    check_png(tmp_path / "one.png")
    with pytest.raises(InputError, match="heading"):
        plot.trajectory_plane(xy, tmp_path / "bad.png", heading=np.zeros(4))
    with pytest.raises(InputError, match="shape"):
        plot.trajectory_plane(np.zeros((5, 4)), tmp_path / "bad.png")
    with pytest.raises(InputError, match="output directory"):
        plot.trajectory_plane(xy, tmp_path / "no" / "bad.png")
    assert sorted(os.listdir(tmp_path)) == ["one.png"]


# ---------------------------------------------------------------------- prb-swim plot (re-plot CSVs)
def test_plot_commands_on_a_simulate_run(tmp_path, capsys):
    """`prb-swim simulate --plot` (plot_run), then `plot wrench` and `plot path` on its CSV."""
    run, png = tmp_path / "run.csv", tmp_path / "run.png"
    assert main(["simulate", os.path.join(MODELS, "flapping_strip.toml"), "--out", str(run), "--plot", str(png),
                 "--duration", "2.4", "--timestep", "4e-4", "--sample-rate", "200", "--set", "rod.links=4"]) == 0
    check_png(png)
    assert main(["plot", "wrench", str(run), "--frequency", "1.0", "--out", str(tmp_path / "w.png")]) == 0
    check_png(tmp_path / "w.png")
    assert main(["plot", "path", str(run), "--points", "tip,base", "--plane", "xz",
                 "--out", str(tmp_path / "p.png")]) == 0
    check_png(tmp_path / "p.png")
    assert "wrote" in capsys.readouterr().out
    assert main(["plot", "path", str(run), "--points", "fin", "--out", str(tmp_path / "q.png")]) == 2
    assert "--points" in capsys.readouterr().err
    (tmp_path / "other.csv").write_text("t,x\n0,1\n1,2\n")
    assert main(["plot", "wrench", str(tmp_path / "other.csv"), "--out", str(tmp_path / "q.png")]) == 2
    assert "base_fx" in capsys.readouterr().err
    assert not (tmp_path / "q.png").exists()
    assert read_csv(str(run))["t"][-1] == pytest.approx(2.4, abs=0.01)


def test_plot_sweep_command(tmp_path, capsys):
    with open(tmp_path / "res.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["point", "material", "frequency", "speed", "error", "wall_time"])
        for r in table_rows():
            w.writerow([r["point"], r["material"], repr(r["frequency"]), "" if r["speed"] is None else repr(r["speed"]),
                        r["error"], r["wall_time"]])
    out = tmp_path / "h.png"
    assert main(["plot", "sweep", str(tmp_path / "res.csv"), "--x", "material", "--y", "frequency",
                 "--metric", "speed", "--out", str(out)]) == 0
    check_png(out)
    assert main(["plot", "sweep", str(tmp_path / "res.csv"), "--x", "frequency", "--metric", "speed",
                 "--out", str(tmp_path / "l.png"), "--quiet"]) == 0
    check_png(tmp_path / "l.png")
    capsys.readouterr()
    assert main(["plot", "sweep", str(tmp_path / "res.csv"), "--x", "material", "--y", "frequency",
                 "--metric", "thrust", "--out", str(tmp_path / "x.png")]) == 2
    assert "'thrust'" in capsys.readouterr().err


# ------------------------------------------------------------------------- the spine's --plot
def spine_argv(cmd, plot_path, out=None, overrides=CHEAP, extra=()):
    """``prb-swim spine CMD`` with --plot (and --out), the cheap settings as --set."""
    argv = ["spine", cmd, "--plot", str(plot_path)] + (["--out", str(out)] if out else [])
    for o in overrides:
        argv += ["--set", o]
    return argv + list(extra)


def test_spine_states_plot(tmp_path, capsys):
    # extra joint damping: the states settle within the first 4 s (the plot, not the physics, is tested)
    png, js = tmp_path / "states.png", tmp_path / "states.json"
    assert main(spine_argv("states", png, js, CHEAP + ["rod.joint_damping=0.01"])) == 0
    check_png(png)
    assert js.exists()


def test_spine_threshold_plot(tmp_path, capsys):
    png = tmp_path / "thr.png"
    assert main(spine_argv("threshold", png, extra=["--tolerance-deg", "20"])) == 0
    check_png(png)


def test_spine_speed_plot(tmp_path, capsys):
    png = tmp_path / "speed.png"
    assert main(spine_argv("speed", png, overrides=CHEAP + ["simulation.duration=1.0"])) == 0
    check_png(png)
    assert "mean forward speed" in capsys.readouterr().out


def test_optimize_spine_plot(tmp_path, capsys):
    png, js = tmp_path / "opt.png", tmp_path / "opt.json"
    argv = ["optimize", "spine", "--length-bounds", "0.19", "0.23", "--amplitude-bounds-deg", "95", "120",
            "--max-simulations", "2", "--out", str(js), "--plot", str(png)]
    for o in CHEAP + ["simulation.duration=1.0"]:
        argv += ["--set", o]
    assert main(argv) == 0
    check_png(png)
    assert js.exists()


def test_spine_plot_into_a_missing_directory_fails_before_simulating(tmp_path, capsys):
    assert main(spine_argv("speed", tmp_path / "no" / "s.png", out=tmp_path / "s.json")) == 2
    assert "output directory" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []
