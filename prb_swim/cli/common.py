"""The one CLI grammar: shared options declared once, the one output writer, progress bars.

Every command that takes a spec takes it as its **first positional argument** (optional where a
built-in model exists). Shared options mean the same everywhere:

======================  =====================================================================
``SPEC``                the model spec (TOML); ``--spec SPEC`` still works, with a deprecation line
``--set KEY=VALUE``     override a spec value by its dotted key (repeatable; values are TOML literals)
``--out PATH``          the command's main result; its format comes from the suffix (:func:`write_output`)
``--plot PNG``          a figure of the result
``--summary JSON``      a JSON summary of the result
``--workers N``         processes to run on (default 1: serial)
``--quiet``             no progress bars or notes (errors still print)
======================  =====================================================================
"""
from __future__ import annotations

import argparse
import json
import os
import sys

from tqdm import tqdm

from prb_swim.core import records
from prb_swim.core.errors import InputError
from prb_swim.core import io as core_io
from prb_swim.core.io import atomic_write_text
from prb_swim.core.pool import check_workers
from prb_swim.core.tables import write_table

__all__ = ["add_spec", "add_set", "add_out", "add_plot", "add_summary", "add_workers", "add_quiet",
           "add_common", "spec_of", "deprecated", "write_output", "Progress", "say", "check_outputs",
           "jsonable"]


def deprecated(old: str, new: str) -> None:
    """Print the one-line deprecation note for an old spelling (to stderr)."""
    print(f"prb-swim: warning: {old} is deprecated and will be removed in the next release; use {new}",
          file=sys.stderr)


class _DeprecatedAlias(argparse.Action):
    """An old option spelling: stores into ``dest`` and prints a deprecation line."""

    def __init__(self, option_strings, dest, new: str = "", **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        deprecated(option_string, self.new)
        setattr(namespace, self.dest, values)


def alias(p: argparse.ArgumentParser, old: str, dest: str, new: str, **kw) -> None:
    """Accept ``old`` (e.g. ``--threads``) as a deprecated spelling of the option stored in ``dest``."""
    p.add_argument(old, dest=dest, action=_DeprecatedAlias, new=new, help=argparse.SUPPRESS, **kw)


def add_spec(p: argparse.ArgumentParser, default: str | None = None, help: str = "model spec (TOML)") -> None:
    """The spec as the first positional argument (optional when ``default`` names a built-in one).

    The old ``--spec SPEC`` spelling is accepted with a deprecation line; :func:`spec_of` reads both."""
    if default is None:
        p.add_argument("spec", nargs="?", default=None, metavar="SPEC", help=help)
    else:
        p.add_argument("spec", nargs="?", default=None, metavar="SPEC",
                       help=f"{help} (default: the built-in {os.path.basename(default)})")
    p.set_defaults(_spec_default=default)
    alias(p, "--spec", "_spec_option", "the spec as the first argument (prb-swim CMD SPEC ...)")


def spec_of(args, required: bool = True) -> str | None:
    """The spec the user gave (positional, or the deprecated ``--spec``), else the built-in default."""
    pos, opt = getattr(args, "spec", None), getattr(args, "_spec_option", None)
    if pos is not None and opt is not None and pos != opt:
        raise InputError(f"two specs given: {pos} and --spec {opt}")
    spec = pos or opt or getattr(args, "_spec_default", None)
    if spec is None and required:
        raise InputError("SPEC: a model spec (TOML) is required as the first argument")
    return spec


def add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a spec value by its dotted key, e.g. rod.links=40 (repeatable)")


def add_out(p: argparse.ArgumentParser, help: str, required: bool = False,
            formats: str | None = ".csv, .json, .md/.txt, .xml") -> None:
    """``--out PATH``; ``formats`` (the suffixes it takes) is appended to the help, None for none."""
    p.add_argument("--out", required=required, metavar="PATH",
                   help=help + (f" (format from the suffix: {formats})" if formats else ""))


def add_plot(p: argparse.ArgumentParser, help: str = "write a PNG figure of the result") -> None:
    p.add_argument("--plot", metavar="PNG", help=help)


def add_summary(p: argparse.ArgumentParser, help: str = "write a JSON summary of the result") -> None:
    p.add_argument("--summary", metavar="JSON", help=help)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    return check_workers(v)


def add_workers(p: argparse.ArgumentParser, help: str = "processes to run on (default 1: serial)") -> None:
    p.add_argument("--workers", type=_positive_int, default=1, metavar="N", help=help)


def add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars or notes")


def add_common(p: argparse.ArgumentParser, *, spec: bool | str = True, out: str | None = None,
               plot: str | None = None, summary: str | None = None, workers: bool = False,
               out_required: bool = False) -> None:
    """Declare the shared options a command takes, in the one order (SPEC, --set, --out, --plot,
    --summary, --workers, --quiet). ``spec`` may be a built-in default path."""
    if spec:
        add_spec(p, default=spec if isinstance(spec, str) else None)
        add_set(p)
    if out is not None:
        add_out(p, out, required=out_required)
    if plot is not None:
        add_plot(p, plot)
    if summary is not None:
        add_summary(p, summary)
    if workers:
        add_workers(p)
    add_quiet(p)


def say(args, *lines) -> None:
    """Print result lines to stdout unless ``--quiet``."""
    if getattr(args, "quiet", False):
        return
    for line in lines:
        print(line)


def check_outputs(*paths, inputs=()) -> None:
    """The output policy, before any work (:func:`prb_swim.core.io.check_outputs`): every output a
    regular file or absent, in an existing writable directory; no two outputs the same file, no
    output one of ``inputs``. The CLI's main applies it to every command's --out/--plot/--summary."""
    core_io.check_outputs(*paths, inputs=inputs)


jsonable = records.jsonable   # the one converter to JSON types (dataclasses, NumPy, NaN, inf)


def write_output(path: str, result) -> None:
    """Write ``result`` to ``path`` in the format its suffix names, atomically.

    * ``.json``: a dict/list/dataclass as JSON;
    * ``.csv``: a ``{column: values}`` dict as a table, or a ready CSV string;
    * ``.md``, ``.txt``, ``.xml`` (and anything else): text (a string, or lines joined).
    """
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix == ".json":
        atomic_write_text(path, json.dumps(jsonable(result), indent=2) + "\n")
    elif suffix == ".csv" and isinstance(result, dict):
        write_table(path, result)
    else:
        text = result if isinstance(result, str) else "\n".join(result)
        atomic_write_text(path, text if text.endswith("\n") else text + "\n")


class Progress:
    """A tqdm progress bar behind the library's ``progress(done, total, note)`` callback.

    Use ``with Progress(args, "sweep") as cb: library_call(..., progress=cb)``; silent with
    ``--quiet`` or when stderr is not a terminal and ``always`` is False."""

    def __init__(self, args=None, desc: str = "", unit: str = "it", always: bool = False):
        self.quiet = bool(getattr(args, "quiet", False))
        self.desc, self.unit, self.always = desc, unit, always
        self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()
        return False

    def __call__(self, done: int, total: int, note: str = "") -> None:
        if self.quiet:
            return
        if self._bar is None:
            self._bar = tqdm(total=total, desc=self.desc, unit=self.unit, file=sys.stderr,
                             disable=not (self.always or sys.stderr.isatty()))
        if total != self._bar.total:
            self._bar.total = total
        self._bar.n = done
        if note:
            self._bar.set_postfix_str(note, refresh=False)
        self._bar.refresh()

    def note(self, text: str) -> None:
        """A one-line note (e.g. 'resuming: 4 points already in res.csv'), unless --quiet."""
        if not self.quiet:
            if self._bar is not None:
                self._bar.write(text, file=sys.stderr)
            else:
                print(text, file=sys.stderr)
