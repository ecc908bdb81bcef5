"""CI benchmark on 2 cores: one table at the end of every CI log.

Run from the repository root:  python -m benchmarks.ci [--workers 2]

Rows:
- single-run time at the default accuracy (``Params()``, ``core``, 5 rev, median of 3);
- error at that setting (the two errors of ``benchmarks.core``: steady pure layer vs the
  scipy ODE reference, Fig. 10 streak pass vs n_x = 1600);
- sweep throughput with ``--workers`` workers (8 runs of 5 rev through
  ``drumsweep.orchestrator.sweep``, or, if that is not importable, a plain
  ``dask.distributed.LocalCluster`` mapping ``drumsweep.run``; the path used is printed);
- parallel efficiency: the same 8 runs one after another in this process, divided by
  (workers x the parallel time), cluster start-up excluded;
- compile-from-cache time: a fresh ``python -c "import drumsweep; drumsweep.run(...)"``
  with the numba cache warm.

Writes the table as JSON to ``benchmarks/results/ci.json`` (not committed). It
reports; it never fails: a row that cannot be measured says why and the exit
status stays 0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import traceback

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results", "ci.json")
SWEEP_REV = 20.0  # long enough that per-worker start-up (loading the numba cache) is a minority
SWEEP_AXES = {"omega_rpm": [0.75, 1.0, 1.25, 1.5], "fill": [0.45, 0.55]}  # 8 runs
TINY = "drumsweep.run(drumsweep.Params(n_x=32, n_theta=128), 'core', 0.125, progress=False)"


def _points() -> list[dict]:
    return [{"omega_rpm": w, "fill": f} for w in SWEEP_AXES["omega_rpm"] for f in SWEEP_AXES["fill"]]


def single_run(repeats: int = 3) -> dict:
    """Wall time of ``run(Params(), "core", 5)`` including the initial relaxation."""
    from drumsweep import Params, run

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(Params(), "core", 5.0, snapshot_every_rev=1.0, progress=False)
        times.append(time.perf_counter() - t0)
    return {"seconds": statistics.median(times), "repeats": repeats}


def accuracy() -> dict:
    from drumsweep import Params

    from benchmarks.core import errors

    sys.path.insert(0, os.path.join(ROOT, "tests"))  # tests/reference.py (scipy)
    e_steady, e_trans = errors(Params())
    return {"steady_rel_l2": e_steady, "transient_rel_l2": e_trans}


def serial_runs() -> float:
    """The sweep's 8 runs one after another in this process [s]."""
    from drumsweep import Params, run

    t0 = time.perf_counter()
    for point in _points():
        run(Params(**point), "core", SWEEP_REV, snapshot_every_rev=None, progress=False)
    return time.perf_counter() - t0


def sweep_orchestrator(workers: int) -> dict:
    """Throughput through ``drumsweep.orchestrator.sweep`` (its own warm-up and cluster)."""
    from drumsweep.orchestrator import sweep

    spec = {"name": "ci", "scene": "core", "revolutions": SWEEP_REV, "axes": SWEEP_AXES}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ds = sweep(spec, os.path.join(tmp, "ci.nc"), workers=workers, progress=False)
        wall = time.perf_counter() - t0
        try:
            attrs = dict(ds.attrs)
            status = [str(s) for s in ds["status"].values] if "status" in ds else []
            task = float(ds["task_time"].sum()) if "task_time" in ds else float("nan")
        finally:
            ds.close()
    overhead = float(attrs.get("session_warmup_time", 0.0)) + float(
        attrs.get("session_cluster_time", 0.0))
    return {"path": "drumsweep.orchestrator.sweep", "wall": wall,
            "fan_out": wall - overhead, "startup": overhead,
            "workers": int(attrs.get("session_workers", workers)),
            "failed": sum(s != "ok" for s in status), "task_time_sum": task}


def _one(point: dict) -> float:
    from drumsweep import Params, run

    t0 = time.perf_counter()
    run(Params(**point), "core", SWEEP_REV, snapshot_every_rev=None, progress=False)
    return time.perf_counter() - t0


def sweep_local_cluster(workers: int) -> dict:
    """Throughput of a minimal LocalCluster mapping ``drumsweep.run`` (fallback path)."""
    from distributed import Client, LocalCluster

    from drumsweep import Params, run

    t0 = time.perf_counter()
    run(Params(n_x=32, n_theta=128), "core", 0.125, progress=False)  # warm the cache first
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        t1 = time.perf_counter()
        client.gather(client.map(_one, _points(), pure=False))
        fan_out = time.perf_counter() - t1
    return {"path": "dask.distributed.LocalCluster + drumsweep.run (fallback)",
            "wall": time.perf_counter() - t0, "fan_out": fan_out,
            "startup": t1 - t0, "workers": workers, "failed": 0}


def sweep_throughput(workers: int) -> dict:
    try:
        import drumsweep.orchestrator as orch

        if not callable(getattr(orch, "sweep", None)):
            raise ImportError("drumsweep.orchestrator has no sweep()")
    except Exception as exc:  # not ready: measure the fallback, say why
        out = sweep_local_cluster(workers)
        out["why_fallback"] = f"{type(exc).__name__}: {exc}"
        return out
    return sweep_orchestrator(workers)


def compile_from_cache() -> dict:
    """A fresh interpreter that imports drumsweep and its run code (``import drumsweep``
    alone loads neither numba nor xarray) and does one tiny run (cache warm)."""
    code = ("import time; t0 = time.perf_counter(); import drumsweep; drumsweep.run; "
            f"t1 = time.perf_counter(); {TINY}; t2 = time.perf_counter(); print(t1 - t0, t2 - t1)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # warm
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    total = time.perf_counter() - t0
    t_import, t_run = (float(v) for v in res.stdout.split()[-2:])
    return {"process": total, "import": t_import, "first_run": t_run}


def _measure(fn, *args) -> dict:
    try:
        return fn(*args)
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        return {"error": f"{type(exc).__name__}: {exc}"}


def table(res: dict) -> list[tuple[str, str, str]]:
    """(quantity, value, note) rows of the results."""
    rows = []
    s = res["single_run"]
    rows.append(("single run, default accuracy (core, 5 rev, n_x=200, cfl=0.9)",
                 f"{s['seconds']:.2f} s" if "seconds" in s else "n/a",
                 s.get("error", f"median of {s.get('repeats')}, incl. relaxation")))
    a = res["accuracy"]
    rows.append(("error at that setting: steady pure layer vs ODE",
                 f"{100 * a['steady_rel_l2']:.2f} %" if "steady_rel_l2" in a else "n/a",
                 a.get("error", "rel. L2 of delta, |x| <= 0.9 L")))
    rows.append(("error at that setting: Fig. 10 q(0) vs n_x=1600",
                 f"{100 * a['transient_rel_l2']:.2f} %" if "transient_rel_l2" in a else "n/a",
                 a.get("error", "rel. L2 of the q_mid series, 0.6 rev")))
    w = res["sweep"]
    if "fan_out" in w:
        n = len(_points())
        rows.append((f"sweep throughput, {w['workers']} workers ({n} runs of {SWEEP_REV:g} rev)",
                     f"{n / w['fan_out'] * 60:.1f} runs/min",
                     f"{w['path']}; {w['fan_out']:.1f} s + {w['startup']:.1f} s start-up"
                     + (f"; {w['failed']} failed" if w.get("failed") else "")
                     + (f"; fallback because {w['why_fallback']}" if "why_fallback" in w else "")))
        if "serial" in res and "seconds" in res["serial"]:
            eff = res["serial"]["seconds"] / (w["workers"] * w["fan_out"])
            incl = res["serial"]["seconds"] / (w["workers"] * w["wall"])
            tasks = (f"; worker task times sum to {w['task_time_sum']:.1f} s (first run on each "
                     "worker loads the numba cache)" if w.get("task_time_sum", 0) > 0 else "")
            rows.append(("parallel efficiency", f"{100 * eff:.0f} %",
                         f"serial {res['serial']['seconds']:.1f} s in-process; "
                         f"{100 * incl:.0f} % with start-up" + tasks))
        else:
            rows.append(("parallel efficiency", "n/a", res.get("serial", {}).get("error", "")))
    else:
        rows.append(("sweep throughput", "n/a", w.get("error", "")))
        rows.append(("parallel efficiency", "n/a", "no sweep measurement"))
    c = res["compile"]
    rows.append(("compile from cache (fresh process, tiny run)",
                 f"{c['process']:.2f} s" if "process" in c else "n/a",
                 c.get("error", f"importing drumsweep.run {c.get('import', 0):.2f} s, first run "
                                f"{c.get('first_run', 0):.2f} s")))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=RESULTS, help="JSON file (default: %(default)s)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    try:
        from drumsweep import Params, run

        run(Params(n_x=32, n_theta=128), "core", 0.125, progress=False)  # compile or load
        run(Params(n_x=32, n_theta=128), "pure", 0.125, progress=False)
    except Exception as exc:
        print(f"benchmarks.ci: drumsweep does not run: {exc}", file=sys.stderr)
        return 0
    res = {
        "single_run": _measure(single_run),
        "accuracy": _measure(accuracy),
        "serial": _measure(lambda: {"seconds": serial_runs()}),
        "sweep": _measure(sweep_throughput, args.workers),
        "compile": _measure(compile_from_cache),
    }
    res["machine"] = {"processor": platform.processor() or platform.machine(),
                      "python": platform.python_version(), "cpus": os.cpu_count()}
    res["total_seconds"] = time.perf_counter() - t_start
    rows = table(res)
    res["table"] = [dict(zip(("quantity", "value", "note"), r)) for r in rows]
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    print(f"\nbenchmarks.ci ({res['machine']['cpus']} CPUs, Python {res['machine']['python']}, "
          f"{res['total_seconds']:.0f} s)")
    print(f"{'quantity':<{width}}  {'value':>{vwidth}}  note")
    for q, v, note in rows:
        print(f"{q:<{width}}  {v:>{vwidth}}  {note}")
    try:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2)
        print(f"written {os.path.relpath(args.out, ROOT)}")
    except OSError as exc:
        print(f"could not write {args.out}: {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
