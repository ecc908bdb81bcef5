"""Costs and limits: the bed update against n_theta, and compile/start-up costs.

Run from the repository root:  python -m benchmarks.costs [--quick] [--no-write]

1. Bed update cost against n_theta (``core`` scene, static interface, n_x = 200,
   n_r = 100), all after compilation, medians of repeats in this one process:
   - the bed work alone per bed interval: ``plan_exchange`` + ``apply_exchange``
     of ``drumsweep.kernels.bed`` called from a compiled loop the way the time
     loop ``drumsweep.kernels.driver.integrate`` calls them;
   - the whole compiled time loop (``State.integrate``) per bed interval, per
     layer step and per revolution;
   - one bed snapshot (``bed_image``) per call, O(n_r n_theta) by design.
2. Compile and start-up costs, each in fresh interpreters with a fresh temporary
   ``NUMBA_CACHE_DIR`` (numba then reads and writes its cache there instead of
   next to the sources): ``import drumsweep`` alone; a cold process (compile
   everything and do a tiny run of each kind); the same process with the cache
   warm; the first vs the second tiny run within one process; and a fresh
   one-process dask ``LocalCluster`` (start, first task, second task).
Prints the tables and writes them into docs/benchmarks.md (section ``costs``).
"""

from __future__ import annotations

import argparse
import copy
import glob
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np
from numba import njit

from benchmarks._report import cpu_model, median_time, publish
from drumsweep import Params, make_scene
from drumsweep.kernels.bed import apply_exchange, bed_image, plan_exchange
from drumsweep.kernels.layout import DIAG_STEPS, RI_T_DEP, RI_T_DEP_N, RI_T_FEED, RI_T_FEED_N
from drumsweep.state import initial_state

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KERNEL_CACHE = os.path.join(ROOT, "drumsweep", "kernels", "__pycache__")
N_X, N_R = 200, 100
N_THETAS = (400, 800, 1600, 3200, 6400)
N_THETAS_QUICK = (400, 800, 3200)
BED_UPDATES = 40000  # bed updates per repeat of the bed-only loop (any n_theta)
LOOP_REV = 2.0  # revolutions per repeat of the whole time loop
IMAGE_CELLS = 4_000_000  # ring cells imaged per repeat of the snapshot loop

TINY = "drumsweep.run(drumsweep.Params(n_x=32, n_theta=128), 'core', 0.125, progress=False)"
TINY_MOVING = ("drumsweep.run(drumsweep.Params(n_x=32, n_theta=128, model='moving'), 'core', "
               "0.125, progress=False)")
TINY_MUSCL = ("drumsweep.run(drumsweep.Params(n_x=32, n_theta=128, scheme='muscl'), 'core', "
              "0.125, progress=False)")


# ------------------------------------------------------------------ 1. the bed
@njit
def _bed_loop(n, bed, s0, RI, RF, CPL, cw, W, coef, diag):
    """``n`` bed intervals of the static interface, bed work only (as in ``integrate``)."""
    t_dep, t_feed = RI[RI_T_DEP], RI[RI_T_FEED]
    t_dep_n, t_feed_n = RI[RI_T_DEP_N], RI[RI_T_FEED_N]
    s = s0
    for _ in range(n):
        for j in range(t_dep.shape[0]):
            t_dep_n[j] = t_dep[j]
            t_feed_n[j] = t_feed[j]
        plan_exchange(bed, s, RI, RF, CPL, cw, W, coef)
        apply_exchange(bed, s, RI, RF, CPL, cw, W, coef, diag)
        s += 1
    return s


@njit
def _image_loop(n, bed, s, RI, out_ring, img):
    for _ in range(n):
        bed_image(bed, s, RI, out_ring, img)
    return img[0, 0]


def _bed_args(st, n: int) -> tuple:
    """The bed arguments exactly as ``State.integrate`` passes them to ``driver.integrate``."""
    return (n, st.bed, st.s, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef, st.diag)


def bed_costs(n_theta: int, repeats: int, bed_updates: int) -> dict:
    p = Params(n_x=N_X, n_r=N_R, n_theta=n_theta)
    base, _ = initial_state(p, make_scene("core"))
    g = base.geom
    # (a) bed work alone: a fresh copy of the state per repeat
    times = []
    for _ in range(repeats):
        st = copy.deepcopy(base)
        args = _bed_args(st, bed_updates)
        t0 = time.perf_counter()
        _bed_loop(*args)
        times.append(time.perf_counter() - t0)
    t_bed = statistics.median(times) / bed_updates
    # (b) the whole compiled time loop
    n_int = round(LOOP_REV * n_theta)
    times, steps = [], 0
    for _ in range(repeats):
        st = copy.deepcopy(base)
        s0 = st.diag[DIAG_STEPS]
        t0 = time.perf_counter()
        st.integrate(n_int)
        times.append(time.perf_counter() - t0)
        steps = int(st.diag[DIAG_STEPS] - s0)
    t_loop = statistics.median(times)
    # (c) one snapshot of the bed
    img = np.empty((len(g.out_ring), n_theta))
    n_img = max(5, IMAGE_CELLS // (len(g.out_ring) * n_theta))
    t_img = median_time(lambda: _image_loop(n_img, base.bed, base.s, base.RI, base.out_ring, img),
                        repeats) / n_img
    return {"n_theta": n_theta, "n_rings": int(g.n_rings), "n_w": len(g.w),
            "bed_update": t_bed, "loop_interval": t_loop / n_int, "steps": steps,
            "intervals": n_int, "loop_step": t_loop / steps, "loop_rev": t_loop / LOOP_REV,
            "image": t_img, "image_rows": len(g.out_ring)}


def bed_table(rows: list[dict]) -> list[str]:
    ref = next((r for r in rows if r["n_theta"] == 800), rows[0])
    out = [("| n_theta | bed work per update [us] | ratio | time loop per interval [us] | "
            "layer steps per interval | time loop per layer step [us] | bed share of loop | "
            "time loop per rev [ms] | ratio | bed_image per call [us] | ratio |"),
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['n_theta']} | {1e6 * r['bed_update']:.2f} | "
            f"{r['bed_update'] / ref['bed_update']:.2f} | {1e6 * r['loop_interval']:.2f} | "
            f"{r['steps'] / r['intervals']:.2f} | {1e6 * r['loop_step']:.2f} | "
            f"{100 * r['bed_update'] / r['loop_interval']:.0f} % | {1e3 * r['loop_rev']:.1f} | "
            f"{r['loop_rev'] / ref['loop_rev']:.2f} | {1e6 * r['image']:.0f} | "
            f"{r['image'] / ref['image']:.2f} |")
    return out


# ------------------------------------------------------- 2. compile and start-up
def _env(cache_dir: str) -> dict:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = cache_dir
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _python(code: str, cache_dir: str) -> tuple[float, dict]:
    """Run ``code`` in a fresh interpreter; (its wall time seen from here, its JSON)."""
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], env=_env(cache_dir), cwd=ROOT,
                         capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"subprocess failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return wall, json.loads(res.stdout.strip().splitlines()[-1])


IMPORT_CODE = """
import json, time
t0 = time.perf_counter()
import drumsweep
print(json.dumps({"import": time.perf_counter() - t0}))
"""

RUNS_CODE = f"""
import json, os, time
t0 = time.perf_counter()
import drumsweep
import numba
out = {{"import": time.perf_counter() - t0, "cache_dir": numba.config.CACHE_DIR}}
for key, stmt in (("core", {TINY!r}), ("moving", {TINY_MOVING!r}), ("muscl", {TINY_MUSCL!r}),
                  ("core_again", {TINY!r})):
    t = time.perf_counter()
    exec(stmt)
    out[key] = time.perf_counter() - t
print(json.dumps(out))
"""

DASK_CODE = f"""
import json, logging, os, sys, time
from distributed import Client, LocalCluster

def task():
    t0 = time.perf_counter()
    fresh = "drumsweep" not in sys.modules
    import drumsweep
    import numba
    t1 = time.perf_counter()
    {TINY}
    return {{"fresh": fresh, "import": t1 - t0, "run": time.perf_counter() - t1,
             "cache_dir": numba.config.CACHE_DIR, "pid": os.getpid()}}

def noop():
    return os.getpid()

if __name__ == "__main__":
    cache = os.environ["NUMBA_CACHE_DIR"]
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.CRITICAL,
                           env={{"NUMBA_CACHE_DIR": cache}})
    client = Client(cluster)
    out = {{"start": time.perf_counter() - t0}}
    for key, fn in (("first", task), ("second", task), ("noop", noop)):
        t = time.perf_counter()
        out[key + "_task"] = client.submit(fn, pure=False).result()
        out[key] = time.perf_counter() - t
    t = time.perf_counter()
    client.close()
    cluster.close()
    out["close"] = time.perf_counter() - t
    print(json.dumps(out))
"""


def _cache_files(path: str) -> list[str]:
    return glob.glob(os.path.join(path, "**", "*.nb[ic]"), recursive=True)


def _in_tree_written_since(t: float) -> int:
    """Kernel cache files next to the sources written since wall-clock time ``t``."""
    n = 0
    for f in _cache_files(KERNEL_CACHE):
        try:
            n += os.path.getmtime(f) >= t
        except OSError:
            pass
    return n


def compile_costs(repeats: int) -> dict:
    res: dict = {"repeats": repeats}
    tmp = tempfile.mkdtemp(prefix="drumsweep-costs-numba-")
    try:
        cache = os.path.join(tmp, "cache")
        os.makedirs(cache)
        # cold: one process, empty cache directory
        t_wall = time.time()
        wall, inner = _python(RUNS_CODE, cache)
        res["cold"] = {"wall": wall, **inner, "files": len(_cache_files(cache)),
                       "in_tree_written": _in_tree_written_since(t_wall - 1.0)}
        # warm: the same code, same cache directory
        warm = [_python(RUNS_CODE, cache) for _ in range(repeats)]
        res["warm"] = {"wall": statistics.median(w for w, _ in warm),
                       "cache_dir": warm[0][1]["cache_dir"],
                       **{k: statistics.median(d[k] for _, d in warm)
                          for k in ("import", "core", "moving", "muscl", "core_again")}}
        imp = [_python(IMPORT_CODE, cache) for _ in range(repeats)]
        res["import"] = {"wall": statistics.median(w for w, _ in imp),
                         "import": statistics.median(d["import"] for _, d in imp)}
        dask = [_python(DASK_CODE, cache)[1] for _ in range(repeats)]
        res["dask"] = {k: statistics.median(d[k] for d in dask)
                       for k in ("start", "first", "second", "noop", "close")}
        res["dask"]["first_import"] = statistics.median(d["first_task"]["import"] for d in dask)
        res["dask"]["first_run"] = statistics.median(d["first_task"]["run"] for d in dask)
        res["dask"]["second_run"] = statistics.median(d["second_task"]["run"] for d in dask)
        res["dask"]["fresh"] = all(d["first_task"]["fresh"] for d in dask)
        res["dask"]["cache_ok"] = all(d["first_task"]["cache_dir"] == cache for d in dask)
        res["dask"]["same_worker"] = all(
            d["first_task"]["pid"] == d["second_task"]["pid"] == d["noop_task"] for d in dask)
        res["cache"] = cache
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return res


def compile_table(c: dict) -> list[str]:
    n = c["repeats"]
    cold, warm, imp, dk = c["cold"], c["warm"], c["import"], c["dask"]
    cold_runs = cold["core"] + cold["moving"] + cold["muscl"]
    warm_runs = warm["core"] + warm["moving"] + warm["muscl"]
    rows = [
        ("`python -c \"import drumsweep\"`", f"{imp['wall']:.2f} s",
         (f"median of {n}; the import itself {imp['import']:.2f} s, the rest is interpreter "
          "start-up")),
        ("cold process: import + three tiny runs (empty cache)", f"{cold['wall']:.1f} s",
         (f"1 repeat; import {cold['import']:.2f} s, first core run {cold['core']:.1f} s "
          f"(compiles the kernels), then moving {cold['moving']:.2f} s, muscl "
          f"{cold['muscl']:.2f} s (one compiled time loop serves all three: model and scheme "
          "are run-time arguments of `integrate`)")),
        ("warm process: the same, cache filled by the cold process", f"{warm['wall']:.2f} s",
         (f"median of {n}; import {warm['import']:.2f} s, core {warm['core']:.2f} s, moving "
          f"{warm['moving']:.2f} s, muscl {warm['muscl']:.2f} s")),
        ("cache saves (cold - warm, the three runs)", f"{cold_runs - warm_runs:.1f} s",
         f"{cold_runs:.1f} s vs {warm_runs:.2f} s"),
        ("within the warm process: first tiny core run", f"{warm['core']:.2f} s",
         "loads the compiled kernels from the cache"),
        ("within the warm process: second tiny core run", f"{warm['core_again']:.3f} s",
         f"first call costs {warm['core'] - warm['core_again']:.2f} s more"),
        ("dask LocalCluster(1 process, 1 thread) start", f"{dk['start']:.2f} s",
         f"median of {n}, cluster + client; closing took {dk['close']:.2f} s"),
        ("dask: first task (tiny core run) round trip", f"{dk['first']:.2f} s",
         (f"in the worker: import drumsweep {dk['first_import']:.2f} s, run "
          f"{dk['first_run']:.2f} s (cache load)"
          + ("" if dk["fresh"] else "; drumsweep was already imported in the worker"))),
        ("dask: second task round trip", f"{dk['second']:.3f} s",
         f"run {dk['second_run']:.3f} s in the worker"),
        ("dask: no-op task round trip", f"{1e3 * dk['noop']:.1f} ms", "dask's own overhead"),
    ]
    if not dk["cache_ok"]:
        rows.append(("warning", "", "the worker did not see the temporary NUMBA_CACHE_DIR"))
    if not dk["same_worker"]:
        rows.append(("warning", "", "the tasks of one cluster ran in different processes"))
    out = ["| quantity | value | note |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c_} |" for a, b, c_ in rows]
    return out


# ------------------------------------------------------------------------ main
def _flat_text(rows: list[dict]) -> str:
    lo = min(rows, key=lambda r: r["bed_update"])
    hi = max(rows, key=lambda r: r["bed_update"])
    ratio = hi["bed_update"] / lo["bed_update"]
    what = ("The bed is a ring buffer in the rotating frame: a turn is the increment of an "
            "offset and an update touches only the cells at the two ends of each ring and the "
            "layer's source arrays (O(n_r + n_x)), so the cost per update should not depend "
            "on n_theta. ")
    shape = "nearly flat" if ratio < 1.3 else "not flat"
    seen = (f"Measured: {shape} (the slowest row, n_theta = {hi['n_theta']}, is {ratio:.2f}x the "
            f"fastest, n_theta = {lo['n_theta']}; the code has no loop over n_theta, so what "
            "differs is memory traffic, the bed growing out of the caches, or the noise of "
            "this shared machine). ")
    return what + seen + "Per revolution the bed work grows linearly: n_theta updates of it."


def _bed_in_steps(rows: list[dict]) -> float:
    """Bed work per update in units of one layer step (from the row with most steps)."""
    r = max(rows, key=lambda r: r["steps"] / r["intervals"])
    per_interval = r["steps"] / r["intervals"]
    return r["bed_update"] / ((r["loop_interval"] - r["bed_update"]) / per_interval)


def _cache_check(c: dict) -> str:
    cold, warm = c["cold"], c["warm"]
    cold_runs = cold["core"] + cold["moving"] + cold["muscl"]
    warm_runs = warm["core"] + warm["moving"] + warm["muscl"]
    ok = (cold["cache_dir"] == c["cache"] and cold["files"] > 0 and not cold["in_tree_written"]
          and cold_runs > 3 * warm_runs)
    facts = (f"numba.config.CACHE_DIR was the temporary directory; the cold process wrote "
             f"{cold['files']} cache files there and {cold['in_tree_written']} next to the "
             f"sources; its runs took {cold_runs:.1f} s against {warm_runs:.2f} s warm")
    return ("checked: " if ok else "NOT as expected: ") + facts



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="fewer n_theta values and repeats (to test the script)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    n_thetas = N_THETAS_QUICK if args.quick else N_THETAS
    repeats = 3 if args.quick else 7
    proc_repeats = 1 if args.quick else 3
    bed_updates = BED_UPDATES // 4 if args.quick else BED_UPDATES

    # compile (or load from the cache) everything part 1 uses
    warm = initial_state(Params(n_x=32, n_r=16, n_theta=128), make_scene("core"))[0]
    warm.integrate(8)
    _bed_loop(*_bed_args(warm, 8))
    g = warm.geom
    _image_loop(1, warm.bed, warm.s, warm.RI, warm.out_ring,
                np.empty((len(warm.out_ring), g.n_theta)))

    bed = [bed_costs(n, repeats, bed_updates) for n in n_thetas]
    t_bed_part = time.perf_counter() - t_start
    comp = compile_costs(proc_repeats)
    total = time.perf_counter() - t_start

    b0 = bed[0]
    header = (
        f"Machine: {platform.processor() or platform.machine()}, {cpu_model()}, "
        f"{os.cpu_count()} cores shared with other work; Python {platform.python_version()}, "
        f"numba {numba.__version__}. One run of `python -m benchmarks.costs"
        f"{' --quick' if args.quick else ''}` took {total:.0f} s "
        f"({t_bed_part:.0f} s for the bed table).\n\n"
        f"**Bed update cost against n_theta.** `core` scene, static interface, n_x = {N_X}, "
        f"n_r = {N_R} ({b0['n_rings']} rings, {b0['n_w']} ring-layer weights), dt_policy = "
        f"cfl, upwind; medians of {repeats} repeats after compilation. *Bed work per update*: "
        f"`plan_exchange` + `apply_exchange` called {bed_updates} times from a compiled loop "
        "as `drumsweep.kernels.driver.integrate` calls them (static interface: the new "
        "interface positions are the old ones), without the layer steps in between (so the "
        "new cells get fraction 0; the work done is the same). *Time "
        f"loop*: `State.integrate` over {LOOP_REV:g} rev from the relaxed initial state "
        "(layer steps and bed work; no series, no snapshots); layer steps from "
        "`diag[DIAG_STEPS]`. "
        "*Bed share*: bed work per update over time loop per interval. *bed_image*: one lab-"
        f"frame snapshot ({b0['image_rows']} output rings x n_theta), called from a compiled "
        "loop. Ratios are to n_theta = 800.\n\n"
        f"{_flat_text(bed)} "
        "The whole loop per revolution grows less than linearly while the CFL step (set "
        "by n_x, not n_theta) takes several layer steps per bed interval; once an interval "
        f"needs only a few steps, the bed work per update (about {_bed_in_steps(bed):.1f} "
        "layer steps' worth here) is a large share and every extra interval adds layer "
        "steps, so the loop per "
        "revolution grows with n_theta. `bed_image` visits every cell of the output grid: "
        "O(n_r n_theta) per call, as expected; it runs once per snapshot (by default once "
        "per revolution), not once per update.\n"
    )
    header2 = (
        "**Compile time and start-up.** Every row is measured in fresh interpreters "
        "(`python -c ...`) given a fresh temporary `NUMBA_CACHE_DIR`: with it set, numba "
        "writes and reads its cache there instead of in `drumsweep/kernels/__pycache__` "
        f"({_cache_check(comp)}). A tiny run is `Params(n_x=32, n_theta=128)`, "
        "`core`, 0.125 rev; the three tiny runs are static upwind, moving interface and "
        f"muscl. The cold process is measured once; every other row is a median of "
        f"{proc_repeats}. The dask rows start a `LocalCluster(n_workers=1, "
        "threads_per_worker=1, processes=True)` in a fresh interpreter with the warm cache "
        "(the worker gets `NUMBA_CACHE_DIR` through `env=`; checked in the task) and time "
        "`client.submit(...).result()`. numba re-validates a cached kernel only against "
        "its own source file; drumsweep's stale-cache check (`drumsweep/kernels/config.py`, "
        "a hash of all kernel sources) covers the rest in whichever directory numba caches in, "
        "`NUMBA_CACHE_DIR` included (tests/test_cache.py).\n"
    )
    text = "\n".join([header, *bed_table(bed), "", header2, *compile_table(comp)])
    publish("costs", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
