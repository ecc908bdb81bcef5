"""``drumsweep sweep``: a grid of runs over dask into one netCDF file (resumable).

The sweep's engine (``orchestrator.driver``: dask, xarray, numba) is imported once the
spec is read and its size allowed, so a refused spec is answered without it.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from ..orchestrator import hpc
from ..orchestrator.cluster import MAX_WORKER_LOSSES, QUEUE_TIMEOUT
from ..orchestrator.errors import SweepError
from ..orchestrator.schedule import MAX_BATCH
from ..orchestrator.spec import DRY_RUN_CHECKS, MAX_RUNS, load_spec
from .common import (
    PROG,
    CLIError,
    add_insecure,
    check_output_path,
    one_line_warnings,
    positive_int,
    positive_number,
    report,
    run_sweep,
    write_figure,
)

#: output of ``drumsweep sweep`` without SPEC and -o; its regime map is the same name with .png
DEFAULT_OUTPUT = "drumsweep-regime.nc"


def _checked(check: Any) -> Any:
    """argparse type of a check of drumsweep.orchestrator.hpc."""
    def convert(text: str) -> Any:
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


#: the options that need --cluster, as argparse dests
_CLUSTER_ONLY = ("jobs", "cores", "memory", "walltime", "queue", "account", "job_extra",
                 "job_prologue", "cluster_option", "print_job_script")
#: with --cluster only, but with a default
_CLUSTER_DEFAULTS = {"queue_timeout": QUEUE_TIMEOUT}


def register(subparsers: Any) -> None:
    """Add ``drumsweep sweep [SPEC] -o OUT.nc [--workers N | --scheduler ADDRESS |
    --cluster KIND --jobs N ...] [--dry-run]``."""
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
    where.add_argument("--workers", type=positive_int, metavar="N",
                       help="worker processes of the local dask cluster (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use an existing dask cluster: tcp://host:port or a scheduler file")
    where.add_argument("--cluster", choices=tuple(hpc.KINDS),
                       help="submit batch jobs that run the workers, with dask-jobqueue "
                            "(pip install 'drumsweep[hpc]'; docs/hpc.md); options left out "
                            "come from jobqueue.KIND.* in ~/.config/dask/jobqueue.yaml")
    jobs = p.add_argument_group(
        "batch jobs (with --cluster)",
        "Each job runs one single-threaded worker process per core; the jobs are cancelled "
        "when the sweep ends, fails or is interrupted. Unset options come from the dask "
        "configuration (jobqueue.KIND.cores, .memory, .walltime, .queue, .account, ...).")
    jobs.add_argument("--jobs", type=positive_int, metavar="N",
                      help="number of batch jobs (default: 1)")
    jobs.add_argument("--cores", type=positive_int, metavar="N",
                      help="cores of each job = its worker processes")
    jobs.add_argument("--memory", type=_checked(lambda text: hpc.check_memory(text.strip())),
                      metavar="SIZE",
                      help="memory of each job, e.g. 16GB (shared by its workers)")
    jobs.add_argument("--walltime", type=_checked(hpc.check_walltime), metavar="TIME",
                      help="wall time of each job, e.g. 02:00:00")
    jobs.add_argument("--queue", metavar="NAME", help="queue (SLURM: partition)")
    jobs.add_argument("--account", metavar="NAME",
                      help="account charged (SLURM, PBS: -A; SGE, LSF: project -P)")
    jobs.add_argument("--job-extra", action="append", default=[], metavar="DIRECTIVE",
                      help="another batch directive, without its prefix; repeat for more; "
                           "write it with '=' when it starts with '-', e.g. "
                           "--job-extra=--qos=normal (job_extra_directives)")
    jobs.add_argument("--job-prologue", action="append", default=[], metavar="COMMAND",
                      help="a shell line run in the job before the workers start, e.g. "
                           "'module load python'; repeat for more (job_script_prologue)")
    jobs.add_argument("--cluster-option", action="append", default=[],
                      type=_checked(hpc.parse_option), metavar="KEY=VALUE",
                      help="any other keyword of the dask-jobqueue cluster, e.g. "
                           "local_directory=/scratch/$USER or interface=ib0; VALUE is read as "
                           "YAML; repeat for more")
    jobs.add_argument("--queue-timeout", type=positive_number, metavar="SECONDS",
                      default=QUEUE_TIMEOUT,
                      help=f"stop when no job has started a worker after SECONDS (default "
                           f"{QUEUE_TIMEOUT:g}: jobs still queued; the same command resumes)")
    jobs.add_argument("--print-job-script", action="store_true",
                      help="print the job script a job would run and exit; submits nothing")
    p.add_argument("--dry-run", action="store_true",
                   help="print the number of runs and an estimate of time and disk, run nothing "
                        "else (times 8 sample runs)")
    p.add_argument("--overwrite", action="store_true",
                   help="discard an existing output (and its parts folder): this deletes its finished "
                        "runs; without it the sweep resumes")
    p.add_argument("--max-runs", type=positive_int, metavar="N", default=MAX_RUNS,
                   help=f"run a sweep of up to N runs (default: {MAX_RUNS}; a larger grid is "
                        "refused, check it with --dry-run first)")
    p.add_argument("--batch-size", type=positive_int, metavar="N", default=None,
                   help="runs per dask task (default: chosen batch by batch, about 5 s of "
                        "work by the measured run time, shrinking towards the end of the "
                        f"sweep; docs/sweeps.md, Batches; at most {MAX_BATCH})")
    add_insecure(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=cmd_sweep)


def outputs(args: argparse.Namespace, spec: Any) -> tuple[str, str | None]:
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


def _dry_run(args: argparse.Namespace, spec: Any, out: str, axes: str,
             batch: tuple[int, int] | None = None) -> int:
    """Print the number of runs and the estimated time and disk of the sweep."""
    from ..orchestrator import driver

    workers = 1 if args.scheduler else batch[0] * batch[1] if batch else args.workers
    est = driver.estimate(spec, workers=workers)
    if args.scheduler:
        where = "1 worker (divide by the cluster's worker count)"
    elif batch:
        where = (f"{workers} workers of {batch[0]} {args.cluster} jobs (at this machine's "
                 "speed, not counting time in the queue)")
    else:
        where = f"{est['workers']} local workers"
    print(f"sweep {spec.name} ({spec.source}): {spec.n_runs} runs over {axes}")
    if spec.n_runs > DRY_RUN_CHECKS:
        print(f"  checked: {DRY_RUN_CHECKS} sample runs' parameters, memory and time (the "
              f"sweep checks all {spec.n_runs} before it starts)")
    print(f"  time: {est['seconds_per_run']:.3g} s per run ({len(est['sample_runs'])} sample "
          f"runs) -> about {est['seconds'] / 60:.3g} min on {where}, plus start-up")
    print(f"  disk: about {_human(est['bytes'])} for {out} "
          f"({_human(est['bytes_raw'])} uncompressed)")
    for index, text in est["sample_failures"].items():
        print(f"  sample run {index} failed: {text}")
    if spec.n_runs > args.max_runs:
        print(f"  {spec.n_runs} runs are more than --max-runs {args.max_runs}: running it needs "
              f"--max-runs {spec.n_runs}")
    if os.path.exists(out) or os.path.exists(out + ".parts"):
        print(f"  {out} exists: running would resume it (or refuse it if its spec differs)")
    return 0


def _cluster_options(args: argparse.Namespace) -> dict[str, Any] | None:
    """The dask-jobqueue keywords of the --cluster options (None without --cluster)."""
    if args.cluster is None:
        used = [f"--{d.replace('_', '-')}" for d in _CLUSTER_ONLY if getattr(args, d)]
        used += [f"--{d.replace('_', '-')}" for d, v in _CLUSTER_DEFAULTS.items()
                 if getattr(args, d) != v]
        if used:
            raise CLIError(f"{', '.join(used)} {'needs' if len(used) == 1 else 'need'} "
                           f"--cluster {{{','.join(hpc.KINDS)}}}")
        return None
    options: dict[str, Any] = {}
    for key, value in args.cluster_option:
        if key in options:
            raise CLIError(f"--cluster-option {key} is given twice")
        options[key] = value
    try:
        return hpc.cluster_options(args.cluster, cores=args.cores, memory=args.memory,
                                   walltime=args.walltime, queue=args.queue,
                                   account=args.account, job_extra=args.job_extra,
                                   prologue=args.job_prologue, options=options)
    except ImportError as exc:
        raise CLIError(str(exc)) from None
    except ValueError as exc:  # name the flag where there is one
        text = str(exc)
        for dest in ("cores", "memory", "walltime", "queue", "account"):
            if text.startswith((f"{dest}=", f"{dest} is not set")):
                if getattr(args, dest) is not None:
                    text = f"--{dest} {text.partition('=')[2]}"
                break
        else:
            if text.startswith("option "):
                text = "--cluster-option " + text[len("option "):]
        raise CLIError(text) from None


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run (or resume) the sweep, draw its regime map, print a one-line summary.

    Exit status: 0 when every run finished (ok or a model failure: error,
    nonfinite, defect), 1 when runs did not finish (lost, or the sweep
    stopped: the reason is one line on stderr), 2 for bad input, 130 on Ctrl-C.
    """
    batch = _cluster_options(args)
    jobs = args.jobs or 1
    if batch is not None and args.print_job_script:
        try:
            with one_line_warnings():
                script = hpc.job_script(args.cluster, **batch)
        except hpc.ClusterError as exc:
            report(exc)
            return 1
        print(script.rstrip("\n"), flush=True)
        times = "once" if jobs == 1 else f"{jobs} times"
        print(f"{PROG}: --jobs {jobs} would submit this script {times}, each job running "
              f"{batch['processes']} single-threaded workers; nothing was submitted",
              file=sys.stderr)
        return 0
    # the size is checked from the axes, before every run is (--dry-run reports it instead,
    # and checks a sample of a large grid's runs: the sweep checks them all before it starts)
    spec = (load_spec(args.spec, check_runs=DRY_RUN_CHECKS) if args.dry_run
            else load_spec(args.spec, max_runs=args.max_runs))
    out, png = outputs(args, spec)
    check_output_path(out)
    axes = " x ".join(f"{'+'.join(a.name for a in g)} ({len(g[0].values)})" for g in spec.groups)
    if args.dry_run:
        per_job = batch["processes"] if batch is not None else 0
        return _dry_run(args, spec, out, axes, (jobs, per_job) if batch is not None else None)
    from ..orchestrator import driver

    resuming = os.path.exists(out) or os.path.exists(out + ".parts")
    if png and os.path.exists(png) and not (resuming or args.overwrite):
        raise ValueError(f"image {png!r} exists; pass --overwrite to replace it, or choose "
                         "another output with -o")
    ds, stopped = run_sweep(
        lambda: driver.sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                      overwrite=args.overwrite, progress=not args.quiet, max_runs=args.max_runs,
                      batch_size=args.batch_size, secure=not args.insecure) if batch is None
        else _batch_sweep(args, spec, out, batch, jobs))
    if stopped is not None:
        return stopped
    with ds:
        summary = driver.summarize(ds["status"].values, ds["message"].values)
        unfinished = int(ds["status"].isin(["lost", "pending"]).sum())
        drawn = ""
        if png and "streak_index" in ds:
            from ..plotting.sweep import plot_probability, plot_regime  # matplotlib: 0.5 s

            plot = spec.plot
            if plot.get("over"):
                write_figure(lambda: plot_probability(ds, plot["x"], plot["y"], plot["over"],
                                                      plot.get("facet"), plot.get("sel")),
                             png, 120.0)
                decided = _ensemble_summary(ds, plot)
                drawn = f"; {decided}; ensemble map {png}"
            else:
                write_figure(lambda: plot_regime(ds, plot["x"], plot["y"], plot.get("facet"),
                                                 plot.get("sel")), png, 120.0)
                drawn = f"; regime map {png}"
    print(f"{out}: {spec.n_runs} runs over {axes}: {summary}{drawn}")
    if unfinished:
        report(f"{unfinished} of {spec.n_runs} runs did not finish (their workers died); run the "
               "same command to run them again")
        return 1
    return 0


def _ensemble_summary(ds: Any, plot: dict[str, Any]) -> str:
    """"P points of the ensemble over AXES: n streaks, n partial, n none, n undecided; streak
    probability above 0 at a, 1/2 or more at b"."""
    from ..analysis import REGIMES, UNDECIDED, ensemble_regime
    from ..sweepfile import grid

    g = grid(ds[["regime", "status", "streak_count"]].load())
    e = ensemble_regime(g, tuple(plot["over"]))
    labels = e["regime"].values.ravel()
    prob = e["streak_probability"].values.ravel()
    parts = [f"{int((labels == r).sum())} {r}" for r in (*REGIMES[::-1], UNDECIDED)]
    return (f"{labels.size} points of the ensemble over {', '.join(plot['over'])}: "
            + ", ".join(parts) + f"; streak probability above 0 at {int((prob > 0).sum())}, "
            f"1/2 or more at {int((prob >= 0.5).sum())}")


def _batch_sweep(args: argparse.Namespace, spec: Any, out: str, batch: dict[str, Any],
                 jobs: int) -> Any:
    """The sweep on ``jobs`` batch jobs of ``args.cluster``; the jobs end with it.

    The jobs are submitted only when runs remain, after the output is opened
    and checked and the parent has compiled (or loaded) the kernels, so workers
    that share its numba cache load them instead of compiling, and a refused or
    finished sweep submits nothing. The sweep stops when as many workers died
    as the jobs hold, without a run finishing in between (all jobs ended, e.g.
    at their wall time); the same command then resumes it.
    """
    from ..orchestrator import driver

    n_workers = jobs * batch["processes"]

    @contextmanager
    def start() -> Iterator[Any]:
        with hpc.cluster_client(args.cluster, jobs, **batch) as client:
            if not args.quiet:
                print(f"{PROG}: {jobs} {args.cluster} jobs of {batch['processes']} "
                      f"workers submitted; runs start as they leave the queue",
                      file=sys.stderr, flush=True)
            yield client

    try:
        return driver.sweep(spec, out, start_cluster=start, overwrite=args.overwrite,
                     progress=not args.quiet, max_runs=args.max_runs,
                     queue_timeout=args.queue_timeout,
                     max_worker_losses=min(MAX_WORKER_LOSSES, n_workers),
                     batch_size=args.batch_size)
    except hpc.ClusterError as exc:
        raise SweepError(str(exc)) from None
