"""Fit records: identified parameters with their uncertainty and provenance, as JSON.

A record (``fits/NAME.json``) is what every fit writes and what a spec can load its parameters
from (see README, "Fit records")::

    {
      "schema": "prb_swim.fit/2",
      "kind": "deflection",
      "parameters": {
        "stiffness": {"value": 0.8764, "unit": "N m/rad", "bounds": [0.2, 3.5],
                      "ci95": [0.87, 0.88], "stderr": 0.002, "interval": "wald-hac", "flags": []},
        ...
      },
      "statistics": {"cost": ..., "rmse": ..., "nfev": ..., "status": ..., "message": ..., "n_data": ...,
                     "warnings": [...], "intervals": {...}},
      "provenance": {"data_path": ..., "data_sha256": ..., "spec_path": ..., "spec_sha256": ...,
                     "command": ..., "package_version": ..., "mujoco_version": ..., "date": ...},
      "extra": {...}
    }

Bounds that are infinite are stored as ``null``; ``ci95``/``stderr`` are ``null`` when the fit could
not estimate them. No interval extends beyond its parameter's bounds: :class:`Param` clips one that
does and flags it (``clipped_lower``/``clipped_upper``), and flags a value on a bound
(``at_lower_bound``/``at_upper_bound``; its interval is then one-sided, ``one_sided``). ``interval``
names how the interval was made (``wald-iid``, ``wald-hac``, ``profile``; see docs/fitting.md).

Schema history: ``prb_swim.fit/1`` had no ``interval`` and ``flags``; such records still load (the
flags are derived from the values and bounds, an interval beyond them is cut) and a save writes the
current schema (``FitRecord.schema`` says which one a record was read in).

Records round-trip exactly: ``load_record(p) == r`` after ``save_record(r, p)``
(floats are written with ``repr`` precision; statistics, provenance and extra are normalised to
JSON types when the record is made, so what is compared is what is stored).
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import dataclasses
import math
import os
import shlex
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import MAX_NESTING, atomic_write_text, check_depth, read_text
from prb_swim.core.version import __version__

__all__ = ["SCHEMA", "SCHEMAS", "FLAGS", "Param", "at_bound", "FitRecord", "save_record", "load_record", "record_from_json", "file_sha256",
           "provenance", "jsonable"]

SCHEMA = "prb_swim.fit/2"
#: every schema :func:`record_from_json` reads (the oldest first)
SCHEMAS = ("prb_swim.fit/1", SCHEMA)
#: the flags a parameter may carry (see the module docstring)
FLAGS = ("at_lower_bound", "at_upper_bound", "one_sided", "clipped_lower", "clipped_upper", "not_estimable",
         "profile_failed")


def jsonable(v: Any) -> Any:
    """``v`` as plain JSON types (dict/list/str/float/int/bool/None): dataclasses as dicts, NumPy
    values as Python ones, NaN as None, infinities as "inf"/"-inf" (JSON has none)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return jsonable(dataclasses.asdict(v))
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else (None if math.isnan(f) else ("inf" if f > 0 else "-inf"))
    if v is None or isinstance(v, str):
        return v
    return str(v)


def _opt_float(v):
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def at_bound(value: float, lower: float, upper: float) -> tuple:
    """The flags ``at_lower_bound``/``at_upper_bound`` of ``value`` within (lower, upper): on a bound
    to 1e-6 of the bounds' span (1e-9 of the bound's size when the span is infinite)."""
    span = upper - lower
    out = []
    for name, b in (("at_lower_bound", lower), ("at_upper_bound", upper)):
        if not math.isfinite(b):
            continue
        tol = 1e-6 * span if math.isfinite(span) else 1e-9 * max(1.0, abs(b))
        if abs(value - b) <= tol:
            out.append(name)
    return tuple(out)


@dataclass(frozen=True)
class Param:
    """One identified parameter.

    Attributes:
        name: parameter name (the key in the record). value: best estimate, in ``unit``.
        unit: SI unit string, e.g. "N m/rad".
        bounds: (lower, upper) the fit was constrained to (+-inf when unbounded).
        ci95: (lower, upper) 95 % confidence interval, or None when not estimable; never beyond
            ``bounds`` (one that is given beyond them is clipped and flagged).
        stderr: standard error (linearised), or None.
        interval: how ``ci95`` was made ("wald-iid", "wald-hac", "profile"; None: not said, as in
            schema 1 records).
        flags: a tuple of :data:`FLAGS` (the bound flags are added from value, bounds and ci95).
    """

    name: str
    value: float
    unit: str
    bounds: tuple = (-math.inf, math.inf)
    ci95: tuple | None = None
    stderr: float | None = None
    interval: str | None = None
    flags: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "value", float(self.value))
        lo, hi = self.bounds
        object.__setattr__(self, "bounds", (float(lo) if lo is not None else -math.inf,
                                            float(hi) if hi is not None else math.inf))
        lo, hi = self.bounds
        flags = [str(f) for f in (self.flags or ())]
        for f in flags:
            if f not in FLAGS:
                raise ValueError(f"parameter {self.name}: unknown flag {f!r} (known: {', '.join(FLAGS)})")
        if self.ci95 is not None:
            a, b = self.ci95
            a, b = _opt_float(a), _opt_float(b)
            if a is not None and b is not None:
                if a < lo:
                    a = lo
                    flags.append("clipped_lower")
                if b > hi:
                    b = hi
                    flags.append("clipped_upper")
            object.__setattr__(self, "ci95", None if a is None or b is None else (a, b))
        flags += at_bound(self.value, lo, hi)
        if "at_lower_bound" in flags or "at_upper_bound" in flags:
            flags.append("one_sided")
        object.__setattr__(self, "flags", tuple(f for f in FLAGS if f in flags))
        object.__setattr__(self, "stderr", _opt_float(self.stderr))
        if self.interval is not None:
            object.__setattr__(self, "interval", str(self.interval))

    def to_json(self) -> dict:
        lo, hi = self.bounds
        return {"value": self.value, "unit": self.unit,
                "bounds": [lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None],
                "ci95": None if self.ci95 is None else list(self.ci95),
                "stderr": self.stderr, "interval": self.interval, "flags": list(self.flags)}


@dataclass
class FitRecord:
    """A fit's result: ``kind`` (e.g. "deflection", "gantry"), its parameters, statistics
    (cost, rmse, nfev, status, message, n_data, ...), provenance and free-form ``extra``; ``schema``
    the one it was read in (it is always written in :data:`SCHEMA`)."""

    kind: str
    parameters: dict
    statistics: dict
    provenance: dict
    extra: dict = field(default_factory=dict)
    schema: str = SCHEMA

    def __post_init__(self):
        params = {}
        for key, p in dict(self.parameters).items():
            if not isinstance(p, Param):
                raise TypeError(f"parameter {key!r} must be a Param, got {type(p).__name__}")
            params[key] = p
        self.parameters = params
        self.statistics = jsonable(dict(self.statistics))
        self.provenance = jsonable(dict(self.provenance))
        self.extra = jsonable(dict(self.extra or {}))

    def value(self, name: str) -> float:
        return self.parameters[name].value

    def to_json(self) -> dict:
        return {"schema": SCHEMA, "kind": self.kind,
                "parameters": {k: p.to_json() for k, p in self.parameters.items()},
                "statistics": self.statistics, "provenance": self.provenance, "extra": self.extra}

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=2, allow_nan=False) + "\n"


def save_record(record: FitRecord, path) -> None:
    """Write ``record`` to ``path`` as JSON, atomically (nothing is left behind on failure)."""
    atomic_write_text(os.fspath(path), record.dumps())


def _param_from_json(path: str, name: str, d: Any) -> Param:
    if not isinstance(d, dict):
        raise InputError(f"{path}: parameters.{name} must be an object")
    for key in ("value", "unit"):
        if key not in d:
            raise InputError(f"{path}: parameters.{name} has no {key!r}")
    val = d["value"]
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        raise InputError(f"{path}: parameters.{name}.value must be a finite number, got {val!r}")
    if not isinstance(d["unit"], str):
        raise InputError(f"{path}: parameters.{name}.unit must be a string")
    b = d.get("bounds", [None, None])
    if not isinstance(b, list) or len(b) != 2 or not all(x is None or isinstance(x, (int, float)) for x in b):
        raise InputError(f"{path}: parameters.{name}.bounds must be [lower, upper] (null = unbounded)")
    ci = d.get("ci95")
    if ci is not None and (not isinstance(ci, list) or len(ci) != 2
                           or not all(isinstance(x, (int, float)) for x in ci)):
        raise InputError(f"{path}: parameters.{name}.ci95 must be [lower, upper] or null")
    se = d.get("stderr")
    if se is not None and (isinstance(se, bool) or not isinstance(se, (int, float))):
        raise InputError(f"{path}: parameters.{name}.stderr must be a number or null")
    method = d.get("interval")
    if method is not None and not isinstance(method, str):
        raise InputError(f"{path}: parameters.{name}.interval must be a string or null")
    flags = d.get("flags", [])
    if not isinstance(flags, list) or not all(isinstance(f, str) and f in FLAGS for f in flags):
        raise InputError(f"{path}: parameters.{name}.flags must be a list of {', '.join(FLAGS)}")
    return Param(name=name, value=val, unit=d["unit"],
                 bounds=(-math.inf if b[0] is None else b[0], math.inf if b[1] is None else b[1]),
                 ci95=None if ci is None else tuple(ci), stderr=se, interval=method, flags=tuple(flags))


def record_from_json(data: Any, path: str = "<record>") -> FitRecord:
    """Validate a decoded record (``json.load`` output); errors name ``path``."""
    if not isinstance(data, dict):
        raise InputError(f"{path}: a fit record must be a JSON object")
    schema = data.get("schema")
    if schema not in SCHEMAS:
        raise InputError(f"{path}: not a prb_swim fit record (schema {schema!r}, expected one of "
                         f"{', '.join(repr(x) for x in SCHEMAS)})")
    kind = data.get("kind")
    if not isinstance(kind, str) or not kind:
        raise InputError(f"{path}: 'kind' must be a non-empty string")
    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        raise InputError(f"{path}: 'parameters' must be a non-empty object")
    for key in ("statistics", "provenance"):
        if not isinstance(data.get(key), dict):
            raise InputError(f"{path}: {key!r} must be an object")
    extra = data.get("extra", {})
    if not isinstance(extra, dict):
        raise InputError(f"{path}: 'extra' must be an object")
    return FitRecord(kind=kind, parameters={k: _param_from_json(path, k, v) for k, v in params.items()},
                     statistics=data["statistics"], provenance=data["provenance"], extra=extra, schema=schema)


def load_record(path) -> FitRecord:
    """Read a fit record (any of :data:`SCHEMAS`). Raises InputError naming the file if it is missing,
    not JSON, or not a prb_swim fit record."""
    path = os.fspath(path)
    text = read_text(path, "fit record")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: broken JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise InputError(f"{path}: nested deeper than {MAX_NESTING} levels") from None
    check_depth(data, path)
    return record_from_json(data, path)


def file_sha256(path) -> str | None:
    """sha256 hex digest of a file's bytes (None if there is no such file)."""
    try:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def provenance(data_path=None, spec_path=None, argv=None, spec_data: dict | None = None) -> dict:
    """Where a fit came from: the data and spec files (path + sha256), the command line, the
    package and MuJoCo versions and the UTC date (ISO 8601).

    ``spec_data`` (the spec's dict, with overrides applied) is hashed too when given, so a record
    says exactly which model it was fitted with even when the spec file was overridden.
    ``argv`` defaults to ``sys.argv``.
    """
    try:
        import mujoco

        mj = mujoco.__version__
    except Exception:  # pragma: no cover - mujoco is a hard dependency
        mj = None
    argv = list(sys.argv if argv is None else argv)
    out = {
        "data_path": None if data_path is None else os.fspath(data_path),
        "data_sha256": None if data_path is None else file_sha256(data_path),
        "spec_path": None if spec_path is None else os.fspath(spec_path),
        "spec_sha256": None if spec_path is None else file_sha256(spec_path),
        "command": shlex.join(str(a) for a in argv),
        "package_version": __version__,
        "mujoco_version": mj,
        "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
    }
    if spec_data is not None:
        blob = json.dumps(jsonable(spec_data), sort_keys=True).encode()
        out["spec_data_sha256"] = hashlib.sha256(blob).hexdigest()
    return out
