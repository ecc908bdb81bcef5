"""Sweep overhead on an external cluster: per-run CPU outside the kernels with 8 (and 2) workers.

An external ``dask scheduler`` and 8 ``dask worker`` processes (one thread each, no
nanny) are started on 127.0.0.1 and the same sweep of short runs (``core``, moving
interface, n_x = 200, n_theta = 800, 0.05 rev: most of a run is its initial relaxation)
runs on them through ``--scheduler`` with one run per task, with fixed batches of 12
runs and with the automatic batches (guided: large first, shrinking to
the end); then the same with 2 workers, one per core, where the kernels do not lose
time to sharing a core (the difference is that loss).

Overhead is measured in CPU seconds, so that 8 workers on a 2-core machine do not
inflate it: the CPU time of every process of the sweep (the parent, the scheduler, the
workers) during the sweep, minus the kernel time of the same runs, divided by the
number of runs. The kernel time is taken twice: measured one by one in this process
(``init_time + wall_time`` of ``drumsweep.run``, CPU-bound and single-threaded), and
as the runs' own ``cpu_time`` on the workers, which also holds what the kernels lose
to sharing a core. What remains is everything outside
the kernels: building the datasets, metrics, packing, dask's scheduling and transfer,
the parent's parts and the consolidation of the output. The workers are warmed by a first
small sweep (imports, numba cache loaded) before anything is measured.

Usage: python -m benchmarks.sweep_scale [--runs N] [--workers W [W ...]] [--repeats K]
       [--settings default lean] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
import psutil

from drumsweep import __version__
from drumsweep.orchestrator import load_spec, sweep
from drumsweep.orchestrator.cluster import LEAN_DASK, dask_variable
from drumsweep.orchestrator.worker import run_point

from ._report import publish


IDLE_SECONDS = 10.0
#: the fixed batch size of the comparison row
FIXED = 12


def spec(n_runs: int, revolutions: float = 0.05) -> dict:
    side = int(np.ceil(np.sqrt(n_runs)))
    return {"name": "scale", "scene": "core", "revolutions": revolutions,
            "record_every_rev": 0.00625,
            "params": {"model": "moving", "f_c": "track"},
            "axes": {"omega_rpm": {"start": 0.5, "stop": 3.0, "num": side},
                     "fill": {"start": 0.3, "stop": 0.7, "num": int(np.ceil(n_runs / side))}}}


def _tree_cpu(procs: list[psutil.Process]) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def lean_environment() -> dict[str, str]:
    """This environment with drumsweep's lean dask settings (``cluster.LEAN_DASK``) as
    ``DASK_*`` variables, as a job script of ``--cluster`` exports them."""
    env = dict(os.environ)
    for key, value in LEAN_DASK.items():
        env[dask_variable(key)] = str(value)
    return env


def on_cluster(sp, n_workers: int, repeats: int = 1,
               lean: bool = False) -> tuple[list[tuple], float]:
    """The sweep with one run per task and with batches on an external scheduler and
    ``n_workers`` worker processes (the batched sweep ``repeats`` times; with ``lean``,
    scheduler and workers run with drumsweep's lean dask settings and only batched
    sweeps run); rows of (label,
    batch size, ok, wall, CPU of all, of the parent, of the scheduler, kernels' CPU in the
    workers) and the idle cluster's CPU per second."""
    dask = [sys.executable, "-m"]
    env = lean_environment() if lean else None
    work = tempfile.mkdtemp(prefix="drumsweep-scale-")
    sched_file = os.path.join(work, "scheduler.json")
    procs = [subprocess.Popen([*dask[:2], "distributed.cli.dask_scheduler", "--host",
                               "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", sched_file], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    rows = []
    try:
        deadline = time.monotonic() + 60
        while not os.path.exists(sched_file) and time.monotonic() < deadline:
            time.sleep(0.1)
        for _ in range(n_workers):
            procs.append(subprocess.Popen(
                [*dask[:2], "distributed.cli.dask_worker", "--scheduler-file", sched_file,
                 "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(scheduler_file=sched_file) as c:
            c.wait_for_workers(n_workers, timeout=120)
        handles = [psutil.Process(p.pid) for p in procs] + [psutil.Process()]
        sweep(spec(4 * n_workers), os.path.join(work, "warm.nc"), scheduler=sched_file,
              progress=False, batch_size=1).close()  # imports and kernels loaded everywhere
        cpu0, t0 = _tree_cpu(handles[:-1]), time.perf_counter()
        time.sleep(IDLE_SECONDS)  # what the idle cluster costs (heartbeats, event loops)
        idle = (_tree_cpu(handles[:-1]) - cpu0) / (time.perf_counter() - t0)
        plan = ([] if lean else [("one run per task", 1), (f"batches of {FIXED}", FIXED)]) + [
            ("batches (automatic size)", None)] * repeats
        for k, (label, batch) in enumerate(plan):
            out = os.path.join(work, f"out-{k}.nc")
            cpu0 = [_tree_cpu([h]) for h in handles]
            t0 = time.perf_counter()
            with sweep(sp, out, scheduler=sched_file, progress=False, batch_size=batch) as ds:
                ok = int((ds["status"].values == "ok").sum())
                size = int(ds.attrs["session_batch_size"])
                tasks = int(ds.attrs["session_batches"])
                in_workers = float(ds["cpu_time"].sum())  # the kernels' CPU, where they ran
            wall = time.perf_counter() - t0
            used = [_tree_cpu([h]) - c for h, c in zip(handles, cpu0)]
            rows.append((label, size, ok, wall, sum(used), used[-1], used[0], in_workers, tasks))
            print(n_workers, rows[-1], flush=True)
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(work, ignore_errors=True)
    return rows, idle


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=961)
    ap.add_argument("--workers", type=int, nargs="+", default=[8, 2],
                    help="worker counts, one cluster each (default: 8 and 2)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="batched sweeps per cluster, reported as median and range (default 3)")
    ap.add_argument("--settings", nargs="+", choices=["default", "lean"],
                    default=["default", "lean"],
                    help="dask settings of the external processes: dask's defaults, "
                         "drumsweep's lean ones (cluster.LEAN_DASK), or both (default)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    sp = load_spec(spec(args.runs))
    n = sp.n_runs
    kw = sp.run_kwargs()
    run_point(sp.params(0), kw)  # compiled
    kernel = task = 0.0
    for i in range(n):
        values = run_point(sp.params(i), kw)
        kernel += float(values["init_time"]) + float(values["wall_time"])
        task += float(values["task_time"])
    results = [(w, setting, *on_cluster(sp, w, args.repeats, setting == "lean"))
               for w in args.workers for setting in args.settings]

    lines = [
        f"`benchmarks/sweep_scale.py`, drumsweep {__version__}, Python "
        f"{platform.python_version()}, {os.cpu_count()} cores, "
        f"{' and '.join(str(w) for w in args.workers)} external "
        f"`dask worker` processes (1 thread, no nanny) and a `dask scheduler` on 127.0.0.1. "
        f"{n} runs of `core`, moving interface, n_x = 200, n_theta = 800, 0.05 rev. Kernel "
        f"time of the same runs one by one in one process: {kernel:.1f} s "
        f"({kernel / n * 1e3:.1f} ms per run; {task / n * 1e3:.1f} ms with the worker's Python "
        "around it: dataset, checks, metrics).",
        "",
        "| workers | dask settings | tasks | runs per task | ok | wall | runs/s "
        "| CPU of all processes "
        "| idle cluster | outside the kernels, per run | kernels timed in the workers "
        "| parent | scheduler |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    names = {"default": "dask's defaults", "lean": "drumsweep's lean"}
    for w, setting, rows, idle in results:
        for label in dict.fromkeys(r[0] for r in rows):
            mine = [r for r in rows if r[0] == label]
            outside = [(cpu - idle * wall - kernel) / n * 1e3
                       for _, _, _, wall, cpu, _, _, _, _ in mine]
            left = [(cpu - idle * wall - in_w) / n * 1e3
                    for _, _, _, wall, cpu, _, _, in_w, _ in mine]
            k = sorted(range(len(mine)), key=lambda i: left[i])[len(mine) // 2]  # median run
            _, size, ok, wall, cpu, parent, sched, in_workers, tasks = mine[k]
            spread = (lambda v: f" ({min(v):.1f}-{max(v):.1f})" if len(v) > 1 else "")
            shown = (f"{tasks} ({size} runs at most)" if label.startswith("batches (")
                     else f"{tasks}: {label}")
            lines.append(f"| {w} | {names[setting]} | {shown} | {size} | {ok}/{n} | {wall:.1f} s | "
                         f"{n / wall:.0f} | "
                         f"{cpu:.1f} s | {idle * wall:.1f} s | "
                         f"**{outside[k]:.1f} ms**{spread(outside)} | "
                         f"{in_workers / n * 1e3:.1f} ms: **{left[k]:.1f} ms**{spread(left)} "
                         f"outside | {parent / n * 1e3:.1f} ms | {sched / n * 1e3:.1f} ms |")
    idles = ", ".join(f"{idle:.2f} cores with {w} workers ({names[st]})"
                      for w, st, _, idle in results)
    lines += ["", f"CPU seconds, not wall time: the workers share {os.cpu_count()} cores here. "
              f"*Idle cluster* = what the scheduler and the idle "
              f"workers burn per second (heartbeats, event loops; {idles}, measured "
              f"for {IDLE_SECONDS:.0f} s before the sweeps) times the sweep's wall time. "
              "*Outside the kernels* = (CPU of parent + scheduler + workers during the sweep - "
              "idle cluster - kernel time) / runs: the worker's dataset, checks and metrics "
              f"({(task - kernel) / n * 1e3:.1f} ms per run measured alone), packing, dask's "
              "tasks and transfers, the parent's parts and consolidation; it also holds whatever "
              "the kernels lose to sharing the cores with more processes than cores (cache "
              "refills after each switch), which the one-by-one kernel time does not have: "
              "the difference between the worker counts is that loss. *Kernels timed in the "
              "workers* = the runs' own `cpu_time` (their thread's CPU time over set-up and "
              "time loop, where they ran) per run, and what remains outside them: that loss "
              "is then the kernels' (they run slower on a shared core), and what is left is "
              "the engine's Python, dask and the parent. The batched sweep ran "
              f"{args.repeats} times on each cluster: its row is the run with the median of "
              "the last measure, with the range of both measures over the runs in brackets. "
              "*dask settings*: the scheduler and workers run with dask's defaults, or with "
              "the settings drumsweep gives its local cluster and the jobs of `--cluster` "
              "(no statistical profiler in the workers, event-loop watchdog and system "
              "monitor every 1 s and 5 s; `drumsweep.orchestrator.cluster.LEAN_DASK`), set as "
              "`DASK_*` variables in their environment."]
    publish("sweep_scale", "\n".join(lines), write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
