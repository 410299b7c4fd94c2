"""Command-line interface: ``prb-swim COMMAND ...``; the only place that parses, prints and exits.

Bad input (a bad spec, a missing file, a broken TOML) prints one line naming the key or file and
exits with status 2; a diverging simulation exits with status 3. No traceback, no partial output.
Each command group lives in its own module (``prb_swim.cli.<group>``) and registers its commands
with :func:`register`; :func:`main` parses and dispatches to the command's ``func``.
"""
from __future__ import annotations

import argparse
import functools
import os
import stat
import sys
import warnings

from prb_swim.cli import common, fit, flagellum, media, microswimmer, model, spine, sweep
from prb_swim.core.errors import InputError, PrbSwimError, SimulationDiverged
from prb_swim.core.io import Terminated, cleanup_on_signals, file_kind, transaction

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3

#: The command groups, in the order ``prb-swim --help`` lists them.
GROUPS = (model, fit, spine, flagellum, microswimmer, sweep, media)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the option (exit 2), not the usage block."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="prb-swim",
                description="Pseudo-rigid-body simulator for elastic swimmers (MuJoCo). All units SI.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    parents = {}
    for name, hlp in (("fit", "identify parameters from measured data; writes a fit record"),
                      ("reproduce", "reproduce a paper's table"),
                      ("optimize", "design optimisation")):
        q = sub.add_parser(name, help=hlp)
        q.set_defaults(_group_parser=q)
        parents[name] = q.add_subparsers(dest=f"{name}_command", metavar="WHAT", parser_class=_Parser)
    for g in GROUPS:
        g.register(sub, parents)
    return p


#: The argparse destinations that name a command's output files (every command spells them so).
OUTPUT_DESTS = ("out", "plot", "summary")


def _paths(v) -> list:
    if isinstance(v, str):
        return [v]
    if isinstance(v, (list, tuple)):
        return [x for x in v if isinstance(x, str)]
    return []


def io_paths(args) -> tuple[list, list]:
    """(outputs, inputs) of a parsed command line: the ``--out``/``--plot``/``--summary`` values, and
    every other argument value that names an existing file (the spec, traces, runs, videos...)."""
    outs, ins = [], []
    for dest, v in vars(args).items():
        if dest in ("set", "func") or dest.startswith("_group") or dest.endswith("_command"):
            continue
        if dest in OUTPUT_DESTS:
            outs += [p for p in _paths(v) if p]
        else:
            ins += [p for p in _paths(v) if p and os.path.lexists(p)]
    return outs, ins


def check_inputs(paths) -> None:
    """A named input that exists must be a regular file or a directory: never a FIFO (reading it would
    block), a device (/dev/zero reads forever) or a socket."""
    for p in paths:
        try:
            mode = os.stat(p).st_mode
        except OSError:
            continue
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise InputError(f"{p}: is {file_kind(mode)}, not a regular file")


def _run_command(func, args) -> int:
    """Run a command under the output policy: outputs checked before any work, all or none written,
    temporary files removed on SIGTERM/SIGHUP as on SIGINT; warnings shown after a success only."""
    outs, ins = io_paths(args)
    check_inputs(ins)
    common.check_outputs(*outs, inputs=ins)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        with cleanup_on_signals(), transaction():
            rc = int(func(args) or 0)
    seen = set()
    for w in caught:
        text = " ".join(str(w.message).split())
        if text not in seen:
            seen.add(text)
            print(f"prb-swim: warning: {text}", file=sys.stderr)
    return rc


def _error(msg: str) -> None:
    print(f"prb-swim: error: {' '.join(msg.split())}", file=sys.stderr)


@functools.cache
def shared_parser() -> argparse.ArgumentParser:
    """The parser, built once a process (building it costs ~50 ms; parsing reuses it: every parse
    starts from a fresh namespace, and no action mutates its defaults)."""
    return parser()


def main(argv=None) -> int:
    p = shared_parser()
    try:
        args = p.parse_args(argv)
    except _UsageError as exc:
        _error(str(exc))
        return EXIT_BAD_INPUT
    func = getattr(args, "func", None)
    if func is None:
        (getattr(args, "_group_parser", None) or p).print_help()
        return 0
    try:
        return _run_command(func, args)
    except SimulationDiverged as exc:
        _error(str(exc))
        return EXIT_DIVERGED
    except BrokenPipeError:  # e.g. `prb-swim info SPEC | head`
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except (PrbSwimError, OSError) as exc:
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.filename}: {exc.strerror}"
        _error(msg)
        return EXIT_BAD_INPUT
    except MemoryError:
        _error("out of memory: the model or the run is too large for this machine")
        return EXIT_BAD_INPUT
    except Terminated as exc:
        print(f"prb-swim: terminated ({exc})", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("prb-swim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
