"""Command line of the sweep engine: ``drumsweep sweep`` and ``drumsweep plot {regime,beds}``.

``register(subparsers)`` adds ``sweep``; ``register_plots(plot_subparsers)``
adds ``regime`` and ``beds`` under the existing ``plot`` subcommand. Handlers
raise ``ValueError`` (``SpecError``, ``OutputError``) or ``drumsweep.cli.CLIError``
for bad input; ``drumsweep.cli.main`` prints them as one line
``drumsweep: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

DEFAULT_OUTPUT = "drumsweep-regime.nc"


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} is invalid: allowed an integer >= 1")
    return n


def _assignment(text: str) -> tuple[str, Any]:
    """``delta_m=0.01`` -> ("delta_m", 0.01); a value that is not a number stays a string."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"invalid selection {text!r}: allowed AXIS=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        return name.strip(), value.strip()


def register(subparsers: Any) -> None:
    """Add ``drumsweep sweep [SPEC] -o OUT.nc [--workers N] [--scheduler ADDRESS] [--dry-run]``."""
    p = subparsers.add_parser(
        "sweep", help="run a grid of runs over dask into one netCDF file (resumable)",
        description="Run every point of a sweep specification (TOML, see docs/sweeps.md) on a "
                    "dask cluster and store them in one netCDF file. Running the same command "
                    "again resumes: finished runs are kept. Without SPEC: the embedded default "
                    f"regime sweep, written to {DEFAULT_OUTPUT} and its regime map to "
                    f"{DEFAULT_OUTPUT[:-3]}.png.")
    p.add_argument("spec", nargs="?", metavar="SPEC",
                   help="sweep specification (TOML); default: the embedded regime sweep")
    p.add_argument("-o", "--output", metavar="OUT.nc",
                   help=f"netCDF file (default: {DEFAULT_OUTPUT} without SPEC, else SPEC's "
                        "name with .nc, in the current folder)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="worker processes of the local dask cluster (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use an existing dask cluster: tcp://host:port or a scheduler file")
    p.add_argument("--dry-run", action="store_true",
                   help="print the number of runs and an estimate of time and disk, run nothing "
                        "else (times 8 sample runs)")
    p.add_argument("--overwrite", action="store_true",
                   help="discard an existing output (and its journal) instead of resuming it")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=cmd_sweep)


def _outputs(args: argparse.Namespace, spec: Any) -> tuple[str, str | None]:
    if args.output:
        out = args.output
    elif args.spec is None:
        out = DEFAULT_OUTPUT
    else:
        out = os.path.splitext(os.path.basename(args.spec))[0] + ".nc"
    png = os.path.splitext(out)[0] + ".png" if spec.plot else None
    return out, png


def _human(n_bytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n_bytes < 1000 or unit == "GB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1000
    return ""


def cmd_sweep(args: argparse.Namespace) -> int:
    from .engine import estimate, sweep
    from .spec import load_spec

    spec = load_spec(args.spec)
    out, png = _outputs(args, spec)
    axes = " x ".join(f"{'+'.join(a.name for a in g)} ({len(g[0].values)})" for g in spec.groups)
    if args.dry_run:
        est = estimate(spec, workers=1 if args.scheduler else args.workers)
        where = ("1 worker (divide by the cluster's worker count)" if args.scheduler
                 else f"{est['workers']} local workers")
        print(f"sweep {spec.name} ({spec.source}): {spec.n_runs} runs over {axes}")
        print(f"  time: {est['seconds_per_run']:.3g} s per run ({len(est['sample_runs'])} sample "
              f"runs) -> about {est['seconds'] / 60:.3g} min on {where}, plus start-up")
        print(f"  disk: about {_human(est['bytes'])} for {out} "
              f"({_human(est['bytes_raw'])} uncompressed)")
        for index, text in est["sample_failures"].items():
            print(f"  sample run {index} failed: {text}")
        if os.path.exists(out) or os.path.exists(out + ".journal"):
            print(f"  {out} exists: running would resume it (or refuse it if its spec differs)")
        return 0
    resuming = os.path.exists(out) or os.path.exists(out + ".journal")
    if png and os.path.exists(png) and not (resuming or args.overwrite):
        raise ValueError(f"image {png!r} exists; pass --overwrite to replace it, or choose "
                         "another output with -o")
    with sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
               overwrite=args.overwrite, progress=not args.quiet) as ds:
        n_ok = int((ds["status"] == "ok").sum())
        drawn = ""
        if png and "streak_index" in ds:
            _save_regime(ds, png, spec.plot)
            drawn = f", regime map {png}"
    print(f"{out}: {spec.n_runs} runs over {axes}, {n_ok} ok, {spec.n_runs - n_ok} not ok{drawn}")
    return 0


def _save_regime(ds: Any, png: str, plot: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..cli import _save_atomic
    from .plots import plot_regime

    fig = plot_regime(ds, plot["x"], plot["y"], plot.get("facet"), plot.get("sel"))
    try:
        _save_atomic(fig, png, "png", 120.0)
    finally:
        plt.close(fig)


# ------------------------------------------------------------------- plots
def register_plots(plot_subparsers: Any) -> None:
    """Add ``regime`` and ``beds`` to the subparsers of ``drumsweep plot``."""
    def common(q: argparse.ArgumentParser, suffix: str) -> None:
        q.add_argument("input", metavar="SWEEP.nc", help="netCDF file written by 'drumsweep sweep'")
        q.add_argument("--x", metavar="AXIS", help="axis along x (default: the first axis)")
        q.add_argument("--sel", type=_assignment, action="append", default=[], metavar="AXIS=VALUE",
                       help="value of an axis not drawn (repeatable; default: its middle value)")
        q.add_argument("-o", "--output", metavar="FILE.png",
                       help=f"image to write (default: SWEEP{suffix}.png)")
        q.add_argument("--dpi", type=float, default=150.0, help="resolution (default: %(default)s)")
        q.add_argument("--overwrite", action="store_true", help="replace an existing image")

    regime = plot_subparsers.add_parser(
        "regime", help="regime map of a sweep: streak index as colour, regime as marker",
        description="Where streaks form: streak index (colour) and regime (marker) over two "
                    "axes of a sweep, one panel per value of --facet.")
    common(regime, "-regime")
    regime.add_argument("--y", metavar="AXIS", help="axis along y (default: the second axis)")
    regime.add_argument("--facet", metavar="AXIS", help="one panel per value of this axis")
    regime.set_defaults(func=cmd_plot_sweep, figure_kind="regime")
    beds = plot_subparsers.add_parser(
        "beds", help="grid of the final bed images of a sweep over two axes",
        description="The final bed of every run on a grid over two axes of a sweep.")
    common(beds, "-beds")
    beds.add_argument("--y", metavar="AXIS", help="axis along y (default: the second axis)")
    beds.set_defaults(func=cmd_plot_sweep, figure_kind="beds")


def cmd_plot_sweep(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import xarray as xr

    from ..cli import CLIError, _save_atomic, check_output
    from .grid import sweep_axes
    from .plots import plot_beds, plot_regime

    out = args.output or f"{os.path.splitext(args.input)[0]}-{args.figure_kind}.png"
    check_output(out, args.overwrite)
    fmt = os.path.splitext(out)[1].lstrip(".").lower()
    if not os.path.isfile(args.input):
        raise CLIError(f"input file {args.input!r} does not exist")
    try:
        ds = xr.open_dataset(args.input)
    except Exception as exc:  # any failure to read is bad input here
        raise CLIError(f"cannot read input file {args.input!r} as netCDF: {exc}") from exc
    with ds:
        try:
            names = [g[0] for g in sweep_axes(ds)]
        except ValueError as exc:
            raise CLIError(f"{args.input}: {exc}") from None
        x = args.x or names[0]
        y = args.y or (names[1] if len(names) > 1 else None)
        sel = dict(args.sel)
        try:
            if args.figure_kind == "regime":
                if y is None:
                    raise ValueError(f"the regime map needs two axes; the sweep has one, {x}")
                fig = plot_regime(ds, x, y, args.facet, sel)
            else:
                fig = plot_beds(ds, x, y, sel)
        except ValueError as exc:
            raise CLIError(f"{args.input}: {exc}") from None
    try:
        _save_atomic(fig, out, fmt, args.dpi)
    finally:
        plt.close(fig)
    print(f"{out}: {args.figure_kind} of {args.input}")
    return 0
