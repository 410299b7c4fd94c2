"""Atomic output: write to a temporary file next to the target, then rename over it; the package paths.

Tables (CSV) are read and written by :mod:`prb_swim.core.tables`, which writes through :func:`atomic_path`.
"""
from __future__ import annotations

import contextlib
import os
import tempfile

from prb_swim.core.errors import InputError

#: The package's built-in data (specs, paper tables): ``prb_swim/data``.
DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
#: The source checkout's root (``models/`` lives there), when run from a checkout.
REPO_DIR = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ""):
    """Yield a temporary path in ``path``'s directory; on success rename it to ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise InputError(f"{path}: output directory {d} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix or os.path.splitext(path)[1], dir=d)
    os.close(fd)
    # mkstemp creates the file 0600; give the output the mode a plain open() would (0666 & ~umask)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


def check_output_dirs(*paths) -> None:
    """InputError naming the first of ``paths`` (None skipped) whose directory does not exist, so a
    command fails before it simulates anything rather than after."""
    for p in paths:
        if p and not os.path.isdir(os.path.dirname(os.path.abspath(p))):
            raise InputError(f"{p}: output directory does not exist")


def atomic_write_text(path: str, text: str) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)


def read_text(path, what: str = "file") -> str:
    """The text of ``path``; InputError naming the file if it is missing, a directory or not UTF-8."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            return fh.read()
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a {what}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
