"""``drumsweep refine``: add runs to a sweep file where its regime boundary is (resumable)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..inputs import regular_file
from .common import (
    CLIError,
    add_insecure,
    assignment,
    number_type,
    positive_int,
    report,
    run_sweep,
)


def _fraction(text: str) -> float:
    x = number_type(float)(text)
    if not (0 < x < 1 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"{text} is invalid: allowed 0 < F < 1 (a fraction of "
                                         "each axis' range)")
    return x


def register(subparsers: Any) -> None:
    """Add ``drumsweep refine OUT.nc --budget N [--axes X Y] [--min-spacing F] ...``."""
    p = subparsers.add_parser(
        "refine", help="add runs to a sweep where neighbouring runs differ in regime (resumable)",
        description="Add runs to a sweep file between neighbouring runs of different regimes, "
                    "round by round, until the budget is spent or no boundary edge is longer "
                    "than --min-spacing. The runs join the file as scattered points (their "
                    "parameters stored per run); 'drumsweep plot regime' draws them. Running "
                    "the same command again after an interruption finishes the interrupted "
                    "round first (docs/refine.md).")
    p.add_argument("input", metavar="OUT.nc", help="sweep file written by 'drumsweep sweep'")
    p.add_argument("--budget", type=positive_int, required=True, metavar="N",
                   help="at most N new runs in all")
    p.add_argument("--axes", nargs=2, metavar=("X", "Y"),
                   help="the two axes of the slice (default: the sweep's plot x and y)")
    p.add_argument("--sel", type=assignment, action="append", default=[], metavar="AXIS=VALUE",
                   help="value of an axis not refined (repeatable; default: the plot's sel, "
                        "else the middle value)")
    p.add_argument("--label", default="regime", metavar="NAME",
                   help="per-run variable whose changes mark the boundary (default: regime); a "
                        "numeric one is compared with --threshold")
    p.add_argument("--threshold", type=number_type(float), default=0.5, metavar="X",
                   help="level a numeric --label (or the fraction of an --over ensemble) "
                        "crosses (default: %(default)s)")
    p.add_argument("--over", metavar="AXIS",
                   help="an ensemble axis (e.g. f_c_offset): a location's label is whether the "
                        "fraction of its runs with streaks reaches --threshold, and each new "
                        "location gets one run per value of AXIS")
    p.add_argument("--min-spacing", type=_fraction, metavar="F",
                   help="stop halving boundary edges at this length, a fraction of each axis' "
                        "range (default: a quarter of the smallest grid step)")
    p.add_argument("--rounds", type=positive_int, metavar="K", help="at most K rounds")
    p.add_argument("--per-round", type=positive_int, metavar="N",
                   help="at most N runs per round (default: all a round finds)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, metavar="N",
                       help="worker processes of the local dask cluster (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use an existing dask cluster: tcp://host:port or a scheduler file")
    add_insecure(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=cmd_refine)


def cmd_refine(args: argparse.Namespace) -> int:
    """Refine the sweep file; print a one-line summary.

    Exit status: 0 when every run finished, 1 when runs did not finish (the
    reason is one line on stderr), 2 for bad input, 130 on Ctrl-C.
    """
    regular_file(args.input, "the input file")
    # dask and xarray load once the input is there
    from ..orchestrator.driver import summarize
    from ..orchestrator.refine import refine

    def call() -> Any:
        try:
            return refine(
                args.input, args.budget, axes=args.axes, sel=dict(args.sel) or None,
                label=args.label, threshold=args.threshold, over=args.over,
                min_spacing=args.min_spacing, rounds=args.rounds, per_round=args.per_round,
                workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                secure=not args.insecure)
        except ValueError as exc:
            text = str(exc)
            raise CLIError(text if args.input in text else f"{args.input}: {text}") from None

    ds, stopped = run_sweep(call)
    if stopped is not None:
        return stopped
    with ds:
        status = ds["status"].values
        summary = summarize(status, ds["message"].values)
        scattered = int((ds["on_grid"].values == 0).sum()) if "on_grid" in ds.variables else 0
        unfinished = int(ds["status"].isin(["lost", "pending"]).sum())
        n = len(status)
    print(f"{args.input}: {n} runs, {scattered} of them off the grid: {summary}")
    if unfinished:
        report(f"{unfinished} of {n} runs did not finish (their workers died); run the same "
               "command to run them again")
        return 1
    return 0
