"""Sweep throughput: runs per second on 1 and 2 workers, parallel efficiency, time outside kernels.

A fixed 32-run sweep at the paper's resolution (n_x = 200, n_theta = 800,
5 rev from a segregated core, moving interface) runs on dask clusters of
  - 1 worker process, 1 thread;
  - 2 worker processes, 1 thread each (the default of ``drumsweep sweep``);
  - 1 in-process worker with 2 threads (the kernels release the GIL).
On each cluster the sweep runs twice into new files: "cold" (fresh workers:
they import drumsweep and load the compiled kernels from the numba cache) and
"warm" (the same workers again). Kernel time of a run is its ``init_time``
(initial state, mostly the relaxation kernel) plus ``wall_time`` (the time
loop); everything else (worker start-up, Python around the kernels, metrics,
transfer, the parent's parts and file) is "outside the kernels".

With ``--regime-map`` it also runs ``sweeps/regime_map.toml`` (5 rev per run)
on 2 workers and reports its time, file size and the ``--dry-run`` estimate.

Usage: python -m benchmarks.sweep_throughput [--regime-map] [--out FILE]
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import tempfile
import time

from drumsweep import __version__
from drumsweep.orchestrator import estimate, load_spec, sweep
from drumsweep.orchestrator.cluster import lean_dask_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = {
    "name": "throughput32",
    "scene": "core",
    "revolutions": 5.0,
    "record_every_rev": 0.01,
    "params": {"model": "moving"},
    "axes": {
        "omega_rpm": [0.75, 1.5, 2.25, 3.0],
        "fill": [0.3, 0.5, 0.6, 0.7],
        "size_ratio": [1 / 3, 2 / 3],
    },
}
#: the same grid of 0.5-rev runs, twice as many: the parallel efficiency of short runs
SHORT_SPEC = {**SPEC, "name": "throughput64_short", "revolutions": 0.5,
              "axes": {**SPEC["axes"], "delta_m": [0.01, 0.015]}}
#: the same 5-rev runs, enough of them that the sweep runs batches of several runs per task
BATCHED_SPEC = {**SPEC, "name": "throughput_batched",
                "axes": {**SPEC["axes"], "delta_m": [0.005, 0.0075, 0.01, 0.0125, 0.015]}}
QUIET = 0.15  # a repeat counts when other processes kept less than this many cores busy
CONFIGS = [
    # label, LocalCluster options, workers x threads
    ("1 process", dict(n_workers=1, threads_per_worker=1, processes=True), 1),
    ("2 processes", dict(n_workers=2, threads_per_worker=1, processes=True), 2),
    ("2 threads", dict(n_workers=1, threads_per_worker=2, processes=False), 2),
]


def _cpu_snapshot() -> tuple[float, float]:
    """(CPU seconds of the whole machine, of this process and its children) so far."""
    import psutil

    with open("/proc/stat") as fh:
        fields = [int(x) for x in fh.readline().split()[1:]]
    busy = (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")  # less idle, iowait
    me = psutil.Process()
    ours = 0.0
    for p in [me, *me.children(recursive=True)]:
        try:
            t = p.cpu_times()
        except psutil.NoSuchProcess:
            continue
        ours += t.user + t.system
    return busy, ours


def _foreign_load(before: tuple[float, float], after: tuple[float, float], wall: float) -> float:
    """Cores kept busy by other processes of the machine between two snapshots."""
    return max((after[0] - before[0]) - (after[1] - before[1]), 0.0) / wall


def _measure(client, spec, folder, tag, slots):
    out = os.path.join(folder, f"{tag}.nc")
    cpu0 = _cpu_snapshot()
    t0 = time.perf_counter()
    ds = sweep(spec, out, client=client, progress=False)
    wall = time.perf_counter() - t0
    foreign = _foreign_load(cpu0, _cpu_snapshot(), wall)
    with ds:
        kernel = float((ds["wall_time"] + ds["init_time"]).sum())
        task = float(ds["task_time"].sum())
        ok = int((ds["status"] == "ok").sum())
        a = ds.attrs
        fan_out = wall - a["session_warmup_time"]
        row = {
            "wall": wall, "fan_out": fan_out, "warmup": a["session_warmup_time"],
            "commit": a["session_commit_time"], "kernel": kernel, "task": task, "ok": ok,
            "runs_per_s": ds.sizes["run"] / fan_out,
            "outside": 1.0 - kernel / (slots * fan_out),
            "size": os.path.getsize(out),
            # other users of this shared machine, in cores busy on average
            "foreign": foreign,
        }
    return row


def _one(label, options, slots, spec, rep, lean=True):
    from contextlib import nullcontext

    from distributed import Client, LocalCluster

    # the dask settings of drumsweep's own local cluster (cluster.connect), or dask's defaults
    with tempfile.TemporaryDirectory() as folder, (lean_dask_config() if lean else nullcontext()):
        t0 = time.perf_counter()
        cluster = LocalCluster(dashboard_address=None, silence_logs=logging.ERROR, **options)
        client = Client(cluster)
        start = time.perf_counter() - t0
        try:
            cold = _measure(client, spec, folder, "cold", slots)
            warm = _measure(client, spec, folder, "warm", slots)
        finally:
            client.close()
            cluster.close()
    print(f"{label:12s} rep {rep}: cluster {start:5.2f} s, cold {cold['fan_out']:6.2f} s, "
          f"warm {warm['fan_out']:6.2f} s ({warm['runs_per_s']:.2f} runs/s), "
          f"outside kernels warm {100 * warm['outside']:.1f} %, "
          f"foreign load {max(cold['foreign'], warm['foreign']):.2f} cores", flush=True)
    return {"label": label, "slots": slots, "rep": rep, "start": start, "cold": cold, "warm": warm}


def _quiet(row) -> bool:
    return max(row["cold"]["foreign"], row["warm"]["foreign"]) < QUIET


def throughput(repeats: int, tries: int, spec: dict = SPEC,
               configs: list = CONFIGS) -> list[dict]:
    """Rounds over the clusters until each has ``repeats`` quiet repeats (at most ``tries``).

    Interleaving the clusters puts their quiet repeats close together in time.
    """
    spec = load_spec(spec)
    rows: list[dict] = []
    for rep in range(tries):
        for label, options, slots in configs:
            if sum(_quiet(r) for r in rows if r["label"] == label) < repeats:
                rows.append(_one(label, options, slots, spec, rep))
        if all(sum(_quiet(r) for r in rows if r["label"] == c[0]) >= repeats for c in configs):
            break
    return rows


_CEILING_CHILD = """
import sys, time, warnings
warnings.simplefilter("ignore")
from drumsweep.orchestrator import load_spec
from drumsweep.orchestrator.worker import run_point
import benchmarks.sweep_throughput as b
spec = load_spec(b.SPEC)
first, last = int(sys.argv[1]), int(sys.argv[2])
kw = spec.run_kwargs()
run_point(spec.params(first), kw)  # imports, kernels loaded
print("ready", flush=True)
sys.stdin.readline()  # start together
t0 = time.perf_counter()
for i in range(first, last):
    run_point(spec.params(i), kw)
print(time.perf_counter() - t0, flush=True)
"""


def ceiling(repeats: int) -> dict:
    """The hardware's own parallel efficiency on 2 cores: the 32 runs of the sweep in one
    process, and split 16 + 16 over two processes started together (no dask, no store).

    Each process runs its runs one after another (``run_point``: the run, its record and
    metrics, as a worker does); the efficiency is the one-process time over twice the
    slower of the two processes. No sweep engine can exceed it on this machine.
    """
    import subprocess
    import sys

    def timed(ranges: list[tuple[int, int]]) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", _CEILING_CHILD, str(a), str(b)],
                                  cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  text=True) for a, b in ranges]
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        times = [float(p.stdout.readline()) for p in procs]
        for p in procs:
            p.wait()
        return max(times)

    import resource

    def cpu() -> tuple[float, float]:  # the machine's, and of this process's ended children
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return _cpu_snapshot()[0], ru.ru_utime + ru.ru_stime

    ones, twos, foreign = [], [], []
    for _ in range(repeats):
        cpu0, t0 = cpu(), time.perf_counter()
        ones.append(timed([(0, 32)]))
        twos.append(timed([(0, 16), (16, 32)]))
        foreign.append(_foreign_load(cpu0, cpu(), time.perf_counter() - t0))
    k = min(range(repeats), key=lambda i: foreign[i])  # the least disturbed pair
    return {"one": ones[k], "two": twos[k], "efficiency": ones[k] / (2 * twos[k]),
            "all": [o / (2 * t) for o, t in zip(ones, twos)], "foreign": foreign[k]}


def dask_settings(repeats: int, spec: dict = BATCHED_SPEC) -> dict:
    """The batched 5-rev sweep on 2 worker processes with dask's default settings and with
    drumsweep's (``cluster.LEAN_DASK``), alternating; warm runs/s of each repeat."""
    spec = load_spec(spec)
    label, options, slots = CONFIGS[1]
    out: dict = {"default": [], "lean": []}
    for rep in range(repeats):
        for name in ("default", "lean"):
            row = _one(f"{label}, {name}", options, slots, spec, rep, lean=name == "lean")
            out[name].append(row["warm"]["runs_per_s"])
    return out


def regime_map(folder: str) -> dict:
    spec = load_spec(os.path.join(ROOT, "sweeps", "regime_map.toml"))
    est = estimate(spec, workers=2)
    from distributed import Client, LocalCluster

    out = os.path.join(folder, "regime_map.nc")
    cpu0 = _cpu_snapshot()
    t0 = time.perf_counter()
    # the cluster of `drumsweep sweep --workers 2`, made here so that its workers are still
    # alive (and counted as ours) when the CPU use is read
    with lean_dask_config(), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.ERROR) as cluster, Client(cluster) as client, \
            sweep(spec, out, client=client, progress=False) as ds:
        wall = time.perf_counter() - t0
        foreign = _foreign_load(cpu0, _cpu_snapshot(), wall)
        kernel = float((ds["wall_time"] + ds["init_time"]).sum())
        ok = int((ds["status"] == "ok").sum())
        bad = ds["status"] != "ok"
        failures = [f"run {int(r)} ({s}): {m}" for r, s, m in
                    zip(ds["run"].values[bad], ds["status"].values[bad], ds["message"].values[bad])]
        store = float(ds.attrs["session_commit_time"])
        t_load = time.perf_counter()
        ds.load()
        t_load = time.perf_counter() - t_load
    p0 = spec.params(0)
    return {"n_runs": spec.n_runs, "wall": wall, "ok": ok, "size": os.path.getsize(out),
            "grid": f"{p0.scheme}, n_x = {p0.n_x}, n_theta = {p0.n_theta}",
            "kernel": kernel, "estimate_s": est["seconds"], "estimate_bytes": est["bytes"],
            "load": t_load, "foreign": foreign, "failures": failures, "store": store}


def _best(rows, label):
    """The quiet repeat with the shortest warm sweep (else the least disturbed one)."""
    mine = [r for r in rows if r["label"] == label]
    quiet = [r for r in mine if _quiet(r)]
    if quiet:
        return min(quiet, key=lambda r: r["warm"]["fan_out"])
    return min(mine, key=lambda r: r["warm"]["foreign"])


def _two_workers(rows: list[dict], what: str) -> str:
    """One line: a sweep's warm throughput on 1 and 2 worker processes, and its efficiency."""
    w1, w2 = _best(rows, "1 process")["warm"], _best(rows, "2 processes")["warm"]
    return (f"- {what[0].upper()}{what[1:]} ({w1['ok']} runs, "
            f"{w1['kernel'] / w1['ok'] * 1e3:.0f} ms of kernel each): "
            f"{w1['runs_per_s']:.2f} runs/s on 1 worker, {w2['runs_per_s']:.2f} on 2, parallel "
            f"efficiency **{w2['runs_per_s'] / w1['runs_per_s'] / 2:.2f}** (warm); outside the "
            f"kernels {100 * w2['outside']:.1f} % on 2 workers.")


def report(rows: list[dict], rmap: dict | None, short: list[dict] | None = None,
           batched: list[dict] | None = None, hw: dict | None = None,
           settings: dict | None = None) -> str:
    labels = [c[0] for c in CONFIGS]
    lines = [
        "## Sweep throughput",
        "",
        f"`benchmarks/sweep_throughput.py`, drumsweep {__version__}, Python "
        f"{platform.python_version()}, {os.cpu_count()} cores ({platform.machine()}). "
        "A fixed 32-run sweep at the paper's resolution (n_x = 200, n_theta = 800, 5 rev from a "
        "segregated core, moving interface); the best repeat of those in which other processes "
        f"of this shared machine kept fewer than {QUIET} cores busy (column *foreign*). *Cold*: fresh workers (import, numba cache load); *warm*: the "
        "same workers again. Times exclude the cluster start-up (column *start*); *outside "
        "kernels* = 1 - sum(init_time + wall_time) / (slots x sweep time).",
        "",
        "| cluster | start [s] | cold [s] | warm [s] | runs/s (warm) | outside kernels, cold "
        "| outside kernels, warm | parent commits [s] | foreign |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    best = {label: _best(rows, label) for label in labels}
    for label, b in best.items():
        lines.append(
            f"| {label} | {b['start']:.2f} | {b['cold']['fan_out']:.2f} "
            f"| {b['warm']['fan_out']:.2f} | {b['warm']['runs_per_s']:.2f} "
            f"| {100 * b['cold']['outside']:.1f} % | {100 * b['warm']['outside']:.1f} % "
            f"| {b['warm']['commit']:.2f} | {b['warm']['foreign']:.2f} |")
    r1 = best["1 process"]["warm"]["runs_per_s"]
    r2 = best["2 processes"]["warm"]["runs_per_s"]
    rt = best["2 threads"]["warm"]["runs_per_s"]
    c1 = best["1 process"]["cold"]["runs_per_s"]
    c2 = best["2 processes"]["cold"]["runs_per_s"]
    ratio = rt / r2
    if abs(ratio - 1.0) < 0.1:
        verdict = (f"within {100 * abs(ratio - 1.0):.0f} % of each other (threads "
                   f"{'faster' if ratio > 1 else 'slower'}); `drumsweep sweep` keeps one "
                   "single-threaded worker process per core: a run that crashes or leaks then "
                   "takes down only its own worker, whose runs dask retries")
    elif ratio > 1.0:
        verdict = (f"**threads** are {100 * (ratio - 1):.0f} % faster (no transfer of results "
                   "between processes); a threaded cluster is worth considering")
    else:
        verdict = (f"**processes** are {100 * (1 / ratio - 1):.0f} % faster (the Python around "
                   "the kernels holds the GIL), so `drumsweep sweep` starts one single-threaded "
                   "worker process per core")
    quiet = {label: _quiet(b) for label, b in best.items()}
    lines += [
        "",
        f"- Parallel efficiency on 2 workers, 5-rev runs (warm): {r2 / r1 / 2:.2f} "
        f"(cold, including worker start-up: {c2 / c1 / 2:.2f}); target >= 0.95."
        + ("" if all(quiet.values()) else
           " Not all rows are quiet repeats (column *foreign*): compare with care."),
        f"- Processes vs threads on 2 cores (warm): {r2:.2f} vs {rt:.2f} runs/s: {verdict}.",
    ]
    if short:
        lines.append(_two_workers(short, "0.5-rev runs of the same grid with a second delta_m"))
    if batched:
        lines.append(_two_workers(batched, "a larger sweep of the same 5-rev runs (the grid with "
                                           "five delta_m), which runs batches of several runs "
                                           "per task"))
    if settings:
        import statistics

        d, le = statistics.median(settings["default"]), statistics.median(settings["lean"])
        lines.append(
            f"- dask's settings, the batched sweep on 2 worker processes, alternating "
            f"({len(settings['lean'])} repeats each, warm): {d:.2f} runs/s with dask's defaults, "
            f"{le:.2f} with drumsweep's local-cluster settings (no worker profiler, slower "
            f"event-loop watchdog and system monitor; `cluster.LEAN_DASK`): **{le / d:.3f}x** "
            f"(medians; repeats {', '.join(f'{x:.2f}' for x in settings['default'])} and "
            f"{', '.join(f'{x:.2f}' for x in settings['lean'])}).")
    if hw:
        lines.append(
            f"- The machine's own ceiling: the 32 runs in one process took {hw['one']:.2f} s, "
            f"split 16 + 16 over two processes started together {hw['two']:.2f} s (no dask, no "
            f"file): parallel efficiency **{hw['efficiency']:.2f}** "
            f"(repeats: {', '.join(f'{e:.2f}' for e in hw['all'])}; other processes "
            f"{hw['foreign']:.2f} cores). Two kernels on the two cores slow each other down "
            "(shared cache and memory bandwidth, clock), so no sweep engine gets above this "
            "here; the sweep's efficiencies above are to be read against it.")
    if rmap:
        lines += [
            "",
            "### The regime map",
            "",
            f"`sweeps/regime_map.toml` ({rmap['n_runs']} runs of the moving-interface model, "
            f"5 rev each, {rmap['grid']}) on 2 worker processes: "
            f"**{rmap['wall'] / 60:.1f} min** (target: {2.6 * rmap['n_runs'] / 972:.1f} min, "
            "2.6 min per 972 runs), "
            f"{rmap['ok']} ok, file **{rmap['size'] / 1e6:.1f} MB** (target < 200 MB); "
            f"`--dry-run` estimated {rmap['estimate_s'] / 60:.1f} min without start-up and "
            f"{rmap['estimate_bytes'] / 1e6:.1f} MB. Kernel time {rmap['kernel']:.0f} s in all, "
            f"{100 * (1 - rmap['kernel'] / (2 * rmap['wall'])):.1f} % of the 2 x wall time "
            f"outside the kernels; other processes kept {rmap['foreign']:.2f} cores busy "
            f"meanwhile. The parent's parts and the output's consolidation took "
            f"{rmap['store']:.1f} s, {100 * rmap['store'] / rmap['wall']:.1f} % of the wall time. "
            f"Loading the whole file into memory takes {rmap['load']:.1f} s.",
        ]
        lines += [f"- not ok: {text}" for text in rmap["failures"]]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="quiet repeats per cluster")
    ap.add_argument("--tries", type=int, default=8, help="at most this many repeats per cluster")
    ap.add_argument("--regime-map", action="store_true",
                    help="also run the 972-run regime map (several minutes)")
    ap.add_argument("--no-batched", action="store_true",
                    help="skip the larger, batched sweep of 5-rev runs (160 runs)")
    ap.add_argument("--out", default=None,
                    help="write the table to this file instead of docs/benchmarks.md")
    args = ap.parse_args()
    hw = ceiling(max(2, args.repeats))
    print(f"hardware ceiling: {hw['efficiency']:.2f} ({hw['all']})", flush=True)
    rows = throughput(args.repeats, args.tries)
    short = throughput(args.repeats, args.tries, SHORT_SPEC, CONFIGS[:2])
    batched = (None if args.no_batched else
               throughput(args.repeats, args.tries, BATCHED_SPEC, CONFIGS[:2]))
    settings = None if args.no_batched else dask_settings(max(2, args.repeats))
    rmap = None
    if args.regime_map:
        with tempfile.TemporaryDirectory() as folder:
            rmap = regime_map(folder)
    text = report(rows, rmap, short, batched, hw, settings)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
        print(f"wrote {args.out}")
    else:  # its own section of docs/benchmarks.md
        from benchmarks._report import write_section

        write_section("sweep_throughput", text.split("\n", 2)[2])
        print("wrote the sweep_throughput section of docs/benchmarks.md")


if __name__ == "__main__":
    main()
