"""``drumsweep sweep``: a grid of runs over dask into one netCDF file (resumable)."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Iterator
from typing import Any

from ..orchestrator.engine import MAX_RUNS
from .common import PROG, check_output_path, report, write_figure

#: output of ``drumsweep sweep`` without SPEC and -o; its regime map is the same name with .png
DEFAULT_OUTPUT = "drumsweep-regime.nc"


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} is invalid: allowed an integer >= 1")
    return n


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
                   help="discard an existing output (and its journal): this deletes its finished "
                        "runs; without it the sweep resumes")
    p.add_argument("--max-runs", type=_positive_int, metavar="N", default=MAX_RUNS,
                   help=f"run a sweep of up to N runs (default: {MAX_RUNS}; a larger grid is "
                        "refused, check it with --dry-run first)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=cmd_sweep)


def _outputs(args: argparse.Namespace, spec: Any) -> tuple[str, str | None]:
    """The sweep's netCDF file and, if the spec has a plot table, its regime map."""
    if args.output is not None:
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


def _dry_run(args: argparse.Namespace, spec: Any, out: str, axes: str) -> int:
    """Print the number of runs and the estimated time and disk of the sweep."""
    from ..orchestrator.engine import estimate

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
    if spec.n_runs > args.max_runs:
        print(f"  {spec.n_runs} runs are more than --max-runs {args.max_runs}: running it needs "
              f"--max-runs {spec.n_runs}")
    if os.path.exists(out) or os.path.exists(out + ".journal"):
        print(f"  {out} exists: running would resume it (or refuse it if its spec differs)")
    return 0


@contextlib.contextmanager
def _one_line_warnings() -> Iterator[None]:
    """Print the sweep's warnings as ``drumsweep: warning: ...`` lines on stderr."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run (or resume) the sweep, draw its regime map, print a one-line summary.

    Exit status: 0 when every run finished (ok or a model failure: error,
    nonfinite, defect), 1 when runs did not finish (lost, or the sweep
    stopped: the reason is one line on stderr), 2 for bad input, 130 on Ctrl-C.
    """
    from ..orchestrator.engine import SweepInterrupted, summarize, sweep
    from ..orchestrator.plots import plot_regime
    from ..orchestrator.spec import load_spec
    from ..orchestrator.store import SweepError

    spec = load_spec(args.spec)
    out, png = _outputs(args, spec)
    check_output_path(out)
    axes = " x ".join(f"{'+'.join(a.name for a in g)} ({len(g[0].values)})" for g in spec.groups)
    if args.dry_run:
        return _dry_run(args, spec, out, axes)
    resuming = os.path.exists(out) or os.path.exists(out + ".journal")
    if png and os.path.exists(png) and not (resuming or args.overwrite):
        raise ValueError(f"image {png!r} exists; pass --overwrite to replace it, or choose "
                         "another output with -o")
    with _one_line_warnings():
        try:
            ds = sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                       overwrite=args.overwrite, progress=not args.quiet,
                       max_runs=args.max_runs)
        except SweepInterrupted as exc:
            print(f"{PROG}: {exc}", file=sys.stderr)
            return 130
        except SweepError as exc:
            report(exc)
            return 1
    with ds:
        summary = summarize(ds["status"].values, ds["message"].values)
        unfinished = int(ds["status"].isin(["lost", "pending"]).sum())
        drawn = ""
        if png and "streak_index" in ds:
            plot = spec.plot
            write_figure(lambda: plot_regime(ds, plot["x"], plot["y"], plot.get("facet"),
                                             plot.get("sel")), png, 120.0)
            drawn = f"; regime map {png}"
    print(f"{out}: {spec.n_runs} runs over {axes}: {summary}{drawn}")
    if unfinished:
        report(f"{unfinished} of {spec.n_runs} runs did not finish (their workers died); run the "
               "same command to run them again")
        return 1
    return 0
