"""Design sweeps: run one evaluator per point of a grid, Latin-hypercube or random design.

A sweep file (TOML, one ``[sweep]`` table; see README, "Design sweeps") names a base spec, the
*system* that evaluates a point, the axes (dotted spec keys and their values or ranges) and fixed
overrides. :func:`run_sweep` evaluates every point and keeps a results CSV that is rewritten
atomically after every completed point, so an interrupted sweep resumes where it stopped and the
finished file is the same, byte for byte, as an uninterrupted run's. Points run on an *executor*:

- ``"process"``: in this process, or on a pool of ``workers`` spawned processes;
- ``"batch"``: the points whose models share one structure (they differ in values only) are
  stepped together by :mod:`prb_swim.engine.batch` (``system = "rod"``); the others, and systems without
  a batched evaluator, run as "process" (with a note);
- ``"dask"``: one task per point on dask.distributed, a LocalCluster or the cluster at
  ``scheduler`` (a shared filesystem: the workers read the base spec at its absolute path).

Every executor has the same resume and error semantics.

- :func:`sweep`: the Python API, ``prb_swim.scale.sweep(spec, grid, metrics, ...)`` (this module is
  callable) -> a :class:`SweepTable` of inputs and metrics.
- :func:`load_sweep` / :func:`parse_sweep`: the file -> a validated :class:`Sweep` (errors name the key).
- :func:`design_points`: the design's points (axis key -> value), in design order.
- :func:`run_sweep`: run (and resume) a sweep into a CSV; returns the rows in point order.
- :data:`SYSTEMS`: evaluator names -> ``"module:function"`` import strings (resolved lazily; a sweep
  file may also name a ``"module:function"`` directly). An evaluator is
  ``evaluate(base: str, values: dict) -> dict[str, float]``: ``base`` the absolute base-spec path,
  ``values`` the dotted keys (fixed, then the point's axes) -> Python values; it returns named metrics.
  Its ``batched`` attribute may name a module with a batched evaluator (:func:`batched_module`).
- :func:`evaluate_rod`, :func:`rod_metrics`: the evaluator of a generic rod spec (``system = "rod"``).
- :func:`run_cli`, :func:`add_sweep_arguments`: ``prb-swim sweep SWEEP.toml --out RESULTS.csv
  [--workers N] [--executor batch|process|dask] [--scheduler ADDRESS] [--chunk N]``.

A point whose evaluator raises a :class:`~prb_swim.core.errors.PrbSwimError` (a diverged simulation, a bad
value) or returns a NaN metric is recorded with a one-line ``error`` and blank metrics, and the
sweep goes on (an infinite metric is kept: ``inf`` in the CSV); any other exception is a bug and
propagates (the CSV keeps every point done before).
"""
from __future__ import annotations

import contextlib
import csv
import importlib
import io
import itertools
import json
import math
import os
import sys
import time
import types
from collections.abc import Mapping
from dataclasses import dataclass, field

from prb_swim.core.errors import InputError, PrbSwimError, SpecError

#: evaluator names -> "module:function" import strings, imported only when a sweep runs
from prb_swim.engine.spec import overrides_for, toml_literal  # noqa: E402,F401
from prb_swim.core.errors import one_line as _one_line  # noqa: E402,F401
from prb_swim.systems.rod import evaluate_rod, motor_frequency, rod_metrics  # noqa: E402,F401

SYSTEMS = {"rod": "prb_swim.systems.rod:evaluate_rod", "microswimmer": "prb_swim.systems.microswimmer.swimmer:evaluate_point"}
DESIGNS = ("grid", "lhs", "random")
EXECUTORS = ("process", "batch", "dask")
#: the CSV's fixed columns: ``point`` first, then the axes and metrics, then these two
POINT_COLUMN = "point"
TAIL_COLUMNS = ("error", "wall_time")
_SWEEP_KEYS = ("name", "system", "base", "metrics", "design", "samples", "seed", "workers", "axes", "fixed")
_RANGE_KEYS = ("low", "high", "log", "integer")

#: how long ``--scheduler ADDRESS`` may take to answer before the sweep gives up (a dask duration)
DASK_CONNECT_TIMEOUT = "10s"
#: the clock timing each point's evaluation [s] (module level, so tests can make it deterministic)
_clock = time.perf_counter


# --------------------------------------------------------------------------------------- the file
@dataclass(frozen=True)
class Axis:
    """One design axis: the dotted spec ``key`` and either ``values`` (a tuple of str/int/float/bool:
    a grid's levels, or the categorical choices of an lhs/random design) or a range
    [``low``, ``high``] (lhs/random only; ``log``: uniform in log; ``integer``: whole numbers)."""

    key: str
    values: tuple | None = None
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False

    @property
    def is_range(self) -> bool:
        return self.values is None


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file.

    Attributes:
        name: the sweep's name (default: the file's stem).
        system: a key of :data:`SYSTEMS` or a ``"module:function"`` import string.
        base: absolute path of the base spec.
        axes: the :class:`Axis` tuple, in the file's order.
        fixed: dotted key -> value applied to every point (before the point's axes).
        metrics: the metric columns to keep, in order, or None for all the evaluator returns.
        design: "grid" | "lhs" | "random", or "points" (given point by point, from the Python API
            only: :func:`sweep` with ``samples`` a list of dicts); samples, seed: lhs/random only
            (None, 0 for a grid).
        workers: the default number of worker processes (None: 1).
        source: the sweep file ("" when parsed from a dict).
        points: the explicit points of a "points" design (a tuple of {axis key: value}).
    """

    name: str
    system: str
    base: str
    axes: tuple
    fixed: dict = field(default_factory=dict)
    metrics: tuple | None = None
    design: str = "grid"
    samples: int | None = None
    seed: int = 0
    workers: int | None = None
    source: str = ""
    points: tuple | None = None

    @property
    def keys(self) -> tuple:
        """The axis keys, in order (the CSV's axis columns)."""
        return tuple(a.key for a in self.axes)

    @property
    def size(self) -> int:
        """The number of design points."""
        if self.design == "grid":
            return math.prod(len(a.values) for a in self.axes)
        if self.design == "points":
            return len(self.points)
        return int(self.samples)


def _is_import_string(s: str) -> bool:
    mod, sep, fn = s.partition(":")
    return bool(sep and fn and all(p.isidentifier() for p in mod.split(".")) and fn.isidentifier())


def _check_dotted(key, where: str) -> str:
    if not isinstance(key, str) or not key or key != key.strip() or "=" in key or not all(key.split(".")):
        raise SpecError(where, f"{key!r} is not a dotted spec key (like \"rod.links\")")
    return key


def _integer(t: dict, name: str, minimum: int):
    v = t[name]
    if isinstance(v, bool) or not isinstance(v, int):
        raise SpecError(f"sweep.{name}", f"must be an integer, got {v!r}")
    if v < minimum:
        raise SpecError(f"sweep.{name}", f"must be at least {minimum}, got {v}")
    return v


def _finite(v, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(key, f"must be a finite number, got {v!r}")
    return float(v)


def _parse_axis(key: str, raw, design: str) -> Axis:
    where = f"sweep.axes.{key}"
    if isinstance(raw, list):
        if not raw:
            raise SpecError(where, "is empty: give at least one value")
        seen = set()
        for v in raw:
            if isinstance(v, float) and not math.isfinite(v):
                raise SpecError(where, f"values must be finite, got {v!r}")
            if not isinstance(v, (str, int, float)):       # bool is an int
                raise SpecError(where, f"values must be strings, numbers or booleans, got {v!r}")
            c = _cell(v)
            if c in seen:
                raise SpecError(where, f"value {v!r} is listed twice")
            seen.add(c)
        return Axis(key=key, values=tuple(raw))
    if isinstance(raw, dict):
        unknown = sorted(set(raw) - set(_RANGE_KEYS))
        if unknown:
            raise SpecError(f"{where}.{unknown[0]}", "unknown key (a range has low, high, log, integer; "
                                                     "quote dotted axis keys: \"rod.links\" = [...])")
        if design == "grid":
            raise SpecError(where, "a range needs design = \"lhs\" or \"random\"; a grid lists its values")
        for k in ("low", "high"):
            if k not in raw:
                raise SpecError(f"{where}.{k}", "is required")
        low, high = _finite(raw["low"], f"{where}.low"), _finite(raw["high"], f"{where}.high")
        log, integer = raw.get("log", False), raw.get("integer", False)
        for k, v in (("log", log), ("integer", integer)):
            if not isinstance(v, bool):
                raise SpecError(f"{where}.{k}", f"must be true or false, got {v!r}")
        if not low < high:
            raise SpecError(where, f"needs low < high, got [{low:g}, {high:g}]")
        if log and low <= 0:
            raise SpecError(f"{where}.low", f"a log range needs low > 0, got {low:g}")
        if integer and not (low.is_integer() and high.is_integer()):
            raise SpecError(where, f"an integer range needs whole-number bounds, got [{low:g}, {high:g}]")
        return Axis(key=key, low=low, high=high, log=log, integer=integer)
    raise SpecError(where, f"must be a list of values or a range {{ low = ..., high = ... }}, got {raw!r}")


def parse_sweep(data: dict, *, source: str = "") -> Sweep:
    """Validate a sweep given as nested dicts (as from TOML) and return a :class:`Sweep`.

    ``base`` is relative to ``source``'s directory (the working directory without a source).

    Raises:
        SpecError: naming the first bad key (``sweep.axes.KEY`` for an axis) or the missing base file.
    """
    if not isinstance(data, dict):
        raise SpecError("sweep", f"must be a table, got {type(data).__name__}")
    extra = sorted(set(data) - {"sweep"})
    if extra:
        raise SpecError(extra[0], "unknown key (a sweep file holds one [sweep] table)")
    if "sweep" not in data:
        raise SpecError("sweep", "is required (a [sweep] table)")
    t = data["sweep"]
    if not isinstance(t, dict):
        raise SpecError("sweep", f"must be a table, got {type(t).__name__}")
    unknown = sorted(set(t) - set(_SWEEP_KEYS))
    if unknown:
        raise SpecError(f"sweep.{unknown[0]}", "unknown key")

    stem = os.path.splitext(os.path.basename(source))[0] if source else "sweep"
    name = t.get("name", stem)
    if not isinstance(name, str) or not name.strip():
        raise SpecError("sweep.name", "must be a non-empty string")
    system = t.get("system", "rod")
    if not isinstance(system, str) or not (system in SYSTEMS or _is_import_string(system)):
        raise SpecError("sweep.system", f"must be one of {', '.join(SYSTEMS)} or a \"module:function\" "
                                        f"import string, got {system!r}")
    if "base" not in t:
        raise SpecError("sweep.base", "is required (the base spec, relative to the sweep file)")
    base = t["base"]
    if not isinstance(base, str) or not base:
        raise SpecError("sweep.base", f"must be a path, got {base!r}")
    base_dir = os.path.dirname(os.path.abspath(source)) if source else os.getcwd()
    base = os.path.normpath(os.path.join(base_dir, os.path.expanduser(base)))
    if not os.path.isfile(base):
        raise SpecError("sweep.base", f"{base}: no such file")

    design = t.get("design", "grid")
    if not isinstance(design, str) or design not in DESIGNS:
        raise SpecError("sweep.design", f"must be one of {', '.join(DESIGNS)}, got {design!r}")
    samples, seed = None, 0
    if design == "grid":
        for k in ("samples", "seed"):
            if k in t:
                raise SpecError(f"sweep.{k}", "is for lhs and random designs only (a grid runs every combination)")
    else:
        if "samples" not in t:
            raise SpecError("sweep.samples", f"is required for design = {design!r}")
        samples = _integer(t, "samples", 1)
        seed = _integer(t, "seed", 0) if "seed" in t else 0
    workers = _integer(t, "workers", 1) if "workers" in t else None

    axes_raw = t.get("axes")
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise SpecError("sweep.axes", "is required: a table of dotted spec keys -> values (at least one axis)")
    axes = tuple(_parse_axis(_check_dotted(k, f"sweep.axes.{k}"), v, design) for k, v in axes_raw.items())
    keys = [a.key for a in axes]

    fixed_raw = t.get("fixed", {})
    if not isinstance(fixed_raw, dict):
        raise SpecError("sweep.fixed", "must be a table of dotted spec keys -> values")
    fixed = {}
    for k, v in fixed_raw.items():
        _check_dotted(k, f"sweep.fixed.{k}")
        if k in keys:
            raise SpecError(f"sweep.fixed.{k}", "is also an axis")
        try:
            toml_literal(v)
        except TypeError as exc:
            raise SpecError(f"sweep.fixed.{k}", str(exc)) from None
        fixed[k] = v

    metrics = None
    if "metrics" in t:
        m = t["metrics"]
        if not isinstance(m, list) or not m or not all(isinstance(x, str) and x.strip() for x in m):
            raise SpecError("sweep.metrics", f"must be a non-empty list of metric names, got {m!r}")
        if len(set(m)) != len(m):
            raise SpecError("sweep.metrics", "lists a metric twice")
        clash = [x for x in m if x in keys or x in (POINT_COLUMN, *TAIL_COLUMNS)]
        if clash:
            raise SpecError("sweep.metrics", f"{clash[0]!r} is also an axis or a reserved column")
        metrics = tuple(m)
    return Sweep(name=name, system=system, base=base, axes=axes, fixed=fixed, metrics=metrics, design=design,
                 samples=samples, seed=seed, workers=workers, source=os.fspath(source))


def load_sweep(path) -> Sweep:
    """Read and validate a sweep file (TOML). Raises SpecError naming the file or the first bad key."""
    from prb_swim.engine.spec import read_toml

    path = os.fspath(path)
    return parse_sweep(read_toml(path), source=path)


# ------------------------------------------------------------------------------------- the design
def _scale(axis: Axis, u) -> list:
    """Map uniform samples ``u`` (n,) in [0, 1) onto ``axis`` (its values, or its range)."""
    if axis.values is not None:
        k = len(axis.values)
        return [axis.values[min(int(x * k), k - 1)] for x in u]
    lo, hi = axis.low, axis.high
    if axis.integer:
        top = hi + 1.0                       # uniform over the whole numbers lo..hi
        if axis.log:
            v = [math.exp(math.log(lo) + x * (math.log(top) - math.log(lo))) for x in u]
        else:
            v = [lo + x * (top - lo) for x in u]
        return [int(min(max(math.floor(x), lo), hi)) for x in v]
    if axis.log:
        v = [math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) for x in u]
    else:
        v = [lo + x * (hi - lo) for x in u]
    return [float(min(max(x, lo), hi)) for x in v]


def design_points(sweep: Sweep) -> list[dict]:
    """The design's points in order: a list of {axis key: value} (the fixed values not included).

    grid: the full factorial, last axis fastest. lhs: a Latin hypercube of ``samples`` points (each
    axis cut into ``samples`` equal strata, one sample in each, strata shuffled per axis); random:
    independent uniform samples. Ranges map uniformly (in log for ``log = true``); a list axis is a
    categorical choice (lhs: as evenly as the strata allow). Seeded by ``seed``: reproducible.
    """
    keys = sweep.keys
    if sweep.design == "points":
        return [dict(p) for p in sweep.points]
    if sweep.design == "grid":
        return [dict(zip(keys, combo)) for combo in itertools.product(*(a.values for a in sweep.axes))]
    import numpy as np

    rng = np.random.default_rng(sweep.seed)
    n = int(sweep.samples)
    cols = []
    for a in sweep.axes:
        if sweep.design == "lhs":
            u = (rng.permutation(n) + rng.random(n)) / n
        else:
            u = rng.random(n)
        cols.append(_scale(a, [float(x) for x in u]))
    return [dict(zip(keys, vals)) for vals in zip(*cols)]


def point_values(sweep: Sweep, point: dict) -> dict:
    """The values an evaluator gets for ``point``: the fixed overrides, then the point's axes."""
    return {**sweep.fixed, **point}


# ------------------------------------------------------------------------------------ evaluators
def resolve_system(system: str):
    """The evaluator function of ``system`` (a key of :data:`SYSTEMS` or ``"module:function"``)."""
    target = SYSTEMS.get(system, system)
    if not isinstance(target, str) or not _is_import_string(target):
        raise SpecError("sweep.system", f"{system!r} names no evaluator (one of {', '.join(SYSTEMS)} "
                                        "or a \"module:function\" import string)")
    mod, _, fn = target.partition(":")
    try:
        f = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise SpecError("sweep.system", f"cannot load the evaluator {target}: {exc}") from None
    if not callable(f):
        raise SpecError("sweep.system", f"{target} is not a function")
    return f


def _run_point(system: str, base: str, values: dict):
    """Evaluate one point (in a worker process or in-process): (metrics or None, error or None,
    wall time [s]). prb_swim errors become the error message; anything else propagates."""
    try:
        f = resolve_system(system)
    except SpecError as exc:     # (SpecError does not unpickle: send a plain one to the parent)
        raise RuntimeError(str(exc)) from None
    t0 = _clock()
    try:
        out = f(base, dict(values))
    except PrbSwimError as exc:
        return None, _one_line(exc), _clock() - t0
    if isinstance(out, Mapping):
        out = dict(out)
    return out, None, _clock() - t0


# ------------------------------------------------------------------------------------ the results
def _cell(v) -> str:
    """A CSV cell: floats with repr precision (they read back bit for bit), booleans as TOML writes them."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


class _Results:
    """The rows done so far (point index -> (metrics dict or None, error, wall time)) and the CSV."""

    def __init__(self, sweep: Sweep, path: str, points: list, metrics, rows: dict):
        self.sweep, self.path, self.points = sweep, path, points
        self.metrics = metrics
        self.rows = rows
        self.cells = [[_cell(p[k]) for k in sweep.keys] for p in points]
        self._lines: dict = {}          # point -> its formatted CSV line (rows are rewritten often)

    def header(self) -> list:
        return [POINT_COLUMN, *self.sweep.keys, *(self.metrics or ()), *TAIL_COLUMNS]

    def record(self, i: int, raw, error, wall: float) -> None:
        if error is None:
            if not isinstance(raw, Mapping):
                raise TypeError(f"the evaluator of {self.sweep.system!r} returned {type(raw).__name__}, "
                                "not a dict of metrics")
            if self.metrics is None:
                names = tuple(str(k) for k in raw)
                clash = [m for m in names if m in self.sweep.keys or m in (POINT_COLUMN, *TAIL_COLUMNS)]
                if clash:
                    raise InputError(f"sweep.metrics: the evaluator's metric {clash[0]!r} is also an axis or a "
                                     "reserved column; list the metrics to keep in sweep.metrics")
                self.metrics = names
                self._lines.clear()
            vals = {}
            for m in self.metrics:
                if m not in raw:
                    error = f"the evaluator returned no metric {m!r}"
                    break
                v = float(raw[m])
                if math.isnan(v):                 # +-inf is a value (a cost of transport of a swimmer
                    error = f"metric {m} is NaN"  # that does not move forward); NaN is a failure

                    break
                vals[m] = v
        self.rows[i] = (None if error else vals, error or "", float(wall))
        self._lines.pop(i, None)
        self.write()

    def _line(self, cells) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        return buf.getvalue()

    def write(self) -> None:
        """Rewrite the whole CSV atomically: the header and every row done, sorted by point."""
        from prb_swim.core.io import atomic_path

        parts = [self._line(self.header())]
        for i in sorted(self.rows):
            if i not in self._lines:
                vals, err, wall = self.rows[i]
                self._lines[i] = self._line([str(i), *self.cells[i],
                                             *(_cell(vals[m]) if vals else "" for m in (self.metrics or ())),
                                             err, _cell(wall)])
            parts.append(self._lines[i])
        with atomic_path(self.path, ".csv") as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                fh.write("".join(parts))

    def dicts(self) -> list[dict]:
        out = []
        for i in sorted(self.rows):
            vals, err, wall = self.rows[i]
            row = {POINT_COLUMN: i, **self.points[i]}
            for m in self.metrics or ():
                row[m] = vals[m] if vals else None
            row["error"], row["wall_time"] = err, wall
            out.append(row)
        return out


def _read_results(path: str, sweep: Sweep, points: list, cells: list):
    """Read an existing results CSV: (metric columns or None, {point: row}, rows dropped).

    Raises InputError naming the file when its columns are not this sweep's, or it is malformed.
    """
    from prb_swim.core.io import read_text

    rows = list(csv.reader(io.StringIO(read_text(path, "results file"))))
    keys = list(sweep.keys)
    head = [POINT_COLUMN, *keys]
    want = head + list(sweep.metrics or ["..."]) + list(TAIL_COLUMNS)
    header = rows[0] if rows else []
    metrics = header[len(head):-len(TAIL_COLUMNS)] if len(header) >= len(head) + len(TAIL_COLUMNS) else None
    if (metrics is None or header[:len(head)] != head or tuple(header[-len(TAIL_COLUMNS):]) != TAIL_COLUMNS
            or (sweep.metrics is not None and tuple(metrics) != sweep.metrics)
            or any(m in head or m in TAIL_COLUMNS for m in metrics)):
        got = ",".join(header) if header else "an empty file"
        raise InputError(f"{path}: not this sweep's results (columns {got}; this sweep writes {','.join(want)}); "
                         "give another --out or remove the file")
    nm = len(metrics)
    done, dropped = {}, 0
    for r, line in enumerate(rows[1:], 1):
        if not line:
            continue
        if len(line) != len(header):
            raise InputError(f"{path}: row {r} has {len(line)} cells, the header {len(header)}")
        try:
            i = int(line[0])
            vals = {m: float(x) for m, x in zip(metrics, line[1 + len(keys):1 + len(keys) + nm]) if x != ""}
            wall = float(line[-1])
        except ValueError:
            raise InputError(f"{path}: row {r}: a point index, metric or wall_time is not a number") from None
        if i in done:
            raise InputError(f"{path}: point {i} appears twice")
        err = line[-2]
        if not (0 <= i < len(points)) or line[1:1 + len(keys)] != cells[i] or (not err and len(vals) != nm):
            dropped += 1
            continue
        done[i] = (None if err else vals, err, wall)
    return (tuple(metrics) if metrics else sweep.metrics), done, dropped


# ------------------------------------------------------------------------------------- progress
def _hms(s: float) -> str:
    s = int(round(max(s, 0.0)))
    h, m = divmod(s, 3600)
    m, s = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """A progress bar on ``stream`` (stderr): done/total, failures, elapsed and ETA.

    On a terminal it redraws one line in place; otherwise (CI logs, files) it prints a line at most
    every 10 % of the points and one at the end. ``enabled=False`` prints nothing.
    """

    def __init__(self, name: str, total: int, done: int = 0, *, enabled: bool = True, stream=None):
        self.name, self.total, self.done, self.failed = name, int(total), int(done), 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(enabled and isatty and isatty())
        self.start_done = self.done
        self.t0 = time.monotonic()
        self._decile = self._bucket()
        self._width = 0

    def _bucket(self) -> int:
        return 10 * self.done // self.total if self.total else 10

    def line(self) -> str:
        el = time.monotonic() - self.t0
        ran = self.done - self.start_done
        left = self.total - self.done
        eta = _hms(el / ran * left) if ran and left else ("0:00" if not left else "?")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        fail = f", {self.failed} failed" if self.failed else ""
        if self.tty:
            n = 24
            k = n * self.done // self.total if self.total else n
            bar = "[" + "#" * k + "." * (n - k) + "] "
        else:
            bar = ""
        return (f"sweep {self.name}: {bar}{self.done}/{self.total} ({pct:.0f}%){fail}, "
                f"elapsed {_hms(el)}, ETA {eta}")

    def _emit(self, text: str, end: str = "\n") -> None:
        if self.tty:
            pad = max(self._width - len(text), 0)
            self.stream.write("\r" + text + " " * pad + end)
            self._width = 0 if end else len(text)
        else:
            self.stream.write(text + end)
        self.stream.flush()

    def message(self, text: str) -> None:
        if self.enabled:
            self._emit(text)

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += bool(failed)
        if not self.enabled:
            return
        if self.tty:
            self._emit(self.line(), end="")
        elif self._bucket() > self._decile and self.done < self.total:
            self._decile = self._bucket()
            self._emit(self.line())

    def finish(self) -> None:
        if self.enabled:
            self._emit(self.line())


# ---------------------------------------------------------------------------------------- running
def _positive_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers: must be a positive integer, got {workers!r}")
    return workers


def _positive(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise InputError(f"--{name}: must be a positive integer, got {v!r}")
    return v


def batched_module(system: str):
    """The module of ``system``'s batched evaluator, or None: the evaluator function's ``batched``
    attribute names it (``evaluate_rod.batched = "prb_swim.engine.batch"``). The module provides
    ``plan(base, values_list) -> (groups, errors, built)`` and ``evaluate(base, values_list, *,
    chunk, backend, built=None) -> [(metrics or None, error or None, wall time [s])]``."""
    name = getattr(resolve_system(system), "batched", None)
    if not isinstance(name, str):
        return None
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise SpecError("sweep.system", f"cannot load the batched evaluator {name}: {exc}") from None


def _run_batch_task(module: str, base: str, values_list: list, chunk: int, backend: str, threads: int):
    """One batch of points in a worker process (the models are rebuilt there)."""
    return importlib.import_module(module).evaluate(base, values_list, chunk=chunk, backend=backend,
                                                    threads=threads)


def _pool(workers: int):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def _abandon(ex) -> None:
    """Stop a process pool at once (Ctrl-C, a kill signal turned KeyboardInterrupt, or a bug): cancel what
    has not started and terminate the workers. A plain shutdown(wait=True) after an interrupt can hang:
    the interrupt may have hit the pool's own bookkeeping, and it waits for every queued task."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def _run_process(sweep, base, points, todo, workers, done) -> None:
    """Every point of ``todo`` in this process (workers = 1) or on a pool of spawned processes."""
    if workers == 1 or len(todo) < 2:
        for i in todo:
            done(i, *_run_point(sweep.system, base, point_values(sweep, points[i])))
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    ex = _pool(min(workers, len(todo)))
    try:
        futures = {ex.submit(_run_point, sweep.system, base, point_values(sweep, points[i])): i for i in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(finished, key=futures.get):
                done(futures[fut], *fut.result())
    except BaseException:
        _abandon(ex)
        raise
    ex.shutdown(wait=True)


def _run_batch(sweep, base, points, todo, workers, done, bar, chunk, backend, batch_size, threads) -> None:
    """The batch executor: points of one model structure in batches, the rest on the process pool."""
    mod = batched_module(sweep.system)
    if mod is None:
        bar.message(f"sweep {sweep.name}: note: system {sweep.system!r} has no batched evaluator; running its "
                    "points on the process pool")
        return _run_process(sweep, base, points, todo, workers, done)
    values = [point_values(sweep, points[i]) for i in todo]
    groups, errors, built = mod.plan(base, values)
    for j in sorted(errors):
        done(todo[j], None, errors[j], 0.0)
    singles = sorted(todo[g[0]] for g in groups if len(g) == 1)
    batches = []
    for g in (g for g in groups if len(g) > 1):
        size = batch_size or max(2, math.ceil(len(g) / workers))
        batches += [g[a:a + size] for a in range(0, len(g), size)]
    batches.sort(key=lambda b: b[0])
    nb = sum(len(b) for b in batches)
    if batches:
        bar.message(f"sweep {sweep.name}: batch: {nb} points in {len(batches)} batch(es) of one model structure "
                    f"(chunk {chunk})" + (f", {min(workers, len(batches))} workers" if workers > 1 else ""))
    if singles:
        bar.message(f"sweep {sweep.name}: note: {len(singles)} point(s) share their model structure with no other "
                    "point (the axes change it, or rk4): running them on the process pool")
    if workers == 1 or len(batches) < 2:
        for b in batches:
            res = mod.evaluate(base, [values[j] for j in b], chunk=chunk, backend=backend,
                               built=[built.get(j) for j in b], threads=threads)
            for j, r in zip(b, res):
                done(todo[j], *r)
    else:
        from concurrent.futures import FIRST_COMPLETED, wait

        built.clear()
        ex = _pool(min(workers, len(batches)))
        try:
            futures = {ex.submit(_run_batch_task, mod.__name__, base, [values[j] for j in b], chunk, backend,
                                 threads): b for b in batches}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: futures[f][0]):
                    for j, r in zip(futures[fut], fut.result()):
                        done(todo[j], *r)
        except BaseException:
            _abandon(ex)
            raise
        ex.shutdown(wait=True)
    built.clear()
    _run_process(sweep, base, points, singles, workers, done)


@contextlib.contextmanager
def _dask_client(scheduler, workers: int):
    """A dask.distributed Client: of the cluster whose scheduler is at ``scheduler``, or of a
    LocalCluster of ``workers`` processes (one thread each) started here and closed on exit.
    Yields (client, description)."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--executor dask: needs dask.distributed (pip install \"dask[distributed]\")") from None
    cluster = client = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--scheduler: cannot connect to {scheduler}: {' '.join(str(exc).split())}") from None
            nw = len(client.scheduler_info().get("workers", {}))
            what = f"scheduler {scheduler} ({nw} workers)"
        else:
            # loopback only; no dashboard, and the scheduler's health/metrics HTTP server on a free
            # port (its default, 8787, may be another cluster's)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR,
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            client = Client(cluster)
            what = f"local cluster of {workers} worker process(es)"
        yield client, what
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _run_dask(sweep, base, points, todo, client, done) -> None:
    """The dask executor: every point a task (``_run_point``) on ``client``'s cluster; results are
    recorded as they complete; a bug's exception cancels the rest and propagates."""
    from distributed import as_completed

    futures = {client.submit(_run_point, sweep.system, base, point_values(sweep, points[i]), pure=False): i
               for i in todo}
    try:
        for fut in as_completed(futures):
            done(futures[fut], *fut.result())
    finally:
        client.cancel([f for f in futures if not f.done()])


def run_sweep(sweep, out_csv, *, workers: int | None = None, progress: bool = True,
              retry_failed: bool = False, executor: str = "process", scheduler: str | None = None,
              chunk: int = 1, backend: str = "auto", batch_size: int | None = None,
              threads: int = 1) -> list[dict]:
    """Run (or resume) ``sweep`` (a :class:`Sweep` or a sweep-file path) into ``out_csv``.

    Args:
        workers: worker processes (default: the file's ``workers``, else 1). 1 runs every point
            in this process; more run them on a process pool ("spawn" start: every worker imports
            the evaluator afresh, whatever MuJoCo callbacks or threads this process holds).
        progress: show a progress bar on stderr.
        retry_failed: rerun the points an existing ``out_csv`` records as failed.
        executor: where points run:

            - "process": one at a time here (``workers`` 1) or on a pool of ``workers`` processes;
            - "batch": points whose models share one structure (they differ only in values:
              stiffness, damping, friction, fluid coefficients, the motor's amplitude and
              frequency...) are stepped together, :mod:`prb_swim.engine.batch` (``system = "rod"``, or an
              evaluator with a ``batched`` module); ``workers`` > 1 runs the batches on a process
              pool. Points whose structure no other point shares, and systems without a batched
              evaluator, run as "process" (with a note);
            - "dask": every point a task on dask.distributed: a LocalCluster of ``workers``
              processes (one thread each), or the cluster whose scheduler is ``scheduler``.
        scheduler: "tcp://HOST:PORT" of a running dask scheduler (executor "dask" only).
        chunk: "batch": steps a fluid force is held for (1: the callback path up to round-off).
        backend: "batch": "auto", "batch" (mujoco.batch) or "rollout" (mujoco.rollout).
        batch_size: "batch": at most this many points a batch (default: a structure's points,
            shared out over the workers).
        threads: "batch": MuJoCo threads stepping each batch (within one process).

    ``out_csv`` gets the columns ``point`` (0-based, design order), the axis keys, the metrics,
    ``error`` ("" on success) and ``wall_time`` [s] (a batch's wall time shared equally among its
    points), and is rewritten atomically after every completed point (a batch's points complete
    together), rows sorted by point. If it exists, its rows that match the design (point index and
    axis values) are kept and not rerun (failed ones too, unless ``retry_failed``); rows that no
    longer match are dropped (with a note on stderr). Every executor has these semantics.

    Returns:
        The rows in point order: dicts of ``point``, the axis values, the metrics (float, None when
        the point failed), ``error`` and ``wall_time``.

    Raises:
        InputError: a bad ``workers``/``executor``/``scheduler``/``chunk``, a missing output
            directory, an unreachable scheduler, or an existing ``out_csv`` whose columns are not
            this sweep's (the file is left untouched).
        SpecError: a bad sweep file or an evaluator that cannot be imported.
        Whatever non-prb_swim exception an evaluator raises (a bug), after the points done so far
        have been written.
    """
    from prb_swim.core.io import check_output_dirs

    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if executor not in EXECUTORS:
        raise InputError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise InputError("--scheduler: only with --executor dask")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InputError(f"--scheduler: must be an address like tcp://HOST:PORT, got {scheduler!r}")
    chunk = _positive("chunk", chunk)
    threads = _positive("threads", threads)
    if batch_size is not None:
        _positive("batch-size", batch_size)
    workers = _positive_workers((sweep.workers or 1) if workers is None else workers)
    out_csv = os.fspath(out_csv)
    check_output_dirs(out_csv)
    if os.path.isdir(out_csv):
        raise InputError(f"{out_csv}: is a directory, not a results file")
    resolve_system(sweep.system)                     # a bad evaluator fails before anything runs
    points = design_points(sweep)
    res = _Results(sweep, out_csv, points, sweep.metrics, {})
    if os.path.exists(out_csv):
        res.metrics, res.rows, dropped = _read_results(out_csv, sweep, points, res.cells)
        if dropped:
            print(f"sweep {sweep.name}: note: dropping {dropped} row(s) of {out_csv} that do not match the "
                  "design", file=sys.stderr)
    todo = [i for i in range(len(points)) if i not in res.rows or (retry_failed and res.rows[i][1])]
    with contextlib.ExitStack() as stack:
        # connect (or start the cluster) before the results file is touched: a bad address writes nothing
        client, what = stack.enter_context(_dask_client(scheduler, workers)) if executor == "dask" and todo \
            else (None, "")
        bar = Progress(sweep.name, len(points), len(points) - len(todo), enabled=progress)
        pool = workers > 1 and len(todo) > 1 and executor == "process"
        bar.message(f"sweep {sweep.name}: {len(points)} points ({sweep.design}, {sweep.system})"
                    + (f", {bar.done} already in {out_csv}" if bar.done else "")
                    + (f", {min(workers, len(todo))} workers" if pool else "")
                    + (f"; dask: {what}" if client is not None else ""))
        res.write()
        base = os.path.abspath(sweep.base)

        def done(i, raw, error, wall):
            res.record(i, raw, error, wall)
            bar.update(failed=bool(res.rows[i][1]))

        if todo:
            if executor == "dask":
                _run_dask(sweep, base, points, todo, client, done)
            elif executor == "batch":
                _run_batch(sweep, base, points, todo, workers, done, bar, chunk, backend, batch_size, threads)
            else:
                _run_process(sweep, base, points, todo, workers, done)
    bar.finish()
    return res.dicts()


# ------------------------------------------------------------------------------- the Python API
class SweepTable:
    """The results of :func:`sweep`: one row per design point, in point order.

    Attributes:
        columns: the column names: ``point``, the axis keys, the metrics, ``error``, ``wall_time``.
        rows: a list of dicts (column -> value; a failed point's metrics are None).
        inputs, metrics: the axis keys and the metric names.
        path: the results CSV (None when the sweep ran into a temporary file).

    ``table["thrust"]`` is a column as a NumPy array (float, NaN where a point failed; object
    arrays for non-numeric axes), ``table[3]`` a row, ``len(table)`` the number of points;
    ``table.failed`` the failed rows.
    """

    def __init__(self, columns, rows, inputs, metrics, path=None):
        self.columns, self.rows = list(columns), list(rows)
        self.inputs, self.metrics, self.path = tuple(inputs), tuple(metrics), path

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, key):
        if isinstance(key, str):
            return self.column(key)
        return self.rows[key]

    def column(self, name: str):
        import numpy as np

        if name not in self.columns:
            raise KeyError(f"no column {name!r} (columns: {', '.join(self.columns)})")
        vals = [r[name] for r in self.rows]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            return np.array([math.nan if v is None else v for v in vals], float)
        return np.array(vals, dtype=object)

    @property
    def failed(self) -> list:
        return [r for r in self.rows if r["error"]]

    def __repr__(self) -> str:
        return (f"SweepTable({len(self.rows)} points, inputs {list(self.inputs)}, metrics {list(self.metrics)}, "
                f"{len(self.failed)} failed)")


def _range_value(key: str, v):
    """An API axis value: a list (values), a (low, high) tuple or a range dict -> the file's form."""
    if isinstance(v, tuple):
        if len(v) != 2:
            raise SpecError(f"sweep.axes.{key}", f"a range is (low, high), got {v!r}")
        return {"low": v[0], "high": v[1]}
    if isinstance(v, Mapping):
        return dict(v)
    if isinstance(v, (list, range)) or (hasattr(v, "tolist") and not isinstance(v, (str, bytes))):
        vals = v.tolist() if hasattr(v, "tolist") else list(v)
        return [x.item() if hasattr(x, "item") else x for x in vals]
    raise SpecError(f"sweep.axes.{key}", f"must be a list of values or a (low, high) range, got {v!r}")


def sweep(spec, grid=None, metrics=None, *, samples=None, design: str | None = None, seed: int = 0,
          system: str = "rod", fixed: dict | None = None, executor: str = "process", workers: int | None = None,
          scheduler: str | None = None, out=None, progress: bool = False, retry_failed: bool = False,
          name: str | None = None, chunk: int = 1, backend: str = "auto",
          batch_size: int | None = None, threads: int = 1) -> SweepTable:
    """Evaluate ``spec`` over a design and return the table of inputs and metrics.

    ``prb_swim.scale.sweep`` (the module) is callable: ``prb_swim.scale.sweep(spec, grid, metrics, ...)`` is
    this function. Examples::

        prb_swim.scale.sweep("models/flapping_strip.toml", {"motor.frequency": [1.0, 2.0, 4.0]}, ["thrust"])
        prb_swim.scale.sweep(spec, {"rod.joint_damping": (1e-4, 1e-3)}, samples=16)          # a Latin hypercube
        prb_swim.scale.sweep(spec, samples=[{"motor.frequency": 1.5, "rod.joint_damping": 2e-4}, ...])

    Args:
        spec: the base spec file (a path; the evaluator reads it, in worker processes too).
        grid: dotted spec key -> a list of values (the full factorial, last key fastest), or, with
            ``samples`` an integer, -> a list (categorical) or a range ``(low, high)`` /
            ``{"low": .., "high": .., "log": bool, "integer": bool}``.
        metrics: the metric columns to keep, in order (default: all the evaluator returns).
        samples: an integer (that many points of a Latin hypercube, or of a random design with
            ``design="random"``, over ``grid``), or a list of point dicts (the design itself;
            ``grid`` must then be None).
        design, seed: "lhs" (default with ``samples``) or "random", and its seed.
        system: the evaluator ("rod", "microswimmer" or "module:function"; see :data:`SYSTEMS`).
        fixed: dotted key -> value applied to every point.
        executor, workers, scheduler, retry_failed, chunk, backend, batch_size, threads: as
            :func:`run_sweep`.
        out: a results CSV to write (and resume from); default: a temporary file, removed after.
        progress: show the progress bar on stderr.
        name: the sweep's name (default "sweep").

    Returns:
        :class:`SweepTable`.

    Raises:
        SpecError naming ``sweep.<key>`` for a bad design; the errors of :func:`run_sweep`.
    """
    import tempfile

    t: dict = {"system": system, "base": os.fspath(spec), "name": name or "sweep"}
    if metrics is not None:
        t["metrics"] = list(metrics)
    if fixed:
        t["fixed"] = dict(fixed)
    explicit = None
    if samples is not None and not isinstance(samples, int):
        if grid is not None:
            raise SpecError("sweep.samples", "give either a list of points or grid with a number of samples")
        explicit = [dict(p) for p in samples]
        if not explicit or not all(explicit):
            raise SpecError("sweep.samples", "must be a non-empty list of non-empty point dicts")
        keys = list(dict.fromkeys(k for p in explicit for k in p))
        missing = [(i, k) for i, p in enumerate(explicit) for k in keys if k not in p]
        if missing:
            raise SpecError("sweep.samples", f"point {missing[0][0]} has no value for {missing[0][1]!r} "
                                             "(every point gives every key)")
        axes = {}
        for k in keys:
            vals = []
            for p in explicit:
                if not any(_cell(p[k]) == _cell(x) for x in vals):
                    vals.append(p[k])
            axes[k] = vals
        t["axes"] = axes
    else:
        if not isinstance(grid, Mapping) or not grid:
            raise SpecError("sweep.axes", "give grid (dotted key -> values or ranges) or samples (a list of points)")
        t["axes"] = {k: _range_value(k, v) for k, v in grid.items()}
        if samples is not None:
            t["design"] = design or "lhs"
            t["samples"] = samples
            t["seed"] = seed
        elif design not in (None, "grid"):
            raise SpecError("sweep.samples", f"design {design!r} needs samples (the number of points)")
    sw = parse_sweep({"sweep": t})
    if explicit is not None:
        from dataclasses import replace

        sw = replace(sw, design="points", points=tuple({k: p[k] for k in sw.keys} for p in explicit))
    if out is None:
        with tempfile.TemporaryDirectory(prefix="prb-swim-sweep-") as tmp:
            rows = run_sweep(sw, os.path.join(tmp, "results.csv"), workers=workers, progress=progress,
                             retry_failed=retry_failed, executor=executor, scheduler=scheduler, chunk=chunk,
                             backend=backend, batch_size=batch_size, threads=threads)
        path = None
    else:
        path = os.fspath(out)
        rows = run_sweep(sw, path, workers=workers, progress=progress, retry_failed=retry_failed,
                         executor=executor, scheduler=scheduler, chunk=chunk, backend=backend,
                         batch_size=batch_size, threads=threads)
    ms = [c for c in (rows[0] if rows else {}) if c not in (POINT_COLUMN, *sw.keys, *TAIL_COLUMNS)]
    return SweepTable([POINT_COLUMN, *sw.keys, *ms, *TAIL_COLUMNS], rows, sw.keys, ms, path)


# -------------------------------------------------------------------------------------------- CLI
def add_sweep_arguments(parser) -> None:
    """Arguments of ``prb-swim sweep SWEEP.toml --out RESULTS.csv [--workers N] [--executor
    batch|process|dask] [--scheduler ADDRESS] [--chunk N] [--retry-failed] [--quiet]``."""
    parser.add_argument("sweep", help="sweep file (TOML, a [sweep] table; see README, \"Design sweeps\")")
    parser.add_argument("--out", required=True,
                        help="results CSV (resumed if it exists; rewritten atomically after every point)")
    parser.add_argument("--workers", type=int, default=None,
                        help="parallel worker processes (default: the file's sweep.workers, else 1)")
    parser.add_argument("--executor", choices=EXECUTORS, default="process",
                        help="process: one point at a time, or a process pool with --workers; batch: step the "
                             "points that share one model structure together (rod systems); dask: a "
                             "dask.distributed cluster (default: process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="with --executor dask: the scheduler of a running cluster, tcp://HOST:PORT "
                             "(default: a local cluster of --workers processes)")
    parser.add_argument("--chunk", type=int, default=1, metavar="N",
                        help="with --executor batch: steps a fluid force is held for (default 1: the "
                             "single-simulation result up to round-off)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="rerun the points the results file records as failed")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--plot", help="PNG of the first metric over the axes (a line for one axis, a heat map "
                                       "for two, faceted by a third)")


def run_cli(args) -> int:
    """``prb-swim sweep``: run (or resume) the sweep and print a one-line summary. Bad input raises
    InputError/SpecError (exit 2)."""
    if args.workers is not None:
        _positive_workers(args.workers)
    executor = getattr(args, "executor", None) or "process"
    scheduler = getattr(args, "scheduler", None)
    chunk = getattr(args, "chunk", None)
    chunk = 1 if chunk is None else _positive("chunk", chunk)
    if scheduler is not None and executor != "dask":
        raise InputError("--scheduler: only with --executor dask")
    t0 = time.monotonic()
    plot_path = getattr(args, "plot", None)
    from prb_swim.core.io import check_output_dirs

    check_output_dirs(args.out, plot_path)
    sweep = load_sweep(args.sweep)
    rows = run_sweep(sweep, args.out, workers=args.workers, progress=not args.quiet,
                     retry_failed=bool(getattr(args, "retry_failed", False)), executor=executor,
                     scheduler=scheduler, chunk=chunk)
    failed = sum(1 for r in rows if r["error"])
    hint = " (rerun with --retry-failed to retry them)" if failed else ""
    print(f"sweep {sweep.name}: {len(rows)} points, {failed} failed{hint}, wall time "
          f"{time.monotonic() - t0:.1f} s; wrote {args.out}")
    if plot_path:
        from prb_swim.media import plot

        reserved = ("point", *sweep.keys, "error", "wall_time")
        metrics = list(sweep.metrics or []) or [k for k in (rows[0] if rows else {}) if k not in reserved]
        if metrics and failed < len(rows):
            axes = list(sweep.keys)[:3]
            plot.sweep_plot(rows, axes, metrics[0], plot_path)
            print(f"wrote {plot_path}")
        else:
            print("no plot: no successful point", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    """``python -m prb_swim.scale.sweep SWEEP.toml --out RESULTS.csv``: exit 2 with one line on bad input."""
    import argparse

    p = argparse.ArgumentParser(prog="prb-swim sweep", description="Run a design sweep (see README).")
    add_sweep_arguments(p)
    args = p.parse_args(argv)
    try:
        return run_cli(args)
    except (PrbSwimError, OSError) as exc:
        msg = f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.filename else str(exc)
        print(f"prb-swim: error: {' '.join(msg.split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("prb-swim: interrupted", file=sys.stderr)
        return 130


class _CallableModule(types.ModuleType):
    """``prb_swim.scale.sweep`` is both this module and, called, :func:`sweep` (so the package can export
    the function under the module's name without shadowing the module)."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
