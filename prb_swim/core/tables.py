"""The one table format: CSV with a header row of column names, ``#`` comment lines, SI values.

Every CSV prb_swim reads (trajectories, deflection traces, marker files, speed tables, sweep results,
calibration points, paper tables) goes through :func:`read_table`, and every CSV it writes through
:func:`write_table`, so every reader accepts the same things (a UTF-8 byte-order mark, comment lines,
blank lines, surrounding spaces) and refuses the same things with one line naming the file and the
column or row: a missing file, a file that is not UTF-8 text, a missing column, a ragged row, a
non-numeric or non-finite value where a number is needed.
"""
from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import atomic_path, read_text

__all__ = ["Table", "read_table", "write_table", "MAX_TABLE_BYTES"]

#: Largest table file read [bytes]; anything bigger is refused rather than read without limit.
MAX_TABLE_BYTES = 512 * 1024 * 1024


class Table:
    """Rows of named columns read from a CSV file.

    ``table[name]`` is the column as a (rows,) float array (:class:`InputError` naming the file and
    column if it is missing or not numeric); ``table.text(name)`` the raw strings; ``table.rows`` one
    ``{name: str}`` dict per row; ``table.comments`` the ``#`` lines (without the ``#``).
    """

    def __init__(self, names, rows, comments=(), path: str = "<table>"):
        self.names = list(names)
        self.rows = [dict(zip(self.names, r)) for r in rows]
        self.comments = list(comments)
        self.path = path
        self._cache: dict = {}

    def __len__(self) -> int:
        return len(self.rows)

    def __contains__(self, name) -> bool:
        return name in self.names

    def require(self, *names) -> "Table":
        missing = [n for n in names if n not in self.names]
        if missing:
            raise InputError(f"{self.path}: missing column{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(missing)} (has {', '.join(self.names) or 'none'})")
        return self

    def text(self, name) -> list:
        self.require(name)
        return [r[name] for r in self.rows]

    def column(self, name, *, allow_nan: bool = False, allow_empty: bool = False) -> np.ndarray:
        """Column ``name`` as floats. Empty cells are NaN when ``allow_empty``; NaN/inf refused unless
        ``allow_nan``."""
        key = (name, allow_nan, allow_empty)
        if key in self._cache:
            return self._cache[key]
        self.require(name)
        out = np.empty(len(self.rows))
        for i, r in enumerate(self.rows):
            v = r[name].strip()
            if v == "" and allow_empty:
                out[i] = math.nan
                continue
            try:
                out[i] = float(v)
            except ValueError:
                raise InputError(f"{self.path}: column {name}, row {i + 1}: not a number: {v!r}") from None
            if not allow_nan and not math.isfinite(out[i]):
                raise InputError(f"{self.path}: column {name}, row {i + 1}: {v} is not finite")
        self._cache[key] = out
        return out

    def __getitem__(self, name) -> np.ndarray:
        return self.column(name)

    def columns(self, names=None) -> dict:
        """``{name: float column}`` for ``names`` (default: all)."""
        return {n: self.column(n) for n in (self.names if names is None else names)}


def _read_text(path, max_bytes: int, what: str = "table") -> str:
    """The file's text: a regular file (no FIFO, device or directory) of at most ``max_bytes``, UTF-8
    with an optional byte-order mark (:func:`prb_swim.core.io.read_text`)."""
    return read_text(path, what if what.endswith(" file") or what == "table" else f"{what} file", max_bytes,
                     missing=what if what.endswith(" file") else "file")


def read_table(path, *, required=(), min_rows: int = 1, max_bytes: int = MAX_TABLE_BYTES,
               what: str = "table") -> Table:
    """Read a CSV table: ``#`` comment lines and blank lines skipped, the first other line the header.

    Args:
        required: column names that must be present.
        min_rows: fewest data rows accepted.
        what: what the file is, for messages ("trace", "marker file", ...).
    """
    path = os.fspath(path)
    text = _read_text(path, max_bytes, what)
    comments, lines = [], []
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            comments.append(s[1:].strip())
            continue
        lines.append(line)
    if not lines:
        raise InputError(f"{path}: empty {what} (no header row)")
    try:
        rows = list(csv.reader(io.StringIO("\n".join(lines))))
    except csv.Error as e:
        raise InputError(f"{path}: malformed CSV ({e})") from None
    names = [h.strip() for h in rows[0]]
    if any(not n for n in names):
        raise InputError(f"{path}: empty column name in the header")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{path}: repeated column {', '.join(dup)}")
    body = []
    for i, r in enumerate(rows[1:], start=1):
        if len(r) != len(names):
            raise InputError(f"{path}: row {i} has {len(r)} fields, the header {len(names)}")
        body.append([c.strip() for c in r])
    if len(body) < min_rows:
        raise InputError(f"{path}: {what} needs at least {min_rows} data row{'s' if min_rows > 1 else ''}, "
                         f"has {len(body)}")
    t = Table(names, body, comments, path)
    t.require(*required)
    return t


def _cell(v, digits: int) -> str:
    if isinstance(v, str):
        return v
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def write_table(path, columns: dict, *, comments=(), digits: int = 9, immediate: bool = False) -> None:
    """Write ``{name: (rows,) values}`` as CSV (``#`` comments first, then the header), atomically.

    Numbers are written with ``digits`` significant digits; strings as they are. ``immediate``: on
    disk at once even inside an output transaction (:func:`prb_swim.core.io.atomic_path`)."""
    cols = {k: (list(v) if not isinstance(v, str) else [v]) for k, v in columns.items()}
    lengths = {len(v) for v in cols.values()}
    if len(lengths) > 1:
        raise ValueError(f"columns of unequal length: { {k: len(v) for k, v in cols.items()} }")
    n = lengths.pop() if lengths else 0
    with atomic_path(path, immediate=immediate) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            for c in comments:
                fh.write(f"# {c}\n")
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(list(cols))
            for i in range(n):
                w.writerow([_cell(v[i], digits) for v in cols.values()])
