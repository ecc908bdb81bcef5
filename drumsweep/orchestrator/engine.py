"""Run a sweep: warm the numba cache, fan the runs out over dask, commit results as they arrive.

Workers run :func:`run_point` (``drumsweep.run`` unchanged, then the checks and
the streak metrics) and return an in-memory :class:`~.store.RunRecord`; only
this parent process writes files (:class:`~.store.Store`). A record depends on
its run alone and lands in a fixed row, so the data do not depend on how many
workers there are or in which order they finish.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import random
import sys
import time
import uuid
import warnings
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import xarray as xr

from ..output import RUN_ATTR_META
from ..params import Params
from .spec import SweepSpec, load_spec
from .store import COMPLEVEL, FINAL_STATUSES, RunRecord, Store

#: run attributes fixed by the scene: global attributes of the sweep, not per-run variables
SCENE_ATTRS = ("species", "has_bed")
#: the journal is merged into the file at most this often [s] (and at least 20 merge costs apart)
MIN_FLUSH_INTERVAL = 2.0
FLUSH_COST_FACTOR = 20.0
_TASK_TIME_ATTRS = {"units": "s",
                    "long_name": "wall time of the whole task on its worker (run, checks, metrics)"}


# ------------------------------------------------------------- on a worker
def classify(ds: xr.Dataset, defect_tolerance: float) -> tuple[str, str]:
    """Status and message of a finished run.

    ``"nonfinite"``: a NaN or inf anywhere but the NaN that marks "no bed" in
    bed images; ``"defect"``: the volume created by positivity clipping
    (``volume_defect`` or ``small_defect`` at the end) exceeds
    ``defect_tolerance`` times the bead volume; else ``"ok"``.
    """
    bad = []
    for name, var in ds.data_vars.items():
        if var.dtype.kind != "f":
            continue
        values = var.values
        broken = np.isinf(values).any() if "r" in var.dims else not np.isfinite(values).all()
        if broken:
            bad.append(name)
    if bad:
        return "nonfinite", f"non-finite values in {', '.join(bad)}"
    if "volume_defect" in ds and "small_defect" in ds and ds.sizes.get("time", 0):
        defect = max(abs(float(ds["volume_defect"][-1])), abs(float(ds["small_defect"][-1])))
        volume = float(ds.attrs["initial_volume"])
        if defect > defect_tolerance * volume:
            return "defect", (f"positivity defect {defect:.3g} R^2 is {defect / volume:.3g} of "
                              f"the bead volume, above defect_tolerance = {defect_tolerance:g}")
    return "ok", ""


def _scalar(value: Any) -> np.ndarray | None:
    """A run attribute as a 0-d array of fixed dtype (int64, float64), None if not a number."""
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return np.asarray(value, dtype=np.int64)
    if isinstance(value, (float, np.floating)):
        return np.asarray(value, dtype=np.float64)
    return None


def record_from_run(index: int, ds: xr.Dataset, defect_tolerance: float) -> RunRecord:
    """The per-run variables of one run's dataset, its status and its streak metrics."""
    from ..analysis import METRIC_ATTRS, bed_metrics

    variables: dict[str, Any] = {n: (v.dims, v.values, dict(v.attrs))
                                 for n, v in ds.data_vars.items()}
    coord_names = []
    for name, c in ds.coords.items():
        if name not in ds.dims:
            variables[name] = (c.dims, c.values, dict(c.attrs))
            coord_names.append(name)
    coords = {n: ((n,), ds[n].values, dict(ds[n].attrs)) for n in ds.dims if n in ds.coords}
    for key, value in ds.attrs.items():
        arr = _scalar(value)
        if key.startswith("param_") or key in SCENE_ATTRS or arr is None:
            continue
        attrs = RUN_ATTR_META.get(key, {"units": "1", "long_name": f"attribute {key} of a run"})
        variables[key] = ((), arr, dict(attrs))
    status, message = classify(ds, defect_tolerance)
    if "bed" in ds:
        try:
            metrics = bed_metrics(ds["bed"].values, ds["r"].values, ds["theta"].values,
                                  ds.attrs.get("core_radius"))
        except Exception as exc:  # a metric failure is this run's failure, not the sweep's
            status, message = "error", f"streak metrics failed: {type(exc).__name__}: {exc}"
        else:
            for key, value in metrics.items():
                arr = np.asarray(value) if isinstance(value, str) else _scalar(value)
                variables[key] = ((), arr, dict(METRIC_ATTRS[key]))
    return RunRecord(index, status, message, variables, coords, tuple(coord_names),
                     {k: int(ds.attrs[k]) for k in SCENE_ATTRS if k in ds.attrs})


def _one_line(text: str) -> str:
    return " ".join(text.split())


def run_point(index: int, params: Params, run_kwargs: dict[str, Any],
              defect_tolerance: float) -> RunRecord:
    """One run of a sweep, on a worker; never raises for a failing run.

    Warnings the run raises go to its ``message`` (not to the worker's stderr).
    """
    from ..runner import run

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ds = run(params, progress=False, **run_kwargs)
        except Exception as exc:  # recorded with its message; the sweep goes on
            rec = RunRecord(index, "error", _one_line(f"{type(exc).__name__}: {exc}"))
        else:
            rec = record_from_run(index, ds, defect_tolerance)
    notes = list(dict.fromkeys(_one_line(f"{w.category.__name__}: {w.message}") for w in caught))
    rec.message = "; ".join(([rec.message] if rec.message else []) + notes)
    rec.variables["task_time"] = ((), np.float64(time.perf_counter() - t0), dict(_TASK_TIME_ATTRS))
    return rec


# -------------------------------------------------------------- the parent
def warm_up(spec: SweepSpec) -> float:
    """Compile (or load from the cache) every kernel the sweep uses, in this process.

    One tiny run per interface model of the sweep, before any worker starts,
    so that workers load compiled code instead of compiling side by side.
    Returns the time taken [s].
    """
    from ..runner import run

    t0 = time.perf_counter()
    models = sorted({spec.params(i).model for i in range(spec.n_runs)})
    for model in models:
        run(Params(model=model, n_x=16, n_theta=64), spec.scene, 4 / 64, record_every_rev=1 / 64,
            snapshot_every_rev=2 / 64, progress=False, **spec.scene_options)
    return time.perf_counter() - t0


def _check_target(client: Any, scheduler: str | None, workers: int | None) -> None:
    if sum(x is not None for x in (client, scheduler, workers)) > 1:
        raise ValueError("give at most one of client, scheduler and workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ValueError(f"workers={workers!r} is invalid: allowed an integer >= 1")


@contextmanager
def connect(client: Any = None, scheduler: str | None = None,
            workers: int | None = None) -> Iterator[Any]:
    """A dask client: the one given, one for ``scheduler`` (an address or a
    scheduler file), or a new ``LocalCluster`` of ``workers`` single-threaded
    processes (default: one per core), closed on exit."""
    _check_target(client, scheduler, workers)
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        where = {"scheduler_file": scheduler} if os.path.isfile(scheduler) else {"address": scheduler}
        remote = Client(timeout="30s", **where)
        try:
            yield remote
        finally:
            remote.close()
        return
    n = workers or os.cpu_count() or 1
    # CRITICAL: at shutdown workers log heartbeat errors to a scheduler that closed first
    options = {"n_workers": n, "threads_per_worker": 1, "processes": True,
               "silence_logs": logging.CRITICAL}
    try:
        cluster = LocalCluster(dashboard_address=":0", **options)
    except Exception:  # the dashboard could not start: a cluster without it
        cluster = LocalCluster(dashboard_address=None, **options)
    local = Client(cluster)
    try:
        yield local
    finally:
        local.close()
        cluster.close()


def dashboard_link(client: Any) -> str | None:
    """The dask dashboard's address, or None when the scheduler serves none.

    Without bokeh on the scheduler, dask serves only machine endpoints there.
    """
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    try:
        has_bokeh = client.run_on_scheduler(importlib.util.find_spec, "bokeh") is not None
    except Exception:  # an old or restricted scheduler: do not guess
        return None
    return client.dashboard_link if has_bokeh else None


def _show(progress: bool | None) -> bool:
    return sys.stderr.isatty() if progress is None else bool(progress)


def _echo(show: bool, text: str) -> None:
    if show:
        print(text, file=sys.stderr, flush=True)


def sweep(spec_or_path: Any = None, out: str | os.PathLike = "drumsweep-regime.nc",
          client: Any = None, *, workers: int | None = None, scheduler: str | None = None,
          overwrite: bool = False, progress: bool | None = None,
          flush_interval: float | None = None,
          callback: Callable[[int, str], None] | None = None) -> xr.Dataset:
    """Run every point of a sweep and store them in one netCDF file; resumes.

    Parameters
    ----------
    spec_or_path : a TOML file, a dict of the same structure, a ``SweepSpec``, or
        None for the embedded default regime sweep (``docs/sweeps.md``).
    out : the netCDF file. If it exists (or its journal ``OUT.journal/``) and
        was written for the same spec, finished runs are kept and only the
        others run; for another spec it is refused unless ``overwrite``.
    client : a ``distributed.Client`` to use (it is not closed).
    workers : worker processes of the local cluster (default: one per core).
    scheduler : address (``tcp://host:port``) or scheduler file of an existing
        dask cluster, used instead of a local one.
    overwrite : discard an existing output and its journal.
    progress : progress bar and messages on stderr (None: when it is a terminal).
    flush_interval : seconds between merges of the journal into ``out``; None
        adapts it (at least 2 s and 20 times the cost of the last merge).
    callback : called in this process as ``callback(run_index, status)`` after
        each run is committed.

    Returns
    -------
    The output opened with ``xarray.open_dataset`` (lazy; close it when done).

    Notes
    -----
    A script that calls this with a local cluster needs the
    ``if __name__ == "__main__":`` guard (dask starts workers by spawning).
    """
    spec = load_spec(spec_or_path)
    _check_target(client, scheduler, workers)
    out = os.fspath(out)
    show = _show(progress)
    t_start = time.perf_counter()
    store = Store.open(out, spec, overwrite=overwrite)
    try:
        todo = store.todo()
        n_done = spec.n_runs - len(todo)
        if not todo:
            _echo(show, f"{out}: all {spec.n_runs} runs already done")
        else:
            if n_done:
                _echo(show, f"resuming {out}: {n_done} of {spec.n_runs} runs already done, "
                            f"{len(todo)} to run")
            t_warm = warm_up(spec)
            t0 = time.perf_counter()
            with connect(client, scheduler, workers) as cl:
                t_cluster = time.perf_counter() - t0
                link = dashboard_link(cl)
                if link:
                    _echo(show, f"dask dashboard: {link}")
                n_workers = len(cl.scheduler_info().get("workers", {}))
                _fan_out(cl, spec, todo, store, show, flush_interval, callback)
            wall = time.perf_counter() - t_start
            store.flush(final=True, attrs={
                "session_runs": len(todo), "session_workers": n_workers,
                "session_wall_time": wall, "session_warmup_time": t_warm,
                "session_cluster_time": t_cluster, "session_commit_time": store.commit_time,
            })
            counts = {s: list(store.done.values()).count(s) for s in FINAL_STATUSES}
            failed = ", ".join(f"{v} {k}" for k, v in counts.items() if v and k != "ok")
            _echo(show, f"{out}: {spec.n_runs} runs ({counts['ok']} ok, {failed or 'none failed'});"
                        f" {len(todo)} ran in {wall:.1f} s on {n_workers} workers")
    except BaseException:
        try:  # keep what finished; the journal holds it even if this merge fails
            store.flush(final=True)
        except Exception:
            pass
        raise
    finally:
        store.release()
    return xr.open_dataset(out)


def _fan_out(client: Any, spec: SweepSpec, todo: list[int], store: Store, show: bool,
             flush_interval: float | None, callback: Callable[[int, str], None] | None) -> None:
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    kwargs = spec.run_kwargs()
    futures = {
        client.submit(run_point, i, spec.params(i), kwargs, spec.defect_tolerance,
                      key=f"drumsweep-run-{i:06d}-{token}"): i
        for i in todo
    }
    bar = None
    if show:
        from tqdm.auto import tqdm

        bar = tqdm(total=spec.n_runs, initial=spec.n_runs - len(todo), unit="run",
                   desc=spec.name, file=sys.stderr, dynamic_ncols=True)
    failed = sum(s != "ok" for s in store.done.values())
    next_flush = 0.0  # merge as soon as the first run with data arrives: the file exists early
    try:
        for fut in as_completed(futures):
            i = futures.pop(fut)
            try:
                rec = fut.result()
            except Exception as exc:  # the task, not the run, failed (workers died, cancelled)
                rec = RunRecord(i, "lost", _one_line(f"{type(exc).__name__}: {exc}"))
            fut.release()
            store.add(rec)
            failed += rec.status != "ok"
            if time.perf_counter() >= next_flush:
                t0 = time.perf_counter()
                if store.flush():
                    cost = time.perf_counter() - t0
                    wait = (max(MIN_FLUSH_INTERVAL, FLUSH_COST_FACTOR * cost)
                            if flush_interval is None else flush_interval)
                    next_flush = time.perf_counter() + wait
            if callback is not None:
                callback(rec.index, rec.status)
            if bar is not None:
                bar.set_postfix(failed=failed, refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        for fut in futures:
            fut.cancel()


# ----------------------------------------------------------------- dry run
def _stored_bytes(rec: RunRecord) -> tuple[int, int]:
    """(compressed, raw) bytes of a record as the file stores it (shuffle + zlib)."""
    packed = raw = 0
    for _, values, _ in rec.variables.values():
        values = np.ascontiguousarray(values)
        if values.dtype.kind == "U":
            n = len(str(values))
            packed, raw = packed + n, raw + n
        elif values.ndim == 0:
            packed, raw = packed + values.itemsize, raw + values.itemsize
        else:
            shuffled = values.reshape(-1).view(np.uint8).reshape(-1, values.itemsize).T
            packed += len(zlib.compress(shuffled.tobytes(), COMPLEVEL))
            raw += values.nbytes
    return packed, raw


def estimate(spec_or_path: Any = None, workers: int | None = None,
             samples: int = 8) -> dict[str, Any]:
    """Number of runs, time and disk of a sweep, from a few sample runs in this process.

    Returns
    -------
    dict with ``n_runs``, ``sample_runs`` (indices), ``seconds_per_run``,
    ``workers``, ``seconds`` (on that many workers, without start-up),
    ``bytes`` (the file, compressed), ``bytes_raw`` and ``sample_failures``
    (``{index: message}``).
    """
    spec = load_spec(spec_or_path)
    workers = workers or os.cpu_count() or 1
    warm_up(spec)
    # a fixed random sample: evenly spaced indices would share the values of all but the
    # slowest axis
    picks = sorted(random.Random(0).sample(range(spec.n_runs), min(samples, spec.n_runs)))
    kwargs = spec.run_kwargs()
    recs = [run_point(i, spec.params(i), kwargs, spec.defect_tolerance) for i in picks]
    per_run = float(np.mean([float(r.variables["task_time"][1]) for r in recs]))
    sizes = [_stored_bytes(r) for r in recs if r.has_data] or [(0, 0)]
    return {
        "n_runs": spec.n_runs,
        "sample_runs": picks,
        "seconds_per_run": per_run,
        "workers": workers,
        "seconds": spec.n_runs * per_run / workers,
        "bytes": int(spec.n_runs * np.mean([s[0] for s in sizes])),
        "bytes_raw": int(spec.n_runs * np.mean([s[1] for s in sizes])),
        "sample_failures": {r.index: f"{r.status}: {r.message}" for r in recs if r.status != "ok"},
    }

