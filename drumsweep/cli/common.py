"""What every subcommand shares: errors, ``Params`` flags, output checks, figure files.

A handler reports bad input by raising :class:`CLIError` (or ``ValueError``,
``OSError``, ``drumsweep.RunError``); ``drumsweep.cli.main`` prints it with
:func:`report` as one line ``drumsweep: error: <message>`` and returns exit
status 2.
"""

from __future__ import annotations

import argparse
import math
import contextlib
import dataclasses
import errno
import os
import sys
import tempfile
import typing
import warnings
from collections.abc import Callable, Iterator
from typing import Any, NoReturn

from ..inputs import regular_file
from ..orchestrator.errors import SweepError, SweepInterrupted
from ..params import Params

PROG = "drumsweep"
#: the resolutions of ``drumsweep plot --dpi`` [dots per inch]: a figure of a few inches at
#: 2000 dpi is already about 10^8 pixels
DPI = (10.0, 2000.0)


class CLIError(Exception):
    """Bad command-line input found by a handler (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``drumsweep: error: <message>``."""

    def error(self, message: str) -> NoReturn:
        report(message)
        self.exit(2)


def report(message: object) -> None:
    """Print ``drumsweep: error: <message>`` on one line of stderr."""
    text = " ".join(str(message).split()) or type(message).__name__
    print(f"{PROG}: error: {text}", file=sys.stderr)


# ---------------------------------------------------------------- flag types
def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} is invalid: allowed an integer >= 1")
    return n


def positive_number(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"{text} is invalid: allowed a finite number > 0")
    return x


def number_type(kind: type, optional: bool = False) -> Callable[[str], Any]:
    """argparse type for ``int`` or ``float``; with ``optional`` the word ``none`` gives None."""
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


def assignment(text: str) -> tuple[str, Any]:
    """``delta_m=0.01`` -> ("delta_m", 0.01); a value that is not a number stays a string."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"invalid selection {text!r}: allowed AXIS=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        return name.strip(), value.strip()


def flag(name: str) -> str:
    """The option of a Python name: ``omega_rpm`` -> ``--omega-rpm``."""
    return "--" + name.replace("_", "-")


# -------------------------------------------------------------- Params flags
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
        return number_type(float), "X"
    if hint is int:
        return number_type(int), "N"
    if hint is str:
        return str, "NAME"
    if args == {float, type(None)}:
        return number_type(float, True), "X|none"
    if args == {int, type(None)}:
        return number_type(int, True), "N|none"
    if float in args and any(typing.get_origin(a) is tuple for a in args):
        return _number_or_list, "X[,X...]|track"
    raise TypeError(f"drumsweep.cli has no flag type for Params.{name}: {hint!r}")


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per ``Params`` field (``omega_rpm`` -> ``--omega-rpm``), unset by default.

    The help of each flag is the field's ``help`` metadata, its allowed values
    (``Params.allowed``) and its default.
    """
    group = parser.add_argument_group(
        "model parameters", "fields of drumsweep.Params; unset flags keep the default")
    hints = typing.get_type_hints(Params)
    defaults = {f.name: f.default for f in dataclasses.fields(Params)}
    for name in Params.field_names():
        kind, metavar = _flag_type(name, hints[name])
        text = f"{Params.field_meta(name)['help']} Allowed: {Params.allowed(name)}."
        group.add_argument(flag(name), dest=f"param_{name}", type=kind, metavar=metavar,
                           default=argparse.SUPPRESS,
                           help=f"{text} (default: {defaults[name]})".replace("%", "%%"))


def params_from_args(args: argparse.Namespace) -> Params:
    """``Params`` from the flags given (raises ``ValueError`` for bad values)."""
    given = {n: getattr(args, f"param_{n}") for n in Params.field_names()
             if hasattr(args, f"param_{n}")}
    return Params(**given)


@contextlib.contextmanager
def one_line_warnings() -> Iterator[None]:
    """Show each warning raised inside as one line ``drumsweep: warning: <message>``."""
    def show(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        text = " ".join(str(message).split())
        print(f"{PROG}: warning: {text}", file=sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.showwarning = show
        for category in (RuntimeWarning, UserWarning):  # the model's and the sweep's: shown
            warnings.simplefilter("always", category)
        yield


def run_sweep(call: Callable[[], Any]) -> tuple[Any, int | None]:
    """``call()`` (a sweep, a refinement) with one-line warnings: ``(its result, None)``, or
    ``(None, exit status)`` when the sweep stopped: 130 after Ctrl-C (its message printed),
    1 after a ``SweepError`` (reported)."""
    with one_line_warnings():
        try:
            return call(), None
        except SweepInterrupted as exc:
            print(f"{PROG}: {exc}", file=sys.stderr)
            return None, 130
        except SweepError as exc:
            report(exc)
            return None, 1


# ------------------------------------------------------------------- files
def check_output_path(path: str) -> None:
    """Fail before any work if no file can be created at ``path``.

    Refuses an empty name, a name ending in a path separator or naming a
    folder, a folder that does not exist and one this process cannot create
    files in (tried with a temporary file, which is removed). Whether a file
    already at ``path`` may be replaced is the caller's decision.
    """
    if not path:
        raise CLIError("output path '' is invalid: allowed a file name")
    if path.endswith(("/", os.sep)) or os.path.isdir(path):
        raise CLIError(f"output {path!r} is invalid: it names a folder; allowed a file name")
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # the file would replace the link instead of its target
            raise CLIError(f"output {path!r} is invalid: it is a symbolic link that loops; "
                           "allowed a file name or a link to one") from None
    folder = os.path.dirname(os.path.realpath(path))  # the folder a link's target is written in
    if not os.path.isdir(folder):
        raise CLIError(f"output folder {folder!r} of {path!r} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".drumsweep-probe-"):
            pass
    except OSError as exc:
        raise CLIError(f"output {path!r} cannot be written: folder {folder!r}: "
                       f"{exc.strerror}") from None


def check_output(path: str, overwrite: bool) -> None:
    """Fail before any work if ``path`` cannot be (re)written (:func:`check_output_path`)."""
    check_output_path(path)
    if os.path.exists(path) and not overwrite:
        raise CLIError(f"output file {path!r} exists; pass --overwrite to replace it")


def open_input(path: str) -> Any:
    """The netCDF file ``path`` as an ``xarray.Dataset`` (close it, e.g. with ``with``; the
    coordinates of earlier releases renamed); a FIFO, device or folder is refused before it
    is opened."""
    import xarray as xr  # only a command that reads a file loads it

    from ..output import current_names

    regular_file(path, "the input file")
    try:
        return current_names(xr.open_dataset(path))
    except Exception as exc:  # any failure to read is bad input here
        raise CLIError(f"cannot read input file {path!r} as netCDF: {exc}") from exc


def image_format(path: str) -> str:
    """The image format of ``path``'s extension (``png``, ``pdf``, ...) if matplotlib writes it."""
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = os.path.splitext(path)[1].lstrip(".").lower()
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise CLIError(f"output {path!r}: unknown image format {fmt!r}; "
                       f"allowed {', '.join(sorted(supported))}")
    return fmt


def check_figure_output(path: str, overwrite: bool, dpi: float) -> None:
    """Fail before any work if the image ``path`` cannot be written at ``dpi`` (:data:`DPI`)."""
    check_output(path, overwrite)
    if not DPI[0] <= dpi <= DPI[1]:
        raise CLIError(f"dpi={dpi!r} is invalid: allowed {DPI[0]:g} to {DPI[1]:g}")
    image_format(path)


def write_figure(draw: Callable[[], Any], path: str, dpi: float) -> None:
    """Draw a figure with ``draw()`` and write it to ``path``, then close every figure.

    The format comes from the extension; the image is written to a temporary
    file in the target folder and renamed, so ``path`` is complete or untouched.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..output import atomic_write

    fmt = image_format(path)
    try:
        fig = draw()
        atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi),
                     suffix=f".{fmt}", overwrite=True)
    finally:
        plt.close("all")


def add_insecure(parser: Any) -> None:
    """The ``--insecure`` flag of the commands that start a local dask cluster."""
    parser.add_argument("--insecure", action="store_true",
                        help="the local dask cluster talks plain TCP (for a machine whose users "
                             "all trust each other); by default it talks TLS with temporary "
                             "credentials that only this process holds, so no other user can "
                             "connect to it")
