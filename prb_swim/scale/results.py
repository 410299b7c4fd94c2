"""A sweep's results file: one row per completed point, rewritten atomically as points complete (at
most every :attr:`Results.min_interval` seconds, and when the sweep stops).

Columns: ``point`` (0-based, design order), the axis keys, the metrics, ``error`` ("" on success)
and ``wall_time`` [s]; rows sorted by point. Floats are written with repr precision, so a resumed
sweep reads back exactly what it wrote, and its finished file equals an uninterrupted run's byte for
byte. The file is written by :func:`prb_swim.core.tables.write_table` (atomic) and read back by
:func:`prb_swim.core.tables.read_table`.

- :class:`Results`: the rows done so far and the file.
- :func:`read_results`: an existing file's rows that match the design (the resume).
- :func:`fingerprint`: everything besides a point's axis values that determines its row (the base
  spec's contents, ``sweep.fixed``, the system, the metrics, the package version); stored in the file
  as a ``# fingerprint: {...}`` comment line, and a resume from a file with another fingerprint is
  refused (saying what changed) unless the sweep restarts.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Mapping

from prb_swim.core.errors import InputError
from prb_swim.core.io import read_bytes
from prb_swim.core.tables import read_table, write_table
from prb_swim.core.version import __version__
from prb_swim.scale.designs import POINT_COLUMN, TAIL_COLUMNS, Sweep, cell

__all__ = ["Results", "read_results", "fingerprint", "FINGERPRINT_COMMENT"]

#: the comment line of a results file that holds its fingerprint: ``# fingerprint: {json}``
FINGERPRINT_COMMENT = "fingerprint:"
#: what each fingerprint field is, for the message when it changed
_FIELDS = {"base_sha256": "base spec contents", "fixed": "sweep.fixed", "system": "sweep.system",
           "metrics": "sweep.metrics", "version": "prb_swim version"}


def fingerprint(sweep: Sweep) -> dict:
    """What determines a row besides its point's axis values: the sha256 of the base spec's bytes,
    ``sweep.fixed`` (as the CSV writes values), the system, the metrics and the package version."""
    return {"base_sha256": hashlib.sha256(read_bytes(sweep.base, "base spec")).hexdigest(),
            "fixed": {k: cell(v) for k, v in sorted(sweep.fixed.items())},
            "system": sweep.system,
            "metrics": None if sweep.metrics is None else list(sweep.metrics),
            "version": __version__}


def _fingerprint_line(fp: dict) -> str:
    return f"{FINGERPRINT_COMMENT} {json.dumps(fp, sort_keys=True, separators=(',', ':'))}"


def _changes(old: dict, new: dict) -> list:
    out = []
    for k, what in _FIELDS.items():
        if old.get(k) != new.get(k):
            if k == "fixed" and isinstance(old.get(k), dict):
                a, b = old[k], new[k]
                keys = sorted(set(a) | set(b))
                diff = [f"{x}: {a.get(x, '(none)')} -> {b.get(x, '(none)')}" for x in keys if a.get(x) != b.get(x)]
                out.append(f"{what} ({'; '.join(diff)})")
            elif k in ("system", "version", "metrics"):
                out.append(f"{what} ({old.get(k)} -> {new.get(k)})")
            else:
                out.append(what)
    return out


def check_fingerprint(path: str, comments, fp: dict, rows: int) -> None:
    """InputError naming ``path`` when its stored fingerprint is not ``fp`` (or it has rows and none)."""
    stored = [c[len(FINGERPRINT_COMMENT):].strip() for c in comments if c.startswith(FINGERPRINT_COMMENT)]
    if not stored:
        if rows:
            raise InputError(f"{path}: holds {rows} row(s) but no sweep fingerprint (written by an older "
                             "prb_swim?); rerun with --restart to start over, or give another --out")
        return
    try:
        old = json.loads(stored[-1])
    except json.JSONDecodeError:
        old = None
    if not isinstance(old, dict):
        raise InputError(f"{path}: its fingerprint line is malformed; rerun with --restart to start over")
    changed = _changes(old, fp)
    if changed:
        raise InputError(f"{path}: its rows were computed with another {', '.join(changed)}; rerun with "
                         "--restart to start over, or give another --out")


class Results:
    """The rows done so far (point index -> (metrics dict or None, error, wall time [s])) and the CSV.

    ``metrics`` is the metric columns (None until the first successful point names them, when the
    sweep file lists none)."""

    def __init__(self, sweep: Sweep, path: str, points: list, metrics=None, rows: dict | None = None,
                 fingerprint: dict | None = None):
        self.sweep, self.path, self.points = sweep, path, points
        self.fingerprint = fingerprint
        self.metrics = metrics
        self.rows = {} if rows is None else rows
        self.cells = [[cell(p[k]) for k in sweep.keys] for p in points]
        self._text: dict = {}      # point -> (its row, the row's metric/error/wall cells): formatted once
        #: [s] the least time between two rewrites while points complete (a rewrite syncs the file to
        #: disk, ~10 ms: after every point of a fast sweep it was ~15 % of a 144-point study's wall time);
        #: the last point, and :meth:`write` (which the sweep calls when it stops, however it stops),
        #: always write, so a killed process loses at most this much work to re-run on resume
        self.min_interval = 0.5
        self._written = -math.inf

    def header(self) -> list:
        return [POINT_COLUMN, *self.sweep.keys, *(self.metrics or ()), *TAIL_COLUMNS]

    def record(self, i: int, raw, error, wall: float) -> None:
        """Record point ``i``'s evaluation (``raw`` the evaluator's metrics dict, or ``error``) and
        rewrite the file. A NaN or missing metric makes the point failed; a non-dict ``raw`` is a bug."""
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
        now = time.monotonic()
        if now - self._written >= self.min_interval or len(self.rows) >= len(self.points):
            self.write()

    def _row_text(self, i: int, metrics: tuple) -> list:
        """Point ``i``'s metric, error and wall-time cells (formatted once per row and metric list: the
        file is rewritten after every point, and formatting every row each time grew as n^2)."""
        row = self.rows[i]
        got = self._text.get(i)
        if got is None or got[0] is not row or got[1] != metrics:
            vals, err, wall = row
            got = self._text[i] = (row, metrics, [*(cell(vals[m]) if vals else "" for m in metrics), err, cell(wall)])
        return got[2]

    @property
    def failed(self) -> int:
        """The number of failed points recorded."""
        return sum(1 for _, err, _ in self.rows.values() if err)

    def write(self) -> None:
        """Rewrite the whole CSV atomically: the header and every row done, sorted by point."""
        order = sorted(self.rows)
        metrics = tuple(self.metrics or ())
        text = [self._row_text(i, metrics) for i in order]
        cols = {POINT_COLUMN: [str(i) for i in order]}
        for j, key in enumerate(self.sweep.keys):
            cols[key] = [self.cells[i][j] for i in order]
        for j, name in enumerate((*metrics, *TAIL_COLUMNS)):
            cols[name] = [t[j] for t in text]
        comments = [_fingerprint_line(self.fingerprint)] if self.fingerprint is not None else []
        # every cell a string: written as it is; on disk at once (a killed sweep resumes from it)
        write_table(self.path, cols, comments=comments, immediate=True)
        self._written = time.monotonic()

    def dicts(self) -> list[dict]:
        """The rows in point order: ``point``, the axis values, the metrics (None when failed),
        ``error`` and ``wall_time``."""
        out = []
        for i in sorted(self.rows):
            vals, err, wall = self.rows[i]
            row = {POINT_COLUMN: i, **self.points[i]}
            for m in self.metrics or ():
                row[m] = vals[m] if vals else None
            row["error"], row["wall_time"] = err, wall
            out.append(row)
        return out


def read_results(path: str, sweep: Sweep, points: list, cells: list, fp: dict | None = None):
    """Read an existing results CSV: (metric columns or None, {point: row}, rows dropped).

    Rows whose point index or axis values no longer match the design are dropped (they rerun).

    Raises InputError naming the file when its columns are not this sweep's, it is malformed, or
    its fingerprint is not ``fp`` (when given: :func:`fingerprint`), saying what changed.
    """
    table = read_table(path, min_rows=0, what="results file")
    keys = list(sweep.keys)
    head = [POINT_COLUMN, *keys]
    want = head + list(sweep.metrics or ["..."]) + list(TAIL_COLUMNS)
    header = table.names
    metrics = header[len(head):-len(TAIL_COLUMNS)] if len(header) >= len(head) + len(TAIL_COLUMNS) else None
    if (metrics is None or header[:len(head)] != head or tuple(header[-len(TAIL_COLUMNS):]) != TAIL_COLUMNS
            or (sweep.metrics is not None and tuple(metrics) != sweep.metrics)
            or any(m in head or m in TAIL_COLUMNS for m in metrics)):
        raise InputError(f"{path}: not this sweep's results (columns {','.join(header)}; this sweep writes "
                         f"{','.join(want)}); give another --out or remove the file")
    if fp is not None:
        check_fingerprint(path, table.comments, fp, len(table))
    done, dropped = {}, 0
    for r, row in enumerate(table.rows, 1):
        try:
            i = int(row[POINT_COLUMN])
            vals = {m: float(row[m]) for m in metrics if row[m] != ""}
            wall = float(row[TAIL_COLUMNS[1]])
        except ValueError:
            raise InputError(f"{path}: row {r}: a point index, metric or wall_time is not a number") from None
        if i in done:
            raise InputError(f"{path}: point {i} appears twice")
        err = row[TAIL_COLUMNS[0]]
        if (not (0 <= i < len(points)) or [row[k] for k in keys] != [c.strip() for c in cells[i]]
                or (not err and len(vals) != len(metrics))):
            dropped += 1
            continue
        done[i] = (None if err else vals, err, wall)
    return (tuple(metrics) if metrics else sweep.metrics), done, dropped
