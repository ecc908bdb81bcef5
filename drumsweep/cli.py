"""Command line: ``drumsweep run ...`` and ``drumsweep plot {bed,series} ...``.

Every subcommand lives in a ``register(subparsers)`` function that adds its
parser and sets ``func`` to a handler ``handler(args) -> int``. A handler
reports bad input by raising ``ValueError``, ``OSError``, ``drumsweep.RunError``
or :class:`CLIError`; :func:`main` turns those into exit status 2 and one line
``drumsweep: error: <message>`` on stderr. Any other exception is a bug and
keeps its traceback.

To add a subcommand from another module, give that module a
``register(subparsers)`` function and add one import + call in
:func:`build_parser` (the marked place). :func:`add_params_arguments` and
:func:`params_from_args` give it the same ``Params`` flags as ``run``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
import time
import typing
from typing import Any, Callable, NoReturn, Sequence

from ._version import __version__
from .params import Params
from .state import RunError
from .scenes import SCENE_NAMES

PROG = "drumsweep"


class CLIError(Exception):
    """Bad command-line input found by a handler (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``drumsweep: error: <message>``."""

    def error(self, message: str) -> NoReturn:
        _report(message)
        self.exit(2)


def _report(message: object) -> None:
    text = " ".join(str(message).split()) or type(message).__name__
    print(f"{PROG}: error: {text}", file=sys.stderr)


# ----------------------------------------------------------------- Params flags
def _field_docs() -> dict[str, str]:
    """One help string per field from the ``name : text`` entries of Params' docstring."""
    docs: dict[str, str] = {}
    current: list[str] = []
    for line in (Params.__doc__ or "").splitlines():
        m = re.match(r"^    ([A-Za-z_]\w*(?:, [A-Za-z_]\w*)*) : (.*)$", line)
        if m:
            current = [n.strip() for n in m.group(1).split(",")]
            for name in current:
                docs[name] = m.group(2)
        elif current and line.startswith("        ") and line.strip():
            for name in current:
                docs[name] += " " + line.strip()
        else:
            current = []
    return {k: v.replace("``", "").replace("%", "%%") for k, v in docs.items()}


def _number_type(kind: type, optional: bool) -> Callable[[str], Any]:
    def convert(text: str) -> Any:
        if optional and text.strip().lower() == "none":
            return None
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid {kind.__name__} value: {text!r}" + (" (or 'none')" if optional else "")
            ) from None

    return convert


def _number_or_list(text: str) -> float | tuple[float, ...] | str:
    """``0.3`` -> 0.3; ``0.37,0.32`` -> (0.37, 0.32); ``track`` stays a word."""
    if text.strip() == "track":
        return "track"
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}: allowed a number, a comma-separated list of numbers or 'track'"
        ) from None
    return values if len(parts) > 1 else values[0]


def _flag_type(name: str, hint: Any) -> tuple[Callable[[str], Any], str]:
    """argparse type and metavar for a Params field's type hint."""
    args = set(typing.get_args(hint))
    if hint is float:
        return _number_type(float, False), "X"
    if hint is int:
        return _number_type(int, False), "N"
    if hint is str:
        return str, "NAME"
    if args == {float, type(None)}:
        return _number_type(float, True), "X|none"
    if args == {int, type(None)}:
        return _number_type(int, True), "N|none"
    if float in args and any(typing.get_origin(a) is tuple for a in args):
        return _number_or_list, "X[,X...]|track"
    raise TypeError(f"drumsweep.cli has no flag type for Params.{name}: {hint!r}")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per ``Params`` field (``omega_rpm`` -> ``--omega-rpm``), unset by default."""
    group = parser.add_argument_group(
        "model parameters", "fields of drumsweep.Params; unset flags keep the default")
    hints = typing.get_type_hints(Params)
    docs = _field_docs()
    defaults = {f.name: f.default for f in dataclasses.fields(Params)}
    for name in Params.field_names():
        kind, metavar = _flag_type(name, hints[name])
        text = docs.get(name, f"Params.{name}")
        group.add_argument(_flag(name), dest=f"param_{name}", type=kind, metavar=metavar,
                           default=argparse.SUPPRESS,
                           help=f"{text} (default: {defaults[name]})")


def params_from_args(args: argparse.Namespace) -> Params:
    """``Params`` from the flags given (raises ``ValueError`` for bad values)."""
    given = {n: getattr(args, f"param_{n}") for n in Params.field_names()
             if hasattr(args, f"param_{n}")}
    return Params(**given)


# -------------------------------------------------------------------- outputs
def check_output(path: str, overwrite: bool) -> None:
    """Fail before any work if ``path`` cannot be (re)written."""
    if os.path.exists(path) and not overwrite:
        raise CLIError(f"output file {path!r} exists; pass --overwrite to replace it")
    if os.path.isdir(path):
        raise CLIError(f"output {path!r} is a directory")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CLIError(f"output folder {folder!r} of {path!r} does not exist")


# ------------------------------------------------------------------------- run
_SCENE_OPTIONS = (
    # flag, type, metavar, help
    ("component", str, "small|large", "scene pure: the one component (default small)"),
    ("start", str, "steady|rest",
     "scene pure: start from the steady state or at rest (q = 0) (default steady)"),
    ("streak_width", float, "X", "scene core_streak: streak width [R] (default 0.1)"),
    ("streak_angle", float, "RAD",
     "scene core_streak: lab angle of the streak's axis [rad] (default -pi/2, straight down)"),
    ("fraction", float, "F", "scene mixed: small-bead fraction (default 0.5)"),
)


def register_run(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run", help="run the model and write its dataset to netCDF",
        description="Run the model for one scene and write the labelled output (netCDF).")
    p.add_argument("--scene", choices=SCENE_NAMES, default="core",
                   help="initial state (default: %(default)s)")
    p.add_argument("--revolutions", type=_number_type(float, False), default=5.0, metavar="REV",
                   help="duration [rev], a multiple of 1/n_theta (default: %(default)s)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.nc", help="netCDF file to write")
    p.add_argument("--record-every-rev", type=_number_type(float, False), default=0.005,
                   metavar="REV",
                   help="time-series sampling interval [rev], a multiple of 1/n_theta "
                        "(default: %(default)s)")
    p.add_argument("--snapshot-every-rev", type=_number_type(float, False), default=1.0,
                   metavar="REV",
                   help="bed snapshot interval [rev]; 0 for none (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    scene = p.add_argument_group("scene options", "passed to make_scene only when given")
    for name, kind, metavar, text in _SCENE_OPTIONS:
        conv = _number_type(kind, False) if kind is float else kind
        scene.add_argument(_flag(name), dest=f"scene_{name}", type=conv, metavar=metavar,
                           default=argparse.SUPPRESS, help=text)
    add_params_arguments(p)
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from .output import write_netcdf
    from .runner import run

    check_output(args.output, args.overwrite)
    params = params_from_args(args)
    options = {n: getattr(args, f"scene_{n}") for n, *_ in _SCENE_OPTIONS
               if hasattr(args, f"scene_{n}")}
    t0 = time.perf_counter()
    ds = run(params, args.scene, args.revolutions, record_every_rev=args.record_every_rev,
             snapshot_every_rev=args.snapshot_every_rev, progress=not args.quiet, **options)
    write_netcdf(ds, args.output, overwrite=args.overwrite)
    wall = time.perf_counter() - t0
    q_end = float(ds["q_mid"][-1])
    defect = float(ds["volume_defect"][-1])
    print(f"{args.output}: scene {args.scene}, {args.revolutions:g} rev in {wall:.1f} s, "
          f"{ds.attrs['n_steps']} steps, final q_mid = {q_end:.4f} omega R^2, "
          f"volume_defect = {defect:.3g} R^2")
    return 0


# ------------------------------------------------------------------------ plot
def register_plot(subparsers: Any) -> Any:
    p = subparsers.add_parser("plot", help="draw a run's netCDF file as PNG (or PDF, SVG)",
                              description="Figures of a run written by 'drumsweep run'.")
    kinds = p.add_subparsers(dest="figure", required=True, metavar="FIGURE")

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("input", metavar="RUN.nc", help="netCDF file written by 'drumsweep run'")
        q.add_argument("-o", "--output", required=True, metavar="FILE.png",
                       help="image to write (format from the extension)")
        q.add_argument("--dpi", type=_number_type(float, False), default=150.0,
                       help="resolution (default: %(default)s)")
        q.add_argument("--overwrite", action="store_true", help="replace an existing image")

    bed = kinds.add_parser("bed", help="drum cross-section: bed composition (Figs. 9/13)",
                           description="The drum cross-section with the bed's small-bead fraction.")
    common(bed)
    bed.add_argument("--snapshot", type=_number_type(float, False), metavar="REV",
                     help="draw the bed snapshot nearest this time [rev] (default: the final bed)")
    bed.set_defaults(func=cmd_plot)
    series = kinds.add_parser("series", help="mid-layer time series (Figs. 8/10)",
                              description="q, u_A, u_B and delta at the layer midpoint "
                                          "against time.")
    common(series)
    series.set_defaults(func=cmd_plot)
    return kinds


def _open_run(path: str) -> Any:
    import xarray as xr

    if not os.path.isfile(path):
        raise CLIError(f"input file {path!r} does not exist")
    try:
        return xr.load_dataset(path)
    except Exception as exc:  # any failure to read is bad input here
        raise CLIError(f"cannot read input file {path!r} as netCDF: {exc}") from exc


def cmd_plot(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backend_bases import FigureCanvasBase

    from . import plotting

    check_output(args.output, args.overwrite)
    if not (args.dpi > 0 and math.isfinite(args.dpi)):
        raise CLIError(f"dpi={args.dpi!r} is invalid: allowed a finite value > 0")
    fmt = os.path.splitext(args.output)[1].lstrip(".").lower()
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise CLIError(f"output {args.output!r}: unknown image format {fmt!r}; "
                       f"allowed {', '.join(sorted(supported))}")
    ds = _open_run(args.input)
    try:
        if args.figure == "bed":
            fig = plotting.plot_bed(ds, snapshot=args.snapshot).figure
        else:
            fig = plotting.plot_series(ds)
        _save_atomic(fig, args.output, fmt, args.dpi)
    finally:
        plt.close("all")
    print(f"{args.output}: {args.figure} of {args.input}")
    return 0


def _save_atomic(fig: Any, path: str, fmt: str, dpi: float) -> None:
    """Write the figure to a temporary file in the target folder, then rename."""
    from .output import atomic_write

    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi), suffix=f".{fmt}",
                 overwrite=True)


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """The ``drumsweep`` parser with every subcommand registered."""
    parser = _Parser(prog=PROG, description="Continuum model of a bead mixture in a rotating drum.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    register_run(subparsers)
    plot_kinds = register_plot(subparsers)
    # ---- subcommands from other modules: one import + one call each -----------
    from .orchestrator.cli import register as register_sweep
    from .orchestrator.cli import register_plots as register_sweep_plots

    register_sweep(subparsers)
    register_sweep_plots(plot_kinds)
    # ---------------------------------------------------------------------------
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
        _report(exc)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
