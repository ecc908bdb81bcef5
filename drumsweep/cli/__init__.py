"""Command line: ``drumsweep run``, ``sweep``, ``refine`` and ``plot FIGURE``.

Modules
-------
common  errors, ``Params`` flags, output checks and figure files, shared by all
run     ``drumsweep run``: one run to netCDF
sweep   ``drumsweep sweep``: a grid of runs over dask into one netCDF file
refine  ``drumsweep refine``: runs added where a sweep's regime boundary is
plot    ``drumsweep plot {bed,series,regime,beds}``

Every subcommand module has a ``register(subparsers)`` function that adds its
parser and sets ``func`` to a handler ``handler(args) -> int``. A handler
reports bad input by raising ``ValueError``, ``OSError``, ``drumsweep.RunError``
or :class:`CLIError`; :func:`main` turns those into exit status 2 and one line
``drumsweep: error: <message>`` on stderr. Any other exception is a bug and
keeps its traceback. A new subcommand is a new module with ``register``, listed
in :data:`SUBCOMMANDS`; :func:`add_params_arguments` and :func:`params_from_args`
give it the same ``Params`` flags as ``run``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import RunError
from .._version import __version__
from . import plot, refine, run, sweep
from .common import PROG, CLIError, Parser, add_params_arguments, params_from_args, report

#: the modules whose ``register(subparsers)`` add the subcommands, in --help order
SUBCOMMANDS = (run, sweep, refine, plot)

__all__ = ["CLIError", "add_params_arguments", "build_parser", "main", "params_from_args"]


class _Version(argparse.Action):
    """``--version``: the version and, when known, the commit (``provenance.git_commit``:
    for an editable install, the checkout's, which moves on from the one it was built at)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the version and commit, and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        from ..provenance import git_commit

        commit = git_commit()
        print(f"{PROG} {__version__}" + (f" (commit {commit})" if commit else ""))
        parser.exit()


def build_parser() -> Parser:
    """The ``drumsweep`` parser with every subcommand registered."""
    parser = Parser(prog=PROG, description="Continuum model of a bead mixture in a rotating drum.")
    parser.add_argument("--version", action=_Version)
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``drumsweep`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help / --version (0) or a usage error (2, reported)
        return exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError, RunError, CLIError) as exc:
        report(exc)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
