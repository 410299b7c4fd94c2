"""Command-line interface: ``prb-swim COMMAND ...``; the only place that parses, prints and exits.

Bad input (a bad spec, a missing file, a broken TOML) prints one line naming the key or file and
exits with status 2; a diverging simulation exits with status 3. No traceback, no partial output.
Each command group lives in its own module (``prb_swim.cli.<group>``) and registers its commands
with :func:`register`; :func:`main` parses and dispatches to the command's ``func``.
"""
from __future__ import annotations

import argparse
import os
import sys

from prb_swim.cli import fit, flagellum, media, microswimmer, model, spine, sweep
from prb_swim.core.errors import PrbSwimError, SimulationDiverged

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


def main(argv=None) -> int:
    p = parser()
    try:
        args = p.parse_args(argv)
    except _UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    func = getattr(args, "func", None)
    if func is None:
        (getattr(args, "_group_parser", None) or p).print_help()
        return 0
    try:
        return int(func(args) or 0)
    except SimulationDiverged as exc:
        print(f"prb-swim: error: {exc}", file=sys.stderr)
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
        print(f"prb-swim: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("prb-swim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
