"""``drumsweep plot {bed,series,regime,beds}``: figures of a run's or a sweep's netCDF file.

Every kind goes the same way (:func:`cmd_plot`): check the image path, dpi and
format, open the input, draw, write the image atomically. A kind is a
subparser whose defaults name its ``draw(ds, args) -> Figure``.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from .common import CLIError, check_figure_output, number_type, open_input, write_figure


def _assignment(text: str) -> tuple[str, Any]:
    """``delta_m=0.01`` -> ("delta_m", 0.01); a value that is not a number stays a string."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"invalid selection {text!r}: allowed AXIS=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        return name.strip(), value.strip()


def _kind(kinds: Any, name: str, draw: Any, source: str, help: str, description: str
          ) -> argparse.ArgumentParser:
    """Add the figure ``name`` of a run (``source="run"``) or a sweep (``"sweep"``)."""
    q = kinds.add_parser(name, help=help, description=description)
    q.add_argument("input", metavar=f"{source.upper()}.nc",
                   help=f"netCDF file written by 'drumsweep {source}'")
    if source == "run":
        q.add_argument("-o", "--output", required=True, metavar="FILE.png",
                       help="image to write (format from the extension)")
    else:
        q.add_argument("--x", metavar="AXIS", help="axis along x (default: the first axis)")
        q.add_argument("--y", metavar="AXIS", help="axis along y (default: the second axis)")
        q.add_argument("--sel", type=_assignment, action="append", default=[],
                       metavar="AXIS=VALUE",
                       help="value of an axis not drawn (repeatable; default: its middle value)")
        q.add_argument("-o", "--output", metavar="FILE.png",
                       help=f"image to write (default: SWEEP-{name}.png)")
    q.add_argument("--dpi", type=number_type(float), default=150.0,
                   help="resolution (default: %(default)s)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing image")
    q.set_defaults(func=cmd_plot, draw=draw)
    return q


def register(subparsers: Any) -> None:
    """Add ``drumsweep plot FIGURE INPUT.nc [-o FILE.png] [--dpi X] [--overwrite] ...``."""
    p = subparsers.add_parser(
        "plot", help="draw a run's or a sweep's netCDF file as PNG (or PDF, SVG)",
        description="Figures of a run written by 'drumsweep run' (bed, series) or of a sweep "
                    "written by 'drumsweep sweep' (regime, beds).")
    kinds = p.add_subparsers(dest="figure", required=True, metavar="FIGURE")
    bed = _kind(kinds, "bed", _draw_bed, "run",
                "drum cross-section: bed composition (Figs. 9/13)",
                "The drum cross-section with the bed's small-bead fraction.")
    bed.add_argument("--snapshot", type=number_type(float), metavar="REV",
                     help="draw the bed snapshot nearest this time [rev] (default: the final bed)")
    _kind(kinds, "series", _draw_series, "run", "mid-layer time series (Figs. 8/10)",
          "q, u_A, u_B and delta at the layer midpoint against time.")
    regime = _kind(kinds, "regime", _draw_regime, "sweep",
                   "regime map of a sweep: streak index as colour, regime as marker",
                   "Where streaks form: streak index (colour) and regime (marker) over two "
                   "axes of a sweep, one panel per value of --facet.")
    regime.add_argument("--facet", metavar="AXIS", help="one panel per value of this axis")
    _kind(kinds, "beds", _draw_beds, "sweep",
          "grid of the final bed images of a sweep over two axes",
          "The final bed of every run on a grid over two axes of a sweep.")


# ------------------------------------------------------------- the figures
def _draw_bed(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting import plot_bed

    return plot_bed(ds, snapshot=args.snapshot).figure


def _draw_series(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting import plot_series

    return plot_series(ds)


def _draw_sweep(ds: Any, args: argparse.Namespace, draw: Any) -> Any:
    """``draw(x, y, sel)`` on a sweep's axes; a ValueError becomes a CLIError naming the input.

    x and y are ``--x`` and ``--y`` (default: the sweep's first two axes, y None
    if it has one), sel the ``--sel`` values of the others.
    """
    from ..orchestrator.grid import sweep_axes

    try:
        names = [g[0] for g in sweep_axes(ds)]
        x = args.x or names[0]
        y = args.y or (names[1] if len(names) > 1 else None)
        return draw(x, y, dict(args.sel))
    except ValueError as exc:
        raise CLIError(f"{args.input}: {exc}") from None


def _draw_regime(ds: Any, args: argparse.Namespace) -> Any:
    from ..orchestrator.plots import plot_regime

    def draw(x: str, y: str | None, sel: dict[str, Any]) -> Any:
        if y is None:
            raise ValueError(f"the regime map needs two axes; the sweep has one, {x}")
        return plot_regime(ds, x, y, args.facet, sel)

    return _draw_sweep(ds, args, draw)


def _draw_beds(ds: Any, args: argparse.Namespace) -> Any:
    from ..orchestrator.plots import plot_beds

    return _draw_sweep(ds, args, lambda x, y, sel: plot_beds(ds, x, y, sel))


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw ``args.figure`` of ``args.input`` into ``args.output`` (default: INPUT-FIGURE.png)."""
    out = args.output or f"{os.path.splitext(args.input)[0]}-{args.figure}.png"
    check_figure_output(out, args.overwrite, args.dpi)
    with open_input(args.input) as ds:
        write_figure(lambda: args.draw(ds, args), out, args.dpi)
    print(f"{out}: {args.figure} of {args.input}")
    return 0
