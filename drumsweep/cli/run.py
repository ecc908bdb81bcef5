"""``drumsweep run``: one run of the model written to netCDF."""

from __future__ import annotations

import argparse
import time
from typing import Any

import drumsweep  # drumsweep.run looked up (and imported) when the command runs

from ..params import DEFAULT_DEFECT_TOLERANCE
from ..scenes import SCENE_NAMES
from .common import (
    add_params_arguments,
    check_output,
    flag,
    number_type,
    one_line_warnings,
    params_from_args,
)

#: options of make_scene: flag name, type, metavar, help
SCENE_OPTIONS = (
    ("component", str, "small|large", "scene pure: the one component (default small)"),
    ("start", str, "steady|rest",
     "scene pure: start from the steady state or at rest (q = 0) (default steady)"),
    ("streak_width", float, "X", "scene core_streak: streak width [R] (default 0.1)"),
    ("streak_angle", float, "RAD",
     "scene core_streak: lab angle of the streak's axis [rad] (default -pi/2, straight down)"),
    ("fraction", float, "F", "scene mixed: small-bead fraction (default 0.5)"),
)


def register(subparsers: Any) -> None:
    """Add ``drumsweep run [--scene NAME] [--revolutions REV] -o FILE.nc [Params flags]``."""
    p = subparsers.add_parser(
        "run", help="run the model and write its dataset to netCDF",
        description="Run the model for one scene and write the labelled output (netCDF).")
    p.add_argument("--scene", choices=SCENE_NAMES, default="core",
                   help="initial state (default: %(default)s)")
    p.add_argument("--revolutions", type=number_type(float), default=5.0, metavar="REV",
                   help="duration [rev], a positive multiple of 1/n_theta (one bed update); "
                        "other values are refused (default: %(default)s)")
    p.add_argument("-o", "--output", metavar="FILE.nc",
                   help="netCDF file to write (default: SCENE.nc in the current folder)")
    p.add_argument("--record-every-rev", type=number_type(float), default=None,
                   metavar="REV",
                   help="time-series sampling interval [rev], a multiple of 1/n_theta "
                        "(default: the multiple nearest to 0.005 rev)")
    p.add_argument("--snapshot-every-rev", type=number_type(float), default=1.0,
                   metavar="REV",
                   help="bed snapshot interval [rev]; 0 for none (default: %(default)s)")
    p.add_argument("--defect-tolerance", type=number_type(float), default=DEFAULT_DEFECT_TOLERANCE,
                   metavar="X",
                   help="warn when positivity clipping creates more than this fraction of the "
                        "bead volume (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    scene = p.add_argument_group("scene options", "passed to make_scene only when given")
    for name, kind, metavar, text in SCENE_OPTIONS:
        conv = number_type(kind) if kind is float else kind
        scene.add_argument(flag(name), dest=f"scene_{name}", type=conv, metavar=metavar,
                           default=argparse.SUPPRESS, help=text)
    add_params_arguments(p)
    p.set_defaults(func=cmd_run)


def output(args: argparse.Namespace) -> str:
    """The file ``drumsweep run`` writes: ``-o``, else ``SCENE.nc``."""
    return f"{args.scene}.nc" if args.output is None else args.output


def cmd_run(args: argparse.Namespace) -> int:
    """Run, write the netCDF file and print a one-line summary.

    Warnings (a long run, volume created by positivity clipping) are shown as one
    line each, ``drumsweep: warning: ...``, and kept in the file's ``warnings``
    attribute.
    """
    args.output = output(args)
    check_output(args.output, args.overwrite)
    params = params_from_args(args)
    options = {n: getattr(args, f"scene_{n}") for n, *_ in SCENE_OPTIONS
               if hasattr(args, f"scene_{n}")}
    t0 = time.perf_counter()
    with one_line_warnings():
        ds = drumsweep.run(params, args.scene, args.revolutions,
                           record_every_rev=args.record_every_rev,
                           snapshot_every_rev=args.snapshot_every_rev, progress=not args.quiet,
                           defect_tolerance=args.defect_tolerance, **options)
    drumsweep.write_netcdf(ds, args.output, overwrite=args.overwrite)
    wall = time.perf_counter() - t0
    compiling = float(ds.attrs.get("compile_time", 0.0))
    took = f"{wall - compiling:.1f} s" + (f", compiling {compiling:.0f} s" if compiling else "")
    q_end = float(ds["q_mid"][-1])
    defect = float(ds["volume_defect"][-1])
    print(f"{args.output}: scene {args.scene}, {args.revolutions:g} rev in {took}, "
          f"{ds.attrs['n_steps']} steps, final q_mid = {q_end:.4f} omega R^2, "
          f"volume_defect = {defect:.3g} R^2")
    return 0
