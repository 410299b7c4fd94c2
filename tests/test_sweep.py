"""Design sweeps (prb_swim.scale: designs, results, evaluators, executors, sweep; the CLI prb-swim sweep).

Independent references: the full factorial written out by hand, the Latin hypercube's defining
property (exactly one sample per stratum of every axis, in log for a log range) and SciPy's
qmc.LatinHypercube drawn directly, tomllib reading the
override literals back, an uninterrupted run as the reference for a crashed-and-resumed one, serial
against pooled runs, and for the rod evaluator physics: a fixed mount does not move, motor power is
positive and grows with the flapping frequency, and so does thrust.
"""
from __future__ import annotations

import math
import os
import textwrap

import numpy as np
import pytest

from scipy.stats import qmc

from prb_swim import scale as sw
from prb_swim.cli.main import main
from prb_swim.core.errors import InputError, SpecError
from prb_swim.engine.spec import overrides_for, parse_value, toml_literal
from prb_swim.scale import batch_executor, evaluators
from prb_swim.systems import registry
from prb_swim.systems.rod import evaluate_rod
import prb_swim
from prb_swim.scale import sweep as sweep_module

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "models", "sweep_example.toml")
FAKE = f"{__name__}:fake_eval"           # this module, as the sweep's "module:function" evaluator

# ---------------------------------------------------------------------------- a fake evaluator
CALLS: list = []          # the values of every in-process call
CRASH_AFTER = None        # raise Crash once this many calls were made


class Crash(Exception):
    """Not a prb_swim error: a bug (or a kill) that must stop the sweep."""


def fake_eval(base: str, values: dict) -> dict:
    assert os.path.isabs(base) and os.path.isfile(base)
    if CRASH_AFTER is not None and len(CALLS) >= CRASH_AFTER:
        raise Crash("killed")
    CALLS.append(dict(values))
    x = values["geom.x"]
    if x == "crash" and os.path.exists(os.path.join(os.path.dirname(base), "CRASH")):
        raise Crash("killed")          # (a marker file reaches worker processes; the counter does not)
    if x == "crash":
        raise InputError("geom.x: crash")
    if x == "bad":
        raise InputError("geom.x: not a size\n(second line)")
    if x == "nan":
        return {"b": float("nan"), "a": 1.0}
    if x == "bug":
        raise ZeroDivisionError("a bug")
    x, y, k = float(x), values.get("geom.y", 0.0), values.get("fixed.k", 1.0)
    return {"b": math.sqrt(x) / 3.0 * k + y, "a": x / 7.0 - y}      # b first: not alphabetical


@pytest.fixture(autouse=True)
def _reset():
    CALLS.clear()
    globals()["CRASH_AFTER"] = None
    yield
    globals()["CRASH_AFTER"] = None


def write_sweep(tmp_path, body: str, name: str = "study.toml", base: bool = True) -> str:
    if base:
        (tmp_path / "base.toml").write_text("name = \"base\"\n")
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return str(p)


def fake_sweep(tmp_path, axes: str, extra: str = "", fixed: str = "", name: str = "study.toml") -> str:
    return write_sweep(tmp_path, f"""
        [sweep]
        system = "{FAKE}"
        base = "base.toml"
        {extra}
        [sweep.axes]
        {axes}
        [sweep.fixed]
        {fixed}
        """, name)


def steady_clock(monkeypatch, step=0.25):
    """Make every point's wall_time exactly ``step`` (so two runs can be compared byte for byte)."""
    t = [0.0]

    def clock():
        t[0] += step
        return t[0]

    monkeypatch.setattr(evaluators, "clock", clock)


def read(path) -> str:
    """The results file without its ``# fingerprint: ...`` comment line."""
    with open(path, encoding="utf-8", newline="") as fh:
        return "".join(line for line in fh if not line.startswith("# fingerprint:"))


def run_sweep(*args, **kw):
    """``sw.run_sweep`` trusting this file's "module:function" evaluators (``allow_code``)."""
    return sw.run_sweep(*args, allow_code=True, **kw)


class Notes:
    """A progress(done, total, note) callback that keeps every call."""

    def __init__(self):
        self.calls = []

    def __call__(self, done, total, note=""):
        self.calls.append((done, total, note))

    @property
    def notes(self) -> str:
        return "\n".join(n for _, _, n in self.calls if n)


# ------------------------------------------------------------------------------------ the design
def test_grid_is_the_full_factorial_last_axis_fastest(tmp_path):
    s = sw.load_sweep(fake_sweep(tmp_path, '"geom.x" = [1, 2.5, 4]\n"geom.y" = ["u", "v"]\n"flag" = [true, false]'))
    assert s.name == "study" and s.system == FAKE and s.base == str(tmp_path / "base.toml")
    assert s.keys == ("geom.x", "geom.y", "flag") and s.size == 12
    pts = sw.design_points(s)
    expect = [(x, y, f) for x in (1, 2.5, 4) for y in ("u", "v") for f in (True, False)]
    assert [tuple(p.values()) for p in pts] == expect
    assert all(list(p) == ["geom.x", "geom.y", "flag"] for p in pts)
    assert isinstance(pts[0]["geom.x"], int) and isinstance(pts[2 * 2]["geom.x"], float)


def _lhs(tmp_path, design="lhs", seed=3, samples=20, name="lhs.toml"):
    return sw.load_sweep(fake_sweep(tmp_path, """
        "geom.x" = { low = 1.0, high = 3.0 }
        "geom.k" = { low = 1e-9, high = 1e-8, log = true }
        "geom.shape" = ["a", "b"]
        "rod.links" = { low = 2, high = 5, integer = true }
        """, f'design = "{design}"\nsamples = {samples}\nseed = {seed}', name=name))


def test_lhs_is_seeded_stratified_and_within_ranges(tmp_path):
    s = _lhs(tmp_path)
    pts = sw.design_points(s)
    assert len(pts) == 20 and pts == sw.design_points(_lhs(tmp_path, name="again.toml"))
    assert pts != sw.design_points(_lhs(tmp_path, seed=4, name="other.toml"))
    x = np.array([p["geom.x"] for p in pts])
    k = np.array([p["geom.k"] for p in pts])
    assert np.all((x >= 1.0) & (x <= 3.0)) and np.all((k >= 1e-9) & (k <= 1e-8))
    # Latin hypercube: one sample in each of the 20 strata; for the log axis, strata in log
    assert sorted(np.floor((x - 1.0) / 2.0 * 20).astype(int)) == list(range(20))
    assert sorted(np.floor(np.log10(k / 1e-9) * 20).astype(int)) == list(range(20))
    shapes = [p["geom.shape"] for p in pts]
    assert shapes.count("a") == shapes.count("b") == 10
    links = [p["rod.links"] for p in pts]
    assert all(type(n) is int for n in links) and sorted(set(links)) == [2, 3, 4, 5]
    assert all(links.count(n) == 5 for n in (2, 3, 4, 5))
    # the points are SciPy's scrambled Latin hypercube of the same seed, mapped onto the axes
    u = qmc.LatinHypercube(d=4, rng=3).random(20)
    assert np.array_equal(x, np.clip(1.0 + 2.0 * u[:, 0], 1.0, 3.0))
    assert shapes == ["a" if v < 0.5 else "b" for v in u[:, 2]]


def test_random_design_is_seeded_and_within_ranges(tmp_path):
    s = _lhs(tmp_path, design="random", samples=200)
    pts = sw.design_points(s)
    assert pts == sw.design_points(_lhs(tmp_path, design="random", samples=200, name="again.toml"))
    x = np.array([p["geom.x"] for p in pts])
    k = np.array([p["geom.k"] for p in pts])
    assert np.all((x >= 1.0) & (x <= 3.0)) and np.all((k >= 1e-9) & (k <= 1e-8))
    # log-uniform: the median sits near the geometric mean, not the arithmetic one (5.5e-9)
    assert abs(math.log10(np.median(k) / math.sqrt(1e-17))) < 0.15
    assert {p["geom.shape"] for p in pts} == {"a", "b"}
    assert {p["rod.links"] for p in pts} == {2, 3, 4, 5}


@pytest.mark.parametrize("extra,axes,fixed,key", [
    ("colour = 1", '"geom.x" = [1]', "", "sweep.colour"),
    ("", '"geom.x" = []', "", "sweep.axes.geom.x"),
    ("", '"geom.x" = 3', "", "sweep.axes.geom.x"),
    ("", '"geom.x" = [1, 1]', "", "sweep.axes.geom.x"),
    ("", '"geom.x" = [[1, 2]]', "", "sweep.axes.geom.x"),
    ("", '"geom.x" = { low = 1.0, high = 2.0 }', "", "sweep.axes.geom.x"),      # a range in a grid
    ("", 'geom.x = [1]', "", "sweep.axes.geom.x"),          # unquoted: a table geom with a key x
    ('design = "lhs"\nsamples = 4', '"geom.x" = { low = 2.0, high = 1.0 }', "", "sweep.axes.geom.x"),
    ('design = "lhs"\nsamples = 4', '"geom.x" = { low = 0.0, high = 1.0, log = true }', "", "sweep.axes.geom.x.low"),
    ('design = "lhs"\nsamples = 4', '"geom.x" = { low = 1.0, hi = 2.0 }', "", "sweep.axes.geom.x.hi"),
    ('design = "sobol"', '"geom.x" = [1]', "", "sweep.design"),
    ('design = "lhs"\nsamples = 0', '"geom.x" = [1]', "", "sweep.samples"),
    ('design = "lhs"', '"geom.x" = [1]', "", "sweep.samples"),
    ("samples = 4", '"geom.x" = [1]', "", "sweep.samples"),                      # grid: no samples
    ('metrics = ["a", "a"]', '"geom.x" = [1]', "", "sweep.metrics"),
    ("workers = 0", '"geom.x" = [1]', "", "sweep.workers"),
    ("", '"geom.x" = [1]', '"geom.x" = 2', "sweep.fixed.geom.x"),
    ("", '"geom..x" = [1]', "", "sweep.axes.geom..x"),
])
def test_bad_sweep_files_name_the_key(tmp_path, extra, axes, fixed, key):
    path = fake_sweep(tmp_path, axes, extra, fixed)
    with pytest.raises(SpecError) as e:
        sw.load_sweep(path)
    assert e.value.key == key and str(e.value).startswith(key + ":") and "\n" not in str(e.value)


def test_bad_files_and_systems_name_the_file_or_key(tmp_path):
    with pytest.raises(SpecError, match="sweep.base: .*nothere.toml: no such file"):
        sw.load_sweep(write_sweep(tmp_path, '[sweep]\nbase = "nothere.toml"\n[sweep.axes]\n"a.b" = [1]\n'))
    with pytest.raises(SpecError, match="sweep.system"):
        sw.load_sweep(write_sweep(tmp_path, '[sweep]\nsystem = "no such"\nbase = "base.toml"\n'
                                            '[sweep.axes]\n"a.b" = [1]\n'))
    with pytest.raises(SpecError, match="missing.toml: no such file"):
        sw.load_sweep(str(tmp_path / "missing.toml"))
    with pytest.raises(SpecError, match="broken.toml: broken TOML"):
        sw.load_sweep(write_sweep(tmp_path, "[sweep\n", name="broken.toml"))
    with pytest.raises(SpecError, match=r'sweep.axes.geom.x: unknown key .*quote dotted axis keys'):
        sw.load_sweep(write_sweep(tmp_path, '[sweep]\nbase = "base.toml"\n[sweep.axes]\ngeom.x = [1]\n'))
    with pytest.raises(SpecError, match="extra"):       # only a [sweep] table
        sw.load_sweep(write_sweep(tmp_path, '[sweep]\nbase = "base.toml"\n[sweep.axes]\n"a.b" = [1]\n[extra]\n'))
    # a well-formed import string whose module does not exist: fails before any output is written
    path = write_sweep(tmp_path, '[sweep]\nsystem = "no_such_module_xyz:f"\nbase = "base.toml"\n'
                                 '[sweep.axes]\n"a.b" = [1]\n', name="nomod.toml")
    out = tmp_path / "out.csv"
    with pytest.raises(SpecError, match="sweep.system: cannot load the evaluator no_such_module_xyz:f"):
        run_sweep(path, out, progress=False)
    assert not out.exists()


def test_registry_names_and_import_strings(tmp_path, monkeypatch):
    fake = registry.System("fake", "a test system", lambda data: False, build=None, evaluate=fake_eval)
    monkeypatch.setitem(registry.SYSTEMS, "fake", fake)
    path = write_sweep(tmp_path, '[sweep]\nsystem = "fake"\nbase = "base.toml"\n[sweep.axes]\n"geom.x" = [4.0]\n')
    rows = run_sweep(path, tmp_path / "r.csv", progress=False)
    assert rows[0]["b"] == pytest.approx(2.0 / 3.0) and rows[0]["error"] == ""
    assert sw.resolve_system("rod") is evaluate_rod is registry.get("rod").evaluate
    assert sw.resolve_system(FAKE) is fake_eval                   # an import string, through import_evaluator
    assert sw.batchable("rod") and not sw.batchable("fake") and not sw.batchable(FAKE)
    with pytest.raises(SpecError, match="sweep.system: system 'vehicle' has no sweep evaluator"):
        sw.resolve_system("vehicle")
    with pytest.raises(SpecError, match="sweep.system: must be one of .*rod, fake or a .module:function. "
                                        "import string, got .vehicle."):
        sw.load_sweep(write_sweep(tmp_path, '[sweep]\nsystem = "vehicle"\nbase = "base.toml"\n'
                                            '[sweep.axes]\n"a.b" = [1]\n', name="vehicle.toml"))


@pytest.mark.parametrize("value", ["plain", 'quo"te\\back\nslash é', 1, -3, 2.5, 1e-9, 1e300, True, False,
                                   [1, 2.5, "x"], {"shape": "rectangle", "width": 0.04}, [[1, 2], [3]]])
def test_override_literals_read_back_as_toml(value):
    lit = toml_literal(value)
    assert parse_value(lit) == value and type(parse_value(lit)) is type(value)
    assert overrides_for({"a.b": value}) == [f"a.b={lit}"]


# ------------------------------------------------------------------------------------ running
def test_results_columns_values_and_fixed(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0]\n"geom.y" = [0.5, 2.0]', fixed='"fixed.k" = 2.0')
    out = tmp_path / "r.csv"
    rows = run_sweep(path, out, progress=False)
    lines = read(out).splitlines()
    assert lines[0] == "point,geom.x,geom.y,b,a,error,wall_time"      # metrics as the evaluator returned them
    assert [r["point"] for r in rows] == [0, 1, 2, 3]
    for r, (x, y) in zip(rows, [(1.0, 0.5), (1.0, 2.0), (4.0, 0.5), (4.0, 2.0)]):
        assert (r["geom.x"], r["geom.y"]) == (x, y)
        assert r["b"] == math.sqrt(x) / 3.0 * 2.0 + y and r["a"] == x / 7.0 - y
        assert r["error"] == "" and r["wall_time"] >= 0.0
    assert CALLS[0] == {"fixed.k": 2.0, "geom.x": 1.0, "geom.y": 0.5}
    cells = lines[2].split(",")
    assert float(cells[3]) == rows[1]["b"] and float(cells[4]) == rows[1]["a"]   # repr: exact round trip
    # keep only the metrics asked for, in the order asked
    path2 = fake_sweep(tmp_path, '"geom.x" = [1.0]', 'metrics = ["a"]', name="only_a.toml")
    rows = run_sweep(path2, tmp_path / "a.csv", progress=False)
    assert read(tmp_path / "a.csv").splitlines()[0] == "point,geom.x,a,error,wall_time"
    assert "b" not in rows[0] and rows[0]["a"] == 1.0 / 7.0


def test_failing_points_are_recorded_and_the_sweep_goes_on(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bad", "nan", 9.0]', 'metrics = ["a", "b", "c"]')
    out = tmp_path / "r.csv"
    rows = run_sweep(path, out, progress=False)
    assert len(CALLS) == 4
    assert rows[0]["error"] == "the evaluator returned no metric 'c'" and rows[0]["a"] is None
    assert rows[1]["error"] == "InputError: geom.x: not a size (second line)"
    assert rows[2]["error"] == "metric b is NaN" and rows[2]["a"] is None
    lines = read(out).splitlines()
    assert len(lines) == 5 and lines[2].startswith("1,bad,,,,InputError: geom.x: not a size (second line),")
    # with the metrics the evaluator gives, the good points succeed
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bad", 9.0]', name="ok.toml")
    rows = run_sweep(path, tmp_path / "ok.csv", progress=False)
    assert [bool(r["error"]) for r in rows] == [False, True, False]
    assert rows[2]["b"] == 1.0 and rows[1]["b"] is None
    # any other exception is a bug: it propagates, and the points done before are in the file
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bug", 9.0]', name="bug.toml")
    with pytest.raises(ZeroDivisionError):
        run_sweep(path, tmp_path / "bug.csv", progress=False)
    lines = read(tmp_path / "bug.csv").splitlines()
    assert len(lines) == 2 and lines[1].startswith("0,1.0,")


def test_resume_after_a_crash_equals_an_uninterrupted_run(tmp_path, monkeypatch):
    steady_clock(monkeypatch)
    path = fake_sweep(tmp_path, '"geom.x" = [2.0, "bad", 3.0]\n"geom.y" = [0.1, 0.3]')
    ref = tmp_path / "ref.csv"
    ref_rows = run_sweep(path, ref, progress=False)
    assert len(CALLS) == 6 and sum(bool(r["error"]) for r in ref_rows) == 2
    CALLS.clear()
    out = tmp_path / "out.csv"
    globals()["CRASH_AFTER"] = 4
    with pytest.raises(Crash):
        run_sweep(path, out, progress=False)
    assert len(read(out).splitlines()) == 1 + 4              # every completed point is in the file
    globals()["CRASH_AFTER"] = None
    done = [dict(c) for c in CALLS]
    CALLS.clear()
    rows = run_sweep(path, out, progress=False)
    assert read(out) == read(ref) and rows == ref_rows
    assert len(CALLS) == 2 and not any(c in done for c in CALLS)   # the done points were not rerun
    # a finished sweep reruns nothing; failed points only with retry_failed
    CALLS.clear()
    assert run_sweep(path, out, progress=False) == ref_rows and CALLS == []
    rows = run_sweep(path, out, progress=False, retry_failed=True)
    assert [c["geom.x"] for c in CALLS] == ["bad", "bad"] and read(out) == read(ref)


def test_rows_that_no_longer_match_the_design_are_rerun(tmp_path, capsys):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 2.0, 3.0]')
    out = tmp_path / "r.csv"
    run_sweep(path, out, progress=False)
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 2.5, 3.0]')        # same columns, one value changed
    CALLS.clear()
    notes = Notes()
    rows = run_sweep(path, out, progress=notes)
    assert [c["geom.x"] for c in CALLS] == [2.5] and rows[1]["geom.x"] == 2.5
    assert "dropping 1 row" in notes.notes and "2 already in" in notes.notes
    assert capsys.readouterr().err == ""                          # the library prints nothing
    assert read(out).splitlines()[2].startswith("1,2.5,")


@pytest.mark.parametrize("header,row", [("point,geom.z,b,a,error,wall_time", "0,1.0,2.0,3.0,,0.5"),  # other axes
                                        ("point,geom.x,c,error,wall_time", "0,1.0,2.0,,0.5"),      # other metrics
                                        ("time,speed", "0,1.0")])                  # not a sweep's file
def test_a_results_file_of_another_sweep_is_left_untouched(tmp_path, header, row):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 2.0]', 'metrics = ["b", "a"]' if "c" in header else "")
    out = tmp_path / "r.csv"
    out.write_text(header + "\n" + row + "\n")
    before = read(out)
    with pytest.raises(InputError, match="r.csv: not this sweep's results"):
        run_sweep(path, out, progress=False)
    assert read(out) == before and CALLS == []


def test_two_workers_write_the_same_results_as_one(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bad", 4.0, 9.0]')
    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    rows1 = run_sweep(path, one, workers=1, progress=False)
    rows2 = run_sweep(path, two, workers=2, progress=False)

    def strip(text):      # wall_time (last column) is the only thing that may differ
        return [ln.rsplit(",", 1)[0] for ln in text.splitlines()]

    assert strip(read(one)) == strip(read(two))
    assert [{k: v for k, v in r.items() if k != "wall_time"} for r in rows1] == \
           [{k: v for k, v in r.items() if k != "wall_time"} for r in rows2]


def test_progress_goes_to_the_callback_and_the_library_prints_nothing(tmp_path, capsys):
    path = fake_sweep(tmp_path, '"geom.x" = [' + ", ".join(f"{i}.0" for i in range(1, 51)) + "]")
    notes = Notes()
    run_sweep(path, tmp_path / "r.csv", progress=notes)
    cap = capsys.readouterr()
    assert cap.err == "" and cap.out == ""
    first, points = notes.calls[0], notes.calls[1:]
    assert first == (0, 50, "sweep study: 50 points (grid, " + FAKE + ")")
    assert points == [(i, 50, "") for i in range(1, 51)]
    # resumed: the note says how many points the file holds; nothing reruns
    notes = Notes()
    run_sweep(path, tmp_path / "r.csv", progress=notes)
    assert notes.calls == [(50, 50, "sweep study: 50 points (grid, " + FAKE + "), 50 already in "
                                    + str(tmp_path / "r.csv"))]
    with pytest.raises(InputError, match="progress: must be a callback"):
        run_sweep(path, tmp_path / "q.csv", progress="yes")


def test_bad_run_arguments(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0]')
    with pytest.raises(InputError, match="workers"):
        run_sweep(path, tmp_path / "r.csv", workers=0, progress=False)
    with pytest.raises(InputError, match="executor"):
        run_sweep(path, tmp_path / "r.csv", executor="slurm", progress=False)
    with pytest.raises(InputError, match="output directory"):
        run_sweep(path, tmp_path / "no" / "r.csv", progress=False)
    assert CALLS == []


# ---------------------------------------------------------------------------------------- CLI
def test_cli_runs_and_summarises(tmp_path, capsys):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bad"]')
    out = tmp_path / "r.csv"
    assert main(["sweep", "--allow-code", path, "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out.count("\n") == 1
    assert cap.out.startswith("sweep study: 2 points, 1 failed") and "wall time" in cap.out
    assert cap.err.startswith("sweep study: 2 points (grid, ")          # the library's note, shown by the CLI
    CALLS.clear()
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--quiet", "--retry-failed", "--workers", "1"]) == 0
    assert [c["geom.x"] for c in CALLS] == ["bad"]
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""                              # --quiet: nothing


def test_cli_missing_sweep_file_is_bad_input(tmp_path, capsys):
    missing = str(tmp_path / "nothere.toml")
    assert main(["sweep", "--allow-code", missing, "--out", str(tmp_path / "r.csv")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nothere.toml: no such file" in err
    assert main(["sweep", "--allow-code", missing, "--out", str(tmp_path / "r.csv"), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["sweep", "--allow-code", missing, "--out", str(tmp_path / "no" / "r.csv")]) == 2
    assert "output directory" in capsys.readouterr().err
    assert not (tmp_path / "r.csv").exists()


# ------------------------------------------------------------------------ the rod evaluator
def test_rod_example_sweep_is_physical(tmp_path):
    s = sw.load_sweep(EXAMPLE)
    assert s.system == "rod" and s.size == 4 and os.path.isfile(s.base)
    out = tmp_path / "example.csv"
    rows = run_sweep(s, out, progress=False)
    assert read(out).splitlines()[0] == "point,motor.frequency,rod.links,thrust,power,tip_amplitude,error,wall_time"
    assert [r["error"] for r in rows] == [""] * 4
    by = {(r["motor.frequency"], r["rod.links"]): r for r in rows}
    for r in rows:
        assert r["power"] > 0 and math.isfinite(r["thrust"])
        assert 0 < r["tip_amplitude"] < 0.17                          # a 0.17 m strip
    for n in (3, 5):
        slow, fast = by[(2.0, n)], by[(4.0, n)]
        assert fast["power"] > 2 * slow["power"]                     # drag-dominated: ~f^3
        assert fast["thrust"] > slow["thrust"] and fast["thrust"] > 0


def test_evaluate_rod_metrics_and_errors():
    base = os.path.join(ROOT, "models", "flapping_strip.toml")
    m = evaluate_rod(base, {"simulation.duration": 0.5, "rod.links": 3, "motor.frequency": 4.0})
    assert list(m) == ["speed", "thrust", "power", "tip_amplitude"]
    assert abs(m["speed"]) < 1e-9                                    # the hinge mount is fixed
    assert m["power"] > 0 and m["tip_amplitude"] > 0
    with pytest.raises(InputError, match="whole cycle"):              # the second half: 0.1 s < 1 / 2 Hz
        evaluate_rod(base, {"simulation.duration": 0.2, "rod.links": 3, "motor.frequency": 2.0})
    with pytest.raises(SpecError, match="rod.links"):
        evaluate_rod(base, {"rod.links": "many"})


# ------------------------------------------------------------------------------- the executors
ROD_SWEEP = """
    [sweep]
    system = "rod"
    base = "{base}"
    metrics = ["thrust", "power", "tip_amplitude"]
    [sweep.axes]
    "motor.frequency" = [8.0, 0.5, 10.0]
    "rod.joint_damping" = [4.5e-4, 1e-3]
    [sweep.fixed]
    "rod.links" = 3
    "simulation.duration" = 0.25
    "simulation.sample_rate" = 400.0
    """


def rod_sweep(tmp_path, name="rod.toml") -> str:
    base = os.path.join(ROOT, "models", "flapping_strip.toml")
    return write_sweep(tmp_path, ROD_SWEEP.format(base=base), name, base=False)


def without_wall(text: str) -> list:
    return [ln.rsplit(",", 1)[0] for ln in text.splitlines()]


def test_executors_give_the_same_results_on_a_rod_sweep(tmp_path):
    """Serial, a process pool and the batched path (dask: tests/test_dask.py) on one small sweep:
    the same rows, the same failure (0.5 Hz: no whole cycle in the second half of 0.25 s)."""
    path = rod_sweep(tmp_path)
    serial = run_sweep(path, tmp_path / "serial.csv", progress=False)
    pooled = run_sweep(path, tmp_path / "pool.csv", workers=2, progress=False)
    notes = Notes()
    batched = run_sweep(path, tmp_path / "batch.csv", executor="batch", progress=notes)
    assert "batch: 6 points in 1 batch(es) of one model structure" in notes.notes
    assert without_wall(read(tmp_path / "serial.csv")) == without_wall(read(tmp_path / "pool.csv"))
    assert [r["error"] for r in serial] == [""] * 2 + ["InputError: t: less than one whole cycle of 0.5 Hz "
                                                        "after t = 0.125 s"] * 2 + [""] * 2
    for a, b, c in zip(serial, pooled, batched):
        assert a["error"] == b["error"] == c["error"]
        for m in ("thrust", "power", "tip_amplitude"):
            assert a[m] == b[m]
            if a[m] is None:
                assert c[m] is None
            else:
                assert c[m] == pytest.approx(a[m], rel=1e-9, abs=1e-15)
    assert serial[0]["power"] > 0 and serial[0]["thrust"] != serial[1]["thrust"]


def test_batch_executor_resumes_after_a_crash(tmp_path, monkeypatch):
    steady_clock(monkeypatch)
    path = rod_sweep(tmp_path)
    ref = tmp_path / "ref.csv"
    ref_rows = run_sweep(path, ref, executor="batch", batch_size=2, progress=False)
    real = batch_executor.evaluate
    calls = []

    def crash_on_second(*args, **kw):
        calls.append(len(args[1]))
        if len(calls) == 2:
            raise Crash("killed")
        return real(*args, **kw)

    monkeypatch.setattr(batch_executor, "evaluate", crash_on_second)
    out = tmp_path / "out.csv"
    with pytest.raises(Crash):
        run_sweep(path, out, executor="batch", batch_size=2, progress=False)
    assert len(read(out).splitlines()) == 1 + 2                  # the first batch of two is in the file
    calls.clear()
    monkeypatch.setattr(batch_executor, "evaluate", real)
    rows = run_sweep(path, out, executor="batch", batch_size=2, progress=False)
    assert read(out) == read(ref) and rows == ref_rows


def test_batch_executor_on_two_workers_gives_the_one_process_results(tmp_path):
    """Batches on the process pool (spawned workers rebuild the models) against one process."""
    path = rod_sweep(tmp_path)
    one = run_sweep(path, tmp_path / "one.csv", executor="batch", batch_size=2)
    notes = Notes()
    two = run_sweep(path, tmp_path / "two.csv", executor="batch", batch_size=2, workers=2, progress=notes)
    assert "6 points in 3 batch(es) of one model structure (chunk 1), 2 workers" in notes.notes
    assert without_wall(read(tmp_path / "one.csv")) == without_wall(read(tmp_path / "two.csv"))
    assert [r["error"] for r in one] == [r["error"] for r in two]


def test_process_pool_resumes_after_a_crash(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0, "crash", 9.0, 16.0, "bad"]')
    ref = tmp_path / "ref.csv"
    run_sweep(path, ref, workers=2, progress=False)          # no marker: "crash" is a plain bad value
    (tmp_path / "CRASH").write_text("")
    out = tmp_path / "out.csv"
    with pytest.raises(Crash):
        run_sweep(path, out, workers=2, progress=False)
    done = len(read(out).splitlines()) - 1
    assert done < 6
    os.remove(tmp_path / "CRASH")
    run_sweep(path, out, workers=2, progress=False)
    assert without_wall(read(out)) == without_wall(read(ref))


def test_batch_executor_falls_back_to_the_process_pool(tmp_path):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, "bad", 4.0]')
    notes = Notes()
    rows = run_sweep(path, tmp_path / "b.csv", executor="batch", progress=notes)
    assert "has no batched evaluator; running its points on the process pool" in notes.notes
    ref = run_sweep(path, tmp_path / "p.csv", progress=False)
    assert without_wall(read(tmp_path / "b.csv")) == without_wall(read(tmp_path / "p.csv"))
    assert [r["error"] == "" for r in rows] == [True, False, True] and rows[2]["b"] == ref[2]["b"]


def test_batch_executor_runs_lone_structures_on_the_process_pool(tmp_path):
    base = os.path.join(ROOT, "models", "flapping_strip.toml")
    path = write_sweep(tmp_path, f"""
        [sweep]
        base = "{base}"
        metrics = ["power"]
        [sweep.axes]
        "rod.links" = [2, 3]
        "motor.frequency" = [8.0, 9.0]
        "simulation.integrator" = ["implicitfast", "rk4"]
        [sweep.fixed]
        "simulation.duration" = 0.25
        """, base=False)
    notes = Notes()
    rows = run_sweep(path, tmp_path / "r.csv", executor="batch", progress=notes)
    assert "4 points in 2 batch(es)" in notes.notes
    assert "4 point(s) share their model structure with no other" in notes.notes
    ref = run_sweep(path, tmp_path / "s.csv", progress=False)
    for a, b in zip(ref, rows):
        assert b["power"] == pytest.approx(a["power"], rel=1e-9) and a["error"] == b["error"] == ""


# ------------------------------------------------------------------------------ the Python API
def test_sweep_function_grid_lhs_and_points(tmp_path):

    (tmp_path / "base.toml").write_text("name = \"base\"\n")
    base = str(tmp_path / "base.toml")
    tab = sw.sweep(base, {"geom.x": [1.0, 4.0], "geom.y": [0.5, 2.0]}, ["a"], system=FAKE, fixed={"fixed.k": 2.0})
    assert tab.columns == ["point", "geom.x", "geom.y", "a", "error", "wall_time"] and len(tab) == 4
    assert tab.inputs == ("geom.x", "geom.y") and tab.metrics == ("a",) and tab.path is None
    assert list(tab["a"]) == [x / 7.0 - y for x in (1.0, 4.0) for y in (0.5, 2.0)]
    assert tab[1]["geom.y"] == 2.0 and tab.failed == [] and "4 points" in repr(tab)
    # prb_swim.sweep is this function, and the module prb_swim.scale.sweep is callable as it

    assert prb_swim.sweep is sw.sweep.sweep and callable(prb_swim.scale.sweep) and prb_swim.scale.sweep is sweep_module
    assert list(sweep_module(base, {"geom.x": [9.0]}, system=FAKE)["b"]) == [1.0]
    # a Latin hypercube over a range, written to a results file (resumed by a second call)
    out = tmp_path / "lhs.csv"
    lhs = sw.sweep(base, {"geom.x": (1.0, 3.0)}, samples=8, seed=2, system=FAKE, out=out)
    x = lhs["geom.x"]
    assert len(lhs) == 8 and sorted(np.floor((x - 1.0) / 2.0 * 8).astype(int)) == list(range(8))
    CALLS.clear()
    again = sw.sweep(base, {"geom.x": (1.0, 3.0)}, samples=8, seed=2, system=FAKE, out=out)
    assert CALLS == [] and again.rows == lhs.rows and again.path == str(out)
    # explicit points, in the order given, failures recorded
    pts = sw.sweep(base, samples=[{"geom.x": 4.0, "geom.y": 1.0}, {"geom.x": "bad", "geom.y": 1.0},
                                  {"geom.x": 1.0, "geom.y": 0.0}], system=FAKE)
    assert [r["geom.x"] for r in pts] == [4.0, "bad", 1.0]
    assert pts["b"][0] == pytest.approx(2.0 / 3.0 + 1.0) and math.isnan(pts["b"][1]) and len(pts.failed) == 1
    assert pts["geom.x"].dtype == object


@pytest.mark.parametrize("kwargs,key", [
    ({}, "sweep.axes"),
    ({"grid": {"geom.x": [1.0]}, "samples": [{"geom.x": 1.0}]}, "sweep.samples"),
    ({"samples": [{"geom.x": 1.0}, {"geom.y": 2.0}]}, "sweep.samples"),
    ({"grid": {"geom.x": (1.0, 2.0, 3.0)}, "samples": 4}, "sweep.axes.geom.x"),
    ({"grid": {"geom.x": (2.0, 1.0)}, "samples": 4}, "sweep.axes.geom.x"),
    ({"grid": {"geom.x": [1.0]}, "design": "lhs"}, "sweep.samples"),
])
def test_sweep_function_bad_designs_name_the_key(tmp_path, kwargs, key):
    (tmp_path / "base.toml").write_text("name = \"base\"\n")
    with pytest.raises(SpecError) as e:
        sw.sweep(str(tmp_path / "base.toml"), system=FAKE, **kwargs)
    assert e.value.key == key


def test_cli_executor_options(tmp_path, capsys):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0]')
    out = tmp_path / "r.csv"
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--executor", "batch"]) == 0
    assert capsys.readouterr().out.startswith("sweep study: 2 points, 0 failed")
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--scheduler: only with --executor dask" in capsys.readouterr().err
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--executor", "batch", "--chunk", "0"]) == 2
    assert "--chunk" in capsys.readouterr().err
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--executor", "slurm"]) == 2
    assert "--executor" in capsys.readouterr().err


def test_cli_plot(tmp_path, capsys):
    path = fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0, 9.0]')
    png = tmp_path / "r.png"
    assert main(["sweep", "--allow-code", path, "--out", str(tmp_path / "r.csv"), "--plot", str(png), "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = fake_sweep(tmp_path, '"geom.x" = ["bad"]', name="bad.toml")
    assert main(["sweep", "--allow-code", bad, "--out", str(tmp_path / "b.csv"), "--plot", str(tmp_path / "b.png")]) == 0
    assert "no plot: no successful point" in capsys.readouterr().err and not (tmp_path / "b.png").exists()
