"""``drumsweep plot {bed,series,regime,beds}``: figures of a run's or a sweep's netCDF file.

Every kind goes the same way (:func:`cmd_plot`): check the image path, dpi and
format, open the input, draw, write the image atomically; a ``ValueError`` of the
drawing (what the file lacks) is reported with the file's name. A kind is a
subparser whose defaults name its ``draw(ds, args) -> Figure``. The functions that
read or draw import xarray's and matplotlib's modules, so that ``--help`` loads neither.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from typing import Any

import numpy as np

from ..inputs import nearest_value
from .common import (
    DPI,
    CLIError,
    assignment,
    check_figure_output,
    number_type,
    open_input,
    write_figure,
)

#: the default image's suffix of a sweep figure whose input's stem already ends in its name
_REPEATED = {"regime": "map", "beds": "grid", "probability": "map", "bed": "image",
             "series": "plot"}


def _sel_argument(parser: Any, help: str) -> None:
    parser.add_argument("--sel", type=assignment, action="append", default=[],
                        metavar="AXIS=VALUE", help=help)


def _kind(kinds: Any, name: str, draw: Any, source: str, help: str, description: str
          ) -> argparse.ArgumentParser:
    """Add the figure ``name`` of a run (``source="run"``) or a sweep (``"sweep"``)."""
    q = kinds.add_parser(name, help=help, description=description)
    if source == "run":
        q.add_argument("input", metavar="RUN.nc",
                       help="netCDF file written by 'drumsweep run', or a sweep's file with "
                            "--run or --sel")
        which = q.add_mutually_exclusive_group()
        which.add_argument("--run", type=number_type(int), metavar="N",
                           help="of a sweep's file: draw run N (the file's run index)")
        _sel_argument(which, "of a sweep's file: draw the run at these axis values (the nearest; "
                             "repeatable; axes not given: their middle value)")
    else:
        q.add_argument("input", metavar="SWEEP.nc", help="netCDF file written by 'drumsweep sweep'")
        q.add_argument("--x", metavar="AXIS", help="axis along x (default: the first axis)")
        q.add_argument("--y", metavar="AXIS", help="axis along y (default: the second axis)")
        _sel_argument(q, "value of an axis not drawn (repeatable; default: its middle value)")
    stem = "RUN" if source == "run" else "SWEEP"
    q.add_argument("-o", "--output", metavar="FILE.png",
                   help=f"image to write, format from the extension (default: {stem}-{name}.png, "
                        f"or {stem}-{_REPEATED[name]}.png if {stem} ends in '{name}')")
    q.add_argument("--dpi", type=number_type(float), default=150.0,
                   help=f"resolution, {DPI[0]:g} to {DPI[1]:g} (default: %(default)s)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing image")
    q.set_defaults(func=cmd_plot, draw=draw)
    return q


def register(subparsers: Any) -> None:
    """Add ``drumsweep plot FIGURE INPUT.nc [-o FILE.png] [--dpi X] [--overwrite] ...``."""
    p = subparsers.add_parser(
        "plot", help="draw a run's or a sweep's netCDF file as PNG (or PDF, SVG)",
        description="Figures of a run written by 'drumsweep run' (bed, series; of one run of a "
                    "sweep with --run or --sel) or of a sweep written by 'drumsweep sweep' "
                    "(regime, beds).")
    kinds = p.add_subparsers(dest="figure", required=True, metavar="FIGURE")
    bed = _kind(kinds, "bed", _draw_bed, "run",
                "drum cross-section: bed composition (Figs. 9/13)",
                "The drum cross-section with the bed's small-bead fraction.")
    bed.add_argument("--snapshot", type=number_type(float), metavar="REV",
                     help="draw the bed snapshot nearest this time [rev] (default: the final bed)")
    _kind(kinds, "series", _draw_series, "run", "mid-layer time series (Figs. 8/10)",
          "q, u_A, u_B and delta at the layer midpoint against time, in stacked panels "
          "(and the segment angles of the moving interface).")
    regime = _kind(kinds, "regime", _draw_regime, "sweep",
                   "regime map of a sweep: regime as colour, streak penetration as shade",
                   "Where streaks form: each run of a sweep is a cell over two axes, coloured "
                   "by its regime (none, partial, streaks, failed) and shaded by its streak "
                   "penetration, with its streak count; one panel per value of --facet.")
    regime.add_argument("--facet", metavar="AXIS", help="one panel per value of this axis")
    prob = _kind(kinds, "probability", _draw_probability, "sweep",
                 "streak probability of a sweep over an ensemble axis (f_c_offset)",
                 "The fraction of the runs along --over (an ensemble of f_c offsets by default) "
                 "whose regime is 'streaks', as colour over two other axes, with the line where "
                 "it crosses 1/2: a map that does not flip with one run's knife-edge.")
    prob.add_argument("--over", default=None, metavar="AXIS[,AXIS...]",
                      type=lambda text: tuple(a.strip() for a in text.split(",") if a.strip()),
                      help="the ensemble axes averaged over (default: the sweep's plot table's "
                           "'over', else f_c_offset)")
    prob.add_argument("--facet", metavar="AXIS", help="one panel per value of this axis")
    _kind(kinds, "beds", _draw_beds, "sweep",
          "grid of the final bed images of a sweep over two axes",
          "The final bed of every run on a grid over two axes of a sweep.")


# ------------------------------------------------------------- the figures
def _one_run(ds: Any, args: argparse.Namespace) -> Any:
    """The run to draw: ``ds`` itself for a run's file, the run ``--run`` or ``--sel`` of a sweep's."""
    from ..sweepfile import select, single_run, sweep_axes

    if "sweep_axes" not in ds.attrs:
        if args.run is not None or args.sel:
            raise CLIError(f"{args.input} is not a sweep's file (no attribute sweep_axes): "
                           "--run and --sel choose a run of a sweep's file")
        return ds
    runs = ds["run"].values
    if args.run is None and not args.sel:
        raise CLIError(f"{args.input} is a sweep of {len(runs)} runs: choose one with --run N "
                       f"(0 to {len(runs) - 1}) or --sel AXIS=VALUE")
    if args.run is not None:
        if args.run not in runs:
            raise CLIError(f"run={args.run} is invalid: allowed 0 to {len(runs) - 1} "
                           f"({args.input} has {len(runs)} runs)")
        k = int(np.nonzero(runs == args.run)[0][0])
    else:
        sub, _ = select(ds[["status"]], [], dict(args.sel))
        k = int(np.nonzero(runs == int(sub["run"].values[0]))[0][0])
    status = str(ds["status"].values[k])
    if status in ("error", "lost", "pending"):
        message = str(ds["message"].values[k]) if "message" in ds else ""
        raise CLIError(f"run {int(runs[k])} of {args.input} has status {status!r} and no data "
                       f"to draw" + (f": {message}" if message else ""))
    args.drawn = f" run {int(runs[k])} (" + ", ".join(
        f"{name} = {ds[name].values[k]:.4g}" if ds[name].dtype.kind == "f" else
        f"{name} = {ds[name].values[k]}" for group in sweep_axes(ds) for name in group) + ") of"
    return single_run(ds, k)


def _draw_bed(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting import plot_bed

    return plot_bed(_one_run(ds, args), snapshot=args.snapshot).figure


def _draw_series(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting import plot_series

    return plot_series(_one_run(ds, args))


def _draw_sweep(ds: Any, args: argparse.Namespace, draw: Any) -> Any:
    """``draw(x, y, sel)`` on a sweep's axes.

    x and y are ``--x`` and ``--y`` (default: the sweep's first two axes, y None
    if it has one), sel the ``--sel`` values of the others.
    """
    from ..sweepfile import require_grid, sweep_axes

    require_grid(ds)
    names = [g[0] for g in sweep_axes(ds)]
    x = args.x or names[0]
    y = args.y or (names[1] if len(names) > 1 else None)
    return draw(x, y, dict(args.sel))


def _draw_regime(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting.sweep import plot_regime

    def draw(x: str, y: str | None, sel: dict[str, Any]) -> Any:
        if y is None:
            raise ValueError(f"the regime map needs two axes; the sweep has one, {x}")
        return plot_regime(ds, x, y, args.facet, sel)

    return _draw_sweep(ds, args, draw)


def _draw_probability(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting.sweep import plot_probability
    from ..sweepfile import require_grid, sweep_axes

    require_grid(ds)
    over = args.over or tuple(json.loads(ds.attrs.get("sweep_plot") or "{}").get("over")
                              or ("f_c_offset",))
    names = [g[0] for g in sweep_axes(ds) if g[0] not in (*over, args.facet)]
    x = args.x or (names[0] if names else None)
    y = args.y or next((n for n in names if n != x), None)
    if x is None or y is None:
        raise ValueError(f"the probability map needs two axes besides --over {','.join(over)}")
    return plot_probability(ds, x, y, over, args.facet, dict(args.sel))


def _draw_beds(ds: Any, args: argparse.Namespace) -> Any:
    from ..plotting.sweep import plot_beds

    return _draw_sweep(ds, args, lambda x, y, sel: plot_beds(ds, x, y, sel))


def default_image(path: str, figure: str) -> str:
    """The image ``drumsweep plot FIGURE INPUT.nc`` writes without -o.

    ``INPUT-FIGURE.png`` next to the input; if the input's stem already ends
    in the figure's name (``drumsweep-regime.nc``), the word of ``_REPEATED``
    (``INPUT-map.png``) instead of repeating it.
    """
    stem = os.path.splitext(path)[0]
    last = re.split(r"[-_.]", os.path.basename(stem))[-1]
    return f"{stem}-{_REPEATED[figure] if last == figure else figure}.png"


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw ``args.figure`` of ``args.input`` into ``args.output`` (default: ``default_image``)."""
    out = args.output or default_image(args.input, args.figure)
    check_figure_output(out, args.overwrite, args.dpi)
    with open_input(args.input) as ds:
        try:
            write_figure(lambda: args.draw(ds, args), out, args.dpi)
        except ValueError as exc:  # what the file lacks: name the file
            text = str(exc)
            raise CLIError(text if args.input in text else f"{args.input}: {text}") from None
        snapped = _snapped(ds, args.sel)
    print(f"{out}: {args.figure} of{getattr(args, 'drawn', '')} {args.input}")
    for name, given, value in snapped:
        print(f"note: --sel {name}={given} drew the nearest value of the axis, {name} = {value:.6g}",
              file=sys.stderr)
    return 0


def _snapped(ds: Any, sel: list[tuple[str, Any]]) -> list[tuple[str, Any, float]]:
    """The ``--sel`` values that select a different (the nearest) value of their axis."""
    out = []
    for name, given in sel:
        if name not in ds.variables or ds[name].dtype.kind not in "fiu":
            continue
        value = nearest_value(name, list(dict.fromkeys(ds[name].values.tolist())), given)
        if float(value) != float(given):
            out.append((name, given, float(value)))
    return out
