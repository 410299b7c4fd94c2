"""Sweep designs: the sweep file (axes, fixed overrides, the evaluating system) and its points.

A sweep file (TOML, one ``[sweep]`` table; see README, "Design sweeps") names a base spec, the
*system* that evaluates a point, the axes (dotted spec keys and their values or ranges) and fixed
overrides.

- :func:`load_sweep` / :func:`parse_sweep`: the file -> a validated :class:`Sweep` (errors name the key).
- :func:`design_points`: the design's points (axis key -> value), in design order: the full factorial
  (grid), a Latin hypercube (``scipy.stats.qmc.LatinHypercube``, lhs) or independent uniform samples
  (random), seeded.
- :func:`point_values`: what the evaluator gets for a point (the fixed overrides, then the axes).
- :func:`cell`: a value as the results CSV writes it.
"""
from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import SpecError
from prb_swim.engine.spec import read_toml, toml_literal
from prb_swim.scale.evaluators import is_import_string, system_names

__all__ = ["Axis", "Sweep", "parse_sweep", "load_sweep", "design_points", "point_values", "cell", "DESIGNS",
           "POINT_COLUMN", "TAIL_COLUMNS"]

DESIGNS = ("grid", "lhs", "random")
#: the CSV's fixed columns: ``point`` first, then the axes and metrics, then these two
POINT_COLUMN = "point"
TAIL_COLUMNS = ("error", "wall_time")
_SWEEP_KEYS = ("name", "system", "base", "metrics", "design", "samples", "seed", "workers", "axes", "fixed")
_RANGE_KEYS = ("low", "high", "log", "integer")


def cell(v) -> str:
    """A CSV cell: floats with repr precision (they read back bit for bit), booleans as TOML writes them."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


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
        system: a system of :mod:`prb_swim.systems.registry` with an evaluator, or a ``"module:function"`` import string.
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
            c = cell(v)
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
    if not isinstance(system, str) or not (system in system_names() or is_import_string(system)):
        raise SpecError("sweep.system", f"must be one of {', '.join(system_names())} or a \"module:function\" "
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

    grid: the full factorial, last axis fastest. lhs: a Latin hypercube of ``samples`` points
    (:class:`scipy.stats.qmc.LatinHypercube`, scrambled: each axis cut into ``samples`` equal strata,
    one sample in each, strata shuffled per axis); random: independent uniform samples, axis after
    axis from ``numpy.random.default_rng(seed)``. Ranges map uniformly (in log for ``log = true``);
    a list axis is a categorical choice (lhs: as evenly as the strata allow). Seeded by ``seed``:
    the same seed gives the same points.
    """
    keys = sweep.keys
    if sweep.design == "points":
        return [dict(p) for p in sweep.points]
    if sweep.design == "grid":
        return [dict(zip(keys, combo)) for combo in itertools.product(*(a.values for a in sweep.axes))]
    n = int(sweep.samples)
    if sweep.design == "lhs":
        from scipy.stats import qmc   # heavy (~0.6 s): only for lhs designs
        u = qmc.LatinHypercube(d=len(sweep.axes), rng=sweep.seed).random(n)          # (n, axes) in [0, 1)
    else:
        rng = np.random.default_rng(sweep.seed)
        u = np.stack([rng.random(n) for _ in sweep.axes], axis=1)
    cols = [_scale(a, [float(x) for x in u[:, j]]) for j, a in enumerate(sweep.axes)]
    return [dict(zip(keys, vals)) for vals in zip(*cols)]


def point_values(sweep: Sweep, point: dict) -> dict:
    """The values an evaluator gets for ``point``: the fixed overrides, then the point's axes."""
    return {**sweep.fixed, **point}

